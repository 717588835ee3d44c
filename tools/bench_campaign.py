"""Benchmarks of campaigns (``gcs sweep``): prints figures, asserts nothing.

    python tools/bench_campaign.py [--workers 2] [--ideal-flights 100] [--paper-flights 40] [--rounds 2]
                                   [--scale 100,1000,10000] [--skip-scale]

On one LocalCluster (``hil.campaign.run.open_client``, one single-threaded worker process each),
side by side in one run, after the machine's own ceiling (the same flights without Dask, in
one process alone and in N processes at once: on a shared machine no campaign does better):

1. **Throughput**: runs per minute of ``examples/paper-ideal.toml`` and of ``examples/paper.toml``
   on the workers, through the campaign's own execution (``hil.campaign.run.execute``: task
   submission, the table written as it grows), against the same flights flown one at a time on
   one worker of the same cluster (single-run times: the event-loop core, ``summary.wall_s``,
   and the whole task). Parallel efficiency = sum of single-run times / (workers x wall time),
   in interleaved rounds (one at a time, then in parallel) so that both see the same machine.
2. **Per-flight cost in a warm worker**, split into its stages (the fleet built from the base
   and the variation, preflight, the lockstep's setup, its event loop, summary, the row), with
   the real-time factors (simulated seconds / wall seconds), and the functions the time goes to
   (cProfile in the worker, by own time).
3. **Scale**: a trivially cheap task with a realistic row (160 columns) for 100 .. 10 000
   flights: the campaign's time per task (scheduler, results, table), plain Dask's
   (submit + as_completed, no table), the table's Arrow memory, Parquet and CSV sizes, and the
   client process's memory growth.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import multiprocessing
import os
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

import psutil
from distributed import as_completed

from hil.campaign import worker as campaign_worker
from hil.campaign.run import execute, open_client
from hil.campaign.spec import BaseFleet, Run, run_id
from hil.campaign.table import CampaignTable, summary_row
from hil.campaign.worker import CampaignSetup, fly, pack_row, unpack_row
from hil.compose import station_config
from hil.fleet import load_fleet
from hil.lockstep.simulation import run_lockstep

ROOT = Path(__file__).resolve().parents[1]
FLEETS = {"ideal": ROOT / "examples" / "paper-ideal.toml", "paper": ROOT / "examples" / "paper.toml"}
BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
N_METRICS = 150  # the cheap task's float columns (an ideal flight's row has 165 columns)


def _fly_many(path: str, n: int) -> float:
    """Wall seconds per flight of ``n`` flights of a fleet file in this process, after a warm one."""
    config = load_fleet(path)
    run_lockstep(config)
    t0 = time.perf_counter()
    for _ in range(n):
        run_lockstep(config)
    return (time.perf_counter() - t0) / n


def machine_ceiling(path: Path, n_procs: int, n: int) -> tuple[float, float, float]:
    """The same flights without Dask: in one process alone, then in ``n_procs`` processes at once
    (single-threaded BLAS, as in a Dask worker). The speed-up this machine gives right now is the
    ceiling of any parallel efficiency measured here (shared cores, memory, other users)."""
    os.environ.update({k: "1" for k in BLAS_THREADS})  # for the children, before they import numpy
    with multiprocessing.get_context("spawn").Pool(n_procs) as pool:
        alone = pool.apply(_fly_many, (str(path), n))
        together = pool.starmap(_fly_many, [(str(path), n)] * n_procs)
    per_flight = statistics.mean(together) / n_procs
    return alone, per_flight, alone / per_flight


def _runs(base: BaseFleet, n: int, tag: str) -> list[Run]:
    """``n`` seeds of the base fleet as they are; ``tag`` keeps the task keys of two phases apart."""
    return [Run((), seed, run_id(base.sha256, (("bench", tag),), seed), 0) for seed in range(1, n + 1)]


def single_runs(client, base: BaseFleet, runs: list[Run], worker: str) -> list[dict]:
    """Each flight alone: one task at a time, on one worker, the others idle."""
    rows = []
    for r in runs:
        f = client.submit(
            fly,
            base.sha256,
            r.overrides,
            r.seed,
            r.run_id,
            None,
            key="bench-single-" + r.run_id,
            workers=[worker],
            allow_other_workers=False,
        )
        rows.append(unpack_row(f.result()))
        f.release()
    return rows


class OtherLoad:
    """Cores kept busy by processes other than this one and its children (the workers) meanwhile:
    on a shared machine, the figures above are only as good as this is small."""

    def __enter__(self):
        self.t0, self.all0, self.ours0 = time.monotonic(), self._busy_all(), self._busy_ours()
        return self

    def __exit__(self, *exc):
        wall = time.monotonic() - self.t0
        self.cores = max(0.0, (self._busy_all() - self.all0) - (self._busy_ours() - self.ours0)) / wall

    @staticmethod
    def _busy_all() -> float:
        t = psutil.cpu_times()
        return t.user + t.nice + t.system + getattr(t, "irq", 0.0) + getattr(t, "softirq", 0.0)

    @staticmethod
    def _busy_ours() -> float:
        me = psutil.Process()
        total = sum(me.cpu_times()[:2])
        for child in me.children(recursive=True):
            try:
                total += sum(child.cpu_times()[:2])
            except psutil.NoSuchProcess:
                pass
        return total


def throughput(client, name: str, n: int, n_workers: int, rounds: int, out: Path) -> dict:
    """``rounds`` times: n / rounds flights one at a time, then as many through the campaign, so
    that both see the same machine (a shared VM's speed drifts by tens of % within minutes)."""
    base = BaseFleet.read(FLEETS[name])
    client.register_plugin(CampaignSetup(base))  # the workers' one-off setup, not timed
    worker = min(client.scheduler_info()["workers"])
    m = max(1, n // rounds)
    single, walls, effs, effs_core, failed = [], [], [], [], 0
    serial_load, parallel_load = [], []
    for k in range(rounds):
        with OtherLoad() as load:
            these = single_runs(client, base, _runs(base, m, f"single-{k}"), worker)
        serial_load.append(load.cores)
        errors = [r["error"] for r in these if r["error"]]
        if errors:
            raise SystemExit(f"{name}: {len(errors)} flights failed: {errors[0]}")
        with OtherLoad() as load:
            outcome = execute(
                client, base, _runs(base, m, f"parallel-{k}"), CampaignTable(out / f"{name}-{k}", [])
            )
        parallel_load.append(load.cores)
        single += these
        walls.append(outcome.wall_s)
        failed += outcome.failed
        effs.append(sum(r["run_wall_s"] for r in these) / (n_workers * outcome.wall_s))
        effs_core.append(sum(r["wall_s"] for r in these) / (n_workers * outcome.wall_s))
    wall = sum(walls)
    return {
        "name": name,
        "n": m * rounds,
        "rounds": rounds,
        "wall_s": wall,
        "failed": failed,
        "runs_per_min": m * rounds / wall * 60.0,
        "eff_task": statistics.median(effs),
        "effs": effs,
        "eff_core": statistics.median(effs_core),
        "sim_s": single[0]["sim_s"],
        "single": single,
        "core_sum_s": sum(r["wall_s"] for r in single),
        "task_sum_s": sum(r["run_wall_s"] for r in single),
        "other_serial": max(serial_load),
        "other_parallel": max(parallel_load),
    }


# -- per-flight breakdown (runs inside a worker) ----------------------------------------------------
def breakdown(base_sha256: str, seeds: list[int]) -> dict:
    """Time each stage of ``hil.campaign.worker.fly`` for ``seeds``, then profile them (worker side)."""
    base = campaign_worker._BASES[base_sha256]
    stages: dict[str, list[float]] = {
        k: [] for k in ("fleet", "preflight", "setup", "event_loop", "summary", "row", "task")
    }
    for seed in seeds:
        t0 = time.perf_counter()
        config = base.config({}, seed)
        t1 = time.perf_counter()
        warnings = campaign_worker._preflight(station_config(config))
        t2 = time.perf_counter()
        result = run_lockstep(config)
        t3 = time.perf_counter()
        result.summary["preflight_warnings"] = list(warnings)
        summary_row(result.summary, set())
        t4 = time.perf_counter()
        s = result.summary
        stages["fleet"].append(t1 - t0)
        stages["preflight"].append(t2 - t1)
        stages["setup"].append(s["setup_s"])
        stages["event_loop"].append(s["wall_s"])
        stages["summary"].append((t3 - t2) - s["setup_s"] - s["wall_s"])
        stages["row"].append(t4 - t3)
        stages["task"].append(t4 - t0)
    prof = cProfile.Profile()
    prof.enable()
    for seed in seeds:
        campaign_worker.fly(base_sha256, (), seed, "profile")
    prof.disable()
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(12)
    return {"stages": {k: statistics.median(v) for k, v in stages.items()}, "profile": text.getvalue()}


# -- scale ------------------------------------------------------------------------------------------
def cheap_flight(base_sha256, overrides, seed, rid, keep_dir=None):
    """A trivially cheap task with a row shaped like a flight's (seed, a varied key, 150 numbers)."""
    row = {
        "run_id": rid,
        "seed": seed,
        **dict(overrides),
        "error": None,
        "run_wall_s": 0.0,
        "worker": "w",
        "fleet": "paper-ideal",
        "source": "examples/paper-ideal.toml",
    }
    row.update({f"metric.{i}": seed * 1e-3 + i / 7.0 for i in range(N_METRICS)})
    return pack_row(row)


def scale(client, sizes: list[int], out: Path) -> list[dict]:
    base = BaseFleet.read(FLEETS["ideal"])
    proc = psutil.Process()
    results = []
    for n in sizes:
        runs = [Run((("x", i),), 1, run_id(base.sha256, (("x", i), ("scale", n)), 1), i) for i in range(n)]
        rss0 = proc.memory_info().rss
        table = CampaignTable(out / f"scale-{n}", ["x"])
        outcome = execute(client, base, runs, table, warm=False, task=cheap_flight)
        rss1 = proc.memory_info().rss
        # plain Dask: the same tasks (other keys), submitted and collected, no table
        t0 = time.perf_counter()
        futures = [
            client.submit(
                cheap_flight, base.sha256, r.overrides, r.seed, r.run_id, None, key="bench-plain-" + r.run_id
            )
            for r in runs
        ]
        for f, _row in as_completed(futures, with_results=True):
            f.release()
        plain_s = time.perf_counter() - t0
        folder = out / f"scale-{n}"
        results.append(
            {
                "n": n,
                "wall_s": outcome.wall_s,
                "plain_s": plain_s,
                "flushes": table.flushes,
                "arrow_mb": table.table.nbytes / 1e6,
                "columns": table.table.num_columns,
                "parquet_mb": (folder / "table.parquet").stat().st_size / 1e6,
                "csv_mb": (folder / "table.csv").stat().st_size / 1e6,
                "rss_mb": (rss1 - rss0) / 1e6,
                "rows": table.n_rows,
            }
        )
        del futures
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--workers", type=int, default=os.cpu_count() or 2, help="LocalCluster workers (default: the cores)"
    )
    ap.add_argument(
        "--ideal-flights", type=int, default=100, help="flights of paper-ideal.toml per phase (default 100)"
    )
    ap.add_argument(
        "--paper-flights", type=int, default=40, help="flights of paper.toml per phase (default 40)"
    )
    ap.add_argument(
        "--rounds", type=int, default=2, help="interleaved rounds of the throughput figures (default 2)"
    )
    ap.add_argument(
        "--ceiling-flights", type=int, default=10, help="flights per process for the ceiling (default 10)"
    )
    ap.add_argument(
        "--breakdown-flights", type=int, default=10, help="flights timed stage by stage (default 10)"
    )
    ap.add_argument("--scale", default="100,1000,10000", help="scale sizes (default 100,1000,10000)")
    ap.add_argument("--skip-scale", action="store_true")
    args = ap.parse_args(argv)
    print(
        f"machine: {os.cpu_count()} cores, load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}; "
        f"python {sys.version.split()[0]}",
        flush=True,
    )
    print(
        f"== 0. the machine's ceiling: the same flights without Dask, alone and {args.workers} processes at once =="
    )
    ceilings = {}
    for name in FLEETS:
        alone, together, speedup = machine_ceiling(FLEETS[name], args.workers, args.ceiling_flights)
        ceilings[name] = speedup / args.workers
        print(
            f"{name:>5}: {alone * 1e3:.0f} ms a flight alone, {together * 1e3:.0f} ms a flight with {args.workers} "
            f"processes at once: {speedup:.2f}x, {ceilings[name]:.0%} parallel efficiency at best",
            flush=True,
        )
    with tempfile.TemporaryDirectory() as tmp, open_client(n_workers=args.workers) as client:
        out = Path(tmp)
        print(f"LocalCluster: {args.workers} worker processes x 1 thread", flush=True)
        print("\n== 1. throughput: the campaign on the workers vs the same flights one at a time ==")
        rows = []
        for name, n in (("ideal", args.ideal_flights), ("paper", args.paper_flights)):
            r = throughput(client, name, n, args.workers, args.rounds, out)
            rows.append(r)
            print(
                f"{name:>5} ({FLEETS[name].name}, {r['sim_s']:g} s simulated): {r['n']} flights in {r['wall_s']:.2f} s "
                f"= {r['runs_per_min']:.0f} runs/min on {args.workers} workers ({r['failed']} failed)"
            )
            print(
                f"       one at a time: event-loop core {r['core_sum_s']:.2f} s in all "
                f"(median {statistics.median(x['wall_s'] for x in r['single']) * 1e3:.0f} ms), whole task "
                f"{r['task_sum_s']:.2f} s (median {statistics.median(x['run_wall_s'] for x in r['single']) * 1e3:.0f} ms)"
            )
            print(
                f"       parallel efficiency (median of {r['rounds']} rounds, each one at a time then in parallel): "
                f"{r['eff_task']:.1%} against the whole tasks (rounds {', '.join(f'{e:.0%}' for e in r['effs'])}; "
                f"{r['eff_task'] / ceilings[name]:.0%} of the machine's ceiling), {r['eff_core']:.1%} against the cores alone"
            )
            print(
                f"       other processes on the machine meanwhile: at most {r['other_serial']:.2f} cores busy (one at a "
                f"time), {r['other_parallel']:.2f} (in parallel)",
                flush=True,
            )

        print("\n== 2. per-flight cost in a warm worker (medians) ==")
        worker = min(client.scheduler_info()["workers"])
        for r in rows:
            base = BaseFleet.read(FLEETS[r["name"]])
            b = client.submit(
                breakdown,
                base.sha256,
                list(range(1, args.breakdown_flights + 1)),
                workers=[worker],
                pure=False,
            ).result()
            st, sim = b["stages"], r["sim_s"]
            parts = ", ".join(f"{k} {v * 1e3:.1f}" for k, v in st.items() if k != "task")
            print(
                f"{r['name']:>5}: {st['task'] * 1e3:.1f} ms a flight = {sim / st['task']:.0f}x real time "
                f"(event loop alone {st['event_loop'] * 1e3:.1f} ms = {sim / st['event_loop']:.0f}x)"
            )
            print(f"       stages [ms]: {parts}")
            print("       where the time goes (cProfile in the worker, by own time):")
            lines = [
                ln
                for ln in b["profile"].splitlines()
                if ln.strip() and not ln.lstrip().startswith(("Ordered", "List"))
            ]
            head = next(i for i, ln in enumerate(lines) if "ncalls" in ln)
            for ln in lines[head : head + 11]:
                print("         " + ln.strip()[:150])
            sys.stdout.flush()

        if not args.skip_scale:
            print("\n== 3. scale: a trivially cheap task, a 160-column row ==")
            print(
                f"{'flights':>8} {'campaign':>9} {'per task':>9} {'plain dask':>11} {'per task':>9} "
                f"{'flushes':>8} {'arrow':>8} {'parquet':>8} {'csv':>8} {'client rss':>11}"
            )
            for s in scale(client, [int(x) for x in args.scale.split(",")], out):
                print(
                    f"{s['n']:>8} {s['wall_s']:>8.2f}s {s['wall_s'] / s['n'] * 1e3:>7.2f}ms {s['plain_s']:>10.2f}s "
                    f"{s['plain_s'] / s['n'] * 1e3:>7.2f}ms {s['flushes']:>8} {s['arrow_mb']:>6.2f}MB "
                    f"{s['parquet_mb']:>6.2f}MB {s['csv_mb']:>6.2f}MB {s['rss_mb']:>+9.1f}MB",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
