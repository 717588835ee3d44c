"""The paper's bifurcating potential field (Eqs. 1-8), in three dimensions.

This module owns the formation law and nothing else: the steering potential F^S (Eq. 6), the
pattern coordinate rho (Eq. 7), the repulsive potential F^R (Eq. 8), their analytic gradients,
the desired velocity field (Eqs. 1-3 extended to 3-D), the stationary points of F^S and its
bifurcation value of mu, and the moving formation centre. It knows no airframe, no radio and no
clock (time is passed in). The conversion of the velocity to commands (Eqs. 4-5) belongs to the
guidance module.

Frames and definitions
----------------------
Positions ``r_i`` are local NED metres **relative to the formation centre** (see "Moving
formation" below). With ``R = dcm(euler_deg)`` (Eq. 7, standard 3-2-1, ERRATA fix of element
(2,2)), ``[x', y', z'] = R r_i`` are the vehicle's coordinates in the rotated formation frame,
``l_i = sqrt(x'^2 + y'^2)`` and ``rho_i = T . [l_i, x'_i]`` (Eq. 7). ``T = [1 0]`` makes a ring
of radius ``rho_d`` (a cluster when ``rho_d = 0``), ``T = [0 1]`` a line ``x' = rho_d``.

- Eq. 6: ``F^S(rho) = C_h sqrt((rho - rho_d)^2 + 1) + mu C_e exp(-(rho - rho_d)^2 / L_e)``.
- Eq. 8: ``F^R_i = C_r sum_{j != i} exp(-|r_i - r_j| / L_r)``.
- Plane hold (an extension beyond the paper, ERRATA "3-D"; optional, named ``plane_hold``,
  default on): ``F^P_i = C_p sqrt(z'_i^2 + 1)``, the hyperbolic form of Eq. 6 with target 0 on
  z'. It holds vehicles in the rotated formation plane ``z' = 0``; without it nothing in F^S
  depends on z' and a tilted ring is only a cylinder. For a flat pattern (all Euler angles zero)
  it is altitude hold on the formation centre's altitude. ``C_p`` defaults to ``C_h``.
- Eqs. 1-3 in 3-D: ``v_i = -grad_i (F^S + F^R_i + F^P_i) + u_c (cos chi, sin chi, 0)`` with
  ``chi = course_deg`` (0 = north, 90 = east). The paper gives only v_x and v_y; the vertical
  component ``v_z = -dF/dz`` (NED, z down) is the natural 3-D extension (ERRATA "3-D"). As
  Eq. 1 says, only ``grad_i F^R_i`` enters (not the gradient of the fleet's total repulsive
  energy, which would be twice it); ``-grad`` pushes vehicles apart.

Singular points (documented convention)
---------------------------------------
- ``l_i = 0`` (a vehicle exactly on the formation axis): ``grad l`` is undefined; its in-plane
  part is taken as 0, the value a central finite difference gives there by symmetry (the T[1]
  x' part and the z' part are smooth and kept). For a pure ring (T = [1 0]) the axis is then
  an equilibrium of the in-plane flow: unstable when F^S decreases away from it (rho_d > 0 and
  mu < mu*: a cone-point maximum), the minimum for a cluster (rho_d = 0).
- ``|r_ij| = 0`` (two vehicles at the same point): the pair's gradient is undefined and is taken
  as 0, for the same reason. The pair still counts ``C_r`` in the potential (``exp(0) = 1``).

Stationary points and bifurcation (ERRATA "Bifurcation")
--------------------------------------------------------
``d2F^S/drho2`` at rho_d is ``C_h - 2 mu C_e / L_e``, so rho_d stops being a minimum at
``mu* = C_h L_e / (2 C_e)`` (``bifurcation_mu``); above it there are two minima at
rho_d +- delta and rho_d is a maximum. Finding of this implementation: when ``L_e > 2`` (both
paper figures) the pitchfork is *subcritical*. An outer min/max pair already appears at
``fold_mu = mu* sqrt(2/L_e) exp(1/2 - 1/L_e)`` (Fig. 2: 1.447, Fig. 3: 0.2846), so for
fold_mu < mu < mu* F^S has three minima, and at mu* the vehicles jump to rho_d +- delta with
delta well away from 0. "Exactly one minimum at rho_d" holds for mu < fold_mu. For L_e <= 2
the pitchfork is supercritical (delta grows from 0). ``stationary_points`` reports all of them.

Moving formation (ERRATA "Moving formation")
--------------------------------------------
u_c is a constant speed along the course, so the field is evaluated relative to a **virtual
leader**: a formation centre that moves at ``u_c`` along ``course_deg`` (``formation_centre``,
``advance_centre``). The field's ``-grad`` part is the velocity relative to that centre, and
``velocity_field`` returns it plus the centre's velocity, i.e. the desired velocity over ground.
Evaluating the field about a fixed point instead would pull a fixed-wing aircraft that must fly
at about 12.5 m/s back to that point.

Scale (repulsion)
-----------------
``velocity_field`` has three paths, chosen by n (thresholds measured with
tools/bench_potential.py):

- n <= 10: a plain-float loop with the exact all-pairs sum (numpy's per-call overhead would
  dominate; this is the per-guidance-update path of the paper's 3-vehicle scenario);
- n <= ``Pattern.all_pairs_max_n`` (default 40): the exact all-pairs sum, vectorised with
  broadcasting, free of KD-tree overhead;
- above: only pairs with ``|r_ij| <= r_c`` are summed, found with
  ``scipy.spatial.cKDTree.query_pairs`` and accumulated with ``numpy.bincount``.

Error bound of the cutoff against the full sum: each omitted pair has ``|r_ij| > r_c`` and so
contributes at most ``(C_r / L_r) exp(-r_c / L_r)`` to ``|grad_i F^R_i|`` and at most
``C_r exp(-r_c / L_r)`` to ``F^R_i``. Hence, with ``m_i`` the number of vehicles beyond ``r_c``
from vehicle i (``m_i <= n - 1``)::

    |grad error_i| <= m_i (C_r / L_r) exp(-r_c / L_r)
    |F^R error_i|  <= m_i  C_r        exp(-r_c / L_r)

``cutoff_error_bound`` returns these for given positions. Default cutoff rule
(``repulsion_cutoff_m=None``): ``r_c = L_r ln(C_r / (L_r tol))`` with ``tol =
Pattern.cutoff_tol_mps`` (default 1e-6 m/s per omitted pair), clamped below at ``L_r``. For the
paper's ``C_r = L_r = 2`` this is ``r_c = 2 ln(1e6) = 27.6 m``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any, NamedTuple

import numpy as np
from scipy.optimize import brentq
from scipy.spatial import cKDTree

from gcs.dcm import dcm
from link.validate import Check, ParamError

__all__ = [
    "PatternError",
    "Pattern",
    "StationaryPoint",
    "CutoffBound",
    "dcm",
    "steering_potential",
    "steering_slope",
    "steering_curvature",
    "pattern_rho",
    "repulsive_potential",
    "repulsive_gradient",
    "total_potential",
    "total_gradient",
    "velocity_field",
    "cutoff_error_bound",
    "default_cutoff_m",
    "stationary_points",
    "bifurcation_mu",
    "fold_mu",
    "formation_centre",
    "advance_centre",
]

# Row block for the exact all-pairs sum when n is large, to bound temporary memory
# (block * n * 3 float64 = 24 MB at n = 1000).
_EXACT_BLOCK_ROWS = 1000

# Largest n for the plain-float kernel of velocity_field (measured with
# tools/bench_potential.py: it beats the numpy path up to about this n on the dev machine).
_SCALAR_MAX_N = 10


class PatternError(ParamError):
    """A formation pattern parameter is invalid; the message names it and says why.

    ``field`` (also ``param``) is the name of the offending keyword (``"L_e"``), or None when no
    single one is.
    """

    @property
    def param(self) -> str | None:
        return self.field


# --------------------------------------------------------------------------------------------
# Pattern parameters
# --------------------------------------------------------------------------------------------


class _Derived(NamedTuple):
    """Quantities precomputed once per Pattern for the hot path."""

    R: np.ndarray  # (3, 3) DCM, r' = R r
    T0: float
    T1: float
    k: float  # 2 mu C_e / L_e
    C_p: float  # effective plane-hold amplitude (0 when plane_hold is off)
    drift: np.ndarray  # (3,) u_c (cos chi, sin chi, 0)
    cutoff_m: float  # effective repulsion cutoff for n > all_pairs_max_n
    flat: bool  # all Euler angles zero: R is the identity
    R9: tuple[float, ...]  # R row-major as Python floats, for the scalar small-n kernel


@dataclass(frozen=True)
class Pattern:
    """Parameters of one formation pattern (one phase of the schedule).

    Keyword names follow the fleet file's ``[formation]`` table. Use ``Pattern.replace(...)``
    (or ``dataclasses.replace``) to make the next phase's pattern; validation runs again.

    Attributes
    ----------
    C_h : float
        Amplitude of the hyperbolic term of F^S, Eq. 6 [m^2/s, so that grad F is m/s]; < 0 is
        rejected (it would repel from the pattern). Paper scenario: 2 (confirmed, paper Sec. III).
    C_e : float
        Amplitude of the exponential term of F^S, Eq. 6. Not given for the paper scenario; with
        mu = 0 it does not matter (ERRATA).
    L_e : float
        Length scale of the exponential term of Eq. 6 [m^2: it divides (rho - rho_d)^2]; > 0.
    C_r : float
        Amplitude of the repulsive potential, Eq. 8; < 0 is rejected (it would attract).
        Paper scenario: 2 (confirmed).
    L_r : float
        Length scale of the repulsive potential, Eq. 8 [m]; > 0. Paper scenario: 2 (confirmed).
    mu : float
        Bifurcation parameter of Eq. 6. Paper scenario: 0 (confirmed).
    rho_d : float
        Desired pattern coordinate [m]: ring radius for T = [1 0], line offset for T = [0 1].
    T : (float, float)
        Pattern selector of Eq. 7, rho = T . [l, x']; not all zero.
    euler_deg : (float, float, float)
        (Phi, Theta, Psi) of the formation plane, Eq. 7 [deg].
    speed_mps : float
        u_c of Eq. 2, the formation centre's constant speed [m/s]; >= 0. The paper does not give
        it; 12.5 m/s (trim speed) is the assumed value for the paper scenario (ERRATA).
    course_deg : float, default 0
        Direction the formation centre moves [deg from north, clockwise]. Assumed 0: the paper
        adds u_c to v_x only (Eq. 2).
    plane_hold : bool, default True
        Add the plane-hold term F^P = C_p sqrt(z'^2 + 1) (extension beyond the paper, ERRATA
        "3-D"; default on).
    C_p : float or None, default None
        Plane-hold amplitude [m^2/s]; None means C_h (assumed: same stiffness as the pattern).
    repulsion_cutoff_m : float or None, default None
        Repulsion cutoff r_c for n > all_pairs_max_n; None means the automatic rule
        r_c = L_r ln(C_r / (L_r cutoff_tol_mps)), clamped below at L_r.
    cutoff_tol_mps : float, default 1e-6
        Per-omitted-pair velocity tolerance of the automatic cutoff rule [m/s] (assumed: far
        below GPS-derived velocity noise).
    all_pairs_max_n : int, default 40
        Largest n that uses the exact all-pairs repulsion (measured with
        tools/bench_potential.py: on the dev machine the vectorised all-pairs sum is faster
        than the KD-tree cutoff at n = 32 and slower at n = 48).
    """

    C_h: float
    C_e: float
    L_e: float
    C_r: float
    L_r: float
    mu: float
    rho_d: float
    T: tuple[float, float]
    euler_deg: tuple[float, float, float]
    speed_mps: float
    course_deg: float = 0.0
    plane_hold: bool = True
    C_p: float | None = None
    repulsion_cutoff_m: float | None = None
    cutoff_tol_mps: float = 1e-6
    all_pairs_max_n: int = 40
    _derived: _Derived = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        check = Check(self, error=PatternError)

        def num(name: str, why: str, because: str = "", **bounds) -> float | None:
            value = check.number(name, why=why, because=because, **bounds)
            if value is not None:
                object.__setattr__(self, name, value)  # numpy scalars and ints become floats
            return value

        def vec(name: str, length: int, why: str) -> tuple[float, ...]:
            value = check.vector(name, length, why)
            object.__setattr__(self, name, value)
            return value

        C_h = num("C_h", "amplitude of the hyperbolic term, Eq. 6", "negative repels from the pattern", ge=0)
        C_e = num("C_e", "amplitude of the exponential term, Eq. 6")
        L_e = num("L_e", "length scale of the exponential term, Eq. 6", gt=0)
        C_r = num(
            "C_r",
            "amplitude of the repulsive potential, Eq. 8",
            "negative attracts vehicles into collision",
            ge=0,
        )
        L_r = num("L_r", "length scale of the repulsive potential, Eq. 8", gt=0)
        mu = num("mu", "bifurcation parameter, Eq. 6")
        num("rho_d", "desired pattern coordinate, Eq. 6")
        speed = num("speed_mps", "formation speed u_c, Eq. 2", "set course_deg for the direction", ge=0)
        course = num("course_deg", "course of the formation centre")
        tol = num("cutoff_tol_mps", "per-pair tolerance of the repulsion cutoff", gt=0)
        T0, T1 = vec("T", 2, "pattern selector of Eq. 7, rho = T . [l, x']")
        euler = vec("euler_deg", 3, "Phi, Theta, Psi of the formation plane, Eq. 7, in degrees")
        check.rule(
            (T0, T1) != (0.0, 0.0),
            "T must not be all zero (pattern selector of Eq. 7: rho = T . [l, x']); got [0, 0]",
            "T",
        )
        check.rule(
            isinstance(self.plane_hold, (bool, np.bool_)),
            f"plane_hold must be true or false (plane-hold term on z'); got {self.plane_hold!r}",
            "plane_hold",
        )
        object.__setattr__(self, "plane_hold", bool(self.plane_hold))
        C_p = num(
            "C_p",
            "amplitude of the plane-hold term",
            "negative pushes out of the plane",
            ge=0,
            optional=True,
        )
        C_p = C_h if C_p is None else C_p
        rc = num("repulsion_cutoff_m", "repulsion cutoff radius", gt=0, optional=True)
        rc = default_cutoff_m(C_r, L_r, tol) if rc is None else rc
        n_max = check.integer("all_pairs_max_n", ge=0, why="largest n using the exact repulsion sum")
        object.__setattr__(self, "all_pairs_max_n", n_max)

        chi = math.radians(course)
        drift = np.array([speed * math.cos(chi), speed * math.sin(chi), 0.0])
        drift.flags.writeable = False
        R = dcm(euler, degrees=True)
        R.flags.writeable = False
        object.__setattr__(
            self,
            "_derived",
            _Derived(
                R=R,
                T0=T0,
                T1=T1,
                k=2.0 * mu * C_e / L_e,
                C_p=C_p if self.plane_hold else 0.0,
                drift=drift,
                cutoff_m=rc,
                flat=all(a == 0.0 for a in euler),
                R9=tuple(float(v) for v in R.ravel()),
            ),
        )

    # -- construction helpers ----------------------------------------------------------------
    def replace(self, **changes: Any) -> Pattern:
        """Return a copy with ``changes`` applied (the next phase's pattern), validated again."""
        return replace(self, **changes)

    @classmethod
    def from_table(cls, table: Mapping[str, Any], *, where: str = "[formation]") -> Pattern:
        """Build from a fleet file table; an unknown or missing key raises ``PatternError``.

        ``where`` prefixes the message, e.g. ``"fleet.toml [formation]"``.
        """
        names = {f.name for f in fields(cls) if f.init}
        unknown = sorted(set(table) - names)
        if unknown:
            raise PatternError(
                f"{where}: unknown key(s) {unknown}; known keys are {sorted(names)}", unknown[0]
            )
        required = [f.name for f in fields(cls) if f.init and _is_required(f)]
        missing = [k for k in required if k not in table]
        if missing:
            raise PatternError(f"{where}: missing key(s) {missing}", missing[0])
        try:
            return cls(**dict(table))
        except PatternError as exc:
            raise PatternError(f"{where}: {exc}", exc.param) from None

    # -- convenience ---------------------------------------------------------------------------
    @property
    def dcm(self) -> np.ndarray:
        """The formation plane's DCM (Eq. 7), a copy."""
        return self._derived.R.copy()

    @property
    def centre_velocity_ned_mps(self) -> np.ndarray:
        """The virtual leader's velocity u_c (cos chi, sin chi, 0) over ground (read-only)."""
        return self._derived.drift

    @property
    def bifurcation_mu(self) -> float:
        """mu* = C_h L_e / (2 C_e) for this pattern's C_h, C_e, L_e (inf if C_e = 0)."""
        return bifurcation_mu(self.C_h, self.C_e, self.L_e) if self.C_e != 0 else math.inf

    def cutoff_for(self, n: int) -> float | None:
        """Repulsion cutoff used for ``n`` vehicles: None (exact sum) or r_c in metres."""
        return None if n <= self.all_pairs_max_n else self._derived.cutoff_m


def _is_required(f: Any) -> bool:
    return f.default is MISSING and f.default_factory is MISSING


def default_cutoff_m(C_r: float, L_r: float, tol_mps: float = 1e-6) -> float:
    """Automatic repulsion cutoff r_c = L_r ln(C_r / (L_r tol)), clamped below at L_r.

    At this radius one omitted pair contributes at most ``tol_mps`` to |grad F^R_i|.
    """
    if C_r <= 0:
        return L_r
    return max(L_r, L_r * math.log(C_r / (L_r * tol_mps)))


# --------------------------------------------------------------------------------------------
# Eq. 6 and its derivatives
# --------------------------------------------------------------------------------------------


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
# Eq. 7: pattern coordinate
# --------------------------------------------------------------------------------------------


def _as_positions(positions) -> np.ndarray:
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must have shape (n, 3) (NED metres); got shape {pos.shape}")
    return pos


def _rotated(pos: np.ndarray, d: _Derived) -> np.ndarray:
    return pos if d.flat else pos @ d.R.T


def pattern_rho(positions, pattern: Pattern) -> np.ndarray:
    """rho_i = T . [l_i, x'_i] of Eq. 7 for positions (n, 3) relative to the centre; shape (n,).

    For a ring (T = [1 0]) this is each vehicle's radius, so ``pattern_rho - rho_d`` is the
    radius error of Fig. 8.
    """
    pos = _as_positions(positions)
    d = pattern._derived
    rp = _rotated(pos, d)
    x = rp[:, 0]
    l = np.hypot(x, rp[:, 1])
    return d.T0 * l + d.T1 * x


# --------------------------------------------------------------------------------------------
# Eq. 8: repulsion, exact and with cutoff
# --------------------------------------------------------------------------------------------


def _repulsion_exact(pos: np.ndarray, C_r: float, L_r: float, want_pot: bool, want_grad: bool):
    """Exact all-pairs sum. Returns (F^R (n,) or None, grad_i F^R_i (n,3) or None)."""
    n = pos.shape[0]
    pot = np.empty(n) if want_pot else None
    grad = np.empty((n, 3)) if want_grad else None
    for start in range(0, n, _EXACT_BLOCK_ROWS):
        stop = min(n, start + _EXACT_BLOCK_ROWS)
        diff = pos[start:stop, None, :] - pos[None, :, :]  # r_i - r_j, (b, n, 3)
        r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        ex = np.exp(r * (-1.0 / L_r))  # self pair: r = 0 exactly, exp = 1
        if want_pot:
            pot[start:stop] = C_r * (ex.sum(axis=1) - 1.0)
        if want_grad:
            # grad_i exp(-r/L_r) = -(1/L_r) exp(-r/L_r) (r_i - r_j)/r; 0 at r = 0 (convention).
            w = np.divide(ex, r, out=np.zeros_like(r), where=r > 0.0)
            grad[start:stop] = np.einsum("ij,ijk->ik", w, diff) * (-C_r / L_r)
    return pot, grad


def _neighbour_pairs(pos: np.ndarray, cutoff_m: float):
    """Pairs (i, j), i < j, with |r_ij| <= cutoff: index arrays, separation components
    (3, m) of r_i - r_j, and distances (m,).

    Components are gathered from contiguous 1-D coordinate arrays with ``np.take`` (several
    times faster than 2-D fancy indexing ``pos[i]``).
    """
    tree = cKDTree(pos, balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(cutoff_m, output_type="ndarray")
    i = np.ascontiguousarray(pairs[:, 0])
    j = np.ascontiguousarray(pairs[:, 1])
    cols = np.ascontiguousarray(pos.T)
    diff = np.empty((3, i.shape[0]))
    for c in range(3):
        np.subtract(np.take(cols[c], i), np.take(cols[c], j), out=diff[c])
    r = np.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
    return i, j, diff, r


def _repulsion_cutoff(
    pos: np.ndarray, C_r: float, L_r: float, cutoff_m: float, want_pot: bool, want_grad: bool
):
    n = pos.shape[0]
    i, j, diff, r = _neighbour_pairs(pos, cutoff_m)
    ex = np.exp(r * (-1.0 / L_r))
    pot = grad = None
    if want_pot:
        pot = C_r * (np.bincount(i, ex, minlength=n) + np.bincount(j, ex, minlength=n))
    if want_grad:
        # grad_i of pair (i, j) is w (r_i - r_j); grad_j is its negative. w = 0 at r = 0.
        w = np.divide(ex, r, out=np.zeros_like(r), where=r > 0.0)
        w *= -C_r / L_r
        grad = np.empty((n, 3))
        for c in range(3):
            fc = diff[c] * w
            grad[:, c] = np.bincount(i, fc, minlength=n) - np.bincount(j, fc, minlength=n)
    return pot, grad


def _repulsion(pos, C_r, L_r, cutoff_m, want_pot, want_grad):
    if C_r == 0.0 or pos.shape[0] < 2:
        n = pos.shape[0]
        return (np.zeros(n) if want_pot else None), (np.zeros((n, 3)) if want_grad else None)
    if cutoff_m is None:
        return _repulsion_exact(pos, C_r, L_r, want_pot, want_grad)
    return _repulsion_cutoff(pos, C_r, L_r, cutoff_m, want_pot, want_grad)


def repulsive_potential(positions, C_r, L_r, *, cutoff_m: float | None = None) -> np.ndarray:
    """Eq. 8: F^R_i = C_r sum_{j != i} exp(-|r_ij| / L_r) for each vehicle; shape (n,).

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        NED metres (any common origin).
    C_r, L_r : float
        Amplitude and length scale [m] of Eq. 8.
    cutoff_m : float or None
        None: the exact all-pairs sum (row-blocked, memory O(1000 n)). A radius: only pairs
        within it (KD-tree); error per vehicle <= m_i C_r exp(-cutoff/L_r) (``cutoff_error_bound``).
    """
    pos = _as_positions(positions)
    return _repulsion(pos, float(C_r), float(L_r), cutoff_m, True, False)[0]


def repulsive_gradient(positions, C_r, L_r, *, cutoff_m: float | None = None) -> np.ndarray:
    """grad_i F^R_i of Eq. 8 with respect to r_i, shape (n, 3); ``-grad`` pushes vehicles apart.

    ``grad_i F^R_i = -(C_r / L_r) sum_{j != i} exp(-|r_ij| / L_r) r_ij / |r_ij|``,
    ``r_ij = r_i - r_j``; a coincident pair (|r_ij| = 0) contributes 0 (documented convention).
    ``cutoff_m`` as in ``repulsive_potential``; error <= m_i (C_r / L_r) exp(-cutoff / L_r).
    """
    pos = _as_positions(positions)
    return _repulsion(pos, float(C_r), float(L_r), cutoff_m, False, True)[1]


class CutoffBound(NamedTuple):
    """Worst-case error of the cutoff repulsion against the exact sum, per vehicle."""

    grad_mps: np.ndarray  # (n,) bound on |grad error| [m/s]
    potential: np.ndarray  # (n,) bound on |F^R error|
    outside: np.ndarray  # (n,) m_i: vehicles beyond the cutoff
    cutoff_m: float | None  # None when the exact sum is used (bounds are 0)


def cutoff_error_bound(
    positions, pattern_or_C_r, L_r: float | None = None, cutoff_m: float | None = None
) -> CutoffBound:
    """Bound of the cutoff repulsion's error, ``m_i (C_r/L_r) exp(-r_c/L_r)`` (and ``m_i C_r ...``).

    Call as ``cutoff_error_bound(positions, pattern)`` (the cutoff ``velocity_field`` uses for
    this n; 0 when it uses the exact sum) or ``cutoff_error_bound(positions, C_r, L_r, cutoff_m)``.
    ``m_i`` is counted exactly: n - 1 minus the neighbours within r_c.
    """
    pos = _as_positions(positions)
    n = pos.shape[0]
    if isinstance(pattern_or_C_r, Pattern):
        p = pattern_or_C_r
        C_r, L_r, cutoff_m = p.C_r, p.L_r, p.cutoff_for(n)
    else:
        C_r = float(pattern_or_C_r)
        if L_r is None:
            raise TypeError("cutoff_error_bound(positions, C_r, L_r, cutoff_m): L_r is required")
    if cutoff_m is None or n < 2:
        z = np.zeros(n)
        return CutoffBound(z, z.copy(), np.zeros(n, dtype=np.int64), cutoff_m)
    i, j, _, _ = _neighbour_pairs(pos, cutoff_m)
    inside = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    outside = (n - 1) - inside
    per_pair = C_r * math.exp(-cutoff_m / L_r)
    return CutoffBound(outside * (per_pair / L_r), outside * per_pair, outside, cutoff_m)


# --------------------------------------------------------------------------------------------
# Total potential, gradient, velocity field (Eqs. 1-3 in 3-D)
# --------------------------------------------------------------------------------------------


def total_potential(positions, pattern: Pattern) -> np.ndarray:
    """Per-vehicle F^S(rho_i) + F^R_i (+ F^P_i if ``pattern.plane_hold``), shape (n,).

    ``positions`` (n, 3): local NED metres relative to the formation centre. The repulsion uses
    the exact sum for n <= ``pattern.all_pairs_max_n`` and the cutoff above (see module doc).
    The derivative of element i with respect to r_i is ``total_gradient(...)[i]``.
    """
    pos = _as_positions(positions)
    p = pattern
    d = p._derived
    rp = _rotated(pos, d)
    x = rp[:, 0]
    rho = d.T0 * np.hypot(x, rp[:, 1]) + d.T1 * x
    out = steering_potential(rho, p.rho_d, p.mu, p.C_h, p.C_e, p.L_e)
    if d.C_p:
        z = rp[:, 2]
        out = out + d.C_p * np.sqrt(z * z + 1.0)
    out = out + _repulsion(pos, p.C_r, p.L_r, p.cutoff_for(pos.shape[0]), True, False)[0]
    return out


def _attractive_gradient(pos: np.ndarray, p: Pattern) -> np.ndarray:
    """grad_i (F^S + F^P) with respect to r_i, (n, 3), analytic."""
    d = p._derived
    rp = _rotated(pos, d)
    x = rp[:, 0]
    y = rp[:, 1]
    l = np.hypot(x, y)
    rho = d.T0 * l + d.T1 * x
    e = rho - p.rho_d
    ee = e * e
    dF = e * (p.C_h / np.sqrt(ee + 1.0) - d.k * np.exp(ee * (-1.0 / p.L_e)))  # dF^S/drho
    g = np.empty_like(rp)
    if d.T0 != 0.0:
        # d rho / d(x', y') = T0 (x', y') / l + (T1, 0); the l-part is 0 at l = 0 (convention).
        s = np.divide(dF * d.T0, l, out=np.zeros_like(l), where=l > 0.0)
        g[:, 0] = s * x + dF * d.T1
        g[:, 1] = s * y
    else:
        g[:, 0] = dF * d.T1
        g[:, 1] = 0.0
    if d.C_p:
        z = rp[:, 2]
        g[:, 2] = d.C_p * z / np.sqrt(z * z + 1.0)
    else:
        g[:, 2] = 0.0
    # r' = R r, so grad_r = R^T grad_r'; row-wise g_r = g' @ R.
    return g if d.flat else g @ d.R


def total_gradient(positions, pattern: Pattern) -> np.ndarray:
    """grad_i (F^S + F^R_i [+ F^P_i]) with respect to r_i, shape (n, 3), analytic."""
    pos = _as_positions(positions)
    g = _attractive_gradient(pos, pattern)
    rep = _repulsion(pos, pattern.C_r, pattern.L_r, pattern.cutoff_for(pos.shape[0]), False, True)[1]
    return g + rep


def velocity_field(positions, pattern: Pattern) -> np.ndarray:
    """Desired velocity of each vehicle over ground, shape (n, 3), NED [m/s] (Eqs. 1-3, 3-D).

    ``v_i = -grad_i F^S(rho_i) - grad_i F^R_i - grad_i F^P_i + u_c (cos chi, sin chi, 0)``

    Terms
    -----
    - ``-grad_i F^S(rho_i)``: Eq. 6 through Eq. 7; in-plane part set to 0 on the formation axis
      (l_i = 0) where grad l is undefined.
    - ``-grad_i F^R_i``: Eq. 8, gradient of vehicle i's own repulsion sum only (Eq. 1); exact
      for n <= ``pattern.all_pairs_max_n``, else pairs within r_c (error bound in the module
      doc, ``cutoff_error_bound``). Coincident pairs contribute 0.
    - ``-grad_i F^P_i`` (optional, ``pattern.plane_hold``, default on; extension beyond the
      paper): ``F^P = C_p sqrt(z'^2 + 1)``, holds the rotated plane z' = 0 (altitude hold on the
      centre's altitude for a flat pattern). Its pull saturates at C_p m/s.
    - ``u_c (cos chi, sin chi, 0)``: the formation centre's velocity, ``u_c = speed_mps``,
      ``chi = course_deg`` (Eq. 2 adds u_c along x = north when chi = 0). v_z = -dF/dz (z down).

    ``positions`` (n, 3) are NED metres relative to the moving formation centre
    (``formation_centre``). Speed and heading commands (Eqs. 4-5) are the guidance module's job.
    """
    pos = _as_positions(positions)
    p = pattern
    n = pos.shape[0]
    if n <= _SCALAR_MAX_N:
        return _velocity_scalar(pos, p)
    v = _attractive_gradient(pos, p)
    if n > 1 and p.C_r != 0.0:
        if n <= p.all_pairs_max_n:
            v += _repulsion_exact(pos, p.C_r, p.L_r, False, True)[1]
        else:
            v += _repulsion_cutoff(pos, p.C_r, p.L_r, p._derived.cutoff_m, False, True)[1]
    np.negative(v, out=v)
    v += p._derived.drift
    return v


def _velocity_scalar(pos: np.ndarray, p: Pattern) -> np.ndarray:
    """``velocity_field`` for a handful of vehicles, in plain floats.

    The same formulas as the vectorised path (exact all-pairs repulsion, same conventions at
    l = 0 and r_ij = 0); at n = 3 numpy's per-call overhead (about 1-4 us per ufunc here)
    would dominate, so this loop is several times faster. Tests check both paths agree.
    """
    d = p._derived
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = d.R9
    T0, T1, k, C_p = d.T0, d.T1, d.k, d.C_p
    rho_d, C_h, inv_Le = p.rho_d, p.C_h, 1.0 / p.L_e
    ux, uy, uz = d.drift.tolist()
    flat = d.flat
    sqrt, exp = math.sqrt, math.exp
    rows = pos.tolist()
    out = []
    for a, b, c in rows:
        if flat:
            x, y, z = a, b, c
        else:
            x = R00 * a + R01 * b + R02 * c
            y = R10 * a + R11 * b + R12 * c
            z = R20 * a + R21 * b + R22 * c
        l = sqrt(x * x + y * y)
        e = T0 * l + T1 * x - rho_d
        ee = e * e
        dF = e * (C_h / sqrt(ee + 1.0) - k * exp(-ee * inv_Le))
        if T0 != 0.0 and l > 0.0:
            s = dF * T0 / l
            gx = s * x + dF * T1
            gy = s * y
        else:
            gx = dF * T1
            gy = 0.0
        gz = C_p * z / sqrt(z * z + 1.0) if C_p else 0.0
        if not flat:
            gx, gy, gz = (
                R00 * gx + R10 * gy + R20 * gz,
                R01 * gx + R11 * gy + R21 * gz,
                R02 * gx + R12 * gy + R22 * gz,
            )
        out.append([ux - gx, uy - gy, uz - gz])
    n = len(rows)
    if n > 1 and p.C_r != 0.0:
        cr_lr, inv_Lr = p.C_r / p.L_r, 1.0 / p.L_r
        for i in range(n):
            xi, yi, zi = rows[i]
            vi = out[i]
            for j in range(i + 1, n):
                xj, yj, zj = rows[j]
                dx, dy, dz = xi - xj, yi - yj, zi - zj
                r = sqrt(dx * dx + dy * dy + dz * dz)
                if r > 0.0:
                    w = cr_lr * exp(-r * inv_Lr) / r  # -grad_i pushes i away from j
                    vj = out[j]
                    vi[0] += w * dx
                    vi[1] += w * dy
                    vi[2] += w * dz
                    vj[0] -= w * dx
                    vj[1] -= w * dy
                    vj[2] -= w * dz
    return np.array(out, dtype=np.float64).reshape(n, 3)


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


# --------------------------------------------------------------------------------------------
# Moving formation centre (virtual leader)
# --------------------------------------------------------------------------------------------


def formation_centre(t_s, pattern: Pattern, centre0=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Virtual-leader position at time ``t_s``: ``centre0 + u_c t (cos chi, sin chi, 0)`` (NED m).

    Valid while ``speed_mps`` and ``course_deg`` are constant since ``centre0`` (t = 0). For a
    schedule whose phases change speed or course, carry the centre across phases with
    ``advance_centre``. ``t_s`` may be an array (shape (T,)); the result is then (T, 3).
    Positions given to ``velocity_field`` are ``r_ned - formation_centre(...)``.
    """
    c0 = np.asarray(centre0, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    return c0 + t[..., None] * pattern._derived.drift if t.ndim else c0 + float(t) * pattern._derived.drift


def advance_centre(centre, dt_s: float, pattern: Pattern) -> np.ndarray:
    """Virtual-leader position ``dt_s`` seconds later, moving at this pattern's u_c and course."""
    return np.asarray(centre, dtype=np.float64) + float(dt_s) * pattern._derived.drift
