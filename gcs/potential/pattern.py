"""The formation pattern record and its coordinate (Eq. 7).

``Pattern`` holds one phase's parameters of Eqs. 2 and 6-8 and validates them; its precomputed
``_Derived`` quantities (the DCM of Eq. 7, the drift u_c of Eq. 2, the repulsion cutoff) feed
the hot path. ``pattern_rho`` is the pattern coordinate ``rho_i = T . [l_i, x'_i]`` of Eq. 7,
``pattern_frame`` the positions in the formation plane's frame (x', y', z').
Frames and conventions are in the ``gcs.potential`` package docstring.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from typing import Any, NamedTuple

import numpy as np

from gcs.dcm import dcm
from gcs.potential.steering import bifurcation_mu
from link.validate import Check, ParamError


class PatternError(ParamError):
    """A formation pattern parameter is invalid; the message names it and says why.

    ``field`` (also ``param``) is the name of the offending keyword (``"L_e"``), or None when no
    single one is.
    """

    @property
    def param(self) -> str | None:
        return self.field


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
    C_s : float, default 0
        Angular spacing gain of a ring [1/s] (extension beyond the paper, ``gcs.potential``
        package docstring "Ring spacing"): each vehicle on a ring (T = [1 0], rho_d > 0) moves
        along the ring at ``C_s l_i (gap ahead - gap behind) / 2`` [m/s], its angular gaps to
        its neighbours in the plane, bounded at C_h m/s. 0 (the default) is the paper's field:
        the spacing is left
        to the repulsion alone, exp(-s / L_r), weak at ring spacings.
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
    C_s: float = 0.0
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
        num("C_s", "angular spacing gain of a ring", "negative bunches the vehicles", ge=0)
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


def pattern_frame(positions, pattern: Pattern) -> np.ndarray:
    """Positions (n, 3) in the formation plane's frame, r' = R r (Eq. 7's DCM); shape (n, 3).

    ``[:, :2]`` is the plane (x', y'), ``[:, 2]`` the out-of-plane coordinate z' that the
    plane-hold term holds at 0.
    """
    return _rotated(_as_positions(positions), pattern._derived).copy()
