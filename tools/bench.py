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
  ``examples/paper.toml``; the table shows them as simulated seconds per wall second.

``--baseline TREE`` (a checkout of another commit, e.g. ``git worktree add /tmp/base d6c4bca``
or ``git archive d6c4bca | tar -x -C /tmp/base``) adds each ``start/*`` benchmark run on that
tree (``PYTHONPATH=TREE``, this interpreter and its packages) in the same run, so both are
measured under the same load; the table puts them side by side. The loops are this tree's only.

The table's targets are those of the start-up and loop rows of the speed issue's table; the
campaign and station rows are ``tools/bench_campaign.py``'s and ``tools/bench_station.py``'s.
"""

from __future__ import annotations

import os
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


# name -> (what, target, unit): "s" is whole-process seconds (lower is better), "x" is
# simulated seconds per wall second (higher is better)
TARGETS = {
    "start/no-figures": ("gcs --lockstep --no-figures, whole process, ideal fleet", 1.0, "s"),
    "start/figures": ("the same with figures", 3.0, "s"),
    "start/check-paper-radio": ("gcs check --fleet examples/paper-radio.toml, whole process", 1.5, "s"),
    "loop/ideal": ("ideal loop, warm", 1000.0, "x"),
    "loop/paper": ("examples/paper.toml loop, warm", 300.0, "x"),
}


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


def _add_cmdline_args(cmd: list[str], args) -> None:
    if args.wall:
        cmd.append("--wall")
    if args.baseline:
        cmd.extend(["--baseline", args.baseline])
    if args.only:
        cmd.extend(["--only", args.only])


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


def _row(name: str, results: dict, baseline: dict) -> str:
    what, target, unit = TARGETS[name]
    bench = results.get(name)
    if bench is None:
        return f"| {what} | | | | {target:g} {unit} | not run |"
    med = bench.median()
    if unit == "x":
        now, met = SIM_S / med, SIM_S / med >= target
        fig = f"{now:.0f}x"
        before = ""
        goal = f">= {target:g}x"
    else:
        now, met = med, med <= target
        fig = f"{now:.2f} s"
        before = f"{baseline[name].median():.2f} s" if name in baseline else ""
        goal = f"<= {target:g} s"
    return (
        f"| {what} | {before} | {fig} | {len(bench.get_values())} | {goal} | {'met' if met else 'NOT met'} |"
    )


def print_table(results: dict, baseline: dict, baseline_tree: str | None, clock: str) -> None:
    print()
    print(
        f"before: {baseline_tree or '(no --baseline)'}; after: {ROOT}; medians of pyperf's values; "
        f"start-up in {clock} seconds of the whole process, loops in simulated per wall seconds"
    )
    print("| what | before | after | values | target | |")
    print("|---|---|---|---|---|---|")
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
        "--only", metavar="PREFIX", help="only the benchmarks whose name starts with PREFIX (start/, loop/)"
    )
    args = runner.parse_args()
    out = tempfile.mkdtemp(prefix="bench-gcs-")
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
    if not args.worker:
        print_table(results, baseline, args.baseline, "wall" if args.wall else "CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
