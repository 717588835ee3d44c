"""``--check`` on a real-time run fails what the run did not fly (``hil.summary.flight_failures``):
an unheard vehicle, no guidance update, a phase the run should have reached; a complete run
has none."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.realtime_station import StationRecord
from hil.fleet import load_fleet
from hil.summary import flight_failures, summarise_station_view


@pytest.fixture(scope="module")
def paper_config(repo_root):
    return load_fleet(repo_root / "examples" / "paper-ideal.toml")


def _record(ts, rows, updates) -> StationRecord:
    return StationRecord(
        t_s=ts["t_s"][rows],
        station_s=ts["t_s"][rows],
        pos_form_m=ts["pos_form_m"][rows],
        centre_ned_m=ts["centre_ned_m"][rows],
        radius_error_m=ts["radius_error_m"][rows],
        speedup=1.0,
        station_run_s=float(ts["t_s"][-1]),
        formation_epoch_s=0.0,
        link={"guidance_updates": updates},
    )


def test_a_complete_run_has_no_flight_failure(paper_run, paper_config):
    ts = paper_run.timeseries
    rows = np.arange(ts["t_s"].size)
    summary = summarise_station_view(paper_config, _record(ts, rows, rows.size))
    assert flight_failures(paper_config, summary, []) == []


def test_a_run_that_flew_no_formation_fails_each_missing_thing(paper_run, paper_config):
    ts = paper_run.timeseries
    summary = summarise_station_view(paper_config, _record(ts, np.arange(0), 0))
    assert summary["phases"] == [] and all(c["pass"] for c in summary["checks"])  # what --check saw
    failed = flight_failures(paper_config, summary, ["A"])
    names = [c["name"] for c in failed]
    assert names[0] == "vehicle A heard (a position report)" and names[1] == "guidance updates > 0"
    assert [n.split(" (")[0] for n in names[2:]] == [f"phase {k}" for k in range(len(paper_config.phases))]
    assert not any(c["pass"] for c in failed)


def test_a_phase_the_run_stopped_before_is_not_required(paper_run, paper_config):
    ts = paper_run.timeseries
    second = paper_config.phases[1].start_s
    rows = np.flatnonzero(ts["t_s"] < second - 0.5)
    rec = _record(ts, rows, rows.size)
    rec.station_run_s = second - 0.5
    summary = summarise_station_view(paper_config, rec)
    assert flight_failures(paper_config, summary, []) == []
    rec.station_run_s = paper_config.duration_s  # ran on, but no sample of the later phases
    summary = summarise_station_view(paper_config, rec)
    assert [c["name"].split(" (")[0] for c in flight_failures(paper_config, summary, [])] == [
        f"phase {k}" for k in range(1, len(paper_config.phases))
    ]
