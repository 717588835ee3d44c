"""Figures of the paper as PNG: the potential fields (Figs. 2-3), a bifurcation diagram, and a
lockstep run's trajectories and time histories (Figs. 7-9).

Library functions only (scripts live in tools/). Each builds a ``matplotlib.figure.Figure``
directly (no pyplot global state; rendered by the Agg canvas), saves it as PNG and returns it.

Run time series (the dict of arrays that ``gcs --lockstep --out DIR`` writes as
``timeseries.npz``; T samples, n vehicles, P phases):

==================  ===========  ==========================================================
key                 shape        meaning
==================  ===========  ==========================================================
t_s                 (T,)         time [s]
names               (n,)         vehicle names
pos_ned_m           (T, n, 3)    position over ground, NED [m]
pos_form_m          (T, n, 3)    position relative to the moving formation centre, NED [m]
vel_ned_mps         (T, n, 3)    velocity over ground, NED [m/s]
airspeed_mps        (T, n)       airspeed U [m/s]
euler_rad           (T, n, 3)    roll, pitch, yaw [rad]
rates_rps           (T, n, 3)    p, q, r [rad/s]
cmd_*               (T, n)       guidance commands U [m/s], phi, theta, psi [rad]
ref_*               (T, n)       shaped references the servo tracks, same units
surf_cmd, surf      (T, n, 4)    de [rad], dt [N], da [rad], dr [rad]; before / after saturation
surf_limits         (4, 2)       min, max of each input
rho_m               (T, n)       pattern coordinate rho (radius for a ring) [m]
rho_d_m             (T,)         desired rho [m]
radius_error_m      (T, n)       rho - rho_d [m]
phase_start_s       (P,)         start time of each phase [s]
centroid_ned_m      (T, 3)       the fleet's centroid over ground, NED [m]
centroid_offset_m   (T,)         |centroid - formation centre|, 3-D [m]
shape_error_m       (T, n)       rho about the centroid - target_rho_m [m]
target_rho_m        (T,)         the phase's target rho (the field's equilibrium) [m]
==================  ===========  ==========================================================

``shape.png`` (:func:`plot_shape`) draws the last four (definitions in ``hil/summary.py``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")  # no display; harmless if already selected

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from gcs.potential import (
    Pattern,
    bifurcation_mu,
    fold_mu,
    pattern_rho,
    stationary_points,
    steering_potential,
)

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

_DPI = 120
_SURF_NAMES = ("δe", "δt", "δa", "δr")  # order of surf / surf_cmd / surf_limits rows

TIMESERIES_KEYS = (
    "t_s", "names", "pos_ned_m", "pos_form_m", "vel_ned_mps", "airspeed_mps", "euler_rad",
    "rates_rps", "cmd_U_mps", "cmd_phi_rad", "cmd_theta_rad", "cmd_psi_rad", "ref_U_mps",
    "ref_phi_rad", "ref_theta_rad", "ref_psi_rad", "surf_cmd", "surf", "surf_limits", "rho_m",
    "rho_d_m", "radius_error_m", "phase_start_s", "centroid_ned_m", "centroid_offset_m",
    "shape_error_m", "target_rho_m",
)  # fmt: skip
SHAPE_KEYS = ("centroid_ned_m", "centroid_offset_m", "shape_error_m", "target_rho_m")


def _save(fig: Figure, path) -> Figure:
    path = os.fspath(path)
    parent = os.path.dirname(path)
    if parent:
        os.makedirs(parent, exist_ok=True)
    fig.savefig(path, dpi=_DPI)
    return fig


# --------------------------------------------------------------------------------------------
# Figs. 2-3: steering potential F^S over the formation plane
# --------------------------------------------------------------------------------------------


def _field_pattern(T, rho_d, mu, C_h, C_e, L_e) -> Pattern:
    # Repulsion and speed play no part in F^S; C_r = 0 switches repulsion off.
    return Pattern(C_h=C_h, C_e=C_e, L_e=L_e, C_r=0.0, L_r=1.0, mu=mu, rho_d=rho_d, T=T,
                   euler_deg=(0.0, 0.0, 0.0), speed_mps=0.0)  # fmt: skip


def _describe(pts, rho_d: float) -> str:
    mins = [p.rho for p in pts if p.kind == "min"]
    maxs = [p.rho for p in pts if p.kind == "max"]
    fmt = ", ".join
    text = f"{'minimum' if len(mins) == 1 else 'minima'} at ρ = {fmt(f'{r:.2f}' for r in mins)} m"
    if maxs:
        text += f"; {'maximum' if len(maxs) == 1 else 'maxima'} at ρ = {fmt(f'{r:.2f}' for r in maxs)} m"
    return text


def plot_steering_pair(
    path,
    *,
    T: Sequence[float],
    rho_d: float,
    C_h: float,
    C_e: float,
    L_e: float,
    mus: tuple[float, float],
    extent_m: float,
    rho_range: tuple[float, float],
    fig_label: str,
) -> Figure:
    """F^S (Eq. 6) for two values of mu: 3-D surfaces over the north-east plane (top) and 1-D
    slices along rho with the stationary points marked (bottom). Euler angles are zero, so the
    formation plane is the horizontal plane and x' = north, y' = east."""
    mu_star = bifurcation_mu(C_h, C_e, L_e)
    ring = T[0] != 0 and T[1] == 0
    fig = Figure(figsize=(12, 9.5), layout="constrained")
    n_grid = 91
    north = np.linspace(-extent_m, extent_m, n_grid)
    east = np.linspace(-extent_m, extent_m, n_grid)
    NN, EE = np.meshgrid(north, east, indexing="ij")
    pos = np.stack([NN.ravel(), EE.ravel(), np.zeros(NN.size)], axis=1)
    rho_line = np.linspace(*rho_range, 600)
    for col, mu in enumerate(mus):
        letter = "ab"[col]
        pattern = _field_pattern(T, rho_d, mu, C_h, C_e, L_e)
        F = steering_potential(pattern_rho(pos, pattern), rho_d, mu, C_h, C_e, L_e).reshape(NN.shape)
        rel = "<" if mu < mu_star else ">"
        if mu < 0:
            cond = f"μ = {mu:g} < 0"
        else:
            cond = f"μ = {mu:g} {rel} μ* = {mu_star:.3g}"
        pts = stationary_points(rho_d, mu, C_h, C_e, L_e, rho_min=0.0 if ring else None)
        pts_in = [p for p in pts if rho_range[0] <= p.rho <= rho_range[1]]
        n_min = sum(p.kind == "min" for p in pts_in if not (ring and p.rho == 0.0))
        verdict = (
            "one well at ρ_d"
            if n_min == 1
            else f"{n_min} wells, ρ_d a maximum"
            if any(p.kind == "max" and p.rho == rho_d for p in pts)
            else f"{n_min} wells"
        )
        ax3 = fig.add_subplot(2, 2, col + 1, projection="3d")
        ax3.plot_surface(EE, NN, F, cmap="viridis", linewidth=0, antialiased=True, rcount=60, ccount=60)
        ax3.set_xlabel("east y [m]")
        ax3.set_ylabel("north x [m]")
        ax3.set_zlabel("$F^S$", labelpad=8)
        ax3.set_title(f"{fig_label}({letter}) {cond}: {verdict}")
        ax3.view_init(elev=32, azim=-60)

        ax = fig.add_subplot(2, 2, col + 3)
        Fl = steering_potential(rho_line, rho_d, mu, C_h, C_e, L_e)
        ax.plot(rho_line, Fl, color="C0", lw=2)
        for p in pts_in:
            if ring and p.rho == 0.0:
                continue  # the axis l = 0 is a cone point of the surface, not a stationary point
            Fp = float(steering_potential(p.rho, rho_d, mu, C_h, C_e, L_e))
            if p.kind == "min":
                ax.plot(p.rho, Fp, "o", color="C2", ms=9, zorder=5)
            else:
                ax.plot(p.rho, Fp, "v", color="C3", ms=9, zorder=5)
        ax.axvline(rho_d, color="0.4", ls=":", lw=1)
        centre_is_max = any(p.kind == "max" and p.rho == rho_d for p in pts)
        ax.annotate("ρ_d", (rho_d, 0.03 if centre_is_max else 0.8), xycoords=("data", "axes fraction"), xytext=(4, 0),
                    textcoords="offset points", color="0.3")  # fmt: skip
        ax.set_xlim(*rho_range)
        lo_F, hi_F = float(Fl.min()), float(Fl.max())
        ax.set_ylim(lo_F - 0.05 * (hi_F - lo_F), hi_F + 0.3 * (hi_F - lo_F))  # headroom for the legend
        ax.set_xlabel("ρ = l, radius in the formation plane [m]" if ring else "ρ = x′ (north) [m]")
        ax.set_ylabel("$F^S$")
        shown = [p for p in pts_in if not (ring and p.rho == 0.0)]
        ax.set_title(f"({letter}) slice along ρ: {_describe(shown, rho_d)}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(
            handles=[
                Line2D([], [], color="C0", lw=2, label="$F^S(\\rho)$, Eq. 6"),
                Line2D([], [], color="C2", marker="o", ls="", label="minimum"),
                Line2D([], [], color="C3", marker="v", ls="", label="maximum"),
            ],
            loc="upper center",
            fontsize=8,
            ncols=3,
        )
    fig.suptitle(
        f"{fig_label}. Bifurcating potential field: T = [{T[0]:g} {T[1]:g}], Φ = Θ = Ψ = 0, "
        f"ρ_d = {rho_d:g} m, C_e = {C_e:g}, L_e = {L_e:g}, C_h = {C_h:g}  (μ* = C_h·L_e/(2C_e) = {mu_star:.3g})"
    )
    return _save(fig, path)


def plot_fig2(path, mu_neg: float = -1.0, mu_pos: float = 3.0) -> Figure:
    """Paper Fig. 2: T = [0 1] (a line, rho = x'), rho_d = 0, C_e = 3, L_e = 3, C_h = 3."""
    return plot_steering_pair(path, T=(0.0, 1.0), rho_d=0.0, C_h=3.0, C_e=3.0, L_e=3.0, mus=(mu_neg, mu_pos),
                              extent_m=6.0, rho_range=(-6.0, 6.0), fig_label="Fig. 2")  # fmt: skip


def plot_fig3(path, mu_neg: float = -1.0, mu_pos: float = 1.5) -> Figure:
    """Paper Fig. 3: T = [1 0] (a ring, rho = l), rho_d = 10, C_e = 1.5, L_e = 5, C_h = 0.2."""
    return plot_steering_pair(path, T=(1.0, 0.0), rho_d=10.0, C_h=0.2, C_e=1.5, L_e=5.0, mus=(mu_neg, mu_pos),
                              extent_m=20.0, rho_range=(0.0, 20.0), fig_label="Fig. 3")  # fmt: skip


# --------------------------------------------------------------------------------------------
# Bifurcation diagram
# --------------------------------------------------------------------------------------------


def _branches(mus: np.ndarray, rho_d: float, C_h: float, C_e: float, L_e: float):
    """Per mu: centre kind, and the offsets delta of the outer max pair and outer min pair."""
    centre_min = np.zeros(mus.size, dtype=bool)
    d_max = np.full(mus.size, np.nan)
    d_min = np.full(mus.size, np.nan)
    for k, mu in enumerate(mus):
        for p in stationary_points(rho_d, mu, C_h, C_e, L_e):
            if p.rho == rho_d:
                centre_min[k] = p.kind == "min"
            elif p.rho > rho_d:
                if p.kind == "max":
                    d_max[k] = p.rho - rho_d
                elif p.kind == "min":
                    d_min[k] = p.rho - rho_d
    return centre_min, d_max, d_min


def plot_bifurcation(
    path,
    *,
    C_h: float = 0.2,
    C_e: float = 1.5,
    L_e: float = 5.0,
    rho_d: float = 10.0,
    mu_range: tuple[float, float] = (-1.0, 1.5),
    fig_label: str = "Fig. 3 parameters",
) -> Figure:
    """Stationary rho of F^S against mu: minima solid, maxima dashed; mu* and the fold marked.

    Left: the whole range. Right: a zoom around mu* showing, when L_e > 2, the fold at
    ``fold_mu`` where an outer min/max pair appears before the subcritical pitchfork at mu*.
    """
    mu_star = bifurcation_mu(C_h, C_e, L_e)
    mu_fold = fold_mu(C_h, C_e, L_e)
    fig = Figure(figsize=(12, 5.2), layout="constrained")
    lo_zoom = (mu_fold if mu_fold is not None else mu_star) - 0.35 * mu_star
    hi_zoom = mu_star + 0.35 * mu_star
    for col, (lo, hi) in enumerate([mu_range, (lo_zoom, hi_zoom)]):
        ax = fig.add_subplot(1, 2, col + 1)
        mus = np.linspace(lo, hi, 1501)
        # include the critical values exactly so branches meet them
        extra = [m for m in (mu_star, mu_fold) if m is not None and lo < m < hi]
        mus = np.unique(np.concatenate([mus, extra]))
        centre_min, d_max, d_min = _branches(mus, rho_d, C_h, C_e, L_e)
        ax.plot(mus, np.where(centre_min, rho_d, np.nan), "C0-", lw=2, label="minimum")
        ax.plot(mus, np.where(~centre_min, rho_d, np.nan), "C3--", lw=2, label="maximum")
        for sign in (-1.0, 1.0):
            ax.plot(mus, rho_d + sign * d_min, "C0-", lw=2)
            ax.plot(mus, rho_d + sign * d_max, "C3--", lw=2)
        ax.axvline(mu_star, color="k", ls=":", lw=1)
        ax.annotate(f"μ* = {mu_star:.4g}", (mu_star, 0.02), xycoords=("data", "axes fraction"),
                    xytext=(4, 0), textcoords="offset points")  # fmt: skip
        if mu_fold is not None and lo < mu_fold < hi:
            ax.axvline(mu_fold, color="0.5", ls="-.", lw=1)
            ax.annotate(f"fold μ = {mu_fold:.4g}", (mu_fold, 0.92), xycoords=("data", "axes fraction"),
                        xytext=(-4, 0), textcoords="offset points", ha="right")  # fmt: skip
        ax.set_xlim(lo, hi)
        ax.set_xlabel("bifurcation parameter μ")
        ax.set_ylabel("stationary ρ [m]")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=9)
        ax.set_title("whole range" if col == 0 else "zoom around μ*")
    kind = "subcritical (L_e > 2): fold before μ*" if mu_fold is not None else "supercritical (L_e ≤ 2)"
    fig.suptitle(
        f"Stationary points of $F^S$ (Eq. 6), {fig_label}: C_h = {C_h:g}, C_e = {C_e:g}, L_e = {L_e:g}, "
        f"ρ_d = {rho_d:g} m\nminima solid, maxima dashed; pitchfork at μ* = C_h·L_e/(2C_e), {kind}"
    )
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# Figs. 7-9: a lockstep run
# --------------------------------------------------------------------------------------------


def load_timeseries(path) -> dict[str, np.ndarray]:
    """Read ``timeseries.npz`` into a dict of arrays (no pickles)."""
    with np.load(os.fspath(path), allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def _require(ts: Mapping[str, np.ndarray], keys: Sequence[str], what: str) -> None:
    missing = [k for k in keys if k not in ts]
    if missing:
        raise KeyError(f"{what}: time series is missing key(s) {missing} (see hil.plots module docstring)")


def _phase_lines(ax, ts) -> None:
    t = np.asarray(ts["t_s"])
    for k, t0 in enumerate(np.asarray(ts["phase_start_s"], dtype=float)):
        if t.size and t0 > t[0]:
            ax.axvline(t0, color="0.55", ls=":", lw=1, label="phase change" if k <= 1 else None)


def _wrap_pi(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _unwrap_finite(a) -> np.ndarray:
    """np.unwrap over the finite samples only (a NaN would poison every later sample)."""
    a = np.array(a, dtype=float)
    ok = np.isfinite(a)
    a[ok] = np.unwrap(a[ok])
    return a


def _span(a) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.nanmax(a) - np.nanmin(a)) if np.isfinite(a).any() else 0.0


def _phase_rho_d(ts) -> list[tuple[float, float]]:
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


def plot_fig7(ts: Mapping[str, np.ndarray], path) -> Figure:
    """Fig. 7: trajectories in the moving formation frame (with each phase's target ring) and
    over ground. East is horizontal, north vertical; start points are marked."""
    _require(ts, ("t_s", "names", "pos_ned_m", "pos_form_m", "rho_d_m", "phase_start_s"), "plot_fig7")
    names = [str(s) for s in np.asarray(ts["names"])]
    form = np.asarray(ts["pos_form_m"], dtype=float)
    ground = np.asarray(ts["pos_ned_m"], dtype=float)
    fig = Figure(figsize=(13, 6.5), layout="constrained")
    ax_f = fig.add_subplot(1, 2, 1)
    ax_g = fig.add_subplot(1, 2, 2)
    phases = _phase_rho_d(ts)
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
    return _save(fig, path)


def _vehicle_index(ts, vehicle) -> tuple[int, str]:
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


def plot_fig8(ts: Mapping[str, np.ndarray], path, vehicle: int | str = 0) -> Figure:
    """Fig. 8: one UAV's speed, angular rates, Euler angles, inputs (saturation limits dashed),
    radius and radius error; phase boundaries as vertical dotted lines."""
    _require(ts, ("t_s", "names", "vel_ned_mps", "airspeed_mps", "cmd_U_mps", "rates_rps", "euler_rad",
                  "surf_cmd", "surf", "surf_limits", "rho_m", "rho_d_m", "radius_error_m", "phase_start_s"),
             "plot_fig8")  # fmt: skip
    i, name = _vehicle_index(ts, vehicle)
    t = np.asarray(ts["t_s"], dtype=float)
    fig = Figure(figsize=(13, 13), layout="constrained")
    axs = fig.subplots(4, 2, sharex=True)
    ax = axs[0, 0]
    ax.plot(t, ts["airspeed_mps"][:, i], label="airspeed U")
    ax.plot(t, np.linalg.norm(ts["vel_ned_mps"][:, i, :], axis=1), label="ground speed |v|", alpha=0.8)
    ax.plot(t, ts["cmd_U_mps"][:, i], "k--", lw=1, label="U command")
    ax.set_ylabel("speed [m/s]")
    ax.set_title("speed")
    ax = axs[0, 1]
    for c, lab in enumerate(("p", "q", "r")):
        ax.plot(t, np.degrees(ts["rates_rps"][:, i, c]), label=lab)
    ax.set_ylabel("angular rate [deg/s]")
    ax.set_title("angular rates")
    ax = axs[1, 0]
    psi = np.degrees(_unwrap_finite(ts["euler_rad"][:, i, 2]))
    for c, lab in enumerate(("φ roll", "θ pitch")):
        ax.plot(t, np.degrees(ts["euler_rad"][:, i, c]), label=lab)
    ax.plot(t, psi, label="ψ yaw (unwrapped)")
    ax.set_ylabel("angle [deg]")
    ax.set_title("Euler angles")
    ax = axs[1, 1]
    ax.plot(t, ts["rho_m"][:, i], label="ρ (radius)")
    ax.plot(t, ts["rho_d_m"], "k--", lw=1.2, label="desired ρ_d")
    ax.set_ylabel("radius [m]")
    ax.set_title("radius and desired radius")
    limits = np.asarray(ts["surf_limits"], dtype=float)
    surf = np.asarray(ts["surf"], dtype=float)
    surf_cmd = np.asarray(ts["surf_cmd"], dtype=float)
    ax = axs[2, 0]
    for c in (0, 2, 3):
        colour = {0: "C0", 2: "C1", 3: "C2"}[c]
        ax.plot(t, surf[:, i, c], color=colour, label=f"{_SURF_NAMES[c]} applied")
        ax.plot(t, surf_cmd[:, i, c], color=colour, ls=":", lw=1, label=f"{_SURF_NAMES[c]} before saturation")
        for lim in limits[c]:
            ax.axhline(lim, color=colour, ls="--", lw=1)
    ax.set_ylabel("deflection [rad]")
    ax.set_title("control surfaces; dashed: saturation limits (δe ±0.35, δa/δr ±0.79 rad)"
                 if np.allclose(limits[[0, 2, 3]], [[-0.35, 0.35], [-0.79, 0.79], [-0.79, 0.79]])
                 else "control surfaces; dashed: saturation limits", fontsize=9)  # fmt: skip
    ax = axs[2, 1]
    ax.plot(t, surf[:, i, 1], color="C4", label="δt applied")
    ax.plot(t, surf_cmd[:, i, 1], color="C4", ls=":", lw=1, label="δt before saturation")
    for lim in limits[1]:
        ax.axhline(lim, color="C4", ls="--", lw=1)
    ax.set_ylabel("thrust offset δt [N]")
    ax.set_title(f"thrust; dashed: limits {limits[1, 0]:g} .. {limits[1, 1]:g} N", fontsize=9)
    ax = axs[3, 0]
    ax.plot(t, ts["radius_error_m"][:, i], color="C3", label="ρ - ρ_d")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("radius error [m]")
    ax.set_title("distance from desired radius")
    ax = axs[3, 1]
    err = np.asarray(ts["radius_error_m"], dtype=float)
    for j, other in enumerate([str(s) for s in np.asarray(ts["names"])]):
        ax.plot(t, err[:, j], lw=2.0 if j == i else 1.0, label=other)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("radius error [m]")
    ax.set_title("radius error, all UAVs")
    for ax in axs.flat:
        _phase_lines(ax, ts)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncols=2 if ax is axs[2, 0] else 1)
    for ax in axs[-1]:
        ax.set_xlabel("time [s]")
    sat = _saturation_summary(surf_cmd[:, i, :], limits)
    fig.suptitle(f"Fig. 8. Time histories of UAV {name}: speed, angular rate, Euler angles, inputs and "
                 f"distance from desired radius\n{sat}")  # fmt: skip
    return _save(fig, path)


def _saturation_summary(cmd: np.ndarray, limits: np.ndarray) -> str:
    """Fraction of samples where each input's command was outside its limits."""
    if cmd.size == 0:
        return "no samples"
    parts = []
    for c, name in enumerate(_SURF_NAMES):
        out = np.mean((cmd[:, c] < limits[c, 0]) | (cmd[:, c] > limits[c, 1]))
        parts.append(f"{name} {100 * out:.1f}%")
    return "commands beyond saturation: " + ", ".join(parts)


def plot_fig9(ts: Mapping[str, np.ndarray], path, vehicle: int | str = 0) -> Figure:
    """Fig. 9: controlled variables U, phi, theta, psi against the ground station's commands
    (cmd_*) and the shaped references the servo tracks (ref_*)."""
    keys = (
        "t_s",
        "names",
        "airspeed_mps",
        "euler_rad",
        "phase_start_s",
        "cmd_U_mps",
        "cmd_phi_rad",
        "cmd_theta_rad",
        "cmd_psi_rad",
        "ref_U_mps",
        "ref_phi_rad",
        "ref_theta_rad",
        "ref_psi_rad",
    )
    _require(ts, keys, "plot_fig9")  # fmt: skip
    i, name = _vehicle_index(ts, vehicle)
    t = np.asarray(ts["t_s"], dtype=float)
    fig = Figure(figsize=(12, 10), layout="constrained")
    axs = fig.subplots(4, 1, sharex=True)
    ax = axs[0]
    ax.plot(t, ts["airspeed_mps"][:, i], color="C0", lw=1.8, label="U (airspeed)")
    ax.plot(t, ts["cmd_U_mps"][:, i], color="k", ls="--", lw=1, label="command")
    ax.plot(t, ts["ref_U_mps"][:, i], color="C1", ls="-.", lw=1.2, label="shaped reference")
    ax.set_ylabel("U [m/s]")
    psi_true = _unwrap_finite(ts["euler_rad"][:, i, 2])
    for ax, c, key, sym in ((axs[1], 0, "phi", "φ"), (axs[2], 1, "theta", "θ"), (axs[3], 2, "psi", "ψ")):
        truth = ts["euler_rad"][:, i, c]
        cmd = np.asarray(ts[f"cmd_{key}_rad"][:, i], dtype=float)
        ref = np.asarray(ts[f"ref_{key}_rad"][:, i], dtype=float)
        if key == "psi":
            # plot headings on the unwrapped truth's branch so a +-180 deg crossing is no jump
            truth = psi_true
            cmd = psi_true + _wrap_pi(cmd - psi_true)
            ref = psi_true + _wrap_pi(ref - psi_true)
        ax.plot(t, np.degrees(truth), color="C0", lw=1.8, label=sym)
        ax.plot(t, np.degrees(cmd), color="k", ls="--", lw=1, label="command")
        ax.plot(t, np.degrees(ref), color="C1", ls="-.", lw=1.2, label="shaped reference")
        ax.set_ylabel(f"{sym} [deg]" + (" (unwrapped)" if key == "psi" else ""))
    for ax in axs:
        _phase_lines(ax, ts)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axs[-1].set_xlabel("time [s]")
    fig.suptitle(
        f"Fig. 9. Time histories of speed and Euler angles of UAV {name}: response, command, shaped reference"
    )
    return _save(fig, path)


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
    """Shape against offset (the radius error alone mixes the two): every vehicle's shape error (rho about the fleet's
    centroid minus the phase's target), the centroid's offset from the virtual centre (3-D and
    per NED axis), and the radius error about the virtual centre for comparison (same scale as
    the shape error); phase boundaries dotted, each phase's rho_d and target written on top."""
    _require(ts, ("t_s", "names", "phase_start_s", "rho_d_m", "radius_error_m", "pos_form_m") + SHAPE_KEYS,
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
    for i, name in enumerate(names):
        ax_s.plot(t, shape[:, i], color=f"C{i % 10}", lw=1.4, label=name)
        ax_r.plot(t, radius[:, i], color=f"C{i % 10}", lw=1.4, label=name)
    for ax in (ax_s, ax_r):
        ax.axhline(0.0, color="k", lw=0.8)
    ax_s.set_ylabel("shape error [m]")
    ax_s.set_title("(a) shape error: ρ about the fleet's centroid − target ρ (the field's equilibrium)")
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
    rho_d = _phase_rho_d(ts)
    for k, sel in enumerate(_phase_samples(t, starts)):
        if sel.size == 0:
            continue
        last = sel[-1]
        err = np.abs(shape[last])
        ax_s.annotate(f"ρ_d = {rho_d[k][1]:g} m\ntarget {target[last]:.3g} m", (max(starts[k], t[0]), 1.0),
                      xycoords=("data", "axes fraction"), xytext=(4, -4), textcoords="offset points",
                      va="top", fontsize=8, color="0.25")  # fmt: skip
        rows.append(
            f"phase {k + 1}: shape |e| median {np.median(err):.2f} / max {np.max(err):.2f} m, "
            f"centroid offset {c_off[last]:.2f} m"
        )
    for ax in (ax_s, ax_c, ax_r):
        _phase_lines(ax, ts)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right", ncols=2)
    fig.suptitle("Shape error, centroid offset and radius error of the fleet; at each phase's end:\n"
                 + "\n".join(rows), fontsize=10)  # fmt: skip
    return _save(fig, path)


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
