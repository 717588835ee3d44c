"""Fly a fleet over a range of seeds in lockstep (one process) and print the formation statistics.

This is the script that measures the targets set for ``examples/paper-radio.toml``
(docs/results/paper-radio.md): per
phase, at the phase's last sample, the median and worst **shape error** (each vehicle's pattern
coordinate rho measured about the fleet's own centroid, minus the rho the field's equilibrium
gives it: ``gcs.preflight.equilibrium``), the median and worst **centroid offset** (fleet
centroid to the virtual centre, 3-D), and per seed the **true minimum separation** (truth
positions, every loop tick), ``saturated_fraction``, failsafes engaged, the radio channel's
utilisation and its collided transmissions. When ``summary.json`` carries the shape-error keys
(``shape_error_m_at_end``, ``centroid_offset_m_at_end``, ``true_min_separation_m``), they are
used instead of the script's own computation.

Usage::

    python tools/paper_radio_seeds.py [--fleet examples/paper-radio.toml] [--seeds 1-20]
        [--set guidance.law=paper --set gps.common_fraction=0 ...] [--per-seed] [--json]

``--set KEY=VALUE`` is a dotted fleet-file override (``hil.fleet.apply_overrides``; VALUE
is read as TOML, so ``law=paper`` needs no quotes: a bare word is taken as a string).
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

from gcs.potential import pattern_rho  # noqa: E402
from gcs.preflight import equilibrium  # noqa: E402
from hil.compose import station_config  # noqa: E402
from hil.fleet import load_fleet  # noqa: E402
from hil.lockstep.simulation import run_lockstep  # noqa: E402


def parse_seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out.extend(range(int(a), int(b or a) + 1))
    return out


def parse_value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def equilibrium_rho(config) -> list[np.ndarray]:
    """Per phase, each vehicle's rho about the centroid at the field's equilibrium (chained as preflight does)."""
    rel = np.array([v.offset_m for v in config.vehicles], dtype=float)
    out = []
    for ph in config.phases:
        rel = equilibrium(rel, ph.pattern)
        out.append(pattern_rho(rel - rel.mean(axis=0), ph.pattern))
    return out


def seed_figures(config, ts: dict, summary: dict, rho_eq: list[np.ndarray]) -> dict:
    """The figures of one run that the fleet's targets bound (module docstring)."""
    t, pos, centre = ts["t_s"], ts["pos_ned_m"], ts["centre_ned_m"]
    phases = []
    for k, ph in enumerate(config.phases):
        final = k + 1 == len(config.phases)
        end = config.duration_s if final else config.phases[k + 1].start_s
        sel = np.flatnonzero((t >= ph.start_s - 1e-9) & ((t <= end + 1e-9) if final else (t < end - 1e-9)))
        last = sel[-1]
        c = pos[last].mean(axis=0)
        rho = pattern_rho(pos[last] - c, ph.pattern)
        shape = np.abs(rho - rho_eq[k])
        offset = float(np.linalg.norm(c - centre[last]))
        row = {"shape_error_max_m": float(shape.max()), "centroid_offset_m": offset}
        s_ph = summary["phases"][k]
        if "shape_error_m_at_end" in s_ph:
            row["shape_error_max_m"] = float(s_ph["shape_error_m_at_end"]["max"])
        if "centroid_offset_m_at_end" in s_ph:
            co = s_ph["centroid_offset_m_at_end"]
            row["centroid_offset_m"] = float(co["max"] if isinstance(co, dict) else co)
        phases.append(row)
    n = pos.shape[1]
    i, j = np.triu_indices(n, 1)
    min_sep = float(np.min(np.linalg.norm(pos[:, i, :] - pos[:, j, :], axis=2)))
    min_sep = float(summary.get("true_min_separation_m", min_sep))
    link = summary.get("link", {})
    radio = link.get("radio", {}).get("channel", {})
    failsafes = sum(v.get("failsafe_engaged", 0) for v in link.get("vehicles", {}).values())
    return {
        "phases": phases,
        "min_separation_m": min_sep,
        "saturated_fraction": summary["saturated_fraction"],
        "failsafes": failsafes,
        "channel_utilisation": radio.get("utilisation"),
        "collisions": radio.get("collided_transmissions"),
    }


def safety_distance_m(config) -> float:
    facts = station_config(config).facts
    return max(f.wingspan_m for f in facts) + max(f.gps_relative_m for f in facts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fleet", default=str(ROOT / "examples" / "paper-radio.toml"))
    ap.add_argument("--seeds", default="1-20")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--per-seed", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = parse_value(value)
    seeds = parse_seeds(args.seeds)
    rows = []
    safety = None
    for seed in seeds:
        config = load_fleet(args.fleet, seed=seed, overrides=overrides)
        if safety is None:
            safety = safety_distance_m(config)
            rho_eq = equilibrium_rho(config)
        res = run_lockstep(config)
        fig = seed_figures(config, res.timeseries, res.summary, rho_eq)
        fig["seed"] = seed
        rows.append(fig)
        if args.per_seed:
            ph = " ".join(
                f"{p['shape_error_max_m']:5.2f}/{p['centroid_offset_m']:5.2f}" for p in fig["phases"]
            )
            print(
                f"seed {seed:3d}  shape/offset {ph}  minsep {fig['min_separation_m']:5.2f}  "
                f"sat {fig['saturated_fraction']:.3f}  fs {fig['failsafes']}  "
                f"ch {fig['channel_utilisation'] if fig['channel_utilisation'] is None else round(fig['channel_utilisation'], 3)}  "
                f"coll {fig['collisions']}",
                flush=True,
            )
    n_ph = len(rows[0]["phases"])
    out = {
        "fleet": args.fleet,
        "seeds": [seeds[0], seeds[-1]] if seeds == list(range(seeds[0], seeds[-1] + 1)) else seeds,
        "overrides": overrides,
        "safety_distance_m": safety,
        "phases": [],
    }
    for k in range(n_ph):
        sh = np.array([r["phases"][k]["shape_error_max_m"] for r in rows])
        co = np.array([r["phases"][k]["centroid_offset_m"] for r in rows])
        out["phases"].append(
            {
                "shape_error_m": {
                    "median": float(np.median(sh)),
                    "max": float(sh.max()),
                    "worst_seed": rows[int(sh.argmax())]["seed"],
                },
                "centroid_offset_m": {"median": float(np.median(co)), "max": float(co.max())},
            }
        )
    ms = np.array([r["min_separation_m"] for r in rows])
    sat = np.array([r["saturated_fraction"] for r in rows])
    ch = [r["channel_utilisation"] for r in rows if r["channel_utilisation"] is not None]
    out["min_separation_m"] = {
        "min": float(ms.min()),
        "median": float(np.median(ms)),
        "worst_seed": rows[int(ms.argmin())]["seed"],
    }
    out["saturated_fraction"] = {"max": float(sat.max()), "median": float(np.median(sat))}
    out["failsafes"] = int(sum(r["failsafes"] for r in rows))
    out["channel_utilisation"] = {"max": max(ch), "median": float(np.median(ch))} if ch else None
    out["collisions"] = int(sum(r["collisions"] or 0 for r in rows))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{args.fleet}  seeds {args.seeds}  overrides {overrides or '-'}  safety distance {safety:.2f} m")
    for k, p in enumerate(out["phases"]):
        s, c = p["shape_error_m"], p["centroid_offset_m"]
        print(
            f"  phase {k}: shape error median {s['median']:.2f} m, max {s['max']:.2f} m (seed {s['worst_seed']}); "
            f"centroid offset median {c['median']:.2f} m, max {c['max']:.2f} m"
        )
    m = out["min_separation_m"]
    print(f"  min separation: min {m['min']:.2f} m (seed {m['worst_seed']}), median {m['median']:.2f} m")
    print(
        f"  saturated_fraction: max {out['saturated_fraction']['max']:.3f}, median {out['saturated_fraction']['median']:.3f}"
    )
    print(f"  failsafes: {out['failsafes']}")
    if out["channel_utilisation"]:
        print(
            f"  channel utilisation: max {out['channel_utilisation']['max']:.3f}, median {out['channel_utilisation']['median']:.3f}; "
            f"collided transmissions: {out['collisions']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
