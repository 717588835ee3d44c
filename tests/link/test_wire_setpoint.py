"""link.wire.Setpoint: SET_ATTITUDE_TARGET as one typed value, encoded byte for byte as the
ground built it by hand before, and decoded back (thrust_body included, from the raw frame where
the installed pymavlink predates the field)."""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from link import wire
from link.signing import LinkSigning
from link.wire import mavlink
from link.wire import setpoint as wire_setpoint

f32 = st.floats(allow_nan=False, width=32)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch = st.floats(-1.4, 1.4, allow_nan=False)


def _by_hand(mav, boot: int, sysid: int, mask: int, q, thrust: float):
    """What gcs/ground_endpoint.py built before wire.Setpoint: the fields spelled out."""
    return mav.set_attitude_target_encode(boot, sysid, wire.VEHICLE_COMPID, mask, q, 0.0, 0.0, 0.0, thrust)


def _codec(version: int = 2, signing=None) -> wire.WireCodec:
    return wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, version, signing=signing)


def _parse(frame: bytes):
    (msg,) = wire.WireCodec(9, wire.VEHICLE_COMPID).parse(frame)
    return msg


@settings(max_examples=300)
@given(
    st.floats(0.0, 4e6, allow_nan=False),  # now_s, within uint32 ms
    st.integers(wire.SYSID_MIN, wire.SYSID_MAX),
    angle,
    pitch,
    angle,
    st.floats(0.0, 30.0, allow_nan=False),  # commanded airspeed, beyond the envelope too
    st.sampled_from(["paper", "ardupilot"]),
    st.sampled_from([1, 2]),
)
def test_encode_is_the_hand_built_message_byte_for_byte(now_s, sysid, phi, theta, psi, U, profile, version):
    q = wire.euler_to_quaternion(phi, theta, psi)
    if profile == "paper":
        mask, thrust = wire.TYPEMASK_BODY_RATES_IGNORE, wire.airspeed_to_thrust(U)
        typed = wire.Setpoint(now_s, sysid, wire.VEHICLE_COMPID, mask, q, thrust=thrust)
    else:
        mask, thrust = wire.TYPEMASK_ARDUPILOT, 0.0
        typed = wire.Setpoint(now_s, sysid, wire.VEHICLE_COMPID, mask, q)
    a, b = _codec(version), _codec(version)
    by_hand = _by_hand(a.mav, wire.boot_ms(now_s), sysid, mask, q, thrust)
    assert b.pack(typed.encode(b.mav)) == a.pack(by_hand)


def test_encode_is_the_hand_built_message_signed():
    q = wire.euler_to_quaternion(0.1, 0.05, 2.0)
    frames = []
    for build in (
        lambda mav: _by_hand(mav, 12_345, 3, wire.TYPEMASK_BODY_RATES_IGNORE, q, 0.4),
        lambda mav: wire.Setpoint(12.345, 3, wire.VEHICLE_COMPID, 7, q, thrust=0.4).encode(mav),
    ):
        codec = _codec(2, signing=LinkSigning(bytes(range(32)), lambda: 5_000_000))
        frames.append(codec.pack(build(codec.mav)))
    assert frames[0] == frames[1] and frames[0][2] & mavlink.MAVLINK_IFLAG_SIGNED


@settings(max_examples=300)
@given(
    st.integers(0, 2**32 - 1),  # time_boot_ms
    st.integers(0, 255),
    st.integers(0, 255),
    st.integers(0, 255),  # type_mask: every bit, meaningful or not
    st.tuples(f32, f32, f32, f32),
    st.tuples(f32, f32, f32),
    f32,
    st.sampled_from([1, 2]),
)
def test_round_trip(ms, target_system, target_component, mask, q, rates, thrust, version):
    sp = wire.Setpoint(ms / 1000.0, target_system, target_component, mask, q, rates, thrust)
    frame = _codec(version).pack(sp.encode(_codec(version).mav))
    back = wire.Setpoint.from_msg(_parse(frame))
    # MAVLink 1 has no extension at all; MAVLink 2 carries thrust_body as zeros (truncated)
    assert back == (sp if version == 2 else dataclasses.replace(sp, thrust_body=None))
    assert wire.boot_ms(back.time_s) == ms
    again = _codec(version)
    assert again.pack(back.encode(again.mav)) == frame


def _with_extension(frame: bytes, thrust_body: bytes) -> bytes:
    """A MAVLink 2 SET_ATTITUDE_TARGET frame with ``thrust_body`` bytes after the base payload."""
    payload = bytes(frame[10:-2]).ljust(39, b"\x00") + thrust_body
    header = bytes([0xFD, len(payload)]) + bytes(frame[2:10])
    crc_extra = mavlink.MAVLink_set_attitude_target_message.crc_extra
    crc = mavlink.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


@pytest.mark.parametrize(
    "ext,thrust_body",
    [
        (struct.pack("<3f", 0.25, -0.5, 0.75), (0.25, -0.5, 0.75)),
        (struct.pack("<f", 0.75), (0.75, 0.0, 0.0)),  # trailing zeros truncated
        (b"", (0.0, 0.0, 0.0)),  # ends at the base payload: all zeros
    ],
)
def test_from_msg_reads_thrust_body_from_the_frame(ext, thrust_body):
    mask = wire.TYPEMASK_BODY_RATES_IGNORE | wire.TYPEMASK_THRUST_BODY_SET
    codec = _codec(2)
    base = codec.pack(wire.Setpoint(1.0, 7, 1, mask, thrust=0.5).encode(codec.mav))
    sp = wire.Setpoint.from_msg(_parse(_with_extension(base, ext)))
    assert sp.thrust_body == thrust_body and sp.thrust == 0.5
    assert sp.commanded_thrust() == thrust_body[0]  # THRUST_BODY_SET: the extension's x


def test_mavlink1_has_no_thrust_body_so_the_plain_thrust_is_flown():
    mask = wire.TYPEMASK_BODY_RATES_IGNORE | wire.TYPEMASK_THRUST_BODY_SET
    codec = _codec(1)
    sp = wire.Setpoint.from_msg(
        _parse(codec.pack(wire.Setpoint(1.0, 7, 1, mask, thrust=0.5).encode(codec.mav)))
    )
    assert sp.thrust_body is None and sp.thrust_body_set and sp.commanded_thrust() == 0.5
    never_framed = wire.Setpoint.from_msg(wire.Setpoint(1.0, 7, 1, mask).encode(codec.mav))
    assert never_framed.thrust_body is None


def test_thrust_body_from_a_pymavlink_that_knows_the_field(monkeypatch):
    """pymavlink releases with the extension decode thrust_body themselves (this one does not:
    the flag is set and the parsed message given the field, as such a release would)."""
    monkeypatch.setattr(wire_setpoint, "_PYMAVLINK_THRUST_BODY", True)
    mask = wire.TYPEMASK_BODY_RATES_IGNORE | wire.TYPEMASK_THRUST_BODY_SET
    for version, expected in ((2, (0.25, 0.75, 0.5)), (1, None)):  # a v1 frame has none, whatever
        codec = _codec(version)
        msg = _parse(codec.pack(wire.Setpoint(1.0, 7, 1, mask, thrust=0.5).encode(codec.mav)))
        msg.thrust_body = [0.25, 0.75, 0.5]
        sp = wire.Setpoint.from_msg(msg)
        assert sp.thrust_body == expected
        assert sp.commanded_thrust() == (0.25 if version == 2 else 0.5)


def test_encode_refuses_a_thrust_body_this_pymavlink_cannot_send():
    sp = wire.Setpoint(1.0, 7, 1, wire.TYPEMASK_THRUST_BODY_SET, thrust_body=(0.5, 0.0, 0.0))
    if wire_setpoint._PYMAVLINK_THRUST_BODY:
        assert list(sp.encode(_codec().mav).thrust_body) == [0.5, 0.0, 0.0]
    else:
        with pytest.raises(ValueError, match="thrust_body"):
            sp.encode(_codec().mav)
    assert dataclasses.replace(sp, thrust_body=None).encode(_codec().mav).thrust == 0.0  # nothing to send


@pytest.mark.parametrize("mask", range(256))
def test_the_mask_read_bit_by_bit(mask):
    """ATTITUDE_IGNORE 128, THROTTLE_IGNORE 64, THRUST_BODY_SET 32 (common.xml), nothing else."""
    sp = wire.Setpoint(0.0, 1, 1, mask, thrust=0.3, thrust_body=(0.6, 0.0, 0.0))
    assert sp.uses_attitude == (not mask & 128)
    assert sp.uses_thrust == (not mask & 64)
    assert sp.thrust_body_set == bool(mask & 32)
    assert sp.commanded_thrust() == (0.6 if mask & 32 else 0.3)


def test_the_named_bits():
    assert (wire.TYPEMASK_BODY_ROLL_RATE_IGNORE, wire.TYPEMASK_BODY_PITCH_RATE_IGNORE) == (1, 2)
    assert (wire.TYPEMASK_BODY_YAW_RATE_IGNORE, wire.TYPEMASK_BODY_RATES_IGNORE) == (4, 7)
    assert (wire.TYPEMASK_THRUST_BODY_SET, wire.TYPEMASK_THROTTLE_IGNORE) == (32, 64)
    assert (wire.TYPEMASK_ATTITUDE_IGNORE, wire.TYPEMASK_ARDUPILOT) == (128, 71)


def test_euler_and_a_quaternion_that_is_not_a_rotation():
    q = wire.euler_to_quaternion(0.2, -0.1, 1.5)
    assert wire.Setpoint(0.0, 1, 1, 7, q).euler_rad() == pytest.approx((0.2, -0.1, 1.5))
    with pytest.raises(ValueError, match="not a rotation"):
        wire.Setpoint(0.0, 1, 1, 7, (0.0, 0.0, 0.0, 0.0)).euler_rad()
