"""An attacker on the bench in real time: a third process on 127.0.0.1 attacks a spawned radio
bench (``gcs --fleet examples/paper-radio.toml --speedup 4``) while it flies.

The attacker finds the bench's ports as any process on the machine can: the station's own
socket from the endpoint lines the bench prints (``A udp:127.0.0.1:PORT``), the truth port and
link-emu's vehicle ports from firmware-model's command line (``--truth``, ``--vehicle-url``),
and link-emu's ground port from link-emu's open sockets. It then sends, until the run ends:
empty datagrams to link-emu's ground and vehicle ports; forged truth LOCAL_POSITION_NED (every
vehicle at one point: a separation of 0 m, were it believed) to the truth port; and 64 KB
random datagrams to every one of those ports. The same run without the attacker is the
baseline: exit code, checks and formation must come out as in it, and the attacked run must
say it was attacked (the ``ATTACKED`` line, the alarms by kind). Wall-clock speed is not asserted.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from link import wire

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]
GCS = [sys.executable, "-m", "hil.cli.gcs"]
DURATION_S = 28  # fleet seconds: phase 0 (the ring) only, 7 s of wall time at --speedup 4
SPEEDUP = 4.0
ENDPOINT_LINE = re.compile(r"^[A-Za-z0-9_]+ udp:127\.0\.0\.1:(\d+)$")
PORT_OF_URL = re.compile(r"udpout:127\.0\.0\.1:(\d+)")


class Bench:
    """One bench run, its output read as it comes (a thread), its children visible."""

    def __init__(self, tmp_path: Path) -> None:
        self.out = tmp_path / "out"
        self.proc = subprocess.Popen(
            GCS
            + ["--fleet", str(ROOT / "examples" / "paper-radio.toml"), "--speedup", str(SPEEDUP)]
            + ["--duration", str(DURATION_S), "--out", str(self.out)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=tmp_path,
            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"},
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def station_ports(self, timeout_s: float = 60.0) -> set[int]:
        """The station's own socket(s), from the endpoint lines the bench prints first."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.proc.poll() is None:
            ports = {int(m.group(1)) for ln in list(self.lines) if (m := ENDPOINT_LINE.match(ln))}
            if ports:
                return ports
            time.sleep(0.05)
        raise AssertionError(f"no endpoint line from the bench: {self.lines[-5:]}")

    def finish(self, timeout_s: float = 120.0) -> tuple[int, dict]:
        code = self.proc.wait(timeout=timeout_s)
        self._reader.join(timeout=10)
        self.proc.stdout.close()
        return code, json.loads((self.out / "summary.json").read_text())


def _targets(bench: Bench) -> dict[str, set[int]]:
    """The bench's ports, found as any local process can find them."""
    station = bench.station_ports()
    fm = _child_with(bench, "firmware-model", "firmware_model")
    argv = fm.cmdline()
    truth = {int(PORT_OF_URL.search(argv[argv.index("--truth") + 1]).group(1))}
    vehicles = {
        int(PORT_OF_URL.search(argv[k + 1]).group(1)) for k, a in enumerate(argv) if a == "--vehicle-url"
    }
    le = _child_with(bench, "link-emu", "link_emu")
    bound = {c.laddr.port for c in le.net_connections(kind="udp") if c.laddr and c.laddr.ip == "127.0.0.1"}
    ground = bound - vehicles
    assert vehicles and vehicles <= bound and ground, (vehicles, bound)
    return {"station": station, "truth": truth, "link_vehicle": vehicles, "link_ground": ground}


def _child_with(bench: Bench, *names: str) -> psutil.Process:
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        for k in psutil.Process(bench.proc.pid).children(recursive=True):
            try:
                cmd = " ".join(k.cmdline())
            except psutil.Error:
                continue
            if any(n in cmd for n in names):
                return k
        time.sleep(0.1)
    raise AssertionError(f"no child named {names}")


class Attacker:
    """The third process's attacks, from one unbound UDP socket, until stopped."""

    def __init__(self, targets: dict[str, set[int]]) -> None:
        self.targets = targets
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.sent = {"empty": 0, "truth": 0, "random_64k": 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._codecs = {s: wire.WireCodec(s, wire.VEHICLE_COMPID) for s in (1, 2, 3)}
        self._t0 = time.monotonic()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.sock.close()

    def _send(self, port: int, data: bytes, kind: str) -> None:
        try:
            self.sock.sendto(data, ("127.0.0.1", port))
            self.sent[kind] += 1
        except OSError:
            pass  # a port closed at the end of the run, or a full buffer: the attack goes on

    def _run(self) -> None:
        k = 0
        while not self._stop.wait(0.05):
            k += 1
            for port in self.targets["link_ground"] | self.targets["link_vehicle"]:
                self._send(port, b"", "empty")
            boot_ms = int((time.monotonic() - self._t0) * SPEEDUP * 1000)
            for codec in self._codecs.values():  # every vehicle at one point: 0 m apart
                frame = codec.pack(codec.mav.local_position_ned_encode(boot_ms, 0.0, 0.0, -100.0, 12.5, 0, 0))
                for port in self.targets["truth"]:
                    self._send(port, frame, "truth")
            if k % 10 == 0:  # 64 KB of random bytes to every port, twice a second
                for ports in self.targets.values():
                    for port in ports:
                        self._send(port, os.urandom(65_000), "random_64k")


def _formation(summary: dict) -> dict:
    return {
        "checks": [(c["name"], c["pass"]) for c in summary["checks"] if "separation" in c["name"]],
        "check_names": [c["name"] for c in summary["checks"]],
        "failsafes": sum(v.get("failsafe_engaged", 0) for v in summary["link"]["vehicles"].values()),
    }


def test_an_attacker_on_the_machine_changes_nothing_but_is_reported(tmp_path):
    (tmp_path / "base").mkdir()
    (tmp_path / "attacked").mkdir()
    base_code, base = Bench(tmp_path / "base").finish()

    bench = Bench(tmp_path / "attacked")
    attacker = None
    try:
        targets = _targets(bench)
        attacker = Attacker(targets)
        attacker.start()
        bench.proc.wait(timeout=120)
    finally:
        if attacker is not None:
            attacker.stop()
        if bench.proc.poll() is None:
            bench.proc.kill()
    code, s = bench.finish()
    assert attacker.sent["empty"] > 100 and attacker.sent["truth"] > 100 and attacker.sent["random_64k"] > 10

    # as without the attacker: the exit code, the checks, the formation
    assert code == base_code == 0, bench.lines[-12:]
    assert _formation(s) == _formation(base)
    assert s["truth"]["separation_alarms"] == 0  # the forged truth (0 m apart) was not believed
    assert s["true_min_separation_m"] > s["truth"]["safety_distance_m"]
    assert abs(s["true_min_separation_m"] - base["true_min_separation_m"]) < 3.0
    ring, ring_base = s["phases"][0], base["phases"][0]
    err, err_base = ring["max_abs_radius_error_m_at_end"], ring_base["max_abs_radius_error_m_at_end"]
    assert err < max(2.0 * err_base, err_base + 1.0), (err, err_base)
    ground = s["link"]["ground"]["vehicles"]
    assert all(v["link_state"] == "LIVE" and v["guided_now"] for v in ground.values()), ground
    assert all(v["rejected_positions_by_reason"] == {} for v in ground.values())

    # and it says it was attacked: the foreign traffic counted by kind, on its ATTACKED line
    kinds = s["alarms"]["by_kind"]
    assert kinds.get("truth-foreign", 0) > 0 and kinds.get("radio-foreign", 0) > 0, kinds
    assert s["truth"]["truth_foreign_datagrams"] > 0
    (attacked,) = [ln for ln in bench.lines if "ATTACKED:" in ln]
    assert "truth-foreign" in attacked and "radio-foreign" in attacked
    assert not [ln for ln in base["alarms"]["by_kind"] if ln != "separation"]  # the baseline was not
    assert not [ln for ln in bench.lines if "Traceback" in ln]
