"""Shape told from offset: centroid offset, shape error and its target, true minimum
separation; the same code for lockstep (truth) and real time (the station's view)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs.potential import Pattern, pattern_rho
from gcs.preflight import equilibrium, forecast
from gcs.realtime_station import RealtimeParams, RealtimeStation, StationRecord, open_ports
from gcs.shape import (
    centroid_offset,
    error_budget,
    relaxed_equilibrium,
    shape_components,
    shape_error,
    shape_series,
    shape_targets,
)
from hil.compose import station_config
from hil.fleet import load_fleet
from hil.summary import summarise, summarise_station_view

SHAPE_PHASE_KEYS = {
    "target_rho_m",
    "shape_error_m_at_end",
    "shape_settle_s",
    "centroid_offset_m_at_end",
    "max_centroid_offset_m",
    "median_abs_radius_error_m_at_end",
}


def ring_pattern(rho_d=5.0, euler_deg=(0.0, 0.0, 0.0), **kw) -> Pattern:
    args = dict(
        C_h=2.0,
        C_e=1.0,
        L_e=1.0,
        C_r=2.0,
        L_r=2.0,
        mu=0.0,
        rho_d=rho_d,
        T=(1.0, 0.0),
        euler_deg=euler_deg,
        speed_mps=12.5,
    )
    args.update(kw)
    return Pattern(**args)


def ring(radius, n=5, pattern=None, phase0=0.3, uneven=0.0):
    """n points on a ring of ``radius`` in the pattern's rotated plane z' = 0 (NED, about 0)."""
    ang = phase0 + 2 * np.pi * np.arange(n) / n + uneven * np.sin(np.arange(n))
    q = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)], axis=1)  # formation frame
    R = np.eye(3) if pattern is None else pattern.dcm
    return q @ R  # r = R^T q for each row: [x', y', z'] = R r


@pytest.fixture(scope="module")
def paper_config(repo_root):
    return load_fleet(repo_root / "examples" / "paper-ideal.toml")


# -- definitions on synthetic positions with known answers -------------------------------------


def test_a_translated_ring_has_no_shape_error_and_its_offset_is_the_translation():
    p = ring_pattern()
    offset = np.array([3.0, -4.0, 12.0])
    rel = ring(5.0, pattern=p) + offset
    np.testing.assert_allclose(shape_error(rel, p, 5.0), 0.0, atol=1e-12)
    assert centroid_offset(rel) == pytest.approx(13.0)
    # the radius error about the virtual centre mixes both: it is far from zero
    assert np.max(np.abs(pattern_rho(rel, p) - 5.0)) > 1.0


@pytest.mark.parametrize("scale", [0.5, 1.2, 3.0])
def test_a_scaled_ring_has_the_scale_change_as_shape_error(scale):
    p = ring_pattern()
    rel = ring(5.0 * scale, pattern=p) + np.array([-2.0, 1.0, 0.5])
    np.testing.assert_allclose(shape_error(rel, p, 5.0), 5.0 * abs(scale - 1.0), atol=1e-12)
    in_plane, out_of_plane = shape_components(rel, p, 5.0)
    np.testing.assert_allclose(in_plane, 5.0 * (scale - 1.0), atol=1e-12)  # signed: inside < 0
    np.testing.assert_allclose(out_of_plane, 0.0, atol=1e-12)


def test_height_off_the_plane_is_a_shape_error_and_its_out_of_plane_part():
    # every vehicle on the right radius about the centroid; two of four are 1 m above and below
    # the fleet's mean height (NED down -1 and +1): in plane 0, out of plane +-1, 3-D 1 m
    p = ring_pattern()
    rel = ring(5.0, n=4, pattern=p) + np.array(
        [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    )
    in_plane, out_of_plane = shape_components(rel, p, 5.0)
    np.testing.assert_allclose(in_plane, 0.0, atol=1e-12)
    np.testing.assert_allclose(out_of_plane, [-1.0, 1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(shape_error(rel, p, 5.0), [1.0, 1.0, 0.0, 0.0], atol=1e-12)
    # both parts at once: sqrt((rho - rho_t)^2 + h^2)
    rel2 = ring(5.3, n=4, pattern=p) + np.array(
        [[0.0, 0.0, -0.4], [0.0, 0.0, 0.4], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    )
    np.testing.assert_allclose(shape_error(rel2, p, 5.0), [0.5, 0.5, 0.3, 0.3], atol=1e-12)


def test_a_tilted_ring_measures_height_along_its_own_normal():
    tilted = ring_pattern(euler_deg=(25.0, -40.0, 70.0))
    normal = tilted.dcm[2]  # z' of r' = R r
    rel = ring(5.0, n=4, pattern=tilted)
    rel[0] += 0.7 * normal
    rel[1] -= 0.7 * normal
    np.testing.assert_allclose(shape_components(rel, tilted, 5.0)[1], [0.7, -0.7, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(shape_error(rel, tilted, 5.0), [0.7, 0.7, 0.0, 0.0], atol=1e-12)


def test_a_line_is_measured_from_its_own_line_in_3d():
    line = ring_pattern(rho_d=3.0, T=(0.0, 1.0))  # rho = x': the line x' = 3 in the plane
    rel = np.array([[3.4, -2.0, 0.3], [3.4, 2.0, -0.3], [3.4, 5.0, 0.0]])  # centroid x' = 3.4
    rel[:, 0] -= 3.4  # about the centroid x' = 0: the target x' = 3 is 3 m off for every vehicle
    rel += np.array([3.0, 0.0, 0.0])
    about_c = rel - rel.mean(axis=0)
    want = np.hypot(about_c[:, 0] - 3.0, about_c[:, 2])
    np.testing.assert_allclose(shape_error(rel, line, 3.0), want, atol=1e-12)


def test_the_gps_floor_is_the_receivers_own_errors_about_their_centroid():
    p = ring_pattern(rho_d=20.0)
    truth = ring(20.0, n=3, pattern=p)
    common = np.array([2.0, -1.5, 0.8])  # the fleet-common part moves every fix alike: no floor
    np.testing.assert_allclose(
        np.hypot(*error_budget(truth, truth + common, p, 20.0)["gps_floor"]), 0.0, atol=1e-9
    )
    own = np.array([[0.3, 0.0, 0.0], [0.0, 0.0, -0.4], [0.0, 0.0, 0.0]])
    own[2] = -own[:2].sum(axis=0)  # about their centroid already
    nav = truth + common + own  # the guidance flew the fixes, not the truth, onto the ring
    b = error_budget(truth, nav, p, 20.0)
    residual = np.hypot(*b["guidance_residual"])
    np.testing.assert_allclose(residual, shape_error(nav, p, 20.0), atol=1e-12)
    floor = np.hypot(*b["gps_floor"])
    # a perfect controller would put every fix on the ring: the truth is then off by each
    # receiver's own error, radially and out of plane (the along-ring part is no shape error)
    radial = np.einsum("ij,ij->i", own, truth / np.linalg.norm(truth, axis=1, keepdims=True))
    np.testing.assert_allclose(floor, np.hypot(radial, own[:, 2]), atol=0.01)
    assert floor[1] == pytest.approx(0.4, abs=0.01)  # the 0.4 m height error, all of it


def test_a_rotated_tilted_ring_is_measured_in_its_own_plane():
    tilted = ring_pattern(euler_deg=(25.0, -40.0, 70.0))
    rel = 1.1 * ring(5.0, n=4, pattern=tilted) + np.array([7.0, -3.0, 2.0])
    np.testing.assert_allclose(shape_error(rel, tilted, 5.0), 0.5, atol=1e-12)
    # the same points measured with a flat pattern are not a ring of radius 5.5
    flat = ring_pattern()
    assert np.ptp(shape_error(rel, flat, 5.0)) > 1.0


@given(
    st.lists(st.floats(-30, 30), min_size=9, max_size=9),
    st.lists(st.floats(-500, 500), min_size=3, max_size=3),
    st.tuples(st.floats(-180, 180), st.floats(-89, 89), st.floats(-180, 180)),
)
def test_a_common_translation_moves_the_centroid_and_not_the_shape(xs, shift, euler):
    p = ring_pattern(euler_deg=euler)
    rel = np.reshape(xs, (3, 3))
    shift = np.asarray(shift)
    np.testing.assert_allclose(shape_error(rel + shift, p, 4.0), shape_error(rel, p, 4.0), atol=1e-8)
    moved = np.mean(rel, axis=0) + shift
    assert centroid_offset(rel + shift) == pytest.approx(np.linalg.norm(moved), abs=1e-9)


def test_uneven_spacing_on_the_right_ring_is_a_shape_error_bounded_by_the_centroid_offset():
    # every vehicle exactly on the 5 m ring about the virtual centre, unevenly spaced: the
    # radius error is 0, the centroid is off the ring's centre, and for a flat ring the
    # triangle inequality bounds each shape error by that offset
    p = ring_pattern()
    rel = ring(5.0, n=3, uneven=0.4)
    assert np.max(np.abs(pattern_rho(rel, p) - 5.0)) < 1e-12
    e = shape_error(rel, p, 5.0)
    off = float(centroid_offset(rel))
    assert off > 0.1 and np.max(e) > 0.1
    assert np.all(e <= off + 1e-12)


def test_one_vehicle_has_no_shape():
    np.testing.assert_array_equal(shape_error(np.array([[3.0, 4.0, 0.0]]), ring_pattern(), 5.0), [0.0])


# -- targets: the field's own equilibrium ------------------------------------------------------


def test_the_cluster_target_is_the_preflight_equilibriums_circumradius(paper_config):
    cfg = station_config(paper_config)
    targets = shape_targets([v.offset_m for v in cfg.vehicles], cfg.phases)
    k = [i for i, ph in enumerate(cfg.phases) if ph.pattern.rho_d == 0.0][0]
    rel = np.array([v.offset_m for v in cfg.vehicles], dtype=float)
    for ph in cfg.phases[: k + 1]:  # chained through the schedule as gcs.preflight.forecast does
        rel = equilibrium(rel, ph.pattern)
    a, b, c = (np.linalg.norm(rel[i] - rel[j]) for i, j in ((0, 1), (1, 2), (2, 0)))
    area = 0.5 * np.linalg.norm(np.cross(rel[1] - rel[0], rel[2] - rel[0]))
    circumradius = a * b * c / (4.0 * area)
    assert targets[k] == pytest.approx(circumradius, abs=1e-4)
    # three vehicles under one repulsion law settle on an equilateral triangle: R = side / sqrt 3
    spacing = forecast(cfg)[k].equilibrium_min_spacing_m
    assert targets[k] == pytest.approx(spacing / math.sqrt(3.0), abs=1e-4)


def test_the_ring_target_is_rho_d_plus_the_repulsions_push(paper_config):
    # on an even ring of 3 (spacing s = rho sqrt 3) the two neighbours push each vehicle out by
    # 2 (C_r / L_r) exp(-s / L_r) cos 30 deg; the hyperbolic term pulls back with C_h e / sqrt(e^2 + 1)
    cfg = station_config(paper_config)
    targets = shape_targets([v.offset_m for v in cfg.vehicles], cfg.phases)
    for k, ph in enumerate(cfg.phases):
        p = ph.pattern
        if p.rho_d == 0:
            continue
        push = 2 * (p.C_r / p.L_r) * math.exp(-p.rho_d * math.sqrt(3) / p.L_r) * math.cos(math.radians(30))
        e = push / p.C_h  # small: sqrt(e^2 + 1) = 1 to 1e-4
        assert targets[k] == pytest.approx(p.rho_d + e, abs=5e-3), (k, targets[k], p.rho_d + e)
        assert abs(targets[k] - p.rho_d) < 0.02  # within a centimetre or two of rho_d


def test_a_fleet_on_the_fields_equilibrium_has_no_shape_error(paper_config):
    cfg = station_config(paper_config)
    targets = shape_targets([v.offset_m for v in cfg.vehicles], cfg.phases)
    rel = np.array([v.offset_m for v in cfg.vehicles], dtype=float)
    for k, ph in enumerate(cfg.phases):
        rel = relaxed_equilibrium(rel, ph.pattern)
        assert np.max(np.abs(shape_error(rel + [40.0, -7.0, 3.0], ph.pattern, targets[k]))) < 0.01, k


def test_a_pattern_seen_again_keeps_its_first_target(paper_config):
    cfg = station_config(paper_config)
    phases = cfg.phases + (cfg.phases[0],)
    targets = shape_targets([v.offset_m for v in cfg.vehicles], phases)
    assert targets[-1] == targets[0]


# -- the lockstep run (truth) ------------------------------------------------------------------


def test_the_lockstep_time_series_has_the_shape_keys(paper_run):
    ts = paper_run.timeseries
    T, n = ts["radius_error_m"].shape
    assert ts["centroid_ned_m"].shape == (T, 3) and ts["centroid_offset_m"].shape == (T,)
    assert ts["shape_error_m"].shape == (T, n) and ts["target_rho_m"].shape == (T,)
    for key in ("centroid_ned_m", "centroid_offset_m", "shape_error_m", "target_rho_m"):
        assert np.all(np.isfinite(ts[key])), key
    np.testing.assert_allclose(
        ts["shape_error_m"], np.hypot(ts["shape_in_plane_m"], ts["shape_out_of_plane_m"]), atol=1e-12
    )
    np.testing.assert_allclose(ts["centroid_ned_m"], ts["pos_ned_m"].mean(axis=1), atol=1e-9)
    np.testing.assert_allclose(
        ts["centroid_offset_m"], np.linalg.norm(ts["centroid_ned_m"] - ts["centre_ned_m"], axis=1), atol=1e-9
    )


def test_the_lockstep_summary_has_the_shape_figures(paper_run, paper_config):
    s = paper_run.summary
    names = s["vehicles"]
    assert s["true_min_separation_m"] == s["min_separation_m"] > 0  # lockstep positions are the truth
    assert s["true_min_separation_at_s"] == s["min_separation_at_s"]
    assert s["true_min_separation_pair"] == s["min_separation_pair"]
    cfg = station_config(paper_config)
    targets = shape_targets([v.offset_m for v in cfg.vehicles], cfg.phases)
    for p in s["phases"]:
        assert SHAPE_PHASE_KEYS <= set(p)
        assert p["target_rho_m"] == pytest.approx(targets[p["index"]])
        e = p["shape_error_m_at_end"]
        per = np.array([e["per_vehicle"][nm] for nm in names])
        assert e["median"] == pytest.approx(np.median(np.abs(per)))
        assert e["max"] == pytest.approx(np.max(np.abs(per)))
        in_plane = np.array([e["in_plane"]["per_vehicle"][nm] for nm in names])
        height = np.array([e["out_of_plane"]["per_vehicle"][nm] for nm in names])
        np.testing.assert_allclose(per, np.hypot(in_plane, height), atol=1e-12)  # 3-D
        assert e["out_of_plane"]["max"] == pytest.approx(np.max(np.abs(height)))
        for key in ("gps_floor_m_at_end", "guidance_residual_m_at_end"):
            assert set(p[key]) == {"median", "max", "per_vehicle"}, key
        assert 0 <= p["centroid_offset_m_at_end"] <= p["max_centroid_offset_m"]
        radius = np.array([p["radius_error_m_at_end"][nm] for nm in names])
        assert p["median_abs_radius_error_m_at_end"] == pytest.approx(np.median(np.abs(radius)))
        if p["rho_d"] > 0:
            # flat ring: rho about the centroid differs from rho about the centre by at most
            # the centroid offset (triangle inequality)
            bound = np.abs(radius) + p["centroid_offset_m_at_end"] + abs(p["target_rho_m"] - p["rho_d"])
            assert np.all(np.abs(in_plane) <= bound + 1e-9), (p["index"], in_plane, bound)
    cluster = [p for p in s["phases"] if p["rho_d"] == 0][0]
    # the ideal cluster reaches the field's equilibrium triangle: no shape error, settled
    assert cluster["shape_error_m_at_end"]["max"] <= 0.1
    assert (
        cluster["shape_settle_s"] is not None
        and cluster["shape_settle_s"] < cluster["end_s"] - cluster["start_s"]
    )
    assert cluster["centroid_offset_m_at_end"] <= 0.1


# -- the real-time station's view: the same code on its positions ------------------------------


def _record_from(ts, targets, rows) -> StationRecord:
    return StationRecord(
        t_s=ts["t_s"][rows],
        station_s=ts["t_s"][rows],
        pos_form_m=ts["pos_form_m"][rows],
        centre_ned_m=ts["centre_ned_m"][rows],
        radius_error_m=ts["radius_error_m"][rows],
        speedup=1.0,
        station_run_s=float(ts["t_s"][rows][-1]),
        formation_epoch_s=0.0,
        link={},
        target_rho_m=targets,
    )


def test_the_station_view_gives_the_same_figures_from_the_same_positions(paper_run, paper_config):
    ts = paper_run.timeseries
    cfg = station_config(paper_config)
    targets = shape_targets([v.offset_m for v in cfg.vehicles], cfg.phases)
    rows = np.arange(ts["t_s"].size)
    rt = summarise_station_view(paper_config, _record_from(ts, targets, rows))
    lk = paper_run.summary
    assert rt["true_min_separation_m"] is None and rt["true_min_separation_pair"] is None
    assert rt["min_separation_m"] == pytest.approx(lk["min_separation_m"])
    for rp, lp in zip(rt["phases"], lk["phases"]):
        for key in SHAPE_PHASE_KEYS:
            assert rp[key] == lp[key], key  # the same samples through the same code
    # without the station's targets the summary computes them the same way
    rec = _record_from(ts, (), rows)
    assert summarise_station_view(paper_config, rec)["phases"][1]["target_rho_m"] == pytest.approx(targets[1])


def test_shape_series_matches_the_recorder(paper_run, paper_config):
    ts = paper_run.timeseries
    cfg = station_config(paper_config)
    targets = shape_targets([v.offset_m for v in cfg.vehicles], cfg.phases)
    got = shape_series(cfg.phases, ts["phase_index"], ts["pos_form_m"], targets)
    np.testing.assert_array_equal(got["shape_error_m"], ts["shape_error_m"])
    np.testing.assert_array_equal(got["target_rho_m"], ts["target_rho_m"])


def test_summarise_is_deterministic_with_the_shape_keys(paper_run, paper_config):
    again = summarise(paper_config, paper_run.timeseries)
    assert again["phases"] == paper_run.summary["phases"]


def test_the_status_lines_show_the_shape_error_beside_the_radius_error(tmp_path, paper_config):
    cfg = station_config(paper_config)
    ports = open_ports(cfg, {v.name: "udpin:127.0.0.1:0" for v in cfg.vehicles})
    station = RealtimeStation(cfg, ports, RealtimeParams(status_every_s=0.0), tmp_path, stream=None)
    try:
        rel = 1.2 * ring(5.0, n=3) + np.array([2.0, -1.0, 0.0])
        centre = station.station.centre_at(3.0)
        station.station.report_all(3.0, centre + rel, np.tile([12.5, 0.0, 0.0], (3, 1)))
        step = station.station.guidance(3.0)
        station.last_step = step
        lines = station.status_lines()
        want = shape_error(step.rel_pos_m, step.pattern, station.shape_targets[0])
        assert len(lines) == 3
        for line, e in zip(lines, want):
            assert f" shape_err {e:5.2f}m h " in line and " rho_err " in line, line
            assert f" c_off {float(centroid_offset(step.rel_pos_m)):5.2f}m |" in line, line
        assert station.record().target_rho_m == station.shape_targets
    finally:
        station.tlog.close()
        station.close()
