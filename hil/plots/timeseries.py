"""A lockstep run's time series as the figures read it: the keys, the loader, shared readers.

The keys and their shapes are the table in the ``hil.plots`` package docstring (written by
``hil/lockstep/recorder.py`` as ``timeseries.npz``); :func:`require` names the missing ones.
No matplotlib here: reading a run does not import it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np

TIMESERIES_KEYS = (
    "t_s", "names", "pos_ned_m", "pos_form_m", "vel_ned_mps", "airspeed_mps", "euler_rad",
    "rates_rps", "cmd_U_mps", "cmd_phi_rad", "cmd_theta_rad", "cmd_psi_rad", "ref_U_mps",
    "ref_phi_rad", "ref_theta_rad", "ref_psi_rad", "surf_cmd", "surf", "surf_limits", "rho_m",
    "rho_d_m", "radius_error_m", "phase_start_s", "centroid_ned_m", "centroid_offset_m",
    "shape_error_m", "shape_in_plane_m", "shape_out_of_plane_m", "target_rho_m",
)  # fmt: skip
SHAPE_KEYS = ("centroid_ned_m", "centroid_offset_m", "shape_error_m", "target_rho_m")


def load_timeseries(path) -> dict[str, np.ndarray]:
    """Read ``timeseries.npz`` into a dict of arrays (no pickles)."""
    with np.load(os.fspath(path), allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def require(ts: Mapping[str, np.ndarray], keys: Sequence[str], what: str) -> None:
    missing = [k for k in keys if k not in ts]
    if missing:
        raise KeyError(f"{what}: time series is missing key(s) {missing} (see hil.plots module docstring)")


def phase_rho_d(ts) -> list[tuple[float, float]]:
    """(phase start, rho_d) for each phase, from rho_d_m sampled at the phase start."""
    t = np.asarray(ts["t_s"], dtype=float)
    rho_d = np.asarray(ts["rho_d_m"], dtype=float)
    out = []
    for t0 in np.asarray(ts["phase_start_s"], dtype=float):
        k = int(np.clip(np.searchsorted(t, t0, side="left"), 0, t.size - 1))
        if k + 1 < t.size and t[k] < t0:
            k += 1
        out.append((float(t0), float(rho_d[k])))
    return out


def vehicle_index(ts, vehicle) -> tuple[int, str]:
    names = [str(s) for s in np.asarray(ts["names"])]
    if isinstance(vehicle, str):
        if vehicle not in names:
            raise KeyError(f"vehicle {vehicle!r} not in time series names {names}")
        i = names.index(vehicle)
    else:
        i = int(vehicle)
        if not -len(names) <= i < len(names):
            raise IndexError(f"vehicle index {i} out of range for {len(names)} vehicles")
        i %= len(names)
    return i, names[i]
