"""The "ardupilot" command profile's SET_ATTITUDE_TARGET as the station writes it."""

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs.ground_setpoints import ardupilot_setpoint
from link import wire


@pytest.mark.parametrize("psi_deg", [0.0, 90.0, -135.0, 179.0])
def test_ardupilot_setpoint_sends_neutral_rudder_whatever_the_heading(psi_deg):
    """ArduPlane's GUIDED flies the quaternion's yaw as its rudder (calc_nav_yaw_coordinated:
    forced_rpy_cd.z is the rudder demand) and TYPEMASK_ARDUPILOT does not stop it reading it:
    the station's frame must carry yaw 0 and the roll and pitch as asked."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = ardupilot_setpoint(mav, 3, 12.0, math.radians(20.0), math.radians(-3.0), math.radians(psi_deg))
    assert wire.ardupilot_axes(msg.type_mask).yaw  # ArduPlane reads it: so it must be neutral
    phi, theta, psi = wire.quaternion_to_euler(msg.q)
    rudder_cd = math.degrees(psi) * 100.0  # ArduPlane: degrees(q.get_euler_yaw()) * 100
    assert abs(rudder_cd) < 1e-3
    assert phi == pytest.approx(math.radians(20.0)) and theta == pytest.approx(math.radians(-3.0))
