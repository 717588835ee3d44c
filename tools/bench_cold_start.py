"""Cold start: how late the first real-time ticks are. Prints figures, asserts nothing.

    python tools/bench_cold_start.py [--fleet FILE ...] [--runs N] [--speedup K]

**The vehicle side.** ``firmware-model --fleet F --connect udpout:...`` is started as a user
starts it, with an empty numba cache (``NUMBA_CACHE_DIR`` a new temporary folder: every kernel
compiles) and with the project's cache (warm). It compiles (``hil/cli/firmware_model.py``
``_warm_up``) before it prints its endpoint lines, and its real-time loop starts right after
them, so the loop's first ticks show whatever compiling the warm-up left undone. Figures from
its summary (``firmware_model/runner.py``): ``first_tick_lateness_ms`` (the first tick after the
endpoint line, against its deadline), ``startup_max_lateness_ms`` (the largest over the first
simulated second, which is when a GPS fix or an accelerometer sample first runs its kernels),
the run's largest lateness and slips; and the seconds from the process start to its endpoint
line. Target: within 50 ms of the deadline, even cold.

**The station side.** ``gcs.realtime_station.RealtimeStation``'s construction (its ``_warm_up``,
one guidance evaluation, and the shape targets, ``gcs.shape.shape_targets``) timed in a fresh
interpreter, cold and warm. The bench (``hil/bench/session.py``) fixes the shared epoch
(``start T``, ``START_LEAD_S`` = 0.3 s ahead) *before* it constructs the station, so the
station's first guidance update is late by about this time less 0.3 s.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_STATION = r"""
import json, sys, time
t0 = time.perf_counter()
from hil.compose import station_config
from hil.fleet import load_fleet
import gcs.realtime_station as rs
from gcs.shape import shape_targets
t1 = time.perf_counter()
cfg = station_config(load_fleet(sys.argv[1]))
t2 = time.perf_counter()
rs._warm_up(cfg)
t3 = time.perf_counter()
shape_targets([v.offset_m for v in cfg.vehicles], cfg.phases)
t4 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "warm_up": t3 - t2, "shape_targets": t4 - t3}))
"""


def _env(cold: bool, tmp: str) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    if cold:
        env["NUMBA_CACHE_DIR"] = tmp
    return env


def vehicle_run(fleet: str, cold: bool, speedup: float, duration_s: float) -> dict:
    """One firmware-model run against a UDP sink; its summary plus the time to its endpoint lines."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    port = sink.getsockname()[1]
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as tmp:
        t0 = time.monotonic()
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hil.cli.firmware_model",
                "--fleet",
                fleet,
                "--connect",
                f"udpout:127.0.0.1:{port}",
                "--speedup",
                str(speedup),
                "--duration",
                str(duration_s),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env=_env(cold, tmp),
        )
        first_line = proc.stdout.readline()
        t_line = time.monotonic() - t0
        out, err = proc.communicate(timeout=600)
    sink.close()
    line = next((ln for ln in err.splitlines() if " summary " in ln), None)
    if proc.returncode != 0 or line is None:
        return {"error": f"exit {proc.returncode}: {err[-400:]}", "first_line": first_line}
    summary = json.loads(line.split(" summary ", 1)[1])
    summary["endpoint_line_s"] = t_line
    return summary


def station_run(fleet: str, cold: bool) -> dict:
    with tempfile.TemporaryDirectory(prefix="numba-cold-") as tmp:
        p = subprocess.run(
            [sys.executable, "-c", _STATION, fleet],
            capture_output=True,
            text=True,
            cwd=ROOT,
            env=_env(cold, tmp),
        )
    if p.returncode != 0:
        return {"error": p.stderr[-400:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--fleet",
        action="append",
        help="fleet files (default: examples/paper-ideal.toml and examples/paper.toml)",
    )
    ap.add_argument("--runs", type=int, default=2, help="runs per fleet and cache state (default 2)")
    ap.add_argument("--speedup", type=float, default=1.0, help="firmware-model --speedup (default 1)")
    ap.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run (default 3)")
    args = ap.parse_args(argv)
    fleets = args.fleet or ["examples/paper-ideal.toml", "examples/paper.toml"]
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; speedup {args.speedup:g}, "
        f"{args.duration:g} s per run",
        flush=True,
    )
    print("== vehicle side: firmware-model, the first ticks after its endpoint line (wall ms late) ==")
    for fleet in fleets:
        for cold in (True, False):
            rows = [vehicle_run(fleet, cold, args.speedup, args.duration) for _ in range(args.runs)]
            label = "cold cache" if cold else "warm cache"
            for r in rows:
                if "error" in r:
                    print(f"{fleet} {label}: {r['error']}")
                    continue
                print(
                    f"{fleet} {label}: endpoint line after {r['endpoint_line_s']:.1f} s; first tick "
                    f"{r['first_tick_lateness_ms']:.2f} ms late; first second max {r['startup_max_lateness_ms']:.2f} ms; "
                    f"run max {r['lateness_ms']['max']:.2f} ms, p99 {r['lateness_ms']['p99']:.2f} ms; "
                    f"slips {r['slips']}; overruns {r['overruns']} of {r['ticks']} ticks",
                    flush=True,
                )
    print()
    print("== station side: RealtimeStation's construction (after the bench's epoch), wall s ==")
    for fleet in fleets:
        for cold in (True, False):
            rows = [station_run(fleet, cold) for _ in range(args.runs)]
            ok = [r for r in rows if "error" not in r]
            if not ok:
                print(f"{fleet}: {rows[0]['error']}")
                continue
            w = statistics.median(r["warm_up"] for r in ok)
            s = statistics.median(r["shape_targets"] for r in ok)
            print(
                f"{fleet} {'cold cache' if cold else 'warm cache'}: _warm_up {w:.3f} s + shape_targets {s:.3f} s "
                f"= {w + s:.3f} s; the bench's first guidance update about {max(0.0, w + s - 0.3):.2f} s late "
                f"(median of {len(ok)})",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
