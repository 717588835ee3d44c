"""The SH7145F's state estimator, in fixed point: what the servo (Eq. 16) is fed instead of truth.

Paper Sec. IV: the GPS "provides the ground speed, altitude and heading angle", the IMU
"measures accelerations along 3 axes and angular rates around 2 axes", and "attitude angles can
be solved for using the measured acceleration". The servo needs the full perturbation state of
Eq. 17, x = [u, w, q, theta | v, p, r, phi, psi]. Measured: p, q (IDG-300, every tick), the
specific force (ADXL330, every tick), speed and course over ground (EB-85A, 5 Hz, late). Not
measured: w, v, r (there is no yaw gyro), heading and speed between fixes. This module owns the
filter that fills the gaps; every runtime operation is an integer one (``fixed_point.py``).

One fixed-gain linear observer on the Eq. 17 model, with gyro-bias states
--------------------------------------------------------------------------
State (internal order, chosen so every measurement and the servo read contiguous slices)::

    INTERNAL = [u, theta, phi, psi, p, q, w, v, r, b_p, b_q]     Q16.16 (m/s, rad, rad/s)

Every loop tick (dt = 1/loop rate):

1. **Predict** with the ZOH-discrete Eq. 17 model (the ``ChannelServo`` Ad, Bd) and the inputs
   the firmware actually applied (its PWM counts converted back), gyro biases constant: one
   integer product ``[x, u] @ [Ad; Bd]^T``.
2. **Gyro**: z = counts -> rad/s with the calibrated zero; innovation ``z - (p + b_p, q + b_q)``.
3. **Accelerometer attitude** (every ``accel_decimation``-th tick, 20 Hz by default, from the
   mean of the accelerometer counts since the last one: averaging, and the atan2/asin only at
   20 Hz, as an FPU-less SH-2 would; :func:`accel_attitude_q16`). The accelerometer senses
   f = a - g_b, so gravity is g_b = a - f once the body acceleration a is compensated:

   - **centripetal (turns):** omega x V_body with omega = (p_hat, q_hat, r_hat) and
     V_body = (U0 + u_hat, v_hat, W0 + w_hat), W0 = U0 tan(theta0); the leading terms are
     a_y = V r_hat, a_z = -V q_hat. In a coordinated turn the accelerometer alone reads
     f_y = 0, i.e. zero roll. V r_hat is the turn's V psi_dot (Eq. 17: psi_dot = r): the GPS
     ground speed and course rate, as the observer carries them between fixes (r_hat is tied
     to GPS course through psi, u_hat to GPS ground speed);
   - **along track:** a_x = the rate of the GPS ground speed (successive fixes, smoothed),
     held between fixes. (The model's u_dot cannot be used: it contains -g theta_hat, which
     would make the pitch measurement a copy of the estimate.)

   then ``phi_acc = atan2(g_y, g_z)`` and ``theta_acc = asin(-g_x / g) - theta0`` (integer
   ``atan2_q16`` / ``asin_q16``). Because a_y uses r_hat, the roll measurement is
   ``phi + (U0/g)(r_hat - r)``: the design uses that effective row (H_phi = e_phi - U0/g e_r).

   **Why the accelerometer attitude is weighted lightly.** In Eq. 17 the accelerometer reads
   only the aerodynamic and control specific force (f_x = X_u u + X_w w + X_dt dt,
   f_y = Y_v v + Y_p p + Y_r r + Y_da da + Y_dr dr); attitude from acceleration is the
   quasi-steady assumption that the remaining body acceleration (u_dot - a_x, v_dot) is zero.
   With the paper's servo gains that error is correlated with the control: a theta error d
   moves the throttle by -406 d N, i.e. u_dot by about -940 d m/s^2, i.e. theta_acc by about
   -96 d, within one tick; the same happens laterally through the rudder's side force
   (Y_dr = 23 m/s^2 per rad). A filter that trusts theta_acc and phi_acc at their sensor
   accuracy (~0.01 rad) closes that loop and diverges (measured: it does, even with ideal
   sensors). So the design gives them sigma = 0.2 rad: they fix the long-term attitude and the
   gyro biases, and the model, the gyro and the GPS carry the short term.

   Steps 2-3 are the complementary filter: theta and phi integrate the rates (through the
   model's q, p, tied to the gyro), the accelerometer attitude corrects them through a fixed
   gain, and the bias states make it a PI filter that removes the gyro bias.

4. **GPS** (when a fix becomes available, ``latency_s`` after its time of validity):
   innovations of speed ``u = V_ground - U0`` and course ``chi = psi + v/U0`` (course =
   heading + sideslip in still air) against the estimate *at the fix's time of validity*
   (a ring buffer of past estimates), applied now through the filter's own propagation,
   ``x_now += Phi_d L_gps nu`` with ``Phi_d`` the product of the d ticks' (I - L H) Ad. For a
   linear fixed-gain filter this is exactly the correction it would have made at the time of
   validity (superposition); the buffered estimates after the time of validity are corrected
   the same way. Course is used only above ``gps_course_min_speed_mps``.

The gains are those of the *periodic steady-state Kalman filter* of this schedule (IMU every
tick, GPS at phase 0 of each P = loop rate / GPS rate ticks), designed in float offline
(:func:`design_observer`) from the noise levels in :class:`EstimatorParams` and converted to
Q formats; the runtime indexes them by the phase since the last fix's time of validity.

Fixed-point formats: states Q16.16 (int32 range; saturated when stored). The prediction matrix
[Ad; Bd] has one Q per output column, every gain matrix one Q per matrix, each with
``ceil(log2(terms))`` bits of headroom, so every 64-bit accumulation is overflow-free for any
int32 operands (see ``servo_fixed.py``).

Calibration: :meth:`FixedPointEstimator.calibrate` sets each channel's zero (in 1/65536
counts) from the mean of many samples against a reference whose true value is known (the
firmware's ground calibration: gyro at rest, accelerometer against gravity); what remains is
the averaging residual of quantized samples, which the gyro-bias states take up.

Caveats (documented, not modelled): **wind**. In wind, course over ground is not heading and
ground speed is not airspeed; the EB-85A cannot tell them apart, so a steady wind biases psi
(by the crab angle) and u (by the along-track wind); gusts also change the specific force
without the model knowing. The paper's scenario has no wind. Measured (3 vehicles, 90 deg
turn, 20 s, ``wind.py`` at 100 m): with the default (still-air) tuning, light turbulence lets
one vehicle's pitch estimate miss a gust-induced dive (the gyro/model disagreement is taken
up by the bias states) and its airspeed run away to about 17 m/s with the throttle on its
lower limit; :meth:`EstimatorParams.turbulence` keeps airspeed below 14.6 m/s in light and
16.3 m/s in moderate turbulence, at the price of about 40 % throttle saturation in still air
(the gyro quantization reaching the servo). The ideal-sensor twin saturates the throttle
27-47 % of the time in the same turbulence: the paper's gains are tight for gusty air.

The kinematics are Eq. 17's (psi_dot = r, theta_dot = q, phi_dot = p + tan(theta0) r),
matching ``dynamics.py``. The low process noise of the design says "the model is right",
which it is here (the truth is the same Eq. 17); with a real airframe or with gusts the
process noise must grow, and with it the gyro's quantization noise reaching the servo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numba import njit

from firmware_model.firmware.fixed_point import (
    INT32_MAX,
    INT32_MIN,
    STATE_FRAC,
    asin_q16,
    asin_q16_nb,
    atan2_q16,
    atan2_q16_nb,
    frac_bits_for,
    sat32,
    to_q,
    wrap_pi_q16,
)
from firmware_model.firmware.perturbation import PERTURBATION_STATES
from firmware_model.firmware.servo_design import ServoDesign
from firmware_model.sensors.adc import AdcParams
from firmware_model.sensors.gps import KNOT_MPS, GpsFix, GpsParams
from firmware_model.sensors.imu import ImuParams
from firmware_model.world.airframe import Airframe
from link.units import GRAVITY_MPS2
from link.validate import Check

IFACE_STATES = PERTURBATION_STATES  # the interface order [u, w, q, theta, v, p, r, phi, psi]
INTERNAL_STATES = ("u", "theta", "phi", "psi", "p", "q", "w", "v", "r", "b_p", "b_q")
SERVO_STATES = INTERNAL_STATES[:9]  # what the servo reads; its outputs (u, theta, phi, psi) are 0:4
NX = len(INTERNAL_STATES)
NU = 4  # applied inputs [de, dt, da, dr]
_I = {name: i for i, name in enumerate(INTERNAL_STATES)}
# column permutations between the interface order and the internal order
IFACE_TO_INTERNAL = np.array([IFACE_STATES.index(s) for s in SERVO_STATES])  # x_int = x_if[:, this]
INTERNAL_TO_IFACE = np.array([SERVO_STATES.index(s) for s in IFACE_STATES])  # x_if = x_int[:, this]


@dataclass(frozen=True)
class EstimatorParams:
    """Schedule and design noise levels of the fixed-gain observer (all assumed: our tuning).

    The defaults are tuned for still air, the paper's scenario, where the Eq. 17 model is the
    truth: low process noise keeps the gyro's 1.6 deg/s quantization out of the servo (the
    throttle's gains are 406 N/rad on theta, 21 N/(rad/s) on q and 7.8 N/(m/s) on u, and trim
    thrust sits only 0.35 N above the throttle's lower limit). In turbulence the model is
    wrong and such a filter trusts it too long; use :meth:`turbulence` (see the module
    docstring, "Caveats").
    """

    accel_decimation: int = 5  # accelerometer attitude every 5 ticks (20 Hz at 100 Hz)
    sigma_gyro_rps: float = 0.03  # per sample: 1 count = 0.028 rad/s, quantization + +-1 LSB
    sigma_accel_theta_rad: float = 0.2  # per 20 Hz sample: light on purpose (module docstring)
    sigma_accel_phi_rad: float = 0.2  # per 20 Hz sample
    sigma_gps_speed_mps: float = 0.15  # per fix (0.1 m/s velocity noise + quantization)
    sigma_gps_course_rad: float = 0.02  # per fix (0.1 m/s over 12.5 m/s, + sideslip model)
    # Process noise densities (per sqrt s). In still air the Eq. 17 model *is* the truth, so
    # these only express trust in the model against the sensors. 0.03 (was 0.1): the servo's
    # throttle row (21 N per rad/s of q_hat, 7.8 N per m/s of u_hat) turned the gyro's
    # 1.6 deg/s quantization in q_hat and the GPS speed noise in u_hat into throttle noise that
    # clipped on the -0.35 N limit. Measured on the paper scenario flown with emulated avionics
    # and truth positions at the station (isolating this filter): throttle saturation 9.3 % of
    # ticks at 0.1/0.1, 1.2 % with 0.03 on the angular accelerations alone, 0.2 % with both at
    # 0.03; the servo fed true q instead of q_hat gives 2.4 %, true u 4.6 %, true u, q, theta 0.
    # See test_avionics_scenario.py. Turbulence needs the opposite: :meth:`turbulence`.
    accel_noise_mps2: float = 0.03  # on u_dot, w_dot, v_dot
    angular_accel_noise_rps2: float = 0.03  # on p_dot, q_dot, r_dot
    kinematic_noise_rps: float = 0.002  # on theta_dot, phi_dot, psi_dot
    gyro_bias_walk_rps: float = 0.0005  # gyro-bias random walk (rad/s per sqrt s)
    gps_course_min_speed_mps: float = 3.0  # below this, course is not used
    gps_accel_smoothing: float = 0.5  # weight of each new GPS speed-rate sample (a power of 1/2)
    riccati_periods: int = 400  # iterations of the periodic Riccati recursion (converges)

    @classmethod
    def turbulence(cls) -> EstimatorParams:
        """Preset for flight in Dryden turbulence (``wind.py``): trusts the gyro more."""
        return cls(
            angular_accel_noise_rps2=1.0,
            accel_noise_mps2=0.1,
            gyro_bias_walk_rps=0.0002,
            sigma_accel_theta_rad=0.5,
            sigma_accel_phi_rad=0.5,
        )

    def __post_init__(self) -> None:
        check = Check(self, "EstimatorParams.")
        check.rule(
            int(self.accel_decimation) == self.accel_decimation and self.accel_decimation >= 1,
            f"accel_decimation must be an integer >= 1; got {self.accel_decimation}",
            "accel_decimation",
        )
        check.positive(
            "sigma_gyro_rps",
            "sigma_accel_theta_rad",
            "sigma_accel_phi_rad",
            "sigma_gps_speed_mps",
            "sigma_gps_course_rad",
            "accel_noise_mps2",
            "angular_accel_noise_rps2",
            "kinematic_noise_rps",
            "gyro_bias_walk_rps",
        )
        shift = -math.log2(self.gps_accel_smoothing) if self.gps_accel_smoothing > 0 else -1
        check.rule(
            0 < self.gps_accel_smoothing <= 1 and abs(shift - round(shift)) < 1e-12,
            f"gps_accel_smoothing must be 1, 1/2, 1/4, ... (a shift); got {self.gps_accel_smoothing}",
            "gps_accel_smoothing",
        )
        check.rule(
            self.riccati_periods >= 1,
            f"riccati_periods must be >= 1; got {self.riccati_periods}",
            "riccati_periods",
        )


@dataclass(frozen=True)
class ObserverDesign:
    """The float design (internal state order); converted to Q formats by the estimator.

    Phase j = ticks since the last fix's time of validity (mod P); at accelerometer phases
    (j % D == 0) the IMU innovation is [gyro p, q, theta_acc, phi_acc], otherwise [p, q].
    """

    dt_s: float
    period_ticks: int  # P: loop ticks per GPS fix
    accel_decimation: int  # D
    Ad: np.ndarray  # (11, 11)
    Bd: np.ndarray  # (11, 4)
    H_gyro: np.ndarray  # (2, 11)
    H_accel: np.ndarray  # (2, 11) effective rows (theta, phi)
    H_gps: np.ndarray  # (2, 11) (u, course)
    L_gyro: np.ndarray  # (P, 11, 2) gains at phases without an accelerometer update
    L_imu: np.ndarray  # (P // D, 11, 4) gains at accelerometer phases, [gyro, accel] columns
    L_gps: np.ndarray  # (11, 2) GPS gain at its time of validity
    M_delay: np.ndarray  # (P, 11, 2) Phi_d L_gps: the GPS correction applied d ticks late
    P_post: np.ndarray  # (11, 11) covariance after the GPS update (phase 0)

    def phase_gain(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """(H, L) of the IMU update at phase j."""
        j %= self.period_ticks
        if j % self.accel_decimation == 0:
            return np.vstack([self.H_gyro, self.H_accel]), self.L_imu[j // self.accel_decimation]
        return self.H_gyro, self.L_gyro[j]

    def closed_loop_radius(self) -> float:
        """Spectral radius of the one-period estimation-error transition (< 1: converges)."""
        n = self.Ad.shape[0]
        T = np.eye(n)
        for j in range(1, self.period_ticks + 1):
            H, L = self.phase_gain(j)
            T = (np.eye(n) - L @ H) @ self.Ad @ T
            if j % self.period_ticks == 0:
                T = (np.eye(n) - self.L_gps @ self.H_gps) @ T
        return float(np.max(np.abs(np.linalg.eigvals(T))))


def _internal_model(design: ServoDesign) -> tuple[np.ndarray, np.ndarray]:
    """Ad (11, 11), Bd (11, 4) in INTERNAL order from the two channels' ZOH matrices."""
    Ad9 = scipy.linalg.block_diag(design.lon.Ad, design.lat.Ad)  # interface order
    Bd9 = scipy.linalg.block_diag(design.lon.Bd, design.lat.Bd)
    perm = IFACE_TO_INTERNAL
    Ad = np.eye(NX)
    Ad[:9, :9] = Ad9[np.ix_(perm, perm)]
    Bd = np.zeros((NX, NU))
    Bd[:9] = Bd9[perm]
    return Ad, Bd


def design_observer(
    design: ServoDesign, airframe: Airframe, gps_rate_hz: float, params: EstimatorParams | None = None
) -> ObserverDesign:
    """Periodic steady-state Kalman gains for the measurement schedule (module docstring)."""
    p = params or EstimatorParams()
    dt = design.dt_s
    P_ticks = int(round(design.loop_rate_hz / gps_rate_hz))
    if P_ticks < 1 or abs(P_ticks - design.loop_rate_hz / gps_rate_hz) > 1e-6:
        raise ValueError(
            f"gps_rate_hz must divide the loop rate ({design.loop_rate_hz} Hz) into whole ticks; got {gps_rate_hz}"
        )
    D = int(p.accel_decimation)
    if P_ticks % D:
        raise ValueError(
            f"EstimatorParams.accel_decimation ({D}) must divide the ticks per GPS fix ({P_ticks})"
        )
    U0 = airframe.U0_mps
    Ad, Bd = _internal_model(design)

    H_gyro = np.zeros((2, NX))
    H_gyro[0, _I["p"]] = H_gyro[0, _I["b_p"]] = 1.0
    H_gyro[1, _I["q"]] = H_gyro[1, _I["b_q"]] = 1.0
    H_accel = np.zeros((2, NX))
    H_accel[0, _I["theta"]] = 1.0
    H_accel[1, _I["phi"]] = 1.0
    H_accel[1, _I["r"]] = -U0 / GRAVITY_MPS2  # a_y = V r_hat: phi_acc = phi + U0/g (r_hat - r)
    H_imu = np.vstack([H_gyro, H_accel])
    R_gyro = np.eye(2) * p.sigma_gyro_rps**2
    R_imu = scipy.linalg.block_diag(R_gyro, np.diag([p.sigma_accel_theta_rad**2, p.sigma_accel_phi_rad**2]))
    H_gps = np.zeros((2, NX))
    H_gps[0, _I["u"]] = 1.0
    H_gps[1, _I["psi"]] = 1.0
    H_gps[1, _I["v"]] = 1.0 / U0
    R_gps = np.diag([p.sigma_gps_speed_mps**2, p.sigma_gps_course_rad**2])

    q = np.zeros(NX)
    q[[_I["u"], _I["w"], _I["v"]]] = p.accel_noise_mps2**2
    q[[_I["p"], _I["q"], _I["r"]]] = p.angular_accel_noise_rps2**2
    q[[_I["theta"], _I["phi"], _I["psi"]]] = p.kinematic_noise_rps**2
    q[[_I["b_p"], _I["b_q"]]] = p.gyro_bias_walk_rps**2
    Qd = np.diag(q * dt)

    def update(Pm, H, R):
        S = H @ Pm @ H.T + R
        L = np.linalg.solve(S, H @ Pm).T
        IKH = np.eye(NX) - L @ H
        return IKH @ Pm @ IKH.T + L @ R @ L.T, L

    Pc = np.eye(NX)
    L_gyro = np.zeros((P_ticks, NX, 2))
    L_imu = np.zeros((P_ticks // D, NX, 4))
    L_gps = np.zeros((NX, 2))
    P_post = Pc
    for _ in range(p.riccati_periods):
        prev = L_gps.copy()
        for j in range(P_ticks):
            Pm = Ad @ Pc @ Ad.T + Qd
            if j % D == 0:
                Pc, L_imu[j // D] = update(Pm, H_imu, R_imu)
            else:
                Pc, L_gyro[j] = update(Pm, H_gyro, R_gyro)
            if j == 0:
                Pc, L_gps = update(Pc, H_gps, R_gps)
                P_post = Pc.copy()
        if np.max(np.abs(L_gps - prev)) < 1e-13:
            break
    out = ObserverDesign(
        dt_s=dt,
        period_ticks=P_ticks,
        accel_decimation=D,
        Ad=Ad,
        Bd=Bd,
        H_gyro=H_gyro,
        H_accel=H_accel,
        H_gps=H_gps,
        L_gyro=L_gyro,
        L_imu=L_imu,
        L_gps=L_gps,
        M_delay=np.zeros((P_ticks, NX, 2)),
        P_post=P_post,
    )
    Phi = np.eye(NX)
    for dd in range(P_ticks):
        if dd > 0:
            H, L = out.phase_gain(dd)
            Phi = (np.eye(NX) - L @ H) @ Ad @ Phi
        out.M_delay[dd] = Phi @ L_gps
    return out


def _headroom(terms: int) -> int:
    return max(1, math.ceil(math.log2(terms)))


def _q_matrix(M: np.ndarray, terms: int) -> tuple[int, np.ndarray]:
    """One Q format for a whole (stack of) matrix, headroom for ``terms``-term sums."""
    f = frac_bits_for(float(np.max(np.abs(M))), headroom_bits=_headroom(terms))
    return f, to_q(M, f)


def _q_columns(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Q format per column of M (its rows are the terms of each sum)."""
    h = _headroom(M.shape[0])
    f = np.array([frac_bits_for(float(np.max(np.abs(M[:, j]))), headroom_bits=h) for j in range(M.shape[1])])
    return f.astype(np.int64), np.stack([to_q(M[:, j], int(f[j])) for j in range(M.shape[1])], axis=1)


def _const_q(x: float) -> tuple[int, int]:
    """A positive constant as (frac bits, int) with 30 significant bits."""
    f = frac_bits_for(abs(x), headroom_bits=1)
    return f, int(to_q(x, f))


@dataclass(frozen=True)
class AttitudeConstants:
    """Integer constants of :func:`accel_attitude_q16` (built from the airframe)."""

    U0_q: int  # Q16 m/s
    W0_q: int  # Q16 m/s, trim body w = U0 tan(theta0) (level trim, alpha0 = theta0)
    theta0_q: int  # Q16 rad
    invg_frac: int
    invg: int  # 1/g in Q(invg_frac)

    @classmethod
    def for_airframe(cls, airframe: Airframe) -> AttitudeConstants:
        f, inv = _const_q(1.0 / GRAVITY_MPS2)
        U0, th0 = airframe.U0_mps, airframe.theta0_rad
        return cls(
            int(to_q(U0, STATE_FRAC)),
            int(to_q(U0 * math.tan(th0), STATE_FRAC)),
            int(to_q(th0, STATE_FRAC)),
            f,
            inv,
        )


def accel_attitude_q16(
    f_q: np.ndarray,
    x_hat: np.ndarray,
    ax_q: np.ndarray,
    c: AttitudeConstants,
    compensate: bool = True,
) -> np.ndarray:
    """(n, 2) [theta_acc (perturbation from theta0), phi_acc], Q16 rad, from the specific force.

    ``f_q`` (n, 3) Q16 m/s^2; ``x_hat`` (n, >= 9) Q16 state in INTERNAL order; ``ax_q`` (n,)
    the GPS along-track acceleration, Q16. Gravity g_b = a - f with
    a = (a_x, 0, 0) + omega x V_body (module docstring); ``compensate=False`` takes a = 0
    (the raw accelerometer attitude, for comparison).
    """
    if compensate:
        U = c.U0_q + x_hat[:, 0]
        p, q, w, v, r = (x_hat[:, i] for i in (4, 5, 6, 7, 8))
        W = c.W0_q + w
        h = 1 << 15
        gx = ax_q + ((q * W - r * v + h) >> 16) - f_q[:, 0]  # a_x + (q W - r v)
        gy = ((r * U - p * W + h) >> 16) - f_q[:, 1]  # r U - p W: centripetal V r
        gz = ((p * v - q * U + h) >> 16) - f_q[:, 2]  # p v - q U
    else:
        gx, gy, gz = -f_q[:, 0], -f_q[:, 1], -f_q[:, 2]
    phi = atan2_q16(gy, gz)
    s = (-gx * c.invg + (1 << (c.invg_frac - 1))) >> c.invg_frac  # sin(theta) = -g_x / g, Q16
    theta = asin_q16(s) - c.theta0_q
    return np.stack((theta, phi), axis=1)


@njit(cache=True)
def _imu_kernel(
    counts,
    xe,
    Mpred,
    pred_frac,
    zero,
    kg,
    gyro_frac,
    L,
    gain_frac,
    full,
    acc_sum,
    acc_cnt,
    ka,
    accel_frac,
    U0_q,
    W0_q,
    th0_q,
    invg,
    invg_frac,
    ax,
    att,
    x_out,
):
    """Steps 1-3 of the module docstring for n vehicles in one compiled pass; the same integer
    operations, in the same order, as :meth:`FixedPointEstimator.step_reference`."""
    n = counts.shape[0]
    nx = x_out.shape[1]
    nin = xe.shape[1]
    xm = np.empty((n, nx), dtype=np.int64)
    nu = np.empty((n, 4), dtype=np.int64)
    hg = np.int64(1) << (gyro_frac - 1)
    for i in range(n):
        for j in range(nx):
            acc = np.int64(0)
            for k in range(nin):
                acc += xe[i, k] * Mpred[k, j]
            xm[i, j] = (acc + (np.int64(1) << (pred_frac[j] - 1))) >> pred_frac[j]
        for a in range(2):
            z = (((counts[i, a] << 16) - zero[i, a]) * kg + hg) >> gyro_frac
            nu[i, a] = z - xm[i, 4 + a] - xm[i, 9 + a]
        for a in range(3):
            acc_sum[i, a] += counts[i, 2 + a]
    m = 2
    if full:
        m = 4
        ha = np.int64(1) << (accel_frac - 1)
        gx = np.empty(n, dtype=np.int64)
        gy = np.empty(n, dtype=np.int64)
        gz = np.empty(n, dtype=np.int64)
        for i in range(n):
            f0 = ((((acc_sum[i, 0] << 16) // acc_cnt) - zero[i, 2]) * ka + ha) >> accel_frac
            f1 = ((((acc_sum[i, 1] << 16) // acc_cnt) - zero[i, 3]) * ka + ha) >> accel_frac
            f2 = ((((acc_sum[i, 2] << 16) // acc_cnt) - zero[i, 4]) * ka + ha) >> accel_frac
            U = U0_q + xm[i, 0]
            W = W0_q + xm[i, 6]
            p, q, v, r = xm[i, 4], xm[i, 5], xm[i, 7], xm[i, 8]
            gx[i] = ax[i] + ((q * W - r * v + (1 << 15)) >> 16) - f0
            gy[i] = ((r * U - p * W + (1 << 15)) >> 16) - f1
            gz[i] = ((p * v - q * U + (1 << 15)) >> 16) - f2
            acc_sum[i, 0] = 0
            acc_sum[i, 1] = 0
            acc_sum[i, 2] = 0
        phi = atan2_q16_nb(gy, gz)
        sn = (-gx * invg + (np.int64(1) << (invg_frac - 1))) >> invg_frac
        theta = asin_q16_nb(sn) - th0_q
        for i in range(n):
            att[i, 0] = theta[i]
            att[i, 1] = phi[i]
            nu[i, 2] = theta[i] - xm[i, 1]
            nu[i, 3] = phi[i] - xm[i, 2]
    hl = np.int64(1) << (gain_frac - 1)
    for i in range(n):
        for j in range(nx):
            acc = np.int64(0)
            for k in range(m):
                acc += nu[i, k] * L[k, j]
            v = xm[i, j] + ((acc + hl) >> gain_frac)
            x_out[i, j] = min(max(v, INT32_MIN), INT32_MAX)


class FixedPointEstimator:
    """The observer of the module docstring for n vehicles, on integers.

    Per loop tick: ``x_q = est.step(adc_counts, fix_or_None, now_s)`` (Q16, (n, 9) in
    ``SERVO_STATES`` order, a new array), then ``est.set_applied(u_q16)`` with what the PWM
    commands over the coming tick. ``adc_counts`` is (n, 5) int in ``imu.CHANNELS`` order.
    """

    def __init__(
        self,
        design: ServoDesign,
        airframe: Airframe,
        n: int,
        imu: ImuParams | None = None,
        adc: AdcParams | None = None,
        gps_rate_hz: float = GpsParams.rate_hz,
        params: EstimatorParams | None = None,
        use_kernel: bool = True,
    ) -> None:
        self.params = p = params or EstimatorParams()
        self.use_kernel = use_kernel
        self.imu_params = imu = imu or ImuParams()
        self.adc_params = adc = adc or AdcParams()
        self.n = n
        self.airframe = airframe
        self.observer = ob = design_observer(design, airframe, gps_rate_hz, p)
        self.dt_s = design.dt_s
        self.P = ob.period_ticks
        self.D = ob.accel_decimation

        # prediction: [x(11), u(4)] @ [Ad^T; Bd^T], one Q per output column (15 terms)
        self.pred_frac, self._Mpred = _q_columns(np.vstack([ob.Ad.T, ob.Bd.T]))
        self._hp = np.int64(1) << (self.pred_frac - 1)
        self.gyro_gain_frac, self._Lg = _q_matrix(np.transpose(ob.L_gyro, (0, 2, 1)), 2)
        self.imu_gain_frac, self._Li = _q_matrix(np.transpose(ob.L_imu, (0, 2, 1)), 4)
        self.gps_gain_frac, self._Md = _q_matrix(np.transpose(ob.M_delay, (0, 2, 1)), 2)
        self._hg = 1 << (self.gyro_gain_frac - 1)
        self._hi = 1 << (self.imu_gain_frac - 1)
        self._hm = 1 << (self.gps_gain_frac - 1)

        # sensor scale factors (nominal, what the firmware knows), counts -> Q16 SI
        sens = imu.nominal_sensitivity()
        self._gyro_frac, self._kg = _const_q(adc.lsb_v / sens[0])  # rad/s per count
        self._accel_frac, self._ka = _const_q(adc.lsb_v / sens[2])  # m/s^2 per count
        self.zero_c16 = np.zeros((n, 5), dtype=np.int64)  # channel zeros in 1/65536 counts
        for i in range(5):
            self.zero_c16[:, i] = int(round(imu.nominal_zero_v()[i] / adc.lsb_v * 2**16))

        self.att_const = AttitudeConstants.for_airframe(airframe)
        self._U0_q = self.att_const.U0_q
        self._invU0_frac, self._invU0 = _const_q(1.0 / airframe.U0_mps)
        self._ckn_frac, self._ckn = _const_q(KNOT_MPS / 100.0)  # m/s per 0.01 kn
        self._cdeg_frac, self._cdeg = _const_q(math.pi / 18000.0)  # rad per 0.01 deg
        self._rate_q = int(to_q(design.loop_rate_hz, STATE_FRAC))  # 1/dt in Q16
        self._min_speed_q = int(to_q(p.gps_course_min_speed_mps, STATE_FRAC))
        self._ax_shift = int(round(-math.log2(p.gps_accel_smoothing)))

        self.xe = np.zeros((n, NX + NU), dtype=np.int64)  # [x | applied u], Q16
        self._ring = np.zeros((self.P, n, NX), dtype=np.int64)
        self.tick = 0
        self._v_last = 0  # tick of the last fix's time of validity (phase reference)
        self._acc_sum = np.zeros((n, 3), dtype=np.int64)
        self._acc_cnt = 0
        self.ax_gps_q = np.zeros(n, dtype=np.int64)  # along-track acceleration from GPS, Q16
        self._last_speed_q: np.ndarray | None = None
        self._last_fix_tick = 0
        self.last_accel_attitude_q = np.zeros((n, 2), dtype=np.int64)  # [theta_acc, phi_acc]
        self.gps_used = 0
        self.gps_dropped_late = 0
        self.accel_updates = 0

    # -- set-up -------------------------------------------------------------------------
    def calibrate(self, counts_sum: np.ndarray, samples: int, reference_si: np.ndarray) -> None:
        """Channel zeros from ``samples`` summed counts taken while the channels read
        ``reference_si`` (n, 5) (rad/s, m/s^2). Sets ``zero_c16`` (1/65536 counts)."""
        if samples < 1:
            raise ValueError(f"calibrate: samples must be >= 1; got {samples}")
        mean_c16 = (np.asarray(counts_sum, dtype=np.int64) << 16) // samples
        scale = np.array([self.adc_params.lsb_v / s for s in self.imu_params.nominal_sensitivity()])
        self.zero_c16 = mean_c16 - np.floor(np.asarray(reference_si) / scale * 2**16 + 0.5).astype(np.int64)

    def reset(self, x_iface: np.ndarray) -> None:
        """Start at the (n, 9) perturbation state (interface order), biases zero, trim input."""
        x = np.zeros((self.n, NX), dtype=np.int64)
        x[:, :9] = to_q(np.asarray(x_iface, dtype=float)[:, IFACE_TO_INTERNAL], STATE_FRAC)
        x[:, _I["psi"]] = wrap_pi_q16(x[:, _I["psi"]])
        self.xe[:] = 0
        self.xe[:, :NX] = x
        self._ring[:] = x
        self.tick = 0
        self._v_last = 0
        self._acc_sum[:] = 0
        self._acc_cnt = 0
        self.ax_gps_q[:] = 0
        self._last_speed_q = None

    def set_applied(self, u_q16: np.ndarray) -> None:
        """The inputs held over the coming tick, Q16 [de, dt, da, dr] (from the PWM counts)."""
        self.xe[:, NX:] = u_q16

    # -- runtime ------------------------------------------------------------------------
    def gyro_q16(self, counts: np.ndarray) -> np.ndarray:
        """(n, 2) [p, q] Q16 rad/s from (n, 5) counts, calibrated zero, nominal scale."""
        return (
            ((counts[:, 0:2] << 16) - self.zero_c16[:, 0:2]) * self._kg + (1 << (self._gyro_frac - 1))
        ) >> self._gyro_frac

    def accel_q16(self, mean_c16: np.ndarray) -> np.ndarray:
        """(n, 3) specific force Q16 m/s^2 from mean accelerometer counts in 1/65536 counts."""
        return (
            (mean_c16 - self.zero_c16[:, 2:5]) * self._ka + (1 << (self._accel_frac - 1))
        ) >> self._accel_frac

    def step(self, counts: np.ndarray, fix: GpsFix | None, now_s: float) -> np.ndarray:
        """One loop tick; returns the (n, 9) Q16 state in SERVO_STATES order (a new array).

        Runs the compiled :func:`_imu_kernel` (``use_kernel``, default) or the numpy
        :meth:`step_reference`; both give the same integers (tested).
        """
        if not self.use_kernel:
            return self.step_reference(counts, fix, now_s)
        k = self.tick
        phase = (k - self._v_last) % self.P
        full = phase % self.D == 0
        self._acc_cnt += 1
        x = np.empty((self.n, NX), dtype=np.int64)
        c = self.att_const
        _imu_kernel(
            counts,
            self.xe,
            self._Mpred,
            self.pred_frac,
            self.zero_c16,
            self._kg,
            self._gyro_frac,
            self._Li[phase // self.D] if full else self._Lg[phase],
            self.imu_gain_frac if full else self.gyro_gain_frac,
            full,
            self._acc_sum,
            self._acc_cnt,
            self._ka,
            self._accel_frac,
            c.U0_q,
            c.W0_q,
            c.theta0_q,
            c.invg,
            c.invg_frac,
            self.ax_gps_q,
            self.last_accel_attitude_q,
            x,
        )
        if full:
            self._acc_cnt = 0
            self.accel_updates += 1
        return self._finish(x, fix, now_s, k)

    def step_reference(self, counts: np.ndarray, fix: GpsFix | None, now_s: float) -> np.ndarray:
        """The numpy reference implementation of :meth:`step` (module docstring, steps 1-4)."""
        k = self.tick
        phase = (k - self._v_last) % self.P
        xm = (self.xe @ self._Mpred + self._hp) >> self.pred_frac  # predict
        nu_g = self.gyro_q16(counts) - xm[:, 4:6] - xm[:, 9:11]
        self._acc_sum += counts[:, 2:5]
        self._acc_cnt += 1
        if phase % self.D == 0:
            f = self.accel_q16((self._acc_sum << 16) // self._acc_cnt)
            self._acc_sum[:] = 0
            self._acc_cnt = 0
            self.accel_updates += 1
            att = accel_attitude_q16(f, xm, self.ax_gps_q, self.att_const)
            self.last_accel_attitude_q = att
            nu = np.concatenate((nu_g, att - xm[:, 1:3]), axis=1)
            x = sat32(xm + ((nu @ self._Li[phase // self.D] + self._hi) >> self.imu_gain_frac))
        else:
            x = sat32(xm + ((nu_g @ self._Lg[phase] + self._hg) >> self.gyro_gain_frac))
        return self._finish(x, fix, now_s, k)

    def _finish(self, x: np.ndarray, fix: GpsFix | None, now_s: float, k: int) -> np.ndarray:
        if fix is not None:
            x = self._gps_update(x, fix, now_s, k)
        self._ring[k % self.P] = x
        self.xe[:, :NX] = x
        self.tick = k + 1
        return x[:, :9]

    def _gps_update(self, x: np.ndarray, fix: GpsFix, now_s: float, k: int) -> np.ndarray:
        d = int(round((now_s - fix.time_s) / self.dt_s))
        if d < 0 or d >= self.P:
            self.gps_dropped_late += 1
            return x
        v_tick = k - d
        xb = x if d == 0 else self._ring[v_tick % self.P]
        # the NMEA fields as the firmware parses them: integers of 0.01 kn and 0.01 deg
        speed_ckn = np.floor(fix.ground_speed_mps / KNOT_MPS * 100.0 + 0.5).astype(np.int64)
        course_cdeg = np.floor(np.degrees(fix.course_rad) * 100.0 + 0.5).astype(np.int64)
        speed = (speed_ckn * self._ckn + (1 << (self._ckn_frac - 17))) >> (self._ckn_frac - 16)
        chi = wrap_pi_q16(
            (course_cdeg * self._cdeg + (1 << (self._cdeg_frac - 17))) >> (self._cdeg_frac - 16)
        )
        u_meas = speed - self._U0_q
        beta = (xb[:, 7] * self._invU0 + (1 << (self._invU0_frac - 1))) >> self._invU0_frac
        nu_c = wrap_pi_q16(chi - xb[:, 3] - beta)
        nu_c = np.where(speed >= self._min_speed_q, nu_c, 0)
        nu = np.stack((u_meas - xb[:, 0], nu_c), axis=1)
        x = sat32(x + ((nu @ self._Md[d] + self._hm) >> self.gps_gain_frac))
        x[:, 3] = wrap_pi_q16(x[:, 3])
        if d > 1:  # the buffered estimates after the time of validity get the same correction
            idx = (v_tick + np.arange(1, d)) % self.P
            corr = (np.matmul(nu, self._Md[1:d]) + self._hm) >> self.gps_gain_frac  # (d-1, n, 11)
            self._ring[idx] = sat32(self._ring[idx] + corr)
        # along-track acceleration from successive fixes' speeds (smoothed)
        if self._last_speed_q is not None and v_tick > self._last_fix_tick:
            a_raw = ((speed - self._last_speed_q) * self._rate_q) // (v_tick - self._last_fix_tick) >> 16
            self.ax_gps_q = self.ax_gps_q + ((a_raw - self.ax_gps_q) >> self._ax_shift)
        self._last_speed_q = speed
        self._last_fix_tick = v_tick
        self._v_last = v_tick
        self.gps_used += 1
        return x

    # -- views --------------------------------------------------------------------------
    @property
    def state_q(self) -> np.ndarray:
        """(n, 11) Q16 internal state (copy)."""
        return self.xe[:, :NX].copy()

    @property
    def estimate(self) -> np.ndarray:
        """(n, 9) float estimate in interface order [u, w, q, theta, v, p, r, phi, psi]."""
        return self.xe[:, INTERNAL_TO_IFACE] * (1.0 / 2**STATE_FRAC)

    @property
    def gyro_bias(self) -> np.ndarray:
        """(n, 2) estimated gyro biases [b_p, b_q] in rad/s."""
        return self.xe[:, 9:11] * (1.0 / 2**STATE_FRAC)
