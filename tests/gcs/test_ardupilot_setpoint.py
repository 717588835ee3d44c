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


def test_speed_ratio_estimate_divides_the_airspeed_sent():
    """ArduPlane flies DO_CHANGE_SPEED as an airspeed and goes 1.068 times faster over the ground
    (SITL at 22 m/s): with speed_ratio_tau_s the station learns the ratio from the reports and
    sends U / ratio, so the ground speed is the U asked for; without it, U unchanged."""
    import numpy as np

    from gcs.ground_vehicle import PositionReport
    from gcs.speed_command import SpeedCommands

    off = SpeedCommands([1], 0.25, 1.0)
    assert off.airspeed_for(0, 20.0, None, 0.0) == 20.0
    sc = SpeedCommands([1], 0.0, 0.0, ratio_tau_s=5.0)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    ack = mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_RESULT_ACCEPTED)
    sent = sc.airspeed_for(0, 20.0, None, 0.0)
    sc.send(0, mav, sent, 0.0)
    sc.vehicles[0].retry.answer(ack)
    t = 0.0
    for _ in range(600):  # 60 s of 10 Hz reports from a plane flying 1.068 x its airspeed
        t += 0.1
        gs = 1.068 * sc.vehicles[0].sent_mps
        rep = PositionReport(t, t, t, np.zeros(3), np.array([gs, 0.0, 0.0]))
        u = sc.airspeed_for(0, 20.0, rep, t)
        if sc.due(0, u, t):
            sc.send(0, mav, u, t)
            sc.vehicles[0].retry.answer(ack)
    assert sc.ratio[0] == pytest.approx(1.068, abs=0.005)
    assert sc.vehicles[0].sent_mps == pytest.approx(20.0 / 1.068, abs=0.1)


def test_roll_only_leaves_pitch_and_rudder_to_arduplane():
    """[guidance] ardupilot_pitch = false: ArduPlane's reading of the mask takes the roll and
    neither the pitch (TECS flies it for the airspeed) nor the yaw (the rudder stays its own)."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = ardupilot_setpoint(mav, 3, 1.0, math.radians(25.0), math.radians(-3.0), 1.0, roll_only=True)
    a = wire.ardupilot_axes(msg.type_mask)
    assert (a.roll, a.pitch, a.yaw, a.throttle) == (True, False, False, False)
    assert msg.type_mask == 198
    assert wire.quaternion_to_euler(msg.q)[0] == pytest.approx(math.radians(25.0))


@pytest.mark.parametrize(
    ("psi_deg", "course_deg"), [(0.0, 0.0), (90.0, 90.0), (-135.0, 225.0), (-1e-13, 0.0), (359.9, 359.9)]
)
def test_the_course_profile_sends_guided_change_heading_as_arduplane_takes_it(psi_deg, course_deg):
    """Profile "ardupilot-course": a COMMAND_INT (ArduPlane takes GUIDED_CHANGE_HEADING only
    as COMMAND_INT, handle_command_int_guided_slew_commands) with the course over ground in
    [0, 360) (it refuses 360 and negatives: MAV_RESULT_DENIED) and the lateral acceleration of
    the bank limit (the bank it may use is atan(param3 / g))."""
    from pymavlink.dialects.v20 import ardupilotmega

    from gcs.ground_setpoints import ardupilot_course_command

    mav = ardupilotmega.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = ardupilot_course_command(mav, 2, math.radians(psi_deg), math.radians(45.0))
    frame = ardupilotmega.MAVLink(None).decode(bytearray(msg.pack(mav)))
    assert frame.get_type() == "COMMAND_INT"
    assert frame.command == ardupilotmega.MAV_CMD_GUIDED_CHANGE_HEADING
    assert (frame.target_system, frame.target_component) == (2, 1)
    assert frame.param1 == ardupilotmega.HEADING_TYPE_COURSE_OVER_GROUND
    assert 0.0 <= frame.param2 < 360.0 and frame.param2 == pytest.approx(course_deg, abs=1e-4)
    assert math.degrees(math.atan(frame.param3 / 9.80665)) == pytest.approx(45.0, abs=1e-4)


def test_the_course_profile_is_refused_for_an_emulated_vehicle(tmp_path):
    """The emulated firmware has no onboard heading hold: a fleet that gives it the profile is a
    fleet error naming the key, never a silent fallback to another profile."""
    from pathlib import Path

    from hil.fleet import FleetError, load_fleet

    root = Path(__file__).resolve().parents[2]
    text = (root / "examples" / "paper-ardupilot.toml").read_text()
    assert 'command_profile = "ardupilot"' in text
    path = tmp_path / "f.toml"
    path.write_text(text.replace('command_profile = "ardupilot"', 'command_profile = "ardupilot-course"'))
    with pytest.raises(
        FleetError, match=r"command_profile: 'ardupilot-course' is flown by ArduPlane's own heading hold"
    ):
        load_fleet(path)


def test_the_course_command_goes_only_when_it_moved_or_is_due_again():
    """ArduPlane holds the last course it took: a new one when it moved past the dead band
    (wrapped: 359.5 -> 0.2 deg is 0.7 deg), or when the refresh is due (a lost one is replaced)."""
    from gcs.ground_setpoints import CourseCommands

    c = CourseCommands(1, deadband_deg=1.0, refresh_s=4.0)
    assert c.due(0, 0.0, 0.0)  # never sent
    c.sent(0, math.radians(359.5), 0.0)
    assert not c.due(0, math.radians(0.2), 2.0)  # 0.7 deg across north
    assert c.due(0, math.radians(1.0), 2.0)  # 1.5 deg
    assert c.due(0, math.radians(359.5), 4.0)  # unchanged, but 4 s on: refreshed
    assert c.count == [1]
