"""Bounded memory under a flood of each message kind: prints figures, asserts nothing.

Starts a ``firmware-model`` (one vehicle, ``udpin:``) and a real-time ``gcs`` station
(``examples/paper-ideal.toml``, ``--listen udpin:``) as subprocesses, then floods each over
loopback UDP, one message kind at a time, for ``--seconds`` each (default 60: the length at
which a station blocked on its full stdout pipe, and a per-update record growing by 2.3 MiB a
minute at 50 Hz, both showed), and prints the resident set size (psutil) before and after every
flood, its growth, and at the end the size of the station's ``summary.json``. Targets: at most 10 MiB of growth per
kind, and a summary under 1 MB.

The flood is sent from one socket that introduces itself first (a ground HEARTBEAT from
sysid 255 to the vehicle, a vehicle HEARTBEAT per sysid to the station), so the frames are
not dropped by the identity binding (``link/peer_binding.py``) but reach every handler: the
worst case for memory. The kinds are those once found growing (refused mode changes that
each raise a STATUSTEXT; alternating heartbeats that each change the link state) and every
other kind each program handles, plus random bytes.

    .venv/bin/python tools/bench_memory.py --seconds 60

A long run instead (``--bench-duration S``): the one-command bench (``gcs --fleet
examples/paper-ideal.toml``, its vehicles spawned) at ``--speedup 16`` (``--speedup``) for S
simulated seconds, sampling the gcs process's resident set size once a wall second; it prints
the RSS at a tenth of the flight (from the station's first line, past the warm-up) and at nine
tenths (before the summary's imports), the growth and the growth per simulated hour. Target: flat (the
per-update record is a bounded ring, ``gcs/update_record.py``; the truth history decimates,
``hil/bench/truth_monitor.py``).

    .venv/bin/python tools/bench_memory.py --bench-duration 600
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from link import wire  # noqa: E402
from link.wire import mavlink  # noqa: E402

BIN = Path(sys.executable).parent
MiB = 1024 * 1024
GCS_SYSIDS = (1, 2, 3)  # examples/paper-ideal.toml: A, B, C
ORIGIN = (35.0, 139.0, 0.0)  # hil/fleet/ DEFAULT_ORIGIN_LLA is the paper fleet's


def _codec(sysid: int, compid: int) -> wire.WireCodec:
    return wire.WireCodec(sysid, compid)


def vehicle_floods(target: int):
    """Frame makers for the vehicle (firmware-model), ``k`` -> bytes."""
    g = _codec(wire.GCS_SYSID, wire.GCS_COMPID)
    m = g.mav
    ef = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)

    def set_mode(k):  # refused: custom mode 99 (each one a STATUSTEXT: the 7.5 MiB/s finding)
        return g.pack(
            m.command_long_encode(target, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, ef, 99.0, 0, 0, 0, 0, 0)
        )

    def mode_flip(k):  # accepted, alternating GUIDED / CRUISE (each a mode transition)
        mode = wire.CUSTOM_MODE_GUIDED if k % 2 else wire.CUSTOM_MODE_CRUISE
        return g.pack(
            m.command_long_encode(target, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, ef, float(mode), 0, 0, 0, 0, 0)
        )

    def setpoint(k):
        q = wire.euler_to_quaternion(0.1 * np.sin(k), 0.0, 0.01 * k)
        return g.pack(
            m.set_attitude_target_encode(k, target, 1, wire.TYPEMASK_BODY_RATES_IGNORE, q, 0, 0, 0, 0.5)
        )

    def param_set(k):  # unknown names: each refused with a STATUSTEXT
        return g.pack(m.param_set_encode(target, 1, f"NOPE_{k % 100000}".encode(), 1.0, 9))

    def param_list(k):
        return g.pack(m.param_request_list_encode(target, 1))

    def request(k):
        return g.pack(
            m.command_long_encode(
                target,
                1,
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                0,
                float(mavlink.MAVLINK_MSG_ID_ATTITUDE),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def heartbeat(k):
        return g.pack(
            m.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    return {
        "COMMAND_LONG refused DO_SET_MODE": set_mode,
        "COMMAND_LONG DO_SET_MODE GUIDED/CRUISE": mode_flip,
        "SET_ATTITUDE_TARGET": setpoint,
        "PARAM_SET unknown": param_set,
        "PARAM_REQUEST_LIST": param_list,
        "COMMAND_LONG REQUEST_MESSAGE": request,
        "HEARTBEAT (GCS)": heartbeat,
        "random bytes": None,
    }


def station_floods():
    """Frame makers for the station (gcs): every kind the ground handles, from the vehicles' sysids."""
    codecs = {s: _codec(s, wire.VEHICLE_COMPID) for s in GCS_SYSIDS}
    radio = _codec(51, 68)
    stranger = _codec(77, 1)

    def heartbeat_flip(k):  # failsafe / clean, alternating: each one a link-state transition
        c = codecs[GCS_SYSIDS[k % 3]]
        return c.pack(c.mav.heartbeat_encode(**wire.heartbeat_fields(True, k % 2 == 0, k % 4 < 2)))

    def position(k):  # plausible and implausible alike (random places and times)
        c = codecs[GCS_SYSIDS[k % 3]]
        rng = np.random.default_rng(k)
        pos = wire.GlobalPosition(
            k * 1e-3 + rng.uniform(-5, 5),
            ORIGIN[0] + rng.uniform(-1e-3, 1e-3),
            ORIGIN[1] + rng.uniform(-1e-3, 1e-3),
            100 + rng.uniform(-5, 5),
            100.0,
            (12.0, 0.0, 0.0),
            0.0,
        )
        return c.pack(pos.encode(c.mav))

    def statustext(k):
        c = codecs[GCS_SYSIDS[k % 3]]
        return c.pack(c.mav.statustext_encode(4, f"flood {k}".encode()))

    def ack(k):
        c = codecs[GCS_SYSIDS[k % 3]]
        return c.pack(c.mav.command_ack_encode(k % 65536, k % 256, 0, 0, wire.GCS_SYSID if k % 2 else 254, 0))

    def attitude(k):
        c = codecs[GCS_SYSIDS[k % 3]]
        return c.pack(c.mav.attitude_encode(k % 2**32, 0, 0, 0, 0, 0, 0))

    def radio_status(k):
        return radio.pack(radio.mav.radio_status_encode(k % 256, 1, k % 100, 2, 3, k % 65536, 0))

    def unknown(k):
        return stranger.pack(stranger.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False)))

    return {
        "HEARTBEAT failsafe/clean": heartbeat_flip,
        "GLOBAL_POSITION_INT": position,
        "STATUSTEXT": statustext,
        "COMMAND_ACK": ack,
        "ATTITUDE": attitude,
        "RADIO_STATUS": radio_status,
        "unknown sysid": unknown,
        "random bytes": None,
    }


def _intro_station(sock, addr) -> None:
    for s in GCS_SYSIDS:
        c = _codec(s, wire.VEHICLE_COMPID)
        sock.sendto(c.pack(c.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False))), addr)


def _intro_vehicle(sock, addr) -> None:
    g = _codec(wire.GCS_SYSID, wire.GCS_COMPID)
    sock.sendto(
        g.pack(
            g.mav.heartbeat_encode(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        ),
        addr,
    )


def flood(sock, addr, make, seconds: float, rate_hz: float, rng) -> int:
    """Send ``make(k)`` (or random datagrams when None) at up to ``rate_hz`` for ``seconds``."""
    t0 = time.monotonic()
    k = 0
    while True:
        now = time.monotonic()
        if now - t0 >= seconds:
            return k
        due = int((now - t0) * rate_hz)
        while k < due:
            data = rng.bytes(int(rng.integers(1, 280))) if make is None else make(k)
            try:
                sock.sendto(data, addr)
            except OSError:  # ENOBUFS under load: the receiver's problem is what is measured
                pass
            k += 1
        time.sleep(0.002)


def _drain(sock) -> None:
    while True:
        try:
            sock.recv(65535)
        except (BlockingIOError, InterruptedError):
            return


def run_floods(name, proc, addr, floods, intro, seconds, rate_hz) -> list[tuple]:
    ps = psutil.Process(proc.pid)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    rng = np.random.default_rng(9)
    rows = []
    try:
        intro(sock, addr)
        time.sleep(1.0)
        for kind, make in floods:
            _drain(sock)
            before = ps.memory_info().rss
            sent = flood(sock, addr, make, seconds, rate_hz, rng)
            _drain(sock)
            time.sleep(0.5)
            after = ps.memory_info().rss
            rows.append((name, kind, sent, before / MiB, after / MiB, (after - before) / MiB))
            print(
                f"{name:15s} {kind:40s} {sent:9d} frames  RSS {before / MiB:7.1f} -> {after / MiB:7.1f} MiB"
                f"  growth {(after - before) / MiB:+6.2f} MiB",
                flush=True,
            )
            if proc.poll() is not None:
                print(f"{name} exited with {proc.returncode}", flush=True)
                break
    finally:
        sock.close()
    return rows


def _first_line(proc, timeout_s: float = 120.0) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        line = proc.stdout.readline()
        if line.strip():
            return line.strip()
        if proc.poll() is not None:
            raise RuntimeError(
                f"{proc.args[0]} exited: {proc.stderr.read() if proc.stderr else 'see its stderr file'}"
            )
    raise RuntimeError(f"{proc.args[0]}: no endpoint line in {timeout_s} s")


def _pick(floods: dict, kinds: str | None) -> list:
    """(kind, maker) pairs: all of ``floods``, or the ``kinds`` named, in that order."""
    if kinds is None:
        return list(floods.items())
    names = [k.strip() for k in kinds.split(",") if k.strip()]
    return [(k, floods[k]) for k in names if k in floods]


def _discard(stream) -> None:
    for _line in stream:
        pass


def _addr(endpoint: str) -> tuple[str, int]:
    host, port = endpoint.split(":", 1)[1].rsplit(":", 1)
    return host, int(port)


def bench_growth(duration_s: float, speedup: float, fleet: Path) -> int:
    """RSS of a bench's gcs process over a long run (the module docstring)."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(BIN / "gcs"), "--fleet", str(fleet), "--speedup", repr(speedup)]
        cmd += ["--duration", repr(duration_s), "--out", str(Path(tmp) / "run")]
        gcs = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        proc = psutil.Process(gcs.pid)
        flying: list[float] = []  # wall time of the station's first line: the flight begins

        def watch() -> None:
            for _line in gcs.stdout:
                if not flying:
                    flying.append(time.monotonic() - t0)

        samples: list[tuple[float, int]] = []
        t0 = time.monotonic()
        threading.Thread(target=watch, daemon=True).start()
        while gcs.poll() is None:
            try:
                samples.append((time.monotonic() - t0, proc.memory_info().rss))
            except psutil.Error:
                break
            time.sleep(1.0)
        err = gcs.stderr.read()
        wall = time.monotonic() - t0
        summary = Path(tmp) / "run" / "summary.json"
        updates = json.loads(summary.read_text())["link"]["guidance_updates"] if summary.exists() else None
    if gcs.returncode != 0 or not flying:
        print(f"gcs exit {gcs.returncode} after {wall:.0f} s: {err.strip()[-500:]}")
        return 1
    # the flight only: from a tenth of it (past the first updates) to nine tenths (before the
    # summary's imports and figures at the end)
    fly_s = duration_s / speedup
    a, b = flying[0] + 0.1 * fly_s, flying[0] + 0.9 * fly_s
    kept = [r for t, r in samples if a <= t <= b]
    if len(kept) < 2:
        print(f"too few RSS samples during the flight ({len(kept)}); run longer")
        return 1
    start, end, peak = kept[0], kept[-1], max(kept)
    print(
        f"gcs --fleet {fleet.name} --speedup {speedup:g} --duration {duration_s:g}: {wall:.0f} s wall"
        f" (flight from {flying[0]:.0f} s), {updates} guidance updates"
    )
    sim = 0.8 * duration_s
    print(
        f"gcs RSS {start / MiB:.1f} MiB at 10 % of the flight, {end / MiB:.1f} MiB at 90 % (peak"
        f" {peak / MiB:.1f}; {samples[-1][1] / MiB:.1f} at the end, with the summary): growth"
        f" {(end - start) / MiB:+.2f} MiB over {sim:.0f} simulated s"
        f" ({(end - start) / MiB / sim * 3600:+.1f} MiB per simulated hour)"
    )
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--bench-duration",
        type=float,
        metavar="S",
        help="instead of the floods: a bench run of S simulated seconds and its gcs RSS growth",
    )
    ap.add_argument("--speedup", type=float, default=16.0, help="with --bench-duration (default 16)")
    ap.add_argument(
        "--fleet", type=Path, default=ROOT / "examples" / "paper-ideal.toml", help="with --bench-duration"
    )
    ap.add_argument("--seconds", type=float, default=60.0, help="flood length per kind (default 60 s)")
    ap.add_argument("--rate", type=float, default=20000.0, help="frames per second sent (default 20000)")
    ap.add_argument("--only", choices=("firmware-model", "gcs"), default=None)
    ap.add_argument(
        "--kinds",
        default=None,
        metavar="NAME,NAME",
        help="flood only these kinds (as printed, e.g. 'random bytes'); a kind named twice is "
        "flooded twice in a row (is its growth a step or a slope?)",
    )
    args = ap.parse_args(argv)
    if args.bench_duration is not None:
        return bench_growth(args.bench_duration, args.speedup, args.fleet)
    total = 8 * args.seconds + 60
    rows = []
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    if args.only in (None, "firmware-model"):
        fm = subprocess.Popen(
            [
                str(BIN / "firmware-model"),
                "--sysid",
                "1",
                "--connect",
                "udpin:127.0.0.1:0",
                "--duration",
                str(total),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        try:
            _name, endpoint = _first_line(fm).split()
            rows += run_floods(
                "firmware-model",
                fm,
                _addr(endpoint),
                _pick(vehicle_floods(1), args.kinds),
                _intro_vehicle,
                args.seconds,
                args.rate,
            )
        finally:
            fm.send_signal(signal.SIGINT)
            _out, err = fm.communicate(timeout=60)
        if "summary " in err:
            c = json.loads(err.split("summary ", 1)[1].splitlines()[0])["counters"][0]
            print(
                f"firmware-model decoded {c.get('frames_ok', 0)} valid frames in all "
                f"(garbage {c.get('garbage_bytes', 0)} B, CRC errors {c.get('crc_errors', 0)})",
                flush=True,
            )
    if args.only in (None, "gcs"):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run"
            errors = open(Path(tmp) / "gcs.stderr", "w+")  # a file: a full pipe would block the station
            gcs = subprocess.Popen(
                [
                    str(BIN / "gcs"),
                    "--fleet",
                    str(ROOT / "examples" / "paper-ideal.toml"),
                    "--listen",
                    "udpin:127.0.0.1:0",
                    "--out",
                    str(out),
                    "--duration",
                    str(total),
                ],
                stdout=subprocess.PIPE,
                stderr=errors,
                text=True,
                env=env,
            )
            try:
                endpoint = _first_line(gcs).split()[1]
                # its status and alarm lines must be read, or a full pipe blocks the station
                # (measured: after the first 60 s flood it stopped reading its socket at all)
                threading.Thread(target=_discard, args=(gcs.stdout,), daemon=True).start()
                rows += run_floods(
                    "gcs",
                    gcs,
                    _addr(endpoint),
                    _pick(station_floods(), args.kinds),
                    _intro_station,
                    args.seconds,
                    args.rate,
                )
            finally:
                gcs.send_signal(signal.SIGINT)
                gcs.wait(timeout=120)
                errors.seek(0)
                err = errors.read()
                errors.close()
            summary = out / "summary.json"
            if summary.exists():
                c = json.loads(summary.read_text())["link"]["ground"]["counters"]
                print("gcs counters:", c, flush=True)
                print(
                    f"gcs decoded {c.get('frames_ok', 0)} valid frames in all (rejected positions "
                    f"{c.get('rejected_positions', 0)}, foreign-source {c.get('foreign_source_frames', 0)})",
                    flush=True,
                )
                print(
                    f"gcs summary.json: {summary.stat().st_size} bytes (target < 1 000 000); "
                    f"telemetry.tlog: {(out / 'telemetry.tlog').stat().st_size / MiB:.1f} MiB on disk",
                    flush=True,
                )
            else:
                print(f"gcs wrote no summary.json (exit {gcs.returncode}): {err.strip()[-500:]}", flush=True)
    if rows:
        worst = max(rows, key=lambda r: r[5])
        print(
            f"largest growth: {worst[0]} {worst[1]}: {worst[5]:+.2f} MiB in {args.seconds:g} s "
            f"(target <= 10 MiB in 60 s)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
