"""The bench's truth side channel under forged data, and its history over a long run.

Real sockets on 127.0.0.1: the emulator's side is a ``udpout`` transport sending the frames
``firmware_model/world/truth_report.py`` sends (LOCAL_POSITION_NED per vehicle, MAVLink 2),
the bench's side the ``udpin:127.0.0.1:0`` transport the bench opens, read by
``BenchSession._read_truth`` into the separation monitor; a third socket forges frames.
"""

from __future__ import annotations

import math
import select
import socket

import numpy as np

from hil.bench.alarms import AlarmLog
from hil.bench.session import BenchSession
from hil.bench.truth_monitor import SeparationMonitor
from link import wire
from link.transports import open_transport

SYSIDS = (1, 2, 3)


def _frame(sysid: int, t_s: float, pos, vel=(0.0, 0.0, 0.0), time_boot_ms: int | None = None) -> bytes:
    c = wire.WireCodec(sysid, wire.VEHICLE_COMPID, 2)
    boot = wire.boot_ms(t_s) if time_boot_ms is None else time_boot_ms
    return c.pack(c.mav.local_position_ned_encode(boot, *map(float, pos), *map(float, vel)))


def _positions(t_s: float) -> list[tuple]:
    """Three vehicles 20 m apart on a line, flying north at 10 m/s."""
    return [(10.0 * t_s, 20.0 * i, -50.0) for i in range(3)]


class _Bench:
    """The bench's reader without the rest of the bench: its socket, monitor and alarm lines."""

    def __init__(self) -> None:
        self.truth = open_transport("udpin:127.0.0.1:0")
        self.monitor = SeparationMonitor(list(SYSIDS), ["A", "B", "C"], safety_m=2.5)
        self.lines: list[str] = []
        self.session = BenchSession.__new__(BenchSession)
        self.session.alarms = AlarmLog(self.lines.append)
        self.session.screen = None
        host, port = self.truth.endpoint.removeprefix("udp:").rsplit(":", 1)
        self.addr = (host, int(port))
        self.emulator = open_transport(f"udpout:{host}:{port}")
        self.attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.attacker.bind(("127.0.0.1", 0))

    def emulate(self, t_s: float) -> None:
        self.emulator.write(
            b"".join(_frame(s, t_s, p, (10.0, 0.0, 0.0)) for s, p in zip(SYSIDS, _positions(t_s)))
        )

    def read(self, now_s: float) -> None:
        """What the bench's reader does when the socket is readable, until it is not."""
        while select.select([self.truth.fileno()], [], [], 0.02)[0]:
            self.session._read_truth(self.truth, self.monitor, now_s)

    def close(self) -> None:
        self.truth.close()
        self.emulator.close()
        self.attacker.close()


def test_forged_truth_from_another_process_is_dropped_counted_and_alarmed():
    b = _Bench()
    try:
        for k in range(10):  # the emulator speaks first: it is bound
            b.emulate(0.1 * k)
            b.read(0.1 * k)
        # one frame far ahead in time for C (froze its track), then 40 frames that put B on A
        b.attacker.sendto(_frame(3, 0, (0, 0, -50), time_boot_ms=0xFFFFFF00), b.addr)
        for k in range(40):
            b.attacker.sendto(_frame(2, 1.0 + 0.01 * k, _positions(1.0)[0]), b.addr)
        b.read(1.0)
        for k in range(10, 30):
            b.emulate(0.1 * k)
            b.read(0.1 * k)
        m = b.monitor
        s = m.summary()
        assert s["truth_foreign_datagrams"] == 41 and s["truth_foreign_frames"] >= 41
        assert s["true_min_separation_m"] == 20.0 and s["separation_alarms"] == 0
        # C's track goes on: the truth at 2.5 s is where C was then
        pos = m.truth_at([2.5])
        assert np.allclose(pos[0, 2], _positions(2.5)[2], atol=1e-3)
        assert sum("truth channel" in ln for ln in b.lines) >= 1
        assert len(b.lines) <= 12  # the first lines of the kind, then summaries
        assert b.session.alarms.counts["truth-foreign"] == 41
    finally:
        b.close()


def test_an_implausible_time_from_the_bound_sender_is_refused():
    b = _Bench()
    try:
        for k in range(5):
            b.emulate(0.1 * k)
            b.read(0.1 * k)
        b.emulator.write(_frame(3, 0, (0, 0, -50), time_boot_ms=0xFFFFFF00))
        b.read(0.45)
        for k in range(5, 20):
            b.emulate(0.1 * k)
            b.read(0.1 * k)
        m = b.monitor
        assert m.time_jumps == 1 and m.summary()["truth_time_jumps"] == 1
        assert len(m.tracks[2]) == 20  # every real sample kept: the forged time froze nothing
        assert np.allclose(m.truth_at([1.9])[0, 2], _positions(1.9)[2], atol=1e-3)
        assert any("implausible time_boot_ms" in ln for ln in b.lines)
    finally:
        b.close()


def test_a_flood_of_alarms_prints_a_bounded_number_of_lines():
    """22 624 alarms in 20 s printed 22 624 lines: now the first few, then one per interval."""
    lines: list[str] = []
    log = AlarmLog(lines.append)
    for k in range(22_624):
        log.alarm("separation", 20.0 * k / 22_624, f"[{k}] ALARM separation")
    log.finish(20.0)
    assert log.counts["separation"] == 22_624
    assert len(lines) <= 10 + 3  # 10 first lines, a summary at 10 s and at 20 s, the end
    assert lines[-1].endswith("(22624 in all)")
    assert len(log.lines) <= 50


def test_the_truth_history_covers_a_two_hour_run_on_a_ring():
    """A vehicle on a 20 m ring for 2 h: the truth at t = 10 s is on the ring (one hour of
    history placed it 44.9 km away, projected backwards along its velocity)."""
    m = SeparationMonitor([1], ["A"], safety_m=2.5)
    r, w = 20.0, 0.5  # m, rad/s: 10 m/s

    def state(t):
        return (
            r * math.cos(w * t),
            r * math.sin(w * t),
            -50.0,
            -r * w * math.sin(w * t),
            r * w * math.cos(w * t),
            0.0,
        )

    n = 2 * 3600 * 10
    for k in range(n):
        t = 0.1 * k
        x = state(t)
        m._record(0, t, x[:3], x[3:])
    kept = len(m.tracks[0])
    assert kept < 30_000  # bounded: not one sample per tick of the two hours
    got = m.truth_at([10.0, 10.05, 3600.0, 7199.95])[:, 0, :]
    for t, p in zip([10.0, 10.05, 3600.0, 7199.95], got):
        assert np.linalg.norm(p - np.array(state(t)[:3])) < 0.5, (t, p)
    # exact at a kept sample
    tk, xk = m.tracks[0].arrays()
    assert np.array_equal(m.truth_at([tk[3]])[0, 0], xk[3, :3])
    assert m.extrapolated["before_first"] == 0 and m.extrapolated["after_last"] == 0
    m.truth_at([-5.0])  # before the history: said so
    assert m.extrapolated["before_first"] == 1 and m.extrapolated["max_s"] == 5.0


def test_a_forger_that_speaks_first_does_not_bind_when_the_sender_is_vouched_for():
    """The bench opens its port before the vehicles start, so a forger may speak first: only
    the firmware-model process's socket may bind (``owned_by``), here a child process's."""
    import os
    import subprocess
    import sys

    from hil.bench.truth_monitor import owned_by

    child = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import socket, sys; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM);"
            " s.bind(('127.0.0.1', 0)); print(s.getsockname()[1], flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        port = int(child.stdout.readline())
        assert owned_by(child.pid, ("127.0.0.1", port)) and not owned_by(os.getpid(), ("127.0.0.1", port))
    finally:
        child.stdin.close()
        child.wait(timeout=10)
        child.stdout.close()
    b = _Bench()
    try:
        emulator = b.emulator.sock.getsockname()
        b.monitor.vouch = lambda src: src == emulator  # what owned_by answers for the bench's child
        for k in range(5):  # the forger first: valid frames that would bind a first-come port
            b.attacker.sendto(_frame(1 + k % 3, 0.0, (0, 0, -50)), b.addr)
        b.read(0.0)
        assert b.monitor.sender.source is None and b.monitor.foreign_datagrams == 5
        for k in range(5):
            b.emulate(0.1 * k)
            b.read(0.1 * k)
        assert b.monitor.sender.source == emulator and b.monitor.summary()["true_min_separation_m"] == 20.0
    finally:
        b.close()
