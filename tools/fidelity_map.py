"""The fidelity map: shape error and true minimum separation against guidance rate and GPS split.

For the paper's pattern sequence on the paper's hardware (``examples/paper-radio.toml``:
emulated avionics, EB-85A GPS, the MU-2-429 radio), flown by the campaign runner over the
guidance rate (0.25-5 Hz; the vehicles report at the same rate and the link budget's channel
load goes with it), the guidance law (the paper's literal law, "paper", and the link-designed
guidance, "link") and the GPS error's fleet-common share ``[gps] common_fraction``, an axis,
not a hidden constant: 0 (independent receivers, the worst case), 0.5, 0.8 (the pessimistic
corner of the textbook error budget), 0.9, 0.9573 (the model's default, the budget's midpoints,
``firmware_model/sensors/gps.py``) and 1 (no own error: guidance alone). Each point is the
median over the seeds, with the spread (min..max) as a band; every row of the table says how
many seeds it covers and which.

The full map (1200 lockstep runs, about an hour on 2 free cores)::

    gcs sweep --fleet examples/paper-radio.toml \
        --set guidance.rate_hz=0.25,0.5,1,2,5 \
        --set guidance.law=paper,link --set gps.common_fraction=0,0.5,0.8,0.9,0.9573,1.0 \
        --seeds 1-10 --out out/fidelity-map
    python tools/fidelity_map.py out/fidelity-map --png docs/fidelity-map.png

The split alone at the fleet's own rate and law (60 runs)::

    gcs sweep --fleet examples/paper-radio.toml \
        --set gps.common_fraction=0,0.5,0.8,0.9,0.9573,1.0 --seeds 1-10 --out out/fidelity-split
    python tools/fidelity_map.py out/fidelity-split --png docs/fidelity-split.png

Ground against onboard guidance: give several campaigns, one per fleet, at the same link, GPS
split and seeds; each row says where its field is evaluated (``[guidance] where``, the
campaign's base fleet or its varied key), its stiffness C_h and the uplink's air time (the
ground radio's share of the run on air, ``link.radio.radios.gcs.air_utilisation``)::

    gcs sweep --fleet examples/paper-radio-onboard.toml \
        --set gps.common_fraction=0,0.5,0.8,0.9,0.9573,1.0 --seeds 1-10 --out out/fidelity-onboard
    python tools/fidelity_map.py out/fidelity-split out/fidelity-onboard --png docs/fidelity-onboard.png

(docs/results/paper-radio-onboard.md, "Ground against onboard over the GPS split").

It prints the table of medians and writes the figure (against the rate when the campaign
varies it, else against the split). The shape error of a run is the worst phase's 3-D shape
error, max over the vehicles at its end (``summary.json`` ``phases[k].shape_error_m_at_end``),
with its in-plane and out-of-plane parts and the error budget's GPS floor and guidance residual
(each the worst phase's); the separation is the run's true minimum; the channel is the radio
model's utilisation.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.campaign.table import read_table  # noqa: E402

RATE = "guidance.rate_hz"
LAW = "guidance.law"
SPLIT = "gps.common_fraction"
WHERE = "guidance.where"
C_H = "formation.C_h"


def _col(t: dict, key: str) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in t[key]], dtype=float)


def _same(values: np.ndarray, v) -> np.ndarray:
    if isinstance(v, float) and math.isnan(v):
        return np.isnan(values.astype(float))
    return values == v


def _levels(values: np.ndarray) -> list[float]:
    finite = sorted(set(float(v) for v in values if np.isfinite(v)))
    return finite + ([math.nan] if np.isnan(values).any() else [])


def _seed_range(seeds) -> str:
    s = sorted(int(x) for x in set(seeds.tolist()))
    if not s:
        return "-"
    return f"{s[0]}-{s[-1]}" if s == list(range(s[0], s[-1] + 1)) else ",".join(map(str, s))


def _base_fleet(out_dir: Path) -> dict:
    """The campaign's base fleet file, parsed (``campaign.json`` keeps its text); {}: none kept."""
    path = out_dir / "campaign.json"
    if not path.exists():
        return {}
    base = json.loads(path.read_text()).get("base_fleet")
    if isinstance(base, str):  # older campaigns kept its repr
        return {}
    return tomllib.loads((base or {}).get("text") or "")


def figures(out_dir: Path) -> tuple[list[dict], float]:
    """One row per (where, C_h, law, split, rate): medians and spreads over the seeds."""
    t = read_table(out_dir).to_pydict()
    base = _base_fleet(out_dir)
    n_phases = sum(1 for k in t if k.endswith(".shape_error_m_at_end.max") and k.startswith("phases."))

    def worst_phase(key: str) -> np.ndarray:
        cols = [_col(t, f"phases.{k}.{key}") for k in range(n_phases) if f"phases.{k}.{key}" in t]
        return np.nanmax(np.stack(cols), axis=0) if cols else np.full(len(t["error"]), np.nan)

    shape = worst_phase("shape_error_m_at_end.max")
    parts = {
        "in_plane": worst_phase("shape_error_m_at_end.in_plane.max"),
        "out_of_plane": worst_phase("shape_error_m_at_end.out_of_plane.max"),
        "floor": worst_phase("gps_floor_m_at_end.max"),
        "residual": worst_phase("guidance_residual_m_at_end.max"),
    }
    seed = np.array(t["seed"])
    centroid = np.nanmax(
        np.stack([_col(t, f"phases.{k}.centroid_offset_m_at_end") for k in range(n_phases)]), axis=0
    )
    sep = _col(t, "true_min_separation_m")
    chan = _col(t, "link.radio.channel.utilisation")
    coll = _col(t, "link.radio.channel.collided_transmissions")
    fs = sum(_col(t, f"link.vehicles.{n}.failsafe_engaged") for n in "ABC")
    sat = _col(t, "saturated_fraction")
    err = np.array([bool(e) for e in t["error"]])
    n = len(t["error"])
    g = base.get("guidance", {})  # the base fleet's, where the campaign does not vary them
    rate = _col(t, RATE) if RATE in t else np.full(n, float(g.get("rate_hz", math.nan)))
    law = np.array(t[LAW]) if LAW in t else np.array([g.get("law", "link")] * n)
    split = _col(t, SPLIT) if SPLIT in t else np.full(n, np.nan)
    where = np.array(t[WHERE]) if WHERE in t else np.array([g.get("where", "ground")] * n)
    c_h = _col(t, C_H) if C_H in t else np.full(n, float(base.get("formation", {}).get("C_h", math.nan)))
    key = "link.radio.radios.gcs.air_utilisation"
    uplink = _col(t, key) if key in t else np.full(n, np.nan)
    fleet = str(t["fleet"][0]) if t.get("fleet") else out_dir.name
    medians = {"uplink": uplink, "channel": chan, "collisions": coll, "failsafes": fs, "sat": sat}
    rows = []
    for wh in sorted(set(where.tolist())):
        for ch in _levels(c_h):
            for lw in sorted(set(law.tolist())):
                for sp in _levels(split):
                    for r in _levels(rate):
                        m = (where == wh) & _same(c_h, ch) & _same(law, lw) & _same(split, sp)
                        m &= _same(rate, r) & ~err
                        if not m.any():
                            continue
                        rows.append(
                            {
                                "fleet": fleet,
                                "where": wh,
                                "C_h": ch,
                                "law": lw,
                                "common_fraction": sp,
                                "rate_hz": r,
                                "seeds": int(m.sum()),
                                "seed_range": _seed_range(seed[m]),
                                **{f"shape_{k}": float(f(shape[m])) for k, f in SPREAD.items()},
                                **{f"sep_{k}": float(f(sep[m])) for k, f in SPREAD.items()},
                                "centroid_med": float(np.median(centroid[m])),
                                **{f"{k}_med": _median(v[m]) for k, v in {**parts, **medians}.items()},
                            }
                        )
    return rows, float(err.sum())


SPREAD = {"med": np.median, "min": np.min, "max": np.max}


def _median(v: np.ndarray) -> float:
    return float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan


def _order(v):
    """A sort key for a row's level (NaN, a level the campaign does not set, last)."""
    return (1, 0.0) if isinstance(v, float) and math.isnan(v) else (0, v)


def draw(rows: list[dict], png: Path) -> Path:
    rates = {r["rate_hz"] for r in rows if math.isfinite(r["rate_hz"])}
    x_key = "rate_hz" if len(rates) > 1 else "common_fraction"
    group_key = "common_fraction" if x_key == "rate_hz" else "rate_hz"
    fig, (ax1, ax2, ax3, ax4) = plt.subplots(4, 1, figsize=(8, 12), sharex=True)
    law_color = {"paper": "tab:red", "link": "tab:blue"}
    groups = sorted(
        {(r["where"], r["C_h"], r["law"], r[group_key]) for r in rows},
        key=lambda g: (g[0], g[2], -1 if math.isnan(g[3]) else g[3]),
    )
    levels = sorted({g[3] for g in groups if math.isfinite(g[3])})
    styles = ["--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1)), "-"]
    seed_text = sorted({r["seed_range"] for r in rows})
    both = len({g[0] for g in groups}) > 1  # ground and onboard: say which in every label
    for wh, ch, lw, gv in groups:
        rs = sorted(
            (
                r
                for r in rows
                if (r["where"], r["law"]) == (wh, lw)
                and _same(np.array([r["C_h"]]), ch)[0]
                and _same(np.array([r[group_key]]), gv)[0]
            ),
            key=lambda r: r[x_key],
        )
        color = "tab:green" if wh == "onboard" else law_color.get(lw, "tab:purple")
        ls = styles[levels.index(gv) % len(styles)] if gv in levels else "-"
        x = np.array([r[x_key] for r in rs])
        label = (f"{wh}, C_h {ch:g}, " if both else "") + f"law {lw}"
        label += f", GPS common {gv:g}" if group_key == "common_fraction" and math.isfinite(gv) else ""
        if x_key == "common_fraction":
            what = f", {wh}" if both else ""
            ax1.plot(
                x, [r["floor_med"] for r in rs], ":", color="k", marker=".", label=f"GPS floor (median){what}"
            )
            ax1.plot(
                x,
                [r["residual_med"] for r in rs],
                "--",
                color=color if both else "0.4",
                marker=".",
                label=f"guidance residual (median){what}",
            )
        for ax, key in ((ax1, "shape"), (ax2, "sep")):
            med = np.array([r[f"{key}_med"] for r in rs])
            ax.plot(x, med, linestyle=ls, color=color, marker="o", label=label)
            ax.fill_between(
                x, [r[f"{key}_min"] for r in rs], [r[f"{key}_max"] for r in rs], color=color, alpha=0.1
            )
        ax3.plot(x, [100 * r["channel_med"] for r in rs], linestyle=ls, color=color, marker="s", label=label)
        ax3.plot(
            x,
            [100 * r["uplink_med"] for r in rs],
            linestyle=ls,
            color=color,
            marker="^",
            alpha=0.6,
            label=f"uplink air time, {label}",
        )
        ax4.plot(
            x,
            [r["failsafes_med"] for r in rs],
            linestyle=ls,
            color=color,
            marker="v",
            label=f"failsafes, {label}",
        )
        ax4.plot(
            x,
            [r["collisions_med"] for r in rs],
            linestyle=ls,
            color="k",
            marker="x",
            alpha=0.5,
            label=f"collisions, {label}",
        )
    ax1.set_ylabel("3-D shape error at phase end (m)\nworst phase, max over vehicles")
    ax1.set_yscale("log")
    ax2.set_ylabel("true minimum separation (m)")
    ax3.axhline(80, color="grey", lw=0.8, ls=":")
    ax3.set_ylabel("MU-2 channel utilisation (%)\nand the uplink's air time (%)")
    ax3.legend(fontsize=6, ncol=2)
    ax4.set_ylabel("per run (median):\nfailsafes, collisions")
    ax4.set_yscale("symlog", linthresh=1)
    ax4.set_ylim(bottom=0)
    if x_key == "rate_hz":
        ax4.set_xlabel("guidance rate (Hz) = report rate")
        ax4.set_xscale("log")
        ax4.set_xticks(sorted(rates))
        ax4.set_xticklabels([f"{r:g}" for r in sorted(rates)])
        ax4.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    else:
        ax4.set_xlabel("[gps] common_fraction: the fleet-common share of the GPS error variance")
    ax1.legend(fontsize=7, ncol=2)
    ax4.legend(fontsize=6, ncol=2)
    fleets = " against ".join(sorted({r["fleet"] for r in rows}))
    ax1.set_title(f"{fleets} over the MU-2\nseeds {', '.join(seed_text)}: median (band: min..max)")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "campaign",
        nargs="+",
        help="the campaign folder (gcs sweep --out); several: one per fleet, side by side",
    )
    ap.add_argument("--png", default=None, help="figure path (default CAMPAIGN/fidelity-map.png, the first)")
    args = ap.parse_args(argv)
    outs = [Path(c) for c in args.campaign]
    rows, errors = [], 0.0
    for out in outs:
        r, e = figures(out)
        rows += r
        errors += e
    rows.sort(
        key=lambda r: tuple(_order(r[k]) for k in ("where", "C_h", "law", "common_fraction", "rate_hz"))
    )
    print(
        f"{'where':7} {'C_h':>4} {'law':5} {'GPS common':>10} {'rate':>5} {'seeds':>11} {'3-D shape med (min..max)':>24} "
        f"{'in pl.':>6} {'out pl.':>7} {'floor':>5} {'resid.':>6} "
        f"{'sep med (min..max)':>20} {'centroid':>8} {'channel':>7} {'uplink':>6} {'coll':>5} {'fs':>4} {'sat':>6}"
    )
    for r in rows:
        print(
            f"{r['where']:7} {r['C_h']:>4g} "
            f"{r['law']:5} {r['common_fraction']:>10g} {r['rate_hz']:>5g} {r['seed_range']:>7} ({r['seeds']:>2}) "
            f"{r['shape_med']:>9.2f} ({r['shape_min']:.2f}..{r['shape_max']:.2f}) "
            f"{r['in_plane_med']:>6.2f} {r['out_of_plane_med']:>7.2f} {r['floor_med']:>5.2f} {r['residual_med']:>6.2f} "
            f"{r['sep_med']:>7.2f} ({r['sep_min']:.2f}..{r['sep_max']:.2f}) {r['centroid_med']:>8.2f} "
            f"{100 * r['channel_med']:>6.1f}% {100 * r['uplink_med']:>5.1f}% "
            f"{r['collisions_med']:>5g} {r['failsafes_med']:>4g} {r['sat_med']:>6.3f}"
        )
    if errors:
        print(f"runs with an error: {errors:g}")
    png = draw(rows, Path(args.png) if args.png else outs[0] / "fidelity-map.png")
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
