"""Three ArduPlane SITL planes flown by one command (examples/arduplane-sitl.toml, README
"ArduPlane SITL"): cold SITL processes to the formation with --takeoff, exit 0, no process
left behind. Needs the SITL binary (ARDUPLANE_SITL): ArduPilot is built outside this
repository, so without it the test skips and says why."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import psutil
import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]
BINARY = os.environ.get("ARDUPLANE_SITL")


def _sitl_processes(binary: str) -> list[int]:
    out = []
    for p in psutil.process_iter(["pid", "exe"]):
        try:
            if p.info["exe"] and Path(p.info["exe"]).resolve() == Path(binary).resolve():
                out.append(p.info["pid"])
        except (psutil.Error, OSError):
            pass
    return out


def test_sitl_without_a_binary_is_refused_before_anything_starts(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "ARDUPLANE_SITL"}
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.gcs", "--fleet", str(ROOT / "examples/arduplane-sitl.toml")]
        + ["--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert 'argument --sitl: the fleet has autopilot = "arduplane-sitl" vehicles' in proc.stderr
    assert not (tmp_path / "out" / "summary.json").exists()


def test_lockstep_refuses_a_sitl_fleet_it_has_no_model_of(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.gcs", "--fleet", str(ROOT / "examples/arduplane-sitl.toml")]
        + ["--lockstep", "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert "--lockstep: A, B, C are ArduPlane SITL" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_the_sitl_path_with_a_stand_in_binary(tmp_path):
    """The bench's SITL path end to end with tests/support/fake_arduplane.py in place of the
    binary: three processes on their own ports and sysids, the bring-up with --takeoff, the
    engagement, the formation, SIM_STATE as the truth, every process stopped at the end."""
    fake = tmp_path / "arduplane"
    fake.write_text(f'#!/bin/sh\nexec {sys.executable} {ROOT / "tests/support/fake_arduplane.py"} "$@"\n')
    fake.chmod(0o755)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.gcs", "--fleet", str(ROOT / "examples/arduplane-sitl.toml")]
        + ["--takeoff", "--sitl", str(fake), "--out", str(out), "--duration", "8"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    kids = set()
    while proc.poll() is None:  # the stand-ins it started, seen while they run
        try:
            kids |= {k.pid for k in psutil.Process(proc.pid).children(recursive=True)}
        except psutil.Error:
            pass
        try:
            proc.wait(timeout=0.5)
        except subprocess.TimeoutExpired:
            pass
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stdout[-3000:] + stderr[-2000:]
    assert "bring-up: A READY, B READY, C READY" in stdout
    assert "engaged: formation time 0 now" in stdout and "mode_lost" not in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["true_min_separation_m"] > 10.0  # SIM_STATE reached the monitor (holds 200 m apart)
    assert summary["true_min_separation_pair"] is not None
    assert summary["view_separation"]["view_separation_alarms"] == 0
    rows = (out / "sitl_truth.csv").read_text().splitlines()
    assert rows[0] == "station_s,sysid,north_m,east_m,down_m,roll_rad" and len(rows) > 3 * 8 * 3
    assert {r.split(",")[1] for r in rows[1:]} == {"1", "2", "3"}
    assert len(kids) >= 3 and not [
        k for k in kids if psutil.pid_exists(k) and psutil.Process(k).status() != "zombie"
    ]


def test_the_sitl_path_through_the_radio_with_a_stand_in_binary(tmp_path):
    """examples/arduplane-sitl-radio.toml with the stand-in: each plane's SERIAL0 a UDP client
    of link-emu, the bring-up and SIM_STATE on SERIAL1; SERIAL0's default stream zeroed in the
    bring-up and what it sent before the start dropped (not one SERVO_OUTPUT_RAW reaches the
    station); each plane polled in its slot and answering; the course commands taken."""
    from pymavlink import mavutil

    fake = tmp_path / "arduplane"
    fake.write_text(f'#!/bin/sh\nexec {sys.executable} {ROOT / "tests/support/fake_arduplane.py"} "$@"\n')
    fake.chmod(0o755)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.gcs", "--fleet", str(ROOT / "examples/arduplane-sitl-radio.toml")]
        + ["--takeoff", "--sitl", str(fake), "--out", str(out), "--duration", "24", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["link"]["radio"]["channel"]["transmissions"] > 0  # through link-emu
    ground = summary["link"]["ground"]
    polls = ground["report_polls"]
    assert set(polls) == {"A", "B", "C"} and min(polls.values()) >= 8  # 0.5 Hz for 24 s
    for name, v in ground["vehicles"].items():
        assert v["rx_frames_by_type"].get("GLOBAL_POSITION_INT", 0) >= 0.6 * polls[name], name
    types = Counter()
    conn = mavutil.mavlink_connection(str(out / "telemetry.tlog"))
    try:
        while (m := conn.recv_match()) is not None:
            types[(m.get_type(), getattr(m, "command", None))] += 1
    finally:
        conn.close()  # else its file is closed by the collector, in whichever test runs then
    assert not [k for k in types if k[0] == "SERVO_OUTPUT_RAW"]
    assert types[("COMMAND_INT", 43002)] >= 3 and types[("COMMAND_LONG", 512)] >= 24
    # each plane asked for its heartbeat every 2 s, in its slot: again when unanswered or when a
    # heartbeat came out of phase with its report (re-phased: counted in the summary)
    rephased = ground["heartbeats_rephased"]  # out-of-phase heartbeats seen (one re-ask may answer several)
    assert set(rephased) == {"A", "B", "C"}
    assert types[("COMMAND_LONG", 511)] >= 3 + (sum(rephased.values()) > 0)
    rows = (out / "sitl_truth.csv").read_text().splitlines()
    assert {r.split(",")[1] for r in rows[1:]} == {"1", "2", "3"}  # the truth from SERIAL1
    # the air log: one heartbeat a 2 s period from each plane once asked (1 Hz before), and the
    # station's with a poll
    with (out / "air.csv").open(newline="") as fh:
        air = list(csv.DictReader(fh))
    end = max(float(r["start_s"]) for r in air)
    late = [r for r in air if float(r["start_s"]) > end - 12.0]
    for name in ("A", "B", "C", "gcs"):
        beats = sum(r["frames"].split("+").count("HEARTBEAT") for r in late if r["radio"] == name)
        assert 5 <= beats <= 7, (name, beats)
    assert summary["link"]["radio"]["air"]["transmissions"] == len(air)


@pytest.mark.skipif(
    not (BINARY and os.access(BINARY, os.X_OK)),
    reason="ArduPlane SITL binary not available: set ARDUPLANE_SITL to build/sitl/bin/arduplane "
    "of an ArduPilot SITL build (README, 'ArduPlane SITL'); ArduPilot is not part of this repository",
)
def test_one_command_flies_three_sitl_planes_and_leaves_nothing(tmp_path):
    before = set(_sitl_processes(BINARY))
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli.gcs", "--fleet", str(ROOT / "examples/arduplane-sitl.toml")]
        + ["--takeoff", "--sitl", BINARY, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["phases"]) == 2
    assert set(_sitl_processes(BINARY)) <= before  # every SITL process it started is gone
    # the direct-link targets: shape error, roll band and true separation (tools/sitl_figures.py)
    figures = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "sitl_figures.py"), str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert figures.returncode == 0, figures.stdout + figures.stderr


def _children_while_running(proc: subprocess.Popen, timeout_s: float) -> tuple[set[int], set[int]]:
    """Wait for ``proc``, collecting the pids of its descendants as they run: (every one seen,
    those still alive and not zombies at the end)."""
    kids: set[int] = set()
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None:
        try:
            kids |= {k.pid for k in psutil.Process(proc.pid).children(recursive=True)}
        except psutil.Error:
            pass
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"gcs still running after {timeout_s:g} s")
        try:
            proc.wait(timeout=0.5)
        except subprocess.TimeoutExpired:
            pass
    alive = set()
    for k in kids:
        try:
            if psutil.Process(k).status() != psutil.STATUS_ZOMBIE:
                alive.add(k)
        except psutil.Error:
            pass
    return kids, alive


def _true_separations(rows: list[dict], names_by_sysid: dict[int, str], dt_s: float = 0.05):
    """(times, {pair: separations}) of the SIM_STATE truth (sitl_truth.csv rows), every pair's
    positions interpolated onto one grid within the span every vehicle covers."""
    import numpy as np

    tracks = {}
    for sid in names_by_sysid:
        mine = [r for r in rows if int(r["sysid"]) == sid]
        t = np.array([float(r["station_s"]) for r in mine])
        p = np.array([[float(r[k]) for k in ("north_m", "east_m", "down_m")] for r in mine])
        tracks[sid] = (t, p)
    lo = max(t[0] for t, _ in tracks.values())
    hi = min(t[-1] for t, _ in tracks.values())
    grid = np.arange(lo, hi, dt_s)
    at = {
        sid: np.column_stack([np.interp(grid, t, p[:, k]) for k in range(3)])
        for sid, (t, p) in tracks.items()
    }
    sids = sorted(at)
    seps = {
        (names_by_sysid[a], names_by_sysid[b]): np.linalg.norm(at[a] - at[b], axis=1)
        for i, a in enumerate(sids)
        for b in sids[i + 1 :]
    }
    return grid, seps


@pytest.mark.skipif(
    not (BINARY and os.access(BINARY, os.X_OK)),
    reason="ArduPlane SITL binary not available: set ARDUPLANE_SITL to build/sitl/bin/arduplane "
    "of an ArduPilot SITL build (README, 'ArduPlane SITL'); ArduPilot is not part of this repository",
)
@pytest.mark.parametrize(
    ("example", "duration_s"), [("arduplane-sitl.toml", 60.0), ("arduplane-sitl-radio.toml", 90.0)]
)
def test_the_separation_alarm_fires_when_two_sitl_planes_fly_too_close(tmp_path, example, duration_s):
    """The fault: the example fleet (direct, and through the MU-2 model with polled reports),
    shorter, with the pattern collapsed to a point (rho_d = 0) and no repulsion (C_r = 0) or ring
    spacing (C_s = 0): every reference point goes to the centre, so the planes (in separate
    simulators, they cannot touch) close within the safety distance. The station's alarm from
    its own view must fire, and when: its view (of the pair's newer report) no later than the
    true separation (SIM_STATE, sitl_truth.csv) falls below the safety distance, seen at most a
    guidance period after that, and not before the truth is within the view's error bound of it."""
    import csv
    import tomllib

    import numpy as np

    from tests.fleet_toml import dump_fleet

    data = tomllib.loads((ROOT / "examples" / example).read_text())
    data["fleet"].update(name="arduplane-sitl-too-close", duration_s=duration_s)
    period = 1.0 / data["guidance"]["rate_hz"]
    # C_h 5: the references close the 160 m between the homes in about 30 s
    data["formation"].update(rho_d=0.0, C_r=0.0, C_s=0.0, C_h=5.0)
    data.pop("schedule")
    fleet = tmp_path / "too-close.toml"
    fleet.write_text(dump_fleet(data))
    out = tmp_path / "out"
    log = tmp_path / "gcs.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "hil.cli.gcs", "--fleet", str(fleet)]
            + ["--takeoff", "--sitl", BINARY, "--out", str(out), "--quiet"],
            stdout=fh,
            stderr=subprocess.STDOUT,
            cwd=tmp_path,
        )
        kids, alive = _children_while_running(proc, timeout_s=900.0)
    # every process it started is gone (its own: another SITL fleet may be flying beside it)
    assert len(kids) >= 3 and not alive, (kids, alive)
    assert (out / "summary.json").exists(), log.read_text()[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    safety = summary["truth"]["safety_distance_m"]
    names = {v["sysid"]: v["name"] for v in data["vehicle"]}
    with open(out / "sitl_truth.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if float(r["station_s"]) >= 0.0]
    grid, seps = _true_separations(rows, names)
    crossings = {pair: grid[np.argmax(s < safety)] for pair, s in seps.items() if np.any(s < safety)}
    assert crossings, (
        f"no pair came within {safety:.2f} m: { ({p: float(s.min()) for p, s in seps.items()}) }"
    )
    first_pair = min(crossings, key=crossings.get)
    # the station's alarms: its own view's, and the truth monitor's
    assert summary["alarms"]["by_kind"].get("view-separation", 0) >= 1, summary["alarms"]
    assert summary["alarms"]["by_kind"].get("separation", 0) >= 1, summary["alarms"]
    view = summary["view_separation"]
    assert view["view_separation_alarms"] >= 1
    listed = view["view_separation_alarms_at"]
    # every alarm is honest: the truth was within the view's error bound of the safety distance
    # at the instant its view is of (1 m for the view's report age at the closing speed). A slow
    # view (polled at 0.5 Hz: the pair's reports up to 1.5 s apart) may alarm for a pair that is
    # not yet too close, when its bound covers it
    for a in listed:
        true_then = float(np.interp(a["at_s"], grid, seps[tuple(a["pair"])]))
        assert true_then <= safety + a["bound_m"] + 1.0, (a, true_then, safety)
    first = next(a for a in listed if tuple(a["pair"]) == first_pair)
    t_alarm, t_view, bound = first["time_s"], first["at_s"], first["bound_m"]
    # the pair the truth found first: its view no later than the truth crossed the safety
    # distance (0.2 s of slack for the view's own report), seen within a guidance period of it
    assert t_view <= crossings[first_pair] + 0.2, (t_view, crossings)
    assert t_alarm <= crossings[first_pair] + period + 0.2, (t_alarm, crossings)
    true_at_alarm = float(np.interp(t_view, grid, seps[first_pair]))
    print(
        f"{example}: alarm {first_pair} at {t_alarm:.2f} s (view of {t_view:.2f} s: "
        f"{first['separation_m']:.2f} m, bound {bound:.2f} m); "
        f"true {true_at_alarm:.2f} m then, below the {safety:.2f} m safety distance at "
        f"{crossings[first_pair]:.2f} s; {len(listed)} alarms, the first at "
        f"{listed[0]['time_s']:.2f} s for {listed[0]['pair']}; exit {proc.returncode}"
    )
