"""The fuzzing soak as a test: ``tools/fuzz_soak.py`` with 1 000 000 inputs into each
of the four targets must keep every bar (exit code 0). Long (about 15-45 min on 2 cores):
``pytest -m soak tests/hil/test_fuzz_soak.py``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.soak
def test_a_million_inputs_into_each_target_keep_every_bar(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "tools" / "fuzz_soak.py"),
            "--frames",
            "1000000",
            "--engine",
            "random",
            "--crash-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=4 * 3600,
    )
    print(proc.stdout)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert "every target kept its bar" in proc.stdout
