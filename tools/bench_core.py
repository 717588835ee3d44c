"""Benchmarks of the physics core: prints figures, asserts nothing.

    python tools/bench_core.py [--repeats N]

1. The paper scenario's real-time factor in lockstep (target >= 100x: 30 s simulated in at
   most 0.3 s of wall time at a 100 Hz loop). Wall time is the event loop only; the one-off
   setup (servo design, JIT cache load) is printed beside it.
   The same with the emulated avionics (target >= 100x too).
2. ``velocity_field`` time per call for n = 10..10000 with the fitted growth exponent, and the
   peak memory at n = 10000 (tools/bench_potential.py, run as a subprocess so its memory
   figure is its own).

``--all`` then runs the benchmarks of the full stack and of real time, each a script of its own: ``tools/bench_lockstep.py``
(the full stack in lockstep, warm and cold, and the whole ``gcs --lockstep`` process),
``tools/bench_station.py`` (the real-time station's cost per vehicle) and
``tools/bench_cold_start.py`` (the first real-time ticks on a cold and a warm numba cache).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path


def emulated_variant(cfg):
    """The paper scenario with the emulated SH7145F avionics (the lockstep benchmark's second fleet)."""
    import dataclasses

    vehicles = tuple(dataclasses.replace(v, avionics="emulated") for v in cfg.vehicles)
    return dataclasses.replace(cfg, vehicles=vehicles, position_source="gps", name="paper-emulated")


def bench_lockstep(
    repeats: int, cfg=None, title="paper scenario (3 UAVs, 100 Hz loop, guidance 50 Hz, 30 s)"
) -> None:
    from hil.fleet import load_fleet
    from hil.lockstep.simulation import run_lockstep

    cfg = cfg or load_fleet()
    t0 = time.perf_counter()
    first = run_lockstep(cfg)  # warm: servo design memoised, JIT kernels loaded
    cold = time.perf_counter() - t0
    walls, setups = [], []
    for _ in range(repeats):
        r = run_lockstep(cfg)
        walls.append(r.summary["wall_s"])
        setups.append(r.summary["setup_s"])
    sim = first.summary["sim_s"]
    med = statistics.median(walls)
    print(f"== lockstep: {title} ==")
    print(f"first run in this process (incl. servo design + JIT load): {cold:.3f} s")
    print(
        f"event loop wall time over {repeats} runs: median {med:.3f} s, min {min(walls):.3f} s, max {max(walls):.3f} s"
    )
    print(f"real-time factor: median {sim / med:.0f}x, best {sim / min(walls):.0f}x   (target >= 100x)")
    print(
        f"events per run: {first.summary['events_run']}, per-event cost {med / first.summary['events_run'] * 1e6:.1f} us"
    )
    print(f"setup per run after the first: median {statistics.median(setups) * 1e3:.1f} ms")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="lockstep repeats (default 7)")
    ap.add_argument("--skip-potential", action="store_true", help="only the lockstep figure")
    ap.add_argument(
        "--all",
        action="store_true",
        help="then run tools/bench_lockstep.py, bench_station.py and bench_cold_start.py (minutes)",
    )
    args = ap.parse_args(argv)
    bench_lockstep(args.repeats)
    print()
    from hil.fleet import load_fleet

    bench_lockstep(
        args.repeats,
        emulated_variant(load_fleet()),
        "paper scenario with emulated avionics (GPS, IMU, A/D, fixed-point estimator and servo)",
    )
    code = 0
    if not args.skip_potential:
        print(flush=True)
        script = Path(__file__).with_name("bench_potential.py")
        code = subprocess.call([sys.executable, str(script)])
    if args.all:
        for name in ("bench_lockstep.py", "bench_station.py", "bench_cold_start.py"):
            print(flush=True)
            code = subprocess.call([sys.executable, str(Path(__file__).with_name(name))]) or code
    return code


if __name__ == "__main__":
    raise SystemExit(main())
