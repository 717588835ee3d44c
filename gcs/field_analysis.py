"""Stationary points of one pattern's formation field in 3-D, and its bifurcation value mu*.

Owns the analysis of the attractive field a single vehicle sees (Eqs. 6-7 in 3-D, with the
optional plane hold of ``gcs.potential``): where ``-grad F`` vanishes, what kind of point each
stationary set is, and at which mu their number changes. It is pure mathematics on a
``gcs.potential.Pattern`` (no airframe, no link, no clock); ``gcs check`` prints it per phase
(``hil/preflight_check.py``). The repulsion (Eq. 8) is not in it: with n vehicles it moves them
off these sets by their mutual spacing, which ``gcs.preflight.equilibrium`` finds by relaxation.

Derivation
----------
Relative to the moving formation centre one vehicle's velocity is ``v - u_c = -grad F`` with
``F = F^S(rho) + F^P(z')`` (Eq. 1 without Eq. 8; ``F^P = C_p sqrt(z'^2 + 1)`` when
``plane_hold``). With ``r' = R r`` (Eq. 7, R the orthonormal DCM) ``grad_r F = R^T grad_r' F``,
so the stationary points are those of the rotated frame mapped back by ``r = R^T r'``.

1. Out of the plane: ``dF/dz' = C_p z' / sqrt(z'^2 + 1)`` vanishes only at ``z' = 0``. Without
   the plane hold F does not depend on z' and every set below is extruded along z' (a ring
   becomes a cylinder, a line a plane).
2. In the plane, ``rho = T0 l + T1 x'`` with ``l = sqrt(x'^2 + y'^2)``. For ``l > 0``::

       grad' F = F^S'(rho) (T0 x'/l + T1, T0 y'/l)

   which is zero iff (a) ``F^S'(rho) = 0``: rho is a stationary value ``rho_k`` of the 1-D
   steering potential of Eq. 6 (``gcs.potential.stationary_points``: rho_d, and pairs
   rho_d +- delta), or (b) ``grad rho = 0``: ``y' = 0`` and ``T0 sign(x') = -T1``, possible only
   when ``|T1| = |T0|``, on a half-line where ``rho = 0`` (open: its end on the axis is not an
   equilibrium of the flow unless ``F^S'(0) = 0``, step 3).
3. On the axis ``l = 0`` grad l is undefined (a cone point of F). The velocity field takes its
   in-plane part as 0 there (``gcs.potential``, "Singular points"), leaving ``F^S'(0) (T1, 0)``,
   so the axis is an equilibrium of the flow when ``T1 = 0`` (a pure ring) or ``F^S'(0) = 0``.
4. Case (a) is the level set ``{T0 l + T1 x' = rho_k, z' = 0}``; in polar coordinates
   ``(l, phi)`` of the rotated plane ``l = rho_k / (T0 + T1 cos phi)``, a conic with its focus on
   the axis and eccentricity ``|T1 / T0|``:

   - ``T = [1 0]``: the ring ``l = rho_k`` (the cluster point on the axis when ``rho_k = 0``);
   - ``T = [0 1]``: the line ``x' = rho_k / T1``;
   - mixed T: an ellipse (``|T1| < |T0|``), a parabola (``|T1| = |T0|``) or one branch of a
     hyperbola (``|T1| > |T0|``); for ``rho_k = 0`` these shrink to the axis point, a half-line
     or two rays from the axis.

   It exists only if rho_k is a value rho takes: ``rho >= 0`` everywhere when ``T0 >= |T1|``,
   ``rho <= 0`` when ``T0 <= -|T1|``, any value otherwise (``rho_range``).
5. Kind. Across a level set rho changes monotonically (``grad rho != 0`` off the axis), so F
   has there the 1-D kind of F^S at rho_k (min, max or inflection); along it F is constant (a
   vehicle may sit anywhere on a ring: the repulsion spaces them). The transverse stiffness is
   ``F^S''(rho_k) |grad rho|^2`` with ``|grad rho|^2 = T0^2 + T1^2 + 2 T0 T1 cos phi``, at most
   ``F^S''(rho_k) (|T0| + |T1|)^2`` (``stiffness_per_s``; exactly F^S'' for T = [1 0] or [0 1]).
   The axis of a pure ring is a maximum when ``T0 F^S'(0) < 0`` (F falls away from it), a
   minimum when it is > 0; the half-line of (b) likewise by the sign of ``T0 F^S'(0)``, since
   across it ``rho ~ T0 y'^2 / (2 |x'|)``.

Bifurcation value. Differentiating Eq. 6 twice with ``e = rho - rho_d``: the hyperbolic term
``C_h sqrt(e^2 + 1)`` has curvature ``C_h (e^2 + 1)^(-3/2)``, ``C_h`` at e = 0; the exponential
term ``mu C_e exp(-e^2 / L_e)`` has ``mu C_e exp(-e^2/L_e) (4 e^2 / L_e^2 - 2 / L_e)``,
``-2 mu C_e / L_e`` at e = 0. So ``F^S''(rho_d) = C_h - 2 mu C_e / L_e``, which vanishes at::

    mu* = C_h L_e / (2 C_e)                 (gcs.potential.bifurcation_mu)

For ``C_e > 0`` and ``mu < mu*`` the set at rho_d is a minimum: the single ring (line, cluster)
the schedule asks for. For ``mu > mu*`` it is a maximum, and ``F^S' = e h(e^2)`` with
``h(s) = C_h / sqrt(1 + s) - (2 mu C_e / L_e) exp(-s / L_e)`` has a root ``s = delta^2 > 0``
(``h(0) < 0`` and ``h -> C_h / sqrt(s) > 0``), so two minimum sets appear at rho_d +- delta: the
ring splits into two concentric rings (a cluster into a ring of radius delta, the inner one
dropped when ``rho_d - delta`` is not a value rho takes), a line into two parallel lines.
Since steps 1-4 reduce every stationary point of the 3-D field to a stationary value of the
1-D F^S, mu* depends neither on T nor on the Euler angles, rho_d, C_p or u_c. With ``C_e < 0``
the inequalities flip (the split is below mu*); with ``C_e = 0`` there is none. For
``L_e > 2`` the pitchfork is subcritical (``gcs.potential.fold_mu``): an outer min/max pair of
sets appears already at ``mu_fold`` (``|mu_fold| < |mu*|``), so the number of stationary sets
changes there as well as at mu*. ``tests/gcs/test_field_analysis.py`` counts the stationary
points of ``gcs.potential.total_potential`` on rays through the 3-D field on either side of both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcs.potential import Pattern, fold_mu, stationary_points, steering_curvature, steering_slope

__all__ = ["StationarySet", "FieldAnalysis", "analyse_pattern", "rho_range"]

# Shapes of a stationary set (in the rotated plane z' = 0; extruded along z' without plane hold).
SHAPES = ("ring", "point", "line", "ellipse", "parabola", "hyperbola", "rays", "half-line", "axis")


def rho_range(T: tuple[float, float]) -> tuple[float, float]:
    """The values ``rho = T0 l + T1 x'`` takes over the plane (Eq. 7): (lo, hi).

    ``T0 l >= |T0| |x'|``, so ``rho >= (T0 - |T1|) |x'| >= 0`` when ``T0 >= |T1|``; mirrored for
    ``T0 <= -|T1|``; otherwise rho is unbounded both ways (along the x' axis).
    """
    T0, T1 = float(T[0]), float(T[1])
    if T0 > 0 and T0 >= abs(T1):
        return 0.0, math.inf
    if T0 < 0 and -T0 >= abs(T1):
        return -math.inf, 0.0
    return -math.inf, math.inf


@dataclass(frozen=True)
class StationarySet:
    """One stationary set of a pattern's field for a single vehicle (module docstring).

    ``rho`` is the value of Eq. 7's rho on it [m]; ``kind`` 'min', 'max' or 'inflection' across
    it; ``shape`` one of :data:`SHAPES`; ``curvature`` is ``F^S''(rho)`` [1/s] and
    ``stiffness_per_s`` the largest transverse stiffness of ``-grad F`` across the set
    (``curvature (|T0| + |T1|)^2``; for the axis and the half-line, whose stiffness is not a
    curvature of F^S, it is None). ``extruded``: no plane hold, so the set extends along z'.
    """

    rho: float
    kind: str
    shape: str
    curvature: float
    stiffness_per_s: float | None
    extruded: bool
    pattern: Pattern = field(repr=False, compare=False)

    def describe(self) -> str:
        """One short phrase: ``"ring rho=5 m (min)"``."""
        T0, T1 = self.pattern.T
        if self.shape == "ring":
            where = f"ring r={abs(self.rho / T0):.3g} m"
        elif self.shape == "line":
            where = f"line x'={self.rho / T1:.3g} m"
        elif self.shape in ("ellipse", "parabola", "hyperbola"):
            where = f"{self.shape} rho={self.rho:.3g} m"
        else:
            where = {
                "point": "point on the axis (cluster)",
                "rays": "two rays from the axis (rho=0)",
                "half-line": "half-line y'=0 (rho=0)",
                "axis": "axis point",
            }[self.shape]
        extruded = ", extruded along z'" if self.extruded else ""
        return f"{where} ({self.kind}{extruded})"

    def points(self, count: int = 24, extent_m: float | None = None) -> np.ndarray:
        """Up to ``count`` points of the set, NED metres relative to the centre, shape (m, 3).

        Unbounded sets (lines, rays, parabolas, hyperbolas) are sampled within ``extent_m`` of
        the axis (default ``2 max(|rho|, 1)`` m). The points lie in ``z' = 0``.
        """
        T0, T1 = self.pattern.T
        rho = self.rho
        extent = float(extent_m) if extent_m is not None else 2.0 * max(abs(rho), 1.0)
        if self.shape in ("point", "axis"):
            rot = np.zeros((1, 3))
        elif self.shape == "line":
            y = np.linspace(-extent, extent, count)
            rot = np.column_stack([np.full(count, rho / T1), y, np.zeros(count)])
        elif self.shape == "half-line":
            # open at the axis: there the flow keeps F^S'(0) (T1, 0) != 0 (step 3)
            x = np.linspace(extent / count, extent, count) * (-math.copysign(1.0, T1 / T0))
            rot = np.column_stack([x, np.zeros(count), np.zeros(count)])
        elif self.shape == "rays":
            phi = math.acos(-T0 / T1)
            l = np.linspace(0.0, extent, (count + 1) // 2)
            rot = np.vstack(
                [
                    np.column_stack([l * math.cos(s * phi), l * math.sin(s * phi), np.zeros(l.size)])
                    for s in (1.0, -1.0)
                ]
            )
        else:  # ring, ellipse, parabola, hyperbola: l = rho / (T0 + T1 cos phi), l >= 0
            phi = np.linspace(-math.pi, math.pi, 8 * count, endpoint=False)
            den = T0 + T1 * np.cos(phi)
            with np.errstate(divide="ignore", invalid="ignore"):
                l = rho / den
            ok = np.isfinite(l) & (l >= 0) & ((l <= extent) | (self.shape in ("ring", "ellipse")))
            phi, l = phi[ok], l[ok]
            keep = np.linspace(0, phi.size - 1, min(count, phi.size)).round().astype(int)
            phi, l = phi[keep], l[keep]
            rot = np.column_stack([l * np.cos(phi), l * np.sin(phi), np.zeros(phi.size)])
        return rot @ self.pattern.dcm  # r = R^T r', row-wise r' @ R


@dataclass(frozen=True)
class FieldAnalysis:
    """The stationary sets of one pattern and where their number changes (module docstring)."""

    pattern: Pattern = field(repr=False)
    sets: tuple[StationarySet, ...]
    flat: bool  # F^S is constant (C_h = 0 and mu C_e = 0): every point of the plane is stationary
    mu: float
    mu_star: float | None  # None when C_e = 0 (no bifurcation)
    mu_fold: float | None  # the subcritical fold (L_e > 2), None otherwise
    curvature_at_rho_d: float  # F^S''(rho_d) = C_h - 2 mu C_e / L_e
    regime: str  # "single", "subcritical" (three minima), "split", "at mu*", "flat"

    @property
    def minima(self) -> tuple[StationarySet, ...]:
        return tuple(s for s in self.sets if s.kind == "min")

    @property
    def stiffness_per_s(self) -> float | None:
        """The stiffest minimum set's transverse stiffness (the guidance loop's gain), or None."""
        values = [s.stiffness_per_s for s in self.minima if s.stiffness_per_s is not None]
        return max(values) if values else None

    @property
    def mu_margin(self) -> float | None:
        """How far mu may move towards mu* before the pattern at rho_d splits (signed, >0: not yet)."""
        if self.mu_star is None:
            return None
        return (self.mu_star - self.mu) * math.copysign(1.0, self.pattern.C_e)

    def describe_regime(self) -> str:
        p = self.pattern
        if self.regime == "flat":
            return "flat field: every point of the plane is stationary"
        if self.regime == "single":
            return f"one pattern at rho_d = {p.rho_d:g} m"
        if self.regime == "subcritical":
            return "three minima: rho_d and an outer pair (between mu_fold and mu*)"
        if self.regime == "split":
            return f"split: rho_d = {p.rho_d:g} m is a maximum between minima at rho_d +- delta"
        return "at mu*: rho_d is degenerate"


def _level_shape(rho: float, T0: float, T1: float) -> str:
    if T0 == 0.0:
        return "line"
    if rho == 0.0:
        if T1 == 0.0 or abs(T1) < abs(T0):
            return "point"
        return "half-line" if abs(T1) == abs(T0) else "rays"
    if T1 == 0.0:
        return "ring"
    if abs(T1) < abs(T0):
        return "ellipse"
    return "parabola" if abs(T1) == abs(T0) else "hyperbola"


def analyse_pattern(pattern: Pattern) -> FieldAnalysis:
    """The stationary sets of ``pattern``'s field for one vehicle, with mu*, the fold and the regime."""
    p = pattern
    T0, T1 = p.T
    args = (p.rho_d, p.mu, p.C_h, p.C_e, p.L_e)
    extruded = not p.plane_hold
    lo, hi = rho_range(p.T)
    grad_scale = (abs(T0) + abs(T1)) ** 2
    k = 2.0 * p.mu * p.C_e / p.L_e
    flat = p.C_h == 0.0 and k == 0.0
    sets: list[StationarySet] = []
    if not flat:
        for pt in stationary_points(*args):
            if not lo <= pt.rho <= hi:
                continue
            curv = float(steering_curvature(pt.rho, *args))
            sets.append(
                StationarySet(
                    pt.rho, pt.kind, _level_shape(pt.rho, T0, T1), curv, curv * grad_scale, extruded, p
                )
            )
        slope0 = float(steering_slope(0.0, *args))
        has_zero = any(s.rho == 0.0 for s in sets)
        if T0 != 0.0 and slope0 != 0.0 and not has_zero:
            kind = "max" if T0 * slope0 < 0 else "min"
            if T1 == 0.0:  # step 3: the axis of a pure ring
                sets.append(StationarySet(0.0, kind, "axis", float("nan"), None, extruded, p))
            elif abs(T1) == abs(T0):  # step 2 (b): grad rho = 0 on a half-line
                sets.append(StationarySet(0.0, kind, "half-line", float("nan"), None, extruded, p))
        sets.sort(key=lambda s: s.rho)
    mu_star = p.bifurcation_mu if p.C_e != 0.0 else None
    if mu_star is not None and not math.isfinite(mu_star):
        mu_star = None
    mu_fold = fold_mu(p.C_h, p.C_e, p.L_e) if p.C_e != 0.0 else None
    curv_d = p.C_h - k
    if flat:
        regime = "flat"
    elif curv_d < 0:
        regime = "split"
    elif curv_d == 0:
        regime = "at mu*"
    elif sum(1 for s in stationary_points(*args) if s.kind == "min") > 1:
        regime = "subcritical"
    else:
        regime = "single"
    return FieldAnalysis(p, tuple(sets), flat, p.mu, mu_star, mu_fold, curv_d, regime)
