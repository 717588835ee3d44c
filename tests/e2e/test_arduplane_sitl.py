"""Three ArduPlane SITL planes flown by one command (examples/arduplane-sitl.toml, README
"ArduPlane SITL"): cold SITL processes to the formation with --takeoff, exit 0, no process
left behind. Needs the SITL binary (ARDUPLANE_SITL): ArduPilot is built outside this
repository, so without it the test skips and says why."""

from __future__ import annotations

import json
import os
import subprocess
import sys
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
    while (m := conn.recv_match()) is not None:
        types[(m.get_type(), getattr(m, "command", None))] += 1
    assert not [k for k in types if k[0] == "SERVO_OUTPUT_RAW"]
    assert types[("COMMAND_INT", 43002)] >= 3 and types[("COMMAND_LONG", 512)] >= 24
    rows = (out / "sitl_truth.csv").read_text().splitlines()
    assert {r.split(",")[1] for r in rows[1:]} == {"1", "2", "3"}  # the truth from SERIAL1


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
