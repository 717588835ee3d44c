"""The canvas every figure of ``hil.plots`` is drawn on: Agg (no display), PNG at a fixed DPI.

:func:`save` writes a figure (creating its folder); :func:`phase_lines` marks a run's phase
changes on a time axis, as Figs. 8-9 and the shape figure do.
"""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")  # no display; harmless if already selected

import numpy as np
from matplotlib.figure import Figure

DPI = 120


def save(fig: Figure, path) -> Figure:
    path = os.fspath(path)
    parent = os.path.dirname(path)
    if parent:
        os.makedirs(parent, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return fig


def phase_lines(ax, ts) -> None:
    t = np.asarray(ts["t_s"])
    for k, t0 in enumerate(np.asarray(ts["phase_start_s"], dtype=float)):
        if t.size and t0 > t[0]:
            ax.axvline(t0, color="0.55", ls=":", lw=1, label="phase change" if k <= 1 else None)
