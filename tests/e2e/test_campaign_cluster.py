"""``gcs sweep`` as a user runs it: real processes, a real Dask cluster on loopback.

- On the default LocalCluster, a terminal's Ctrl-C (SIGINT to the whole process group) stops the
  campaign cleanly and keeps what is done; the same command resumes and completes the table.
- ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1: the same campaign through
  ``--scheduler`` gives the same table (same rows, same values; the wall-clock columns aside).
- Killing one worker (its nanny and its worker process) mid-campaign (this time through
  ``--scheduler-file``): the campaign completes, no row lost or doubled, the same values.
- A row equals the single flight ``gcs --fleet F' --lockstep --seed N`` to the last digit.

The flights are the paper's fleet cut to 2 s in light turbulence (so the seed matters), so that
the whole file runs in about half a minute.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest

from hil.campaign.table import TIMING_COLUMNS, flatten

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).with_name("dask")
SETS = ["--set", "guidance.rate_hz=10,25,50", "--seeds", "1-20"]
N_RUNS = 60
TIMEOUT_S = 120


def short_fleet(folder: Path) -> Path:
    """The paper's fleet for 2 s, one phase, in light Dryden turbulence."""
    text = re.sub(r"\[\[schedule\]\][^\[]*", "", (ROOT / "examples" / "paper-ideal.toml").read_text())
    text = text.replace("duration_s = 30.0", "duration_s = 2.0") + '\n[wind]\nintensity = "light"\n'
    path = folder / "short.toml"
    path.write_text(text)
    return path


def sweep_command(fleet: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "hil.cli.sweep",
        "--fleet",
        str(fleet),
        *SETS,
        "--out",
        str(out),
        "--no-plots",
        *extra,
    ]


def start(args: list, log: Path) -> subprocess.Popen:
    """A process in a session of its own (so that it and its children can be signalled together)."""
    fh = log.open("wb")
    try:
        return subprocess.Popen(
            [str(a) for a in args], stdout=fh, stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True
        )
    finally:
        fh.close()


def live_in_group(pgid: int) -> list[int]:
    """Processes of a process group that are still running (exited ones awaiting a reaper aside)."""
    out = []
    for p in psutil.process_iter(["pid", "status"]):
        try:
            if os.getpgid(p.pid) == pgid and p.info["status"] != psutil.STATUS_ZOMBIE:
                out.append(p.pid)
        except (ProcessLookupError, psutil.NoSuchProcess):
            pass
    return out


def stop_group(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> None:
    """Signal a process group, wait for it, SIGKILL what is left; nothing of it stays running."""
    for s, wait_s in ((sig, 10.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, s)
        except ProcessLookupError:
            pass
        end = time.monotonic() + wait_s
        while time.monotonic() < end and (proc.poll() is None or live_in_group(proc.pid)):
            time.sleep(0.05)
        if proc.poll() is not None and not live_in_group(proc.pid):
            return
    raise AssertionError(f"process group {proc.pid} did not stop")


def runs_done(log: Path) -> int:
    """The runs done, as the campaign's last progress line says."""
    done = [int(m) for m in re.findall(r": (\d+)/\d+ runs", log.read_text(errors="replace"))]
    return max(done, default=0)


def wait_for_rows(proc: subprocess.Popen, log: Path, at_least: int) -> None:
    """Block until the campaign's progress line says ``at_least`` runs are done."""
    end = time.monotonic() + TIMEOUT_S
    while time.monotonic() < end:
        if runs_done(log) >= at_least:
            return
        assert proc.poll() is None, f"the campaign ended early: {log.read_text()}"
        time.sleep(0.02)
    raise AssertionError(f"no progress: {log.read_text()}")


def rows_by_id(out: Path) -> dict[str, dict]:
    rows = pq.read_table(out / "table.parquet").to_pylist()
    by_id = {r["run_id"]: r for r in rows}
    assert len(by_id) == len(rows), "a row is doubled"
    return by_id


def without_timing(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING_COLUMNS}


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """The reference: the campaign on the default LocalCluster, stopped by Ctrl-C, then resumed."""
    tmp = tmp_path_factory.mktemp("campaign")
    fleet, out = short_fleet(tmp), tmp / "local"
    cmd = sweep_command(fleet, out, "--workers", "2", "--progress-interval", "0.1")
    first = start(cmd, tmp / "first.log")
    try:
        wait_for_rows(first, tmp / "first.log", 8)
        os.killpg(first.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
        first.wait(timeout=60)
        rows_after_ctrl_c = pq.read_table(out / "table.parquet").num_rows
        stopped = not live_in_group(first.pid)
    finally:
        stop_group(first)
    second = subprocess.run(
        [str(a) for a in cmd], capture_output=True, text=True, cwd=ROOT, timeout=TIMEOUT_S
    )
    return {
        "fleet": fleet,
        "out": out,
        "tmp": tmp,
        "first_rc": first.returncode,
        "first_log": (tmp / "first.log").read_text(),
        "rows_after_ctrl_c": rows_after_ctrl_c,
        "stopped": stopped,
        "second": second,
    }


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, as a user starts them."""
    from distributed import Client

    tmp = tmp_path_factory.mktemp("cluster")
    sched_file = tmp / "scheduler.json"
    procs = [
        start(
            [
                DASK,
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--dashboard-address",
                "127.0.0.1:0",
                "--scheduler-file",
                sched_file,
                "--idle-timeout",
                "600",
            ],
            tmp / "scheduler.log",
        )
    ]
    try:
        end = time.monotonic() + 60
        while not (sched_file.exists() and sched_file.read_text().strip()) and time.monotonic() < end:
            assert procs[0].poll() is None, (tmp / "scheduler.log").read_text()
            time.sleep(0.05)
        address = json.loads(sched_file.read_text())["address"]
        for name in ("w0", "w1"):
            procs.append(
                start(
                    [
                        DASK,
                        "worker",
                        address,
                        "--name",
                        name,
                        "--host",
                        "127.0.0.1",
                        "--nthreads",
                        "1",
                        "--nworkers",
                        "1",
                        "--no-dashboard",
                        "--death-timeout",
                        "60",
                    ],
                    tmp / f"{name}.log",
                )
            )
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
            names = {w["name"]: address for address, w in client.scheduler_info()["workers"].items()}
        yield {
            "address": address,
            "scheduler_file": sched_file,
            "scheduler": procs[0],
            "workers": dict(zip(("w0", "w1"), procs[1:])),
            "names": names,
            "tmp": tmp,
        }
    finally:
        for p in reversed(procs):
            stop_group(p)


def test_ctrl_c_keeps_what_is_done_and_the_same_command_resumes(campaign):
    log = campaign["first_log"]
    assert campaign["first_rc"] == 130, log
    assert campaign["stopped"], "a process of the interrupted campaign is still running"
    assert "interrupted" in log and "the same command resumes" in log and "Traceback" not in log, log
    assert 8 <= campaign["rows_after_ctrl_c"] < N_RUNS
    second = campaign["second"]
    assert second.returncode == 0, second.stderr
    assert (
        f"{N_RUNS - campaign['rows_after_ctrl_c']} runs flown (0 failed), "
        f"{campaign['rows_after_ctrl_c']} already in the table" in second.stdout
    ), second.stdout
    rows = rows_by_id(campaign["out"])
    assert len(rows) == N_RUNS and all(r["error"] is None for r in rows.values())
    record = json.loads((campaign["out"] / "campaign.json").read_text())
    assert record["outcome"]["rows"] == N_RUNS and record["history"][0]["outcome"]["interrupted"] is True


def test_a_row_equals_the_single_gcs_lockstep_flight(campaign, tmp_path):
    """Determinism on a cluster: the row of (rate_hz = 25, seed 7) is `gcs --fleet F' --lockstep --seed 7`."""
    row = next(
        r for r in rows_by_id(campaign["out"]).values() if r["guidance.rate_hz"] == 25 and r["seed"] == 7
    )
    varied = tmp_path / "varied.toml"  # F': the base fleet with the row's variation applied
    text = campaign["fleet"].read_text()
    assert text.count("rate_hz = 50.0") == 1
    varied.write_text(text.replace("rate_hz = 50.0", "rate_hz = 25"))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli.gcs",
            "--fleet",
            str(varied),
            "--lockstep",
            "--seed",
            "7",
            "--out",
            str(tmp_path / "single"),
            "--no-figures",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=TIMEOUT_S,
    )
    assert r.returncode == 0, r.stderr
    single = flatten(json.loads((tmp_path / "single" / "summary.json").read_text()))
    compared = [k for k in single if k not in TIMING_COLUMNS and k != "source"]  # source: the file's name
    assert len(compared) > 100
    assert {k: row[k] for k in compared} == {k: single[k] for k in compared}


def test_the_same_campaign_on_a_dask_cluster_gives_the_same_table(campaign, dask_cluster, tmp_path):
    out = tmp_path / "cluster"
    r = subprocess.run(
        sweep_command(campaign["fleet"], out, "--scheduler", dask_cluster["address"]),
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=TIMEOUT_S,
    )
    assert r.returncode == 0, r.stderr
    assert f"cluster {dask_cluster['address']}: 2 workers" in r.stdout, r.stdout
    local, remote = rows_by_id(campaign["out"]), rows_by_id(out)
    assert set(remote) == set(local)
    assert all(without_timing(remote[k]) == without_timing(local[k]) for k in local)
    assert {row["worker"] for row in remote.values()} == set(dask_cluster["names"].values())  # both flew


def test_a_worker_killed_mid_campaign_loses_and_doubles_no_row(campaign, dask_cluster, tmp_path):
    out, log = tmp_path / "killed", tmp_path / "killed.log"
    proc = start(
        sweep_command(
            campaign["fleet"],
            out,
            "--scheduler-file",
            dask_cluster["scheduler_file"],
            "--progress-interval",
            "0.05",
        ),
        log,
    )
    try:
        wait_for_rows(proc, log, 10)
        victim = dask_cluster["workers"]["w1"]
        os.killpg(victim.pid, signal.SIGKILL)  # its nanny and its worker process, without warning
        victim.wait(timeout=10)
        assert runs_done(log) < N_RUNS, "the campaign was over before the worker died"
        assert proc.wait(timeout=TIMEOUT_S) == 0, log.read_text()
    finally:
        stop_group(proc)
    local, killed = rows_by_id(campaign["out"]), rows_by_id(out)
    assert set(killed) == set(local) and len(killed) == N_RUNS
    assert all(without_timing(killed[k]) == without_timing(local[k]) for k in local)
    assert all(row["error"] is None for row in killed.values())
    assert {row["worker"] for row in killed.values()} == set(
        dask_cluster["names"].values()
    )  # w1 flew, then died
    assert f"{N_RUNS} runs flown (0 failed)" in log.read_text()


def test_sigterm_stops_a_big_campaign_within_5_s(tmp_path):
    """100 000 flights (the tasks are submitted a few at a time, not as one graph): a SIGTERM to
    the campaign's process while it flies stops it within 5 s, exit code 130, the rows done
    written, and nothing of it left running."""
    fleet = short_fleet(tmp_path)
    cmd = [
        sys.executable,
        "-m",
        "hil.cli.sweep",
        "--fleet",
        fleet,
        "--seeds",
        "1-100000",
        "--max-flights",
        "100000",
        "--workers",
        "1",
        "--progress-interval",
        "0.1",
        "--out",
        tmp_path / "big",
        "--no-plots",
    ]
    proc = start(cmd, tmp_path / "big.log")
    try:
        wait_for_rows(proc, tmp_path / "big.log", 1)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
        took = time.monotonic() - t0
        end = time.monotonic() + 5.0
        while live_in_group(proc.pid) and time.monotonic() < end:
            time.sleep(0.05)
        left = live_in_group(proc.pid)
    finally:
        stop_group(proc)
    log = (tmp_path / "big.log").read_text(errors="replace")
    assert proc.returncode == 130, log
    assert took < 5.0, f"stopped {took:.1f} s after SIGTERM"
    assert not left, "a process of the campaign is still running"
    assert "the same command resumes" in log and "Traceback" not in log, log
    assert pq.read_table(tmp_path / "big" / "table.parquet").num_rows >= 1
