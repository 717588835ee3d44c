"""Mutation testing of the modules where a silent bug is dangerous, one mutmut run each.

A suite can pass while single-line bugs planted in these modules go unnoticed; a mutation run
plants each such bug (a mutant) and counts the ones some test catches.

Usage (``make mutation`` runs the first form; it is not part of ``make test``)::

    python tools/mutation.py                      # every module of MODULES, in order
    python tools/mutation.py gcs/guidance.py ...  # only these
    python tools/mutation.py --survivors gcs/guidance.py   # list the surviving mutants' diffs
    python tools/mutation.py --render             # rewrite docs/generated/mutation.md only

For each module: a fresh mutants directory ``out/mutation/<module>/`` (a copy of the source
packages and ``tests/``), mutmut (``[tool.mutmut]`` in pyproject.toml) told to mutate only that
file, and pytest restricted to that module's test selection below. mutmut's stats run records
which tests execute each function; every mutant then runs only the tests that executed the
function it mutates, stopping at the first failure (``-x``), on all cores.

Printed per module, and written to ``out/mutation/scores.json``: killed (a test failed, or the
mutant ran past mutmut's CPU limit: ``timeout``), survived (every test passed), no tests (no
selected test executes the function), total, and the score ``killed / total``. The equivalent
mutants, with the reason each cannot be killed, are listed in ``docs/mutation.md``.

The docs' scores come from here, not from retyping: every run also updates the committed record
``docs/generated/mutation-scores.json`` (per module: mutants, tested, killed, score, the date,
the seconds, the machine's load average when the module started, ``--max-children``, and the
kind of run: fresh, ``--resume``, ``--recheck``, time-boxed) and renders it into
``docs/generated/mutation.md``, the table ``docs/mutation.md`` includes. ``equivalent`` is the
one figure a run cannot measure (it is the triage's count of the survivors no test can kill):
the record keeps it from the module's previous entry, and whoever triages edits it there and
runs ``--render``. A ``note`` (free text) is kept only until the module's next run.

Numba kernels: mutmut never mutates a decorated function (other than ``staticmethod`` /
``classmethod``), and the heart of the guidance, the shaper and the servo is ``@njit`` kernels.
So for a module that has any, the run sets ``NUMBA_DISABLE_JIT=1`` (numba's own switch: every
``njit`` function runs as the Python function it decorates) and hands mutmut the module's source
with each top-level ``@njit(...)`` line turned into a comment (line numbers kept): with the JIT off
that decorator is the identity, so the code mutmut mutates is the code that runs, and a mutant
kernel called from another module's kernel is still called. Tests that start a subprocess (the
e2e suite) import the original source, not the mutant, so they are not selected.

The order puts ``link/wire/``, ``firmware_model/firmware/endpoint.py`` and the endpoint's services
(``firmware_model/firmware/mavlink/*.py``) last: other engineers edit them, and each run copies the
source as it is when that module's turn comes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = Path("out/mutation")
RECORD = Path("docs/generated/mutation-scores.json")
SNIPPET = Path("docs/generated/mutation.md")

# The tests of the vehicle's MAVLink endpoint and of its services (firmware_model/firmware/mavlink/).
_ENDPOINT_TESTS = (
    "tests/firmware_model/test_endpoint.py",
    "tests/firmware_model/test_endpoint_edges.py",
    "tests/firmware_model/test_endpoint_signing.py",
    "tests/firmware_model/test_ardupilot_profile.py",
    "tests/firmware_model/test_mode.py",
    "tests/firmware_model/test_loiter.py",
    "tests/firmware_model/test_gps_dropout.py",
    "tests/firmware_model/test_params.py",
    "tests/firmware_model/test_sys_status.py",
)
# The services the endpoint dispatches to, one mutation run each (endpoint.py alone is the
# dispatch: the services hold the protocol logic).
_MODEM_TESTS = (
    "tests/link/test_radio_model.py",
    "tests/link/test_channel_rules.py",
    "tests/link/test_framing.py",
    "tests/link/test_modem_faults.py",
    "tests/link/test_channel_faults.py",
    "tests/link/test_modem_edges.py",
)
_WIRE_TESTS = (
    "tests/link/test_wire.py",
    "tests/link/test_parser_rules.py",
    "tests/link/test_wire_profiles.py",
    "tests/link/test_signing.py",
    "tests/link/test_signing_per_vehicle.py",
    "tests/link/test_wire_edges.py",
)
_WIRE_MODULES = ("identity", "units", "profiles", "position", "setpoint", "heartbeat", "frames", "codec")
_ENDPOINT_SERVICES = (
    "commands",
    "navigation",
    "outbox",
    "parameters",
    "setpoint",
    "streams",
    "telemetry",
    "timing",
)

# module -> the tests that exercise it in-process (a superset is harmless: mutmut narrows each
# mutant to the tests that executed its function; a smaller set makes the stats run shorter).
MODULES: dict[str, tuple[str, ...]] = {
    "gcs/potential/pattern.py": (
        "tests/gcs/test_potential.py",
        "tests/gcs/test_potential_edges.py",
        "tests/gcs/test_potential_survivors.py",
        "tests/gcs/test_field_analysis.py",
    ),
    "gcs/potential/steering.py": (
        "tests/gcs/test_potential.py",
        "tests/gcs/test_potential_edges.py",
        "tests/gcs/test_potential_survivors.py",
        "tests/gcs/test_field_analysis.py",
    ),
    "gcs/potential/repulsion.py": (
        "tests/gcs/test_potential.py",
        "tests/gcs/test_potential_edges.py",
        "tests/gcs/test_potential_survivors.py",
        "tests/gcs/test_field_analysis.py",
    ),
    "gcs/potential/field.py": (
        "tests/gcs/test_potential.py",
        "tests/gcs/test_potential_edges.py",
        "tests/gcs/test_potential_survivors.py",
        "tests/gcs/test_field_analysis.py",
    ),
    "gcs/guidance.py": ("tests/gcs/test_guidance.py", "tests/gcs/test_formation.py"),
    "firmware_model/firmware/servo.py": (
        "tests/firmware_model/test_servo_runtime.py",
        "tests/firmware_model/test_servo_fixed.py",
        "tests/firmware_model/test_servo_design.py",
    ),
    "firmware_model/firmware/command_shaper.py": (
        "tests/firmware_model/test_command_shaper.py",
        "tests/firmware_model/test_ardupilot_profile.py",
    ),
    "firmware_model/firmware/mode.py": (
        "tests/firmware_model/test_mode.py",
        "tests/firmware_model/test_loiter.py",
        "tests/firmware_model/test_endpoint.py",
    ),
    # the one table-driven state machine both mode.py (vehicle modes) and modem.py (the radio)
    # run on: its own tests, and the two machines' tests, which drive it through their tables
    "link/state_table.py": (
        "tests/link/test_state_table.py",
        "tests/firmware_model/test_mode.py",
        "tests/link/test_modem_edges.py",
        "tests/link/test_radio_model.py",
    ),
    "link/radio/channel.py": (
        "tests/link/test_channel_rules.py",
        "tests/link/test_channel_accounting.py",
        "tests/link/test_channel_faults.py",
        "tests/link/test_radio_model.py",
    ),
    # the modem and its host UART and packetiser, split out of modem.py: the same tests drive them
    **{f"link/radio/{name}.py": _MODEM_TESTS for name in ("modem", "host_uart", "packetiser")},
    # edited concurrently by other engineers: run last (module docstring)
    **{f"link/wire/{name}.py": _WIRE_TESTS for name in _WIRE_MODULES},
    # the vehicle's MAVLink endpoint: a dispatcher over its services in firmware/mavlink/, each
    # exercised through the endpoint (real frames in, real frames out) by the same tests
    "firmware_model/firmware/endpoint.py": _ENDPOINT_TESTS,
    **{f"firmware_model/firmware/mavlink/{name}.py": _ENDPOINT_TESTS for name in _ENDPOINT_SERVICES},
}

STATUS_KILLED = ("killed", "timeout")
NJIT_LINE = re.compile(r"^@(numba\.)?njit(\(.*\))?[ \t]*$", re.MULTILINE)


def has_kernels(module: str) -> bool:
    return bool(NJIT_LINE.search((ROOT / module).read_text()))


def without_njit(source: str) -> str:
    """The source with each top-level ``@njit(...)`` decorator line commented out (same lines)."""
    return NJIT_LINE.sub(
        lambda m: "# " + m.group(0) + "  # off: NUMBA_DISABLE_JIT (tools/mutation.py)", source
    )


def mutants_dir(module: str) -> Path:
    return OUT / module.removesuffix(".py").replace("/", ".")


def configure(module: str) -> None:
    """mutmut's configuration (pyproject.toml's [tool.mutmut]) narrowed to one module."""
    import mutmut.configuration as mc

    base = mc._load_config()
    mc._config = dataclasses.replace(
        base,
        only_mutate=[module],
        mutants_dir=mutants_dir(module),
        resolved_mutated_source_paths=[(ROOT / mutants_dir(module) / p).resolve() for p in base.source_paths],
        pytest_add_cli_args_test_selection=list(MODULES[module]),
    )


def run_one(module: str, max_children: int, names: list[str]) -> int:
    """In this process: mutmut on one module (called through a subprocess by :func:`main`);
    ``names``: only these mutants (a recheck), else every one without a result yet."""
    if has_kernels(module):
        os.environ["NUMBA_DISABLE_JIT"] = "1"  # before numba is imported, by this process and its forks
        import mutmut.__main__ as mm

        write_all = mm.write_all_mutants_to_file

        def write_all_without_njit(*, out, source, filename):
            return write_all(out=out, source=without_njit(source), filename=filename)

        mm.write_all_mutants_to_file = write_all_without_njit
    from mutmut.__main__ import cli

    configure(module)
    try:
        cli(["run", "--max-children", str(max_children), *names], standalone_mode=False)
    except SystemExit as stop:
        return int(stop.code or 0)
    return 0


def tally(module: str) -> dict:
    from mutmut.stats import status_by_exit_code

    meta = json.loads((mutants_dir(module) / (module + ".meta")).read_text())
    counts: dict[str, int] = {}
    by_status: dict[str, list[str]] = {}
    for name, code in meta["exit_code_by_key"].items():
        status = status_by_exit_code[code]
        counts[status] = counts.get(status, 0) + 1
        by_status.setdefault(status, []).append(name)
    total = sum(counts.values())
    killed = sum(counts.get(s, 0) for s in STATUS_KILLED)
    checked = total - counts.get("not checked", 0)
    return {
        "module": module,
        "killed": killed,
        "checked": checked,
        "total": total,
        "score": killed / total if total else float("nan"),
        "score_of_checked": killed / checked if checked else float("nan"),
        "counts": counts,
        "not_killed": sorted(
            n for s, names in by_status.items() if s not in STATUS_KILLED + ("not checked",) for n in names
        ),
    }


def record_rows(record: dict, rows: list[dict], kind: str, max_children: int, date: str) -> dict:
    """``record`` (module -> entry, the committed scores) with this run's ``rows`` merged in.

    A recheck or resume adds its seconds to the entry's and keeps its start's load; a fresh
    run replaces the entry. ``equivalent`` is carried from the previous entry (triage, not
    measurement); ``note`` is dropped by any run of the module.
    """
    merged = {m: dict(e) for m, e in record.items()}
    for r in rows:
        old = merged.get(r["module"], {})
        entry = {
            "mutants": r["total"],
            "tested": r["checked"],
            "killed": r["killed"],
            "score": round(r["score"], 4),
            "equivalent": old.get("equivalent"),
            "date": date,
            "kind": kind,
            "seconds": r["seconds"],
            "load_avg": r["load_avg"],
            "max_children": max_children,
        }
        if kind in ("recheck", "resume") and old.get("seconds") is not None:
            entry["seconds"] = round(old["seconds"] + r["seconds"], 1)
            entry["kind"] = f"{old.get('kind', 'fresh')} + {kind}"
            entry["load_avg"] = old.get("load_avg", r["load_avg"])
        merged[r["module"]] = entry
    return merged


def render(record: dict) -> str:
    """The markdown table of ``record``, modules in ``MODULES`` order, then any others."""
    lines = [
        "<!-- written by tools/mutation.py from docs/generated/mutation-scores.json; do not edit by hand -->",
        "",
        "| module | mutants | tested | killed | score (killed / total) | equivalent "
        "| killed / non-equivalent | date | run |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    order = [m for m in MODULES if m in record] + sorted(m for m in record if m not in MODULES)
    for module in order:
        e = record[module]
        eq = e.get("equivalent")
        non_eq = e["mutants"] - eq if eq is not None else None
        of_non_eq = f"{100 * e['killed'] / non_eq:.0f} %" if non_eq else "n/a"
        if e.get("note"):
            run = e["note"]
        else:
            run = f"{e['kind']}, {e['seconds']:.0f} s, load {e['load_avg']:.1f}, --max-children {e['max_children']}"
        lines.append(
            f"| {module} | {e['mutants']} | {e['tested']} | {e['killed']} | **{100 * e['score']:.1f} %** "
            f"| {'?' if eq is None else eq} | {of_non_eq} | {e['date']} | {run} |"
        )
    return "\n".join(lines) + "\n"


def write_docs(record: dict) -> None:
    """Write the committed record and the snippet the docs include."""
    (ROOT / RECORD).parent.mkdir(parents=True, exist_ok=True)
    (ROOT / RECORD).write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    (ROOT / SNIPPET).write_text(render(record))


def survivors(module: str) -> None:
    """Print every mutant that was not killed, with its diff (``mutmut show``)."""
    from mutmut.__main__ import cli

    configure(module)
    for name in tally(module)["not_killed"]:
        cli(["show", name], standalone_mode=False)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"modules to run (default all: {', '.join(MODULES)})")
    ap.add_argument("--max-children", type=int, default=2, help="parallel mutant workers (default 2)")
    ap.add_argument("--survivors", action="store_true", help="list the last run's surviving mutants")
    ap.add_argument(
        "--resume",
        action="store_true",
        help="keep the last run's results and test only the mutants without one",
    )
    ap.add_argument(
        "--recheck",
        action="store_true",
        help="keep the last run's results and retest only the mutants it did not kill",
    )
    ap.add_argument(
        "--minutes",
        type=float,
        default=None,
        help="stop each module after this long (interrupted: the rest stay 'not checked')",
    )
    ap.add_argument(
        "--render",
        action="store_true",
        help=f"only rewrite {SNIPPET} from {RECORD} (after editing an 'equivalent' count)",
    )
    ap.add_argument("--one", help=argparse.SUPPRESS)  # the per-module subprocess
    ap.add_argument("--names", nargs="*", default=[], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.one:
        return run_one(args.one, args.max_children, args.names)
    if args.render:
        write_docs(json.loads((ROOT / RECORD).read_text()))
        return 0
    modules = args.modules or list(MODULES)
    unknown = [m for m in modules if m not in MODULES]
    if unknown:
        ap.error(f"not a mutation-tested module: {unknown}; choose from {list(MODULES)}")
    if args.survivors:
        for module in modules:
            survivors(module)
        return 0

    rows = []
    failed = []
    for module in modules:
        have = (ROOT / mutants_dir(module) / (module + ".meta")).exists()
        names = tally(module)["not_killed"] if args.recheck and have else []
        if args.recheck and have and not names:
            continue  # nothing left to kill
        if not (args.resume or args.recheck):
            shutil.rmtree(ROOT / mutants_dir(module), ignore_errors=True)
        t0 = time.monotonic()
        load_avg = os.getloadavg()[0]
        child = subprocess.Popen(
            [
                sys.executable,
                __file__,
                "--one",
                module,
                "--max-children",
                str(args.max_children),
                "--names",
                *names,
            ],
            cwd=ROOT,
        )
        try:
            rc = child.wait(timeout=None if args.minutes is None else 60.0 * args.minutes)
        except subprocess.TimeoutExpired:
            child.send_signal(signal.SIGINT)  # mutmut stops its workers and keeps what it has
            rc = child.wait()
            rc = 0 if rc in (0, 1, 130, -2) else rc
            print(f"{module}: stopped after {args.minutes:g} min")
        elapsed = time.monotonic() - t0
        if rc != 0 or not (ROOT / mutants_dir(module) / (module + ".meta")).exists():
            failed.append(module)
            print(f"mutmut failed on {module} (exit {rc})")
            continue
        row = tally(module)
        row["seconds"] = round(elapsed, 1)
        row["load_avg"] = round(load_avg, 1)
        rows.append(row)

    print()
    print(
        f"{'module':34s} {'killed':>6s} {'checked':>7s} {'total':>6s} {'score':>7s} {'time':>7s}  not killed"
    )
    for r in rows:
        rest = {k: v for k, v in r["counts"].items() if k not in STATUS_KILLED}
        print(
            f"{r['module']:34s} {r['killed']:6d} {r['checked']:7d} {r['total']:6d} {100 * r['score']:6.1f}% "
            f"{r['seconds']:6.0f}s  {rest or ''}"
        )
    (ROOT / OUT).mkdir(parents=True, exist_ok=True)
    scores = ROOT / OUT / "scores.json"
    previous = json.loads(scores.read_text()) if scores.exists() else {}
    previous.update({r["module"]: r for r in rows})
    scores.write_text(json.dumps(previous, indent=1))
    if rows:
        kind = "recheck" if args.recheck else "resume" if args.resume else "fresh"
        if args.minutes is not None:
            kind += f", time-boxed {args.minutes:g} min"
        record = json.loads((ROOT / RECORD).read_text()) if (ROOT / RECORD).exists() else {}
        write_docs(record_rows(record, rows, kind, args.max_children, time.strftime("%Y-%m-%d")))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
