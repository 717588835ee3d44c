"""Figures of the paper as PNG: the potential fields (Figs. 2-3), a bifurcation diagram, and a
lockstep run's trajectories and time histories (Figs. 7-9).

Library functions only (scripts live in tools/). Each builds a ``matplotlib.figure.Figure``
directly (no pyplot global state; rendered by the Agg canvas), saves it as PNG and returns it.
One module per figure family, every name importable from here:

- ``fields.py``: the steering potential F^S (Eq. 6) over the formation plane, Figs. 2-3
  (:func:`plot_steering_pair`, :func:`plot_fig2`, :func:`plot_fig3`), and the bifurcation
  diagram of its stationary points (:func:`plot_bifurcation`);
- ``trajectories.py``: Fig. 7, trajectories in the formation frame and over ground;
- ``histories.py``: Figs. 8-9, one UAV's time histories;
- ``shape.py``: shape error, centroid offset and radius error of the fleet;
- ``run.py``: :func:`plot_run`, every figure of a run;
- ``timeseries.py``: the time-series keys, :func:`load_timeseries` and the reading helpers the
  run figures share; ``canvas.py``: the Agg canvas and the helpers that draw on any figure.

matplotlib is imported only where figures are drawn: importing this package, or reading a time
series (``TIMESERIES_KEYS``, ``SHAPE_KEYS``, :func:`load_timeseries`), does not import it; the
first figure function used imports its module (and matplotlib with it).


Run time series (the dict of arrays that ``gcs --lockstep --out DIR`` writes as
``timeseries.npz``; T samples, n vehicles, P phases):

====================  ===========  ==========================================================
key                   shape        meaning
====================  ===========  ==========================================================
t_s                   (T,)         time [s]
names                 (n,)         vehicle names
pos_ned_m             (T, n, 3)    position over ground, NED [m]
pos_form_m            (T, n, 3)    position relative to the moving formation centre, NED [m]
vel_ned_mps           (T, n, 3)    velocity over ground, NED [m/s]
airspeed_mps          (T, n)       airspeed U [m/s]
euler_rad             (T, n, 3)    roll, pitch, yaw [rad]
rates_rps             (T, n, 3)    p, q, r [rad/s]
cmd_*                 (T, n)       guidance commands U [m/s], phi, theta, psi [rad]
ref_*                 (T, n)       shaped references the servo tracks, same units
surf_cmd, surf        (T, n, 4)    de [rad], dt [N], da [rad], dr [rad]; before / after saturation
surf_limits           (4, 2)       min, max of each input
rho_m                 (T, n)       pattern coordinate rho (radius for a ring) [m]
rho_d_m               (T,)         desired rho [m]
radius_error_m        (T, n)       rho - rho_d [m]
phase_start_s         (P,)         start time of each phase [s]
centroid_ned_m        (T, 3)       the fleet's centroid over ground, NED [m]
centroid_offset_m     (T,)         |centroid - formation centre|, 3-D [m]
shape_error_m         (T, n)       3-D distance from the target pattern about the centroid [m]
shape_in_plane_m      (T, n)       its in-plane part, rho about the centroid - target_rho_m [m]
shape_out_of_plane_m  (T, n)       its out-of-plane part, z' about the centroid (NED) [m]
gps_floor_m           (T, n)       shape error a perfect controller leaves (own GPS errors) [m]
guidance_residual_m   (T, n)       shape error of the GPS fixes themselves [m]
target_rho_m          (T,)         the phase's target rho (the field's equilibrium) [m]
====================  ===========  ==========================================================

``shape.png`` (:func:`plot_shape`) draws the shape keys (definitions in ``hil/summary.py``).
"""

from __future__ import annotations

import importlib

from hil.plots.timeseries import SHAPE_KEYS as SHAPE_KEYS
from hil.plots.timeseries import TIMESERIES_KEYS, load_timeseries

__all__ = [
    "plot_steering_pair",
    "plot_fig2",
    "plot_fig3",
    "plot_bifurcation",
    "load_timeseries",
    "plot_fig7",
    "plot_fig8",
    "plot_fig9",
    "plot_shape",
    "plot_run",
    "TIMESERIES_KEYS",
]

# figure function -> the module of this package that draws it (imported on first use)
_FIGURES = {
    "plot_steering_pair": "fields",
    "plot_fig2": "fields",
    "plot_fig3": "fields",
    "plot_bifurcation": "fields",
    "plot_fig7": "trajectories",
    "plot_fig8": "histories",
    "plot_fig9": "histories",
    "plot_shape": "shape",
    "plot_run": "run",
}


def __getattr__(name: str):
    module = _FIGURES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value  # once imported, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_FIGURES))
