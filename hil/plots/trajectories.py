"""Fig. 7 of the paper: a lockstep run's trajectories, in the moving formation frame (with each
phase's target ring rho_d) and over ground."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from hil.plots.canvas import save
from hil.plots.timeseries import phase_rho_d, require


def _span(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanmax(a) - np.nanmin(a)) if np.isfinite(a).any() else 0.0


def plot_fig7(ts: Mapping[str, np.ndarray], path) -> Figure:
    """Fig. 7: trajectories in the moving formation frame (with each phase's target ring) and
    over ground. East is horizontal, north vertical; start points are marked."""
    require(ts, ("t_s", "names", "pos_ned_m", "pos_form_m", "rho_d_m", "phase_start_s"), "plot_fig7")
    names = [str(s) for s in np.asarray(ts["names"])]
    form = np.asarray(ts["pos_form_m"], dtype=float)
    ground = np.asarray(ts["pos_ned_m"], dtype=float)
    fig = Figure(figsize=(13, 6.5), layout="constrained")
    ax_f = fig.add_subplot(1, 2, 1)
    ax_g = fig.add_subplot(1, 2, 2)
    phases = phase_rho_d(ts)
    theta = np.linspace(0, 2 * np.pi, 361)
    for k, (t0, rho_d) in enumerate(phases):
        if not math.isfinite(rho_d):
            continue
        colour = f"C{(k + 5) % 10}"
        label = f"phase {k + 1} (t ≥ {t0:g} s): ρ_d = {rho_d:g} m"
        if rho_d > 0:
            ax_f.plot(
                rho_d * np.sin(theta), rho_d * np.cos(theta), ls="--", color=colour, lw=1.2, label=label
            )
        else:
            ax_f.plot(0.0, 0.0, marker="+", ms=14, mew=2, color=colour, ls="", label=label + " (cluster)")
    for i, name in enumerate(names):
        c = f"C{i % 5}"
        ax_f.plot(form[:, i, 1], form[:, i, 0], color=c, lw=1.3, label=name)
        ax_f.plot(form[0, i, 1], form[0, i, 0], "o", color=c, ms=8, mfc="white", mew=2)
        ax_g.plot(ground[:, i, 1], ground[:, i, 0], color=c, lw=1.3, label=name)
        ax_g.plot(ground[0, i, 1], ground[0, i, 0], "o", color=c, ms=8, mfc="white", mew=2)
    start = Line2D([], [], marker="o", ls="", color="0.2", mfc="white", mew=2, label="start")
    ax_f.set_aspect("equal", adjustable="datalim")
    ax_f.set_xlabel("y′ east of the formation centre [m]")
    ax_f.set_ylabel("x′ north of the formation centre [m]")
    ax_f.set_title("(a) relative to the moving formation centre; dashed: target ring of each phase")
    h, lab = ax_f.get_legend_handles_labels()
    ax_f.legend(
        h + [start], lab + ["start"], fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncols=3
    )
    ax_f.grid(alpha=0.3)
    e_span, n_span = _span(ground[..., 1]), _span(ground[..., 0])
    scale = "" if max(e_span, n_span) < 3 * max(min(e_span, n_span), 1e-9) else " (axes not to scale)"
    ax_g.set_xlabel("east [m]")
    ax_g.set_ylabel("north [m]")
    ax_g.set_title(f"(b) over ground, NED origin of the fleet{scale}")
    h, lab = ax_g.get_legend_handles_labels()
    ax_g.legend(
        h + [start], lab + ["start"], fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncols=4
    )
    ax_g.grid(alpha=0.3)
    t = np.asarray(ts["t_s"], dtype=float)
    fig.suptitle(f"Fig. 7. Formation transition of {len(names)} UAVs, t = {t[0]:g}-{t[-1]:g} s")
    return save(fig, path)
