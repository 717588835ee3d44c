"""Figures of the steering potential F^S (paper Eq. 6): Figs. 2-3 and the bifurcation diagram.

Figs. 2-3 (:func:`plot_steering_pair`, :func:`plot_fig2`, :func:`plot_fig3`): F^S over the
formation plane for a mu below and above the bifurcation value mu* = C_h L_e / (2 C_e), as
3-D surfaces and 1-D slices along rho with the stationary points marked. The bifurcation
diagram (:func:`plot_bifurcation`): the stationary rho against mu, with mu* and, for
L_e > 2, the fold where an outer min/max pair appears (``gcs.potential.fold_mu``).
"""

from __future__ import annotations

from collections.abc import Sequence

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
from hil.plots.canvas import save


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
    return save(fig, path)


def plot_fig2(path, mu_neg: float = -1.0, mu_pos: float = 3.0) -> Figure:
    """Paper Fig. 2: T = [0 1] (a line, rho = x'), rho_d = 0, C_e = 3, L_e = 3, C_h = 3."""
    return plot_steering_pair(path, T=(0.0, 1.0), rho_d=0.0, C_h=3.0, C_e=3.0, L_e=3.0, mus=(mu_neg, mu_pos),
                              extent_m=6.0, rho_range=(-6.0, 6.0), fig_label="Fig. 2")  # fmt: skip


def plot_fig3(path, mu_neg: float = -1.0, mu_pos: float = 1.5) -> Figure:
    """Paper Fig. 3: T = [1 0] (a ring, rho = l), rho_d = 10, C_e = 1.5, L_e = 5, C_h = 0.2."""
    return plot_steering_pair(path, T=(1.0, 0.0), rho_d=10.0, C_h=0.2, C_e=1.5, L_e=5.0, mus=(mu_neg, mu_pos),
                              extent_m=20.0, rho_range=(0.0, 20.0), fig_label="Fig. 3")  # fmt: skip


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
    return save(fig, path)
