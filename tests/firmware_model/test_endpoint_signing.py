"""The vehicle endpoint with a signing key: only correctly signed frames act.

A signing ground codec (``link.wire.WireCodec`` with a ``LinkSigning``) and pymavlink's own
signing (the reference implementation) talk to one vehicle of a real ``VehicleBatch``; an
attacker sends the same messages unsigned, signed with another key, and replayed. No sockets:
``now_s`` is the fleet's time, and the signing clock is derived from it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from firmware_model.firmware.endpoint import VehicleEndpoint
from firmware_model.firmware.mode import Mode
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire
from link.signing import TICKS_PER_S, LinkSigning, Signer
from link.wire import mavlink

SYSID = 7
KEY = bytes(range(32))
OTHER_KEY = bytes(range(100, 132))
T0 = 3_000_000_000_000  # 10 us units since 2015 (mid 2024)
REJECTED = ("signing_unsigned", "signing_bad_signature", "signing_replay", "signing_too_old")


@pytest.fixture(scope="module")
def design():
    return VehicleBatch([InitialCondition()], VehicleParams()).design


class Link:
    """One signed vehicle, its signing ground codec and an attacker's unsigned codec."""

    def __init__(self, design, key: bytes = KEY) -> None:
        self.batch = VehicleBatch(
            [InitialCondition((0.0, 0.0, -100.0), math.radians(30.0))],
            VehicleParams(),
            rng=np.random.default_rng(1),
            design=design,
        )
        self.clock = lambda: T0 + int(round(self.batch.time_s * TICKS_PER_S))
        self.ep = VehicleEndpoint(self.batch, 0, SYSID, signing=LinkSigning(key, self.clock))
        self.gcs = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, signing=LinkSigning(KEY, self.clock))
        self.plain = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)  # the attacker's: no key
        self.rx: list = []

    def send(self, frame: bytes) -> None:
        self.ep.receive(frame, self.batch.time_s)

    def poll(self) -> list:
        got = self.gcs.parse(self.ep.poll(self.batch.time_s))
        self.rx += got
        return got

    def tick(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.batch.dt_s))):
            self.batch.tick()
            self.poll()

    def set_mode(self, codec, custom_mode: int) -> bytes:
        return codec.pack(
            codec.mav.command_long_encode(
                SYSID,
                1,
                mavlink.MAV_CMD_DO_SET_MODE,
                0,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                custom_mode,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def setpoint(self, codec, psi_deg: float) -> bytes:
        q = wire.euler_to_quaternion(0.0, 0.0, math.radians(psi_deg))
        return codec.pack(
            codec.mav.set_attitude_target_encode(
                int(self.batch.time_s * 1000),
                SYSID,
                1,
                wire.TYPEMASK_BODY_RATES_IGNORE,
                list(q),
                0,
                0,
                0,
                0.5,
            )
        )

    def rejected(self) -> dict:
        return {k: self.ep.counters[k] for k in REJECTED}


def forged(frame: bytes) -> bytes:
    """``frame`` (signed) re-signed with the attacker's key: a signature that does not verify."""
    body = bytearray(frame[: -13 - 2])  # header and payload: no signature, no CRC
    body[2] &= ~0x01
    crc = mavlink2.x25crc(body[1:])
    crc.accumulate(bytes([mavlink2.mavlink_map[body[7]].crc_extra]))
    unsigned = bytes(body) + crc.crc.to_bytes(2, "little")
    return Signer(OTHER_KEY, frame[-13], lambda: int.from_bytes(frame[-12:-6], "little")).sign(unsigned)


def test_signed_commands_act_and_everything_the_vehicle_sends_is_signed(design):
    link = Link(design)
    link.send(link.set_mode(link.gcs, wire.CUSTOM_MODE_GUIDED))
    link.send(link.setpoint(link.gcs, 90.0))
    link.tick(1.0)
    assert link.ep.mode.state is Mode.GUIDED and link.ep.counters["setpoints_applied"] == 1
    acks = [m for m in link.rx if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[0].result == mavlink.MAV_RESULT_ACCEPTED
    # what the vehicle sent: every frame signed and accepted by the signing ground codec
    assert all(wire.signing_verdict(m).kind == "ok" for m in link.rx)
    assert {m.get_type() for m in link.rx} >= {"HEARTBEAT", "GLOBAL_POSITION_INT", "COMMAND_ACK"}
    assert link.gcs.parser.counters["signing_ok"] == len(link.rx) and link.rejected() == dict.fromkeys(
        REJECTED, 0
    )


def test_vehicle_frames_verify_under_pymavlink_and_pymavlink_signed_commands_act(design):
    link = Link(design)
    ref = mavlink2.MAVLink(None, wire.GCS_SYSID, wire.GCS_COMPID)
    ref.signing.secret_key, ref.signing.sign_outgoing, ref.signing.link_id = KEY, True, 3
    ref.signing.timestamp = link.clock()
    frame = ref.command_long_encode(
        SYSID,
        1,
        mavlink.MAV_CMD_DO_SET_MODE,
        0,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        wire.CUSTOM_MODE_GUIDED,
        0,
        0,
        0,
        0,
        0,
    ).pack(ref)
    link.send(bytes(frame))
    assert link.ep.mode.state is Mode.GUIDED
    out = link.ep.poll(link.batch.time_s)
    rx = mavlink2.MAVLink(None, 255, 190)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    rx.signing.allow_unsigned_callback = lambda mav, msgid: False
    got = rx.parse_buffer(out)
    assert {"HEARTBEAT", "COMMAND_ACK", "GLOBAL_POSITION_INT"} <= {m.get_type() for m in got}
    assert rx.signing.goodsig_count == len(got) and rx.signing.badsig_count == 0


@pytest.mark.parametrize("kind", ["unsigned", "bad_signature", "replay"])
def test_state_changing_messages_are_refused_unless_correctly_signed(design, kind):
    """SET_ATTITUDE_TARGET, COMMAND_LONG / COMMAND_INT, SET_MODE, PARAM_SET and the requests."""
    link = Link(design)
    link.send(link.set_mode(link.gcs, wire.CUSTOM_MODE_GUIDED))
    link.send(link.setpoint(link.gcs, 0.0))
    captured = [link.set_mode(link.gcs, wire.CUSTOM_MODE_CRUISE), link.setpoint(link.gcs, 90.0)]
    link.tick(0.5)
    before = dict(link.ep.counters)
    codec = link.plain if kind == "unsigned" else link.gcs
    mav = codec.mav
    attacks = [
        link.set_mode(codec, wire.CUSTOM_MODE_CRUISE),
        link.setpoint(codec, 90.0),
        codec.pack(
            mav.command_int_encode(
                SYSID,
                1,
                0,
                mavlink.MAV_CMD_DO_SET_MODE,
                0,
                0,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                wire.CUSTOM_MODE_RTL,
                0,
                0,
                0,
                0,
                0,
            )
        ),
        codec.pack(
            mav.set_mode_encode(SYSID, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_LOITER)
        ),
        codec.pack(mav.param_set_encode(SYSID, 1, b"FS_LONG_TIMEOUT", 60.0, mavlink.MAV_PARAM_TYPE_REAL32)),
        codec.pack(mav.param_request_list_encode(SYSID, 1)),
        codec.pack(mav.param_request_read_encode(SYSID, 1, b"FS_LONG_ACTN", -1)),
        codec.pack(
            mav.command_long_encode(SYSID, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 1e4, 0, 0, 0, 0, 0)
        ),
        codec.pack(mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, 8, 0, 0, 4)),
    ]
    if kind == "bad_signature":
        attacks = [forged(f) for f in attacks]
    elif kind == "replay":  # genuine frames the station sent earlier, heard on the air and sent again
        first = [link.set_mode(link.gcs, wire.CUSTOM_MODE_GUIDED), link.setpoint(link.gcs, 10.0)]
        for f in first:
            link.send(f)  # delivered once: accepted
        before = dict(link.ep.counters)
        attacks = first + captured  # captured: older than what the vehicle has accepted since
    heard_gcs = link.ep.last_gcs_heartbeat_s
    for f in attacks:
        link.send(f)
    link.tick(0.5)
    assert link.ep.mode.state is Mode.GUIDED  # no CRUISE, RTL or LOITER
    _U, _phi, _theta, psi = link.batch.setpoint(0)
    assert abs(psi) < math.radians(15)  # the heading the station set (0 or 10 deg), not 90
    assert link.ep.counters["setpoints_applied"] == before["setpoints_applied"]
    assert link.ep.counters["param_sets"] == before["param_sets"] and link.ep.failsafe_timeout_s == 2.0
    assert link.ep.counters["commands"] == before["commands"]
    assert link.ep.counters["param_values_sent"] == before["param_values_sent"]
    assert link.ep.last_gcs_heartbeat_s == heard_gcs  # the forged ground heartbeat was not believed
    assert link.ep.counters[f"signing_{kind}"] - before[f"signing_{kind}"] == len(attacks)
    others = [k for k in REJECTED if k != f"signing_{kind}"]
    assert all(link.ep.counters[k] == before[k] for k in others)


def test_radio_status_is_accepted_unsigned(design):
    link = Link(design)
    modem = mavlink2.MAVLink(None, 51, 68)
    link.send(bytes(modem.radio_status_encode(200, 190, 80, 10, 5, 3, 1).pack(modem)))
    assert link.ep.counters["signing_unsigned_allowed"] == 1 and link.ep.counters["ignored_messages"] == 1
    assert link.rejected() == dict.fromkeys(REJECTED, 0)


def test_a_restarted_station_resumes_without_replays(design, tmp_path):
    """The station's timestamps stay monotonic across a restart (its TimestampStore), even with
    its clock stepped back, so the vehicle takes the new station's commands."""
    link = Link(design)
    store = tmp_path / "fleet.key.gcs-timestamp"
    gcs1 = wire.WireCodec(
        wire.GCS_SYSID, wire.GCS_COMPID, signing=LinkSigning(KEY, link.clock, store_path=store)
    )
    link.send(link.set_mode(gcs1, wire.CUSTOM_MODE_GUIDED))
    for _ in range(50):
        link.send(link.setpoint(gcs1, 0.0))
        link.batch.tick()
    # killed (no close), restarted with its clock 5 s behind
    back = lambda: link.clock() - 5 * TICKS_PER_S  # noqa: E731
    gcs2 = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, signing=LinkSigning(KEY, back, store_path=store))
    before = link.ep.counters["setpoints_applied"]
    link.send(link.setpoint(gcs2, 20.0))
    assert link.ep.counters["setpoints_applied"] == before + 1 and link.ep.counters["signing_replay"] == 0
    # without its store the restarted station would be refused as a replay
    gcs3 = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, signing=LinkSigning(KEY, back))
    link.send(link.setpoint(gcs3, 40.0))
    assert link.ep.counters["signing_replay"] == 1 and link.ep.counters["setpoints_applied"] == before + 1


def test_a_vehicle_without_the_key_hears_nothing_and_says_nothing_the_station_takes(design):
    link = Link(design, key=OTHER_KEY)
    link.send(link.set_mode(link.gcs, wire.CUSTOM_MODE_GUIDED))
    link.tick(1.0)
    assert link.ep.mode.state is Mode.CRUISE and link.ep.counters["signing_bad_signature"] == 1
    assert link.rx == [] and link.gcs.parser.counters["signing_bad_signature"] > 0
