"""``--start-on-stdin`` when the bench dies during its children's start-up: a child whose
stdin closes before the start line stops, with one line on stderr, instead of flying (or
relaying) on as an orphan. (Found by a test script that closed a warmed-up firmware-model's
stdin before starting it: the process flew on, with no end, until killed.)"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from link import wire
from tests.e2e.procs import read_lines

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def _closed_before_start(argv: list[str], n_lines: int) -> tuple[int, str]:
    proc = subprocess.Popen(
        argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        read_lines(proc, n_lines, 120)  # its endpoint lines: it waits for the start line now
        proc.stdin.close()
        proc.wait(timeout=60)  # it stops on its own (else TimeoutExpired: it would run on)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for f in (proc.stdin, proc.stdout, proc.stderr):
            f.close()
    return proc.returncode, err


def test_firmware_model_stops_when_stdin_closes_before_the_start_line():
    code, err = _closed_before_start(
        [
            str(BIN / "firmware-model"),
            "--fleet",
            str(ROOT / "examples" / "paper-ideal.toml"),
            "--connect",
            "udpout:127.0.0.1:9",
            "--start-on-stdin",
        ],
        3,
    )
    assert code == 1, err[-2000:]
    assert err.strip().splitlines()[-1] == (
        "firmware-model: stdin closed before the start line (the bench is gone): not flying"
    )
    assert "summary" not in err  # it never flew


def test_link_emu_stops_when_stdin_closes_before_the_start_line():
    code, err = _closed_before_start(
        [str(BIN / "link-emu"), "run", "--json", "--start-on-stdin"], 1
    )  # one JSON line of endpoints
    assert code == 1, err[-2000:]
    assert "link-emu: stdin closed before the start line (the bench is gone): not relaying" in err


def test_link_emus_start_line_binds_each_endpoint_to_the_peer_it_names(tmp_path):
    """The bench names link-emu's peers on the start line: a local process that sends first (an
    empty datagram would otherwise bind an endpoint on first use) is foreign, the named peer
    is relayed."""
    import socket

    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.link_emu", "--names", "A", "--ideal", "--json", "--start-on-stdin"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    attacker, station, vehicle = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3))
    try:
        eps = json.loads(proc.stdout.readline())["endpoints"]
        port = {n: int(e.rsplit(":", 1)[1]) for n, e in eps.items()}
        for s in (attacker, station, vehicle):
            s.bind(("127.0.0.1", 0))
            s.settimeout(5.0)
        for name in ("gcs", "A"):
            attacker.sendto(b"", ("127.0.0.1", port[name]))  # first, before the start line
        peers = f"gcs=udp:127.0.0.1:{station.getsockname()[1]} A=udp:127.0.0.1:{vehicle.getsockname()[1]}"
        proc.stdin.write(f"start {time.monotonic()!r} {peers}\n")
        proc.stdin.flush()
        c = wire.WireCodec(1, 1)
        frame = c.pack(c.mav.heartbeat_encode(1, 8, 0, 0, 4, 3))
        vehicle.sendto(frame, ("127.0.0.1", port["A"]))
        assert station.recv(4096) == frame  # the named peer gets the vehicle's frame
        attacker.settimeout(0.5)
        with pytest.raises(socket.timeout):
            attacker.recv(4096)  # the process that spoke first gets nothing
    finally:
        proc.terminate()
        proc.communicate(timeout=30)
        for s in (attacker, station, vehicle):
            s.close()
