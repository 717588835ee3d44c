"""The bring-up state machine (gcs/bringup.py), fed ArduPlane's messages as pymavlink builds
them: the order of its states, its commands, that it never arms without takeoff, and that the
fleet is ready only together."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.bringup import (
    EKF_NEEDED,
    PLANE_MODE_GUIDED,
    PLANE_MODE_LOITER,
    PLANE_MODE_TAKEOFF,
    PREARM_BIT,
    Bringup,
    BringupParams,
    State,
    VehicleBringup,
)

HOME = (35.0, 139.0, 10.0)


class Plane:
    """An ArduPlane's telemetry as frames from sysid ``sysid``, decoded back as a receiver does."""

    def __init__(self, sysid):
        self.tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.rx = mavlink.MAVLink(None)
        self.mode, self.armed = 0, False
        self.lla, self.rel = HOME, 0.0

    def _msg(self, m):
        return self.rx.decode(bytearray(m.pack(self.tx)))

    def heartbeat(self):
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        )
        return self._msg(
            self.tx.heartbeat_encode(
                mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, 4
            )
        )

    def nav(self, fix=3, flags=EKF_NEEDED, prearm=True):
        """Pre-arm health, EKF, GPS, position: each condition is checked as it arrives."""
        health = PREARM_BIT if prearm else 0
        return [
            self._msg(
                self.tx.sys_status_encode(PREARM_BIT, PREARM_BIT, health, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
            ),
            self._msg(self.tx.ekf_status_report_encode(flags, 0, 0, 0, 0, 0)),
            self._msg(self.tx.gps_raw_int_encode(0, fix, 0, 0, 0, 0, 0, 0, 0, 10)),
            self.position(),
        ]

    def position(self):
        lat, lon, alt = self.lla
        return self._msg(
            self.tx.global_position_int_encode(
                0, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), round(self.rel * 1e3), 2000, 0, 0, 0
            )
        )


def station():
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def feed(b, msgs, t):
    for m in msgs:
        b.on_message(m, t)


def commands_of(out, sysid):
    return [
        (m.get_type(), getattr(m, "command", None), getattr(m, "param1", None), getattr(m, "param2", None))
        for m in out.get(sysid, [])
    ]


def test_takeoff_path_in_order_with_its_commands():
    plane = Plane(1)
    hold = (35.005, 139.0, 70.0)
    b = Bringup(
        [VehicleBringup("A", 1, hold)],
        BringupParams(takeoff=True, takeoff_alt_m=60.0, simstate=True),
        station(),
    )
    v = b.vehicles[1]
    assert b.commands(0.0) == {} and v.state is State.HEARD  # nothing before the heartbeat
    feed(b, [plane.heartbeat()], 0.1)
    assert v.state is State.NAV
    asked = commands_of(b.commands(0.2), 1)
    ids = {int(p1) for kind, cmd, p1, _ in asked if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert ids == {33, 24, 193, 1, 108}  # position, GPS, EKF, SYS_STATUS, SIM_STATE (the truth)
    rate = next(p2 for kind, cmd, p1, p2 in asked if p1 == 33)
    assert rate == pytest.approx(1e6 / 10.0)
    feed(b, plane.nav(fix=2), 1.0)
    assert v.state is State.NAV  # a 2-D fix is not enough
    feed(b, plane.nav(flags=EKF_NEEDED | mavlink.EKF_UNINITIALIZED), 1.5)
    assert v.state is State.NAV
    feed(b, plane.nav(prearm=False), 1.7)
    assert v.state is State.NAV
    feed(b, plane.nav(), 2.0)
    assert v.state is State.TAKEOFF_MODE
    assert commands_of(b.commands(2.1), 1) == [
        ("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE, 1.0, PLANE_MODE_TAKEOFF)
    ]
    assert b.commands(2.5) == {}  # re-sent only after retry_s
    assert commands_of(b.commands(4.2), 1)[0][1] == mavlink.MAV_CMD_DO_SET_MODE
    plane.mode = PLANE_MODE_TAKEOFF
    feed(b, [plane.heartbeat()], 5.0)
    assert v.state is State.ARM
    assert commands_of(b.commands(5.1), 1) == [
        ("COMMAND_LONG", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
    ]
    plane.armed = True
    feed(b, [plane.heartbeat()], 6.0)
    assert v.state is State.CLIMB and b.commands(6.1) == {}
    plane.rel, plane.lla = 50.0, (HOME[0], HOME[1], HOME[2] + 50.0)
    feed(b, [plane.position()], 20.0)
    assert v.state is State.CLIMB  # 50 m < 60 - 8
    plane.rel, plane.lla = 55.0, (HOME[0], HOME[1], HOME[2] + 55.0)
    feed(b, [plane.position()], 25.0)
    assert v.state is State.HOLD
    assert commands_of(b.commands(25.1), 1) == [
        ("COMMAND_LONG", mavlink.MAV_CMD_DO_SET_MODE, 1.0, PLANE_MODE_GUIDED)
    ]
    plane.mode = PLANE_MODE_GUIDED
    feed(b, [plane.heartbeat()], 26.0)
    (repos,) = b.commands(27.5)[1]
    assert repos.get_type() == "COMMAND_INT" and repos.command == mavlink.MAV_CMD_DO_REPOSITION
    assert (repos.x, repos.y, repos.z) == (350050000, 1390000000, 70.0)
    assert not b.ready
    plane.lla = (35.0045, 139.0, 66.0)  # 56 m from the hold, 4 m low
    feed(b, [plane.position()], 40.0)
    assert v.state is State.READY and b.ready
    assert [s for _, s in v.history] == ["NAV", "TAKEOFF_MODE", "ARM", "CLIMB", "HOLD", "READY"]
    assert b.engagement() == [plane.lla]


def test_without_takeoff_it_never_arms_and_waits_for_the_users_loiter():
    planes = [Plane(1), Plane(2)]
    b = Bringup([VehicleBringup("A", 1), VehicleBringup("B", 2)], BringupParams(), station())
    sent = []
    for t in (0.0, 3.0, 6.0, 9.0, 12.0):
        for p in planes:
            feed(b, [p.heartbeat(), *p.nav()], t)
        sent += [m for msgs in b.commands(t + 0.1).values() for m in msgs]
    assert all(getattr(m, "command", None) != mavlink.MAV_CMD_COMPONENT_ARM_DISARM for m in sent)
    assert all(getattr(m, "command", None) != mavlink.MAV_CMD_DO_SET_MODE for m in sent)
    assert {v.state for v in b.vehicles.values()} == {State.LOITER_WAIT}
    a, c = planes
    a.armed, a.mode, a.rel = True, PLANE_MODE_LOITER, 80.0
    feed(b, [a.heartbeat(), a.position()], 13.0)
    assert b.vehicles[1].state is State.READY and not b.ready  # together, not one by one
    c.armed, c.mode, c.rel = True, PLANE_MODE_LOITER, 10.0  # too low to be flying
    feed(b, [c.heartbeat(), c.position()], 14.0)
    assert not b.ready
    c.rel = 90.0
    feed(b, [c.position()], 15.0)
    assert b.ready


def test_other_senders_are_ignored_and_takeoff_needs_hold_points():
    b = Bringup([VehicleBringup("A", 1)], BringupParams(), station())
    feed(b, [Plane(7).heartbeat()], 0.0)
    gcs = mavlink.MAVLink(None, srcSystem=1, srcComponent=190)  # a companion on the same sysid
    rx = mavlink.MAVLink(None)
    feed(b, [rx.decode(bytearray(gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs)))], 0.0)
    assert b.vehicles[1].state is State.HEARD
    with pytest.raises(ValueError, match="hold point"):
        Bringup([VehicleBringup("A", 1)], BringupParams(takeoff=True), station())
    assert math.isinf(b.vehicles[1].last_sent_s)


def test_line_up_sends_each_plane_along_the_course_and_waits_for_its_heading():
    plane = Plane(1)
    hold = (35.0, 139.0, 110.0)
    params = BringupParams(takeoff=True, takeoff_alt_m=100.0, course_deg=90.0, line_up_m=5000.0)
    b = Bringup([VehicleBringup("A", 1, hold)], params, station())
    v = b.vehicles[1]
    v.enter(State.HOLD, 0.0)
    plane.mode, plane.armed = PLANE_MODE_GUIDED, True
    plane.lla, plane.rel = (35.0, 139.0, 108.0), 98.0
    feed(b, [plane.heartbeat(), plane.position()], 1.0)  # heading north (vx > 0), at altitude
    (repos,) = b.commands(1.0)[1]
    east = math.radians(repos.y * 1e-7 - 139.0) * 6_378_137.0 * math.cos(math.radians(35.0))
    assert repos.x == 350000000 and east == pytest.approx(5000.0, rel=1e-3)
    feed(b, [plane.position()], 10.0)
    assert v.state is State.HOLD  # north is 90 deg off the course
    east_pos = plane.tx.global_position_int_encode(0, 350000000, 1390000000, 108000, 98000, 0, 2000, 0, 0)
    feed(b, [plane.rx.decode(bytearray(east_pos.pack(plane.tx)))], 11.0)
    assert v.state is State.READY


def test_param_sets_are_sent_until_one_of_their_names_echoes():
    """Through the radio the bench zeroes SERIAL0's streams in NAV: each parameter by its 4.6
    and its 4.7 name, re-sent until a PARAM_VALUE of either echoes the value; not before, no
    engagement."""
    plane = Plane(1)
    sets = ((("SR0_POSITION", "MAV1_POSITION"), 0.0), (("SR0_EXTRA1", "MAV1_EXTRA1"), 0.0))
    b = Bringup([VehicleBringup("A", 1)], BringupParams(param_sets=sets), station())
    v = b.vehicles[1]
    feed(b, [plane.heartbeat()], 0.1)
    sent = [m.param_id for m in b.commands(0.2)[1] if m.get_type() == "PARAM_SET"]
    assert sent == ["SR0_POSITION", "MAV1_POSITION", "SR0_EXTRA1", "MAV1_EXTRA1"]
    feed(b, plane.nav(), 1.0)
    assert v.state is State.NAV  # navigation is good, the parameters are not set yet
    echo = plane._msg(plane.tx.param_value_encode(b"MAV1_POSITION", 0.0, mavlink.MAV_PARAM_TYPE_INT8, 900, 1))
    feed(b, [echo], 1.5)
    wrong = plane._msg(plane.tx.param_value_encode(b"MAV1_EXTRA1", 4.0, mavlink.MAV_PARAM_TYPE_INT8, 900, 2))
    feed(b, [wrong], 1.6)
    assert v.state is State.NAV
    again = [m.param_id for m in b.commands(2.5)[1] if m.get_type() == "PARAM_SET"]
    assert again == ["SR0_EXTRA1", "MAV1_EXTRA1"]  # only what has not echoed
    feed(
        b,
        [plane._msg(plane.tx.param_value_encode(b"SR0_EXTRA1", 0.0, mavlink.MAV_PARAM_TYPE_INT8, 900, 3))],
        3.0,
    )
    assert v.state is State.LOITER_WAIT


def test_the_truth_is_asked_at_its_own_rate_not_the_guidance_rate():
    """Through the radio the guidance runs at 0.5 Hz; SIM_STATE (the truth, off the air) is
    still asked at 10 Hz, or the truth monitor compares samples 2 s apart."""
    plane = Plane(1)
    b = Bringup([VehicleBringup("A", 1, None)], BringupParams(guidance_rate_hz=0.5, simstate=True), station())
    feed(b, [plane.heartbeat()], 0.1)
    asked = {int(p1): p2 for kind, cmd, p1, p2 in commands_of(b.commands(0.2), 1) if cmd == 511}
    assert asked[33] == pytest.approx(1e6 / 0.5) and asked[108] == pytest.approx(1e6 / 10.0)
