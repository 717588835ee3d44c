"""The wire contract (link/wire/): codec helpers as properties, frame sizes, the frame parser."""

from __future__ import annotations

import math
import random
import struct

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from link import wire
from link.wire import mavlink

angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch = st.floats(-1.4, 1.4, allow_nan=False)  # |theta| < 80 deg: away from gimbal lock


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body -> NED 3-2-1 rotation, written out as Rz(psi) Ry(theta) Rx(phi)."""
    cz, sz = math.cos(psi), math.sin(psi)
    cy, sy = math.cos(theta), math.sin(theta)
    cx, sx = math.cos(phi), math.sin(phi)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


def _quat_matrix(q) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# -- quaternion ------------------------------------------------------------------------------
@given(angle, pitch, angle)
def test_quaternion_round_trip_through_float32(phi, theta, psi):
    q = wire.euler_to_quaternion(phi, theta, psi)
    q32 = np.asarray(q, dtype=np.float32)  # SET_ATTITUDE_TARGET.q is float[4]
    phi2, theta2, psi2 = wire.quaternion_to_euler(q32)
    tol = 2e-6 / math.cos(theta)  # float32 rounding, amplified near gimbal lock
    assert abs(_wrap(phi2 - phi)) < tol
    assert abs(theta2 - theta) < tol
    assert abs(_wrap(psi2 - psi)) < tol


@given(angle, pitch, angle)
def test_quaternion_is_the_321_rotation(phi, theta, psi):
    q = wire.euler_to_quaternion(phi, theta, psi)
    assert math.isclose(sum(v * v for v in q), 1.0, rel_tol=1e-12)
    np.testing.assert_allclose(_quat_matrix(q), _rotation(phi, theta, psi), atol=1e-12)


@given(st.floats(0.6, 1.4), angle, pitch, angle)
def test_quaternion_is_normalised_before_use(scale, phi, theta, psi):
    q = [scale * v for v in wire.euler_to_quaternion(phi, theta, psi)]
    phi2, theta2, psi2 = wire.quaternion_to_euler(q)
    assert abs(_wrap(phi2 - phi)) < 1e-9 / math.cos(theta)
    assert abs(_wrap(psi2 - psi)) < 1e-9 / math.cos(theta)


@pytest.mark.parametrize("q", [(0, 0, 0, 0), (float("nan"), 0, 0, 0), (3, 0, 0, 0), (float("inf"), 0, 0, 1)])
def test_quaternion_that_is_not_a_rotation_is_refused(q):
    with pytest.raises(ValueError, match="quaternion"):
        wire.quaternion_to_euler(q)


# -- thrust <-> airspeed ------------------------------------------------------------------------
@given(st.floats(0.0, 1.0))
def test_thrust_round_trip(thrust):
    U = wire.thrust_to_airspeed(thrust)
    assert wire.AIRSPEED_MIN_MPS <= U <= wire.AIRSPEED_MAX_MPS
    assert math.isclose(wire.airspeed_to_thrust(U), thrust, abs_tol=1e-12)


@given(st.floats(wire.AIRSPEED_MIN_MPS, wire.AIRSPEED_MAX_MPS))
def test_airspeed_round_trip_through_float32(U):
    thrust32 = float(np.float32(wire.airspeed_to_thrust(U)))
    assert abs(wire.thrust_to_airspeed(thrust32) - U) < 1e-5


@given(st.floats(-2.0, 3.0), st.floats(-2.0, 3.0))
def test_thrust_mapping_is_monotonic(a, b):
    assume(a < b)
    assert wire.thrust_to_airspeed(a) <= wire.thrust_to_airspeed(b)
    assert wire.airspeed_to_thrust(a * 10) <= wire.airspeed_to_thrust(b * 10)


def test_thrust_mapping_fixed_points_and_clamping():
    assert wire.thrust_to_airspeed(wire.THRUST_AT_TRIM) == wire.AIRSPEED_TRIM_MPS == 12.5
    assert wire.thrust_to_airspeed(0.0) == wire.AIRSPEED_MIN_MPS
    assert wire.thrust_to_airspeed(1.0) == wire.AIRSPEED_MAX_MPS
    assert wire.thrust_to_airspeed(-5.0) == wire.AIRSPEED_MIN_MPS
    assert wire.thrust_to_airspeed(7.0) == wire.AIRSPEED_MAX_MPS
    # strictly increasing inside the range: every thrust step changes the speed
    t = np.linspace(0, 1, 101)
    assert np.all(np.diff([wire.thrust_to_airspeed(v) for v in t]) > 0)
    with pytest.raises(ValueError, match="NaN"):
        wire.thrust_to_airspeed(float("nan"))


# -- GLOBAL_POSITION_INT --------------------------------------------------------------------------
@settings(max_examples=200)
@given(
    st.floats(0, 4e6),  # time_s, within uint32 ms
    st.floats(-90, 90),
    st.floats(-180, 180),
    st.floats(-1000, 20000),
    st.floats(-1000, 20000),
    st.tuples(*[st.floats(-300, 300)] * 3),
    st.one_of(st.none(), st.floats(0, 2 * math.pi, exclude_max=True)),
    st.sampled_from([1, 2]),
)
def test_global_position_round_trip_to_resolution(t, lat, lon, alt, rel, vel, course, version):
    pos = wire.GlobalPosition(t, lat, lon, alt, rel, vel, course)
    codec = wire.WireCodec(7, wire.VEHICLE_COMPID, version)
    frame = codec.pack(pos.encode(codec.mav))
    (msg,) = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID).parse(frame)
    back = wire.GlobalPosition.from_msg(msg)
    res = wire.GlobalPosition.RESOLUTION
    assert abs(back.time_s - t) <= res["time_s"] / 2 + 1e-9
    assert abs(back.lat_deg - lat) <= res["lat_deg"] / 2 + 1e-12
    assert abs(back.lon_deg - lon) <= res["lon_deg"] / 2 + 1e-12
    assert abs(back.alt_m - alt) <= res["alt_m"] / 2 + 1e-9
    assert abs(back.relative_alt_m - rel) <= res["relative_alt_m"] / 2 + 1e-9
    for a, b in zip(back.vel_ned_mps, vel):
        assert abs(a - b) <= res["vel_ned_mps"] / 2 + 1e-9
    if course is None:
        assert back.course_rad is None
    else:
        err = abs(_wrap(back.course_rad - course))
        assert err <= res["course_rad"] / 2 + 1e-9
        assert 0 <= msg.hdg <= 35999


def test_global_position_clamps_velocity_to_int16():
    f = wire.GlobalPosition(0, 0, 0, 0, 0, (1e4, -1e4, 0), 0.0).fields()
    assert (f["vx"], f["vy"]) == (32767, -32768)


@given(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(-500, 100))
def test_ned_geodetic_round_trip(n, e, d):
    origin = (35.0, 139.0, 10.0)
    lat, lon, alt = wire.ned_to_geodetic((n, e, d), origin)
    drop_m = (n * n + e * e) / (2 * 6.371e6)  # a flat NED plane rises above the curved Earth
    assert math.isclose(alt, 10.0 - d + drop_m, abs_tol=0.02)
    n2, e2, d2 = wire.geodetic_to_ned(lat, lon, alt, origin)
    assert abs(n2 - n) < 1e-6 and abs(e2 - e) < 1e-6 and abs(d2 - d) < 1e-6


# -- heartbeat ------------------------------------------------------------------------------------
@pytest.mark.parametrize("armed", [True, False])
@pytest.mark.parametrize("guided", [True, False])
@pytest.mark.parametrize("failsafe", [True, False])
def test_heartbeat_encoding_round_trip(armed, guided, failsafe):
    codec = wire.WireCodec(3, wire.VEHICLE_COMPID)
    fields = wire.heartbeat_fields(armed, guided, failsafe)
    (msg,) = wire.WireCodec(255, 190).parse(codec.pack(codec.mav.heartbeat_encode(**fields)))
    status = wire.decode_heartbeat(msg)
    assert status.armed is armed
    assert status.failsafe is failsafe
    assert status.guided is (guided and not failsafe)
    assert msg.type == mavlink.MAV_TYPE_FIXED_WING
    assert msg.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    expected_mode = "GUIDED" if guided and not failsafe else "CRUISE"
    assert status.mode_name == expected_mode
    assert msg.system_status == (
        mavlink.MAV_STATE_CRITICAL
        if failsafe
        else mavlink.MAV_STATE_ACTIVE
        if armed
        else mavlink.MAV_STATE_STANDBY
    )


def test_mode_numbers_are_arduplane_names():
    """MAVProxy names custom modes with ArduPlane's table for fixed-wing ArduPilot vehicles."""
    from pymavlink import mavutil

    table = mavutil.mode_mapping_byname(mavlink.MAV_TYPE_FIXED_WING)
    assert table["GUIDED"] == wire.CUSTOM_MODE_GUIDED
    assert table["CRUISE"] == wire.CUSTOM_MODE_CRUISE


# -- frame sizes (hardware.md "MAVLink wire sizes") ----------------------------------------------
def _messages(mav):
    return {
        "HEARTBEAT": mav.heartbeat_encode(**wire.heartbeat_fields(True, True, False)),
        "ATTITUDE": mav.attitude_encode(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
        "GLOBAL_POSITION_INT": mav.global_position_int_encode(1, 2, 3, 4, 5, 6, 7, 8, 27000),
        "SET_ATTITUDE_TARGET": mav.set_attitude_target_encode(1, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.5),
        "RADIO_STATUS": mav.radio_status_encode(1, 2, 3, 4, 5, 6, 7),
    }


@pytest.mark.parametrize(
    "name,v2,v1",
    [
        ("HEARTBEAT", 21, 17),
        ("ATTITUDE", 40, 36),
        ("GLOBAL_POSITION_INT", 40, 36),
        ("SET_ATTITUDE_TARGET", 51, 47),
        ("RADIO_STATUS", 21, 17),
    ],
)
def test_frame_sizes_match_hardware_table(name, v2, v1):
    for version, size, magic in ((2, v2, 0xFD), (1, v1, 0xFE)):
        codec = wire.WireCodec(1, 1, version)
        frame = codec.pack(_messages(codec.mav)[name])
        assert len(frame) == size
        assert frame[0] == magic


def test_codec_version_is_per_codec_and_sequence_advances():
    v1 = wire.WireCodec(1, 1, 1)
    v2 = wire.WireCodec(2, 1, 2)
    f1 = [v1.pack(v1.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False))) for _ in range(3)]
    f2 = v2.pack(v2.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False)))
    assert [f[0] for f in f1] == [0xFE] * 3 and f2[0] == 0xFD
    assert [f[2] for f in f1] == [0, 1, 2]  # v1 seq byte
    rx = wire.WireCodec(255, 190, 1)  # a v1 codec parses v2 too
    msgs = rx.parse(b"".join(f1) + f2)
    assert [m.get_srcSystem() for m in msgs] == [1, 1, 1, 2]
    with pytest.raises(ValueError, match="mavlink_version"):
        wire.WireCodec(1, 1, 3)


def test_thrust_body_read_from_the_raw_extension():
    codec = wire.WireCodec(255, 190)
    frame = bytearray(
        codec.pack(
            codec.mav.set_attitude_target_encode(
                1, 1, 1, 7 | wire.TYPEMASK_THRUST_BODY_SET, [1, 0, 0, 0], 0, 0, 0, 0.2
            )
        )
    )
    assert wire.thrust_body_x(frame) is None  # this pymavlink sends no extension
    # Append thrust_body = [0.75, 0, 0] (v2 drops trailing zeros: only 4 bytes) and re-CRC.
    payload = bytes(frame[10:-2]) + struct.pack("<f", 0.75)
    frame = _v2_frame(
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        payload,
        mavlink.MAVLink_set_attitude_target_message.crc_extra,
    )
    assert wire.thrust_body_x(frame) == 0.75
    (msg,) = wire.WireCodec(1, 1).parse(frame)  # pymavlink still decodes the base fields
    assert math.isclose(msg.thrust, 0.2, rel_tol=1e-6)


# -- frame parser -------------------------------------------------------------------------------
def _v2_frame(msgid: int, payload: bytes, crc_extra: int, seq: int = 0, sysid: int = 9) -> bytes:
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, sysid, 1, msgid & 0xFFFF, msgid >> 16)
    crc = mavlink.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


def _stream(n: int, version: int = 2, seed: int = 1) -> list[bytes]:
    codec = wire.WireCodec(5, 1, version)
    rng = random.Random(seed)
    frames = []
    for k in range(n):
        if k % 3 == 0:
            m = codec.mav.heartbeat_encode(**wire.heartbeat_fields(True, k % 2 == 0, False))
        elif k % 3 == 1:
            m = codec.mav.global_position_int_encode(
                k,
                rng.randrange(-(10**9), 10**9),
                k * 7,
                100000,
                0,
                rng.randrange(-3000, 3000),
                0,
                0,
                k % 36000,
            )
        else:
            m = codec.mav.set_attitude_target_encode(
                k, 5, 1, 7, list(wire.euler_to_quaternion(0.1, 0.0, k / 10)), 0, 0, 0, 0.5
            )
        frames.append(codec.pack(m))
    return frames


def _seqs(msgs) -> list[int]:
    return [m.get_seq() for m in msgs]


def test_parser_counts_garbage_crc_truncation_and_unknown_ids():
    frames = _stream(7)
    counters: dict[str, int] = {}
    parser = wire.WireCodec(255, 190, counters=counters).parser
    bad_crc = bytearray(frames[1])
    bad_crc[12] ^= 0x40
    unknown = _v2_frame(42000, b"\x01\x02\x03", 0)
    data = (
        b"\x00\x11garbage"
        + frames[0]
        + bytes(bad_crc)
        + frames[2]
        + frames[3]
        + frames[4][:25]
        + frames[5]
        + unknown
        + frames[6]
    )
    msgs = parser.feed(data)
    assert _seqs(msgs) == [0, 2, 3, 5, 6]
    assert counters["garbage_bytes"] == 9
    assert counters["crc_errors"] == 1
    assert counters["truncated_frames"] == 1
    assert counters["unknown_msgids"] == 1
    assert counters["frames_ok"] == 5
    assert parser.pending_bytes == 0


def test_parser_truncated_frame_is_resolved_by_the_next_datagram():
    """A datagram ending in half a frame: the next datagram's first frame is not lost."""
    frames = _stream(3)
    parser = wire.WireCodec(255, 190).parser
    assert _seqs(parser.feed(frames[0] + frames[1][:20])) == [0]
    assert parser.pending_bytes == 20
    assert _seqs(parser.feed(frames[2])) == [2]
    assert parser.counters["truncated_frames"] == 1


def test_parser_bad_incompat_flags():
    frame = bytearray(_stream(1)[0])
    frame[2] = 0x02  # an incompatibility flag no one defines
    parser = wire.WireCodec(255, 190).parser
    assert parser.feed(bytes(frame) + _stream(2)[1]) and parser.counters["bad_flags"] == 1


def _bad_frame_holding_a_candidate() -> bytes:
    """A GLOBAL_POSITION_INT frame whose payload holds a v1 candidate (0xFE, length 3), the CRC
    left as it was: one bad region with a second failing candidate inside it."""
    frame = bytearray(_stream(2)[1])
    frame[14:16] = b"\xfe\x03"
    return bytes(frame)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.binary(max_size=60), min_size=12, max_size=12),
    st.sampled_from([1, 2]),
    st.lists(st.integers(1, 80), min_size=1, max_size=20),
)
# b"\xfe\x05" is a 13-byte v1 candidate over the first frame; a 15-byte first piece completes
# it before the frame: the frame must still be found at the magic inside the failed span
@example(garbage=[b"\xfe\x05"] + [b""] * 11, version=2, chunks=[15])
@example(garbage=[b"\xfe\x05"] + [b""] * 11, version=1, chunks=[15])
@example(garbage=[_bad_frame_holding_a_candidate()] * 12, version=2, chunks=[1])
@example(garbage=[_bad_frame_holding_a_candidate()] * 12, version=1, chunks=[45])
@example(garbage=[b"\xfd\x09\x01"] * 12, version=2, chunks=[7])  # a signed header cut short
@example(garbage=[b"\xfd"] * 12, version=2, chunks=[1])
@example(garbage=[b"\xfe"] * 12, version=1, chunks=[80])
def test_parser_recovers_every_valid_frame_from_garbage_in_any_chunking(garbage, version, chunks):
    """Arbitrary bytes between frames (magic bytes included) never cost a valid frame."""
    frames = _stream(12, version)
    data = b"".join(g + f for g, f in zip(garbage, frames))
    parser = wire.WireCodec(255, 190).parser
    msgs, i, k = [], 0, 0
    while i < len(data):
        step = chunks[k % len(chunks)]
        msgs += parser.feed(data[i : i + step])
        i += step
        k += 1
    assert _seqs(msgs) == list(range(12))
    c = parser.counters
    assert c["frames_ok"] == 12
    # garbage is always counted under some cause, and nothing is counted without garbage
    bad = sum(
        c[k]
        for k in (
            "garbage_bytes",
            "crc_errors",
            "truncated_frames",
            "unknown_msgids",
            "bad_flags",
            "bad_payload",
        )
    )
    assert (bad > 0) == any(garbage)


def test_parser_never_raises_on_random_bytes():
    rng = np.random.default_rng(3)
    parser = wire.WireCodec(255, 190).parser
    for _ in range(200):
        parser.feed(rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8).tobytes())
    assert parser.counters["frames_ok"] == 0
    assert parser.counters["garbage_bytes"] > 0
