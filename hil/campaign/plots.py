"""A campaign's plots, drawn from its table alone: ``python -m hil.campaign.plots OUTDIR`` redraws them.

For each varied key X, one figure ``plots/X.png``: every metric against X, as the median over
the runs at each value of X (seeds, and the other keys' values) with the interquartile range
(25-75 %) shaded; and for each other varied key Y, ``plots/X_by_Y.png``, the same with one line
per value of Y. A boolean metric (``checks.N.pass``) is drawn as the fraction of runs where it
is true, titled with its check's name. Keys varied together (equal in every row) are one axis. Failed runs count in the ``failed`` panel only.

A key with more than :data:`MAX_LEVELS` distinct values (a ``--sample`` of a distribution) is
cut into :data:`N_BINS` bins (log-spaced when it spans a factor of 20 or more), and a split key
with more than :data:`MAX_SPLIT` values into :data:`N_SPLIT_BINS`; values that are not numbers
are categories. A key whose values span a factor of 20 or more gets a log axis. A campaign with
no varied key (seeds only) gets ``plots/metrics.png``: each metric's distribution over the seeds.

Metrics: the numeric columns matching :data:`DEFAULT_METRICS` (fnmatch patterns, or
``--metric``), null cells (a phase that never settled) left out of the statistics.
"""

from __future__ import annotations

import argparse
import fnmatch
import math
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display; harmless if already selected
import numpy as np
import pyarrow as pa
from matplotlib.figure import Figure

from hil.campaign.table import LEAD_COLUMNS, RUN_COLUMNS, read_table, varied_keys

DEFAULT_METRICS = (
    "phases.*.max_abs_radius_error_m_at_end",
    "phases.*.max_distance_from_centre_m_at_end",
    "phases.*.settle_s",
    "min_separation_m",
    "saturated_fraction",
    "checks.*.pass",
    "link.report_age_at_use_s.all.p95_s",
    "link.radio.channel.utilisation",
    "link.radio.channel.collided_transmissions",
    "realtime_factor",
)
MAX_LEVELS = 12
N_BINS = 10
MAX_SPLIT = 6
N_SPLIT_BINS = 4
LOG_SPAN = 20.0
PANEL_COLUMNS = 3
FAILED = "failed"


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def metric_columns(table: pa.Table, patterns=DEFAULT_METRICS) -> list[str]:
    """The table's numeric or boolean columns matching ``patterns``, in pattern order."""
    skip = {*LEAD_COLUMNS, *RUN_COLUMNS, *varied_or_guess(table)}
    out: list[str] = []
    for pat in patterns:
        for name in table.column_names:
            kind = table.schema.field(name).type
            numeric = pa.types.is_integer(kind) or pa.types.is_floating(kind) or pa.types.is_boolean(kind)
            if numeric and name not in skip and name not in out and fnmatch.fnmatchcase(name, pat):
                if table.column(name).null_count < table.num_rows:
                    out.append(name)
    return out


def varied_or_guess(table: pa.Table) -> list[str]:
    """The varied keys from the table's metadata, else the columns between ``seed`` and ``error``."""
    keys = varied_keys(table)
    if keys or "seed" not in table.column_names or "error" not in table.column_names:
        return keys
    names = table.column_names
    return names[names.index("seed") + 1 : names.index("error")]


class Levels:
    """The values of a key as plot positions: numbers (binned when many) or categories."""

    def __init__(self, values: list, max_levels: int, n_bins: int) -> None:
        present = [v for v in values if v is not None]
        self.numeric = bool(present) and all(_is_number(v) for v in present)
        self.log = False
        if self.numeric:
            distinct = sorted(set(present))
            lo, hi = distinct[0], distinct[-1]
            self.log = lo > 0 and hi / lo >= LOG_SPAN
            if len(distinct) <= max_levels:
                self.edges = None
                self.positions = [float(v) for v in distinct]
                self.labels = [f"{v:g}" for v in distinct]
                self._index = {v: i for i, v in enumerate(distinct)}
            else:
                self.edges = np.geomspace(lo, hi, n_bins + 1) if self.log else np.linspace(lo, hi, n_bins + 1)
                mids = (
                    np.sqrt(self.edges[:-1] * self.edges[1:])
                    if self.log
                    else 0.5 * (self.edges[:-1] + self.edges[1:])
                )
                self.positions = [float(m) for m in mids]
                self.labels = [f"{a:.3g}..{b:.3g}" for a, b in zip(self.edges[:-1], self.edges[1:])]
        else:
            distinct = list(dict.fromkeys(str(v) for v in present))
            self.edges = None
            self.positions = [float(i) for i in range(len(distinct))]
            self.labels = distinct
            self._index = {v: i for i, v in enumerate(distinct)}

    def index(self, v) -> int | None:
        if v is None:
            return None
        if self.edges is not None:
            return int(min(np.searchsorted(self.edges, v, side="right") - 1, len(self.positions) - 1))
        return self._index.get(v if self.numeric else str(v))


def _stats(ys: np.ndarray, boolean: bool) -> tuple[float, float, float]:
    ys = ys[np.isfinite(ys)]
    if ys.size == 0:
        return (math.nan,) * 3
    if boolean:
        m = float(np.mean(ys))
        return m, m, m
    q1, med, q3 = np.percentile(ys, [25, 50, 75])
    return float(med), float(q1), float(q3)


def _values(table: pa.Table, name: str, ok: np.ndarray) -> np.ndarray:
    vals = table.column(name).to_pylist()
    return np.array([math.nan if (v is None or not o) else float(v) for v, o in zip(vals, ok)])


def _title(table: pa.Table, metric: str) -> str:
    m = re.fullmatch(r"checks\.(\d+)\.pass", metric)
    if m and f"checks.{m.group(1)}.name" in table.column_names:
        names = [n for n in table.column(f"checks.{m.group(1)}.name").to_pylist() if n]
        if names:
            return f"pass rate: {names[0]}"
    return metric


def _panels(n: int) -> tuple[Figure, list]:
    cols = min(PANEL_COLUMNS, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.6 * cols, 3.3 * rows), layout="constrained")
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(n)]
    return fig, axes


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def plot_against(
    table: pa.Table, x_key: str, metrics: list[str], out: Path, split_key: str | None = None
) -> Path:
    """One figure: each metric against ``x_key`` (median and IQR), one line per ``split_key`` value."""
    ok = (
        np.array([e is None for e in table.column("error").to_pylist()])
        if "error" in table.column_names
        else np.ones(table.num_rows, dtype=bool)
    )
    xs = table.column(x_key).to_pylist()
    xl = Levels(xs, MAX_LEVELS, N_BINS)
    xi = [xl.index(v) for v in xs]
    if split_key is not None:
        ss = table.column(split_key).to_pylist()
        sl = Levels(ss, MAX_SPLIT, N_SPLIT_BINS)
        si = [sl.index(v) for v in ss]
        groups = [(f"{split_key} = {lab}", [i == g for i in si]) for g, lab in enumerate(sl.labels)]
    else:
        groups = [(None, [True] * table.num_rows)]
    panels = list(metrics) + ([FAILED] if not ok.all() else [])
    fig, axes = _panels(len(panels))
    for ax, metric in zip(axes, panels):
        boolean = metric == FAILED or pa.types.is_boolean(table.schema.field(metric).type)
        ys_all = (~ok).astype(float) if metric == FAILED else _values(table, metric, ok)
        for label, member in groups:
            member = np.array(member, dtype=bool)
            med, q1, q3 = [], [], []
            for level in range(len(xl.positions)):
                sel = member & np.array([i == level for i in xi], dtype=bool)
                m, a, b = _stats(ys_all[sel], boolean)
                med.append(m), q1.append(a), q3.append(b)
            line = ax.plot(xl.positions, med, marker="o", ms=3, label=label)[0]
            if not boolean:
                ax.fill_between(xl.positions, q1, q3, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_title(_title(table, metric) if metric != FAILED else "failed runs (fraction)", fontsize=8)
        if boolean:
            ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(x_key, fontsize=8)
        ax.tick_params(labelsize=7)
        if xl.log:
            ax.set_xscale("log")
        if not xl.numeric:
            ax.set_xticks(xl.positions, xl.labels, rotation=30, ha="right")
        ax.grid(True, alpha=0.3)
    if split_key is not None and axes:
        axes[0].legend(fontsize=7)
    what = f"by {split_key}" if split_key else "over the other keys and the seeds"
    fig.suptitle(f"median and interquartile range {what}; {table.num_rows} runs", fontsize=9)
    path = out / (f"{_safe(x_key)}_by_{_safe(split_key)}.png" if split_key else f"{_safe(x_key)}.png")
    fig.savefig(path, dpi=110)
    return path


def plot_over_seeds(table: pa.Table, metrics: list[str], out: Path) -> Path:
    """No varied key: each metric's distribution over the seeds (histogram, median, IQR)."""
    ok = (
        np.array([e is None for e in table.column("error").to_pylist()])
        if "error" in table.column_names
        else np.ones(table.num_rows, dtype=bool)
    )
    fig, axes = _panels(max(1, len(metrics)))
    for ax, metric in zip(axes, metrics):
        ys = _values(table, metric, ok)
        ys = ys[np.isfinite(ys)]
        if ys.size:
            ax.hist(ys, bins=min(30, max(5, ys.size // 3)), alpha=0.7)
            q1, med, q3 = np.percentile(ys, [25, 50, 75])
            for v, style in ((med, "-"), (q1, "--"), (q3, "--")):
                ax.axvline(v, color="k", ls=style, lw=0.8)
        ax.set_title(_title(table, metric), fontsize=8)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"distribution over {table.num_rows} runs (median solid, quartiles dashed)", fontsize=9)
    path = out / "metrics.png"
    fig.savefig(path, dpi=110)
    return path


def _distinct_keys(table: pa.Table, keys: list[str]) -> list[str]:
    """``keys`` without those equal to an earlier one in every row (keys varied together, as in
    ``--set link.downlink.HEARTBEAT+link.ground.HEARTBEAT=...``): one axis each."""
    out: list[str] = []
    for k in keys:
        values = table.column(k).to_pylist()
        if not any(values == table.column(o).to_pylist() for o in out):
            out.append(k)
    return out


def plot_campaign(out_dir: str | Path, metrics=DEFAULT_METRICS) -> list[Path]:
    """Draw every plot of a campaign folder into ``OUT/plots/`` (replacing its PNGs) from ``OUT/table.parquet``."""
    out_dir = Path(out_dir)
    table = read_table(out_dir)
    plots = out_dir / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    for old in plots.glob("*.png"):  # the folder is the plots' own: no stale figure stays
        old.unlink()
    columns = metric_columns(table, metrics)
    if table.num_rows == 0:
        return []
    keys = _distinct_keys(table, [k for k in varied_or_guess(table) if k in table.column_names])
    if not keys:
        return [plot_over_seeds(table, columns, plots)]
    written = []
    for x in keys:
        written.append(plot_against(table, x, columns, plots))
        for y in keys:
            if y != x:
                written.append(plot_against(table, x, columns, plots, split_key=y))
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m hil.campaign.plots",
        description="Redraw a campaign's plots from its table (OUTDIR/table.parquet).",
    )
    ap.add_argument("out_dir", metavar="OUTDIR", help="the campaign folder (gcs sweep --out)")
    ap.add_argument(
        "--metric",
        action="append",
        metavar="PATTERN",
        help="a column to plot, fnmatch pattern (repeatable; default: " + ", ".join(DEFAULT_METRICS) + ")",
    )
    args = ap.parse_args(argv)
    if not (Path(args.out_dir) / "table.parquet").exists():
        print(f"{ap.prog}: error: {args.out_dir}/table.parquet not found", file=sys.stderr)
        return 2
    written = plot_campaign(args.out_dir, tuple(args.metric) if args.metric else DEFAULT_METRICS)
    print(f"wrote {len(written)} plots in {Path(args.out_dir) / 'plots'}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
