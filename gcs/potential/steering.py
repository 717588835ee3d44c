"""The steering potential F^S of Eq. 6, its derivatives, and its stationary points.

``F^S(rho) = C_h sqrt((rho - rho_d)^2 + 1) + mu C_e exp(-(rho - rho_d)^2 / L_e)`` (Eq. 6), its
slope and curvature, the bifurcation value mu* and the fold value of mu, and the stationary
points of the 1-D function F^S(rho) (see "Stationary points and bifurcation" in the
``gcs.potential`` package docstring).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


def steering_potential(rho, rho_d, mu, C_h, C_e, L_e):
    """Eq. 6 steering potential F^S(rho), elementwise (numpy broadcasting).

    ``F^S = C_h sqrt((rho - rho_d)^2 + 1) + mu C_e exp(-(rho - rho_d)^2 / L_e)``.
    """
    e = np.asarray(rho, dtype=np.float64) - rho_d
    ee = e * e
    return C_h * np.sqrt(ee + 1.0) + mu * C_e * np.exp(-ee / L_e)


def steering_slope(rho, rho_d, mu, C_h, C_e, L_e):
    """dF^S/drho of Eq. 6, elementwise.

    ``dF/drho = e (C_h / sqrt(e^2 + 1) - (2 mu C_e / L_e) exp(-e^2 / L_e))``, ``e = rho - rho_d``.
    """
    e = np.asarray(rho, dtype=np.float64) - rho_d
    ee = e * e
    return e * (C_h / np.sqrt(ee + 1.0) - (2.0 * mu * C_e / L_e) * np.exp(-ee / L_e))


def steering_curvature(rho, rho_d, mu, C_h, C_e, L_e):
    """d^2F^S/drho^2 of Eq. 6, elementwise; equals ``C_h - 2 mu C_e / L_e`` at rho_d (ERRATA)."""
    e = np.asarray(rho, dtype=np.float64) - rho_d
    ee = e * e
    return C_h * (ee + 1.0) ** -1.5 + mu * C_e * np.exp(-ee / L_e) * (4.0 * ee / L_e**2 - 2.0 / L_e)


# --------------------------------------------------------------------------------------------
# Stationary points and bifurcation of F^S(rho)
# --------------------------------------------------------------------------------------------


class StationaryPoint(NamedTuple):
    """A stationary point of F^S(rho): its rho [m] and kind ('min', 'max' or 'inflection')."""

    rho: float
    kind: str


def bifurcation_mu(C_h: float, C_e: float, L_e: float) -> float:
    """mu* = C_h L_e / (2 C_e): where d^2F^S/drho^2 at rho_d, C_h - 2 mu C_e / L_e, is zero.

    For mu > mu* the minimum at rho_d becomes a maximum between two minima at rho_d +- delta.
    Fig. 2 (C_h = C_e = L_e = 3): 1.5. Fig. 3 (C_h = 0.2, C_e = 1.5, L_e = 5): 1/3.
    """
    if C_e == 0:
        raise ValueError("C_e must be non-zero for a bifurcation (mu* = C_h L_e / (2 C_e))")
    return C_h * L_e / (2.0 * C_e)


def fold_mu(C_h: float, C_e: float, L_e: float) -> float | None:
    """mu at which an outer min/max pair of F^S appears (saddle-node), or None if none exists.

    Writing F^S' = e h(e^2), the outer stationary points solve
    ``phi(s) = s / L_e - ln(1 + s) / 2 - ln(k / C_h) = 0`` with ``s = e^2``, ``k = 2 mu C_e / L_e``.
    phi is convex with its minimum at ``s* = L_e / 2 - 1``. For L_e <= 2 the minimum is at s <= 0
    and the pitchfork at mu* is supercritical (delta grows from 0). For L_e > 2 a pair of outer
    points appears at ``e^2 = s*`` when ``mu = mu* sqrt(2 / L_e) exp(1/2 - 1/L_e) < mu*``, so the
    pitchfork at mu* is subcritical: between the two there are three minima (rho_d and
    rho_d +- delta_outer) and two maxima. Both paper figures have L_e > 2 (Fig. 2: 1.447,
    Fig. 3: 0.2846).
    """
    if L_e <= 2.0 or C_e == 0 or C_h == 0:
        return None
    return bifurcation_mu(C_h, C_e, L_e) * math.sqrt(2.0 / L_e) * math.exp(0.5 - 1.0 / L_e)


def _outer_roots_s(mu: float, C_h: float, C_e: float, L_e: float) -> list[tuple[float, str]]:
    """Roots s = (rho - rho_d)^2 > 0 of h(s) = C_h/sqrt(1+s) - k exp(-s/L_e), with the kind
    of the stationary points at rho_d +- sqrt(s)."""
    from scipy.optimize import brentq  # here: scipy.optimize costs 0.35 s to import

    k = 2.0 * mu * C_e / L_e
    if k <= 0.0 or C_h <= 0.0:
        # h > 0 for every s (C_h > 0, k <= 0): only rho_d. With C_h = 0 and k > 0, h < 0: none.
        return []
    c = math.log(k / C_h)

    def phi(s: float) -> float:
        return s / L_e - 0.5 * math.log1p(s) - c

    def upper(s_lo: float) -> float:
        s_hi = max(1.0, 2.0 * s_lo, 2.0 * L_e * abs(c) + 1.0)
        while phi(s_hi) <= 0.0:
            s_hi *= 2.0
        return s_hi

    # phi and h have the same sign; F' = e h, so a root where phi goes + -> - is a maximum at
    # rho_d +- sqrt(s), one where it goes - -> + a minimum. phi is convex with its minimum at
    # s_star, so it has at most two roots on s > 0.
    roots: list[tuple[float, str]] = []
    phi0 = phi(0.0)
    s_star = L_e / 2.0 - 1.0
    if phi0 < 0.0:
        s = brentq(phi, 0.0, upper(0.0), xtol=1e-15, rtol=4 * np.finfo(float).eps)
        roots.append((s, "min"))
    elif s_star > 0.0:
        phi_star = phi(s_star)
        if phi_star < 0.0:
            if phi0 > 0.0:
                s1 = brentq(phi, 0.0, s_star, xtol=1e-15, rtol=4 * np.finfo(float).eps)
                roots.append((s1, "max"))
            s2 = brentq(phi, s_star, upper(s_star), xtol=1e-15, rtol=4 * np.finfo(float).eps)
            roots.append((s2, "min"))
        elif phi_star == 0.0:
            roots.append((s_star, "inflection"))
    return roots


def stationary_points(rho_d, mu, C_h, C_e, L_e, *, rho_min: float | None = None) -> list[StationaryPoint]:
    """Sorted stationary points of the 1-D function F^S(rho) (Eq. 6) with their kind.

    rho ranges over the whole real line, where F^S is smooth and symmetric about rho_d:
    ``F^S' = e h(e^2)``, so rho_d is always stationary and the others come in pairs
    rho_d +- delta, found by bracketed root finding (see ``fold_mu``). Kinds: 'min', 'max', or
    'inflection' (a degenerate fold point). At rho_d the kind is the sign of
    ``C_h - 2 mu C_e / L_e``; when that is exactly 0 (mu = mu*) the quartic term decides
    (min for L_e < 2, max for L_e > 2, min for L_e = 2 by the sextic term).

    - mu < mu* (and mu below ``fold_mu`` when L_e > 2): one minimum, at rho_d.
    - mu > mu*: two minima at rho_d +- delta and a maximum at rho_d.

    Rings (T = [1 0], rho = l >= 0): pass ``rho_min=0.0``. Points below it are dropped (not
    reachable), and if F^S'(rho_min) != 0 the boundary rho_min is added as a 'max' (slope < 0)
    or 'min' (slope > 0). For the field this is the formation axis l = 0, a cone point of
    F^S(l(x', y')) that the velocity field treats as an equilibrium (grad l := 0 there); for
    rho_d > 0 and mu < mu* it is an unstable one (a 'max').
    """
    rho_d, mu, C_h, C_e, L_e = (float(v) for v in (rho_d, mu, C_h, C_e, L_e))
    if L_e <= 0:
        raise ValueError(f"L_e must be > 0 (length scale of Eq. 6); got {L_e!r}")
    curv = C_h - 2.0 * mu * C_e / L_e
    if curv > 0:
        centre = "min"
    elif curv < 0:
        centre = "max"
    else:
        quartic = -C_h / 8.0 + mu * C_e / (2.0 * L_e**2)
        if quartic == 0.0:
            sextic = C_h / 16.0 - mu * C_e / (6.0 * L_e**3)
            centre = "min" if sextic > 0 else "max" if sextic < 0 else "inflection"
        else:
            centre = "min" if quartic > 0 else "max"
    pts = [StationaryPoint(rho_d, centre)]
    for s, kind in _outer_roots_s(mu, C_h, C_e, L_e):
        delta = math.sqrt(s)
        pts.append(StationaryPoint(rho_d - delta, kind))
        pts.append(StationaryPoint(rho_d + delta, kind))
    pts.sort(key=lambda p: p.rho)
    if rho_min is not None:
        pts = [p for p in pts if p.rho >= rho_min]
        if not pts or pts[0].rho > rho_min:
            slope = float(steering_slope(rho_min, rho_d, mu, C_h, C_e, L_e))
            if slope != 0.0:
                pts.insert(0, StationaryPoint(float(rho_min), "max" if slope < 0 else "min"))
    return pts
