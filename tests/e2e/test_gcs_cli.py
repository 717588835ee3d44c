"""The gcs CLI as a user runs it: real subprocesses, real files."""

import json
import subprocess
import sys

import pytest


def gcs(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "hil.cli.gcs", *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_lockstep_run_writes_every_output(tmp_path, repo_root):
    out = tmp_path / "run"
    r = gcs(
        "--fleet",
        str(repo_root / "examples" / "paper-ideal.toml"),
        "--lockstep",
        "--out",
        str(out),
        "--check",
    )
    assert r.returncode == 0, r.stderr
    # ERRATA: the cluster is tight (1.04 m apart), but these vehicles report their truth, so their
    # safety distance is the 0.93 m span plus the reports' resolution (0.95 m): no warning
    assert "preflight warning" not in r.stderr
    assert "[PASS]" in r.stdout and "[FAIL]" not in r.stdout
    for name in ("summary.json", "timeseries.npz", "timeseries.csv", "fig7.png", "fig8.png", "fig9.png"):
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["saturated_fraction"] == 0.0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert {"t_s", "vehicle", "radius_error_m", "de_cmd", "da_applied"} <= set(header)


PAPER = (
    __import__("pathlib").Path(__file__).resolve().parents[2] / "examples" / "paper-ideal.toml"
).read_text()


@pytest.mark.parametrize(
    "content,needle",
    [
        (
            PAPER.replace("L_e = 1.0", "L_e = -1.0"),
            ":16: [formation] L_e: must be within 0..10000 m (the circulation length scale); got -1.0",
        ),
        (
            '[fleet]\nduration_s = 30\n[formation]\nL_e = 1\n[[vehicle]]\nname = "A"\n',
            ":3: [formation]: missing required keys: C_h",
        ),
        ("[fleet\n", ":1: TOML syntax error"),
        ("[fleet]\nduration_s = -3\n", ":2: [fleet] duration_s: must be within 0..86400 s"),
    ],
)
def test_bad_fleet_file_is_one_line_and_exit_2(tmp_path, content, needle):
    f = tmp_path / "bad.toml"
    f.write_text(content)
    r = gcs("--fleet", str(f), "--lockstep", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gcs: {f}:") and needle in lines[0], r.stderr
    assert not (tmp_path / "o").exists()  # nothing was started


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--frobnicate"], "gcs: error: unrecognized arguments: --frobnicate"),
        (["--fleet", "/nonexistent.toml", "--lockstep"], "gcs: /nonexistent.toml: cannot read"),
        (
            ["fly", "--seed", "-1"],
            "gcs fly: error: argument --seed: must be an integer within 0..4294967295; got '-1'",
        ),
        (["--speedup", "1e9"], "argument --speedup: must be a finite number within 0.1..32; got '1e9'"),
        (["--speedup", "inf"], "argument --speedup: must be a finite number within 0.1..32; got 'inf'"),
        (
            ["--duration", "nan"],
            "argument --duration: must be a finite number within 0.001..86400; got 'nan'",
        ),
        (["--listen", "tcpx:127.0.0.1:5"], "argument --listen: unknown transport scheme 'tcpx'"),
        (["--connect", "A"], "argument --connect: expected NAME=URL"),
        (["launch"], "gcs: error: unrecognized arguments: launch"),
    ],
)
def test_bad_arguments_are_one_line_exit_2(tmp_path, args, needle):
    r = gcs(*args, "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "argv,seed",
    [
        (["--lockstep"], 1),  # the embedded fleet's [fleet] seed
        (["fly", "--lockstep"], 1),
        (["--lockstep", "--seed", "9"], 9),
        (["fly", "--seed", "0", "--lockstep"], 0),
    ],
)
def test_fly_is_the_default_command_and_seed_overrides_the_fleet(monkeypatch, tmp_path, argv, seed):
    """In-process: the lockstep run gets the fleet with --seed applied (the run itself is
    test_lockstep_run_writes_every_output's)."""
    import hil.cli.gcs as cli

    flown = []
    monkeypatch.setattr(cli, "_lockstep", lambda args, config, out_dir: flown.append(config) or 0)
    assert cli.main([*argv, "--out", str(tmp_path / "o")]) == 0
    assert [c.seed for c in flown] == [seed] and flown[0].name == "paper-ideal"


def test_help_documents_the_commands_duration_and_urls():
    top = gcs("--help")
    assert top.returncode == 0 and "fly" in top.stdout and "udpout:HOST:PORT" in top.stdout
    fly = gcs("fly", "--help").stdout
    for word in (
        "--fleet",
        "--seed",
        "--lockstep",
        "--duration",
        "simulated",
        "--speedup",
        "udpin:HOST:PORT",
        "pty:",
    ):
        assert word in fly, word


def test_an_unwritable_output_folder_is_refused_before_flying(tmp_path):
    """Regression: ``--out /proc/nope`` flew the whole run, then failed with
    a traceback. Now: one line, exit 2, before the run (no preflight, no flight)."""
    r = gcs("--lockstep", "--no-figures", "--out", "/proc/nope/x")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "argument --out: /proc/nope/x: cannot write there" in r.stderr
