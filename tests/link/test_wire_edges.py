"""Edges of the wire contract (link/wire/) the other wire tests leave open: exact field values
and error messages, every conversion at its limits and clamps, the codec's bookkeeping, and the
frame parser's counting rules across feeds (found by mutation testing, tools/mutation.py).

The references are independent of wire.py: pymavlink's ``ardupilotmega`` dialect (its encoders,
decoders, mode names and signing), MAVLink's numeric constants as common.xml defines them, and
the formulas written out here. Every test is deterministic.
"""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v10 import ardupilotmega as apm1
from pymavlink.dialects.v20 import ardupilotmega as apm2
from pymavlink.quaternion import Quaternion

from link import signing, wire

KEY = bytes(range(40, 72))
T0 = 3_000_000_000_000

# MAVLink numbers as common.xml defines them (not read from wire.py or pymavlink)
ARMED, GUIDED_FLAG, STABILIZE, CUSTOM = 128, 8, 16, 1
STANDBY, ACTIVE, CRITICAL, EMERGENCY = 3, 4, 5, 6
FIXED_WING, ARDUPILOTMEGA = 1, 3
CRUISE, GUIDED, RTL, LOITER = 7, 15, 11, 12


def exact(text: str) -> str:
    """A ``match`` pattern for exactly this message."""
    return "^" + re.escape(text) + "$"


def apm(version: int = 2, sysid: int = 1, compid: int = 1):
    mod = apm2 if version == 2 else apm1
    return mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def counters_of(parser) -> dict[str, int]:
    return dict(parser.counters)


def expect(**nonzero) -> dict[str, int]:
    """The parser counters: all zero except ``nonzero``."""
    return {**{k: 0 for k in wire.PARSER_COUNTERS}, **nonzero}


def new_parser(counters=None):
    return wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, counters=counters).parser


def hb_frame(version: int = 2, sysid: int = 7) -> bytes:
    mav = apm(version, sysid)
    return bytes(
        mav.heartbeat_encode(FIXED_WING, ARDUPILOTMEGA, CUSTOM | STABILIZE, CRUISE, ACTIVE).pack(mav)
    )


def gpi_frame(version: int = 2, sysid: int = 7, k: int = 1) -> bytes:
    mav = apm(version, sysid)
    return bytes(
        mav.global_position_int_encode(k, 351234567, 1391234567, 12345, 2345, 123, -45, 6, 9000).pack(mav)
    )


def bad_crc(frame: bytes) -> bytes:
    """``frame`` with its CRC broken (the last byte flipped; no magic introduced)."""
    out = bytearray(frame)
    out[-1] ^= 0x11
    assert out[-1] not in (0xFD, 0xFE)
    return bytes(out)


def v2_frame(
    msgid: int, payload: bytes, crc_extra: int, flags: int = 0, seq: int = 0, sysid: int = 9
) -> bytes:
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), flags, 0, seq, sysid, 1, msgid & 0xFFFF, msgid >> 16
    )
    crc = apm2.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


# -- thrust <-> airspeed: the three points, between them, the clamps, NaN ------------------------
@pytest.mark.parametrize(
    "thrust,airspeed",
    [
        (0.0, 9.0),
        (0.25, 10.75),
        (0.5, 12.5),
        (0.75, 14.75),
        (1.0, 17.0),
        (0.1, 9.7),
        (0.9, 16.1),
    ],
)
def test_thrust_airspeed_points_and_interpolation(thrust, airspeed):
    """Linear on each side of trim: 9 + 7 t below 0.5, 12.5 + 9 (t - 0.5) above."""
    assert math.isclose(wire.thrust_to_airspeed(thrust), airspeed, abs_tol=1e-12)
    assert math.isclose(wire.airspeed_to_thrust(airspeed), thrust, abs_tol=1e-12)
    assert type(wire.thrust_to_airspeed(thrust)) is float
    assert type(wire.airspeed_to_thrust(airspeed)) is float


@pytest.mark.parametrize(
    "airspeed,thrust",
    [
        (0.0, 0.0),
        (8.999, 0.0),
        (-5.0, 0.0),
        (-math.inf, 0.0),
        (17.001, 1.0),
        (40.0, 1.0),
        (math.inf, 1.0),
        (9, 0.0),
        (17, 1.0),
    ],
)
def test_airspeed_to_thrust_clamps_to_the_speed_limits(airspeed, thrust):
    assert wire.airspeed_to_thrust(airspeed) == thrust


@pytest.mark.parametrize(
    "thrust,airspeed",
    [(-math.inf, 9.0), (-1e-9, 9.0), (1 + 1e-9, 17.0), (math.inf, 17.0), (1, 17.0), (0, 9.0)],
)
def test_thrust_to_airspeed_clamps_to_the_speed_limits(thrust, airspeed):
    assert wire.thrust_to_airspeed(thrust) == airspeed


def test_nan_is_refused_with_its_own_message():
    with pytest.raises(ValueError, match=exact("thrust is NaN")):
        wire.thrust_to_airspeed(math.nan)
    with pytest.raises(ValueError, match=exact("airspeed_mps is NaN")):
        wire.airspeed_to_thrust(math.nan)
    with pytest.raises(ValueError, match=exact("thrust is NaN")):
        wire.thrust_to_throttle(math.nan)
    # numeric strings and numpy scalars are converted, not refused
    assert wire.airspeed_to_thrust("12.5") == 0.5
    assert wire.thrust_to_airspeed(np.float32(0.5)) == 12.5


# -- command profile "ardupilot" --------------------------------------------------------------------
@pytest.mark.parametrize(
    "thrust,throttle",
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (0.5, 0.5),
        (1e-9, 1e-9),
        (0.999, 0.999),
        (-1e-9, 0.0),
        (1.000001, 1.0),
        (-math.inf, 0.0),
        (math.inf, 1.0),
        (3, 1.0),
        (-2, 0.0),
    ],
)
def test_thrust_to_throttle_is_the_fraction_clamped_to_0_1(thrust, throttle):
    got = wire.thrust_to_throttle(thrust)
    assert got == throttle and type(got) is float


def test_change_speed_params_are_all_seven_exactly():
    """MAV_CMD_DO_CHANGE_SPEED: param1 speed type 0 (airspeed), param2 m/s, param3 -1 (no
    throttle change), params 4-7 zero."""
    assert wire.change_speed_params(13.25) == (0.0, 13.25, -1.0, 0.0, 0.0, 0.0, 0.0)
    assert wire.change_speed_params(wire.SPEED_DEFAULT) == (0.0, -2.0, -1.0, 0.0, 0.0, 0.0, 0.0)
    params = wire.change_speed_params(np.float32(12))
    assert all(type(p) is float for p in params)
    # through pymavlink's COMMAND_LONG encoder and decoder, param by param
    mav = apm()
    msg = mav.command_long_encode(1, 1, apm2.MAV_CMD_DO_CHANGE_SPEED, 0, *wire.change_speed_params(15.5))
    (back,) = apm().parse_buffer(msg.pack(mav))
    assert [back.param1, back.param2, back.param3, back.param4, back.param5, back.param6, back.param7] == [
        0.0,
        15.5,
        -1.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ]
    assert wire.decode_change_speed([back.param1, back.param2, back.param3]) == (0, 15.5, -1.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_change_speed_params_refuse_a_non_finite_speed_naming_it(bad):
    with pytest.raises(ValueError, match=exact(f"airspeed_mps must be finite; got {bad!r}")):
        wire.change_speed_params(bad)


@pytest.mark.parametrize(
    "params",
    [
        (math.nan, 12.0, -1.0),
        (math.inf, 12.0, -1.0),
        (0.0, math.nan, -1.0),
        (0.0, -math.inf, -1.0),
        (0.0, 12.0, math.nan),
        (0.0, 12.0, math.inf),
    ],
)
def test_decode_change_speed_refuses_any_non_finite_param(params):
    with pytest.raises(ValueError, match=exact("DO_CHANGE_SPEED params are not finite")):
        wire.decode_change_speed(params)


def test_decode_change_speed_reads_the_first_three_params():
    got = wire.decode_change_speed((1.0, 14.0, 55.0, math.nan, 9.0, 9.0, 9.0))  # params 4-7 unread
    assert got == (1, 14.0, 55.0)
    assert [type(v) for v in got] == [int, float, float]
    assert wire.decode_change_speed(np.array([0, -2, -1], dtype=np.float32)) == (0, -2.0, -1.0)
    assert wire.decode_change_speed((3.0, 0.0, 0.0))[0] == 3


@pytest.mark.parametrize("mask", range(256))
def test_ardupilot_axes_read_only_the_low_byte(mask):
    """type_mask is a uint8 on the wire: higher bits of an int change nothing."""
    assert wire.ardupilot_axes(mask + 256) == wire.ardupilot_axes(mask)
    assert wire.ardupilot_axes(mask | 0xF00) == wire.ardupilot_axes(mask)


# -- HEARTBEAT -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("armed", [False, True])
@pytest.mark.parametrize("guided", [False, True])
@pytest.mark.parametrize("failsafe", [False, True])
@pytest.mark.parametrize("holding", [CRUISE, LOITER, RTL])
def test_heartbeat_fields_exactly(armed, guided, failsafe, holding):
    flying_guided = guided and not failsafe
    expected = {
        "type": FIXED_WING,
        "autopilot": ARDUPILOTMEGA,
        "base_mode": CUSTOM | STABILIZE | (ARMED if armed else 0) | (GUIDED_FLAG if flying_guided else 0),
        "custom_mode": GUIDED if flying_guided else holding,
        "system_status": CRITICAL if failsafe else ACTIVE if armed else STANDBY,
    }
    got = wire.heartbeat_fields(armed, guided, failsafe, holding)
    assert got == expected
    assert all(type(v) is int for v in got.values())
    # pymavlink names the mode with ArduPlane's table, as a ground station would
    mav = apm()
    (msg,) = apm().parse_buffer(mav.heartbeat_encode(**got).pack(mav))
    assert (
        mavutil.mode_string_v10(msg)
        == {CRUISE: "CRUISE", GUIDED: "GUIDED", RTL: "RTL", LOITER: "LOITER"}[expected["custom_mode"]]
    )
    assert wire.decode_heartbeat(msg) == wire.VehicleStatus(
        armed, flying_guided, failsafe, expected["custom_mode"], mavutil.mode_string_v10(msg)
    )


def test_heartbeat_fields_default_holding_is_cruise_and_mode_is_an_int():
    assert wire.heartbeat_fields(True, False, False)["custom_mode"] == CRUISE
    assert wire.heartbeat_fields(True, True, True)["custom_mode"] == CRUISE  # failsafe hold
    got = wire.heartbeat_fields(True, False, False, np.int64(LOITER))
    assert got["custom_mode"] == LOITER and type(got["custom_mode"]) is int
    assert wire.heartbeat_fields(False, False, False, 12.0)["custom_mode"] == 12


def _heartbeat(base_mode: int, custom_mode: int, status: int):
    mav = apm()
    (msg,) = apm().parse_buffer(
        mav.heartbeat_encode(FIXED_WING, ARDUPILOTMEGA, base_mode, custom_mode, status).pack(mav)
    )
    return msg


@pytest.mark.parametrize(
    "base,custom,status,expected",
    [
        # guided needs the flag *and* custom_mode GUIDED
        (CUSTOM | GUIDED_FLAG, CRUISE, ACTIVE, (False, False, False, CRUISE, "CRUISE")),
        (CUSTOM, GUIDED, ACTIVE, (False, False, False, GUIDED, "GUIDED")),
        (CUSTOM | GUIDED_FLAG, GUIDED, ACTIVE, (False, True, False, GUIDED, "GUIDED")),
        (ARMED, LOITER, STANDBY, (True, False, False, LOITER, "LOITER")),
        (ARMED | GUIDED_FLAG | STABILIZE | CUSTOM, RTL, CRITICAL, (True, False, True, RTL, "RTL")),
        # only CRITICAL is the failsafe; EMERGENCY and the others are not
        (0xFF, GUIDED, EMERGENCY, (True, True, False, GUIDED, "GUIDED")),
        (0xFF & ~ARMED, 0, CRITICAL, (False, False, True, 0, "MODE(0)")),
        # modes the vehicle does not have are named by number
        (CUSTOM, 99, ACTIVE, (False, False, False, 99, "MODE(99)")),
        (CUSTOM, 10, ACTIVE, (False, False, False, 10, "MODE(10)")),  # ArduPlane AUTO: not ours
    ],
)
def test_decode_heartbeat_of_pymavlink_messages(base, custom, status, expected):
    s = wire.decode_heartbeat(_heartbeat(base, custom, status))
    assert (s.armed, s.guided, s.failsafe, s.custom_mode, s.mode_name) == expected
    assert type(s.armed) is bool and type(s.guided) is bool and type(s.failsafe) is bool


def test_decode_heartbeat_of_any_object_with_the_fields():
    class Msg:
        base_mode = np.uint8(ARMED | GUIDED_FLAG)
        custom_mode = np.uint32(GUIDED)
        system_status = np.uint8(ACTIVE)

    s = wire.decode_heartbeat(Msg())
    assert s == wire.VehicleStatus(True, True, False, GUIDED, "GUIDED")
    assert type(s.custom_mode) is int


# -- quaternion <-> Euler -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "q,euler",
    [
        ((0.5, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((1.5, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        ((0.0, 1.5, 0.0, 0.0), (math.pi, 0.0, 0.0)),
        ((0.0, 0.0, 0.0, 0.5), (0.0, 0.0, math.pi)),
        ((0.0, 0.0, 0.0, -1.5), (0.0, 0.0, math.pi)),
    ],
)
def test_quaternion_norm_limits_are_inclusive(q, euler):
    assert wire.quaternion_to_euler(q) == euler


@pytest.mark.parametrize(
    "q,norm",
    [
        ((0.4999999, 0, 0, 0), "0.4999999"),
        ((1.5000001, 0, 0, 0), "1.5000001"),
        ((0, 0, 0, 0), "0.0"),
        ((0, 3, 0, 4), "5.0"),
        ((math.nan, 0, 0, 0), "nan"),
        ((0, 0, math.inf, 0), "inf"),
    ],
)
def test_quaternion_outside_the_norm_limits_is_refused_naming_the_norm(q, norm):
    with pytest.raises(ValueError, match=exact(f"quaternion norm {norm} is not a rotation")):
        wire.quaternion_to_euler(q)


def test_pitch_of_exactly_90_degrees_survives_rounding():
    """[s, 0, +-s, 0] with s = sqrt(1/2) gives 2 (w y - z x) = 1 + 2e-16: clamped, not a
    math domain error."""
    s = math.sqrt(0.5)
    assert 2 * s * s > 1.0  # the premise
    assert wire.quaternion_to_euler((s, 0.0, s, 0.0))[1] == math.pi / 2
    assert wire.quaternion_to_euler((s, 0.0, -s, 0.0))[1] == -math.pi / 2
    assert wire.quaternion_to_euler((-s, 0.0, s, 0.0))[1] == -math.pi / 2


@given(st.floats(-math.pi, math.pi), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi), st.floats(0.6, 1.4))
@example(0.0, 0.0, math.pi, 1.0)  # psi = +pi, not -pi
@example(-2.0, 1.2, -3.0, 0.6)
@example(3.0, -1.4, 0.5, 1.4)
def test_quaternion_to_euler_matches_pymavlink(phi, theta, psi, scale):
    """pymavlink's Quaternion (DCM based) is the independent reference for [w, x, y, z]."""
    q = [scale * v for v in wire.euler_to_quaternion(phi, theta, psi)]
    ref = Quaternion([v / scale for v in q]).euler
    got = wire.quaternion_to_euler(q)
    tol = 1e-9 / math.cos(theta)
    for a, b in zip(got, ref):
        assert abs(math.remainder(a - b, 2 * math.pi)) < tol
    assert -math.pi < got[2] <= math.pi


@pytest.mark.parametrize(
    "euler", [(0.0, 0.0, 0.0), (0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (0.0, 0.0, 0.5), (-0.7, 0.3, 2.5)]
)
def test_euler_to_quaternion_matches_pymavlink(euler):
    ref = Quaternion(list(euler)).q
    np.testing.assert_allclose(wire.euler_to_quaternion(*euler), ref, atol=1e-15)


# -- GLOBAL_POSITION_INT -------------------------------------------------------------------------------
def test_global_position_fields_round_to_the_nearest_lsb():
    pos = wire.GlobalPosition(
        12.3456, 35.12345678, -139.00000006, 100.0006, -0.0016, (1.236, -1.236, 0.004), math.radians(123.456)
    )
    assert pos.fields() == {
        "time_boot_ms": 12346,
        "lat": 351234568,
        "lon": -1390000001,
        "alt": 100001,
        "relative_alt": -2,
        "vx": 124,
        "vy": -124,
        "vz": 0,
        "hdg": 12346,
    }
    assert all(type(v) is int for v in pos.fields().values())


def test_global_position_clamps_every_field_to_its_range():
    hi = wire.GlobalPosition(0, 0, 0, 3e6, 3e6, (400, 400, 400), 0.0).fields()
    lo = wire.GlobalPosition(0, 0, 0, -3e6, -3e6, (-400, -400, -400), 0.0).fields()
    assert [hi[k] for k in ("alt", "relative_alt", "vx", "vy", "vz")] == [2**31 - 1] * 2 + [32767] * 3
    assert [lo[k] for k in ("alt", "relative_alt", "vx", "vy", "vz")] == [-(2**31)] * 2 + [-32768] * 3
    edge = wire.GlobalPosition(0, 214.7483647, -214.7483648, 0, 0, (327.67, -327.68, 0), 0.0).fields()
    assert (edge["lat"], edge["lon"], edge["vx"], edge["vy"]) == (2**31 - 1, -(2**31), 32767, -32768)
    far = wire.GlobalPosition(0, 300.0, -300.0, 0, 0, (0, 0, 0), 0.0).fields()
    assert (far["lat"], far["lon"]) == (2**31 - 1, -(2**31))


@pytest.mark.parametrize(
    "course,hdg",
    [
        (0.0, 0),
        (math.pi / 2, 9000),
        (math.pi, 18000),
        (-math.pi / 2, 27000),
        (3 * math.pi, 18000),
        (2 * math.pi, 0),
        (2 * math.pi - 1e-7, 0),  # 359.99999 deg rounds to 36000: wrapped to 0
        (math.radians(359.994), 35999),
        (math.radians(0.006), 1),
        (math.radians(-0.004), 0),
        (None, 65535),
        (math.nan, 65535),
        (math.inf, 65535),
        (-math.inf, 65535),
    ],
)
def test_global_position_hdg_in_centidegrees_wrapped(course, hdg):
    f = wire.GlobalPosition(0, 0, 0, 0, 0, (0, 0, 0), course).fields()
    assert f["hdg"] == hdg and type(f["hdg"]) is int


@pytest.mark.parametrize(
    "now_s,ms",
    [
        (0.0, 0),
        (0.5, 500),
        (0.0016, 2),
        (1.0, 1000),
        (-0.4, 0),
        (-100.0, 0),
        (12, 12000),
        (2**32 / 1000, 0),
        (2**32 / 1000 + 1.0, 1000),
        ((2**32 - 1) / 1000, 2**32 - 1),
    ],
)
def test_boot_ms_rounds_clamps_and_wraps_to_uint32(now_s, ms):
    assert wire.boot_ms(now_s) == ms


@pytest.mark.parametrize("version", [1, 2])
def test_global_position_encodes_the_bytes_pymavlink_does(version):
    pos = wire.GlobalPosition(
        3.5, 35.1234567, 139.7654321, 123.456, 23.456, (1.5, -2.25, 0.75), math.radians(271.5)
    )
    codec = wire.WireCodec(7, wire.VEHICLE_COMPID, version)
    ref = apm(version, 7, 1)
    expected = ref.global_position_int_encode(
        3500, 351234567, 1397654321, 123456, 23456, 150, -225, 75, 27150
    ).pack(ref)
    assert codec.pack(pos.encode(codec.mav)) == bytes(expected)


def test_global_position_from_a_pymavlink_message_in_si_units():
    ref = apm()
    frame = ref.global_position_int_encode(
        1500, -351234567, 1397654321, -12345, 2345, -123, 45, -6, 9000
    ).pack(ref)
    (msg,) = wire.WireCodec(255, 190).parse(bytes(frame))
    pos = wire.GlobalPosition.from_msg(msg)
    assert pos.time_s == 1.5
    assert pos.lat_deg == -35.1234567 and pos.lon_deg == 139.7654321
    assert pos.alt_m == -12.345 and pos.relative_alt_m == 2.345
    assert pos.vel_ned_mps == (-1.23, 0.45, -0.06)
    assert pos.course_rad == math.pi / 2
    unknown = ref.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 65535)
    assert wire.GlobalPosition.from_msg(unknown).course_rad is None
    north = ref.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wire.GlobalPosition.from_msg(north).course_rad == 0.0


def test_ned_geodetic_directions_and_origin():
    origin = (35.0, 139.0, 10.0)
    assert wire.ned_to_geodetic((0, 0, 0), origin) == pytest.approx(origin, abs=1e-9)
    lat, lon, alt = wire.ned_to_geodetic((1000.0, 0.0, 0.0), origin)
    assert lat - 35.0 == pytest.approx(1000.0 / 110_950, rel=2e-3) and abs(lon - 139.0) < 1e-9
    lat, lon, alt = wire.ned_to_geodetic((0.0, 1000.0, -50.0), origin)
    assert abs(lat - 35.0) < 1e-6 and lon - 139.0 == pytest.approx(1000.0 / 91_290, rel=2e-3)
    assert alt == pytest.approx(60.0, abs=0.1)
    n, e, d = wire.geodetic_to_ned(35.01, 139.0, 10.0, origin)
    assert n == pytest.approx(1109.5, rel=2e-3) and abs(e) < 1e-6 and d > 0  # the Earth curves down
    assert all(type(v) is float for v in (n, e, d, lat, lon, alt))


# -- the codec ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sysid,compid", [(0, 0), (255, 255), (1, 190)])
def test_codec_accepts_ids_within_a_byte(sysid, compid):
    codec = wire.WireCodec(sysid, compid)
    assert (codec.sysid, codec.compid) == (sysid, compid)
    frame = codec.pack(codec.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False)))
    assert (frame[5], frame[6]) == (sysid, compid)


@pytest.mark.parametrize(
    "args,message",
    [
        ((-1, 1), "sysid must be within 0..255; got -1"),
        ((256, 1), "sysid must be within 0..255; got 256"),
        ((1, -1), "compid must be within 0..255; got -1"),
        ((1, 256), "compid must be within 0..255; got 256"),
        ((1, 1, 0), "mavlink_version must be 1 or 2; got 0"),
        ((1, 1, 3), "mavlink_version must be 1 or 2; got 3"),
        ((1, 1, "2"), "mavlink_version must be 1 or 2; got '2'"),
    ],
)
def test_codec_refuses_bad_ids_and_versions_naming_them(args, message):
    with pytest.raises(ValueError, match=exact(message)):
        wire.WireCodec(*args)


def test_codec_refuses_signing_with_mavlink1_exactly():
    with pytest.raises(
        ValueError, match=exact("signing needs MAVLink 2: MAVLink 1 frames cannot carry a signature")
    ):
        wire.WireCodec(1, 1, 1, signing=signing.LinkSigning(KEY, lambda: T0))


@pytest.mark.parametrize("version", [1, 2])
def test_codec_frames_are_pymavlink_frames_and_the_sequence_wraps(version):
    codec = wire.WireCodec(3, 1, version)
    ref = apm(version, 3, 1)
    sent = 0
    for k in range(258):
        fields = wire.heartbeat_fields(k % 2 == 0, False, False)
        frame = codec.pack(codec.mav.heartbeat_encode(**fields))
        expected = bytes(ref.heartbeat_encode(**fields).pack(ref))
        ref.seq = (ref.seq + 1) % 256
        assert type(frame) is bytes and frame == expected, k
        sent += len(frame)
    assert codec.mav.seq == 258 % 256
    assert codec.mav.total_packets_sent == 258 and codec.mav.total_bytes_sent == sent
    after_wrap = codec.pack(codec.mav.heartbeat_encode(**fields))
    assert after_wrap[4 if version == 2 else 2] == 2  # the sequence byte: 258 % 256


def test_codec_signs_on_the_link_id_it_is_given():
    """``pack(msg, link_id)`` overrides the signing's rule (the target system); pymavlink,
    holding the key, accepts the frame and reads that link ID."""
    codec = wire.WireCodec(255, 190, signing=signing.LinkSigning(KEY, lambda: T0))
    msg = codec.mav.set_attitude_target_encode(1, 4, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5)
    by_rule, given_id = codec.pack(msg), codec.pack(msg, link_id=9)
    assert (by_rule[-13], given_id[-13]) == (4, 9)
    assert codec.pack(msg, link_id=0)[-13] == 0
    rx = apm(2, 4, 1)
    rx.signing.secret_key = KEY
    rx.signing.allow_unsigned_callback = lambda mav, msgid: False
    got = rx.parse_buffer(by_rule + given_id)
    assert [m.get_link_id() for m in got] == [4, 9] and rx.signing.goodsig_count == 2


def test_codec_keeps_accepted_frames_after_refused_ones_and_tags_each():
    rx_signing = signing.LinkSigning(KEY, lambda: T0)
    tx = wire.WireCodec(1, 1, signing=signing.LinkSigning(KEY, lambda: T0))
    rx = wire.WireCodec(255, 190, signing=rx_signing)
    plain = wire.WireCodec(1, 1)
    hb = wire.heartbeat_fields(True, False, False)
    data = (
        plain.pack(plain.mav.heartbeat_encode(**hb))
        + tx.pack(tx.mav.heartbeat_encode(**hb))
        + plain.pack(plain.mav.heartbeat_encode(**hb))
        + tx.pack(tx.mav.heartbeat_encode(**hb))
    )
    got = rx.parse(data)
    assert [wire.signing_verdict(m).kind for m in got] == ["ok", "ok"]
    assert [wire.signing_verdict(m).timestamp for m in got] == [T0, T0 + 1]
    assert rx.parser.counters["signing_unsigned"] == 2 and rx.parser.counters["frames_ok"] == 4
    # the newest accepted timestamp is the receiver's own floor: its next frame is above it
    out = rx.pack(rx.mav.heartbeat_encode(**hb))
    assert int.from_bytes(out[-12:-6], "little") == T0 + 2


def test_codec_close_without_signing_is_a_no_op_and_with_it_persists(tmp_path):
    plain = wire.WireCodec(1, 1)
    assert plain.close() is None
    path = tmp_path / "ts"
    codec = wire.WireCodec(255, 190, signing=signing.LinkSigning(KEY, lambda: T0, store_path=path))
    codec.pack(codec.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False)))
    codec.pack(codec.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False)))
    codec.close()
    assert int(path.read_text()) == T0 + 1


def test_signing_verdict_of_a_plain_object_is_none():
    class Msg:
        pass

    assert wire.signing_verdict(Msg()) is None
    m = Msg()
    m.signing_verdict = "v"
    assert wire.signing_verdict(m) == "v"


# -- thrust_body from the raw frame ------------------------------------------------------------------------
def _sat_payload(thrust_body: bytes) -> bytes:
    mav = apm()
    base = bytes(mav.set_attitude_target_encode(1, 1, 1, 39, [1.0, 0, 0, 0], 0, 0, 0, 0.25).pack(mav))[10:-2]
    return base.ljust(39, b"\x00") + thrust_body


def _sat_frame(thrust_body: bytes, signed: bool = False) -> bytes:
    frame = v2_frame(82, _sat_payload(thrust_body), apm2.MAVLink_set_attitude_target_message.crc_extra)
    if signed:
        frame = signing.Signer(KEY, 5, lambda: T0).sign(frame)
    return frame


@pytest.mark.parametrize("signed", [False, True])
@pytest.mark.parametrize(
    "ext,value",
    [
        (struct.pack("<3f", -0.625, 0.5, 0.25), -0.625),
        (struct.pack("<f", 0.75), 0.75),  # trailing zeros truncated
        # a short extension is zero-padded: 3 bytes, then 1 byte (never space-padded)
        (b"\x00\x00\x80", struct.unpack("<f", b"\x00\x00\x80\x00")[0]),
        (b"\x00\x00\x80\x3f", 1.0),
        (b"\x01", struct.unpack("<f", b"\x01\x00\x00\x00")[0]),
        (struct.pack("<3f", 0.0, 2.0, 3.0), 0.0),
    ],
)
def test_thrust_body_x_reads_the_extension(ext, value, signed):
    frame = _sat_frame(ext, signed)
    assert wire.thrust_body_x(frame) == value
    assert wire.thrust_body_x(bytearray(frame)) == value
    # pymavlink's decoder agrees on the base fields and, where it knows the field, on thrust_body
    (msg,) = wire.WireCodec(1, 1).parse(frame)
    assert msg.thrust == 0.25 and msg.type_mask == 39
    if hasattr(msg, "thrust_body"):
        assert msg.thrust_body[0] == value


@pytest.mark.parametrize("signed", [False, True])
def test_thrust_body_x_of_a_base_payload_is_none(signed):
    frame = _sat_frame(b"", signed)
    assert len(frame) == 10 + 39 + 2 + (13 if signed else 0)
    assert wire.thrust_body_x(frame) is None


def test_thrust_body_x_of_other_frames_is_none():
    mav1 = apm(1)
    v1_sat = bytes(mav1.set_attitude_target_encode(1, 1, 1, 39, [1.0, 0, 0, 0], 0, 0, 0, 0.25).pack(mav1))
    assert wire.thrust_body_x(v1_sat) is None
    # a long MAVLink 1 frame: its payload would hold a float where a v2 extension sits
    v1_long = bytes(mav1.file_transfer_protocol_encode(1, 1, 1, [0x3F] * 251).pack(mav1))
    assert wire.thrust_body_x(v1_long) is None
    for short in (b"", b"\xfd", b"\xfd\x28", b"\xfd\x28\x01", b"\xfd\x28\x00\x00\x00\x00\x00"):
        assert wire.thrust_body_x(short) is None


# -- the frame parser: counters, bad regions across feeds ------------------------------------------------
def test_parser_counters_start_at_zero_and_keep_what_was_there():
    assert counters_of(new_parser()) == expect()
    mine = {"frames_ok": 5, "crc_errors": 2, "other": 9}
    p = new_parser(mine)
    assert p.counters is mine
    p.feed(hb_frame() + bad_crc(hb_frame()))
    assert mine == {**expect(frames_ok=6, crc_errors=3), "other": 9}


def test_garbage_in_a_later_feed_is_counted_in_full():
    p = new_parser()
    assert len(p.feed(hb_frame())) == 1
    assert len(p.feed(b"\x00\x01\x02" + hb_frame())) == 1
    assert counters_of(p) == expect(frames_ok=2, garbage_bytes=3)
    assert len(p.feed(b"\x55")) == 0
    assert counters_of(p) == expect(frames_ok=2, garbage_bytes=4) and p.pending_bytes == 0


@pytest.mark.parametrize("version", [1, 2])
def test_back_to_back_bad_frames_are_one_crc_error_each(version):
    p = new_parser()
    data = bad_crc(gpi_frame(version)) + bad_crc(hb_frame(version)) + hb_frame(version)
    msgs = p.feed(data)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert counters_of(p) == expect(frames_ok=1, crc_errors=2)


def test_bad_frames_in_separate_feeds_are_counted_each():
    p = new_parser()
    assert p.feed(bad_crc(gpi_frame())) == []
    assert p.feed(bad_crc(gpi_frame())) == []
    assert p.feed(bad_crc(hb_frame(1))) == []
    assert counters_of(p) == expect(crc_errors=3) and p.pending_bytes == 0
    assert len(p.feed(hb_frame())) == 1
    assert counters_of(p) == expect(crc_errors=3, frames_ok=1)


def test_a_bad_frame_split_across_feeds_is_one_crc_error():
    data = bad_crc(gpi_frame()) + b"\x01\x02" + hb_frame()
    for k in range(len(data) + 1):
        p = new_parser()
        msgs = p.feed(data[:k]) + p.feed(data[k:])
        assert [m.get_type() for m in msgs] == ["HEARTBEAT"], k
        assert counters_of(p) == expect(frames_ok=1, crc_errors=1, garbage_bytes=2), k


def test_feeds_of_one_byte_hold_a_frame_until_complete():
    frame = gpi_frame()
    p = new_parser()
    for k, b in enumerate(frame[:-1]):
        assert p.feed(bytes([b])) == []
        assert p.pending_bytes == k + 1
    (msg,) = p.feed(frame[-1:])
    assert msg.get_type() == "GLOBAL_POSITION_INT" and p.pending_bytes == 0
    assert counters_of(p) == expect(frames_ok=1)


def test_a_header_of_two_bytes_waits_and_of_three_is_sized():
    p = new_parser()
    assert p.feed(b"\xfd\x09") == [] and p.pending_bytes == 2
    assert p.feed(b"\x00") == [] and p.pending_bytes == 3
    assert p._frame_len(0) == 10 + 9 + 2
    signed = new_parser()
    signed.feed(b"\xfd\x09\x01")
    assert signed._frame_len(0) == 10 + 9 + 2 + 13
    v1 = new_parser()
    v1.feed(b"\xfe\x09\x01")  # v1: byte 2 is the sequence number, no signature
    assert v1._frame_len(0) == 6 + 9 + 2
    assert v1.feed(b"\x00" * 13) == [] and v1.pending_bytes == 16  # 17 needed
    assert counters_of(v1) == expect()


def test_a_magic_right_after_a_failed_magic_is_tried_next():
    """A failed candidate whose length byte is itself a magic: the frame starting there is
    tried next (counted as garbage inside the counted span), never skipped."""
    # an outer v1 candidate at 0 of length 0xFD: 6 + 253 + 2 = 261 bytes, CRC wrong
    outer = bytes([0xFE, 0xFD]) + bytes(259)
    assert len(outer) == 261
    p = new_parser()
    assert p.feed(outer) == []
    # the inner v2 candidate at 1 (length 0x00 there) is bad too: counted as garbage
    assert counters_of(p) == expect(crc_errors=1, garbage_bytes=1)
    assert p.pending_bytes == 0


def test_a_frame_inside_a_failed_span_is_found_at_once():
    """A bad candidate whose span holds a complete valid frame right after its magic byte."""
    frame = gpi_frame()
    for magic in (b"\xfe", b"\xfd"):
        p = new_parser()
        msgs = p.feed(magic + frame)
        assert [m.get_type() for m in msgs] == ["GLOBAL_POSITION_INT"], magic
        assert counters_of(p) == expect(frames_ok=1, truncated_frames=1)


def test_a_frame_ending_exactly_at_the_buffer_end_proves_truncation():
    frame = hb_frame()
    data = b"\xfe\x30" + frame  # a 56-byte v1 candidate; the frame inside ends the buffer
    p = new_parser()
    (msg,) = p.feed(data)
    assert msg.get_srcSystem() == 7
    assert counters_of(p) == expect(frames_ok=1, truncated_frames=1) and p.pending_bytes == 0


def test_an_unknown_message_id_then_a_valid_frame():
    unknown = v2_frame(42000, b"\x01\x02\x03", 0)
    p = new_parser()
    msgs = p.feed(unknown + unknown + hb_frame())
    assert len(msgs) == 1
    assert counters_of(p) == expect(frames_ok=1, unknown_msgids=2)


def test_bad_incompat_flags_are_counted_as_such():
    for flags in (0x02, 0x03, 0x80):
        frame = v2_frame(0, bytes(hb_frame()[10:-2]), apm2.MAVLink_heartbeat_message.crc_extra, flags=flags)
        p = new_parser()
        msgs = p.feed(frame + hb_frame())
        assert len(msgs) == 1
        if flags & 0x01:
            # flagged signed: 13 bytes longer, so the candidate reaches into the next frame
            assert counters_of(p) == expect(frames_ok=1, truncated_frames=1), flags
        else:
            assert counters_of(p) == expect(frames_ok=1, bad_flags=1), flags


def test_a_frame_pymavlink_refuses_without_a_crc_error_is_bad_payload():
    """The codec's pymavlink object told to require signatures refuses an unsigned frame
    ("Invalid signature", a MAVError that is no CRC error): counted as bad_payload."""
    codec = wire.WireCodec(255, 190)
    codec.mav.signing.secret_key = KEY
    codec.mav.signing.allow_unsigned_callback = lambda mav, msgid: False
    assert codec.parse(hb_frame() + hb_frame()) == []
    assert counters_of(codec.parser) == expect(bad_payload=2)


def _decoder_raising(exc: Exception):
    """A pymavlink MAVLink object whose decode raises ``exc`` (what the parser must classify)."""

    class Raising(wire.mavlink.MAVLink):
        def decode(self, msgbuf):
            raise exc

    return Raising(None)


@pytest.mark.parametrize(
    "exc,cause",
    [
        (wire.mavlink.MAVError("invalid MAVLink CRC in msgID 0 0x1234 should be 0x4321"), "crc_errors"),
        (wire.mavlink.MAVError("Bad message of type X length 3 needs 9"), "bad_payload"),
        (struct.error("unpack requires a buffer of 9 bytes"), "bad_payload"),
        (UnicodeDecodeError("ascii", b"\xff", 0, 1, "bad"), "bad_payload"),
    ],
)
def test_decoder_errors_are_classified_by_cause(exc, cause):
    p = wire.FrameParser(_decoder_raising(exc))
    assert p.feed(hb_frame() + b"\x00") == []
    assert counters_of(p) == expect(garbage_bytes=1, **{cause: 1})


def test_after_a_bad_frame_parsing_resumes_at_its_end_not_at_a_later_magic():
    """A failed v2 candidate with no magic inside: the next candidate is the byte after its
    span (here a v2 frame), not the next magic found anywhere further on (a v1 frame)."""
    bad = bad_crc(gpi_frame(2, k=3))
    assert 0xFE not in bad and 0xFD not in bad[1:]  # the premise
    data = bad + hb_frame(2, sysid=8) + hb_frame(1, sysid=9)
    p = new_parser()
    assert [m.get_srcSystem() for m in p.feed(data)] == [8, 9]
    assert counters_of(p) == expect(frames_ok=2, crc_errors=1)


def _v1_frame(
    msgid: int, payload: bytes, crc_extra: int, seq: int = 0, sysid: int = 9, compid: int = 1
) -> bytes:
    header = bytes([0xFE, len(payload), seq, sysid, compid, msgid])
    crc = apm1.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


def test_a_failure_inside_a_counted_span_adds_one_garbage_byte_to_the_garbage_before():
    # a GPI frame whose payload holds an 11-byte v1 candidate with a wrong CRC, its own CRC broken
    inner = bytes([0xFE, 3, 0, 1, 1, 0, 10, 11, 12, 0x20, 0x21])
    payload = bytes(range(1, 5)) + inner + bytes(range(20, 33))
    outer = bad_crc(v2_frame(33, payload, apm2.MAVLink_global_position_int_message.crc_extra))
    p = new_parser()
    msgs = p.feed(b"\x00\x01" + outer + hb_frame())
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert counters_of(p) == expect(frames_ok=1, crc_errors=1, garbage_bytes=3)


def test_bytes_of_a_valid_frame_never_start_another_frame():
    """A frame whose last CRC byte is a magic, followed by a bad candidate: the v1 "frame" that
    would start at that CRC byte (and is valid, by construction) is never parsed, because its
    first byte belongs to a frame already taken."""
    mav = apm(2, 7)
    first = bytes(mav.heartbeat_encode(FIXED_WING, ARDUPILOTMEGA, CUSTOM, 14, ACTIVE).pack(mav))
    assert first[-1] == 0xFE  # custom_mode 14 chosen for that
    # a valid v1 frame of length 0xFD starting at that byte; from its second byte on it reads as
    # a v2 candidate (length 5, incompat flags 0x02: bad flags)
    overlap = _v1_frame(0, bytes(253), apm1.MAVLink_heartbeat_message.crc_extra, seq=5, sysid=2)
    assert overlap[1] == 0xFD and apm1.MAVLink(None).decode(bytearray(overlap)).get_type() == "HEARTBEAT"
    p = new_parser()
    msgs = p.feed(first + overlap[1:])
    assert [bytes(m.get_msgbuf()) for m in msgs] == [first]
    assert p.counters["frames_ok"] == 1 and p.counters["bad_flags"] == 1


def test_thrust_body_x_ignores_bytes_beyond_the_extension():
    """A payload longer than SET_ATTITUDE_TARGET's (a newer dialect's extra fields): pymavlink
    decodes it, and thrust_body[0] is still the float after the base payload."""
    frame = _sat_frame(struct.pack("<3f", 0.5, 0.25, 0.125) + b"\x07\x08\x09")
    (msg,) = wire.WireCodec(1, 1).parse(frame)
    assert msg.thrust == 0.25
    assert wire.thrust_body_x(frame) == 0.5


def test_the_codecs_pymavlink_object_can_send_and_parse_robustly():
    """``codec.mav`` is a working pymavlink MAVLink: its ``*_send`` helpers pack into a file
    that swallows the bytes (the codec is sans-IO), and its own parser is in robust mode (bad
    bytes come back as BAD_DATA, not raised)."""
    codec = wire.WireCodec(4, 1)
    codec.mav.heartbeat_send(FIXED_WING, ARDUPILOTMEGA, CUSTOM, CRUISE, ACTIVE)
    assert codec.mav.seq == 1 and codec.mav.total_packets_sent == 1
    got = codec.mav.parse_buffer(bad_crc(hb_frame()))
    assert [m.get_type() for m in got] == ["BAD_DATA"]


@given(
    st.floats(-90, 90),
    st.floats(-180, 180),
    st.floats(-500, 5000),
    st.floats(-0.2, 0.2),
    st.floats(-0.2, 0.2),
    st.floats(-1000, 1000),
)
@settings(max_examples=500, deadline=None)
def test_geodetic_to_ned_is_pymap3d_s_bit_for_bit(lat0, lon0, h0, dlat, dlon, dh):
    """The station's conversion of every report (link/wire/units.py: its own steps on Python
    floats) gives pymap3d.geodetic2ned's bits: the lockstep figures depend on them."""
    import pymap3d

    from link.wire.units import geodetic_to_ned

    lat, lon, alt = max(-90.0, min(90.0, lat0 + dlat)), max(-180.0, min(180.0, lon0 + dlon)), h0 + dh
    n, e, d = pymap3d.geodetic2ned(lat, lon, alt, lat0, lon0, h0)
    assert geodetic_to_ned(lat, lon, alt, (lat0, lon0, h0)) == (float(n), float(e), float(d))


def test_geodetic_to_ned_off_the_earth_is_pymap3d_s_nan():
    import warnings

    from link.wire.units import geodetic_to_ned

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = geodetic_to_ned(float("inf"), 8.0, 500.0, (47.0, 8.0, 500.0))
    assert all(math.isnan(x) for x in out)
