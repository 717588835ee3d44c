"""Both channels' Davison servos (Eqs. 11-16) as one block-diagonal servo, for the fixed-point loop.

The SH7145F runs the longitudinal and lateral servos as one update: the two designs of
``servo_design.py`` stacked block-diagonally (the zero blocks change nothing), with the nine
states in the estimator's internal order (``estimator_fixed.SERVO_STATES``, so every read of
the estimate is a slice), the outputs ``SERVO_OUTPUTS`` = [u, theta, phi, psi] and the inputs
``airframe.SURFACES``. The heading output and state are angles, wrapped to (-pi, pi] (ERRATA
"Heading error").

A shared component of the two fixed-point autopilots (``autopilot_fixed_servo``,
``autopilot_avionics``): each imports it from here, neither from the other.
"""

from __future__ import annotations

import numpy as np

from firmware_model.firmware.estimator_fixed import IFACE_TO_INTERNAL, SERVO_STATES
from firmware_model.firmware.fixed_point import STATE_FRAC
from firmware_model.firmware.servo_design import ChannelServo, ServoDesign
from firmware_model.firmware.servo_fixed import FixedPointServo
from firmware_model.world.airframe import SURFACES, Airframe, LinearChannel, block_diag

SERVO_OUTPUTS = ("u", "theta", "phi", "psi")  # = ref columns [U - U0, theta, phi, psi]
WRAP_OUTPUTS = tuple(name == "psi" for name in SERVO_OUTPUTS)
WRAP_STATES = tuple(name == "psi" for name in SERVO_STATES)


def stacked_servo(design: ServoDesign) -> ChannelServo:
    """Both channels' discrete servos as one block-diagonal ChannelServo, states in
    ``SERVO_STATES`` order, outputs ``SERVO_OUTPUTS``, inputs ``SURFACES``."""
    lon, lat = design.lon, design.lat
    perm = IFACE_TO_INTERNAL

    def blk(a, b):
        return block_diag(a, b)

    A = blk(lon.channel.A, lat.channel.A)[np.ix_(perm, perm)]
    B = blk(lon.channel.B, lat.channel.B)[perm]
    C = np.zeros((4, 9))
    for row, name in enumerate(SERVO_OUTPUTS):
        C[row, SERVO_STATES.index(name)] = 1.0
    ch = LinearChannel(
        "stacked",
        A,
        B,
        C,
        SERVO_STATES,
        SURFACES,
        SERVO_OUTPUTS,
        np.concatenate([lon.channel.u_min, lat.channel.u_min]),
        np.concatenate([lon.channel.u_max, lat.channel.u_max]),
    )
    return ChannelServo(
        channel=ch,
        dt_s=lon.dt_s,
        poles_s=np.concatenate([lon.poles_s, lat.poles_s]),
        K1=blk(lon.K1, lat.K1)[:, perm],
        K2=blk(lon.K2, lat.K2),
        Ad=blk(lon.Ad, lat.Ad)[np.ix_(perm, perm)],
        Bd=blk(lon.Bd, lat.Bd)[perm],
        K1_continuous=blk(lon.K1_continuous, lat.K1_continuous)[:, perm],
        K2_continuous=blk(lon.K2_continuous, lat.K2_continuous),
    )


def stacked_fixed_servo(design: ServoDesign, n: int) -> FixedPointServo:
    """The stacked servo on integers for n vehicles, with the heading wraps."""
    return FixedPointServo(stacked_servo(design), n, wrap_outputs=WRAP_OUTPUTS, wrap_states=WRAP_STATES)


def ref_bias_q16(airframe: Airframe) -> np.ndarray:
    """The offset that turns a shaped reference [U, theta, phi, psi] (SI) into the servo's Q16
    outputs [U - U0, theta, phi, psi] by ``floor(ref * 2**16 + bias)`` (round to nearest)."""
    return np.array([0.5 - airframe.U0_mps * 2**STATE_FRAC, 0.5, 0.5, 0.5])
