"""The vehicle endpoint (firmware_model/firmware/endpoint.py) at its edges: exact answers and boundaries.

What the mutation triage (docs/mutation.md) found untested: the exact COMMAND_ACK of every command and
its refusals, the parameter protocol (list pacing, read by index / name, set / refuse), the
message intervals and the phase of every stream, the failsafe's exact boundary and its
announcements, the counters of refused input, and what the endpoint reads of its fleet.

Real MAVLink from pymavlink (``link.wire.WireCodec``) to one vehicle of a real ``VehicleBatch``,
or, where an exact fix or a fleet without optional attributes is needed, to a minimal fleet
(``StubFleet``, the attributes ``VehicleEndpoint`` documents). The endpoint is sans-IO, so the
tests call ``receive`` / ``poll`` at chosen times: no sockets, no clock.
"""

from __future__ import annotations

import math
import struct
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_model.firmware.endpoint import (
    ENDPOINT_COUNTERS,
    FLIGHT_SW_VERSION,
    EndpointParams,
    VehicleEndpoint,
)
from firmware_model.firmware.loiter import LoiterTarget, height_hold_pitch, loiter_heading
from firmware_model.firmware.mode import Mode
from firmware_model.firmware.params import PARAMS
from firmware_model.firmware.sys_status import GPS, NAVIGATION, PREARM
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleFix, VehicleParams
from link import wire
from link.signing import LinkSigning
from link.wire import mavlink

SYSID = 7
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ORIGIN = (35.5, 139.25, 40.0)  # an origin with a height, so MSL and relative altitudes differ


# The servo design is the slow part of building a VehicleBatch: made once, when the module is
# imported, so processes forked after collection (the mutation tool's) share it too.
DESIGN = VehicleBatch([InitialCondition()], VehicleParams()).design


@pytest.fixture(scope="module")
def design():
    return DESIGN


def batch(design, n=2, heading_deg=30.0, **vehicle):
    """n vehicles (the endpoint speaks for vehicle 0; the others must stay untouched)."""
    ics = [InitialCondition((0.0, 50.0 * k, -100.0), math.radians(heading_deg)) for k in range(n)]
    return VehicleBatch(ics, VehicleParams(**vehicle), rng=np.random.default_rng(1), design=design)


class Bench:
    """A ground codec and one endpoint; every call says when it happens (``t``)."""

    def __init__(
        self,
        fleet,
        index=0,
        params=None,
        version=2,
        now_s=None,
        gcs=(wire.GCS_SYSID, wire.GCS_COMPID),
        signing=None,
    ):
        self.batch = fleet
        self.ep = VehicleEndpoint(fleet, index, SYSID, version, params, now_s=now_s, signing=signing)
        self.codec = wire.WireCodec(*gcs, version)
        self.mav = self.codec.mav

    def send(self, msg, t: float = 0.0) -> None:
        self.ep.receive(self.codec.pack(msg), t)

    def poll(self, t: float) -> list:
        return self.codec.parse(self.ep.poll(t))

    def command(self, t: float, command: int, *params: float, target=SYSID, compid=1):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(target, compid, command, 0, *p), t)
        got = self.poll(t)
        acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
        return (acks[-1] if acks else None), got

    def mode(self, t: float, custom: int):
        ack, got = self.command(t, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, custom)
        return ack.result, got

    def setpoint(
        self,
        t: float,
        phi=0.0,
        theta=0.0,
        psi=0.0,
        thrust=0.5,
        mask=wire.TYPEMASK_BODY_RATES_IGNORE,
        target=SYSID,
        compid=1,
        boot_ms=None,
    ):
        q = list(wire.euler_to_quaternion(phi, theta, psi))
        boot = int(round(t * 1000)) if boot_ms is None else boot_ms
        self.send(self.mav.set_attitude_target_encode(boot, target, compid, mask, q, 0, 0, 0, thrust), t)

    def read(self, t: float, name: str = "", index: int = -1) -> list:
        self.send(self.mav.param_request_read_encode(SYSID, 1, name.encode(), index), t)
        return of(self.poll(t), "PARAM_VALUE")

    def param_set(self, t: float, name: str, value: float, mav_type=mavlink.MAV_PARAM_TYPE_REAL32) -> list:
        self.send(self.mav.param_set_encode(SYSID, 1, name.encode(), value, mav_type), t)
        return self.poll(t)

    def value(self, name: str, t: float = 0.0) -> float:
        (pv,) = self.read(t, name)
        return pv.param_value


def of(msgs, kind: str) -> list:
    return [m for m in msgs if m.get_type() == kind]


def texts(msgs) -> list[tuple[int, str]]:
    return [(m.severity, m.text) for m in of(msgs, "STATUSTEXT")]


class StubFleet:
    """The least a fleet must offer a VehicleEndpoint (its docstring): no ``params``, no
    ``command_profiles``, no ``latest_fixes``; the fix is whatever the test puts there."""

    def __init__(self, fix: VehicleFix | None = None) -> None:
        self.n = 1
        self.time_s = 0.0
        self.dt_s = 0.01
        self.trim_speed_mps = 12.5
        self.fix = fix
        self.sp = [(12.5, 0.0, 0.04, 0.3)]
        self.shaper = SimpleNamespace(p=SimpleNamespace(k_psi_per_s=2.0))

    def setpoint(self, i):
        return self.sp[i]

    def set_setpoint(self, i, U, phi, theta, psi):
        self.sp[i] = (U, phi, theta, psi)

    def latest_fix(self, i):
        return self.fix


def stub_fix(t=0.0, seq=0, pos=(100.0, -20.0, -80.0), vel=(3.0, 4.0, 0.0), speed=5.0):
    return VehicleFix(
        time_s=t,
        pos_ned_m=np.array(pos),
        vel_ned_mps=np.array(vel),
        ground_speed_mps=speed,
        course_rad=0.9,
        lat_deg=35.001,
        lon_deg=139.002,
        alt_m=80.0,
        fix_seq=seq,
    )


# -- configuration -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"failsafe_timeout_s": 0.0}, "endpoint.failsafe_timeout_s must be a finite number > 0; got 0.0"),
        ({"heartbeat_rate_hz": math.inf}, "endpoint.heartbeat_rate_hz must be a finite number > 0; got inf"),
        ({"heartbeat_rate_hz": -1.0}, "endpoint.heartbeat_rate_hz must be a finite number > 0; got -1.0"),
        ({"heartbeat_rate_hz": "1"}, "endpoint.heartbeat_rate_hz must be a finite number > 0; got '1'"),
        ({"position_rate_hz": -0.5}, "endpoint.position_rate_hz must be a finite number >= 0; got -0.5"),
        ({"attitude_rate_hz": math.nan}, "endpoint.attitude_rate_hz must be a finite number >= 0; got nan"),
        ({"tx_queue_limit_bytes": 0}, "endpoint.tx_queue_limit_bytes must be a finite number > 0; got 0"),
        ({"sys_status_rate_hz": -1.0}, "endpoint.sys_status_rate_hz must be a finite number >= 0; got -1.0"),
        ({"param_rate_hz": 0.0}, "endpoint.param_rate_hz must be a finite number > 0; got 0.0"),
        ({"tx_slot_period_s": -0.1}, "endpoint.tx_slot_period_s must be a finite number >= 0; got -0.1"),
        ({"failsafe_action": 3}, "endpoint.failsafe_action must be one of [0, 1, 2]; got 3"),
        ({"loiter_radius_m": 10.0}, "endpoint.loiter_radius_m: loiter radius must be finite"),
        ({"position_source": "gps"}, "endpoint.position_source must be 'fix' or 'truth'; got 'gps'"),
        ({"position_source": "truth"}, "endpoint.position_source 'truth' needs a position_rate_hz > 0"),
        ({"initial_mode": "LOITER"}, "endpoint.initial_mode must be 'CRUISE' or 'GUIDED'; got 'LOITER'"),
    ],
)
def test_bad_endpoint_parameters_are_refused_with_their_reason(kwargs, message):
    with pytest.raises(ValueError) as info:
        EndpointParams(**kwargs)
    assert str(info.value).startswith(message)


def test_the_edges_of_the_endpoint_parameters_are_accepted():
    p = EndpointParams(
        position_rate_hz=0.0,
        attitude_rate_hz=0.0,
        sys_status_rate_hz=0.0,
        tx_slot_period_s=0.0,
        failsafe_action=2,
        loiter_radius_m=-60.0,
        initial_mode="GUIDED",
    )
    assert (p.position_rate_hz, p.failsafe_action, p.loiter_radius_m) == (0.0, 2, -60.0)
    assert (
        EndpointParams(failsafe_action=1, position_source="truth", position_rate_hz=5).position_source
        == "truth"
    )
    assert (
        EndpointParams(
            failsafe_timeout_s=1e-3, heartbeat_rate_hz=100, param_rate_hz=0.5, tx_queue_limit_bytes=1
        ).tx_queue_limit_bytes
        == 1
    )


def test_sysid_and_index_bounds(design):
    fleet = batch(design, n=2)
    assert VehicleEndpoint(fleet, 0, 1).sysid == 1 and VehicleEndpoint(fleet, 1, 250).index == 1
    for sysid in (0, 251, 7.0, "7"):
        with pytest.raises(ValueError, match="sysid must be an integer within 1..250"):
            VehicleEndpoint(fleet, 0, sysid)
    for index in (-1, 2):
        with pytest.raises(ValueError, match=r"index must be within 0..1; got"):
            VehicleEndpoint(fleet, index, SYSID)


def test_a_new_endpoint_has_zero_counters_and_says_what_its_heartbeat_will(design):
    b = Bench(batch(design))
    ep = b.ep
    assert all(ep.counters[k] == 0 for k in ENDPOINT_COUNTERS)
    assert (
        ep.last_setpoint_latency_s is None and ep.last_gcs_heartbeat_s is None and ep.ground_heartbeats == 0
    )
    assert ep.armed is True and ep.nav is None and ep.mode.state is Mode.CRUISE
    (hb,) = of(b.poll(0.0), "HEARTBEAT")
    assert ep.status() == wire.decode_heartbeat(hb)
    assert ep.status() == wire.VehicleStatus(True, False, False, wire.CUSTOM_MODE_CRUISE, "CRUISE")
    assert hb.get_srcSystem() == SYSID and hb.get_srcComponent() == wire.VEHICLE_COMPID
    b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    assert ep.status() == wire.VehicleStatus(True, True, False, wire.CUSTOM_MODE_GUIDED, "GUIDED")


def test_start_time_initial_guided_and_the_failsafe_at_its_exact_boundary(design):
    b = Bench(batch(design), params=EndpointParams(initial_mode="GUIDED"), now_s=5.0)
    ep = b.ep
    assert ep.mode.since_s == 5.0 and ep.guided
    assert of(b.poll(4.99), "HEARTBEAT") == []  # the first heartbeat is due at the start time
    (hb,) = of(b.poll(5.0), "HEARTBEAT")
    assert wire.decode_heartbeat(hb).mode_name == "GUIDED"
    b.poll(7.0)  # exactly the timeout since the start: not yet
    assert not ep.failsafe and ep.counters["failsafe_engaged"] == 0
    got = b.poll(7.001)
    assert ep.failsafe and ep.mode.state is Mode.FAILSAFE and ep.counters["failsafe_engaged"] == 1
    assert texts(got) == [(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: no setpoint 2s, hdg 030 12.5m/s")]
    assert ep.statustexts[-1] == (
        7.001,
        mavlink.MAV_SEVERITY_CRITICAL,
        "Failsafe: no setpoint 2s, hdg 030 12.5m/s",
    )


def test_failsafe_boundary_counts_from_the_last_setpoint_and_flies_its_heading(design):
    fleet = batch(design)
    other = fleet.setpoint(1)
    b = Bench(fleet)
    ep = b.ep
    assert b.mode(0.5, wire.CUSTOM_MODE_GUIDED)[0] == mavlink.MAV_RESULT_ACCEPTED
    b.poll(2.5)  # 2 s after the switch, exactly: no failsafe
    assert not ep.failsafe
    b.setpoint(1.0, phi=0.2, psi=-0.5, thrust=0.75)
    b.poll(3.0)
    assert not ep.failsafe
    got = b.poll(3.0001)
    assert ep.failsafe
    # degrees(-0.5) = -28.6: reported as the compass heading 331, flown at AIRSPEED_CRUISE, level
    assert texts(got) == [(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: no setpoint 2s, hdg 331 12.5m/s")]
    U, phi, theta, psi = fleet.setpoint(0)
    assert (U, phi) == (fleet.trim_speed_mps, 0.0) and psi == pytest.approx(-0.5, abs=1e-6)
    assert theta == pytest.approx(fleet.airframe.theta0_rad, abs=1e-12)
    (hb,) = of(b.poll(3.5), "HEARTBEAT")
    assert hb.custom_mode == wire.CUSTOM_MODE_CRUISE and hb.system_status == mavlink.MAV_STATE_CRITICAL
    b.setpoint(3.6, psi=0.25)
    got = b.poll(3.6)
    assert texts(got) == [(mavlink.MAV_SEVERITY_NOTICE, "Failsafe cleared: setpoints resumed")]
    assert ep.statustexts[-1] == (3.6, mavlink.MAV_SEVERITY_NOTICE, "Failsafe cleared: setpoints resumed")
    assert ep.mode.state is Mode.GUIDED and ep.counters["failsafe_cleared"] == 1
    assert ep.counters["setpoints_applied"] == 2 and ep.counters["statustexts"] == 2
    assert fleet.setpoint(1) == other  # only this endpoint's vehicle
    b.poll(5.7)  # a second loss and a second recovery: each counted
    b.setpoint(5.8, psi=0.5)
    assert (ep.counters["failsafe_engaged"], ep.counters["failsafe_cleared"]) == (2, 2)


def test_failsafe_with_a_changed_timeout_and_cruise_speed(design):
    fleet = batch(design)
    b = Bench(fleet)
    assert of(b.param_set(0.0, "FS_LONG_TIMEOUT", 0.5), "PARAM_VALUE")[0].param_value == 0.5
    b.param_set(0.0, "AIRSPEED_CRUISE", 14.0)
    b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    b.poll(0.5)
    assert not b.ep.failsafe
    got = b.poll(0.51)
    assert texts(got) == [(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: no setpoint 0.5s, hdg 030 14m/s")]
    assert fleet.setpoint(0)[0] == 14.0


@pytest.mark.parametrize(
    "action,mode,custom", [(1, Mode.RTL, wire.CUSTOM_MODE_RTL), (2, Mode.LOITER, wire.CUSTOM_MODE_LOITER)]
)
def test_failsafe_rtl_and_loiter_navigate_and_a_mode_change_clears_them(design, action, mode, custom):
    fleet = batch(design)
    b = Bench(fleet, params=EndpointParams(failsafe_action=action))
    ep = b.ep
    b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    got = b.poll(2.01)
    assert texts(got) == [(mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe: no setpoint 2s, {mode.name}")]
    assert ep.statustexts[-1] == (
        2.01,
        mavlink.MAV_SEVERITY_CRITICAL,
        f"Failsafe: no setpoint 2s, {mode.name}",
    )
    assert ep.mode.state is mode and ep.failsafe and ep.nav is not None
    fix = fleet.latest_fix(0)
    here = fix.pos_ned_m + fix.vel_ned_mps * (2.01 - fix.time_s)
    centre = (0.0, 0.0) if mode is Mode.RTL else (here[0], here[1])
    assert ep.nav.target.centre_ne_m == pytest.approx(centre)
    (hb,) = of(b.poll(3.1), "HEARTBEAT")
    assert hb.custom_mode == custom and hb.system_status == mavlink.MAV_STATE_CRITICAL
    b.setpoint(3.2, psi=1.0)  # refused: the failsafe's RTL / LOITER stays until a mode change
    b.setpoint(3.2, psi=1.0)
    assert ep.mode.state is mode and ep.counters["setpoint_not_guided"] == 2
    result, got = b.mode(3.3, wire.CUSTOM_MODE_GUIDED)
    assert result == mavlink.MAV_RESULT_ACCEPTED and not ep.failsafe and ep.nav is None
    assert texts(got) == [(mavlink.MAV_SEVERITY_NOTICE, "Failsafe cleared: mode GUIDED")]
    assert ep.counters["failsafe_cleared"] == 1


def test_a_mode_change_out_of_failsafe_clears_it_and_an_ordinary_one_does_not(design):
    b = Bench(batch(design))
    ep = b.ep
    _, got = b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    assert texts(got) == [] and ep.counters["failsafe_cleared"] == 0
    b.poll(2.5)
    assert ep.failsafe
    result, got = b.mode(3.0, wire.CUSTOM_MODE_CRUISE)
    assert result == mavlink.MAV_RESULT_ACCEPTED
    assert texts(got) == [(mavlink.MAV_SEVERITY_NOTICE, "Failsafe cleared: mode CRUISE")]
    assert ep.counters["failsafe_cleared"] == 1 and ep.mode.state is Mode.CRUISE
    assert ep.statustexts[-1] == (3.0, mavlink.MAV_SEVERITY_NOTICE, "Failsafe cleared: mode CRUISE")
    b.mode(3.0, wire.CUSTOM_MODE_LOITER)
    b.mode(3.0, wire.CUSTOM_MODE_CRUISE)
    assert ep.counters["failsafe_cleared"] == 1
    b.poll(100.0)  # no timer outside GUIDED
    assert not ep.failsafe and ep.counters["failsafe_engaged"] == 1
    b.mode(100.0, wire.CUSTOM_MODE_GUIDED)
    b.poll(102.5)
    b.mode(103.0, wire.CUSTOM_MODE_GUIDED)  # re-selecting GUIDED clears it too
    assert ep.counters["failsafe_engaged"] == 2 and ep.counters["failsafe_cleared"] == 2 and ep.guided


# -- mode requests -------------------------------------------------------------------------------
def test_mode_requests_exact_answers(design):
    b = Bench(batch(design))
    ep = b.ep
    # base mode only, GUIDED flag: pymavlink's set_mode_flag
    ack, got = b.command(0.0, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_GUIDED_ENABLED, 0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ep.guided
    b.mode(0.0, wire.CUSTOM_MODE_CRUISE)
    refused = [
        ((0, wire.CUSTOM_MODE_GUIDED), "Mode change refused: base 0 custom 15"),  # no custom-mode flag
        ((CUSTOM, 99), "Mode change refused: base 1 custom 99"),
        ((math.nan, wire.CUSTOM_MODE_GUIDED), "Mode change refused: base 0 custom 15"),
        ((CUSTOM, math.nan), "Mode change refused: base 1 custom nan"),
        ((CUSTOM | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED, 3), "Mode change refused: base 9 custom 3"),
    ]
    for (base, custom), text in refused:
        ack, got = b.command(1.0, mavlink.MAV_CMD_DO_SET_MODE, base, custom)
        assert ack.command == mavlink.MAV_CMD_DO_SET_MODE and ack.result == mavlink.MAV_RESULT_DENIED
        assert texts(got) == [(mavlink.MAV_SEVERITY_WARNING, text)] and ep.mode.state is Mode.CRUISE
        assert ep.statustexts[-1] == (1.0, mavlink.MAV_SEVERITY_WARNING, text)
    for custom, mode in (
        (wire.CUSTOM_MODE_LOITER, Mode.LOITER),
        (wire.CUSTOM_MODE_RTL, Mode.RTL),
        (wire.CUSTOM_MODE_GUIDED, Mode.GUIDED),
        (wire.CUSTOM_MODE_CRUISE, Mode.CRUISE),
    ):
        result, got = b.mode(2.0 + custom, custom)
        assert result == mavlink.MAV_RESULT_ACCEPTED and ep.mode.state is mode and texts(got) == []
        assert ep.mode.since_s == 2.0 + custom and ep.mode.history[-1][0] == 2.0 + custom
        assert (ep.nav is not None) == (mode in (Mode.LOITER, Mode.RTL))


def test_position_modes_are_refused_without_a_fix_but_guided_is_not():
    b = Bench(StubFleet(None))  # no fix yet, as the emulated EB-85A's first comes later
    for custom, name in ((wire.CUSTOM_MODE_LOITER, "LOITER"), (wire.CUSTOM_MODE_RTL, "RTL")):
        result, got = b.mode(0.0, custom)
        assert result == mavlink.MAV_RESULT_DENIED and b.ep.mode.state is Mode.CRUISE
        assert texts(got) == [(mavlink.MAV_SEVERITY_WARNING, f"Mode {name} refused: no GPS fix")]
        assert b.ep.statustexts[-1] == (0.0, mavlink.MAV_SEVERITY_WARNING, f"Mode {name} refused: no GPS fix")
    assert b.mode(0.0, wire.CUSTOM_MODE_GUIDED)[0] == mavlink.MAV_RESULT_ACCEPTED and b.ep.guided
    ack, _ = b.command(0.0, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def test_set_mode_message_addressing_and_ack(design):
    b = Bench(batch(design))
    b.send(b.mav.set_mode_encode(SYSID + 1, CUSTOM, wire.CUSTOM_MODE_GUIDED))
    b.send(b.mav.set_mode_encode(1, CUSTOM, wire.CUSTOM_MODE_GUIDED))
    assert of(b.poll(0.0), "COMMAND_ACK") == [] and b.ep.counters["other_sysid"] == 2 and not b.ep.guided
    b.send(b.mav.set_mode_encode(0, CUSTOM, wire.CUSTOM_MODE_GUIDED))
    (ack,) = of(b.poll(0.0), "COMMAND_ACK")
    assert (ack.command, ack.result) == (
        mavlink.MAVLINK_MSG_ID_SET_MODE,
        mavlink.MAV_RESULT_ACCEPTED,
    ) and b.ep.guided
    b.send(b.mav.set_mode_encode(SYSID, CUSTOM, 42))
    (ack,) = of(b.poll(0.0), "COMMAND_ACK")
    assert ack.result == mavlink.MAV_RESULT_DENIED and b.ep.guided


# -- commands ------------------------------------------------------------------------------------
def test_ack_answers_the_sender_and_commands_are_counted(design):
    b = Bench(batch(design), gcs=(254, 191))
    ep = b.ep
    ack, _ = b.command(0.0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert (ack.command, ack.result, ack.progress, ack.result_param2) == (
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
        mavlink.MAV_RESULT_ACCEPTED,
        0,
        0,
    )
    assert (ack.target_system, ack.target_component) == (254, 191)
    for p1 in (0.0, 2.0):
        ack, got = b.command(0.0 + p1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, p1)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert texts(got) == [(mavlink.MAV_SEVERITY_WARNING, "Disarm refused: airborne")]
        assert ep.statustexts[-1] == (p1, mavlink.MAV_SEVERITY_WARNING, "Disarm refused: airborne")
    ack, _ = b.command(0.0, mavlink.MAV_CMD_NAV_LAND)
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_UNSUPPORTED)
    ack, _ = b.command(0.0, mavlink.MAV_CMD_DO_REPOSITION)
    assert (ack.command, ack.result) == (mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_RESULT_UNSUPPORTED)
    c = b.ep.counters
    assert (c["commands"], c["unsupported_commands"]) == (5, 2)
    assert b.ep.armed


def test_command_int_is_a_command_too(design):
    b = Bench(batch(design))

    def command_int(target, compid, command, p1=0.0, p2=0.0):
        b.send(b.mav.command_int_encode(target, compid, 0, command, 0, 0, p1, p2, 0, 0, 1234, 5678, 9.0), 0.5)
        return of(b.poll(0.5), "COMMAND_ACK")

    assert command_int(SYSID + 1, 1, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, wire.CUSTOM_MODE_GUIDED) == []
    assert command_int(SYSID, 2, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, wire.CUSTOM_MODE_GUIDED) == []
    assert (b.ep.counters["other_sysid"], b.ep.counters["other_compid"], b.ep.counters["commands"]) == (
        1,
        1,
        0,
    )
    (ack,) = command_int(SYSID, 0, mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, wire.CUSTOM_MODE_GUIDED)
    assert (ack.command, ack.result) == (
        mavlink.MAV_CMD_DO_SET_MODE,
        mavlink.MAV_RESULT_ACCEPTED,
    ) and b.ep.guided
    assert b.ep.mode.since_s == 0.5
    (ack,) = command_int(0, 1, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, 15.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and b.batch.setpoint(0)[0] == 15.0
    assert b.ep.statustexts[-1] == (0.5, mavlink.MAV_SEVERITY_INFO, "Set airspeed 15 m/s")
    assert b.ep.counters["commands"] == 2


def test_request_message_answers_each_message_after_its_ack(design):
    fleet = batch(design, origin_lla=ORIGIN)
    b = Bench(fleet, params=EndpointParams(sys_status_rate_hz=0.0))
    expect = {
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "AUTOPILOT_VERSION",
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
        mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    }
    b.poll(0.0)  # the first heartbeat and position
    for msg_id, kind in expect.items():
        ack, got = b.command(0.2, mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
        assert (ack.command, ack.result) == (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_RESULT_ACCEPTED)
        assert [m.get_type() for m in got] == ["COMMAND_ACK", kind]
    for bad in (math.nan, mavlink.MAVLINK_MSG_ID_VFR_HUD, -1.0):
        ack, got = b.command(0.2, mavlink.MAV_CMD_REQUEST_MESSAGE, bad)
        # FAILED, as ArduPilot answers a message id it does not send (GCS_Common.cpp)
        assert ack.result == mavlink.MAV_RESULT_FAILED and len(got) == 1
    ack, got = b.command(0.2, mavlink.MAV_CMD_GET_HOME_POSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and [m.get_type() for m in got] == [
        "COMMAND_ACK",
        "HOME_POSITION",
    ]
    ack, got = b.command(0.2, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert [m.get_type() for m in got] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]


def test_autopilot_version_and_home_position_fields(design):
    fleet = batch(design, origin_lla=ORIGIN)
    for version, mavlink2 in ((2, mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2), (1, 0)):
        b = Bench(fleet, version=version)
        _, got = b.command(0.0, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        (av,) = of(got, "AUTOPILOT_VERSION")
        assert av.capabilities == (
            mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT  # the (empty) lists of mission.py
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | mavlink2
        )
        assert av.flight_sw_version == FLIGHT_SW_VERSION == 0x000100FF
        assert (
            av.middleware_sw_version,
            av.os_sw_version,
            av.board_version,
            av.vendor_id,
            av.product_id,
        ) == (0,) * 5
        assert list(av.flight_custom_version) == [0] * 8 and list(av.os_custom_version) == [0] * 8
        assert list(av.middleware_custom_version) == [0] * 8 and av.uid == SYSID
    b = Bench(fleet)
    _, got = b.command(0.0, mavlink.MAV_CMD_GET_HOME_POSITION)
    (home,) = of(got, "HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (355_000_000, 1_392_500_000, 40_000)  # degE7, mm
    assert (home.x, home.y, home.z, home.approach_x, home.approach_y, home.approach_z) == (0.0,) * 6
    assert list(home.q) == [1.0, 0.0, 0.0, 0.0]


def test_do_change_speed_envelope_edges_and_what_it_keeps(design):
    fleet = batch(design)
    other = fleet.setpoint(1)
    b = Bench(fleet)
    b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    b.setpoint(0.0, phi=0.1, theta=0.03, psi=0.7)
    _, phi, theta, psi = fleet.setpoint(0)
    for speed in (wire.AIRSPEED_MIN_MPS, wire.AIRSPEED_MAX_MPS, 13.5):
        ack, got = b.command(0.0, mavlink.MAV_CMD_DO_CHANGE_SPEED, *wire.change_speed_params(speed))
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and fleet.setpoint(0) == (speed, phi, theta, psi)
        assert texts(got) == [(mavlink.MAV_SEVERITY_INFO, f"Set airspeed {int(speed)} m/s")]
        assert b.ep.statustexts[-1][0] == 0.0 and fleet.setpoint(1) == other
    for params in ((0.0, 8.99, -1.0), (0.0, 17.01, -1.0), (0.0, math.nan, -1.0), (0.0, 14.0, math.inf)):
        ack, got = b.command(0.0, mavlink.MAV_CMD_DO_CHANGE_SPEED, *params)
        assert ack.result == mavlink.MAV_RESULT_FAILED and fleet.setpoint(0)[0] == 13.5 and texts(got) == []
    ack, _ = b.command(0.0, mavlink.MAV_CMD_DO_CHANGE_SPEED, 2.0, 14.0, -1.0)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    b.poll(2.1)  # FAILSAFE: not GUIDED, so no speed change
    assert b.ep.failsafe
    ack, _ = b.command(2.2, mavlink.MAV_CMD_DO_CHANGE_SPEED, *wire.change_speed_params(14.0))
    assert ack.result == mavlink.MAV_RESULT_FAILED


# -- message intervals and streams ---------------------------------------------------------------
def test_set_message_interval_refusals_and_the_configured_default(design):
    b = Bench(
        batch(design),
        params=EndpointParams(position_rate_hz=2.0, attitude_rate_hz=5.0, sys_status_rate_hz=4.0),
    )

    def interval(msg_id, us):
        ack, _ = b.command(0.0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, us)
        return ack.result

    for msg_id, us in (
        (math.nan, 1e5),
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, math.nan),
        (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 1e5),
        (mavlink.MAVLINK_MSG_ID_HEARTBEAT, 1e5),
    ):
        assert interval(msg_id, us) == mavlink.MAV_RESULT_DENIED
    assert b.value("SR0_EXTRA1") == 5.0
    for msg_id, name, default, off in (
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, "SR0_EXTRA1", 5.0, 0.0),
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, "SR0_POSITION", 2.0, -1.0),
        (mavlink.MAVLINK_MSG_ID_SYS_STATUS, "SR0_EXT_STAT", 4.0, 0.0),
    ):
        assert b.value(name) == default
        assert interval(msg_id, -1) == mavlink.MAV_RESULT_ACCEPTED and b.value(name) == off
        assert interval(msg_id, 0) == mavlink.MAV_RESULT_ACCEPTED and b.value(name) == default
        assert interval(msg_id, 125_000) == mavlink.MAV_RESULT_ACCEPTED and b.value(name) == 8.0


def test_interval_zero_restores_one_position_per_fix(design):
    fleet = batch(design)
    b = Bench(fleet)
    assert b.value("SR0_POSITION") == 0.0
    b.command(0.0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1)
    assert b.value("SR0_POSITION") == -1.0
    for _ in range(20):  # the next GPS fix
        fleet.tick()
    assert of(b.poll(0.2), "GLOBAL_POSITION_INT") == []
    _, got = b.command(
        0.2, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0
    )
    assert len(of(got, "GLOBAL_POSITION_INT")) == 1  # the new fix, once
    assert b.value("SR0_POSITION") == 0.0 and of(b.poll(0.3), "GLOBAL_POSITION_INT") == []


def test_a_stream_starts_when_set_and_keeps_its_phase_after_a_stall(design):
    b = Bench(batch(design), params=EndpointParams(sys_status_rate_hz=0.0))

    def count(t, kind="ATTITUDE"):
        return len(of(b.poll(t), kind))

    assert count(0.0) == 0
    b.command(0.3, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 2e6)
    assert b.value("SR0_EXT_STAT") == 0.5
    assert count(0.3, "SYS_STATUS") == 0  # sent with the ack, at the set time
    assert [count(t, "SYS_STATUS") for t in (2.29, 2.3, 4.29, 4.3)] == [0, 1, 0, 1]
    ack, got = b.command(1.0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 250_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and len(of(got, "ATTITUDE")) == 1
    assert [count(t) for t in (1.24, 1.5, 1.5, 1.74, 1.75)] == [0, 1, 0, 0, 1]
    assert [count(t) for t in (4.1, 4.3, 4.35)] == [1, 0, 1]  # after a stall: now + interval
    assert [count(t) for t in (4.7, 4.84, 4.85)] == [1, 0, 1]  # late, not stalled: the phase is kept


def test_sys_status_phase_by_vehicle_index(design):
    fleet = batch(design, n=2)
    for rate, first, second in ((4.0, 0.125, 0.375), (1.0, 0.5, 1.5), (0.5, 0.5, 2.5)):
        b = Bench(fleet, index=1, params=EndpointParams(sys_status_rate_hz=rate))
        times = [t for t in np.round(np.arange(0.0, 3.0, 0.005), 3) if of(b.poll(float(t)), "SYS_STATUS")]
        assert times[:2] == [first, second]
    b = Bench(fleet, params=EndpointParams(sys_status_rate_hz=0.0))
    assert [m for t in (0.0, 1.0, 2.0) for m in of(b.poll(t), "SYS_STATUS")] == []


def test_heartbeats_are_staggered_by_index_and_do_not_burst_after_a_stall(design):
    fleet = batch(design, n=2)
    b = Bench(fleet, index=1, params=EndpointParams(heartbeat_rate_hz=2.0))
    times = [t for t in np.round(np.arange(0.0, 1.3, 0.01), 2) if of(b.poll(float(t)), "HEARTBEAT")]
    assert times == [0.25, 0.75, 1.25]
    b = Bench(fleet, index=1, params=EndpointParams(heartbeat_stagger=False))
    assert len(of(b.poll(0.0), "HEARTBEAT")) == 1
    b = Bench(fleet)
    assert [len(of(b.poll(t), "HEARTBEAT")) for t in (0.0, 0.99, 2.0, 2.0, 2.9, 3.0, 10.5, 11.4, 11.5)] == [
        1,
        0,
        1,
        0,
        0,
        1,
        1,
        0,
        1,
    ]
    assert [len(of(b.poll(t), "HEARTBEAT")) for t in (12.75, 13.4, 13.5)] == [
        1,
        0,
        1,
    ]  # late, not stalled: phase kept


def test_sys_status_says_gps_health_to_its_staleness_boundary_and_navigation(design):
    fleet = batch(design, origin_lla=ORIGIN)
    b = Bench(fleet, params=EndpointParams(sys_status_rate_hz=0.0))
    assert fleet.latest_fix(0).time_s == 0.0

    def sys_status(t):
        _, got = b.command(t, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYS_STATUS)
        (s,) = of(got, "SYS_STATUS")
        return s

    s = sys_status(1.0)  # a fix exactly GPS_STALE_S old is still healthy
    assert s.onboard_control_sensors_health & GPS and s.onboard_control_sensors_enabled & PREARM
    assert s.onboard_control_sensors_health & PREARM and not s.onboard_control_sensors_enabled & NAVIGATION
    assert not sys_status(1.001).onboard_control_sensors_health & GPS
    b.param_set(1.0, "ARMING_CHECK", 0, mavlink.MAV_PARAM_TYPE_INT32)
    assert not sys_status(1.0).onboard_control_sensors_enabled & PREARM
    b.mode(1.0, wire.CUSTOM_MODE_LOITER)
    assert sys_status(1.0).onboard_control_sensors_enabled & NAVIGATION == NAVIGATION
    b.ep.receive(b"\xfd\x09\x00\x00\x00\xff\xbe\x00\x00\x00" + bytes(9) + b"\x00\x00", 1.0)  # a CRC error
    assert sys_status(1.0).errors_comm == 1


def test_attitude_fields_are_the_truth_with_yaw_wrapped(design):
    fleet = batch(design, heading_deg=200.0)
    b = Bench(fleet)
    _, got = b.command(1.234, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_ATTITUDE)
    (att,) = of(got, "ATTITUDE")
    phi, theta, psi = fleet.truth.euler_rad[0]
    p, q, r = fleet.truth.body_rates_rps[0]
    assert att.time_boot_ms == 1234
    assert (att.roll, att.pitch) == pytest.approx((phi, theta), abs=1e-6)
    assert att.yaw == pytest.approx(math.radians(200.0 - 360.0), abs=1e-5) and -math.pi < att.yaw <= math.pi
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((p, q, r), abs=1e-6)


def test_global_position_int_units_and_relative_altitude(design):
    fleet = batch(design, origin_lla=ORIGIN)
    b = Bench(fleet)
    (m,) = of(b.poll(0.0), "GLOBAL_POSITION_INT")
    fix = fleet.latest_fix(0)
    assert (m.lat, m.lon) == (round(fix.lat_deg * 1e7), round(fix.lon_deg * 1e7))  # degE7
    assert m.alt == round(fix.alt_m * 1000) and m.relative_alt == round((fix.alt_m - ORIGIN[2]) * 1000)  # mm
    assert abs(m.relative_alt - 100_000) <= 1  # 100 m above the origin
    assert (m.vx, m.vy, m.vz) == tuple(round(v * 100) for v in fix.vel_ned_mps)  # cm/s
    assert m.hdg == round(math.degrees(fix.course_rad) * 100) % 36000  # cdeg


def test_a_rate_position_stream_sends_each_fix_once_and_truth_every_time(design):
    fleet = batch(design)
    b = Bench(fleet, params=EndpointParams(position_rate_hz=10.0))
    sent = []
    for _ in range(60):  # 0.6 s at 100 Hz: GPS fixes at 0, 0.2, 0.4, 0.6 s
        sent += [
            (round(fleet.time_s, 2), m.time_boot_ms) for m in of(b.poll(fleet.time_s), "GLOBAL_POSITION_INT")
        ]
        fleet.tick()
    assert sent == [(0.0, 0), (0.2, 200), (0.4, 600 - 200)]
    fleet = batch(design)
    b = Bench(fleet, params=EndpointParams(position_rate_hz=10.0, position_source="truth"))
    sent = []
    for _ in range(30):
        for m in of(b.poll(fleet.time_s), "GLOBAL_POSITION_INT"):
            sent.append((m.time_boot_ms, m.lat, m.lon))
            truth = fleet.truth_fix(0)
            assert (m.lat, m.lon) == (round(truth.lat_deg * 1e7), round(truth.lon_deg * 1e7))
        fleet.tick()
    assert [t for t, _, _ in sent] == [0, 100, 200]
    assert len({(lat, lon) for _, lat, lon in sent}) == 3


def test_a_1_hz_position_stream_is_not_one_per_fix(design):
    fleet = batch(design)
    b = Bench(fleet, params=EndpointParams(position_rate_hz=1.0))
    sent = []
    for _ in range(250):  # 2.5 s: 13 GPS fixes, 3 reports
        sent += [round(fleet.time_s, 2) for _ in of(b.poll(fleet.time_s), "GLOBAL_POSITION_INT")]
        fleet.tick()
    assert sent == [0.0, 1.0, 2.0]


def test_due_within_the_tolerance_is_due(design):
    """Due times are sums of float periods: what is due within _EPS_S (1 us) goes out now."""
    eps = 1e-6
    b = Bench(batch(design))
    b.poll(0.0)
    got = b.poll(1.0 - eps)  # heartbeat and SYS_STATUS, both due at 1 s
    assert {m.get_type() for m in got} == {"HEARTBEAT", "SYS_STATUS"}
    b.command(0.0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 500_000)
    assert len(of(b.poll(0.5 - eps), "ATTITUDE")) == 1
    b = Bench(
        batch(design), params=EndpointParams(position_rate_hz=2.0, position_source="truth", param_rate_hz=4.0)
    )
    assert len(of(b.poll(0.0), "GLOBAL_POSITION_INT")) == 1
    assert len(of(b.poll(0.5 - eps), "GLOBAL_POSITION_INT")) == 1
    b.send(b.mav.param_request_list_encode(SYSID, 1), 1.0)
    assert [pv.param_index for pv in of(b.poll(1.0), "PARAM_VALUE")] == [0]
    assert [pv.param_index for pv in of(b.poll(1.25 - eps), "PARAM_VALUE")] == [1]
    b = Bench(batch(design), params=EndpointParams(tx_slot_period_s=0.5))
    b.poll(0.0)
    b.send(
        b.mav.command_long_encode(SYSID, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), 0.3
    )
    assert of(b.poll(0.5 - eps), "COMMAND_ACK")  # the slot at 0.5 s
    b.send(
        b.mav.command_long_encode(SYSID, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), 0.6
    )
    assert b.ep.poll(0.6) == b"" and of(b.poll(1.0), "COMMAND_ACK")  # the next slot is 1 s


def test_gps_health_to_the_exact_staleness_boundary():
    fleet = StubFleet(stub_fix(t=0.25))
    ep = VehicleEndpoint(fleet, 0, SYSID, params=EndpointParams(sys_status_rate_hz=0.0))
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)

    def health(t):
        ep.receive(
            codec.pack(
                codec.mav.command_long_encode(
                    SYSID,
                    1,
                    mavlink.MAV_CMD_REQUEST_MESSAGE,
                    0,
                    mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                    0,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            ),
            t,
        )
        (s,) = of(codec.parse(ep.poll(t)), "SYS_STATUS")
        return bool(s.onboard_control_sensors_health & GPS)

    assert [health(t) for t in (0.25, 1.25, 1.2501)] == [True, True, False]  # 1 s old: still healthy
    fleet.fix = None
    assert health(1.3) is False


def test_a_failsafe_without_a_fix_keeps_the_height_it_held():
    fleet = StubFleet(stub_fix())  # height 80 m
    ep = VehicleEndpoint(fleet, 0, SYSID, params=EndpointParams(failsafe_action=1))
    ep.receive(_mode_frame(wire.CUSTOM_MODE_LOITER), 0.0)
    ep.receive(_mode_frame(wire.CUSTOM_MODE_GUIDED), 0.0)
    fleet.fix = None  # the fix is lost
    ep.poll(2.5)
    assert ep.mode.state is Mode.RTL and ep.nav.target.centre_ne_m == (0.0, 0.0)
    fleet.fix = stub_fix(t=2.6, pos=(10.0, 10.0, -80.0))  # back, at the same height
    ep.poll(2.6)
    assert fleet.sp[0][2] == 0.04  # trim pitch: the height held is still 80 m


# -- setpoints -------------------------------------------------------------------------------------
def test_setpoint_latency_thrust_edges_and_addressing(design):
    fleet = batch(design)
    other = fleet.setpoint(1)
    b = Bench(fleet)
    ep = b.ep
    b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    b.setpoint(2.0, boot_ms=1500, thrust=0.0)
    assert ep.last_setpoint_latency_s == pytest.approx(2.0 + fleet.dt_s - 1.5, abs=1e-12)
    assert fleet.setpoint(0)[0] == wire.AIRSPEED_MIN_MPS and ep.counters["thrust_clamped"] == 0
    b.setpoint(2.0, thrust=1.0, compid=0)  # component 0: every component
    assert fleet.setpoint(0)[0] == wire.AIRSPEED_MAX_MPS and ep.counters["thrust_clamped"] == 0
    b.setpoint(2.0, thrust=-0.5, psi=0.4)
    assert fleet.setpoint(0)[0] == wire.AIRSPEED_MIN_MPS and ep.counters["thrust_clamped"] == 1
    b.setpoint(2.0, thrust=1.25, psi=0.4)
    assert fleet.setpoint(0)[0] == wire.AIRSPEED_MAX_MPS and ep.counters["thrust_clamped"] == 2
    b.setpoint(2.0, psi=1.0, target=SYSID + 1, compid=5)  # another system: counted once, as that
    b.setpoint(2.0, psi=1.0, target=1)
    b.setpoint(2.0, psi=1.0, compid=wire.GCS_COMPID)
    b.setpoint(2.0, psi=1.0, compid=2)
    assert (ep.counters["other_sysid"], ep.counters["other_compid"]) == (2, 2)
    assert fleet.setpoint(0)[3] == pytest.approx(0.4, abs=1e-6) and ep.counters["setpoints_applied"] == 4
    for _ in range(2):
        b.setpoint(
            2.0,
            mask=wire.TYPEMASK_BODY_RATES_IGNORE
            | wire.TYPEMASK_ATTITUDE_IGNORE
            | wire.TYPEMASK_THROTTLE_IGNORE,
        )
    assert ep.counters["empty_setpoints"] == 2 and ep.counters["setpoints_applied"] == 4
    assert fleet.setpoint(1) == other


def test_thrust_body_set_without_the_extension(design):
    """THRUST_BODY_SET: a MAVLink 2 frame whose thrust_body was truncated away carries zeros
    (the minimum speed); a MAVLink 1 frame has none, so its plain thrust is flown."""
    mask = wire.TYPEMASK_BODY_RATES_IGNORE | wire.TYPEMASK_THRUST_BODY_SET
    for version, speed in ((2, wire.AIRSPEED_MIN_MPS), (1, wire.thrust_to_airspeed(0.75))):
        fleet = batch(design)
        b = Bench(fleet, version=version)
        b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
        b.setpoint(0.0, psi=0.2, thrust=0.75, mask=mask)
        assert (
            fleet.setpoint(0)[0] == pytest.approx(speed, abs=1e-5) and b.ep.counters["setpoints_applied"] == 1
        )
    frame = bytearray(
        b.codec.pack(b.mav.set_attitude_target_encode(0, SYSID, 1, mask, [1, 0, 0, 0], 0, 0, 0, 0.5))
    )
    assert frame[0] == 0xFE  # the last one was MAVLink 1
    b2 = Bench(batch(design))
    b2.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    v2 = bytearray(
        b2.codec.pack(b2.mav.set_attitude_target_encode(0, SYSID, 1, mask, [1, 0, 0, 0], 0, 0, 0, 0.5))
    )
    payload = bytes(v2[10:-2]).ljust(39, b"\x00") + struct.pack("<f", 0.25)
    header = bytes([0xFD, len(payload)]) + bytes(v2[2:10])
    crc = mavlink.x25crc(
        header[1:] + payload + bytes([mavlink.MAVLink_set_attitude_target_message.crc_extra])
    ).crc
    b2.ep.receive(header + payload + struct.pack("<H", crc), 0.0)
    assert b2.batch.setpoint(0)[0] == pytest.approx(wire.thrust_to_airspeed(0.25), abs=1e-5)


def ardupilot_bench(design):
    fleet = batch(design, command_profiles=("ardupilot", "ardupilot"))
    b = Bench(fleet)
    b.mode(0.0, wire.CUSTOM_MODE_GUIDED)
    return fleet, b


def test_ardupilot_profile_reads_each_axis_alone(design):
    fleet, b = ardupilot_bench(design)
    ep = b.ep
    other = fleet.setpoint(1)
    U0, phi0, theta0, psi0 = fleet.setpoint(0)
    att_ignore = wire.TYPEMASK_ATTITUDE_IGNORE | wire.TYPEMASK_THROTTLE_IGNORE
    angles = (math.radians(10.0), math.radians(5.0), math.radians(60.0))
    b.setpoint(1.0, *angles, mask=att_ignore | 0b101)  # pitch-rate bit clear: pitch only
    assert fleet.setpoint(0) == pytest.approx((U0, phi0, angles[1], psi0), abs=1e-6)
    b.setpoint(1.0, *angles, mask=att_ignore | 0b011)  # yaw only
    assert fleet.setpoint(0) == pytest.approx((U0, phi0, angles[1], angles[2]), abs=1e-6)
    b.setpoint(1.0, *angles, mask=att_ignore | 0b110)  # roll only
    assert fleet.setpoint(0) == pytest.approx((U0, angles[0], angles[1], angles[2]), abs=1e-6)
    assert not fleet.throttle_until_s[0] > 0.0  # no throttle taken yet
    # throttle only: the angles stay, the throttle is forced for GUIDED_TIMEOUT
    b.setpoint(2.0, 0.0, 0.0, 0.0, thrust=0.3, mask=wire.TYPEMASK_ATTITUDE_IGNORE | 0b111)
    assert fleet.setpoint(0) == pytest.approx((U0, angles[0], angles[1], angles[2]), abs=1e-6)
    assert (
        fleet.sp_throttle[0] == pytest.approx(0.3)
        and fleet.throttle_until_s[0] == 2.0 + wire.GUIDED_TIMEOUT_S
    )
    assert ep.counters["thrust_clamped"] == 0 and ep.counters["setpoints_applied"] == 4
    b.setpoint(3.0, thrust=1.5, mask=wire.TYPEMASK_ATTITUDE_IGNORE | 0b111)
    assert fleet.sp_throttle[0] == 1.0 and ep.counters["thrust_clamped"] == 1
    b.setpoint(3.0, thrust=-0.5, mask=wire.TYPEMASK_ATTITUDE_IGNORE | 0b111)
    assert fleet.sp_throttle[0] == 0.0 and ep.counters["thrust_clamped"] == 2
    b.setpoint(3.0, mask=0xFF)
    b.setpoint(3.0, mask=0xFF)
    assert ep.counters["empty_setpoints"] == 2 and ep.counters["setpoints_applied"] == 6
    assert ep.last_setpoint_latency_s == pytest.approx(fleet.dt_s, abs=1e-9)
    assert fleet.setpoint(1) == other and not fleet.throttle_until_s[1] > 0.0  # only vehicle 0
    got = b.poll(5.01)  # the failsafe flies the last heading the profile took (60 deg)
    assert texts(got) == [(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: no setpoint 2s, hdg 060 12.5m/s")]


def test_ardupilot_profile_bad_targets_are_counted(design):
    fleet, b = ardupilot_bench(design)
    before = fleet.setpoint(0)
    b.send(b.mav.set_attitude_target_encode(0, SYSID, 1, wire.TYPEMASK_ARDUPILOT, [0, 0, 0, 0], 0, 0, 0, 0.5))
    b.send(
        b.mav.set_attitude_target_encode(
            0, SYSID, 1, wire.TYPEMASK_ATTITUDE_IGNORE | 0b111, [1, 0, 0, 0], 0, 0, 0, math.nan
        )
    )
    assert b.ep.counters["bad_setpoints"] == 2 and fleet.setpoint(0) == before
    assert b.ep.counters["setpoints_applied"] == 0 and not fleet.throttle_until_s[0] > 0.0
    b.poll(2.01)  # the bad targets did not feed the failsafe timer
    assert b.ep.failsafe


# -- incoming messages -----------------------------------------------------------------------------
def test_unhandled_messages_are_counted_and_the_rest_of_the_buffer_still_acts(design):
    b = Bench(batch(design))
    ignored = b.codec.pack(b.mav.vfr_hud_encode(12.0, 12.0, 30, 50, 100.0, 0.0))
    cmd = b.codec.pack(
        b.mav.command_long_encode(
            SYSID, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, CUSTOM, wire.CUSTOM_MODE_GUIDED, 0, 0, 0, 0, 0
        )
    )
    b.ep.receive(ignored + ignored + cmd, 0.0)
    assert b.ep.counters["ignored_messages"] == 2 and b.ep.guided


def test_heartbeats_heard(design):
    b = Bench(batch(design))
    ep = b.ep

    def heartbeat(t, sysid, compid, mav_type):
        codec = wire.WireCodec(sysid, compid)
        ep.receive(
            codec.pack(codec.mav.heartbeat_encode(mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 4)), t
        )

    for t in (1.0, 1.5):
        heartbeat(t, SYSID + 1, wire.VEHICLE_COMPID, mavlink.MAV_TYPE_FIXED_WING)  # another vehicle
        heartbeat(t, SYSID, wire.VEHICLE_COMPID, mavlink.MAV_TYPE_GCS)  # our own echo
    assert ep.counters["ignored_messages"] == 4 and ep.last_gcs_heartbeat_s is None
    heartbeat(2.0, SYSID, wire.GCS_COMPID, mavlink.MAV_TYPE_GCS)  # a GCS using our sysid: not an echo
    assert ep.last_gcs_heartbeat_s == 2.0 and ep.ground_heartbeats == 0
    heartbeat(3.0, wire.GCS_SYSID, wire.GCS_COMPID, mavlink.MAV_TYPE_GCS)
    heartbeat(4.0, wire.GCS_SYSID, wire.GCS_COMPID, mavlink.MAV_TYPE_GCS)
    assert ep.last_gcs_heartbeat_s == 4.0 and ep.ground_heartbeats == 2
    assert ep.counters["ignored_messages"] == 4


# -- parameters ------------------------------------------------------------------------------------
def test_param_request_list_is_the_whole_table_paced_and_restartable(design):
    b = Bench(batch(design), params=EndpointParams(param_rate_hz=4.0))
    b.send(b.mav.param_request_list_encode(SYSID + 1, 1), 0.0)
    b.send(b.mav.param_request_list_encode(SYSID, 5), 0.0)
    assert of(b.poll(0.0), "PARAM_VALUE") == [] and b.ep.counters["other_sysid"] == 1
    b.send(b.mav.param_request_list_encode(SYSID, 0), 1.0)
    got = {}
    for t in np.round(np.arange(1.0, 5.0, 0.125), 3):
        for pv in of(b.poll(float(t)), "PARAM_VALUE"):
            got[pv.param_index] = (float(t), pv)
    assert sorted(got) == list(range(len(PARAMS)))
    assert [got[i][0] for i in range(len(PARAMS))] == [1.0 + 0.25 * i for i in range(len(PARAMS))]
    for i, spec in enumerate(PARAMS):
        pv = got[i][1]
        assert (pv.param_id, pv.param_type, pv.param_count) == (spec.name, spec.mav_type, len(PARAMS))
    assert got[0][1].param_value == 2.0 and got[3][1].param_value == 0.0 and got[5][1].param_value == 1.0
    assert (
        got[13][1].param_value == 200.0 and got[14][1].param_value == 60.0 and got[15][1].param_value == 1.0
    )
    assert b.ep.counters["param_values_sent"] == len(PARAMS)
    # a new request restarts the list; after a long pause it goes on at its pace, without a burst
    b.send(b.mav.param_request_list_encode(0, 1), 10.0)
    assert [pv.param_index for pv in of(b.poll(10.0), "PARAM_VALUE")] == [0]
    assert [pv.param_index for pv in of(b.poll(11.5), "PARAM_VALUE")] == [
        1,
        2,
    ]  # due 10.25 = now - 1.25: caught up
    # due 11.75 = now - 0.75: within a second, the backlog goes out
    assert [pv.param_index for pv in of(b.poll(12.5), "PARAM_VALUE")] == [3, 4, 5, 6]
    b.send(b.mav.param_request_list_encode(0, 1), 20.0)
    b.poll(20.0)
    assert [pv.param_index for pv in of(b.poll(21.5), "PARAM_VALUE")] == [
        1,
        2,
    ]  # next due 20.5 = now - 1: caught up
    assert [pv.param_index for pv in of(b.poll(30.0), "PARAM_VALUE")] == [3, 4]


def test_param_request_read_by_index_and_name(design):
    b = Bench(batch(design))
    (pv,) = b.read(0.0, "", 0)
    assert (pv.param_id, pv.param_index, pv.param_value) == ("FS_LONG_TIMEOUT", 0, 2.0)
    (pv,) = b.read(0.0, "FS_LONG_ACTN", 15)  # the index wins over the name
    assert (pv.param_id, pv.param_index, pv.param_type) == ("ARMING_CHECK", 15, mavlink.MAV_PARAM_TYPE_INT32)
    (pv,) = b.read(0.0, "WP_LOITER_RAD")
    assert (pv.param_index, pv.param_value, pv.param_count) == (14, 60.0, len(PARAMS))
    assert b.read(0.0, "", 16) == [] and b.read(0.0, "NO_SUCH") == [] and b.read(0.0, "", -1) == []
    assert b.ep.counters["param_unknown"] == 3 and b.ep.counters["param_values_sent"] == 3
    b.send(b.mav.param_request_read_encode(SYSID, 2, b"FS_LONG_ACTN", -1))
    assert of(b.poll(0.0), "PARAM_VALUE") == [] and b.ep.counters["other_compid"] == 1


def test_param_set_applies_refuses_and_answers_the_value_in_force(design):
    b = Bench(batch(design))
    ep = b.ep
    got = b.param_set(0.0, "FS_LONG_ACTN", 1, mavlink.MAV_PARAM_TYPE_INT8)
    (pv,) = of(got, "PARAM_VALUE")
    assert (pv.param_id, pv.param_value, pv.param_index) == ("FS_LONG_ACTN", 1.0, 1) and texts(got) == []
    assert ep.failsafe_action == 1 and ep.counters["param_sets"] == 1
    b.param_set(0.0, "FS_LONG_ACTN", 2)  # REAL32: a tool that sends every value as a float
    assert ep.failsafe_action == 2 and ep.counters["param_sets"] == 2
    refusals = [
        ("FS_LONG_ACTN", 0, mavlink.MAV_PARAM_TYPE_INT32, 2.0, "FS_LONG_ACTN refused: type 6, not 2"),
        ("SCHED_LOOP_RATE", 50, mavlink.MAV_PARAM_TYPE_INT16, 100.0, "SCHED_LOOP_RATE refused: read-only"),
        (
            "FS_LONG_TIMEOUT",
            0.05,
            mavlink.MAV_PARAM_TYPE_REAL32,
            2.0,
            "FS_LONG_TIMEOUT refused: range 0.1..300",
        ),
    ]
    for name, value, mav_type, now, text in refusals:
        got = b.param_set(0.0, name, value, mav_type)
        (pv,) = of(got, "PARAM_VALUE")
        assert (pv.param_id, pv.param_value) == (name, now)
        assert texts(got) == [(mavlink.MAV_SEVERITY_WARNING, text)]
        assert ep.statustexts[-1] == (0.0, mavlink.MAV_SEVERITY_WARNING, text)
    assert ep.counters["param_sets_refused"] == 3 and ep.counters["param_sets"] == 2
    got = b.param_set(0.0, "NO_SUCH", 1.0)
    assert of(got, "PARAM_VALUE") == [] and texts(got) == [
        (mavlink.MAV_SEVERITY_WARNING, "Unknown parameter NO_SUCH")
    ]
    assert ep.statustexts[-1] == (0.0, mavlink.MAV_SEVERITY_WARNING, "Unknown parameter NO_SUCH")
    b.send(b.mav.param_set_encode(SYSID, 1, b"\xe9T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert texts(b.poll(0.0)) == [(mavlink.MAV_SEVERITY_WARNING, "Unknown parameter ?T")]  # ASCII on the wire
    assert ep.statustexts[-1][2] == "Unknown parameter \ufffdT"
    assert ep.counters["param_unknown"] == 2 and ep.counters["param_values_sent"] == 5
    b.send(b.mav.param_set_encode(SYSID + 1, 1, b"FS_LONG_ACTN", 0, mavlink.MAV_PARAM_TYPE_INT8))
    assert of(b.poll(0.0), "PARAM_VALUE") == [] and ep.failsafe_action == 2


def test_stream_rate_parameters_drive_the_streams(design):
    fleet = batch(design)
    b = Bench(fleet, params=EndpointParams(sys_status_rate_hz=0.0))
    b.poll(0.0)
    b.param_set(0.0, "SR0_POSITION", -1.0)
    assert b.value("SR0_POSITION") == -1.0
    for _ in range(20):  # the next GPS fix
        fleet.tick()
    assert of(b.poll(0.5), "GLOBAL_POSITION_INT") == []
    got = b.param_set(0.5, "SR0_POSITION", 0.0)  # one per fix again: the new fix, once
    assert len(of(got, "GLOBAL_POSITION_INT")) == 1 and of(b.poll(0.5), "GLOBAL_POSITION_INT") == []
    assert b.value("SR0_POSITION") == 0.0
    got = b.param_set(0.5, "SR0_EXTRA1", 4.0)  # due from the fleet's time (0.2 s): at once, then 0.75 s
    assert len(of(got, "ATTITUDE")) == 1 and b.value("SR0_EXTRA1") == 4.0
    assert [len(of(b.poll(t), "ATTITUDE")) for t in (0.5, 0.74, 0.75)] == [0, 0, 1]
    b.param_set(1.0, "SR0_EXTRA1", 0.0)
    assert (
        b.value("SR0_EXTRA1") == 0.0 and [m for t in (1.0, 1.3, 2.0) for m in of(b.poll(t), "ATTITUDE")] == []
    )
    got = b.param_set(2.0, "SR0_EXT_STAT", 2.0)
    assert len(of(got, "SYS_STATUS")) == 1
    assert [len(of(b.poll(t), "SYS_STATUS")) for t in (2.0, 2.4, 2.5)] == [0, 0, 1]
    b.param_set(3.0, "SR0_EXT_STAT", 0.0)
    assert b.value("SR0_EXT_STAT") == 0.0 and of(b.poll(5.0), "SYS_STATUS") == []


# -- LOITER / RTL navigation -----------------------------------------------------------------------
def test_loiter_centre_is_the_fix_dead_reckoned_to_the_switch(design):
    fleet = batch(design)
    b = Bench(fleet)
    fix = fleet.latest_fix(0)
    b.mode(0.4, wire.CUSTOM_MODE_LOITER)
    here = fix.pos_ned_m + fix.vel_ned_mps * 0.4
    assert b.ep.nav.target.centre_ne_m == pytest.approx((here[0], here[1]), abs=1e-9)
    assert b.ep.nav.target.radius_m == 60.0
    for _ in range(30):
        fleet.tick()
    fix = fleet.latest_fix(0)
    assert fix.time_s == pytest.approx(0.2)
    b.mode(0.1, wire.CUSTOM_MODE_LOITER)  # a fix newer than the switch: not dead-reckoned back
    assert b.ep.nav.target.centre_ne_m == pytest.approx((fix.pos_ned_m[0], fix.pos_ned_m[1]), abs=1e-9)
    b.mode(0.1, wire.CUSTOM_MODE_RTL)
    assert b.ep.nav.target.centre_ne_m == (0.0, 0.0)


def test_loiter_flies_cruise_speed_level_at_its_height_and_takes_a_new_radius(design):
    fleet = batch(design)
    other = fleet.setpoint(1)
    b = Bench(fleet)
    b.param_set(0.0, "AIRSPEED_CRUISE", 14.0)
    b.mode(0.0, wire.CUSTOM_MODE_LOITER)
    b.poll(0.0)
    assert fleet.setpoint(1) == other
    U, phi, theta, psi = fleet.setpoint(0)
    fix = fleet.latest_fix(0)
    assert (U, phi) == (14.0, 0.0)
    assert theta == pytest.approx(fleet.airframe.theta0_rad, abs=1e-9)  # at the height where it was entered
    target = LoiterTarget((float(fix.pos_ned_m[0]), float(fix.pos_ned_m[1])), 60.0)
    expect = loiter_heading(
        (float(fix.pos_ned_m[0]), float(fix.pos_ned_m[1])),
        target,
        fix.ground_speed_mps,
        fleet.shaper.p.k_psi_per_s,
    )
    assert psi == pytest.approx(expect, abs=1e-12)
    b.send(b.mav.param_set_encode(SYSID, 1, b"WP_LOITER_RAD", -80, mavlink.MAV_PARAM_TYPE_INT16), 0.05)
    assert b.ep.loiter_radius_m == -80.0 and b.ep.nav.target.radius_m == 60.0  # taken at the next poll
    b.poll(0.05)
    assert b.ep.nav.target == LoiterTarget(target.centre_ne_m, -80.0)
    fleet.set_setpoint(0, 10.0, 0.0, 0.0, 0.0)
    b.poll(0.07)  # the navigation runs at 10 Hz: nothing new before 0.1 s
    assert fleet.setpoint(0) == (10.0, 0.0, 0.0, 0.0)
    b.poll(0.1)
    assert fleet.setpoint(0)[0] == 14.0


def test_navigation_on_a_minimal_fleet_uses_at_least_1_m_s_and_holds_the_height():
    fix = stub_fix(speed=0.2)
    fleet = StubFleet(fix)
    ep = VehicleEndpoint(fleet, 0, SYSID, params=EndpointParams(failsafe_action=2))
    ep.receive(_mode_frame(wire.CUSTOM_MODE_LOITER), 0.5)
    here = fix.pos_ned_m + fix.vel_ned_mps * 0.5
    assert ep.nav.target.centre_ne_m == pytest.approx((here[0], here[1]))
    fleet.fix = stub_fix(t=0.5, pos=(here[0], here[1], -70.0), speed=0.2)  # 10 m below where it was entered
    ep.poll(0.5)
    U, phi, theta, psi = fleet.sp[0]
    assert (U, phi) == (12.5, 0.0)
    assert theta == height_hold_pitch(80.0, 70.0, 0.04) > 0.04
    target = LoiterTarget((float(here[0]), float(here[1])), 60.0)
    assert psi == pytest.approx(loiter_heading((float(here[0]), float(here[1])), target, 1.0, 2.0), abs=1e-12)
    fleet.fix = None
    fleet.sp[0] = (11.0, 0.0, 0.0, 0.0)
    ep.poll(1.0)  # no fix: the setpoint stays
    assert fleet.sp[0] == (11.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("action, mode", [(2, Mode.LOITER), (1, Mode.RTL)])
def test_a_failsafe_loiter_before_the_first_fix_circles_home_at_the_first_fixs_height(action, mode):
    """A failsafe LOITER / RTL entered before any fix circles home and holds the height where
    the first fix finds the vehicle. (It held 0 m: the vehicle found at 80 m pitched down
    towards the ground, with the height hold's full nose-down pitch.)"""
    fleet = StubFleet(None)
    ep = VehicleEndpoint(
        fleet, 0, SYSID, params=EndpointParams(failsafe_action=action, initial_mode="GUIDED")
    )
    ep.poll(2.5)
    assert ep.mode.state is mode and ep.nav.target.centre_ne_m == (0.0, 0.0)
    assert ep.statustexts[-1][2] == f"Failsafe: no setpoint 2s, {mode.name}"
    fleet.fix = stub_fix(t=2.6, pos=(30.0, 0.0, -80.0))
    ep.poll(2.6)
    assert fleet.sp[0][2] == height_hold_pitch(80.0, 80.0, 0.04) == 0.04  # level at 80 m: trim pitch
    assert height_hold_pitch(0.0, 80.0, 0.04) < 0.04  # what holding 0 m would have commanded
    fleet.fix = stub_fix(t=2.7, seq=1, pos=(31.0, 0.0, -78.0))  # 2 m below the held height
    ep.poll(2.7)
    assert fleet.sp[0][2] == height_hold_pitch(80.0, 78.0, 0.04) > 0.04  # climbs back to 80 m


# -- a minimal fleet -------------------------------------------------------------------------------
def _mode_frame(custom: int, codec=None) -> bytes:
    codec = codec or wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    return codec.pack(
        codec.mav.command_long_encode(SYSID, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, CUSTOM, custom, 0, 0, 0, 0, 0)
    )


def test_a_fleet_without_params_profiles_or_batched_fixes():
    fleet = StubFleet(stub_fix())
    ep = VehicleEndpoint(fleet, 0, SYSID)
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    assert ep.origin_lla == (0.0, 0.0, 0.0) and ep.avionics == "ideal"
    got = codec.parse(ep.poll(0.0))
    assert [m.get_type() for m in got] == ["HEARTBEAT", "GLOBAL_POSITION_INT", "SYS_STATUS"]
    assert of(got, "GLOBAL_POSITION_INT")[0].relative_alt == 80_000
    assert codec.parse(ep.poll(0.1)) == []  # the same fix: not again
    fleet.fix = stub_fix(t=0.2, seq=1)
    assert [m.get_type() for m in codec.parse(ep.poll(0.2))] == ["GLOBAL_POSITION_INT"]
    ep.receive(
        codec.pack(
            codec.mav.command_long_encode(SYSID, 1, mavlink.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
        ),
        0.3,
    )
    (home,) = of(codec.parse(ep.poll(0.3)), "HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (0, 0, 0)
    ep.receive(_mode_frame(wire.CUSTOM_MODE_GUIDED, codec), 0.3)
    q = list(wire.euler_to_quaternion(0.0, 0.0, 1.0))
    ep.receive(
        codec.pack(
            codec.mav.set_attitude_target_encode(
                300, SYSID, 1, wire.TYPEMASK_BODY_RATES_IGNORE, q, 0, 0, 0, 0.75
            )
        ),
        0.3,
    )
    assert fleet.sp[0] == pytest.approx(
        (wire.thrust_to_airspeed(0.75), 0.0, 0.0, 1.0), abs=1e-6
    )  # profile "paper"
    p = EndpointParams(origin_lla=ORIGIN)
    ep = VehicleEndpoint(fleet, 0, SYSID, params=p)
    assert ep.origin_lla == ORIGIN
    assert of(codec.parse(ep.poll(0.3)), "GLOBAL_POSITION_INT")[0].relative_alt == 40_000


# -- what goes out ---------------------------------------------------------------------------------
def test_the_tx_queue_limit_drops_whole_frames_and_counts_them(design):
    probe = wire.WireCodec(SYSID, wire.VEHICLE_COMPID)
    ack_len = len(probe.pack(probe.mav.command_ack_encode(400, 0, 0, 0, wire.GCS_SYSID, wire.GCS_COMPID)))
    b = Bench(batch(design), params=EndpointParams(tx_queue_limit_bytes=2 * ack_len))
    b.poll(0.0)  # the first heartbeat, position and SYS_STATUS
    c = b.ep.counters
    frames, sent, dropped = c["tx_frames"], c["tx_bytes"], c["tx_overflow_bytes"]
    arm = b.codec.pack(
        b.mav.command_long_encode(SYSID, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    )
    b.ep.receive(arm * 3, 0.5)  # three acks queued without a poll: two fit exactly, the third is dropped
    assert (c["tx_frames"] - frames, c["tx_bytes"] - sent, c["tx_overflow_bytes"] - dropped) == (
        2,
        2 * ack_len,
        ack_len,
    )
    out = b.ep.poll(0.5)
    assert len(out) == 2 * ack_len and [m.get_type() for m in b.codec.parse(out)] == ["COMMAND_ACK"] * 2
    assert b.ep.poll(0.6) == b""


def test_a_tdma_slot_holds_what_is_said_until_the_slot_and_keeps_its_phase(design):
    b = Bench(batch(design), params=EndpointParams(tx_slot_period_s=0.5))
    assert [m.get_type() for m in b.poll(0.0)][:1] == ["HEARTBEAT"]
    b.send(
        b.mav.command_long_encode(SYSID, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), 0.2
    )
    assert b.ep.poll(0.2) == b"" and b.ep.poll(0.49) == b""  # held: nothing at all goes out
    assert [m.get_type() for m in b.poll(0.5)] == ["COMMAND_ACK"]
    b.command(0.7, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert of(b.poll(1.3), "COMMAND_ACK")  # late: sent at once, the next slot is 1.5
    b.command(1.4, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert b.poll(1.45) == [] and of(b.poll(1.5), "COMMAND_ACK")


def test_signed_endpoint_signs_what_it_sends_and_drops_unsigned_commands(design):
    key = bytes(range(32))
    signing = LinkSigning(key, lambda: 3_000_000_000_000)
    fleet = batch(design)
    b = Bench(fleet, signing=signing)
    out = b.ep.poll(0.0)
    assert out[0] == 0xFD and out[2] & mavlink.MAVLINK_IFLAG_SIGNED
    b.send(
        b.mav.command_long_encode(
            SYSID, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, CUSTOM, wire.CUSTOM_MODE_GUIDED, 0, 0, 0, 0, 0
        )
    )
    assert not b.ep.guided and b.ep.counters["signing_unsigned"] == 1 and b.ep.counters["commands"] == 0
