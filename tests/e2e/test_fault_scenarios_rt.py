"""Scripted faults in real time (those that need real processes and the wall clock), real processes on
loopback UDP at 2x real time.

- **A 5 s radio outage**, on the bench (``gcs --fleet F``: link-emu and firmware-model spawned,
  all on one epoch): the fleet's ``[[fault]] radio_outage`` is flown by link-emu in fleet time;
  every vehicle fails safe once (2 s after its last setpoint) and is guided again after it, as
  in lockstep; the true minimum separation stays above the safety distance.
- **A vehicle process killed and restarted**: ``gcs --listen`` and ``firmware-model
  --connect``; the vehicles' process is SIGKILLed mid-flight and started again with
  ``--in-flight-at T`` (the airframes fly on where the formation is, the autopilots reboot: a
  clock back at 0, CRUISE, a new UDP port). The station tells the reboot from a forgery, binds
  the vehicles' new address once the old one has been silent, asks for GUIDED again, and flies
  them back into the ring.
- **The station killed and restarted**: the same two programs; ``gcs`` is SIGKILLed; the
  vehicles fail safe within their timeout; a new ``gcs`` on the same port re-acquires them,
  switches them back to GUIDED, and the ring re-forms.
"""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs.tlog import read_tlog
from hil.compose import vehicle_facts
from hil.fleet import parse_fleet
from hil.preflight_check import safety_distance_m
from tests.e2e.procs import Lines, read_lines
from tests.fleet_toml import dump_fleet

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
GCS = str(BIN / "gcs")
FIRMWARE = str(BIN / "firmware-model")
SPEEDUP = 2.0
RING_TOL_M = 1.0  # the paper scenario's ring check (hil/summary.py)
T_FORM = re.compile(r"t_form\s+(-?[0-9.]+)")


def _write_fleet(tmp_path: Path, example: str, **changes) -> Path:
    data = tomllib.loads((ROOT / "examples" / example).read_text())
    for table, values in changes.items():
        if isinstance(values, list) or values is None:
            if values is None:
                data.pop(table, None)
            else:
                data[table] = values
        else:
            data.setdefault(table, {}).update(values)
    path = tmp_path / f"{Path(example).stem}-faults.toml"
    path.write_text(dump_fleet(data))
    parse_fleet(tomllib.loads(path.read_text()), str(path))  # the file says what we meant
    return path


# -- a 5 s radio outage on the bench ---------------------------------------------------------------
OUTAGE = (14.0, 5.0)


@pytest.fixture(scope="module")
def outage_bench(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("outage-rt")
    fleet = _write_fleet(
        tmp,
        "paper-radio.toml",
        fleet={"duration_s": 30.0},
        schedule=None,
        fault=[{"kind": "radio_outage", "at_s": OUTAGE[0], "duration_s": OUTAGE[1]}],
    )
    out = tmp / "out"
    proc = subprocess.run(
        [GCS, "--fleet", str(fleet), "--speedup", repr(SPEEDUP), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp,
    )
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return fleet, proc, summary


def test_the_bench_flies_the_outage_and_exits_cleanly(outage_bench):
    _fleet, proc, s = outage_bench
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert s is not None and s["bench"]["radio"]
    radios = s["link"]["radio"]["radios"]
    assert sum(r["drops"]["outage"] for r in radios.values()) > 0


def test_every_vehicle_fails_safe_once_and_is_guided_again(outage_bench):
    _fleet, _proc, s = outage_bench
    for name, c in s["link"]["vehicles"].items():
        assert c["failsafe_engaged"] == 1, (name, c)
        assert c["failsafe_cleared"] == 1, (name, c)
    for name, v in s["link"]["ground"]["vehicles"].items():
        states = [b for _t, _a, _e, b in v["transitions"]]
        assert "STALE" in states or "FAILSAFE" in states, (name, states)
        assert states[-1] == "LIVE" and v["guided_now"], (name, states)


def test_the_outage_keeps_the_fleet_clear(outage_bench):
    fleet, _proc, s = outage_bench
    cfg = parse_fleet(tomllib.loads(fleet.read_text()), str(fleet))
    assert s["true_min_separation_m"] >= safety_distance_m(vehicle_facts(cfg))[0]
    assert s["phases"][0]["complete"]


# -- the two-program station: a vehicle process or the station killed and restarted ---------------
def _ring_fleet(tmp: Path, duration_s: float) -> Path:
    """The paper's 5 m ring alone (ideal avionics, no radio), ``duration_s`` long."""
    return _write_fleet(tmp, "paper-ideal.toml", fleet={"duration_s": duration_s}, schedule=None)


def _last_t_form(lines: Lines) -> float:
    return _t_form_line(lines)[0]


def _t_form_line(lines: Lines) -> tuple[float, float]:
    """The station's latest formation time printed, and the wall time it was read."""
    with lines._cond:
        for line, t in zip(reversed(lines.lines), reversed(lines.times)):
            if line and (m := T_FORM.search(line)):
                return float(m.group(1)), t
    return -1.0, time.monotonic()


def _wait_t_form(lines: Lines, t_form: float, timeout_s: float) -> float:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        t = _last_t_form(lines)
        if t >= t_form:
            return t
        time.sleep(0.1)
    raise AssertionError(f"formation time never reached {t_form} s; stdout: {lines.all(1)[-2000:]}")


VEHICLE_STATE = re.compile(r"\| (\w+)\(\d+\) (\w+)\s+(\w+)")


def _wait_flying(lines: Lines, n: int, t_form: float, flown_s: float, timeout_s: float) -> float:
    """Wait until the station's formation time is at least ``t_form`` and its status lines
    have shown all ``n`` vehicles LIVE and GUIDED for ``flown_s`` of formation time: on a
    loaded machine the vehicles' process can start seconds after the station, whose clock
    runs from its own start. Returns the formation time then."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        since = _guided_since(lines)
        if len(since) == n and max(since.values()) < math.inf:
            now = _last_t_form(lines)
            if now >= max(t_form, max(since.values()) + flown_s):
                return now
        time.sleep(0.1)
    raise AssertionError(
        f"the vehicles were not all flown in GUIDED by t_form {t_form} s; stdout: {lines.all(1)[-2000:]}"
    )


def _guided_since(lines: Lines) -> dict[str, float]:
    """For each vehicle in the station's lines, the formation time from which they show it LIVE
    and GUIDED without a break (inf: its latest line does not)."""
    since: dict[str, float] = {}
    with lines._cond:
        for line in lines.lines:
            if line and (m := VEHICLE_STATE.search(line)) and (t := T_FORM.search(line)):
                name, flying = m.group(1), m.group(2) == "LIVE" and m.group(3) == "GUIDED"
                since[name] = min(since.get(name, math.inf), float(t.group(1))) if flying else math.inf
    return since


def _reap(procs, lines=()) -> None:
    """Kill what still runs, let the stdout readers finish, and close every pipe (a failing
    fixture must not leave open pipes behind: they are ResourceWarnings, i.e. errors, in
    whichever test runs next)."""
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait(10)
    for ln in lines:
        if ln is not None:
            ln.all()
    for p in procs:
        for f in () if p is None else (p.stdin, p.stdout, p.stderr):
            if f is not None and not f.closed:
                f.close()


def _firmware(fleet: Path, port: str, *extra, stdin: bool = False) -> subprocess.Popen:
    return subprocess.Popen(
        [
            FIRMWARE,
            "--fleet",
            str(fleet),
            "--connect",
            f"udpout:127.0.0.1:{port}",
            "--speedup",
            repr(SPEEDUP),
            *extra,
        ],
        stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
        stdout=subprocess.PIPE if stdin else subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _station(fleet: Path, listen: str, duration_s: float, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            GCS,
            "--fleet",
            str(fleet),
            "--listen",
            listen,
            "--speedup",
            repr(SPEEDUP),
            "--duration",
            repr(duration_s),
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(proc: subprocess.Popen, timeout_s: float = 60.0) -> str:
    try:
        _out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        _out, err = proc.communicate(timeout=10)
    return err or ""


def _fm_summary(stderr: str) -> dict:
    return json.loads(stderr.split("firmware-model: summary ", 1)[1].splitlines()[0])


KILL_AT_S = 6.0  # formation time: not before this...
FLOWN_S = 4.0  # ...and not before all vehicles have flown this long in GUIDED (formation seconds)
RESTART_LEAD_S = 22.0  # wall seconds from launching the new firmware-model to its start (the old
# one flies meanwhile: a longer lead costs no wall time, the run's length is RING_S)
SILENCE_S = 2.0  # wall seconds between the kill of the old process and the start of the new
RING_S = 80.0  # the ring phase: the new process starts near 50 s and has the rest to re-form it


@pytest.fixture(scope="module")
def vehicle_restart(tmp_path_factory):
    """The new process is launched while the old one still flies and waits on stdin for its
    start: its start-up (imports and JIT warm-up; over 10 s on a loaded machine) costs no
    silence. The old one is SIGKILLed SILENCE_S before that start. (Measured on the shared 2-core
    machine at a load average of 8: the start-up took 10.6 s alone and more than 12 s beside the
    station and the old process.)"""
    tmp = tmp_path_factory.mktemp("vehicle-restart")
    fleet = _ring_fleet(tmp, RING_S)
    out = tmp / "out"
    gcs = _station(fleet, "udpin:127.0.0.1:0", 200.0, out)
    lines = Lines(gcs)
    first = second = None
    try:
        port = lines.first(3, 60)[0].rsplit(":", 1)[1]
        first = _firmware(fleet, port)
        _wait_flying(lines, 3, KILL_AT_S, FLOWN_S, 120)
        # the new process flies from a wall time chosen ahead (past its start-up), where the
        # formation is then: the station's formation time, extrapolated from its last line
        t_form, read_at = _t_form_line(lines)
        start = time.monotonic() + RESTART_LEAD_S
        rejoin_at = t_form + (start - read_at) * SPEEDUP
        second = _firmware(fleet, port, "--in-flight-at", f"{rejoin_at:.3f}", "--start-on-stdin", stdin=True)
        read_lines(second, 3, 60)  # its endpoint lines: warmed up
        kill_at = start - SILENCE_S
        assert time.monotonic() < kill_at, (
            f"the new firmware-model took longer than {RESTART_LEAD_S - SILENCE_S} s to start"
        )
        time.sleep(kill_at - time.monotonic())
        killed_at = _last_t_form(lines)
        first.kill()
        first_err = _finish(first, 10)
        second.stdin.write(f"start {start!r}\n")
        second.stdin.flush()
        _wait_t_form(lines, RING_S + 1.0, 90)  # past the phase end: the phase is complete
        gcs.send_signal(signal.SIGINT)
        gcs_err = _finish(gcs)
        second.send_signal(signal.SIGINT)
        second_err = _finish(second)
    finally:
        _reap([gcs, first, second], [lines])
        stdout = lines.all()
    summary = json.loads((out / "summary.json").read_text())
    return {
        "summary": summary,
        "stdout": stdout,
        "gcs_rc": gcs.returncode,
        "gcs_err": gcs_err,
        "first_err": first_err,
        "second": _fm_summary(second_err),
        "killed_at": killed_at,
        "fleet": fleet,
    }


def test_the_restarted_vehicles_are_reacquired_and_guided_again(vehicle_restart):
    s = vehicle_restart["summary"]
    assert vehicle_restart["gcs_rc"] == 130, vehicle_restart["gcs_err"][-2000:]
    g = s["link"]["ground"]
    for name, v in g["vehicles"].items():
        assert v["new_timelines"] == 1, (name, v["new_timelines"])  # the reboot, told from a forgery
        assert v["guided_now"] and v["link_state"] == "LIVE", name
        assert v["mode_acks"].get("MAV_RESULT_ACCEPTED", 0) == 2, (name, v["mode_acks"])  # once per boot
    assert g["alarm_counts"].get("reboot", 0) >= 3
    assert g["alarm_counts"].get("rebind", 0) >= 1  # the new process's port, bound after the old fell silent
    for c in vehicle_restart["second"]["counters"]:
        assert c["setpoints_applied"] > 100, c  # the new process is flown by the station


def test_the_restarted_vehicles_fly_back_into_the_ring(vehicle_restart):
    ph = vehicle_restart["summary"]["phases"][0]
    assert ph["complete"] and ph["max_abs_radius_error_m_at_end"] < RING_TOL_M, ph


STATION_RING_S = 70.0  # long enough for a new station slow to start (a loaded machine: over 10 s) to
# take the vehicles back from their failsafe and re-form the ring


@pytest.fixture(scope="module")
def station_restart(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("station-restart")
    fleet = _ring_fleet(tmp, STATION_RING_S)
    first_out, second_out = tmp / "first", tmp / "second"
    gcs1 = _station(fleet, "udpin:127.0.0.1:0", 200.0, first_out)
    lines1 = Lines(gcs1)
    fm = gcs2 = lines2 = None
    try:
        port = lines1.first(3, 60)[0].rsplit(":", 1)[1]
        fm = _firmware(fleet, port, "--duration", repr(STATION_RING_S - 1.0))
        _wait_flying(lines1, 3, KILL_AT_S, FLOWN_S, 120)
        gcs1.kill()
        _finish(gcs1, 10)
        time.sleep(3.0 / SPEEDUP)  # 3 s without a station: past the vehicles' 2 s failsafe timeout
        gcs2 = _station(fleet, f"udpin:127.0.0.1:{port}", 200.0, second_out)
        lines2 = Lines(gcs2)
        lines2.first(3, 60)
        fm_err = _finish(fm, 90)
        time.sleep(2.0 / SPEEDUP)
        gcs2.send_signal(signal.SIGINT)
        gcs2_err = _finish(gcs2)
    finally:
        _reap([gcs1, fm, gcs2], [lines1, lines2])
        stdout2 = lines2.all() if lines2 is not None else ""
    return {
        "fm": _fm_summary(fm_err),
        "fm_rc": fm.returncode,
        "summary": json.loads((second_out / "summary.json").read_text()),
        "gcs2_rc": gcs2.returncode,
        "gcs2_err": gcs2_err,
        "stdout": stdout2,
        "first_out": first_out,
        "fleet": fleet,
    }


def test_the_vehicles_fail_safe_when_the_station_dies(station_restart):
    assert station_restart["fm_rc"] == 0
    for c in station_restart["fm"]["counters"]:
        assert c["failsafe_engaged"] == 1, c
        assert c["failsafe_cleared"] == 1, c  # a setpoint of the new station ended it


def test_the_new_station_takes_the_vehicles_back_into_the_ring(station_restart):
    s = station_restart["summary"]
    assert station_restart["gcs2_rc"] == 130, station_restart["gcs2_err"][-2000:]
    for name, v in s["link"]["ground"]["vehicles"].items():
        assert v["engaged_guided_at_s"] is not None, name
        assert v["setpoints_sent"] > 100, name
    # the vehicles' clock is the formation's: the new station resumes the schedule where it is
    assert s["phases"][0]["complete"]
    assert s["phases"][0]["max_abs_radius_error_m_at_end"] < RING_TOL_M, s["phases"][0]


def test_the_killed_stations_tlog_is_whole_and_readable(station_restart):
    """SIGKILL leaves no partial record (the tlog is flushed per record) and no summary.json
    (written atomically, at the end); pymavlink reads the tlog as mavlogdump would."""
    first = station_restart["first_out"]
    assert not (first / "summary.json").exists()
    data = (first / "telemetry.tlog").read_bytes()
    records = read_tlog(data)
    assert len(records) > 100 and records.partial_tail_bytes == 0
    conn = mavutil.mavlink_connection(str(first / "telemetry.tlog"))
    kinds = set()
    try:
        while (m := conn.recv_match()) is not None:
            assert m.get_type() != "BAD_DATA"
            kinds.add(m.get_type())
    finally:
        conn.close()
    assert {"HEARTBEAT", "GLOBAL_POSITION_INT", "SET_ATTITUDE_TARGET"} <= kinds


def test_no_command_was_corrupted_and_the_fleet_kept_clear(station_restart, vehicle_restart):
    for run, counters in (
        (station_restart, station_restart["fm"]["counters"]),
        (vehicle_restart, vehicle_restart["second"]["counters"]),
    ):
        for c in counters:
            assert c["crc_errors"] == c["bad_setpoints"] == c["other_sysid"] == 0, c
        cfg = parse_fleet(tomllib.loads(run["fleet"].read_text()), str(run["fleet"]))
        assert run["summary"]["min_separation_m"] >= safety_distance_m(vehicle_facts(cfg))[0]
