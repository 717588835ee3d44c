"""The benchmark harness (pyperf): whole-process start-up and warm loop speed, against targets.

    python tools/bench.py [--baseline TREE] [pyperf options: --fast, -p N, -n N, -o FILE.json]

``make bench`` runs it. pyperf gives what the hand-written median-of-N loops did not: warm-up
values that are thrown away, every value in a fresh worker process (``-p``), the machine's
state and the raw values in a JSON record (``-o FILE.json``; ``python -m pyperf stats FILE``
and ``python -m pyperf compare_to OLD.json NEW.json`` read it), and a warning when the values
are unstable (a loaded machine). Figures are printed; nothing is asserted.

Benchmarks (each a pyperf benchmark of its own name):

- ``start/no-figures``: the whole process ``gcs --lockstep --no-figures`` on the embedded
  ideal fleet (interpreter start, imports, set-up, the 30 s flight, writing its files), in
  the process's CPU seconds (user + system, from its rusage: on a machine shared with other
  work the wall time mostly measures the others), or wall seconds with ``--wall``;
- ``start/figures``: the same, drawing the figures;
- ``start/check-paper-radio``: ``gcs check --fleet examples/paper-radio.toml``;
- ``loop/ideal`` and ``loop/paper``: the event loop alone (``summary["wall_s"]``) of a warm
  ``run_lockstep`` in a worker that has flown the fleet once, for the embedded fleet and
  ``examples/paper.toml``; the table shows them as simulated seconds per wall second;
- ``campaign/ideal`` and ``campaign/paper-radio``: a campaign (``hil.campaign.run.execute``,
  the table written as it grows) of ``examples/paper-ideal.toml`` / ``examples/paper-radio.toml``
  on a LocalCluster of :data:`CAMPAIGN_WORKERS` worker processes, in a child process that
  starts the cluster and flies a warm-up campaign first (the workers' set-up, not timed): the
  wall seconds per flight of the timed campaign, shown as flights per minute (what
  ``tools/bench_campaign.py``'s throughput section measures, without its breakdown), and
  ``campaign/* (CPU)``, the CPU seconds a flight of the campaign's processes (client,
  scheduler, workers), shown as the flights a minute those cores would fly free of other work:
  on a shared machine the wall figure mostly measures the others;
- ``station/250``: the real-time station (``tools/bench_station.py``'s ``run_station``: 250
  synthetic vehicles over loopback UDP, guidance at 1 Hz, :data:`STATION_S` seconds) in a child
  process: its CPU seconds per guidance update per vehicle over the steady-state updates.

``--baseline TREE`` (a checkout of another commit, e.g. ``git worktree add /tmp/base d6c4bca``
or ``git archive d6c4bca | tar -x -C /tmp/base``) adds each ``start/*`` benchmark run on that
tree (``PYTHONPATH=TREE``, this interpreter and its packages) in the same run, so both are
measured under the same load; the table puts them side by side. The ``campaign/*`` and
``station/*`` benchmarks run the baseline tree's code the same way (its cluster's workers
inherit ``PYTHONPATH``); the loops are this tree's only.

The benchmarks that are one long child process a value (campaigns, the station: 10-30 s a
value) are run by the master itself, :data:`ROUNDS` rounds (``--rounds N``), each round the
baseline's value then this tree's, so that before and after see the same load; no pyperf
warm-up value (each child warms itself up first) and no loop calibration. Their values go into
the same JSON record as pyperf benchmarks. ``--only PREFIX`` picks benchmarks by name (``start/``, ``loop/``,
``campaign/``, ``station/``).

The table's rows and targets are those of the speed issue's table ("now" is that table's
figure, measured before this harness on the same 2-core machine); the station's row also
shows the largest fleet one core would carry at 1 Hz at that cost.
"""

from __future__ import annotations

import atexit
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pyperf

ROOT = Path(__file__).resolve().parents[1]
SIM_S = 30.0  # both fleets fly 30 simulated seconds

_GCS = "import sys; from hil.cli.gcs import main; raise SystemExit(main(sys.argv[1:]))"


def _commands(out: str, tree: Path) -> dict[str, list[str]]:
    fly = ["--lockstep", "--quiet", "--force", "--out", out]
    return {
        "start/no-figures": [*fly, "--no-figures"],
        "start/figures": fly,
        "start/check-paper-radio": ["check", "--fleet", str(tree / "examples" / "paper-radio.toml")],
    }


CAMPAIGN_WORKERS = 2  # the issue's campaign figures are on 2 cores
# name -> (fleet file, timed flights a value)
CAMPAIGN_FLIGHTS = {
    "campaign/ideal": ("paper-ideal.toml", 32),
    "campaign/paper-radio": ("paper-radio.toml", 8),
}
STATION_N = 250  # vehicles: one MAVLink network's worth
STATION_S = 12.0  # station seconds a value
# the fleet of issue 21: 2000 vehicles over 8 MAVLink networks (one server socket each)
STATION_BIG_N, STATION_BIG_NETWORKS = 2000, 8
STATION_BIG = f"station/{STATION_BIG_N}x{STATION_BIG_NETWORKS}"
ROUNDS = 3  # values of each child-process benchmark (a child process each), per tree

# name -> (what, the issue's "now", target, unit): "s" is whole-process seconds (lower is
# better), "x" simulated seconds per wall second (higher is better), "/min" flights per minute
# (higher), "ms" station CPU milliseconds per vehicle per update (lower)
TARGETS = {
    "start/no-figures": ("gcs --lockstep --no-figures, whole process, ideal fleet", "5.8 s", 1.0, "s"),
    "start/figures": ("the same with figures", "18.9 s", 3.0, "s"),
    "start/check-paper-radio": (
        "gcs check --fleet examples/paper-radio.toml, whole process",
        "3.4 s CPU",
        1.5,
        "s",
    ),
    "loop/ideal": ("ideal loop, warm", "160-366x", 1000.0, "x"),
    "loop/paper": ("examples/paper.toml loop, warm", "91-109x", 300.0, "x"),
    "campaign/ideal": ("campaign, ideal fleet, 2 cores", "561-852/min", 3000.0, "/min"),
    "campaign/paper-radio": ("campaign, examples/paper-radio.toml, 2 cores", "140-269/min", 600.0, "/min"),
    f"station/{STATION_N}": (
        "station CPU per vehicle per 1 Hz update",
        "1.13-1.43 ms",
        0.3,
        "ms",
    ),
    STATION_BIG: (
        f"the same, {STATION_BIG_N} vehicles over {STATION_BIG_NETWORKS} networks",
        "0.400-0.433 ms at 250 (sysids stopped at 250)",
        0.3,
        "ms",
    ),
}

# A campaign in a child process (this interpreter, the tree's code): the cluster, a warm-up
# campaign (the workers' set-up and first flights), then the timed one; prints wall s a flight.
_CAMPAIGN = r"""
import json, sys, tempfile, time
from pathlib import Path
import psutil
from hil.campaign.run import execute, open_client
from hil.campaign.spec import BaseFleet, Run, run_id
from hil.campaign.table import CampaignTable
fleet, n, workers = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
base = BaseFleet.read(fleet)
def runs(tag, k):
    return [Run((), s, run_id(base.sha256, (("bench", tag),), s), 0) for s in range(1, k + 1)]
def cpu():  # this process (client, scheduler) and the cluster's processes, user + system
    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.NoSuchProcess:
            pass
    return total
with tempfile.TemporaryDirectory() as tmp, open_client(n_workers=workers) as client:
    execute(client, base, runs("warm", 2 * workers), CampaignTable(Path(tmp) / "warm", []))
    c0, t0 = cpu(), time.perf_counter()
    out = execute(client, base, runs("timed", n), CampaignTable(Path(tmp) / "timed", []))
    wall, busy = time.perf_counter() - t0, cpu() - c0
if out.failed or out.flown != n:
    raise SystemExit(f"{out.failed} of {out.flown} flights failed: {out.errors}")
print(json.dumps({"value": wall / n, "cpu": busy / n}))
"""

# The real-time station with synthetic vehicles (tools/bench_station.py of the tree), over
# argv[4] MAVLink networks: a tree whose station has one network (no run_station networks=)
# cannot fly more than 250 and prints no value for more than one network.
_STATION = r"""
import importlib.util, inspect, json, sys
spec = importlib.util.spec_from_file_location("bench_station", sys.argv[1])
mod = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mod)
networks = int(sys.argv[4])
if "networks" not in inspect.signature(mod.run_station).parameters:
    if networks > 1:
        print(json.dumps({"skip": "one MAVLink network: sysids stop at 250"}))
        raise SystemExit(0)
    r = mod.run_station(int(sys.argv[2]), float(sys.argv[3]), True)
else:
    r = mod.run_station(int(sys.argv[2]), float(sys.argv[3]), True, networks=networks)
if "cpu_per_update_per_vehicle_s" not in r:
    raise SystemExit(f"no steady-state figure: {r['updates']} updates")
print(json.dumps({"value": r["cpu_per_update_per_vehicle_s"]}))
"""


def _loop_time(loops: int, fleet: str | None) -> float:
    """pyperf's time function: the event-loop wall time of ``loops`` warm flights."""
    from hil.fleet import load_fleet
    from hil.lockstep.simulation import run_lockstep

    cfg = load_fleet(fleet)
    run_lockstep(cfg)  # this worker's first flight: kernels loaded, designs read
    return sum(run_lockstep(cfg).summary["wall_s"] for _ in range(loops))


def _command_cpu(loops: int, command: list[str], env_extra: dict, cwd: str) -> float:
    """pyperf's time function for a whole process: the CPU seconds (user + system) that
    ``loops`` runs of ``command`` took, read from each child's own rusage (``os.wait4``).
    On a loaded machine this moves far less than the wall time."""
    env = {**os.environ, **env_extra}
    total = 0.0
    for _ in range(loops):
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=cwd)
        _pid, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        err = proc.stderr.read() if proc.stderr else b""
        if proc.stderr:
            proc.stderr.close()
        if proc.returncode != 0:
            raise RuntimeError(f"{command} exited {proc.returncode}: {err.decode(errors='replace')[-400:]}")
        total += usage.ru_utime + usage.ru_stime
    return total


def _child_figures(command: list[str], env_extra: dict, cwd: str) -> dict:
    """A benchmark that is a child process printing its own figures (a JSON object on its
    last line: ``value``, and for a campaign ``cpu``)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", **env_extra}
    proc = subprocess.run(command, capture_output=True, text=True, env=env, cwd=cwd)
    if proc.returncode != 0:
        raise RuntimeError(f"{command[:3]} exited {proc.returncode}: {(proc.stderr or proc.stdout)[-600:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _child_commands(tree: Path) -> dict[str, list[str]]:
    """The child-process benchmarks on ``tree``: argv after ``python -c``."""
    out = {
        name: [
            _CAMPAIGN,
            str(tree / "examples" / fleet),
            str(n),
            str(CAMPAIGN_WORKERS),
        ]
        for name, (fleet, n) in CAMPAIGN_FLIGHTS.items()
    }
    out[f"station/{STATION_N}"] = [
        _STATION,
        str(tree / "tools" / "bench_station.py"),
        str(STATION_N),
        str(STATION_S),
        "1",
    ]
    out[STATION_BIG] = [
        _STATION,
        str(tree / "tools" / "bench_station.py"),
        str(STATION_BIG_N),
        str(STATION_S),
        str(STATION_BIG_NETWORKS),
    ]
    return out


def _child_runs(name: str, tree: Path, label: str) -> dict[str, pyperf.Run]:
    """One value of a child-process benchmark on ``tree``, as pyperf runs (with the machine's
    state when it ended: load average, CPU frequency, ...): its figure under ``name``, and a
    campaign's CPU seconds a flight (client, scheduler and workers) under ``name (CPU)``."""
    argv = _child_commands(tree)[name]
    env_extra = {} if tree == ROOT else {"PYTHONPATH": str(tree)}
    figures = _child_figures([sys.executable, "-c", *argv], env_extra, str(tree))
    if "skip" in figures:
        print(f"{name}{label}: not run on {tree}: {figures['skip']}", flush=True)
    out = {}
    for key, suffix in (("value", ""), ("cpu", " (CPU)")):
        if key in figures:
            meta = {"name": name + suffix + label, "unit": "second", "loops": 1, "tree": str(tree)}
            out[name + suffix] = pyperf.Run([figures[key]], metadata=meta)
    return out


def _rounds(names: list[str], baseline_tree: Path | None, rounds: int, output: str | None):
    """The child-process benchmarks, interleaved: ``rounds`` times, each benchmark's baseline
    value then this tree's, so that both see the machine in the same state (on a shared machine
    its speed drifts by tens of % within minutes; pyperf's runner would run all of one tree's
    values before the other's). Each value is a fresh child process; its figure is its own
    (after its own warm-up). The runs go into ``output`` as pyperf benchmarks."""
    runs: dict[tuple[str, str], list] = {}
    trees = ([(baseline_tree, " (baseline)")] if baseline_tree is not None else []) + [(ROOT, "")]
    for k in range(rounds):
        for name in names:
            for tree, label in trees:
                for key, run in _child_runs(name, tree, label).items():
                    runs.setdefault((key, label), []).append(run)
                    print(f"{key}{label}: round {k + 1}/{rounds}: {run.values[0]:.4g} s", flush=True)
    results, baseline = {}, {}
    for (name, label), these in runs.items():
        bench = pyperf.Benchmark(these)
        if output:
            pyperf.add_runs(output, bench)
        (baseline if label else results)[name] = bench
    return results, baseline


def _add_cmdline_args(cmd: list[str], args) -> None:
    if args.wall:
        cmd.append("--wall")
    if args.baseline:
        cmd.extend(["--baseline", args.baseline])
    if args.only:
        cmd.extend(["--only", args.only])
    cmd.extend(["--rounds", str(args.rounds)])


def _start(runner, name: str, tree: Path | None, argv: list[str], wall: bool):
    """One start-up benchmark: the whole process on ``tree`` (None: this one), wall or CPU.
    The process runs in the tree's folder: ``python -c`` puts the working folder first on
    ``sys.path``, before ``PYTHONPATH``."""
    command = [sys.executable, "-c", _GCS, *argv]
    env_extra = {} if tree is None else {"PYTHONPATH": str(tree)}
    cwd = str(tree or ROOT)
    if wall:
        env = ["env", "-C", cwd, *(f"{k}={v}" for k, v in env_extra.items())]
        return runner.bench_command(name, [*env, *command])
    return runner.bench_time_func(name, _command_cpu, command, env_extra, cwd)


def _figure(unit: str, median: float) -> tuple[float, str]:
    """A benchmark's median (seconds, as pyperf keeps it) as the table's figure and its text."""
    if unit == "x":
        return SIM_S / median, f"{SIM_S / median:.0f}x"
    if unit == "/min":
        return 60.0 / median, f"{60.0 / median:.0f}/min"
    if unit == "ms":
        return median * 1e3, f"{median * 1e3:.3f} ms ({1.0 / median:,.0f} vehicles a core)"
    return median, f"{median:.2f} s"


def _free_cores(cpu_s: float) -> str:
    """A campaign's CPU seconds a flight as the flights a minute its cores would fly if they
    were free of other work and perfectly shared."""
    return f"{cpu_s * 1e3:.0f} ms a flight = {CAMPAIGN_WORKERS * 60.0 / cpu_s:.0f}/min on free cores"


def _row(name: str, results: dict, baseline: dict) -> str:
    what, issue_now, target, unit = TARGETS[name]
    higher = unit in ("x", "/min")
    goal = f">= {target:g}{unit}" if higher else f"<= {target:g} {unit}"
    bench = results.get(name)
    if bench is None:
        return f"| {what} | {issue_now} | | | | {goal} | not run |"
    now, fig = _figure(unit, bench.median())
    met = now >= target if higher else now <= target
    before = _figure(unit, baseline[name].median())[1] if name in baseline else ("n/a" if baseline else "")
    cpu = results.get(name + " (CPU)")
    if cpu is not None:  # what the workers' own CPU would give on free cores
        fig += f"; CPU {_free_cores(cpu.median())}"
        if name + " (CPU)" in baseline:
            before += f"; CPU {_free_cores(baseline[name + ' (CPU)'].median())}"
    return (
        f"| {what} | {issue_now} | {before} | {fig} | {len(bench.get_values())} | {goal} | "
        f"{'met' if met else 'NOT met'} |"
    )


def print_table(results: dict, baseline: dict, baseline_tree: str | None, clock: str) -> None:
    print()
    print(
        f"before: {baseline_tree or '(no --baseline)'}; after: {ROOT}; medians of pyperf's values; "
        f"start-up in {clock} seconds of the whole process, loops in simulated per wall seconds, "
        f"campaigns in flights per wall minute on {CAMPAIGN_WORKERS} workers, the station in CPU "
        f"per vehicle per update at {STATION_N} vehicles"
    )
    print("| what | the issue's now | before | after | values | target | |")
    print("|---|---|---|---|---|---|---|")
    for name in TARGETS:
        print(_row(name, results, baseline))


def main() -> int:
    runner = pyperf.Runner(add_cmdline_args=_add_cmdline_args)
    runner.argparser.add_argument(
        "--baseline", metavar="TREE", help="a checkout of the commit to compare the start-up figures with"
    )
    runner.argparser.add_argument(
        "--wall", action="store_true", help="time the start-up in wall seconds, not the process's CPU seconds"
    )
    runner.argparser.add_argument(
        "--only",
        metavar="PREFIX",
        help="only the benchmarks whose name starts with PREFIX (start/, loop/, campaign/, station/)",
    )
    runner.argparser.add_argument(
        "--rounds",
        type=int,
        default=ROUNDS,
        help=f"values of each campaign and station benchmark, interleaved with the baseline's (default {ROUNDS})",
    )
    args = runner.parse_args()
    out = tempfile.mkdtemp(prefix="bench-gcs-")  # each pyperf worker process makes its own
    atexit.register(shutil.rmtree, out, ignore_errors=True)
    baseline_tree = Path(args.baseline).resolve() if args.baseline else None
    results: dict = {}
    baseline: dict = {}
    for name, argv in _commands(out, ROOT).items():
        if args.only and not name.startswith(args.only):
            continue
        if baseline_tree is not None:
            base_argv = _commands(out, baseline_tree)[name]
            b = _start(runner, f"{name} (baseline)", baseline_tree, base_argv, args.wall)
            if b is not None:
                baseline[name] = b
        r = _start(runner, name, None, argv, args.wall)
        if r is not None:
            results[name] = r
    for name, fleet in (("loop/ideal", None), ("loop/paper", str(ROOT / "examples" / "paper.toml"))):
        if args.only and not name.startswith(args.only):
            continue
        r = runner.bench_time_func(name, _loop_time, fleet)
        if r is not None:
            results[name] = r
    if not args.worker:  # the child-process benchmarks run from the master alone (_rounds)
        names = [n for n in _child_commands(ROOT) if not args.only or n.startswith(args.only)]
        got = _rounds(names, baseline_tree, args.rounds, args.output)
        results.update(got[0])
        baseline.update(got[1])
    if not args.worker:
        print_table(results, baseline, args.baseline, "wall" if args.wall else "CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
