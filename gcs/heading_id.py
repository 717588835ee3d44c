"""The vehicles' heading response identified from a short flight log (``.tlog``), sans-IO.

What is identified. A vehicle that flies the roll of SET_ATTITUDE_TARGET (command profile
"ardupilot": ArduPlane's GUIDED) turns by banking; the station closes the heading loop around
that roll (``gcs.guidance``: ``phi_cmd = atan(U r_d / g)``, ``r_d = k_psi e``). The model fitted,
per vehicle, from the commanded roll to the measured course rate::

    phi(t)      = first-order lag of time constant tau applied to phi_cmd(t - d)
    chi_dot(t)  = a g tan(phi(t)) / V(t) + c

- ``phi_cmd``: the roll of each SET_ATTITUDE_TARGET the station sent to the vehicle (its
  quaternion's roll, ``link.wire.units.quaternion_to_euler``), held until the next one (the
  vehicle holds a setpoint until it is replaced);
- ``chi_dot``: the course rate over the ground, the central difference of the unwrapped course
  ``atan2(vy, vx)`` of the vehicle's GLOBAL_POSITION_INT reports; ``V`` their ground speed;
- ``tau`` (s) the roll loop's lag, ``d`` (s) the pure delay from the station's send to the
  report that shows the turn (link latency, the autopilot's loop, the report's sampling: all of
  it, as the station sees it), ``a`` the gain of the coordinated turn (1 for a coordinated turn
  flown at the reported speed), ``c`` (rad/s) a steady course-rate bias (a roll trim offset).

Times are the tlog's stamps (the station's own clock at send and at receipt), so commanded and
measured are on one clock.

How. For each lag on a grid the held command is filtered once (exact discretisation on a
fine grid), each delay on a grid is a shift of that; ``a`` and ``c`` are then a linear least
squares. The best grid point is refined by Nelder-Mead on (tau, d). Fit quality: R^2 of the
course rate and the rms residual (deg/s); the commanded roll's spread says whether the log
excites the response at all. A log that holds the roll constant identifies nothing and is an
error, as are a log without the needed messages and a vehicle absent from it
(:class:`HeadingLogError`, one line).

What it is used for. ``gcs check --heading-log`` (``hil/cli/gcs_check.py``) puts the identified
response in the guidance loop's margin (``gcs.preflight.loop_margin``, ``heading_response``):
the heading response is then the station's heading loop ``k_psi`` closed around the identified
roll response (:meth:`HeadingFit.heading_response`) instead of an assumed first-order lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.signal import lfilter

from gcs.tlog import read_tlog
from link import wire
from link.units import GRAVITY_MPS2
from link.wire.units import quaternion_to_euler

FINE_DT_S = 0.01  # the grid the held command is filtered on
LAG_GRID_S = np.round(np.arange(0.0, 2.0001, 0.05), 6)
DELAY_GRID_S = np.round(np.arange(0.0, 1.5001, 0.02), 6)
WARMUP_S = 1.0  # reports this soon after the first command are left out (the filter starts at it)
MAX_HOLD_S = 1.0  # a report more than this after the last command before it is left out
MIN_SAMPLES = 50
MIN_ROLL_SPREAD_DEG = 0.5  # the commanded roll's standard deviation below which nothing is excited
MIN_SPEED_MPS = 3.0  # reports slower than this give no course


class HeadingLogError(ValueError):
    """The log cannot identify a vehicle's heading response (the message is one line)."""


@dataclass(frozen=True)
class HeadingSeries:
    """One vehicle's commanded roll and measured course rate, on the station's clock (s)."""

    sysid: int
    cmd_t_s: np.ndarray  # send times of its SET_ATTITUDE_TARGET
    cmd_roll_rad: np.ndarray
    t_s: np.ndarray  # report times (the central differences' centres)
    course_rate_rad_s: np.ndarray
    speed_mps: np.ndarray


@dataclass(frozen=True)
class HeadingResponse:
    """The heading response the loop margin sees: the station's heading loop ``k_psi`` closed
    around the vehicle's roll response ``a e^{-s d} / (1 + s tau)``::

        H(s) = a k_psi e^{-s d} / (s (1 + s tau) + a k_psi e^{-s d})

    (the coordinated turn linearised: ``chi_dot = a (g / V) phi``, ``phi_cmd = (V / g) k_psi e``)."""

    lag_s: float
    delay_s: float
    gain: float
    k_psi_per_s: float

    def __call__(self, w: np.ndarray) -> np.ndarray:
        s = 1j * np.asarray(w, dtype=float)
        inner = self.gain * self.k_psi_per_s * np.exp(-s * self.delay_s)
        return inner / (s * (1.0 + s * self.lag_s) + inner)


@dataclass(frozen=True)
class HeadingFit:
    """The fitted constants of the module docstring's model for one vehicle, and the fit's quality."""

    sysid: int
    lag_s: float  # tau
    delay_s: float  # d
    gain: float  # a
    bias_deg_s: float  # c
    r2: float
    rms_deg_s: float
    samples: int
    duration_s: float
    roll_cmd_std_deg: float
    roll_cmd_range_deg: tuple[float, float]

    def heading_response(self, k_psi_per_s: float) -> HeadingResponse:
        return HeadingResponse(self.lag_s, self.delay_s, self.gain, float(k_psi_per_s))

    def describe(self) -> str:
        lo, hi = self.roll_cmd_range_deg
        return (
            f"roll lag {self.lag_s:.2f} s, delay {self.delay_s:.2f} s, turn gain {self.gain:.3f}, "
            f"bias {self.bias_deg_s:+.2f} deg/s; R^2 {self.r2:.3f}, rms {self.rms_deg_s:.2f} deg/s over "
            f"{self.samples} reports in {self.duration_s:.0f} s (commanded roll {lo:+.1f}..{hi:+.1f} deg, "
            f"sd {self.roll_cmd_std_deg:.1f} deg)"
        )


def log_series(data: bytes, sysids) -> dict[int, HeadingSeries]:
    """Each vehicle's :class:`HeadingSeries` from tlog bytes (``gcs.tlog`` format).

    Raises :class:`HeadingLogError` when the log is malformed, holds no SET_ATTITUDE_TARGET or no
    GLOBAL_POSITION_INT at all, or when a vehicle of ``sysids`` is absent from it."""
    try:
        records = read_tlog(data)
    except ValueError as exc:
        raise HeadingLogError(f"not a tlog: {exc}") from None
    codec = wire.WireCodec(0, 0)
    cmds: dict[int, list[tuple[float, float]]] = {}
    reports: dict[int, list[tuple[float, float, float]]] = {}
    for t, frame in records:
        for m in codec.parse(frame):
            kind = m.get_type()
            if kind == "SET_ATTITUDE_TARGET":
                roll = quaternion_to_euler(m.q)[0]
                cmds.setdefault(int(m.target_system), []).append((t, roll))
            elif kind == "GLOBAL_POSITION_INT":
                reports.setdefault(int(m.get_srcSystem()), []).append((t, m.vx * 0.01, m.vy * 0.01))
    if not cmds:
        raise HeadingLogError("the log holds no SET_ATTITUDE_TARGET (the commanded roll)")
    if not reports:
        raise HeadingLogError("the log holds no GLOBAL_POSITION_INT (the measured course)")
    out = {}
    for sid in sysids:
        sid = int(sid)
        if sid not in cmds:
            raise HeadingLogError(
                f"sysid {sid}: no SET_ATTITUDE_TARGET to it in the log (it has commands to "
                f"{', '.join(map(str, sorted(cmds)))})"
            )
        if sid not in reports or len(reports[sid]) < 3:
            raise HeadingLogError(f"sysid {sid}: no GLOBAL_POSITION_INT from it in the log")
        c = np.array(cmds[sid])
        r = np.array(reports[sid])
        tr, vx, vy = r[:, 0], r[:, 1], r[:, 2]
        course = np.unwrap(np.arctan2(vy, vx))
        speed = np.hypot(vx, vy)
        dt = tr[2:] - tr[:-2]
        ok = (
            (dt > 0)
            & (speed[1:-1] > MIN_SPEED_MPS)
            & (speed[:-2] > MIN_SPEED_MPS)
            & (speed[2:] > MIN_SPEED_MPS)
        )
        rate = np.where(ok, (course[2:] - course[:-2]) / np.where(dt > 0, dt, 1.0), 0.0)
        out[sid] = HeadingSeries(sid, c[:, 0], c[:, 1], tr[1:-1][ok], rate[ok], speed[1:-1][ok])
    return out


def _held_command(series: HeadingSeries) -> tuple[float, np.ndarray]:
    """The command held between sends, on the fine grid from the first send."""
    t0 = float(series.cmd_t_s[0])
    n = int(math.ceil((float(series.t_s[-1]) - t0) / FINE_DT_S)) + 2
    grid = t0 + FINE_DT_S * np.arange(max(n, 2))
    idx = np.searchsorted(series.cmd_t_s, grid, side="right") - 1
    return t0, series.cmd_roll_rad[np.clip(idx, 0, None)]


def _lagged(u: np.ndarray, lag_s: float) -> np.ndarray:
    """First-order lag of a piecewise-constant input on the fine grid, started at its first value."""
    if lag_s <= 0:
        return u
    p = math.exp(-FINE_DT_S / lag_s)
    y, _ = lfilter([1.0 - p], [1.0, -p], u, zi=[p * u[0]])
    return y


def _basis(t: np.ndarray, v: np.ndarray, t0: float, lagged: np.ndarray, delay_s: float) -> np.ndarray:
    """The model's regressors at times ``t``: g tan(phi) / V and 1, with ``phi`` the lagged held
    command (on the fine grid from ``t0``) ``delay_s`` earlier."""
    phi = np.interp(t - delay_s - t0, FINE_DT_S * np.arange(lagged.size), lagged)
    return np.column_stack([GRAVITY_MPS2 * np.tan(phi) / v, np.ones_like(t)])


def predict(fit: HeadingFit, series: HeadingSeries) -> tuple[np.ndarray, np.ndarray]:
    """The course rate ``fit``'s model predicts for ``series``'s commands at its used report
    times: ``(measured, predicted)`` (rad/s), for scoring one fit on another record."""
    use = _used(series)
    t, y, v = series.t_s[use], series.course_rate_rad_s[use], series.speed_mps[use]
    t0, u = _held_command(series)
    return y, _basis(t, v, t0, _lagged(u, fit.lag_s), fit.delay_s) @ np.array(
        [fit.gain, np.radians(fit.bias_deg_s)]
    )


def r2(measured: np.ndarray, predicted: np.ndarray) -> float:
    """The coefficient of determination of ``predicted`` for ``measured``."""
    ss = float(np.sum((measured - measured.mean()) ** 2))
    return 1.0 - float(np.sum((measured - predicted) ** 2)) / ss if ss > 0 else float("nan")


def _used(series: HeadingSeries) -> np.ndarray:
    """The reports the fit uses: after the warm-up, within ``MAX_HOLD_S`` of a command."""
    t = series.t_s
    first = series.cmd_t_s[0]
    k = np.searchsorted(series.cmd_t_s, t, side="right") - 1
    since = np.where(k >= 0, t - series.cmd_t_s[np.clip(k, 0, None)], np.inf)
    return (t >= first + WARMUP_S) & (since <= MAX_HOLD_S)


def fit_series(series: HeadingSeries) -> HeadingFit:
    """Fit the module docstring's model to one vehicle's series (raises :class:`HeadingLogError`)."""
    use = _used(series)
    t, y, v = series.t_s[use], series.course_rate_rad_s[use], series.speed_mps[use]
    sid = series.sysid
    if t.size < MIN_SAMPLES:
        raise HeadingLogError(
            f"sysid {sid}: {t.size} usable reports while it was commanded (needs {MIN_SAMPLES}: "
            f"{WARMUP_S:g} s after its first command, each within {MAX_HOLD_S:g} s of one)"
        )
    in_span = (series.cmd_t_s >= t[0] - MAX_HOLD_S) & (series.cmd_t_s <= t[-1])
    roll_used = series.cmd_roll_rad[in_span] if np.any(in_span) else series.cmd_roll_rad
    spread = float(np.degrees(np.std(roll_used)))
    if spread < MIN_ROLL_SPREAD_DEG:
        raise HeadingLogError(
            f"sysid {sid}: the commanded roll hardly varies (sd {spread:.2f} deg, needs "
            f"{MIN_ROLL_SPREAD_DEG:g}): the log excites no heading response"
        )
    t0, u = _held_command(series)
    ss_tot = float(np.sum((y - y.mean()) ** 2))

    def solve(lag: float, delay: float, lagged: np.ndarray | None = None):
        basis = _basis(t, v, t0, _lagged(u, lag) if lagged is None else lagged, delay)
        coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
        res = y - basis @ coef
        return float(res @ res), coef

    best = (math.inf, 0.0, 0.0)
    for lag in LAG_GRID_S:
        x = _lagged(u, float(lag))
        for delay in DELAY_GRID_S:
            sse, _ = solve(float(lag), float(delay), x)
            if sse < best[0]:
                best = (sse, float(lag), float(delay))

    def cost(p: np.ndarray) -> float:
        lag, delay = float(p[0]), float(p[1])
        if lag < 0 or delay < 0:
            return math.inf
        return solve(lag, delay)[0]

    opt = minimize(
        cost,
        np.array([best[1], best[2]]),
        method="Nelder-Mead",
        options={"xatol": 1e-3, "fatol": 1e-12 * max(ss_tot, 1e-12)},
    )
    lag, delay = (float(opt.x[0]), float(opt.x[1])) if opt.fun < best[0] else (best[1], best[2])
    sse, (a, c) = solve(lag, delay)
    return HeadingFit(
        sysid=sid,
        lag_s=lag,
        delay_s=delay,
        gain=float(a),
        bias_deg_s=float(np.degrees(c)),
        r2=1.0 - sse / ss_tot if ss_tot > 0 else float("nan"),
        rms_deg_s=float(np.degrees(math.sqrt(sse / t.size))),
        samples=int(t.size),
        duration_s=float(t[-1] - t[0]),
        roll_cmd_std_deg=spread,
        roll_cmd_range_deg=(float(np.degrees(roll_used.min())), float(np.degrees(roll_used.max()))),
    )


def identify(data: bytes, sysids) -> dict[int, HeadingFit]:
    """Per sysid, the :class:`HeadingFit` from tlog bytes (raises :class:`HeadingLogError`)."""
    return {sid: fit_series(s) for sid, s in log_series(data, sysids).items()}
