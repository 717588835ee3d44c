"""One run per ``--out`` folder: a second writer is refused at once (a lock file), and so is a
folder that holds an earlier run unless ``--force``; one line, exit 2. Real processes."""

from __future__ import annotations

import fcntl
import json
import subprocess
import sys


def gcs(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "hil.cli.gcs", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_a_second_run_into_a_folder_being_written_is_refused(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    with open(out / ".gcs-run.lock", "a") as held:  # what a run in progress holds
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        r = gcs("--lockstep", "--no-figures", "--out", str(out))
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "another run is writing there" in lines[0], r.stderr
    assert not (out / "summary.json").exists()


def test_a_folder_with_an_earlier_run_needs_force(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}\n")
    r = gcs("--lockstep", "--no-figures", "--out", str(out))
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "already holds a run (summary.json)" in lines[0] and "--force" in lines[0]
    assert (out / "summary.json").read_text() == "{}\n"  # untouched
    r = gcs("--lockstep", "--no-figures", "--quiet", "--force", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["runner"] == "lockstep"
