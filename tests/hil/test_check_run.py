"""tools/check_run.py: a real lockstep run folder agrees with itself; corrupted copies do not."""

from __future__ import annotations

import importlib.util
import json
import shutil
import struct
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from gcs.tlog import read_tlog
from hil.fleet import parse_fleet
from hil.lockstep.simulation import run_lockstep
from hil.summary import write_outputs


def _tool(repo_root):
    spec = importlib.util.spec_from_file_location("check_run", repo_root / "tools" / "check_run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def run_folder(repo_root, tmp_path_factory):
    """A 4 s paper run through MAVLink bytes (it writes telemetry.tlog), no figures."""
    data = tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())
    data.setdefault("link", {})["mode"] = "mavlink"
    data["fleet"]["duration_s"] = 4.0
    data.pop("schedule", None)  # the first phase alone
    out = tmp_path_factory.mktemp("run") / "ok"
    write_outputs(run_lockstep(parse_fleet(data, "check-run")), out, figures=False)
    return out


def _check(repo_root, folder):
    """The tool in-process: (exit code, printed lines)."""
    problems, _facts = _tool(repo_root).check_run(folder)
    return (1 if problems else 0), [f"check_run: {p}" for p in problems]


def _copy(run_folder, tmp_path):
    dst = tmp_path / "copy"
    shutil.copytree(run_folder, dst)
    return dst


def test_a_real_run_folder_is_consistent(repo_root, run_folder):
    r = subprocess.run(
        [sys.executable, str(repo_root / "tools" / "check_run.py"), str(run_folder)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    lines = r.stdout.strip().splitlines()
    assert r.returncode == 0, lines
    assert len(lines) == 1 and "consistent" in lines[0] and "201 guidance updates" in lines[0]


def test_a_tlog_cut_in_a_record_is_one_problem_per_disagreement(repo_root, run_folder, tmp_path):
    d = _copy(run_folder, tmp_path)
    data = (d / "telemetry.tlog").read_bytes()
    (d / "telemetry.tlog").write_bytes(data[:-7])  # SIGKILL mid-record
    rc, lines = _check(repo_root, d)
    assert rc == 1
    assert any("partial record" in ln for ln in lines)
    assert any("records, summary.json link.telemetry_tlog_records says" in ln for ln in lines)
    assert all(ln.startswith("check_run: ") for ln in lines)


def test_a_summary_that_disagrees_with_the_tlog_is_named(repo_root, run_folder, tmp_path):
    d = _copy(run_folder, tmp_path)
    s = json.loads((d / "summary.json").read_text())
    s["link"]["frames"]["rx"]["GLOBAL_POSITION_INT"] += 5
    s["link"]["guidance_updates"] = 900
    s["link"]["ground"]["vehicles"]["A"]["setpoints_sent"] -= 1
    (d / "summary.json").write_text(json.dumps(s))
    rc, lines = _check(repo_root, d)
    assert rc == 1
    text = "\n".join(lines)
    assert (
        "rx frames by type differ from summary.json link.frames.rx" in text and "GLOBAL_POSITION_INT" in text
    )
    assert "link.guidance_updates is 900" in text
    assert "setpoints_sent sums to" in text


def test_time_series_of_another_length_or_run_are_named(repo_root, run_folder, tmp_path):
    d = _copy(run_folder, tmp_path)
    with np.load(d / "timeseries.npz") as npz:
        ts = {k: npz[k] for k in npz.files}
    ts["rho_m"] = ts["rho_m"][:-3]
    ts["t_s"] = ts["t_s"] * 0.5
    np.savez_compressed(d / "timeseries.npz", **ts)
    rc, lines = _check(repo_root, d)
    assert rc == 1
    text = "\n".join(lines)
    assert "rho_m has" in text and "t_s ends at 2.000000 s, summary.json sim_s is 4.000000 s" in text


def test_missing_files_and_reordered_records_are_problems(repo_root, run_folder, tmp_path):
    d = _copy(run_folder, tmp_path)
    (d / "timeseries.npz").unlink()
    raw = (d / "telemetry.tlog").read_bytes()
    records = read_tlog(raw)
    (_t0, f0), (t1, _f1) = records[0], records[-1]
    stamp = struct.Struct(">Q")
    swapped = stamp.pack(round(t1 * 1e6)) + f0 + raw[8 + len(f0) :]  # the first record stamped last
    (d / "telemetry.tlog").write_bytes(swapped)
    rc, lines = _check(repo_root, d)
    assert rc == 1
    text = "\n".join(lines)
    assert "timeseries.npz: missing" in text and "time stamps go back" in text
    r = subprocess.run(
        [sys.executable, str(repo_root / "tools" / "check_run.py"), str(d)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert r.returncode == 1 and r.stdout.strip().splitlines() == lines
