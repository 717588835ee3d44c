"""The replay's sans-IO core (``hil/replay.py``) on a run folder a short lockstep run wrote:
the messages it makes are the live view's (same keys, the run's own figures at their times),
the tlog alone gives the same positions as the time series, every received MAVLink message is
carried once, and the clock plays, seeks, pauses, changes speed and stops at the end. Bad run
folders are one-line errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from gcs.realtime_station import RealtimeParams, RealtimeStation, open_ports
from gcs.tlog import read_tlog
from gcs.web import update_message
from hil.replay import HOLD_REPEAT_S, MAX_PAGE_RATE_HZ, Replay, ReplayError, hello_of, load_run, update_of
from tests.support.run_folder import CHANGES_S, DURATION_S, lockstep_run_folder


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return lockstep_run_folder(tmp_path_factory.mktemp("replay"))


@pytest.fixture(scope="module")
def run(folder):
    return load_run(folder)


@pytest.fixture(scope="module")
def run_tlog_only(folder, tmp_path_factory):
    """The same folder as a bench leaves it: summary.json and telemetry.tlog, no time series."""
    copy = tmp_path_factory.mktemp("bench-like") / "run"
    shutil.copytree(folder, copy)
    (copy / "timeseries.npz").unlink()
    (copy / "timeseries.csv").unlink()
    return load_run(copy)


def _live_update(run, tmp_path):
    cfg = run.station
    ports = open_ports(cfg, {v.name: "udpin:127.0.0.1:0" for v in cfg.vehicles})
    st = RealtimeStation(cfg, ports, RealtimeParams(status_every_s=0.0), tmp_path, stream=None)
    try:
        rel = np.array([[6.0, 1.0, 0.0], [-3.0, 4.0, -0.5], [-2.0, -5.0, 0.5]])
        centre = st.station.centre_at(1.0)
        st.station.report_all(1.0, centre + rel, np.tile([12.5, 0.0, 0.0], (3, 1)))
        return update_message(st, st.station.guidance(1.0), 1.0, 1)
    finally:
        st.tlog.close()
        st.close()


def test_an_update_has_the_live_messages_keys(run, tmp_path):
    live = _live_update(run, tmp_path)
    got = update_of(run, 10, 1, 0.0, None, {"t_s": 0.2})
    assert set(got) - {"replay"} == set(live)
    assert set(got["vehicles"][0]) == set(live["vehicles"][0])
    assert set(got["link"]) == set(live["link"])
    hello = hello_of(run, 2.0)
    assert hello["type"] == "hello" and [v["name"] for v in hello["vehicles"]] == ["A", "B", "C"]
    assert [p["start_s"] for p in hello["phases"]] == [0.0, *CHANGES_S]
    assert hello["replay"]["start_s"] == 0.0 and hello["replay"]["end_s"] == pytest.approx(DURATION_S)
    assert hello["replay"]["speed"] == 2.0 and hello["replay"]["source"] == "timeseries"
    json.dumps(got | {"mavlink": []}, allow_nan=False)  # the rest is plain JSON, no NaN


def test_updates_are_the_runs_records_at_their_times(run, folder):
    with np.load(folder / "timeseries.npz") as z:
        ts = {k: z[k] for k in ("t_s", "radius_error_m", "pos_ned_m", "phase_index")}
    assert len(run) == int(DURATION_S * run.station.guidance_rate_hz) + 1
    for k in (0, 50, 99, 100, 101, 250, len(run) - 1):
        msg = update_of(run, k, k + 1, 0.0, None, {})
        t = msg["station_s"]
        assert t == pytest.approx(k / run.station.guidance_rate_hz)
        j = int(np.searchsorted(ts["t_s"], t + 1e-9, side="right")) - 1
        assert msg["phase"] == ts["phase_index"][j] == sum(t >= c - 1e-9 for c in CHANGES_S)
        for i, v in enumerate(msg["vehicles"]):
            assert v["rho_err_m"] == pytest.approx(ts["radius_error_m"][j, i])
            assert v["ned_m"] == pytest.approx(list(ts["pos_ned_m"][j, i]))
            assert v["link"] == "LIVE"
            if t >= 1.0:  # the heartbeat after the switch to the station's setpoints
                assert v["mode"] == "GUIDED"
        assert msg["link"]["min_separation_m"] == pytest.approx(
            np.min(
                np.linalg.norm(
                    ts["pos_ned_m"][: j + 1, [0, 0, 1]] - ts["pos_ned_m"][: j + 1, [1, 2, 2]], axis=-1
                )
            ),
            abs=0.05,  # the least so far over the updates (50 Hz) against every loop step (100 Hz)
        )
        nxt = [c for c in CHANGES_S if c > t + 1e-9]
        assert (msg["next_change"] is None) == (not nxt)
        if nxt:
            assert msg["next_change"]["at_s"] == nxt[0] and msg["next_change"]["in_s"] == pytest.approx(
                nxt[0] - t
            )


def test_the_tlog_alone_gives_the_same_formation(run, run_tlog_only):
    """A bench folder has no time series: the positions come from the received reports
    (1e-7 deg, dead-reckoned), the errors computed from them as the station does."""
    assert run_tlog_only.source_kind == "tlog"
    assert np.array_equal(run.times_s, run_tlog_only.times_s)
    assert np.array_equal(run.phase, run_tlog_only.phase)
    assert np.nanmax(np.abs(run.centre - run_tlog_only.centre)) < 1e-9
    assert np.nanmax(np.abs(run.ned - run_tlog_only.ned)) < 0.02
    assert np.nanmax(np.abs(run.rel - run_tlog_only.rel)) < 0.02
    assert np.nanmax(np.abs(run.rho_err - run_tlog_only.rho_err)) < 0.02
    assert np.nanmax(np.abs(run.shape_err - run_tlog_only.shape_err)) < 0.02
    # the commands as sent: the time series holds the command in force at each loop step
    assert np.nanmedian(np.abs(run.U - run_tlog_only.U)) < 0.2
    assert np.isfinite(run_tlog_only.psi_deg).all()


def test_every_received_message_is_carried_once_when_played_through(run, folder):
    received = [
        f
        for _t, f in read_tlog((folder / "telemetry.tlog").read_bytes())
        if f[5 if f[0] == 0xFD else 3] != 255
    ]
    got = []
    for k in range(len(run)):
        got += update_of(run, k, k + 1, 0.0, k - 1, {})["mavlink"]
    assert len(got) == len(received) > 0
    assert {m.get_srcSystem() for m in got} == {1, 2, 3}
    assert {m.get_type() for m in got} >= {"GLOBAL_POSITION_INT", "HEARTBEAT"}
    assert "SET_ATTITUDE_TARGET" not in {m.get_type() for m in got}  # sent by the station, not received


def test_the_clock_plays_at_its_speed_and_thins_to_the_page_rate(run):
    rp = Replay(run, speed=2.0, wall0=100.0)
    first = rp.poll(100.0)
    assert len(first) == 1 and first[0]["station_s"] == 0.0 and first[0]["replay"]["cut"] is True
    assert rp.poll(100.001) == []  # nothing new, and closer than the page rate allows
    sent = [first[0]]
    wall = 100.0
    while wall < 101.0:
        wall = max(rp.next_wake(wall), wall + 1e-4)
        sent += rp.poll(wall)
    assert sent[-1]["station_s"] == pytest.approx(2.0, abs=0.05)  # 1 wall second at x2
    gaps = np.diff([m["station_s"] for m in sent])
    assert (gaps > 0).all() and all(m["replay"]["cut"] is False for m in sent[1:])
    # at x2 a 50 Hz run would be 100 updates a wall second: thinned to the page rate
    assert len(sent) <= MAX_PAGE_RATE_HZ * 1.0 / 0.75 + 2
    assert [m["seq"] for m in sent] == list(range(1, len(sent) + 1))


def test_seek_pause_play_and_speed(run):
    rp = Replay(run, speed=1.0, wall0=0.0)
    rp.poll(0.0)
    assert rp.control({"type": "seek", "t_s": 4.5}, 0.1)
    (m,) = rp.poll(0.1)
    assert m["station_s"] == pytest.approx(4.5) and m["replay"]["cut"] is True and m["phase"] == 2
    assert len(m["mavlink"]) <= 8  # only the last update's interval, not the span skipped
    assert rp.control({"type": "pause"}, 0.2)
    (m,) = rp.poll(0.2)
    assert m["replay"]["paused"] is True and m["station_s"] == pytest.approx(4.6)
    assert rp.poll(0.2 + HOLD_REPEAT_S / 2) == [] and rp.time_s(5.0) == pytest.approx(4.6)
    (again,) = rp.poll(0.2 + HOLD_REPEAT_S)  # the frame in view, repeated for a page that opens now
    assert again["station_s"] == m["station_s"] and again["mavlink"] == []
    assert rp.control({"type": "seek", "t_s": 1.0}, 1.0)  # a seek while paused shows at once
    (m,) = rp.poll(1.0)
    assert m["station_s"] == pytest.approx(1.0) and m["replay"]["paused"] is True and m["phase"] == 0
    assert rp.control({"type": "speed", "speed": 4.0}, 1.0) and rp.control({"type": "play"}, 1.0)
    assert rp.time_s(1.25) == pytest.approx(2.0)
    assert rp.control({"type": "seek", "t_s": -5}, 2.0) and rp.time_s(2.0) == 0.0  # clipped to the run
    for bad in (
        {"type": "seek"},
        {"type": "speed", "speed": 0},
        {"type": "speed", "speed": "x"},
        {"type": "jump"},
        {},
    ):
        assert rp.control(bad, 2.0) is False
    assert rp.speed == 4.0


def test_the_end_pauses_there_and_play_starts_again(run):
    rp = Replay(run, speed=100.0, wall0=0.0)
    wall, last = 0.0, None
    while not rp.finished and wall < 5.0:
        for m in rp.poll(wall):
            last = m
        wall = max(rp.next_wake(wall), wall + 1e-3)
    assert rp.finished and rp.paused and last["station_s"] == pytest.approx(DURATION_S)
    assert last["replay"]["paused"] is True
    rp.play(wall)
    assert not rp.finished and rp.time_s(wall) == 0.0


def test_bad_run_folders_are_one_line(folder, tmp_path):
    cases = []
    with pytest.raises(ReplayError, match="no such folder") as e:
        load_run(tmp_path / "nowhere")
    cases.append(e)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ReplayError, match="no telemetry.tlog") as e:
        load_run(empty)
    cases.append(e)
    no_summary = tmp_path / "no-summary"
    no_summary.mkdir()
    shutil.copy(folder / "telemetry.tlog", no_summary)
    with pytest.raises(ReplayError, match="no summary.json") as e:
        load_run(no_summary)
    cases.append(e)
    moved = tmp_path / "moved"
    moved.mkdir()
    shutil.copy(folder / "telemetry.tlog", moved)
    summary = json.loads((folder / "summary.json").read_text())
    (moved / "summary.json").write_text(json.dumps(summary | {"source": str(tmp_path / "gone.toml")}))
    with pytest.raises(ReplayError, match="pass --fleet FILE") as e:
        load_run(moved)
    cases.append(e)
    assert load_run(moved, fleet_file=summary["source"]).source_kind == "tlog"
    empty_tlog = tmp_path / "empty-tlog"
    empty_tlog.mkdir()
    shutil.copy(folder / "summary.json", empty_tlog)
    (empty_tlog / "telemetry.tlog").write_bytes(b"")
    with pytest.raises(ReplayError, match="holds no frame") as e:
        load_run(empty_tlog)
    cases.append(e)
    assert all("\n" not in str(c.value) for c in cases)
