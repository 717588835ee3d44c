"""The real-time summary in flat memory: the station's per-update record is a bounded ring whose
older rows go to running statistics (``gcs/update_record.py``, ``hil.summary.StationView``).
Its figures must be those of every row kept: here a 16-row ring against an unbounded record
and against the array code (``phase_table``, ``_min_separation``, ``quantiles_s``), on the
rows of a real flight (the paper scenario in lockstep, at the station's update times)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.realtime_station import StationRecord
from gcs.shape import shape_series, shape_targets
from gcs.update_record import UpdateRecord
from hil.fleet import load_fleet
from hil.summary import StationView, _min_separation, phase_table, summarise_station_view
from link.loop import achieved_rate_hz, quantiles_s


@pytest.fixture(scope="module")
def paper_config(repo_root):
    return load_fleet(repo_root / "examples" / "paper-ideal.toml")


def _fly(ts, config, keep, view, ages):
    n = ts["pos_form_m"].shape[1]
    rec = UpdateRecord(n, capacity=4, keep=keep)
    if view is not None:
        rec.sinks.append(view.feed_block)
    for k in range(ts["t_s"].size):
        rec.add(
            ts["t_s"][k],
            ts["t_s"][k] + 0.25,
            ts["radius_error_m"][k],
            ts["pos_form_m"][k],
            ts["centre_ned_m"][k],
            ages[k],
        )
    record = StationRecord(
        t_s=rec.t_form_s,
        station_s=rec.station_s,
        pos_form_m=rec.rel_pos_m,
        centre_ned_m=rec.centre_ned_m,
        radius_error_m=rec.radius_error_m,
        speedup=1.0,
        station_run_s=float(ts["t_s"][-1]),
        formation_epoch_s=0.0,
        link={
            "achieved_guidance_rate_hz": rec.achieved_rate_hz(),
            "report_age_at_use_s": rec.ages_summary(["A", "B", "C"]),
        },
        target_rho_m=view.targets if view is not None else (),
        rows_flushed=rec.flushed,
    )
    return rec, record


def test_a_small_ring_gives_the_figures_of_every_row(paper_run, paper_config):
    full = paper_run.timeseries
    every = 2  # the station updates at half the loop's rate; the rows outside the schedule too
    ts = {k: full[k][::every] for k in ("t_s", "radius_error_m", "pos_form_m", "centre_ned_m")}
    rng = np.random.default_rng(5)
    ages = rng.exponential(0.05, size=ts["radius_error_m"].shape)
    ages[:3, 1] = np.inf  # no report yet
    targets = shape_targets([v.offset_m for v in paper_config.vehicles], paper_config.phases)

    small_view = StationView(paper_config, targets)
    small, small_rec = _fly(ts, paper_config, 16, small_view, ages)
    big_view = StationView(paper_config, targets)
    big, big_rec = _fly(ts, paper_config, None, big_view, ages)
    assert small.flushed > 0.9 * ts["t_s"].size and big.flushed == 0
    assert small.nbytes < 16 * 8 * (2 + 3 + 5 * 3) + 1  # the ring, whatever the run's length

    a = summarise_station_view(paper_config, small_rec, view=small_view)
    b = summarise_station_view(paper_config, big_rec, view=big_view)
    assert "rows_missing_from_summary" not in a
    for key in ("phases", "min_separation_m", "min_separation_at_s", "min_separation_pair", "checks", "link"):
        assert a[key] == b[key], key

    # and those of the array code over every row (what the summary computed before the ring)
    names = ["A", "B", "C"]
    keep = (ts["t_s"] >= -1e-9) & (ts["t_s"] <= paper_config.duration_s + 1e-9)
    t, err, rel = ts["t_s"][keep], ts["radius_error_m"][keep], ts["pos_form_m"][keep]
    idx = np.array([paper_config.phase_index_at(x) for x in t])
    shape = shape_series(paper_config.phases, idx, rel, targets)
    period = 1.0 / paper_config.guidance_rate_hz
    ref = phase_table(paper_config.phases, t, err, rel, names, paper_config.duration_s, 2 * period, shape)
    assert a["phases"] == ref
    assert {k: a[k] for k in ("min_separation_m", "min_separation_at_s", "min_separation_pair")} == (
        _min_separation(rel, t)
    )
    assert small.achieved_rate_hz() == achieved_rate_hz(ts["t_s"] + 0.25)
    ages_fig = small.ages_summary(names)
    assert ages_fig["all"] == quantiles_s(ages.ravel())
    assert all(ages_fig[nm] == quantiles_s(ages[:, i]) for i, nm in enumerate(names))
    assert any(ph["settle_s"] not in (None, 0.0) for ph in a["phases"])  # the settle rule was exercised


def test_a_record_that_dropped_rows_without_a_view_says_so(paper_run, paper_config):
    ts = {k: paper_run.timeseries[k][:200] for k in ("t_s", "radius_error_m", "pos_form_m", "centre_ned_m")}
    rec, record = _fly(ts, paper_config, 16, None, np.zeros(ts["radius_error_m"].shape))
    assert summarise_station_view(paper_config, record)["rows_missing_from_summary"] == rec.flushed
