"""Fly a fleet over a range of seeds in lockstep and print the formation statistics.

This is the script that measures the targets set for ``examples/paper-radio.toml``
(docs/results/paper-radio.md). Per phase, at the phase's last sample, the worst vehicle's
figures of each seed (``summary.json``, ``hil/summary.py``), then their median and worst over
the seeds:

- the **3-D shape error** (``shape_error_m_at_end.max``: each vehicle's distance from the
  field's equilibrium pattern laid about the fleet's own centroid), with its **in-plane** and
  **out-of-plane** parts (each the worst vehicle's);
- the error budget: the **GPS floor** (the shape error a perfect controller would leave, from
  the receivers' own errors about their centroid) and the **guidance residual** (the shape error
  of the GPS fixes themselves);
- the **centroid offset** (fleet centroid to the virtual centre, 3-D);

and per seed the **true minimum separation** (truth positions, every loop tick) against the
safety distance (``hil.preflight.phases.safety_distance_m``), ``saturated_fraction``,
failsafes engaged, the radio channel's utilisation and its collided transmissions.

Usage::

    python tools/paper_radio_seeds.py [--fleet examples/paper-radio.toml] [--seeds 1-20,21-40]
        [--set guidance.law=paper --set gps.common_fraction=0 ...] [--jobs 2] [--per-seed] [--json]

Every table printed names the seeds it covers. ``--seeds`` takes ranges separated by commas;
with more than one, each range gets its own table and then all of them together (so a better
half is never credited to the whole). ``--set KEY=VALUE`` is a dotted fleet-file override
(``hil.fleet.apply_overrides``; VALUE is read as TOML, so ``law=paper`` needs no quotes: a bare
word is taken as a string). ``--jobs N`` flies N seeds at a time (separate processes).
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.compose import station_config  # noqa: E402
from hil.fleet import load_fleet  # noqa: E402
from hil.lockstep.simulation import run_lockstep  # noqa: E402
from hil.preflight.phases import safety_distance_m as _safety  # noqa: E402

#: per phase, the worst vehicle's figures of one seed: (column, summary key, sub-key or None)
PHASE_FIGURES = (
    ("shape_error_max_m", "shape_error_m_at_end", None),
    ("in_plane_max_m", "shape_error_m_at_end", "in_plane"),
    ("out_of_plane_max_m", "shape_error_m_at_end", "out_of_plane"),
    ("gps_floor_max_m", "gps_floor_m_at_end", None),
    ("guidance_residual_max_m", "guidance_residual_m_at_end", None),
)


def parse_ranges(text: str) -> list[list[int]]:
    """ "1-20,21-40" -> [[1..20], [21..40]]."""
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.append(list(range(int(a), int(b or a) + 1)))
    return out


def parse_seeds(text: str) -> list[int]:
    return [s for r in parse_ranges(text) for s in r]


def parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def seed_figures(summary: dict) -> dict:
    """The figures of one run that the fleet's targets bound (module docstring)."""
    phases = []
    for s_ph in summary["phases"]:
        row = {}
        for col, key, sub in PHASE_FIGURES:
            node = s_ph.get(key)
            node = node.get(sub) if (node is not None and sub) else node
            row[col] = None if node is None else float(node["max"])
        row["centroid_offset_m"] = float(s_ph["centroid_offset_m_at_end"])
        phases.append(row)
    link = summary.get("link", {})
    radio = link.get("radio", {}).get("channel", {})
    failsafes = sum(v.get("failsafe_engaged", 0) for v in link.get("vehicles", {}).values())
    return {
        "phases": phases,
        "min_separation_m": float(summary["true_min_separation_m"]),
        "saturated_fraction": summary["saturated_fraction"],
        "failsafes": failsafes,
        "channel_utilisation": radio.get("utilisation"),
        "collisions": radio.get("collided_transmissions"),
    }


def safety_distance_m(config) -> float:
    return _safety(station_config(config).facts)[0]


def fly_seed(fleet: str, seed: int, overrides: dict) -> dict:
    config = load_fleet(fleet, seed=seed, overrides=overrides)
    fig = seed_figures(run_lockstep(config).summary)
    fig["seed"] = seed
    return fig


def _stat(values) -> dict | None:
    v = np.array([x for x in values if x is not None], dtype=float)
    return None if v.size == 0 else {"median": float(np.median(v)), "max": float(v.max())}


def aggregate(rows: list[dict], safety: float) -> dict:
    """Median and worst over the seeds of ``rows`` (module docstring)."""
    seeds = [r["seed"] for r in rows]
    out = {
        "seeds": [seeds[0], seeds[-1]] if seeds == list(range(seeds[0], seeds[-1] + 1)) else seeds,
        "phases": [],
    }
    for k in range(len(rows[0]["phases"])):
        ph = {}
        for col, *_ in PHASE_FIGURES:
            ph[col] = _stat(r["phases"][k][col] for r in rows)
        sh = np.array([r["phases"][k]["shape_error_max_m"] for r in rows])
        ph["shape_error_max_m"]["worst_seed"] = rows[int(sh.argmax())]["seed"]
        ph["centroid_offset_m"] = _stat(r["phases"][k]["centroid_offset_m"] for r in rows)
        out["phases"].append(ph)
    ms = np.array([r["min_separation_m"] for r in rows])
    sat = np.array([r["saturated_fraction"] for r in rows])
    ch = [r["channel_utilisation"] for r in rows if r["channel_utilisation"] is not None]
    out["min_separation_m"] = {
        "min": float(ms.min()),
        "median": float(np.median(ms)),
        "worst_seed": rows[int(ms.argmin())]["seed"],
        "seeds_below_safety": [r["seed"] for r in rows if r["min_separation_m"] < safety],
    }
    out["saturated_fraction"] = {"max": float(sat.max()), "median": float(np.median(sat))}
    out["failsafes"] = int(sum(r["failsafes"] for r in rows))
    out["channel_utilisation"] = {"max": max(ch), "median": float(np.median(ch))} if ch else None
    out["collisions"] = int(sum(r["collisions"] or 0 for r in rows))
    return out


def _fmt(stat: dict | None) -> str:
    return "   -   /   -  " if stat is None else f"{stat['median']:5.2f} / {stat['max']:5.2f}"


def print_table(fleet: str, overrides: dict, safety: float, agg: dict) -> None:
    seeds = agg["seeds"]
    span = (
        f"{seeds[0]}-{seeds[1]}" if len(seeds) == 2 and seeds[1] > seeds[0] + 1 else ",".join(map(str, seeds))
    )
    print(f"{fleet}  seeds {span}  overrides {overrides or '-'}  safety distance {safety:.2f} m")
    print("  per phase, worst vehicle at the phase end, median / worst over the seeds [m]:")
    print(
        "  phase   3-D shape       in plane        out of plane    GPS floor       guidance resid. centroid off."
    )
    for k, p in enumerate(agg["phases"]):
        cols = [_fmt(p[c]) for c, *_ in PHASE_FIGURES] + [_fmt(p["centroid_offset_m"])]
        print(f"  {k:5d}   " + "   ".join(cols) + f"   (worst seed {p['shape_error_max_m']['worst_seed']})")
    m = agg["min_separation_m"]
    below = m["seeds_below_safety"]
    print(
        f"  true min separation: min {m['min']:.2f} m (seed {m['worst_seed']}), median {m['median']:.2f} m; "
        f"below the safety distance: {len(below)} seed(s){' ' + str(below) if below else ''}"
    )
    print(
        f"  saturated_fraction: max {agg['saturated_fraction']['max']:.3f}, median {agg['saturated_fraction']['median']:.3f}"
    )
    print(f"  failsafes: {agg['failsafes']}")
    if agg["channel_utilisation"]:
        print(
            f"  channel utilisation: max {agg['channel_utilisation']['max']:.3f}, median {agg['channel_utilisation']['median']:.3f}; "
            f"collided transmissions: {agg['collisions']}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fleet", default=str(ROOT / "examples" / "paper-radio.toml"))
    ap.add_argument("--seeds", default="1-20")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--per-seed", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--jobs", type=int, default=1, help="seeds flown at a time (processes)")
    args = ap.parse_args(argv)
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = parse_value(value)
    ranges = parse_ranges(args.seeds)
    seeds = [s for r in ranges for s in r]
    safety = safety_distance_m(load_fleet(args.fleet, seed=seeds[0], overrides=overrides))
    by_seed = {}

    def done(fig: dict) -> None:
        by_seed[fig["seed"]] = fig
        if args.per_seed:
            ph = " ".join(
                f"{p['shape_error_max_m']:5.2f}/{p['gps_floor_max_m'] or 0:5.2f}/{p['guidance_residual_max_m'] or 0:5.2f}"
                for p in fig["phases"]
            )
            print(
                f"seed {fig['seed']:3d}  shape/floor/resid {ph}  minsep {fig['min_separation_m']:5.2f}  "
                f"sat {fig['saturated_fraction']:.3f}  fs {fig['failsafes']}  coll {fig['collisions']}",
                flush=True,
            )

    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(args.jobs) as pool:
            futures = [pool.submit(fly_seed, args.fleet, s, overrides) for s in seeds]
            for f in as_completed(futures):
                done(f.result())
    else:
        for s in seeds:
            done(fly_seed(args.fleet, s, overrides))
    groups = ranges + ([seeds] if len(ranges) > 1 else [])
    tables = [aggregate([by_seed[s] for s in g], safety) for g in groups]
    if args.json:
        print(
            json.dumps(
                {"fleet": args.fleet, "overrides": overrides, "safety_distance_m": safety, "tables": tables},
                indent=2,
            )
        )
        return 0
    for agg in tables:
        print_table(args.fleet, overrides, safety, agg)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
