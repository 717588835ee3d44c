"""The fidelity map: shape error and true minimum separation against guidance rate.

For the paper's pattern sequence on the paper's hardware (``examples/paper-radio.toml``:
emulated avionics, EB-85A GPS, the MU-2-429 radio), flown by the campaign runner over the
guidance rate (0.25-5 Hz; the vehicles report at the same rate and the link budget's channel
load goes with it), the guidance law (the paper's literal law, "paper", and the link-designed
guidance, "link") and the GPS error's fleet-common share (0: independent receivers, the worst
case; 0.9573: the model's default, ``firmware_model/sensors/gps.py``). Each point is the median over
the seeds, with the spread (min..max) as a band.

Fly the campaign (200 lockstep runs, ~10 min on 2 cores), then draw::

    gcs sweep --fleet examples/paper-radio.toml \\
        --set guidance.rate_hz=0.25,0.5,1,2,5 \\
        --set guidance.law=paper,link --set gps.common_fraction=0,0.9573 \\
        --seeds 1-10 --out out/fidelity-map
    python tools/fidelity_map.py out/fidelity-map --png docs/fidelity-map.png

It prints the table of medians and writes the figure. The shape error of a run is the worst
phase's max over the vehicles at its end (``summary.json`` ``phases[k].shape_error_m_at_end``);
the separation is the run's true minimum; the channel is the radio model's utilisation.
"""

from __future__ import annotations

import argparse
import sys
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


def _col(t: dict, key: str) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in t[key]], dtype=float)


def figures(out_dir: Path) -> tuple[list[dict], float]:
    """One row per (law, split, rate): medians and spreads over the seeds."""
    t = read_table(out_dir).to_pydict()
    n_phases = sum(1 for k in t if k.endswith(".shape_error_m_at_end.max") and k.startswith("phases."))
    shape = np.nanmax(
        np.stack([_col(t, f"phases.{k}.shape_error_m_at_end.max") for k in range(n_phases)]), axis=0
    )
    centroid = np.nanmax(
        np.stack([_col(t, f"phases.{k}.centroid_offset_m_at_end") for k in range(n_phases)]), axis=0
    )
    sep = _col(t, "true_min_separation_m")
    chan = _col(t, "link.radio.channel.utilisation")
    coll = _col(t, "link.radio.channel.collided_transmissions")
    fs = sum(_col(t, f"link.vehicles.{n}.failsafe_engaged") for n in "ABC")
    sat = _col(t, "saturated_fraction")
    err = np.array([bool(e) for e in t["error"]])
    rate, law, split = _col(t, RATE), np.array(t[LAW]), _col(t, SPLIT)
    rows = []
    for lw in sorted(set(law)):
        for sp in sorted(set(split)):
            for r in sorted(set(rate)):
                m = (law == lw) & (split == sp) & (rate == r) & ~err
                if not m.any():
                    continue
                rows.append(
                    {
                        "law": lw,
                        "common_fraction": sp,
                        "rate_hz": r,
                        "seeds": int(m.sum()),
                        "shape_med": float(np.median(shape[m])),
                        "shape_min": float(shape[m].min()),
                        "shape_max": float(shape[m].max()),
                        "sep_med": float(np.median(sep[m])),
                        "sep_min": float(sep[m].min()),
                        "sep_max": float(sep[m].max()),
                        "centroid_med": float(np.median(centroid[m])),
                        "channel_med": float(np.median(chan[m])),
                        "collisions_med": float(np.median(coll[m])),
                        "failsafes_med": float(np.median(fs[m])),
                        "sat_med": float(np.median(sat[m])),
                    }
                )
    return rows, float(err.sum())


def draw(rows: list[dict], png: Path) -> Path:
    fig, (ax1, ax2, ax3, ax4) = plt.subplots(4, 1, figsize=(8, 12), sharex=True)
    styles = {
        ("paper", 0.0): ("tab:red", "--"),
        ("paper", 0.9573): ("tab:red", "-"),
        ("link", 0.0): ("tab:blue", "--"),
        ("link", 0.9573): ("tab:blue", "-"),
    }
    for (lw, sp), (color, ls) in styles.items():
        rs = [r for r in rows if r["law"] == lw and r["common_fraction"] == sp]
        if not rs:
            continue
        x = np.array([r["rate_hz"] for r in rs])
        label = f"law {lw}, GPS common {sp:g}"
        for ax, key in ((ax1, "shape"), (ax2, "sep")):
            med = np.array([r[f"{key}_med"] for r in rs])
            ax.plot(x, med, ls, color=color, marker="o", label=label)
            ax.fill_between(
                x,
                [r[f"{key}_min"] for r in rs],
                [r[f"{key}_max"] for r in rs],
                color=color,
                alpha=0.08 if ls == "--" else 0.15,
            )
        ax3.plot(x, [100 * r["channel_med"] for r in rs], ls, color=color, marker="s", label=label)
        ax4.plot(
            x, [r["failsafes_med"] for r in rs], ls, color=color, marker="v", label=f"failsafes, {label}"
        )
        if lw == "link" and sp > 0:
            ax4.plot(
                x,
                [r["collisions_med"] for r in rs],
                ":",
                color="k",
                marker="x",
                label="collisions (link, common)",
            )
    ax1.axhline(1.0, color="grey", lw=0.8, ls=":")
    ax1.text(0.26, 1.05, "target median 1.0 m", color="grey", fontsize=8)
    ax1.set_ylabel("shape error at phase end (m)\nworst phase, max over vehicles")
    ax1.set_yscale("log")
    ax2.axhline(1.5, color="grey", lw=0.8, ls=":")
    ax2.text(0.26, 1.6, "1.5 m floor", color="grey", fontsize=8)
    ax2.set_ylabel("true minimum separation (m)")
    ax3.axhline(80, color="grey", lw=0.8, ls=":")
    ax3.text(0.26, 72, "80 % design limit", color="grey", fontsize=8)
    ax3.set_ylabel("MU-2 channel utilisation (%)")
    ax4.set_ylabel("per run (median):\nfailsafes, collisions")
    ax4.set_yscale("symlog", linthresh=1)
    ax4.set_ylim(bottom=0)
    ax4.set_xlabel("guidance rate (Hz) = report rate")
    ax4.set_xscale("log")
    ax4.set_xticks([0.25, 0.5, 1, 2, 5])
    ax4.set_xticklabels(["0.25", "0.5", "1", "2", "5"])
    ax4.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax1.legend(fontsize=8)
    ax4.legend(fontsize=7, ncol=2)
    ax1.set_title("paper-radio.toml over the MU-2: median over seeds (band: min..max)")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign", help="the campaign folder (gcs sweep --out)")
    ap.add_argument("--png", default=None, help="figure path (default CAMPAIGN/fidelity-map.png)")
    args = ap.parse_args(argv)
    out = Path(args.campaign)
    rows, errors = figures(out)
    print(
        f"{'law':5} {'GPS common':>10} {'rate':>5} {'seeds':>5} {'shape med (min..max)':>22} "
        f"{'sep med (min..max)':>20} {'centroid':>8} {'channel':>7} {'coll':>5} {'fs':>4} {'sat':>6}"
    )
    for r in rows:
        print(
            f"{r['law']:5} {r['common_fraction']:>10g} {r['rate_hz']:>5g} {r['seeds']:>5} "
            f"{r['shape_med']:>7.2f} ({r['shape_min']:.2f}..{r['shape_max']:.2f}) "
            f"{r['sep_med']:>7.2f} ({r['sep_min']:.2f}..{r['sep_max']:.2f}) {r['centroid_med']:>8.2f} "
            f"{100 * r['channel_med']:>6.1f}% {r['collisions_med']:>5g} {r['failsafes_med']:>4g} {r['sat_med']:>6.3f}"
        )
    if errors:
        print(f"runs with an error: {errors:g}")
    png = draw(rows, Path(args.png) if args.png else out / "fidelity-map.png")
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
