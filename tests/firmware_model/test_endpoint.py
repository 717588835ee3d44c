"""The vehicle's MAVLink endpoint (firmware_model/firmware/endpoint.py) with in-memory bytes.

A ground-station codec (sysid 255, compid 190, ``link.wire``) talks to the endpoint of one
vehicle of a real ``VehicleBatch``; no sockets, no clock: ``now_s`` is the fleet's time.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from firmware_model.firmware.command_shaper import ShaperParams
from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire
from link.wire import mavlink

SYSID = 7


class Gcs:
    """The ground side of an in-memory link to one endpoint, ticking the fleet itself."""

    def __init__(self, fleet, ep: VehicleEndpoint, version: int = 2) -> None:
        self.batch = fleet
        self.ep = ep
        self.codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, version)
        self.mav = self.codec.mav
        self.rx: list = []  # (time_s, message)

    def send(self, msg) -> None:
        self.ep.receive(self.codec.pack(msg), self.batch.time_s)

    def send_raw(self, data: bytes) -> None:
        self.ep.receive(data, self.batch.time_s)

    def run(self, duration_s: float, every_tick=None) -> list:
        """Tick the fleet for ``duration_s`` and poll the endpoint after each tick."""
        start = len(self.rx)
        self._poll()
        for _ in range(int(round(duration_s / self.batch.dt_s))):
            if every_tick is not None:
                every_tick(self.batch.time_s)
            self.batch.tick()
            self._poll()
        return self.rx[start:]

    def _poll(self) -> None:
        out = self.ep.poll(self.batch.time_s)
        for m in self.codec.parse(out):
            self.rx.append((self.batch.time_s, m))

    def of(self, kind: str, msgs=None) -> list:
        return [m for _, m in (self.rx if msgs is None else msgs) if m.get_type() == kind]

    def command(self, command: int, *params: float, target: int = SYSID):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(target, 1, command, 0, *p))
        got = self.run(0.0)
        acks = [m for m in self.of("COMMAND_ACK", got) if m.command == command]
        return (acks[-1] if acks else None), got

    def guided(self):
        ack, _ = self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_GUIDED
        )
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        return ack

    def setpoint(
        self,
        phi=0.0,
        theta=0.0,
        psi=0.0,
        U=12.5,
        mask=wire.TYPEMASK_BODY_RATES_IGNORE,
        target=SYSID,
        thrust=None,
    ):
        q = wire.euler_to_quaternion(phi, theta, psi)
        t = wire.airspeed_to_thrust(U) if thrust is None else thrust
        self.send(
            self.mav.set_attitude_target_encode(
                int(self.batch.time_s * 1000), target, 1, mask, list(q), 0, 0, 0, t
            )
        )


@pytest.fixture(scope="module")
def design():
    """The servo design is the slow part of building a VehicleBatch; share it across tests."""
    return VehicleBatch([InitialCondition()], VehicleParams()).design


def make(design, params: EndpointParams | None = None, version: int = 2, heading_deg: float = 30.0):
    fleet = VehicleBatch(
        [
            InitialCondition((0.0, 0.0, -100.0), math.radians(heading_deg)),
            InitialCondition((0.0, 50.0, -100.0), 0.0),
        ],
        VehicleParams(),
        rng=np.random.default_rng(1),
        design=design,
    )
    ep = VehicleEndpoint(fleet, 0, SYSID, version, params)
    return fleet, ep, Gcs(fleet, ep, version)


# -- identity and telemetry --------------------------------------------------------------------
def test_heartbeat_at_one_hz_says_fixed_wing_armed_cruise(design):
    fleet, ep, gcs = make(design)
    got = gcs.run(3.0)
    hbs = gcs.of("HEARTBEAT", got)
    times = [t for t, m in got if m.get_type() == "HEARTBEAT"]
    assert len(hbs) == 4 and np.allclose(np.diff(times), 1.0)  # t = 0, 1, 2, 3 s
    hb = hbs[0]
    assert hb.get_srcSystem() == SYSID and hb.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING
    status = wire.decode_heartbeat(hb)
    assert status.armed and not status.guided and not status.failsafe and status.mode_name == "CRUISE"
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE


def test_one_global_position_int_per_gps_fix_with_the_fix_values(design):
    fleet, ep, gcs = make(design)
    fixes = []

    def watch(_t):
        f = fleet.latest_fix(0)
        if f is not None and (not fixes or fixes[-1].fix_seq != f.fix_seq):
            fixes.append(f)

    got = gcs.run(2.0, every_tick=watch)
    watch(None)
    gpis = gcs.of("GLOBAL_POSITION_INT", got)
    rate = VehicleParams().gps_rate_hz
    assert abs(len(gpis) - 2.0 * rate) <= 1
    assert len(gpis) == len(fixes)
    for m, f in zip(gpis, fixes):
        pos = wire.GlobalPosition.from_msg(m)
        assert abs(pos.lat_deg - f.lat_deg) <= 1e-7 and abs(pos.lon_deg - f.lon_deg) <= 1e-7
        assert abs(pos.alt_m - f.alt_m) <= 1e-3
        assert abs(pos.relative_alt_m - (f.alt_m - fleet.params.origin_lla[2])) <= 1e-3
        assert np.allclose(pos.vel_ned_mps, f.vel_ned_mps, atol=0.006)
        assert abs(math.remainder(pos.course_rad - f.course_rad, 2 * math.pi)) <= math.radians(0.006)
        assert abs(pos.time_s - f.time_s) <= 5e-4
    # flying north-east at 30 deg, trim speed
    last = wire.GlobalPosition.from_msg(gpis[-1])
    assert abs(math.degrees(last.course_rad) - 30.0) < 2.0
    assert abs(math.hypot(*last.vel_ned_mps[:2]) - fleet.trim_speed_mps) < 0.5


def test_position_rate_is_configurable(design):
    fleet, ep, gcs = make(design, EndpointParams(position_rate_hz=2.0))
    got = gcs.run(3.0)
    assert len(gcs.of("GLOBAL_POSITION_INT", got)) in (6, 7)


def test_attitude_on_request_and_stopped(design):
    fleet, ep, gcs = make(design)
    assert gcs.of("ATTITUDE", gcs.run(1.0)) == []
    ack, _ = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 100_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    got = gcs.run(2.0)
    att = gcs.of("ATTITUDE", got)
    times = [t for t, m in got if m.get_type() == "ATTITUDE"]
    assert len(att) == 20 and np.allclose(np.diff(times), 0.1)
    assert abs(att[-1].yaw - fleet.truth.euler_rad[0, 2]) < 0.01
    ack, _ = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.of("ATTITUDE", gcs.run(1.0)) == []
    ack, got = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_ATTITUDE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and len(gcs.of("ATTITUDE", got)) == 1
    ack, _ = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_VFR_HUD, 100_000)
    assert ack.result == mavlink.MAV_RESULT_DENIED  # a message this vehicle does not send


def test_request_autopilot_version_and_home(design):
    fleet, ep, gcs = make(design)
    ack, got = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (wire.GCS_SYSID, wire.GCS_COMPID)
    (av,) = gcs.of("AUTOPILOT_VERSION", got)
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert av.uid == SYSID
    ack, got = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    (home,) = gcs.of("HOME_POSITION", got)
    lat, lon, alt = fleet.params.origin_lla
    assert (home.latitude, home.longitude, home.altitude) == (
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1e3),
    )
    ack, got = gcs.command(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and gcs.of("AUTOPILOT_VERSION", got)


def test_unsupported_command_and_commands_for_other_systems(design):
    fleet, ep, gcs = make(design)
    ack, _ = gcs.command(mavlink.MAV_CMD_NAV_TAKEOFF)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert ep.counters["unsupported_commands"] == 1
    ack, _ = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, wire.CUSTOM_MODE_GUIDED, target=SYSID + 1)
    assert ack is None and ep.counters["other_sysid"] == 1 and not ep.guided
    ack, _ = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, wire.CUSTOM_MODE_GUIDED, target=0)  # broadcast
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ep.guided


def test_arm_accepted_disarm_refused_in_flight(design):
    fleet, ep, gcs = make(design)
    ack, _ = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    ack, got = gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert any(b"Disarm refused" in m.text.encode() for m in gcs.of("STATUSTEXT", got))
    assert wire.decode_heartbeat(gcs.of("HEARTBEAT", gcs.run(1.0))[-1]).armed


# -- modes ---------------------------------------------------------------------------------------
def test_mode_switches_by_command_long_and_set_mode(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    assert wire.decode_heartbeat(gcs.of("HEARTBEAT", gcs.run(1.0))[-1]).mode_name == "GUIDED"
    ack, _ = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)
    assert ack.result == mavlink.MAV_RESULT_DENIED and ep.guided
    gcs.send(
        gcs.mav.set_mode_encode(SYSID, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_CRUISE)
    )
    acks = gcs.of("COMMAND_ACK", gcs.run(0.0))
    assert (
        acks[-1].command == mavlink.MAVLINK_MSG_ID_SET_MODE and acks[-1].result == mavlink.MAV_RESULT_ACCEPTED
    )
    assert not ep.guided


# -- setpoints -----------------------------------------------------------------------------------
def test_setpoint_refused_unless_guided(design):
    fleet, ep, gcs = make(design)
    before = fleet.setpoint(0)
    gcs.setpoint(psi=1.0, U=15.0)
    assert fleet.setpoint(0) == before and ep.counters["setpoint_not_guided"] == 1


def test_setpoint_becomes_fleet_setpoint(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    gcs.setpoint(phi=0.2, theta=0.05, psi=-2.5, U=14.0)
    U, phi, theta, psi = fleet.setpoint(0)
    assert math.isclose(U, 14.0, abs_tol=1e-5)
    assert math.isclose(phi, 0.2, abs_tol=1e-6) and math.isclose(theta, 0.05, abs_tol=1e-6)
    assert math.isclose(psi, -2.5, abs_tol=1e-6)
    assert fleet.setpoint(1)[3] == 0.0  # the other vehicle is untouched
    assert ep.counters["setpoints_applied"] == 1


def test_type_mask_ignore_bits(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    gcs.setpoint(phi=0.1, theta=0.02, psi=1.0, U=13.0)
    gcs.setpoint(psi=2.0, U=16.0, mask=7 | wire.TYPEMASK_ATTITUDE_IGNORE)
    U, phi, theta, psi = fleet.setpoint(0)
    assert math.isclose(U, 16.0, abs_tol=1e-5) and math.isclose(psi, 1.0, abs_tol=1e-6)
    gcs.setpoint(psi=-1.0, U=10.0, mask=7 | wire.TYPEMASK_THROTTLE_IGNORE)
    U, phi, theta, psi = fleet.setpoint(0)
    assert math.isclose(U, 16.0, abs_tol=1e-5) and math.isclose(psi, -1.0, abs_tol=1e-6)
    gcs.setpoint(psi=0.5, mask=0xFF)
    assert fleet.setpoint(0)[3] == psi and ep.counters["empty_setpoints"] == 1


def test_thrust_body_set_uses_the_extension(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    frame = bytearray(
        gcs.codec.pack(
            gcs.mav.set_attitude_target_encode(
                0,
                SYSID,
                1,
                7 | wire.TYPEMASK_THRUST_BODY_SET,
                list(wire.euler_to_quaternion(0, 0, 0.3)),
                0,
                0,
                0,
                0.0,
            )
        )
    )
    payload = bytes(frame[10:-2]) + struct.pack("<f", 1.0)  # thrust_body[0] = 1.0 -> max speed
    header = bytes([0xFD, len(payload)]) + bytes(frame[2:10])
    crc = mavlink.x25crc(
        header[1:] + payload + bytes([mavlink.MAVLink_set_attitude_target_message.crc_extra])
    ).crc
    gcs.send_raw(header + payload + struct.pack("<H", crc))
    assert math.isclose(fleet.setpoint(0)[0], wire.AIRSPEED_MAX_MPS)


def test_setpoint_addressing_and_bad_values(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    before = fleet.setpoint(0)
    gcs.setpoint(psi=1.0, target=SYSID + 1)
    assert fleet.setpoint(0) == before and ep.counters["other_sysid"] == 1
    gcs.send(gcs.mav.set_attitude_target_encode(0, SYSID, 191, 7, [1, 0, 0, 0], 0, 0, 0, 0.5))
    assert ep.counters["other_compid"] == 1
    gcs.send(gcs.mav.set_attitude_target_encode(0, SYSID, 1, 7, [0, 0, 0, 0], 0, 0, 0, 0.5))
    gcs.send(gcs.mav.set_attitude_target_encode(0, SYSID, 1, 7, [1, 0, 0, 0], 0, 0, 0, float("nan")))
    assert fleet.setpoint(0) == before and ep.counters["bad_setpoints"] == 2
    gcs.setpoint(psi=1.0, target=0)  # broadcast is accepted (PX4 rule)
    assert math.isclose(fleet.setpoint(0)[3], 1.0, abs_tol=1e-6)
    gcs.setpoint(psi=1.0, thrust=1.7)
    assert fleet.setpoint(0)[0] == wire.AIRSPEED_MAX_MPS and ep.counters["thrust_clamped"] == 1


# -- failsafe ------------------------------------------------------------------------------------
def test_failsafe_engages_after_timeout_and_clears_on_setpoints(design):
    timeout = 1.5
    fleet, ep, gcs = make(design, EndpointParams(failsafe_timeout_s=timeout))
    gcs.guided()
    last = {}

    def stream(t):
        if round(t * 100) % 25 == 0:  # 4 Hz
            gcs.setpoint(phi=0.1, psi=1.2, U=15.0)
            last["t"] = fleet.time_s

    gcs.run(1.0, every_tick=stream)
    assert not ep.failsafe
    t_last = last["t"]
    got = gcs.run(timeout + 1.0)
    texts = [(t, m) for t, m in got if m.get_type() == "STATUSTEXT"]
    assert len(texts) == 1
    t_fs, msg = texts[0]
    assert msg.severity == mavlink.MAV_SEVERITY_CRITICAL and "Failsafe" in msg.text
    assert timeout < t_fs - t_last <= timeout + fleet.dt_s + 1e-9
    assert ep.failsafe and ep.counters["failsafe_engaged"] == 1
    U, phi, theta, psi = fleet.setpoint(0)
    assert U == fleet.trim_speed_mps and phi == 0.0 and math.isclose(psi, 1.2, abs_tol=1e-6)
    assert math.isclose(theta, fleet.airframe.theta0_rad, abs_tol=1e-9)
    hb = [m for t, m in got if m.get_type() == "HEARTBEAT" and t > t_fs][-1]
    st = wire.decode_heartbeat(hb)
    assert st.failsafe and not st.guided and hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    # new setpoints resume GUIDED, announced
    gcs.setpoint(psi=-0.5, U=13.0)
    got = gcs.run(1.0)
    assert not ep.failsafe and ep.counters["failsafe_cleared"] == 1
    assert any("cleared" in m.text for m in gcs.of("STATUSTEXT", got))
    assert math.isclose(fleet.setpoint(0)[3], -0.5, abs_tol=1e-6)
    hb = gcs.of("HEARTBEAT", got)[-1]
    assert wire.decode_heartbeat(hb).guided and hb.system_status == mavlink.MAV_STATE_ACTIVE


def test_failsafe_timer_starts_at_the_switch_to_guided(design):
    fleet, ep, gcs = make(design)
    gcs.run(5.0)
    assert not ep.failsafe  # no timer outside GUIDED
    gcs.guided()
    t0 = fleet.time_s
    gcs.run(1.9)
    assert not ep.failsafe
    gcs.run(0.2)
    assert ep.failsafe and ep.mode.since_s - t0 > EndpointParams().failsafe_timeout_s


# -- bad input -----------------------------------------------------------------------------------
def test_garbage_crc_and_truncation_are_counted_and_valid_setpoints_still_apply(design):
    fleet, ep, gcs = make(design)
    gcs.guided()
    good = [
        gcs.codec.pack(
            gcs.mav.set_attitude_target_encode(
                0, SYSID, 1, 7, list(wire.euler_to_quaternion(0, 0, k / 10)), 0, 0, 0, 0.5
            )
        )
        for k in range(1, 5)
    ]
    bad_crc = bytearray(good[0])
    bad_crc[15] ^= 0xFF
    gcs.send_raw(b"\x55" * 17 + good[0])
    gcs.send_raw(bytes(bad_crc) + good[1])
    gcs.send_raw(good[2][:30])
    gcs.send_raw(good[3])
    c = ep.counters
    assert (c["garbage_bytes"], c["crc_errors"], c["truncated_frames"]) == (17, 1, 1)
    assert c["setpoints_applied"] == 3
    assert math.isclose(fleet.setpoint(0)[3], 0.4, abs_tol=1e-6)
    unknown = struct.pack("<BBBBBBBHB", 0xFD, 2, 0, 0, 0, 255, 190, 0xBEEF, 0) + b"\x01\x02\x00\x00"
    gcs.send_raw(unknown)
    assert c["unknown_msgids"] == 1


def test_mavlink1_endpoint_sends_v1(design):
    fleet, ep, gcs = make(design, version=1)
    gcs.run(0.0)
    out = ep.poll(fleet.time_s + 1.0)
    assert out[0] == 0xFE and len(out) >= 17
    gcs.guided()
    gcs.setpoint(psi=0.7)  # v1 SET_ATTITUDE_TARGET from the ground
    assert math.isclose(fleet.setpoint(0)[3], 0.7, abs_tol=1e-6)


# -- the contract matches the firmware -------------------------------------------------------
def test_wire_speed_range_is_the_shapers_and_trim_is_the_airframes(design):
    fleet, ep, gcs = make(design)
    sp = ShaperParams()
    assert (wire.AIRSPEED_MIN_MPS, wire.AIRSPEED_MAX_MPS) == (sp.U_min_mps, sp.U_max_mps)
    assert wire.AIRSPEED_TRIM_MPS == fleet.trim_speed_mps == fleet.airframe.U0_mps


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"failsafe_timeout_s": 0.0}, "failsafe_timeout_s"),
        ({"heartbeat_rate_hz": float("nan")}, "heartbeat_rate_hz"),
        ({"position_rate_hz": -1.0}, "position_rate_hz"),
        ({"initial_mode": "AUTO"}, "initial_mode"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EndpointParams(**kwargs)


def test_bad_sysid_is_refused(design):
    fleet = VehicleBatch([InitialCondition()], VehicleParams(), design=design)
    for sysid in (0, 251, 255):
        with pytest.raises(ValueError, match="sysid"):
            VehicleEndpoint(fleet, 0, sysid)


def test_refused_mode_changes_keep_memory_bounded(design):
    """Regression: a flood of refused mode changes grew the STATUSTEXT log
    7.5 MiB/s; the latest STATUSTEXT_KEEP are kept and every one is counted."""
    from firmware_model.firmware.endpoint import STATUSTEXT_KEEP

    fleet, ep, gcs = make(design)
    for _ in range(500):
        ack, _ = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 99)  # custom mode 99: refused
        assert ack.result == mavlink.MAV_RESULT_DENIED
    assert len(ep.statustexts) == STATUSTEXT_KEEP and ep.counters["statustexts"] == 500
    assert "Mode change refused" in ep.statustexts[-1][2]
