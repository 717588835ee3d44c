"""The real-time bench against lockstep, side by side, for one fleet at a few seeds.

For each seed: the lockstep run (``gcs --fleet F --lockstep --seed N``) and the one-command bench
(``gcs --fleet F --seed N --speedup K``: firmware-model and link-emu as processes, real MAVLink
bytes over loopback UDP), and the figures whose differences are bounded (docs/guide/bench.md): each phase's shape error at its end
(max over the vehicles), the centroid offset, the true minimum separation, failsafes,
collisions, the channel's utilisation and the setpoint latency. It prints one row per run and
the differences bench - lockstep::

    python tools/bench_vs_lockstep.py --fleet examples/paper-radio.toml --seeds 1-3 --speedup 1,4

Real time and lockstep do not fly the same trajectory (the processes' ticks fall at other
moments than the virtual clock's, so the GPS noise and the guidance meet differently): the
comparison is statistical, against lockstep's spread over seeds (the bounds in docs/guide/bench.md).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GCS = [sys.executable, "-m", "hil.cli.gcs"]


def seeds(spec: str) -> list[int]:
    out = []
    for part in spec.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def figures(s: dict) -> dict:
    phases = s["phases"]
    link = s.get("link", {})
    radio = link.get("radio") or {}
    ch = radio.get("channel", {}) if isinstance(radio, dict) else {}
    lat = (s.get("bench") or {}).get("setpoint_latency_s") or {}
    per = link.get("per_vehicle") or {}
    if not lat and per:
        lat = {n: None for n in per}
    return {
        "shape": [p.get("shape_error_m_at_end", {}).get("max") for p in phases],
        "centroid": [p.get("centroid_offset_m_at_end") for p in phases],
        "sep": s.get("true_min_separation_m"),
        "failsafes": sum(v.get("failsafe_engaged", 0) for v in (link.get("vehicles") or {}).values()),
        "collisions": ch.get("collided_transmissions"),
        "channel": ch.get("utilisation_over_run", ch.get("utilisation")),
        "latency": [x for x in lat.values() if x is not None],
    }


def run(args: list[str], out: Path, timeout: float) -> dict:
    proc = subprocess.run(
        GCS + args + ["--out", str(out), "--quiet", "--no-figures"],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if not (out / "summary.json").exists():
        raise SystemExit(f"gcs {' '.join(args)}: exit {proc.returncode}: {proc.stderr.strip()[-500:]}")
    return json.loads((out / "summary.json").read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fleet", default=str(ROOT / "examples" / "paper-radio.toml"))
    ap.add_argument("--seeds", default="1-3")
    ap.add_argument("--speedup", default="1,4", help="comma-separated bench speedups")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds(a.seeds):
            base = run(["--fleet", a.fleet, "--lockstep", "--seed", str(seed)], Path(tmp) / f"l{seed}", 600)
            rows.append({"seed": seed, "mode": "lockstep", **figures(base)})
            for k in a.speedup.split(","):
                s = run(
                    ["--fleet", a.fleet, "--seed", str(seed), "--speedup", k],
                    Path(tmp) / f"b{seed}-{k}",
                    600 + 2 * base["sim_s"] / float(k),
                )
                rows.append({"seed": seed, "mode": f"bench {k}x", **figures(s)})
    if a.json:
        print(json.dumps(rows, indent=2))
        return 0

    def fmt(xs):
        return "/".join("-" if x is None else f"{x:.2f}" for x in xs)

    print(
        f"{'seed':>4} {'mode':10} {'shape at phase ends (m)':>24} {'centroid (m)':>18} {'min sep':>7} "
        f"{'fs':>3} {'coll':>4} {'chan':>5} {'latency (s)':>18}"
    )
    for r in rows:
        print(
            f"{r['seed']:>4} {r['mode']:10} {fmt(r['shape']):>24} {fmt(r['centroid']):>18} "
            f"{'-' if r['sep'] is None else format(r['sep'], '.2f'):>7} {r['failsafes']:>3} "
            f"{'-' if r['collisions'] is None else r['collisions']:>4} "
            f"{'-' if r['channel'] is None else format(100 * r['channel'], '.0f') + '%':>5} {fmt(r['latency']):>18}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
