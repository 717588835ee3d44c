"""``gcs --check`` on the bench fails a run that flew no formation: a vehicle never heard (its
URL leads nowhere), so no guidance update and no phase; one [FAIL] line each, exit 1."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.realtime
def test_check_fails_a_bench_run_that_flew_no_formation(tmp_path, repo_root):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli.gcs",
            "--fleet",
            str(repo_root / "examples" / "paper-ideal.toml"),
            "--connect",
            "A=udpout:127.0.0.1:1",
            "--speedup",
            "4",
            "--duration",
            "20",
            "--check",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=400,
        cwd=tmp_path,
    )
    assert r.returncode == 1, r.stdout[-2000:] + r.stderr[-2000:]
    fails = [ln.strip() for ln in r.stdout.splitlines() if "[FAIL]" in ln]
    assert "[FAIL] vehicle A heard (a position report): 0.000" in fails, fails
    assert "[FAIL] guidance updates > 0: 0.000" in fails
    assert any(ln.startswith("[FAIL] phase 0 (rho_d=") and "reached" in ln for ln in fails)
    assert "every check passed" not in r.stdout
