"""The lockstep run through MAVLink bytes (hil/lockstep/mavlink_link.py).

Equivalence: over the perfect pipe with ideal avionics, the run is the DirectLink run that sees
the same 5 Hz GPS fixes (``position_source = "gps"``), up to MAVLink's quantisation. Through
the radio: the link figures are there and consistent with the tlog, the run is deterministic,
and vehicles that report at aligned phases collide (why the default phases are slotted).
"""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.tlog import LOCKSTEP_EPOCH_S, read_tlog
from hil.fleet import load_fleet, parse_fleet
from hil.lockstep.links import DirectLink, link_for
from hil.lockstep.mavlink_link import MavlinkLink
from hil.lockstep.simulation import run_lockstep
from hil.summary import write_outputs
from link import wire

# MAVLink quantisation (1e-7 deg ~ 1.1 cm, 1 cm/s, 1 ms) amplified by the field over 30 s:
# measured 0.10 m of position and 0.048 m of end-of-phase radius error (see the module docstring
# of mavlink_link.py); the bounds leave a factor of two.
POS_TOL_M = 0.25
PHASE_TOL_M = 0.10
SEPARATION_TOL_M = 0.05


def _paper(repo_root, **tables) -> dict:
    data = tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())
    for name, values in tables.items():
        data.setdefault(name, {}).update(values)
    return data


@pytest.fixture(scope="module")
def direct_gps(repo_root):
    return run_lockstep(parse_fleet(_paper(repo_root, guidance={"position_source": "gps"}), "paper-gps"))


@pytest.fixture(scope="module")
def mav_pipe(repo_root):
    # the GPS fixes over MAVLink (with position_source "truth" an ideal vehicle reports its
    # truth at the guidance rate instead: hil.compose.endpoint_params)
    return run_lockstep(
        parse_fleet(
            _paper(repo_root, link={"mode": "mavlink"}, guidance={"position_source": "gps"}), "paper-mavlink"
        )
    )


def _radio_config(repo_root):
    return parse_fleet(
        _paper(
            repo_root,
            guidance={"rate_hz": 1.0, "position_source": "gps"},
            link={"mode": "radio"},
        ),
        "paper-radio",
    )


@pytest.fixture(scope="module")
def radio_run(repo_root):
    return run_lockstep(_radio_config(repo_root))


# -- the seam ----------------------------------------------------------------------------------------
def test_the_fleet_file_chooses_the_link(repo_root):
    assert isinstance(link_for(load_fleet()), DirectLink)
    cfg = parse_fleet(_paper(repo_root, link={"mode": "radio"}), "x")
    link = link_for(cfg)
    assert isinstance(link, MavlinkLink) and link.radio


def test_the_direct_run_is_untouched(paper_run):
    assert "link" not in paper_run.summary and paper_run.files == {}


# -- equivalence ------------------------------------------------------------------------------------
def test_pipe_run_matches_the_direct_run_on_the_same_fixes(direct_gps, mav_pipe):
    a, b = direct_gps.summary, mav_pipe.summary
    assert [c["pass"] for c in a["checks"]] == [c["pass"] for c in b["checks"]]
    for pa, pb in zip(a["phases"], b["phases"]):
        assert abs(pa["max_abs_radius_error_m_at_end"] - pb["max_abs_radius_error_m_at_end"]) < PHASE_TOL_M
        assert (
            abs(pa["max_distance_from_centre_m_at_end"] - pb["max_distance_from_centre_m_at_end"])
            < PHASE_TOL_M
        )
    assert abs(a["min_separation_m"] - b["min_separation_m"]) < SEPARATION_TOL_M
    d = np.abs(direct_gps.timeseries["pos_ned_m"] - mav_pipe.timeseries["pos_ned_m"])
    assert d.max() < POS_TOL_M
    # the first second is pure quantisation: millimetres
    assert d[:101].max() < 0.005


def test_pipe_run_delivers_every_update_and_the_fix_rate_reports(mav_pipe):
    link = mav_pipe.summary["link"]
    assert link["mode"] == "mavlink" and link["position_rate_hz"] is None  # one per GPS fix
    for v in link["per_vehicle"].values():
        assert v["setpoints_applied"] == link["guidance_updates"] == 1501  # 50 Hz x 30 s, from t = 0
        assert v["setpoint_rate_hz"] == pytest.approx(50.0)
        assert v["first_setpoint_s"] == 0.0  # switched to GUIDED before the first update
        age = v["report_age_at_use_s"]
        assert age["max_s"] == pytest.approx(0.18) and age["p50_s"] == pytest.approx(0.08)  # 5 Hz fixes
    assert link["frames"]["rx"]["GLOBAL_POSITION_INT"] == 3 * 151  # one per fix, 0..30 s
    assert link["radio"]["ideal"] is True


def test_pipe_run_passes_the_ring_and_cluster_checks(mav_pipe):
    for c in mav_pipe.summary["checks"][:3]:
        assert c["pass"], c


# -- through the radio ----------------------------------------------------------------------------------
def test_radio_run_reports_the_link(radio_run):
    link = radio_run.summary["link"]
    assert link["mode"] == "radio" and link["position_rate_hz"] == 1.0
    radio = link["radio"]
    ch = radio["channel"]
    # the budget: 59.5 % zero-overhead, 70.3 % with heartbeats packed, 81.1 % without
    assert 0.55 < ch["utilisation"] < 0.85
    assert set(radio["radios"]) == {"gcs", "A", "B", "C"}
    gcs = radio["radios"]["gcs"]
    assert gcs["latency"]["GLOBAL_POSITION_INT"]["count"] > 0
    for name in "ABC":
        r = radio["radios"][name]
        assert set(r["drops"]) >= {"collision", "bit_errors", "half_duplex", "overflow"}
        assert r["latency"]["SET_ATTITUDE_TARGET"]["p50_s"] > 0.3  # a 174 B burst at 4800 bps
        v = link["per_vehicle"][name]
        assert v["setpoint_rate_hz"] == pytest.approx(1.0, rel=0.05)
        assert v["report_age_at_use_s"]["p50_s"] < 1.0
        assert link["vehicles"][name]["mode"] == "GUIDED"
        g = link["ground"]["vehicles"][name]
        assert g["engaged_guided_at_s"] < 4.0 and 1 <= g["mode_requests"] <= 3  # a lost ACK is retried


def test_radio_tlog_is_every_ground_frame_and_parses_with_mavutil(radio_run, tmp_path):
    files = write_outputs(radio_run, tmp_path, figures=False)
    assert tmp_path / "telemetry.tlog" in files
    summary = json.loads((tmp_path / "summary.json").read_text())
    frames = summary["link"]["frames"]
    data = (tmp_path / "telemetry.tlog").read_bytes()
    records = read_tlog(data)
    assert (
        len(records)
        == summary["link"]["telemetry_tlog_records"]
        == sum(frames["rx"].values()) + sum(frames["tx"].values())
    )
    assert records[0][0] >= LOCKSTEP_EPOCH_S and records[-1][0] <= LOCKSTEP_EPOCH_S + 30.0 + 1e-6
    conn = mavutil.mavlink_connection(str(tmp_path / "telemetry.tlog"))
    seen: dict = {}
    try:
        while (m := conn.recv_match()) is not None:
            assert m.get_type() != "BAD_DATA"
            seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    finally:
        conn.close()
    expected = {
        k: frames["rx"].get(k, 0) + frames["tx"].get(k, 0) for k in set(frames["rx"]) | set(frames["tx"])
    }
    assert seen == expected
    sent = [v["setpoints_sent"] for v in summary["link"]["ground"]["vehicles"].values()]
    assert expected["SET_ATTITUDE_TARGET"] == sum(sent)
    # slotted: setpoints go to a vehicle once it is guided, from the update after the mode switch
    updates = summary["link"]["guidance_updates"]
    assert all(updates - 2 <= k < updates for k in sent), (sent, updates)
    assert "RADIO_STATUS" in seen  # the ground radio's own status frames are logged too


def test_radio_run_is_deterministic(repo_root, radio_run):
    again = run_lockstep(_radio_config(repo_root))
    assert again.files["telemetry.tlog"] == radio_run.files["telemetry.tlog"]
    np.testing.assert_array_equal(again.timeseries["pos_ned_m"], radio_run.timeseries["pos_ned_m"])


def test_aligned_report_phases_collide_more_than_slotted(repo_root, radio_run):
    cfg = _radio_config(repo_root)
    slotted = radio_run.summary["link"]
    assert slotted["stream_phases"] == "slotted"
    aligned = run_lockstep(cfg, MavlinkLink(cfg, radio=True, stream_phases="aligned")).summary["link"]
    assert slotted["radio"]["channel"]["collided_transmissions"] == 0
    assert aligned["radio"]["channel"]["collided_transmissions"] > 30
    # aligned reports collide every period: the losers are never heard, and the station, which
    # guides only a fleet whose every vehicle has reported, never flies
    rx = {
        n: v["rx_frames_by_type"].get("GLOBAL_POSITION_INT", 0)
        for n, v in aligned["ground"]["vehicles"].items()
    }
    assert min(rx.values()) == 0 and aligned["guidance_updates"] == 0, rx
    assert slotted["frames"]["rx"]["GLOBAL_POSITION_INT"] >= 3 * 29
    # slots: after the ground's burst, one per vehicle, inside the period
    ph = slotted["stream_phases_s"]
    assert 0.3 < ph[0] < ph[1] < ph[2] < 1.0


def test_the_realistic_example_flies_through_the_radio(repo_root, tmp_path):
    cfg = load_fleet(repo_root / "examples" / "paper.toml")
    assert cfg.vehicles[0].avionics == "emulated" and cfg.position_source == "gps"
    result = run_lockstep(cfg)
    write_outputs(result, tmp_path, figures=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    link = summary["link"]
    assert link["mode"] == "radio" and link["guidance_rate_hz"] == 1.0
    assert link["radio"]["channel"]["utilisation"] > 0.5
    assert all(v["setpoints_applied"] > 20 for v in link["per_vehicle"].values())
    codec = wire.WireCodec(0, 0)
    kinds = {codec.parse(f)[0].get_type() for _, f in read_tlog((tmp_path / "telemetry.tlog").read_bytes())}
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "SET_ATTITUDE_TARGET", "COMMAND_LONG", "COMMAND_ACK"} <= kinds


def test_ideal_vehicles_report_their_truth_at_the_guidance_rate(repo_root):
    """No GPS (ideal avionics, position_source "truth"): each vehicle reports its true state at
    the 50 Hz guidance rate (hil.compose.endpoint_params), so over MAVLink the station has what
    the ideal lockstep station has, and every check of the paper scenario passes."""
    run = run_lockstep(parse_fleet(_paper(repo_root, link={"mode": "mavlink"}), "paper-mavlink-truth"))
    link = run.summary["link"]
    assert link["frames"]["rx"]["GLOBAL_POSITION_INT"] >= 3 * 1500
    assert link["report_age_at_use_s"]["all"]["max_s"] <= 0.02 + 1e-9  # one vehicle tick at most
    assert all(c["pass"] for c in run.summary["checks"]), run.summary["checks"]
