"""``gcs check`` as a user runs it: the installed script in a real subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

GCS = Path(sys.executable).parent / "gcs"  # .venv/bin/gcs, the console script


def gcs(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([str(GCS), *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_json_on_the_paper_fleet_fails_with_one_document(repo_root):
    r = gcs("check", "--fleet", "examples/paper.toml", "--json", cwd=repo_root)
    assert r.returncode == 1, r.stderr
    assert r.stderr == ""
    doc = json.loads(r.stdout)  # the whole of stdout is one JSON document
    assert doc["pass"] is False and doc["fleet"]["name"] == "paper"
    failed = {c["name"] for c in doc["checks"] if not c["pass"]}
    assert "phase 1 (rho_d 0 m): equilibrium spacing >= safety distance" in failed  # the 1.04 m cluster
    assert any(name.startswith("guidance loop") for name in failed)  # C_h = 2 over a 1.5 s delay
    assert doc["phases"][1]["equilibrium"]["safe"] is False


def test_a_bad_fleet_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (Path(__file__).resolve().parents[2] / "examples" / "paper.toml")
        .read_text()
        .replace("L_r = 2.0", "L_r = -2.0")
    )
    r = gcs("check", "--fleet", str(bad), "--json")
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gcs: {bad}:") and "L_r" in lines[0], r.stderr
