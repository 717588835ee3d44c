"""Three ArduPlane SITL planes flown by one command (examples/arduplane-sitl.toml, README
"ArduPlane SITL"): cold SITL processes to the formation with --takeoff, exit 0, no process
left behind. Needs the SITL binary (ARDUPLANE_SITL): ArduPilot is built outside this
repository, so without it the test skips and says why."""

from __future__ import annotations

import json
import os
import subprocess
import sys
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
