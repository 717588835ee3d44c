"""The SH7145F's navigation filter: the position the firmware reports (GLOBAL_POSITION_INT).

Position report (``latest_fix``, what GLOBAL_POSITION_INT and the lockstep station get).
The raw EB-85A fix goes to the estimator unchanged. What the firmware *reports* is, by default
(``PositionReportParams.filtered``), its navigation filter's position (:class:`NavFilter`):
dead reckoning at the loop rate on the estimator's velocity (airspeed, attitude and heading
rotated to NED, still air), pulled towards each GPS fix (at its time of validity, through a
ring buffer, as the estimator does) with a first-order complementary gain of
fix period / time constant. Why: the EB-85A's error is a Gauss-Markov process (2.21 m per axis
horizontally, 3.3 m vertically, 60 s, ``gps.py``) whose fix-to-fix increments are white:
0.18 m horizontally and 0.27 m vertically per 0.2 s fix, i.e. 0.9 and 1.35 m/s of apparent
velocity, ten times the Doppler velocity noise. The station's field (C_h = 2 /s, plane hold
C_p = 2 /s) turns each such step into a speed and a flight-path command step; the pitch
commands (std 0.10 rad with the raw fix) made the vehicles dive and climb, and the throttle,
only 0.35 N above its lower limit at trim (-0.35 N x X_dt = -0.8 m/s^2 brakes at most a 4.7 deg
dive at constant speed), could not brake them. That, not the estimator, was most of the paper scenario's 0.78 throttle
saturation (measured with the raw fix: the servo fed the *true* state still saturated 0.79 of
the ticks; with the station fed true positions instead, 0.09, which the estimator's process
noise then took to 0.002, ``EstimatorParams``). The filter removes the fix-to-fix
jitter above about 1/(2 pi T) and keeps the slow error, which no filter can remove without a
better position sensor: with 2.6 m CEP the formation is off by the GPS's own error. The
reported time of validity is the tick's time (the filter's estimate is current), its velocity
the dead-reckoning velocity. ``filtered=False`` reports the raw fix. The filter runs on
integers (Q16.16 local NED metres, +-32.7 km about the fleet origin; sines and cosines from a
1024-entry Q16 table with linear interpolation, error < 1e-5); only the conversion of its
output into the ``GpsFix`` record (latitude/longitude through ``gps.LocalGeodetic``, speed,
course) is float, at the interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from firmware_model.firmware.estimator_fixed import AttitudeConstants
from firmware_model.firmware.fixed_point import STATE_FRAC
from firmware_model.sensors.gps import GpsFix, LocalGeodetic
from firmware_model.world.airframe import Airframe
from link.validate import Check


@dataclass(frozen=True)
class PositionReportParams:
    """The navigation filter behind ``latest_fix`` (module docstring; all assumed: our design).

    Time constants: long against the 0.2 s fix period, so the Gauss-Markov error's white
    fix-to-fix increments (0.18 m / 0.27 m per fix) are smoothed, and short against the
    dead-reckoning drift (the estimator's velocity is good to about 0.05-0.1 m/s in still air,
    so the filter's lag offset stays below about 0.5 m / 1 m). Measured on the paper scenario
    (``gcs --fleet F --lockstep``, F = the paper fleet with ``avionics = "emulated"`` and
    ``position_source = "gps"``, seed 1, EstimatorParams defaults): throttle saturated in 0.835
    of the ticks with the raw fix, 0.273 with 2 s / 2 s, 0.122 with 5 s / 10 s (0.032 after the
    first 5 s, where the vehicles chase the GPS's 4-5 m altitude error), 0.131 with 10 s / 10 s.
    """

    filtered: bool = True  # False: report the raw EB-85A fix (the behaviour before the filter)
    horizontal_time_constant_s: float = 5.0
    vertical_time_constant_s: float = 10.0  # no vertical Doppler in GGA/RMC/VTG: rely on DR longer

    def __post_init__(self) -> None:
        Check(self, "PositionReportParams.").positive(
            "horizontal_time_constant_s", "vertical_time_constant_s", finite=False
        )


SINE_TABLE_BITS = 10  # 1024 entries per turn
_SINE_TABLE = np.array(
    [
        int(round(math.sin(2.0 * math.pi * i / 2**SINE_TABLE_BITS) * 2**STATE_FRAC))
        for i in range(2**SINE_TABLE_BITS + 1)
    ],
    dtype=np.int64,
)
# Q16 rad -> Q16 table position: (a * _RAD_TO_POS) >> _RAD_TO_POS_FRAC; the constant
# (163 * 2**24 < 2**32) keeps the product of any int32 angle inside int64
_RAD_TO_POS_FRAC = 24
_RAD_TO_POS = int(round(2**SINE_TABLE_BITS / (2.0 * math.pi) * 2**_RAD_TO_POS_FRAC))
SINE_MAX_ERROR = 2.5e-5  # table and output rounding (2 x 2**-17) + interpolation ((2 pi / 1024)**2 / 8 = 4.7e-6) + the Q16 input (2**-17)


@njit(cache=True)
def _sincos_q16(a, table, rad_to_pos, frac):
    """(sin, cos) of a Q16 angle (any int32 value) -> Q16: table + linear interpolation."""
    turn = np.int64(1) << (16 + 10)  # one turn = 2**10 entries of 2**16 position units
    pos = ((a * rad_to_pos) >> frac) & (turn - 1)
    out = np.empty(2, dtype=np.int64)
    for k in range(2):
        q = (pos + k * (turn >> 2)) & (turn - 1)  # cos(a) = sin(a + pi/2)
        i = q >> 16
        f = q & 0xFFFF
        out[k] = table[i] + (((table[i + 1] - table[i]) * f + (1 << 15)) >> 16)
    return out[0], out[1]


def sincos_q16(a) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised :func:`_sincos_q16` (for tests and tools): Q16 angles -> (sin, cos) Q16."""
    a = np.asarray(a, dtype=np.int64).ravel()
    s, c = np.empty_like(a), np.empty_like(a)
    for k in range(a.size):
        s[k], c[k] = _sincos_q16(a[k], _SINE_TABLE, _RAD_TO_POS, _RAD_TO_POS_FRAC)
    return s, c


@njit(cache=True)
def _nav_kernel(x, p, v_prev, ring, table, c, K_q, p_gps, v_out):
    """One navigation-filter tick for n vehicles (``NavFilter.step``), in place on p, v_prev, ring.

    x (n, >= 9) Q16 estimate in SERVO_STATES order [u, theta, phi, psi, p, q, w, v, r]; c the
    integer constants and this tick's schedule, packed (few arguments: numba's call overhead
    grows with their number): [slot, U0_q, W0_q, th0_q, dt_q, dt_frac, rad_to_pos,
    rad_to_pos_frac, fix_flag, d_slot, n_slots, K_frac]."""
    slot, U0_q, W0_q, th0_q, dt_q, dt_frac, rtp, rtp_frac = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    fix_flag, d_slot, n_slots, K_frac = c[8], c[9], c[10], c[11]
    n = x.shape[0]
    for i in range(n):
        U = U0_q + x[i, 0]
        V = x[i, 7]
        W = W0_q + x[i, 6]
        th = th0_q + x[i, 1]
        ph = x[i, 2]
        ps = x[i, 3]
        s_t, c_t = _sincos_q16(th, table, rtp, rtp_frac)
        s_f, c_f = _sincos_q16(ph, table, rtp, rtp_frac)
        s_p, c_p = _sincos_q16(ps, table, rtp, rtp_frac)
        h = np.int64(1) << 15
        sfst = (s_f * s_t + h) >> 16
        cfst = (c_f * s_t + h) >> 16
        # body -> NED, 3-2-1 (dynamics.rotation_body_to_ned), rows times [U, V, W]
        r00 = (c_t * c_p + h) >> 16
        r01 = ((sfst * c_p + h) >> 16) - ((c_f * s_p + h) >> 16)
        r02 = ((cfst * c_p + h) >> 16) + ((s_f * s_p + h) >> 16)
        r10 = (c_t * s_p + h) >> 16
        r11 = ((sfst * s_p + h) >> 16) + ((c_f * c_p + h) >> 16)
        r12 = ((cfst * s_p + h) >> 16) - ((s_f * c_p + h) >> 16)
        r20 = -s_t
        r21 = (s_f * c_t + h) >> 16
        r22 = (c_f * c_t + h) >> 16
        v_out[i, 0] = (r00 * U + r01 * V + r02 * W + h) >> 16
        v_out[i, 1] = (r10 * U + r11 * V + r12 * W + h) >> 16
        v_out[i, 2] = (r20 * U + r21 * V + r22 * W + h) >> 16
        hd = np.int64(1) << (dt_frac - 1)
        for a in range(3):
            # trapezoid over the tick: the previous and the current velocity estimate
            p[i, a] = min(
                max(p[i, a] + (((v_prev[i, a] + v_out[i, a]) * dt_q + hd) >> (dt_frac + 1)), -2147483648),
                2147483647,
            )
            v_prev[i, a] = v_out[i, a]
            ring[slot, i, a] = p[i, a]
    if fix_flag != 0:
        hk = np.int64(1) << (K_frac - 1)
        for i in range(n):
            for a in range(3):
                nu = p_gps[i, a] - ring[d_slot, i, a]
                corr = (nu * K_q[a] + hk) >> K_frac
                for m in range(n_slots):  # the estimates since the time of validity, and now
                    sl = (d_slot + m) % ring.shape[0]
                    ring[sl, i, a] += corr
                p[i, a] += corr


class NavFilter:
    """The position behind the firmware's report, on integers (module docstring).

    Per tick, after the estimator: ``nav.step(x_q, fix, now_s)`` (x_q (n, 9) Q16 in
    ``SERVO_STATES`` order); returns the report (a ``GpsFix``) when a fix became available this
    tick, else None. The first fix sets the position (gain 1); later ones pull it with gain
    ``fix period / time constant`` per axis (N, E horizontal; D vertical).
    """

    def __init__(
        self,
        params: PositionReportParams,
        airframe: Airframe,
        n: int,
        dt_s: float,
        gps_rate_hz: float,
        geo: LocalGeodetic,
    ) -> None:
        self.params = params
        self.n = n
        self.dt_s = dt_s
        self.geo = geo
        self.slots = int(round(1.0 / (gps_rate_hz * dt_s))) + 1  # history: one fix period
        att = AttitudeConstants.for_airframe(airframe)
        self._U0_q, self._W0_q, self._th0_q = att.U0_q, att.W0_q, att.theta0_q
        self._dt_frac = 40
        self._dt_q = int(round(dt_s * 2**self._dt_frac))
        period = 1.0 / gps_rate_hz
        self._K_frac = 30
        self._K_q = np.array(
            [
                int(round(min(period / tc, 1.0) * 2**self._K_frac))
                for tc in (
                    params.horizontal_time_constant_s,
                    params.horizontal_time_constant_s,
                    params.vertical_time_constant_s,
                )
            ],
            dtype=np.int64,
        )
        self._K_one = np.full(3, 1 << self._K_frac, dtype=np.int64)
        self.p_q = np.zeros((n, 3), dtype=np.int64)
        self.v_q = np.zeros((n, 3), dtype=np.int64)
        self._v_prev = np.zeros((n, 3), dtype=np.int64)
        self._ring = np.zeros((self.slots, n, 3), dtype=np.int64)
        self.tick = 0
        self.fixes_used = 0
        self.fixes_dropped_late = 0
        self._initialised = False
        self._none = np.zeros((n, 3), dtype=np.int64)
        self._consts = np.array(
            [
                0,
                self._U0_q,
                self._W0_q,
                self._th0_q,
                self._dt_q,
                self._dt_frac,
                _RAD_TO_POS,
                _RAD_TO_POS_FRAC,
                0,
                0,
                0,
                self._K_frac,
            ],
            dtype=np.int64,
        )

    def reset(self, pos_ned_m: np.ndarray, x_q: np.ndarray) -> None:
        """Start dead reckoning from ``pos_ned_m`` (replaced by the first fix) at estimate x_q."""
        self.p_q[:] = np.floor(np.asarray(pos_ned_m) * 2**STATE_FRAC + 0.5).astype(np.int64)
        self._ring[:] = self.p_q
        self.tick = 0
        self._initialised = False
        v = np.zeros((self.n, 3), dtype=np.int64)
        self._run(x_q, False, 0, 0, self._none, self._K_q, v, advance=False)
        self._v_prev[:] = v

    def _run(self, x_q, flag, d_slot, n_slots, p_gps, K, v, advance=True):
        p = self.p_q if advance else self.p_q.copy()
        vp = self._v_prev if advance else self._v_prev.copy()
        ring = self._ring if advance else self._ring.copy()
        c = self._consts
        c[0] = self.tick % self.slots
        c[8], c[9], c[10] = int(flag), d_slot, n_slots
        _nav_kernel(x_q, p, vp, ring, _SINE_TABLE, c, K, p_gps, v)

    def step(self, x_q: np.ndarray, fix: GpsFix | None, now_s: float) -> GpsFix | None:
        flag, d_slot, n_slots, p_gps, K = False, 0, 0, self._none, self._K_q
        if fix is not None:
            d = int(round((now_s - fix.time_s) / self.dt_s))
            if 0 <= d < self.slots:
                flag = True
                d_slot = (self.tick - d) % self.slots
                n_slots = d  # the slots after the time of validity up to the previous tick
                p_gps = np.floor(fix.pos_ned_m * 2**STATE_FRAC + 0.5).astype(np.int64)
                if not self._initialised:
                    K = self._K_one
                    self._initialised = True
                self.fixes_used += 1
            else:
                self.fixes_dropped_late += 1
        # the ring slot of this tick is written before the correction, so the correction
        # covers slots d_slot .. d_slot + d (this tick) through n_slots = d + 1 entries
        self._run(x_q, flag, d_slot, n_slots + 1 if flag else 0, p_gps, K, self.v_q)
        self.tick += 1
        if not flag:
            return None
        pos = self.p_q * (1.0 / 2**STATE_FRAC)
        vel = self.v_q * (1.0 / 2**STATE_FRAC)
        lat, lon, alt = self.geo.ned_to_lla(pos)
        return replace(
            fix,
            time_s=float(now_s),
            available_s=float(now_s),
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            pos_ned_m=pos,
            ground_speed_mps=np.hypot(vel[:, 0], vel[:, 1]),
            course_rad=np.mod(np.arctan2(vel[:, 1], vel[:, 0]), 2.0 * math.pi),
            vel_ned_mps=vel,
        )

    @property
    def position_m(self) -> np.ndarray:
        return self.p_q * (1.0 / 2**STATE_FRAC)
