"""Every figure of a lockstep run at once: Figs. 7-9 and the shape figure, into one folder."""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from hil.plots.histories import plot_fig8, plot_fig9
from hil.plots.shape import plot_shape
from hil.plots.timeseries import SHAPE_KEYS, load_timeseries
from hil.plots.trajectories import plot_fig7


def plot_run(
    ts: Mapping[str, np.ndarray] | str | os.PathLike, out_dir, vehicle: int | str = 0
) -> dict[str, Figure]:
    """Write fig7.png, fig8.png, fig9.png and shape.png for a run into ``out_dir``.

    ``ts`` is the dict of arrays or a path to ``timeseries.npz``. Returns ``{path: Figure}`` in
    the order fig7, fig8, fig9, shape (iterating it gives the paths written). A time series of
    a run recorded before the shape keys existed (none of ``SHAPE_KEYS``) gets no shape.png.
    """
    if not isinstance(ts, Mapping):
        ts = load_timeseries(ts)
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    paths = [os.path.join(out_dir, f"fig{k}.png") for k in (7, 8, 9)]
    out = {
        paths[0]: plot_fig7(ts, paths[0]),
        paths[1]: plot_fig8(ts, paths[1], vehicle=vehicle),
        paths[2]: plot_fig9(ts, paths[2], vehicle=vehicle),
    }
    if any(k in ts for k in SHAPE_KEYS):
        p = os.path.join(out_dir, "shape.png")
        out[p] = plot_shape(ts, p)
    return out
