"""Command profiles: what a SET_ATTITUDE_TARGET means to the vehicle ("paper" or "ardupilot"),
or which command carries the heading instead ("ardupilot-course": MAV_CMD_GUIDED_CHANGE_HEADING).

ArduPlane's reading of ``type_mask`` (:func:`ardupilot_axes`), the throttle fraction, and the
DO_CHANGE_SPEED parameters; the sources are cited in the ``link.wire`` package docstring,
"Command profiles".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from link.wire.identity import (
    TYPEMASK_ATTITUDE_IGNORE,
    TYPEMASK_BODY_PITCH_RATE_IGNORE,
    TYPEMASK_BODY_RATES_IGNORE,
    TYPEMASK_BODY_ROLL_RATE_IGNORE,
    TYPEMASK_BODY_YAW_RATE_IGNORE,
    TYPEMASK_THROTTLE_IGNORE,
)

# -- command profiles (module docstring, "Command profiles") -----------------------------------
COMMAND_PROFILES = ("paper", "ardupilot", "ardupilot-course")
#: the profiles only a real ArduPlane flies (the emulated firmware has no onboard heading hold)
ARDUPLANE_ONLY_PROFILES = ("ardupilot-course",)
#: ArduPlane's GUIDED heading hold (``g2.guidedHeading``, GUIDED_P default 5000 cd of bank per
#: rad of course error, ArduPlane/Parameters.h): 50 deg of bank per rad, its turn rate
#: g tan(bank) / V, so near a straight course a heading gain of GUIDED_P g / V (0.47 /s at 18 m/s)
GUIDED_HEADING_P_DEG_PER_RAD = 50.0
# confirmed: the fixed 3000 ms of ModeGuided::update and calc_nav_yaw_coordinated (ArduPlane 4.6,
# 4.7-dev; no GUIDED_TIMEOUT parameter exists there)
GUIDED_TIMEOUT_S = 3.0
#: the "ardupilot" profile's SET_ATTITUDE_TARGET mask: body rates and throttle ignored (7 | 64);
#: ArduPlane then takes roll, pitch and yaw from q (attitude bit clear) and keeps TECS on throttle
TYPEMASK_ARDUPILOT = TYPEMASK_BODY_RATES_IGNORE | TYPEMASK_THROTTLE_IGNORE
#: roll only (attitude, pitch and yaw rate bits, throttle ignored: 198): ArduPlane takes the
#: roll and leaves pitch to TECS (airspeed and the guided altitude) and the rudder to its yaw damper
TYPEMASK_ARDUPILOT_ROLL = (
    TYPEMASK_ATTITUDE_IGNORE
    | TYPEMASK_BODY_PITCH_RATE_IGNORE
    | TYPEMASK_BODY_YAW_RATE_IGNORE
    | TYPEMASK_THROTTLE_IGNORE
)
SPEED_TYPE_AIRSPEED = 0  # MAV_CMD_DO_CHANGE_SPEED param1 (SPEED_TYPE_AIRSPEED)
SPEED_DEFAULT = -2.0  # DO_CHANGE_SPEED param2: back to the default airspeed (Plane::do_change_speed)
_NO_CHANGE = -1.0  # DO_CHANGE_SPEED param3 (throttle): no change


@dataclass(frozen=True)
class ArdupilotAxes:
    """Which parts of a SET_ATTITUDE_TARGET ArduPlane takes (``handle_set_attitude_target``)."""

    roll: bool
    pitch: bool
    yaw: bool  # ArduPlane's rudder demand (calc_nav_yaw_coordinated): the yaw in centidegrees
    throttle: bool


def ardupilot_axes(type_mask: int) -> ArdupilotAxes:
    """ArduPlane's reading of ``type_mask``, bit by bit (GCS_Mavlink.cpp, see the docstring).

    The mask is inverted (only its low byte, the wire's uint8); an angle is taken when the
    attitude bit (128) or that axis's body-rate bit (1 roll, 2 pitch, 4 yaw) is clear; the
    throttle when bit 64 is clear. Bits 8, 16, 32 play no part."""
    taken = (int(type_mask) & 0xFF) ^ 0xFF  # ArduPlane's ``^ 0xFF``: a set bit is a field taken
    attitude = bool(taken & TYPEMASK_ATTITUDE_IGNORE)  # attitude taken: every angle
    return ArdupilotAxes(
        roll=attitude or bool(taken & TYPEMASK_BODY_ROLL_RATE_IGNORE),
        pitch=attitude or bool(taken & TYPEMASK_BODY_PITCH_RATE_IGNORE),
        yaw=attitude or bool(taken & TYPEMASK_BODY_YAW_RATE_IGNORE),
        throttle=bool(taken & TYPEMASK_THROTTLE_IGNORE),
    )


def thrust_to_throttle(thrust: float) -> float:
    """Profile "ardupilot": the throttle fraction 0..1 a ``thrust`` commands (ArduPlane's
    ``forced_throttle = thrust * 100`` percent, its output range 0..100: clamped to 0..1).
    Raises ValueError for NaN."""
    t = float(thrust)
    if math.isnan(t):
        raise ValueError("thrust is NaN")
    return min(max(t, 0.0), 1.0)


def change_speed_params(airspeed_mps: float) -> tuple[float, float, float, float, float, float, float]:
    """COMMAND_LONG params 1-7 of MAV_CMD_DO_CHANGE_SPEED setting the airspeed target."""
    u = float(airspeed_mps)
    if not math.isfinite(u):
        raise ValueError(f"airspeed_mps must be finite; got {airspeed_mps!r}")
    return (float(SPEED_TYPE_AIRSPEED), u, _NO_CHANGE, 0.0, 0.0, 0.0, 0.0)


def decode_change_speed(params: Sequence[float]) -> tuple[int, float, float]:
    """(speed type, speed m/s, throttle %) of DO_CHANGE_SPEED params; ValueError if not finite."""
    speed_type, speed, throttle = (float(params[0]), float(params[1]), float(params[2]))
    if not (math.isfinite(speed_type) and math.isfinite(speed) and math.isfinite(throttle)):
        raise ValueError("DO_CHANGE_SPEED params are not finite")
    return int(speed_type), speed, throttle
