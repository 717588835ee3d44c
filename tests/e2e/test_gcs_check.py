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


def _sitl_log(tmp_path, **kw) -> Path:
    from tests.gcs.test_heading_id import synthetic_log

    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "telemetry.tlog"
    path.write_bytes(synthetic_log(**kw))
    return path


def test_heading_log_identifies_each_vehicle_and_closes_the_margin_on_it(tmp_path, repo_root):
    log = _sitl_log(tmp_path, lag_s=0.3, delay_s=0.25, sysids=(1, 2, 3), seconds=30.0)
    fleet = "examples/arduplane-sitl.toml"
    assumed = json.loads(gcs("check", "--fleet", fleet, "--json", cwd=repo_root).stdout)["loop"]
    r = gcs("check", "--fleet", fleet, "--heading-log", str(log), "--json", cwd=repo_root)
    assert r.returncode == 0, r.stderr
    loop = json.loads(r.stdout)["loop"]
    ident = loop["heading_response"]
    assert set(ident["vehicles"]) == {"A", "B", "C"} and ident["used"] in ident["vehicles"]
    for v in ident["vehicles"].values():
        assert abs(v["lag_s"] - 0.3) < 0.03 and abs(v["delay_s"] - 0.25) < 0.03 and v["r2"] > 0.99
    used = ident["vehicles"][ident["used"]]
    assert loop["lag_s"] == used["lag_s"] and loop["max_stiffness_per_s"] == used["max_stiffness_per_s"]
    # the identified 0.25 s delay and 0.3 s roll lag under k_psi 2/s allow less than the assumed 0.5 s lag
    assert loop["max_stiffness_per_s"] < assumed["max_stiffness_per_s"]
    table = gcs("check", "--fleet", fleet, "--heading-log", str(log), cwd=repo_root).stdout
    assert "heading response identified from the flight log" in table
    assert "A (sysid 1): roll lag 0.3" in table and "identified from the log" in table


def test_a_bad_heading_log_is_one_line_and_exit_2(tmp_path, repo_root):
    fleet = "examples/arduplane-sitl.toml"
    no_commands = _sitl_log(tmp_path / "a", lag_s=0.3, delay_s=0.2, seconds=10.0, send_setpoints=False)
    two_of_three = _sitl_log(tmp_path / "b", lag_s=0.3, delay_s=0.2, sysids=(1, 2), seconds=10.0)
    cases = [
        (tmp_path / "missing.tlog", fleet, "No such file or directory"),
        (no_commands, fleet, "the log holds no SET_ATTITUDE_TARGET"),
        (two_of_three, fleet, "sysid 3: no SET_ATTITUDE_TARGET to it in the log"),
        (two_of_three, "examples/paper.toml", "fly command profile 'paper'"),
    ]
    for path, f, message in cases:
        r = gcs("check", "--fleet", f, "--heading-log", str(path), cwd=repo_root)
        assert r.returncode == 2 and r.stdout == "", (path, r.stdout, r.stderr)
        lines = r.stderr.splitlines()
        assert (
            len(lines) == 1 and lines[0].startswith("gcs check: error: --heading-log") and message in lines[0]
        ), r.stderr
