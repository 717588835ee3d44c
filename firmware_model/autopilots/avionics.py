"""The paper's autopilot as the SH7145F runs it: emulated sensors, integer estimator and servo.

One loop tick for n vehicles (paper Fig. 5 / Sec. IV, hardware.md)::

    truth --IDG-300/ADXL330 (imu.py)--> volts --10-bit A/D (adc.py)--> counts
    truth --EB-85A (gps.py, 5 Hz, late)--> fix
    counts, fix --fixed-point observer (estimator_fixed.py)--> x_hat (Q16.16)
    x_hat, shaped ref --fixed-point Davison servo, Eq. 16 (servo_fixed.py)--> u (Q12.20)
    u --16-bit MTU PWM, 1536 steps per surface (servo_fixed.PwmOutput)--> surfaces (SI)

Kind "emulated" of the autopilot seam (``autopilot.py``): ``reset(truth)``,
``step(truth, ref, now_s) -> (surf_cmd, surf)``, ``estimate``, ``latest_fix`` (the position
report, for GLOBAL_POSITION_INT: see "Position report" below) and ``reads_truth = False``; and
``latest_gps_fix`` (the last raw EB-85A fix).

The two channels' servos run as one :class:`servo_fixed.FixedPointServo` on the
block-diagonal stack of the longitudinal and lateral designs (``servo_stacked.py``: Eqs. 11-16
per channel, states in the estimator's internal order so every read is a slice). ``reset`` emulates the ground set-up: the sensor zeros are calibrated from
``AvionicsParams.calibration_samples`` samples against the reset truth as reference, and the
estimator starts aligned on the reset truth (the hand-over of a converged estimate); from then
on truth reaches the firmware only through the sensor models.

Position report (``latest_fix``, what GLOBAL_POSITION_INT and the lockstep station get):
the firmware reports its navigation filter's position (``nav_filter.py``), not the raw fix;
the raw EB-85A fix goes to the estimator unchanged and is kept as ``latest_gps_fix``.

Randomness: the ``rng`` passed in is split into one child generator per model (GPS, IMU, A/D);
the GPS error's fleet-common part draws from none of them but from its own stream of the fleet
seed (``params.gps.common_seed``, ``gps.py``), so that every vehicle of a fleet shares it.

Speed: the integer estimator update and the servo + PWM run as numba-compiled kernels
(``AvionicsParams.use_kernels``), bit-identical to the numpy reference implementations; the
sensor models are numpy. Measured with ``python -m timeit`` (see the report).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from firmware_model.firmware.estimator_fixed import EstimatorParams, FixedPointEstimator
from firmware_model.firmware.fixed_point import OUT_FRAC, STATE_FRAC
from firmware_model.firmware.nav_filter import NavFilter, PositionReportParams
from firmware_model.firmware.perturbation import perturbation_states
from firmware_model.firmware.servo_design import ServoDesign
from firmware_model.firmware.servo_fixed import PwmOutput, PwmParams
from firmware_model.firmware.servo_stacked import ref_bias_q16, stacked_fixed_servo
from firmware_model.sensors.adc import AdcParams, adc_convert, adc_init
from firmware_model.sensors.gps import GpsFix, GpsModel, GpsParams, LocalGeodetic
from firmware_model.sensors.imu import ImuParams, imu_init, imu_sample, stack_truth
from firmware_model.world.airframe import Airframe
from firmware_model.world.truth import TruthState
from link.validate import Check


@dataclass(frozen=True)
class AvionicsParams:
    """Every emulated part's parameters (each documents its own sources)."""

    gps: GpsParams = field(default_factory=GpsParams)
    imu: ImuParams = field(default_factory=ImuParams)
    adc: AdcParams = field(default_factory=AdcParams)
    pwm: PwmParams = field(default_factory=PwmParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    report: PositionReportParams = field(default_factory=PositionReportParams)
    calibration_samples: int = 64  # assumed: ground calibration averages 64 samples per channel
    use_kernels: bool = True  # implementation, not hardware: compiled integer kernels (False:
    # the numpy reference path; both give the same integers)

    def __post_init__(self) -> None:
        Check(self, "AvionicsParams.").integer("calibration_samples", ge=1)


class AvionicsAutopilot:
    """The fixed-point SH7145F loop for n vehicles (module docstring; an ``autopilot.Autopilot``)."""

    reads_truth = False  # truth reaches it only through the sensor models; it makes its own fixes

    def __init__(
        self,
        design: ServoDesign,
        airframe: Airframe,
        n: int,
        rng: np.random.Generator,
        origin_lla: tuple[float, float, float],
        *,
        params: AvionicsParams | None = None,
    ) -> None:
        if n < 1:
            raise ValueError(f"AvionicsAutopilot needs n >= 1; got {n}")
        self.params = p = params or AvionicsParams()
        self.design = design
        self.airframe = airframe
        self.n = n
        self.dt_s = design.dt_s
        rng_gps, rng_imu, rng_adc = rng.spawn(3)
        self._rng_imu, self._rng_adc = rng_imu, rng_adc
        self.gps = GpsModel(p.gps, n, rng_gps, origin_lla, LocalGeodetic(origin_lla))
        self.imu_state = imu_init(p.imu, n, rng_imu)
        self.adc_state = adc_init(p.adc, n, 5, rng_adc)
        self.estimator = FixedPointEstimator(
            design, airframe, n, p.imu, p.adc, p.gps.rate_hz, p.estimator, use_kernel=p.use_kernels
        )
        self.servo = stacked_fixed_servo(design, n)
        self.pwm = PwmOutput(airframe.surface_min, airframe.surface_max, p.pwm)
        self._ref_bias = ref_bias_q16(airframe)  # ref [U, theta, phi, psi] -> Q16 [U - U0, ...]
        self.nav = NavFilter(p.report, airframe, n, design.dt_s, p.gps.rate_hz, self.gps.geo)
        self.latest_fix: GpsFix | None = None  # the report (the nav filter's, or the raw fix)
        self.latest_gps_fix: GpsFix | None = None  # the raw EB-85A fix the estimator used
        self.pwm_counts = np.full((n, 4), self.pwm.c_min, dtype=np.int64)

    # -- interface ----------------------------------------------------------------------
    @property
    def estimate(self) -> np.ndarray:
        """(n, 9) float estimate [u, w, q, theta, v, p, r, phi, psi] the servo used."""
        return self.estimator.estimate

    def reset(self, truth: TruthState) -> None:
        """Ground calibration, estimator aligned on this truth, servo at trim (module docstring)."""
        p = self.params
        total = np.zeros((self.n, 5), dtype=np.int64)
        for _ in range(p.calibration_samples):
            volts = imu_sample(truth, p.imu, self.imu_state, self._rng_imu, self.dt_s)
            total += adc_convert(volts.volts, p.adc, self.adc_state, self._rng_adc)
        self.estimator.calibrate(total, p.calibration_samples, stack_truth(truth))
        self.estimator.reset(perturbation_states(truth, self.airframe))
        x_q = self.estimator.state_q[:, :9]
        self.servo.reset(x_q, x_q[:, :4])
        u0 = np.zeros((self.n, 4), dtype=np.int64)
        self.pwm_counts = self.pwm.counts(u0)
        self.estimator.set_applied(self.pwm.to_q16(self.pwm_counts))
        self.gps.restart(truth.time_s)
        self.nav.reset(truth.pos_ned_m, x_q)
        self.latest_fix = None
        self.latest_gps_fix = None

    def step(self, truth: TruthState, ref: np.ndarray, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One loop tick; see ``autopilot`` for the contract. Returns SI (n, 4) arrays
        [de, dt, da, dr]: the servo's command before saturation, and what the PWM commands."""
        p = self.params
        ref = np.asarray(ref, dtype=np.float64)
        volts = imu_sample(truth, p.imu, self.imu_state, self._rng_imu, self.dt_s)
        counts = adc_convert(volts.volts, p.adc, self.adc_state, self._rng_adc)
        fix = self.gps.poll(truth, now_s)
        x_q = self.estimator.step(counts, fix, now_s)
        if fix is not None:
            self.latest_gps_fix = fix
        if p.report.filtered:
            report = self.nav.step(x_q, fix, now_s)
            if report is not None:
                self.latest_fix = report
        elif fix is not None:
            self.latest_fix = fix
        if p.use_kernels:
            _, c, u16, u_cmd, surf = self.servo.update_with_pwm(x_q, ref, self._ref_bias, self.pwm)
        else:
            ref_q = np.floor(ref * float(2**STATE_FRAC) + self._ref_bias).astype(np.int64)
            u_cmd_q, u_q = self.servo.update(x_q, ref_q)
            c = self.pwm.counts(u_q)
            u16 = self.pwm.to_q16(c)
            u_cmd, surf = u_cmd_q * (1.0 / 2**OUT_FRAC), self.pwm.to_si(c)
        self.pwm_counts = c
        self.estimator.set_applied(u16)
        return u_cmd, surf
