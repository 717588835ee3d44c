"""The IMU board: IDG-300 two-axis gyro and ADXL330 three-axis accelerometer, as analog outputs.

Owns the conversion of truth (``truth.py``: body rates and specific force) into the voltages the
SparkFun "IMU 5DOF IDG300/ADXL330" board puts on the SH7145F's A/D pins (``adc.py`` turns them
into counts). Paper Sec. IV / Table 4: the IMU "measures accelerations along 3 axes and angular
rates around 2 axes".

- **IDG-300: X and Y only (roll rate p, pitch rate q). There is no yaw-rate gyro** (confirmed).
  The output is ``zero_v + sensitivity * rate`` (2.0 mV/(deg/s), +-500 deg/s, confirmed), with
  a per-axis, per-vehicle zero-rate output drawn once: N(1.5 V, 0.15 V) (assumed spread; real
  boards show about 1.52 V and 1.14 V, hardware.md).
- **ADXL330: three axes** (x, y, z body; axes assumed mounted along the body axes). Output
  ``zero_v + sensitivity * f / g`` with 300 mV/g, 1.5 V zero-g, about +-3.6 g (confirmed). The
  specific force f = a - g is what an accelerometer senses: at rest, level, f = (0, 0, -g) and
  the z output sits 300 mV below its zero.
- **Bandwidth and noise.** Each output is a first-order low-pass (IDG-300 about 140 Hz,
  confirmed; ADXL330 set by the board's capacitors, f = 5 uF / C: 50 Hz for 0.1 uF, assumed)
  driven by the ideal output plus white noise of the given density (gyro: placeholder,
  unconfirmed; accelerometer 280 / 350 ug/sqrt(Hz), assumed). Discretised at the sample interval
  dt: ``y[k] = a y[k-1] + (1 - a) s[k] + sigma sqrt(1 - a^2) w[k]``, a = exp(-2 pi f_c dt),
  sigma^2 = rho^2 * (pi/2) f_c (the noise-equivalent bandwidth of a first-order filter), so the
  noise is the exact sampled first-order process and the signal sees the filter's lag with the
  input held at its newest value.
- **Range.** The ideal output saturates at the full-scale rate/acceleration (clamped inside
  the 0..supply rails); the noise rides on it (the A/D clips at its reference anyway).

Per-vehicle sensitivities scatter by ``sensitivity_sigma_frac`` (assumed 1 %, the residual after
a bench calibration); the firmware uses the nominal values. Temperature drift and cross-axis
sensitivity are not modelled. Channel order everywhere: ``CHANNELS``.

Sans-IO: :func:`imu_sample` is a pure function of truth, the parameters, the model's small
state (per-vehicle offsets and the filter outputs, :class:`ImuState`) and a seeded Generator.
The white noise is drawn from the Generator in blocks of ``NOISE_BLOCK`` samples (same
distribution, fewer calls: the lockstep fleet samples every vehicle at 100 Hz), and the
per-sample arithmetic runs as a small numba-compiled loop (the same float operations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from firmware_model.world.truth import TruthState
from link.units import GRAVITY_MPS2
from link.validate import Check

CHANNELS = ("gyro_x", "gyro_y", "accel_x", "accel_y", "accel_z")
NOISE_BLOCK = 256  # samples of white noise drawn per Generator call
GYRO_AXES = 2  # IDG-300: p and q only, no yaw rate


@dataclass(frozen=True)
class GyroParams:
    """IDG-300 dual-axis gyro (X = roll rate p, Y = pitch rate q)."""

    sensitivity_v_per_dps: float = 2.0e-3  # confirmed: 2.0 mV/(deg/s) (paper Table 4)
    range_dps: float = 500.0  # confirmed: +-500 deg/s (paper Table 4)
    zero_rate_v: float = 1.5  # confirmed (typical): zero-rate output about 1.5 V
    zero_rate_sigma_v: float = 0.15  # assumed: per-axis spread (boards measured 1.52 V, 1.14 V)
    bandwidth_hz: float = 140.0  # confirmed: about 140 Hz
    noise_density_dps_rthz: float = 0.014  # PLACEHOLDER, not confirmed (InvenSense-class value)
    sensitivity_sigma_frac: float = 0.01  # assumed: residual scale error after calibration


@dataclass(frozen=True)
class AccelParams:
    """ADXL330 three-axis accelerometer."""

    sensitivity_v_per_g: float = 0.300  # confirmed: 300 mV/g (paper Table 4)
    range_g: float = 3.6  # confirmed: about +-3.6 g (paper: -3..3 g)
    zero_g_v: float = 1.5  # confirmed (typical at 3 V; ratiometric, see module docstring)
    zero_g_sigma_v: float = 0.05  # assumed: per-axis zero-g spread
    bandwidth_hz: float = 50.0  # assumed: f = 5 uF / C with C = 0.1 uF on the board
    noise_density_ug_rthz: tuple[float, float, float] = (280.0, 280.0, 350.0)  # assumed (X, Y, Z)
    sensitivity_sigma_frac: float = 0.01  # assumed: residual scale error after calibration


@dataclass(frozen=True)
class ImuParams:
    gyro: GyroParams = field(default_factory=GyroParams)
    accel: AccelParams = field(default_factory=AccelParams)
    supply_v: float = 3.3  # confirmed: the board runs at 3.3 V; outputs clamp to 0..supply

    def __post_init__(self) -> None:
        gyro = Check(self.gyro, "ImuParams.", "gyro.")
        accel = Check(self.accel, "ImuParams.", "accel.")
        gyro.positive("sensitivity_v_per_dps", "range_dps", "bandwidth_hz", finite=False)
        accel.positive("sensitivity_v_per_g", "range_g", "bandwidth_hz", finite=False)
        Check(self, "ImuParams.").positive("supply_v", finite=False)
        gyro.non_negative(
            "zero_rate_sigma_v", "noise_density_dps_rthz", "sensitivity_sigma_frac", finite=False
        )
        accel.non_negative("zero_g_sigma_v", "sensitivity_sigma_frac", finite=False)
        density = self.accel.noise_density_ug_rthz
        accel.rule(
            len(density) == 3 and min(density) >= 0,
            f"noise_density_ug_rthz must be three values >= 0; got {density}",
            "noise_density_ug_rthz",
        )

    # Nominal per-channel constants, in CHANNELS order (what the firmware assumes).
    def nominal_zero_v(self) -> np.ndarray:
        return np.array([self.gyro.zero_rate_v] * 2 + [self.accel.zero_g_v] * 3)

    def nominal_sensitivity(self) -> np.ndarray:
        """Volts per SI unit: V/(rad/s) for the gyro, V/(m/s^2) for the accelerometer."""
        gyro = self.gyro.sensitivity_v_per_dps * 180.0 / math.pi
        accel = self.accel.sensitivity_v_per_g / GRAVITY_MPS2
        return np.array([gyro] * 2 + [accel] * 3)

    def full_scale_si(self) -> np.ndarray:
        """Measurement range per channel in SI units (rad/s, m/s^2)."""
        return np.array([math.radians(self.gyro.range_dps)] * 2 + [self.accel.range_g * GRAVITY_MPS2] * 3)

    def bandwidth_hz(self) -> np.ndarray:
        return np.array([self.gyro.bandwidth_hz] * 2 + [self.accel.bandwidth_hz] * 3)

    def noise_sigma_v(self) -> np.ndarray:
        """Stationary output noise (V, 1 sigma) per channel: rho * sqrt(pi/2 * f_c) * sensitivity."""
        rho_si = np.array(
            [math.radians(self.gyro.noise_density_dps_rthz)] * 2
            + [d * 1e-6 * GRAVITY_MPS2 for d in self.accel.noise_density_ug_rthz]
        )
        return rho_si * np.sqrt(0.5 * math.pi * self.bandwidth_hz()) * self.nominal_sensitivity()


@dataclass
class ImuState:
    """Per-vehicle constants drawn once, and the filter outputs (the last voltages)."""

    zero_v: np.ndarray  # (n, 5) zero-rate / zero-g outputs
    sensitivity: np.ndarray  # (n, 5) V per SI unit
    lo_v: np.ndarray  # (n, 5) lower clamp of the ideal output (full scale or rail)
    hi_v: np.ndarray  # (n, 5) upper clamp
    volts: np.ndarray | None = None  # (n, 5) last output; None until the first sample
    _dt_s: float = float("nan")  # dt the coefficients below were computed for
    _a: np.ndarray = field(default_factory=lambda: np.zeros(5))
    _one_minus_a: np.ndarray = field(default_factory=lambda: np.ones(5))
    _drive_sigma: np.ndarray = field(default_factory=lambda: np.zeros(5))
    _noise: np.ndarray | None = None  # (NOISE_BLOCK, n, 5) standard normals
    _noise_i: int = NOISE_BLOCK


@dataclass
class ImuVolts:
    """One IMU sample for n vehicles. ``gyro_v`` and ``accel_v`` are views into ``volts``."""

    volts: np.ndarray  # (n, 5) in CHANNELS order

    @property
    def gyro_v(self) -> np.ndarray:
        """(n, 2): X (roll rate) and Y (pitch rate). There is no yaw channel."""
        return self.volts[:, :GYRO_AXES]

    @property
    def accel_v(self) -> np.ndarray:
        """(n, 3): x, y, z."""
        return self.volts[:, GYRO_AXES:]


def imu_init(params: ImuParams, n: int, rng: np.random.Generator) -> ImuState:
    """Draw each vehicle's zero offsets and sensitivities (once per board)."""
    if n < 1:
        raise ValueError(f"imu_init needs n >= 1; got {n}")
    zero_sigma = np.array([params.gyro.zero_rate_sigma_v] * 2 + [params.accel.zero_g_sigma_v] * 3)
    sens_sigma = np.array(
        [params.gyro.sensitivity_sigma_frac] * 2 + [params.accel.sensitivity_sigma_frac] * 3
    )
    zero_v = params.nominal_zero_v() + zero_sigma * rng.standard_normal((n, 5))
    sensitivity = params.nominal_sensitivity() * (1.0 + sens_sigma * rng.standard_normal((n, 5)))
    span = params.full_scale_si() * sensitivity
    lo = np.maximum(zero_v - span, 0.0)
    hi = np.minimum(zero_v + span, params.supply_v)
    return ImuState(zero_v=zero_v, sensitivity=sensitivity, lo_v=lo, hi_v=hi)


def _coefficients(params: ImuParams, state: ImuState, dt_s: float) -> None:
    if not dt_s > 0:
        raise ValueError(f"imu_sample: dt_s must be > 0; got {dt_s}")
    a = np.exp(-2.0 * math.pi * params.bandwidth_hz() * dt_s)
    state._a = a
    state._one_minus_a = 1.0 - a
    state._drive_sigma = params.noise_sigma_v() * np.sqrt(1.0 - a * a)
    state._dt_s = dt_s


def stack_truth(truth: TruthState) -> np.ndarray:
    """(n, 5) ideal measurands in CHANNELS order: p, q (rad/s), f_x, f_y, f_z (m/s^2)."""
    return np.concatenate((truth.body_rates_rps[:, :GYRO_AXES], truth.specific_force_body_mps2), axis=1)


@njit(cache=True)
def _sample_kernel(rates, f, sens, zero, lo, hi, a, oma, drive, noise, prev, out):
    """ideal = clip(s * sens + zero, lo, hi); out = prev * a + ideal * (1 - a) + noise * drive."""
    n = out.shape[0]
    for i in range(n):
        for c in range(5):
            s = rates[i, c] if c < 2 else f[i, c - 2]
            ideal = s * sens[i, c] + zero[i, c]
            ideal = min(max(ideal, lo[i, c]), hi[i, c])
            out[i, c] = prev[i, c] * a[c] + ideal * oma[c] + noise[i, c] * drive[c]


def imu_sample(
    truth: TruthState, params: ImuParams, state: ImuState, rng: np.random.Generator, dt_s: float
) -> ImuVolts:
    """Sample the board at ``truth``, ``dt_s`` after the previous sample (see module docstring).

    The yaw rate ``truth.body_rates_rps[:, 2]`` is never read: the board has no yaw gyro.
    """
    if dt_s != state._dt_s:
        _coefficients(params, state, dt_s)
    n = truth.body_rates_rps.shape[0]
    if state._noise_i >= NOISE_BLOCK or state._noise is None or state._noise.shape[1] != n:
        state._noise = rng.standard_normal((NOISE_BLOCK, n, 5))
        state._noise_i = 0
    noise = state._noise[state._noise_i]
    state._noise_i += 1
    if state.volts is None:  # first sample: the filter starts settled, noise stationary
        ideal = stack_truth(truth) * state.sensitivity + state.zero_v
        ideal = np.minimum(np.maximum(ideal, state.lo_v), state.hi_v)
        volts = ideal + noise * params.noise_sigma_v()
    else:
        volts = np.empty((n, 5))
        _sample_kernel(
            truth.body_rates_rps,
            truth.specific_force_body_mps2,
            state.sensitivity,
            state.zero_v,
            state.lo_v,
            state.hi_v,
            state._a,
            state._one_minus_a,
            state._drive_sigma,
            noise,
            state.volts,
            volts,
        )
    state.volts = volts
    return ImuVolts(volts)
