"""``gcs replay RUN_DIR --web`` end to end: a short lockstep run made here by ``gcs --lockstep``,
played by ``gcs replay`` in a process of its own, its WebSocket feed read over a real loopback
socket: the ``hello`` with the run's span, updates in time order at the replay's speed, a seek
and a pause sent on the same socket and obeyed, mavlink2rest's feed of the replayed messages;
SIGINT ends it with 130, ``--once`` with 0; bad input is one line and exit 2."""

from __future__ import annotations

import asyncio
import json
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest

from tests.e2e.procs import Lines
from tests.support.run_folder import CHANGES_S, DURATION_S, lockstep_run_folder_cli

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

GCS = [sys.executable, "-m", "hil.cli.gcs"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return lockstep_run_folder_cli(tmp_path_factory.mktemp("replay-e2e"))


def _start(run_dir, *args):
    proc = subprocess.Popen(
        GCS + ["replay", str(run_dir), "--web", "127.0.0.1:0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines = Lines(proc)
    first = lines.first(2, 60)
    assert first[0].startswith("web http://127.0.0.1:"), (first, proc.stderr.read() if proc.poll() else "")
    assert first[1].startswith(f"replay {run_dir}:") and "3 vehicles" in first[1], first
    return proc, lines, first[0].split()[1]


def _stop(proc, lines) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        code = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        code = proc.wait()
    lines.all(10)
    proc.stdout.close()
    proc.stderr.close()
    return code


async def _read(ws, n: int, timeout_s: float = 20.0) -> list[dict]:
    out = []
    while len(out) < n:
        m = await asyncio.wait_for(ws.receive(), timeout_s)
        out.append(json.loads(m.data))
    return out


def test_the_feed_plays_seeks_and_pauses_over_a_real_socket(run_dir):
    import aiohttp

    proc, lines, url = _start(run_dir, "--speed", "2")

    async def drive():
        async with aiohttp.ClientSession() as s, s.ws_connect(url + "ws") as ws:
            (hello,) = await _read(ws, 1)
            assert hello["type"] == "hello" and hello["fleet"] == "paper-ideal"
            assert hello["replay"]["runner"] == "lockstep" and hello["replay"]["source"] == "timeseries"
            assert hello["replay"]["end_s"] == pytest.approx(DURATION_S) and hello["replay"]["speed"] == 2.0
            assert [p["start_s"] for p in hello["phases"]] == [0.0, *CHANGES_S]
            t0 = time.monotonic()
            ups = await _read(ws, 40)
            wall = time.monotonic() - t0
            times = [u["station_s"] for u in ups]
            assert all(u["type"] == "update" for u in ups)
            assert all(b > a for a, b in zip(times, times[1:])), times
            assert [u["seq"] for u in ups] == list(range(ups[0]["seq"], ups[0]["seq"] + 40))
            rate = (times[-1] - times[0]) / wall  # replay seconds per wall second
            assert 1.0 < rate < 3.0, f"x2 replay ran at x{rate:.2f}"
            assert any(m["message"]["type"] == "GLOBAL_POSITION_INT" for u in ups for m in u["mavlink"])
            assert {m["header"]["system_id"] for u in ups for m in u["mavlink"]} == {1, 2, 3}
            # seek into the last phase, paused there
            await ws.send_str(json.dumps({"type": "pause"}))
            await ws.send_str(json.dumps({"type": "seek", "t_s": 5.0}))
            for _ in range(200):
                (u,) = await _read(ws, 1)
                if u["replay"]["cut"] and u["station_s"] == pytest.approx(5.0):
                    break
            else:
                raise AssertionError("the seek was not obeyed")
            assert u["replay"]["paused"] is True and u["phase"] == 2 and u["next_change"] is None
            assert u["rho_d"] == 20.0
            # paused: only the same update again, about twice a second
            held = await _read(ws, 2, 5.0)
            assert {h["station_s"] for h in held} == {u["station_s"]} and all(not h["mavlink"] for h in held)
            await ws.send_str(json.dumps({"type": "speed", "speed": 0.5}))
            await ws.send_str(json.dumps({"type": "play"}))
            ups = await _read(ws, 10)
            assert ups[-1]["station_s"] > 5.0 and ups[-1]["replay"]["speed"] == 0.5
            assert ups[-1]["replay"]["paused"] is False

    try:
        asyncio.run(drive())
        with urllib.request.urlopen(url + "api/latest", timeout=5) as r:
            doc = json.loads(r.read())
        assert doc["type"] == "update" and doc["replay"]["speed"] == 0.5
    finally:
        code = _stop(proc, lines)
    assert code == 130


def test_once_plays_to_the_end_and_exits_0(run_dir):
    t0 = time.monotonic()
    r = subprocess.run(
        GCS + ["replay", str(run_dir), "--web", "127.0.0.1:0", "--speed", "20", "--once", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0 and r.stdout == "" and r.stderr == "", r
    assert time.monotonic() - t0 >= DURATION_S / 20


def test_bad_input_is_one_line_and_exit_2(run_dir, tmp_path):
    no_tlog = tmp_path / "no-tlog"
    shutil.copytree(run_dir, no_tlog)
    (no_tlog / "telemetry.tlog").unlink()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        cases = {
            "no such folder": [str(tmp_path / "nowhere"), "--web", "0"],
            "no telemetry.tlog": [str(no_tlog), "--web", "0"],
            f"cannot serve on 127.0.0.1:{port}": [str(run_dir), "--web", str(port)],
            "argument --speed": [str(run_dir), "--web", "0", "--speed", "-1"],
            "the following arguments are required: --web": [str(run_dir)],
        }
        for expect, argv in cases.items():
            r = subprocess.run(GCS + ["replay", *argv], capture_output=True, text=True, timeout=120)
            err = r.stderr.strip().splitlines()
            assert r.returncode == 2 and r.stdout == "", (expect, r)
            assert len(err) == 1 and expect in err[0] and err[0].startswith("gcs replay: "), (expect, err)
