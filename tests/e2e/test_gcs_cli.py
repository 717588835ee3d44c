"""The gcs CLI as a user runs it: real subprocesses, real files."""

import json
import subprocess
import sys

import pytest


def gcs(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "hil.cli.gcs", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_lockstep_run_writes_every_output(tmp_path, repo_root):
    out = tmp_path / "run"
    r = gcs("--fleet", str(repo_root / "examples" / "paper-ideal.toml"), "--lockstep", "--out", str(out), "--check")
    assert r.returncode == 0, r.stderr
    assert "preflight warning" in r.stderr and "1.04 m apart" in r.stderr  # ERRATA: the cluster is tight
    assert "[PASS]" in r.stdout and "[FAIL]" not in r.stdout
    for name in ("summary.json", "timeseries.npz", "timeseries.csv", "fig7.png", "fig8.png", "fig9.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["saturated_fraction"] == 0.0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert {"t_s", "vehicle", "radius_error_m", "de_cmd", "da_applied"} <= set(header)


PAPER = (__import__("pathlib").Path(__file__).resolve().parents[2] / "examples" / "paper-ideal.toml").read_text()


@pytest.mark.parametrize(
    "content,needle",
    [
        (PAPER.replace("L_e = 1.0", "L_e = -1.0"), "[formation] L_e: L_e must be > 0"),
        ("[fleet]\nduration_s = 30\n[formation]\nL_e = 1\n", "[formation]: missing required keys: C_h"),
        ("[fleet\n", "TOML syntax error"),
        ("[fleet]\nduration_s = -3\n", "[fleet] duration_s: must be > 0"),
    ],
)
def test_bad_fleet_file_is_one_line_and_exit_2(tmp_path, content, needle):
    f = tmp_path / "bad.toml"
    f.write_text(content)
    r = gcs("--fleet", str(f), "--lockstep", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(f) in lines[0] and needle in lines[0], r.stderr
    assert not (tmp_path / "o").exists()  # nothing was started


def test_bad_arguments_exit_2():
    r = gcs("--frobnicate")
    assert r.returncode == 2 and "gcs --help" in r.stderr
    r = gcs("--fleet", "/nonexistent.toml", "--lockstep")
    assert r.returncode == 2 and "cannot read" in r.stderr
