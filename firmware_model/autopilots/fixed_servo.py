"""Ideal sensors with the SH7145F's fixed-point servo and PWM: the arithmetic, isolated.

This autopilot sees truth exactly, as ``autopilot_ideal.IdealAutopilot`` does, but runs the
servo the way the SH7145F does (``servo_fixed.FixedPointServo`` on the two channels stacked,
``servo_stacked.py``: Q16.16 states, per-row Q-format gains, Q12.20 outputs, saturating integer
arithmetic) and outputs through the 16-bit timer's PWM quantisation (``servo_fixed.PwmOutput``).
Flying the paper scenario with it and with the float twin measures what fixed point alone
costs (``avionics = "fixed-servo"`` in a fleet file), separately from what the emulated sensors
and estimator cost (``avionics = "emulated"``, ``autopilot_avionics.py``).

Kind "fixed-servo" of the autopilot seam (``autopilot.py``: reset, step -> (surf_cmd, surf),
estimate, latest_fix, reads_truth).
"""

from __future__ import annotations

import numpy as np

from firmware_model.firmware.estimator_fixed import IFACE_TO_INTERNAL
from firmware_model.firmware.fixed_point import STATE_FRAC, to_q
from firmware_model.firmware.perturbation import perturbation_states
from firmware_model.firmware.servo_design import ServoDesign
from firmware_model.firmware.servo_fixed import PwmOutput, PwmParams
from firmware_model.firmware.servo_stacked import ref_bias_q16, stacked_fixed_servo
from firmware_model.world.airframe import Airframe
from firmware_model.world.truth import TruthState


class FixedServoAutopilot:
    """Truth-fed fixed-point servo + PWM for n vehicles (an ``autopilot.Autopilot``)."""

    reads_truth = True  # no GPS of its own: the vehicle publishes ideal fixes of truth
    latest_fix = None

    def __init__(
        self,
        design: ServoDesign,
        airframe: Airframe,
        n: int,
        rng: np.random.Generator | None = None,  # unused: no random model
        origin_lla: tuple[float, float, float] | None = None,  # unused: no GPS
        *,
        pwm: PwmParams | None = None,
    ) -> None:
        self.design, self.airframe, self.n = design, airframe, n
        self.servo = stacked_fixed_servo(design, n)
        self.pwm = PwmOutput(airframe.surface_min, airframe.surface_max, pwm)
        self._ref_bias = ref_bias_q16(airframe)
        self.estimate = np.zeros((n, 9))

    def _state_q(self, truth: TruthState) -> np.ndarray:
        x = perturbation_states(truth, self.airframe)
        self.estimate = x
        return to_q(x[:, IFACE_TO_INTERNAL], STATE_FRAC)  # the servo's state order, Q16.16

    def reset(self, truth: TruthState) -> None:
        x_q = self._state_q(truth)
        self.servo.reset(x_q, x_q[:, :4])

    def step(self, truth: TruthState, ref: np.ndarray, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        x_q = self._state_q(truth)
        _, _, _, u_cmd, surf = self.servo.update_with_pwm(
            x_q, np.asarray(ref, dtype=np.float64), self._ref_bias, self.pwm
        )
        return u_cmd, surf
