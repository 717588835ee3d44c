"""Lockstep summaries of every example fleet, to the last digit: a guard for refactors.

    .venv/bin/python tools/lockstep_digest.py --write out/digest.json     # before a change (or the record,
    #   tools/data/lockstep-digest-seed1.json, written before the restructuring)
    .venv/bin/python tools/lockstep_digest.py --compare out/digest.json   # after it

Flies each fleet file in ``examples/`` (and the embedded default) in lockstep at one seed
(``--seed``, default 1) with ``gcs --lockstep --json --no-figures`` in a subprocess, and keeps
every field of ``summary.json`` except those that measure the machine rather than the flight
(wall-clock times and the real-time factor, ``MACHINE_KEYS``). ``--compare`` prints every
field that differs, by fleet and dotted path, and exits 1 if any does; floats are compared
exactly, as their JSON text. ``--fleets`` narrows the set (glob over ``examples/``). Fleets of
ArduPlane SITL vehicles are left out: only the bench flies them (``gcs --lockstep`` refuses).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from hil.fleet import load_fleet

ROOT = Path(__file__).resolve().parent.parent
#: summary keys that measure the machine, not the flight (any depth)
MACHINE_KEYS = frozenset(
    {
        "wall_s",
        "setup_s",
        "realtime_factor",
        "loop_wall_s",
        "wall_time_s",
        "run_wall_s",
        "elapsed_s",
        "started_at",
        "finished_at",
        "host",
        "machine",
    }
)
DEFAULT_FLEET = "(embedded default)"


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in MACHINE_KEYS}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def fly(fleet: str | None, seed: int) -> dict:
    """The summary of one lockstep flight, machine-dependent keys removed."""
    gcs = Path(sys.executable).parent / "gcs"
    cmd = [
        str(gcs),
        "--lockstep",
        "--json",
        "--no-figures",
        "--quiet",
        "--force",  # the same folder for every digest: it holds the previous digest's files
        "--seed",
        str(seed),
        "--out",
        str(ROOT / "out" / "digest" / (Path(fleet).stem if fleet else "default")),
    ]
    if fleet:
        cmd += ["--fleet", fleet]
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    if done.returncode not in (0, 1):
        raise SystemExit(
            f"lockstep_digest: {fleet or DEFAULT_FLEET}: exit {done.returncode}: "
            f"{done.stderr.strip().splitlines()[-1:] or ''}"
        )
    return _strip(json.loads(done.stdout))


def _diff(a, b, path: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                out.append(f"{path}.{key}: {'missing before' if key not in a else 'missing after'}")
            else:
                _diff(a[key], b[key], f"{path}.{key}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f"{path}[{i}]", out)
    elif json.dumps(a) != json.dumps(b):
        out.append(f"{path}: {json.dumps(a)[:80]} -> {json.dumps(b)[:80]}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", metavar="FILE")
    mode.add_argument("--compare", metavar="FILE")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--fleets", default="*.toml", help="glob over examples/ (default *.toml)")
    args = parser.parse_args(argv)
    fleets: list[str | None] = [
        None,
        *sorted(
            str(p.relative_to(ROOT))
            for p in (ROOT / "examples").glob(args.fleets)
            if not any(v.autopilot == "arduplane-sitl" for v in load_fleet(p).vehicles)
        ),
    ]
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = dict(
            zip((f or DEFAULT_FLEET for f in fleets), pool.map(lambda f: fly(f, args.seed), fleets))
        )
    if args.write:
        Path(args.write).parent.mkdir(parents=True, exist_ok=True)
        Path(args.write).write_text(json.dumps({"seed": args.seed, "summaries": results}, indent=1))
        print(f"lockstep_digest: wrote {len(results)} summaries to {args.write}")
        return 0
    before = json.loads(Path(args.compare).read_text())["summaries"]
    differences: list[str] = []
    for name, summary in results.items():
        if name not in before:
            differences.append(f"{name}: not in {args.compare}")
            continue
        _diff(before[name], summary, name, differences)
    for line in differences:
        print(line)
    fields = sum(len(json.dumps(s)) for s in results.values())
    print(
        f"lockstep_digest: {len(results)} fleets at seed {args.seed}, "
        f"{len(differences)} differences ({fields} characters of summary compared)"
    )
    return 1 if differences else 0


if __name__ == "__main__":
    sys.exit(main())
