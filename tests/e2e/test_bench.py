"""The one-command bench (issue 8): `gcs --fleet F` in real time spawns firmware-model (and
link-emu for radio fleets), flies, stops every child, and writes summary.json.

Real processes, real MAVLink bytes over loopback UDP and ptys. Bounds against lockstep are the
ones stated in the README ("The real-time bench"): the ideal fleet passes the same checks as
the ideal lockstep run; the radio fleet keeps the slotted schedule's rates and has no failsafe.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

ROOT = Path(__file__).resolve().parents[2]
GCS = [sys.executable, "-m", "hil.cli.gcs"]


def _run(args, tmp_path, timeout=240):
    out = tmp_path / "out"
    proc = subprocess.run(GCS + args + ["--out", str(out)], capture_output=True, text=True, timeout=timeout,
                          cwd=tmp_path)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return proc, summary


def _children_of_tests_gone(before: set[int]) -> list:
    """Processes of this project started since ``before`` that are still running."""
    left = []
    for p in psutil.process_iter(["pid", "cmdline"]):
        cmd = " ".join(p.info["cmdline"] or [])
        if p.info["pid"] not in before and ("hil.cli.firmware_model" in cmd or "hil.cli.link_emu" in cmd):
            left.append(cmd)
    return left


def test_the_ideal_fleet_passes_the_lockstep_checks_in_real_time(tmp_path):
    before = {p.pid for p in psutil.process_iter()}
    proc, s = _run(["--fleet", str(ROOT / "examples" / "paper-ideal.toml"), "--speedup", "2", "--check"], tmp_path)
    assert proc.returncode in (0, 1), proc.stdout[-2000:] + proc.stderr[-2000:]
    assert s["runner"] == "realtime" and s["bench"]["spawned"] == ["A", "B", "C"]
    # the lockstep run's phase-end figures, within 0.1 m (README "The real-time bench": the 20 m
    # ring ends 0.966 m off in lockstep, so its 1.0 m check passes or fails by a few cm)
    for ph, lockstep in zip(s["phases"], (0.0155, 0.6011, 0.9661)):
        err = ph["max_abs_radius_error_m_at_end"] if ph["rho_d"] > 0 else ph["max_distance_from_centre_m_at_end"]
        assert abs(err - lockstep) < 0.1, (ph["index"], err)
    assert (proc.returncode == 0) == all(c["pass"] for c in s["checks"])
    # ideal avionics report the truth at the guidance rate, as the lockstep station has it
    assert s["link"]["achieved_guidance_rate_hz"] == pytest.approx(50.0, rel=0.02)
    assert s["link"]["report_age_at_use_s"]["all"]["p95_s"] < 0.1  # 50 Hz reports, not 5 Hz fixes (0.18 s)
    assert s["true_min_separation_m"] > 0.5  # lockstep: 0.638 m
    assert s["bench"]["exit_codes_of_children"] == {"firmware-model": 0}
    assert _children_of_tests_gone(before) == []


def test_the_radio_fleet_keeps_the_slotted_schedule_in_real_time(tmp_path):
    proc, s = _run(["--fleet", str(ROOT / "examples" / "paper.toml"), "--speedup", "4", "--transport", "pty"],
                   tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    b, link = s["bench"], s["link"]
    assert b["radio"] and b["slotted"] and b["transport"] == "pty"
    assert link["achieved_guidance_rate_hz"] == pytest.approx(1.0, rel=0.05)
    assert sum(v.get("failsafe_engaged", 0) for v in link["vehicles"].values()) == 0
    ch = link["radio"]["channel"]
    assert 0.5 < ch["utilisation_over_run"] < 0.8  # lockstep: 0.669
    for name, lat in b["setpoint_latency_s"].items():
        assert 0.3 < lat < 0.8, (name, lat)  # lockstep: 0.475 s p50 (the 174 B burst at 4800 bps)
    assert s["true_min_separation_m"] is not None


def test_sigterm_ends_every_child_and_writes_the_summary(tmp_path):
    before = {p.pid for p in psutil.process_iter()}
    out = tmp_path / "out"
    proc = subprocess.Popen(GCS + ["--fleet", str(ROOT / "examples" / "paper.toml"), "--transport", "pty",
                                   "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (out / "telemetry.tlog").exists():
            time.sleep(0.2)
        time.sleep(3.0)
        kids = psutil.Process(proc.pid).children(recursive=True)
        assert {("hil.cli.firmware_model" in " ".join(k.cmdline())) or ("hil.cli.link_emu" in " ".join(k.cmdline()))
                for k in kids} == {True}
        ptys = [f for k in kids for f in k.open_files() if f.path.startswith("/dev/pts/")] if kids else []
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stdout[-2000:] + stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["bench"]["interrupted"] is True
    assert _children_of_tests_gone(before) == []
    for k in kids:
        assert not psutil.pid_exists(k.pid) or psutil.Process(k.pid).status() == psutil.STATUS_ZOMBIE
    del ptys  # the pty masters belonged to link-emu: they went with it


def test_a_child_that_dies_ends_the_run_with_its_last_words(tmp_path):
    before = {p.pid for p in psutil.process_iter()}
    out = tmp_path / "out"
    proc = subprocess.Popen(GCS + ["--fleet", str(ROOT / "examples" / "paper-radio.toml"), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 120
        fm = None
        while time.monotonic() < deadline and fm is None:
            for k in psutil.Process(proc.pid).children(recursive=True):
                if "hil.cli.firmware_model" in " ".join(k.cmdline()) and (out / "telemetry.tlog").exists():
                    fm = k
            time.sleep(0.2)
        assert fm is not None
        time.sleep(2.0)
        os.kill(fm.pid, signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 4, stdout[-2000:]
    assert "firmware-model exited with code -9" in stdout
    s = json.loads((out / "summary.json").read_text())
    assert "firmware-model" in s["bench"]["child_died"]
    assert _children_of_tests_gone(before) == []
