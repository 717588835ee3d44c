"""The paper scenario (Figs. 7-8), flown in lockstep: the paper's checks, seeded.

These are the reproduction-of-record checks. Tests elsewhere must not loosen them.
"""

import numpy as np

RING_TOL_M = 1.0
CLUSTER_TOL_M = 2.0
MIN_SEPARATION_M = 0.5


def test_ring_phases_end_within_1m_of_rho_d(paper_run):
    phases = paper_run.summary["phases"]
    rings = [p for p in phases if p["rho_d"] > 0]
    assert [p["rho_d"] for p in rings] == [5.0, 20.0]
    for p in rings:
        assert p["max_abs_radius_error_m_at_end"] <= RING_TOL_M, p


def test_cluster_phase_ends_within_2m_of_the_centre(paper_run):
    cluster = [p for p in paper_run.summary["phases"] if p["rho_d"] == 0]
    assert len(cluster) == 1
    assert cluster[0]["max_distance_from_centre_m_at_end"] <= CLUSTER_TOL_M


def test_vehicles_never_closer_than_half_a_metre(paper_run):
    assert paper_run.summary["min_separation_m"] > MIN_SEPARATION_M


def test_inputs_never_saturate(paper_run):
    s = paper_run.summary
    assert s["saturated_fraction"] == 0.0
    for name, peak in s["peak_input"].items():
        lo, hi = peak["limit"]
        assert lo <= peak["peak_cmd_min"] and peak["peak_cmd_max"] <= hi, name


def test_summary_has_the_documented_keys(paper_run):
    s = paper_run.summary
    for key in (
        "phases",
        "min_separation_m",
        "peak_input",
        "saturated_fraction",
        "sim_s",
        "wall_s",
        "realtime_factor",
    ):
        assert key in s
    assert set(s["peak_input"]) == {"de", "dt", "da", "dr"}
    for p in s["phases"]:
        for key in ("rho_d", "start_s", "end_s", "max_abs_radius_error_m_at_end", "settle_s"):
            assert key in p
    assert s["sim_s"] == 30.0


def test_time_series_is_complete_and_consistent(paper_run):
    ts = paper_run.timeseries
    T = ts["t_s"].shape[0]
    assert T == 3001 and ts["pos_ned_m"].shape == (T, 3, 3)
    np.testing.assert_allclose(np.diff(ts["t_s"]), 0.01, atol=1e-12)
    for key in ("euler_rad", "rates_rps", "surf_cmd", "surf", "radius_error_m", "cmd_psi_rad", "ref_psi_rad"):
        assert np.all(np.isfinite(ts[key])), key
    # the centre moves north at u_c = 12.5 m/s
    np.testing.assert_allclose(ts["centre_ned_m"][-1], [375.0, 0.0, -100.0])


def test_lockstep_is_deterministic(paper_run):
    from hil.fleet import load_fleet
    from hil.lockstep.simulation import run_lockstep

    again = run_lockstep(load_fleet())
    np.testing.assert_array_equal(again.timeseries["pos_ned_m"], paper_run.timeseries["pos_ned_m"])
    np.testing.assert_array_equal(again.timeseries["surf_cmd"], paper_run.timeseries["surf_cmd"])
