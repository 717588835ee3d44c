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
   The accelerometer attitude is weighted lightly on purpose (``estimator_design.py``).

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

Calibration: :meth:`FixedPointEstimator.calibrate` sets each channel's zero (in 1/65536
counts) from the mean of many samples against a reference whose true value is known (the
firmware's ground calibration: gyro at rest, accelerometer against gravity); what remains is
the averaging residual of quantized samples, which the gyro-bias states take up.

The gains are designed offline in float (``estimator_design.py``: the periodic steady-state
Kalman filter of this measurement schedule, the noise levels, the wind caveats); the integer
pieces of steps 1-3 are ``estimator_kernel.py``. This module is the runtime that holds the
state: :class:`FixedPointEstimator`. The names of both are importable from here too.
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.firmware.estimator_design import (
    IFACE_STATES,
    IFACE_TO_INTERNAL,
    INTERNAL_STATES,
    INTERNAL_TO_IFACE,
    NU,
    NX,
    SERVO_STATES,
    EstimatorParams,
    ObserverDesign,
    design_observer,
)
from firmware_model.firmware.estimator_kernel import (
    AttitudeConstants,
    accel_attitude_q16,
    const_q,
    imu_kernel,
    q_columns,
    q_matrix,
)
from firmware_model.firmware.fixed_point import STATE_FRAC, sat32, to_q, wrap_pi_q16
from firmware_model.firmware.servo_design import ServoDesign
from firmware_model.sensors.adc import AdcParams
from firmware_model.sensors.gps import KNOT_MPS, GpsFix, GpsParams
from firmware_model.sensors.imu import ImuParams
from firmware_model.world.airframe import Airframe

__all__ = [
    "IFACE_STATES",
    "INTERNAL_STATES",
    "SERVO_STATES",
    "NX",
    "NU",
    "IFACE_TO_INTERNAL",
    "INTERNAL_TO_IFACE",
    "EstimatorParams",
    "ObserverDesign",
    "design_observer",
    "AttitudeConstants",
    "accel_attitude_q16",
    "FixedPointEstimator",
]

_PSI = INTERNAL_STATES.index("psi")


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
        self.pred_frac, self._Mpred = q_columns(np.vstack([ob.Ad.T, ob.Bd.T]))
        self._hp = np.int64(1) << (self.pred_frac - 1)
        self.gyro_gain_frac, self._Lg = q_matrix(np.transpose(ob.L_gyro, (0, 2, 1)), 2)
        self.imu_gain_frac, self._Li = q_matrix(np.transpose(ob.L_imu, (0, 2, 1)), 4)
        self.gps_gain_frac, self._Md = q_matrix(np.transpose(ob.M_delay, (0, 2, 1)), 2)
        self._hg = 1 << (self.gyro_gain_frac - 1)
        self._hi = 1 << (self.imu_gain_frac - 1)
        self._hm = 1 << (self.gps_gain_frac - 1)

        # sensor scale factors (nominal, what the firmware knows), counts -> Q16 SI
        sens = imu.nominal_sensitivity()
        self._gyro_frac, self._kg = const_q(adc.lsb_v / sens[0])  # rad/s per count
        self._accel_frac, self._ka = const_q(adc.lsb_v / sens[2])  # m/s^2 per count
        self.zero_c16 = np.zeros((n, 5), dtype=np.int64)  # channel zeros in 1/65536 counts
        for i in range(5):
            self.zero_c16[:, i] = int(round(imu.nominal_zero_v()[i] / adc.lsb_v * 2**16))

        self.att_const = AttitudeConstants.for_airframe(airframe)
        self._U0_q = self.att_const.U0_q
        self._invU0_frac, self._invU0 = const_q(1.0 / airframe.U0_mps)
        self._ckn_frac, self._ckn = const_q(KNOT_MPS / 100.0)  # m/s per 0.01 kn
        self._cdeg_frac, self._cdeg = const_q(math.pi / 18000.0)  # rad per 0.01 deg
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
        x[:, _PSI] = wrap_pi_q16(x[:, _PSI])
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

        Runs the compiled :func:`imu_kernel` (``use_kernel``, default) or the numpy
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
        imu_kernel(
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
