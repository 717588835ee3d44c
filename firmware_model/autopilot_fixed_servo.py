"""Ideal sensors with the SH7145F's fixed-point servo and PWM: the arithmetic, isolated.

This autopilot sees truth exactly, as ``autopilot_ideal.IdealAutopilot`` does, but runs the
servo the way the SH7145F does (``servo_fixed.FixedPointServo``: Q16.16 states, per-row
Q-format gains, Q12.20 outputs, saturating integer arithmetic) and outputs through the 16-bit
timer's PWM quantisation (``servo_fixed.PwmOutput``). Flying the paper scenario with it and
with the float twin measures what fixed point alone costs (``avionics = "fixed-servo"`` in a
fleet file), separately from what the emulated sensors and estimator cost
(``avionics = "emulated"``, ``autopilot_avionics.py``).

Same interface as ``autopilot_ideal`` (reset, step -> (surf_cmd, surf), estimate).
"""

from __future__ import annotations

import numpy as np

from firmware_model.airframe import Airframe
from firmware_model.autopilot_avionics import SERVO_STATES, stacked_servo, truth_perturbation
from firmware_model.estimator_fixed import IFACE_TO_INTERNAL
from firmware_model.fixed_point import STATE_FRAC, to_q
from firmware_model.servo_design import ServoDesign
from firmware_model.servo_fixed import FixedPointServo, PwmOutput, PwmParams
from firmware_model.truth import TruthState


class FixedServoAutopilot:
    """Truth-fed fixed-point servo + PWM for n vehicles."""

    def __init__(self, design: ServoDesign, airframe: Airframe, n: int, pwm: PwmParams | None = None, **_unused) -> None:
        self.design, self.airframe, self.n = design, airframe, n
        self.servo = FixedPointServo(
            stacked_servo(design), n, wrap_outputs=(False, False, False, True),
            wrap_states=tuple(s == "psi" for s in SERVO_STATES),
        )
        self.pwm = PwmOutput(airframe.surface_min, airframe.surface_max, pwm)
        # ref [U, theta, phi, psi] -> Q16 [U - U0, theta, phi, psi]: floor(ref * 2^16 + bias)
        self._ref_bias = np.array([0.5 - airframe.U0_mps * 2**STATE_FRAC, 0.5, 0.5, 0.5])
        self.estimate = np.zeros((n, 9))
        self.latest_fix = None

    def _state_q(self, truth: TruthState) -> np.ndarray:
        x = truth_perturbation(truth, self.airframe)
        self.estimate = x
        return to_q(x[:, IFACE_TO_INTERNAL], STATE_FRAC)  # the servo's state order, Q16.16

    def reset(self, truth: TruthState) -> None:
        x_q = self._state_q(truth)
        self.servo.reset(x_q, x_q[:, :4])

    def step(self, truth: TruthState, ref: np.ndarray, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        x_q = self._state_q(truth)
        _, _, _, u_cmd, surf = self.servo.update_with_pwm(x_q, np.asarray(ref, dtype=np.float64), self._ref_bias, self.pwm)
        return u_cmd, surf
