"""Benchmarks of ``gcs --lockstep``: prints figures, asserts nothing.

    python tools/bench_lockstep.py [--fleet FILE] [--repeats N] [--profile] [--process-only]

1. **The full stack in lockstep** (default ``examples/paper.toml``: MAVLink bytes through the
   MU-2-429 radio model, emulated SH7145F avionics) in this process: the real-time factor of
   the event loop (``summary.json`` ``wall_s``) on the first run (cold: the servo design and
   the numba kernels' cache load happen in it, as in a fresh ``gcs`` process; they are in
   ``setup_s``) and on the runs after it (warm). Target >= 100x warm. The CPU seconds of the
   whole ``run_lockstep`` call are printed beside the wall figures: on a machine shared with
   other work the wall figure includes time the process was not running. ``--profile`` adds
   the warm run's cProfile, top functions by own time.
2. **The same fleet cold in a fresh process** with an empty numba cache (``NUMBA_CACHE_DIR``
   a new temporary folder): what a first run after a fresh clone pays to compile.
3. **The whole process** of ``gcs --fleet F --lockstep`` for the ideal paper fleet
   (``examples/paper-ideal.toml``), as a subprocess: its wall time with ``--no-figures`` and with
   the figures, against the core's own figure (``wall_s``) and setup (``setup_s``) from the
   same run's ``summary.json``; then where the rest goes, from a fresh interpreter that times
   each stage ``gcs`` runs (imports, fleet file, preflight forecast, run_lockstep with its
   setup and loop, summary, the npz/csv, the figures).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GCS = [sys.executable, "-m", "hil.cli.gcs"]

# A fresh interpreter that does what `gcs --lockstep` does (hil/cli/gcs.py fly/_lockstep), one
# stage at a time, and prints each stage's wall seconds as JSON.
_STAGES = r"""
import json, sys, time
t = {}
t0 = time.perf_counter()
import hil.cli.gcs  # the console script's import (argument parser, fleet schema, campaign CLI)
t['import hil.cli.gcs'] = time.perf_counter() - t0
t1 = time.perf_counter()
from gcs.preflight import forecast
from hil.compose import station_config
from hil.lockstep.simulation import run_lockstep
from hil.summary import write_outputs
t['import lockstep modules'] = time.perf_counter() - t1
from hil.fleet import load_fleet
t1 = time.perf_counter(); cfg = load_fleet(sys.argv[1]); t['load_fleet'] = time.perf_counter() - t1
t1 = time.perf_counter(); forecast(station_config(cfg)); t['preflight forecast'] = time.perf_counter() - t1
t1 = time.perf_counter(); r = run_lockstep(cfg); whole = time.perf_counter() - t1
t['run_lockstep: setup (vehicles, servo design, JIT cache load)'] = r.summary['setup_s']
t['run_lockstep: event loop (wall_s)'] = r.summary['wall_s']
t['run_lockstep: summary'] = whole - r.summary['setup_s'] - r.summary['wall_s']
t1 = time.perf_counter(); write_outputs(r, sys.argv[2], figures=False); t['timeseries.npz/.csv, summary.json'] = time.perf_counter() - t1
t1 = time.perf_counter(); import hil.plots.run; t['import hil.plots.run (matplotlib)'] = time.perf_counter() - t1
t1 = time.perf_counter(); hil.plots.plot_run(r.timeseries, sys.argv[2]); t['figures (fig7-9.png)'] = time.perf_counter() - t1
t['total in the interpreter'] = time.perf_counter() - t0
print(json.dumps(t))
"""


def _load(path):
    from hil.fleet import load_fleet

    return load_fleet(path)


class _LoopCpu:
    """Wraps ``Scheduler.run_until`` (the event loop ``wall_s`` times) to time its CPU seconds too:
    on a shared machine wall time includes time the process waited for a core."""

    def __init__(self) -> None:
        from link.scheduler import Scheduler

        self.cls, self.original, self.cpu_s = Scheduler, Scheduler.run_until, []
        bench = self

        def run_until(sched, *a, **kw):
            c0 = time.process_time()
            try:
                return bench.original(sched, *a, **kw)
            finally:
                bench.cpu_s.append(time.process_time() - c0)

        Scheduler.run_until = run_until

    def close(self) -> None:
        self.cls.run_until = self.original


def bench_full_stack(fleet: str, repeats: int, profile: bool) -> None:
    from hil.lockstep.simulation import run_lockstep

    cfg = _load(fleet)
    rows = []
    loop_cpu = _LoopCpu()
    try:
        for _k in range(1 + repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            r = run_lockstep(cfg)
            rows.append(
                (
                    r.summary["wall_s"],
                    r.summary["setup_s"],
                    time.perf_counter() - w0,
                    time.process_time() - c0,
                    loop_cpu.cpu_s[-1],
                )
            )
    finally:
        loop_cpu.close()
    sim = r.summary["sim_s"]
    print(
        f"== lockstep, full stack: {fleet} ({len(cfg.vehicles)} vehicles, [link] mode {cfg.link.mode}, "
        f"avionics {cfg.vehicles[0].avionics}, {sim:g} s simulated) =="
    )
    loop, setup, call, cpu, lcpu = rows[0]
    print(
        f"cold (first run in this process): event loop {loop:.3f} s wall = {sim / loop:.0f}x real time "
        f"({lcpu:.3f} s CPU = {sim / lcpu:.0f}x); setup {setup:.3f} s; whole run_lockstep call {call:.3f} s wall, "
        f"{cpu:.3f} s CPU ({sim / call:.0f}x over the whole call)"
    )
    warm = rows[1:]
    loops = [r[0] for r in warm]
    med, med_cpu = statistics.median(loops), statistics.median(r[4] for r in warm)
    print(
        f"warm (runs 2..{len(rows)}): event loop median {med:.3f} s wall = {sim / med:.0f}x real time "
        f"(best {sim / min(loops):.0f}x, worst {sim / max(loops):.0f}x), {med_cpu:.3f} s CPU = {sim / med_cpu:.0f}x "
        f"(target >= 100x); setup median {statistics.median(r[1] for r in warm) * 1e3:.0f} ms; whole call median "
        f"{statistics.median(r[2] for r in warm):.3f} s wall, {statistics.median(r[3] for r in warm):.3f} s CPU"
    )
    print(
        f"events per run {r.summary['events_run']}, {med_cpu / r.summary['events_run'] * 1e6:.1f} us CPU per event (warm)"
    )
    if profile:
        from link.scheduler import Scheduler

        pr, original = cProfile.Profile(), Scheduler.run_until

        def profiled(sched, *a, **kw):  # the event loop only, not the setup
            pr.enable()
            try:
                return original(sched, *a, **kw)
            finally:
                pr.disable()

        Scheduler.run_until = profiled
        try:
            run_lockstep(cfg)
        finally:
            Scheduler.run_until = original
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(18)
        print("cProfile of one warm run's event loop, by own time (cProfile's overhead inflates the total):")
        print("\n".join(ln for ln in s.getvalue().splitlines() if ln.strip())[:6000])


def bench_cold_cache(fleet: str) -> None:
    code = (
        "import json, sys, time; t0 = time.perf_counter(); from hil.fleet import load_fleet; "
        "from hil.lockstep.simulation import run_lockstep; t1 = time.perf_counter(); "
        "r = run_lockstep(load_fleet(sys.argv[1])); "
        "print(json.dumps({'imports': t1 - t0, 'call': time.perf_counter() - t1, "
        "'setup_s': r.summary['setup_s'], 'wall_s': r.summary['wall_s'], 'sim_s': r.summary['sim_s']}))"
    )
    print(f"== lockstep in a fresh process: {fleet} ==")
    for label, cache in (
        ("cold numba cache (empty NUMBA_CACHE_DIR)", True),
        ("warm numba cache (the project's)", False),
    ):
        with tempfile.TemporaryDirectory(prefix="numba-cold-") as tmp:
            env = dict(os.environ)
            if cache:
                env["NUMBA_CACHE_DIR"] = tmp
            w0 = time.perf_counter()
            out = subprocess.run(
                [sys.executable, "-c", code, fleet], capture_output=True, text=True, env=env, cwd=ROOT
            )
            whole = time.perf_counter() - w0
        if out.returncode != 0:
            print(f"{label}: failed: {out.stderr[-500:]}")
            continue
        d = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"{label}: process {whole:.2f} s; imports {d['imports']:.2f} s; setup {d['setup_s']:.2f} s; "
            f"event loop {d['wall_s']:.3f} s = {d['sim_s'] / d['wall_s']:.0f}x real time "
            f"({d['sim_s'] / d['call']:.1f}x over run_lockstep's whole call)"
        )


def bench_process(fleet: str) -> None:
    print(f"== the whole process: gcs --fleet {fleet} --lockstep ==")
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as tmp:
        for label, extra in (("--no-figures", ["--no-figures"]), ("with figures", [])):
            out = Path(tmp) / label.strip("-").replace(" ", "-")
            w0 = time.perf_counter()
            p = subprocess.run(
                GCS + ["--fleet", fleet, "--lockstep", "--quiet", "--out", str(out), *extra],
                capture_output=True,
                text=True,
                cwd=ROOT,
            )
            whole = time.perf_counter() - w0
            if p.returncode != 0:
                print(f"{label}: exit {p.returncode}: {p.stderr[-500:]}")
                continue
            s = json.loads((out / "summary.json").read_text())
            print(
                f"{label}: process {whole:.2f} s wall for {s['sim_s']:g} s simulated; the core's own figure "
                f"wall_s {s['wall_s']:.3f} s ({s['realtime_factor']:.0f}x), setup_s {s['setup_s']:.2f} s; "
                f"everything else {whole - s['wall_s'] - s['setup_s']:.2f} s"
            )
        p = subprocess.run(
            [sys.executable, "-c", _STAGES, fleet, str(Path(tmp) / "stages")],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
    if p.returncode != 0:
        print(f"stages: failed: {p.stderr[-800:]}")
        return
    stages = json.loads(p.stdout.strip().splitlines()[-1])
    print("where the time goes (one fresh interpreter doing gcs's stages in order, wall seconds):")
    for name, sec in stages.items():
        print(f"  {sec:7.3f} s  {name}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--fleet", default="examples/paper.toml", help="the full-stack fleet (default examples/paper.toml)"
    )
    ap.add_argument(
        "--process-fleet",
        default="examples/paper-ideal.toml",
        help="the fleet of the whole-process figure (default examples/paper-ideal.toml)",
    )
    ap.add_argument("--repeats", type=int, default=5, help="warm runs after the first (default 5)")
    ap.add_argument("--profile", action="store_true", help="print a cProfile of one warm full-stack run")
    ap.add_argument("--process-only", action="store_true", help="only the whole-process figure (3.)")
    args = ap.parse_args(argv)
    os.chdir(ROOT)
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")  # for the subprocesses: one core each, as the test suite runs
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", flush=True)
    if not args.process_only:
        bench_full_stack(args.fleet, args.repeats, args.profile)
        print(flush=True)
        bench_cold_cache(args.fleet)
        print(flush=True)
    bench_process(args.process_fleet)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
