"""The design of the SH7145F's state estimator: its states, noise levels and gains (float, offline).

The estimator (``estimator_fixed.py``) is one fixed-gain linear observer on the paper's Eq. 17
model with two gyro-bias states; this module holds everything decided before flight: the state
orders (interface order of Eq. 17, x = [u, w, q, theta | v, p, r, phi, psi], and the internal
order ``INTERNAL_STATES`` the integer runtime uses), the design noise levels
(:class:`EstimatorParams`), and :func:`design_observer`, which turns the servo's ZOH-discrete
Eq. 17 matrices (``ServoDesign``, the model the servo of Eq. 16 was designed on) into the
observer's gains (:class:`ObserverDesign`).

Measurement rows: gyro p + b_p, q + b_q every tick; accelerometer attitude theta and the
effective roll row phi - (U0/g) r every ``accel_decimation``-th tick (the centripetal
compensation uses r_hat: ``estimator_fixed.py``, step 3); GPS speed u and course
psi + v/U0 once per fix.

The gains are those of the *periodic steady-state Kalman filter* of this schedule (IMU every
tick, GPS at phase 0 of each P = loop rate / GPS rate ticks), designed in float offline
(:func:`design_observer`) from the noise levels in :class:`EstimatorParams` and converted to
Q formats; the runtime indexes them by the phase since the last fix's time of validity. The
recursion's results are kept in the design cache (``link/design_cache.py``), keyed
by a hash of the model, noise and schedule matrices, so a vehicle's set-up reads them.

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

from firmware_model.firmware.perturbation import PERTURBATION_STATES
from firmware_model.firmware.servo_design import ServoDesign
from firmware_model.world.airframe import Airframe, block_diag
from link.design_cache import cached_arrays, library_versions, source_digest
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
    Ad9 = block_diag(design.lon.Ad, design.lat.Ad)  # interface order
    Bd9 = block_diag(design.lon.Bd, design.lat.Bd)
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
    R_imu = block_diag(R_gyro, np.diag([p.sigma_accel_theta_rad**2, p.sigma_accel_phi_rad**2]))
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

    def compute() -> dict[str, np.ndarray]:
        return _periodic_gains(
            Ad, H_imu, R_imu, H_gyro, R_gyro, H_gps, R_gps, Qd, P_ticks, D, p.riccati_periods
        )

    key = (Ad, H_imu, R_imu, H_gyro, R_gyro, H_gps, R_gps, Qd, P_ticks, D, p.riccati_periods)
    gains = cached_arrays("observer", (*key, library_versions("numpy"), source_digest(__name__)), compute)
    return ObserverDesign(
        dt_s=dt,
        period_ticks=P_ticks,
        accel_decimation=D,
        Ad=Ad,
        Bd=Bd,
        H_gyro=H_gyro,
        H_accel=H_accel,
        H_gps=H_gps,
        L_gyro=gains["L_gyro"],
        L_imu=gains["L_imu"],
        L_gps=gains["L_gps"],
        M_delay=gains["M_delay"],
        P_post=gains["P_post"],
    )


def _periodic_gains(Ad, H_imu, R_imu, H_gyro, R_gyro, H_gps, R_gps, Qd, P_ticks: int, D: int, periods: int):
    """The periodic Riccati recursion of :func:`design_observer` (float, about 0.15 s): the
    gains at each phase, the GPS gain, the covariance after the fix and the delayed-fix gains."""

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
    for _ in range(periods):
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
    M_delay = np.zeros((P_ticks, NX, 2))
    Phi = np.eye(NX)
    for dd in range(P_ticks):
        if dd > 0:
            if dd % D == 0:
                H, L = H_imu, L_imu[dd // D]
            else:
                H, L = H_gyro, L_gyro[dd]
            Phi = (np.eye(NX) - L @ H) @ Ad @ Phi
        M_delay[dd] = Phi @ L_gps
    return {"L_gyro": L_gyro, "L_imu": L_imu, "L_gps": L_gps, "M_delay": M_delay, "P_post": P_post}
