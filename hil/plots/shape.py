"""The shape figure of a lockstep run: shape error, centroid offset and radius error.

The shape error is each vehicle's 3-D distance from the phase's target pattern (the field's
equilibrium of Eq. 6) laid about the fleet's centroid: in plane, rho about the centroid minus
the target rho; out of plane, the height off the pattern's plane. The centroid offset is the centroid's distance from the virtual centre;
definitions in ``hil/summary.py``, keys in ``timeseries.SHAPE_KEYS``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from hil.plots.canvas import phase_lines, save
from hil.plots.timeseries import SHAPE_KEYS, phase_rho_d, require


def _phase_samples(t: np.ndarray, starts: np.ndarray) -> list[np.ndarray]:
    """Sample indices of each phase: [start, next start), the last phase to the end."""
    out = []
    for k, t0 in enumerate(starts):
        if k + 1 < len(starts):
            out.append(np.flatnonzero((t >= t0 - 1e-9) & (t < starts[k + 1] - 1e-9)))
        else:
            out.append(np.flatnonzero(t >= t0 - 1e-9))
    return out


def plot_shape(ts: Mapping[str, np.ndarray], path) -> Figure:
    """Shape against offset (a common translation of the fleet moves its centroid, not its
    shape, so the two are drawn apart): every vehicle's 3-D shape error (solid) and, where the
    run has them, its in-plane (dashed) and out-of-plane (dash-dot) components, the centroid's offset from the virtual centre (3-D and
    per NED axis), and the radius error about the virtual centre for comparison (same scale as
    the shape error); phase boundaries dotted, each phase's rho_d and target written on top."""
    require(ts, ("t_s", "names", "phase_start_s", "rho_d_m", "radius_error_m", "pos_form_m") + SHAPE_KEYS,
             "plot_shape")  # fmt: skip
    names = [str(s) for s in np.asarray(ts["names"])]
    t = np.asarray(ts["t_s"], dtype=float)
    shape = np.asarray(ts["shape_error_m"], dtype=float)
    radius = np.asarray(ts["radius_error_m"], dtype=float)
    c_rel = np.asarray(ts["pos_form_m"], dtype=float).mean(axis=1)  # centroid - centre, NED
    c_off = np.asarray(ts["centroid_offset_m"], dtype=float)
    target = np.asarray(ts["target_rho_m"], dtype=float)
    starts = np.asarray(ts["phase_start_s"], dtype=float)
    fig = Figure(figsize=(12, 10.5), layout="constrained")
    ax_s, ax_c, ax_r = fig.subplots(3, 1, sharex=True)
    ax_r.sharey(ax_s)
    parts = {
        k: np.asarray(ts[k], dtype=float) for k in ("shape_in_plane_m", "shape_out_of_plane_m") if k in ts
    }
    for i, name in enumerate(names):
        ax_s.plot(t, shape[:, i], color=f"C{i % 10}", lw=1.4, label=name)
        ax_r.plot(t, radius[:, i], color=f"C{i % 10}", lw=1.4, label=name)
    for key, ls, what in (
        ("shape_in_plane_m", "--", "in plane"),
        ("shape_out_of_plane_m", "-.", "out of plane"),
    ):
        if key in parts:
            for i, name in enumerate(names):
                ax_s.plot(t, parts[key][:, i], color=f"C{i % 10}", lw=0.8, ls=ls, label=f"{name} {what}")
    for ax in (ax_s, ax_r):
        ax.axhline(0.0, color="k", lw=0.8)
    ax_s.set_ylabel("shape error [m]")
    ax_s.set_title("(a) shape error, 3-D: distance from the target pattern (the field's equilibrium) about the "
                   "fleet's centroid\nits parts: in plane ρ − target ρ (--), out of plane (-.)")  # fmt: skip
    ax_c.plot(t, c_off, color="k", lw=1.8, label="|c − centre| (3-D)")
    for a, lab in enumerate(("north", "east", "down")):
        ax_c.plot(t, c_rel[:, a], color=f"C{a + 5}", lw=1.0, ls="--", label=f"{lab} component")
    ax_c.axhline(0.0, color="0.3", lw=0.6)
    ax_c.set_ylabel("centroid offset [m]")
    ax_c.set_title("(b) centroid c of the fleet against the virtual centre")
    ax_r.set_ylabel("radius error [m]")
    ax_r.set_title("(c) radius error ρ − ρ_d about the virtual centre (for comparison; same scale as (a))")
    ax_r.set_xlabel("time [s]")
    rows = []
    rho_d = phase_rho_d(ts)
    for k, sel in enumerate(_phase_samples(t, starts)):
        if sel.size == 0:
            continue
        last = sel[-1]
        err = np.abs(shape[last])
        ax_s.annotate(f"ρ_d = {rho_d[k][1]:g} m\ntarget {target[last]:.3g} m", (max(starts[k], t[0]), 1.0),
                      xycoords=("data", "axes fraction"), xytext=(4, -4), textcoords="offset points",
                      va="top", fontsize=8, color="0.25")  # fmt: skip
        row = f"phase {k + 1}: shape |e| median {np.median(err):.2f} / max {np.max(err):.2f} m"
        if parts:
            row += " (in plane max {:.2f}, out of plane max {:.2f})".format(
                *(float(np.max(np.abs(parts[key][last]))) for key in parts)
            )
        for key, what in (("gps_floor_m", "GPS floor"), ("guidance_residual_m", "guidance residual")):
            if key in ts and np.all(np.isfinite(ts[key][last])):
                row += f", {what} max {float(np.max(ts[key][last])):.2f}"
        rows.append(row + f", centroid offset {c_off[last]:.2f} m")
    for ax in (ax_s, ax_c, ax_r):
        phase_lines(ax, ts)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right", ncols=2)
    fig.suptitle("Shape error, centroid offset and radius error of the fleet; at each phase's end:\n"
                 + "\n".join(rows), fontsize=10)  # fmt: skip
    return save(fig, path)
