"""The wire contract's command profiles (link/wire/, "Command profiles"): ArduPlane's type_mask
reading bit by bit, the throttle meaning of thrust, and DO_CHANGE_SPEED's params."""

import math

import pytest

from link import wire


def arduplane(type_mask: int) -> tuple[bool, bool, bool, bool]:
    """ArduPlane's GCS_MAVLINK_Plane::handle_set_attitude_target, transcribed independently."""
    m = type_mask ^ 0xFF
    att = m & 0b10000111
    return (
        bool(att & 0b10000001) or att == 0b10000000,
        bool(att & 0b10000010) or att == 0b10000000,
        bool(att & 0b10000100) or att == 0b10000000,
        bool(m & 0b01000000),
    )


@pytest.mark.parametrize("mask", range(256))
def test_ardupilot_axes_match_arduplane_for_every_mask(mask):
    a = wire.ardupilot_axes(mask)
    assert (a.roll, a.pitch, a.yaw, a.throttle) == arduplane(mask)


def test_named_masks():
    a = wire.ardupilot_axes(wire.TYPEMASK_ARDUPILOT)  # 71: what the ground sends
    assert (a.roll, a.pitch, a.yaw, a.throttle) == (True, True, True, False)
    a = wire.ardupilot_axes(wire.TYPEMASK_BODY_RATES_IGNORE)  # 7: MAVSDK's: throttle taken
    assert a.throttle and a.roll
    a = wire.ardupilot_axes(wire.TYPEMASK_ATTITUDE_IGNORE | 7)  # 135: no angle at all
    assert not (a.roll or a.pitch or a.yaw) and a.throttle
    a = wire.ardupilot_axes(wire.TYPEMASK_ATTITUDE_IGNORE | 0b110)  # attitude ignored, roll rate not
    assert a.roll and not a.pitch and not a.yaw


def test_thrust_is_a_throttle_fraction_clamped():
    assert wire.thrust_to_throttle(0.37) == 0.37
    assert wire.thrust_to_throttle(1.5) == 1.0 and wire.thrust_to_throttle(-0.2) == 0.0
    with pytest.raises(ValueError):
        wire.thrust_to_throttle(math.nan)


def test_change_speed_round_trip():
    params = wire.change_speed_params(13.25)
    assert params[:3] == (0.0, 13.25, -1.0) and len(params) == 7
    assert wire.decode_change_speed(params) == (wire.SPEED_TYPE_AIRSPEED, 13.25, -1.0)
    with pytest.raises(ValueError):
        wire.decode_change_speed((0.0, math.inf, -1.0))
    with pytest.raises(ValueError):
        wire.change_speed_params(math.nan)
    assert (
        wire.COMMAND_PROFILES == ("paper", "ardupilot", "ardupilot-course") and wire.GUIDED_TIMEOUT_S == 3.0
    )
    assert wire.ARDUPLANE_ONLY_PROFILES == ("ardupilot-course",)
