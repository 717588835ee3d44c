"""The fast decoder (``link.wire.frames.decode_plain_v2``) against pymavlink's ``MAVLink.decode``,
the reference: on random frames of every plain message it builds the same object, attribute for
attribute; on corrupted frames and garbage the parser accepts, rejects and counts exactly what
it did with pymavlink alone (signed frames and every non-plain message are still pymavlink's).
And the table CRC-16/MCRF4XX against the C one pymavlink uses."""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from link import wire
from link.wire import frames
from link.wire.frames import FrameParser, crc16_mcrf4xx, crc16_mcrf4xx_table, decode_plain_v2

PLAIN = sorted(frames._PLAIN)
_FORMAT_RANGES = {
    "B": st.integers(0, 255),
    "b": st.integers(-128, 127),
    "H": st.integers(0, 0xFFFF),
    "h": st.integers(-0x8000, 0x7FFF),
    "I": st.integers(0, 0xFFFFFFFF),
    "i": st.integers(-0x80000000, 0x7FFFFFFF),
    "Q": st.integers(0, 2**64 - 1),
    "q": st.integers(-(2**63), 2**63 - 1),
    "f": st.floats(width=32, allow_nan=False),
    "d": st.floats(allow_nan=False),
}


def _state(m) -> tuple[dict, dict]:
    d = dict(vars(m))
    return d, vars(d.pop("_header"))


@st.composite
def plain_frame(draw):
    """A valid unsigned MAVLink 2 frame of a plain message, from random field values."""
    msgid = draw(st.sampled_from(PLAIN))
    cls = mavlink.mavlink_map[msgid]
    fmt = cls.unpacker.format.lstrip("<")
    values = [draw(_FORMAT_RANGES[c]) for c in fmt]
    ordered = [values[wire_pos] for wire_pos in cls.orders]  # the constructor's order
    msg = cls(*ordered)
    mav = mavlink.MAVLink(None, draw(st.integers(0, 255)), draw(st.integers(0, 255)))
    mav.seq = draw(st.integers(0, 255))
    return bytes(msg.pack(mav))


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plain_frame())
def test_the_fast_decoder_builds_what_pymavlink_builds(frame):
    ref = mavlink.MAVLink(None, 0, 0).decode(bytearray(frame))
    fast = decode_plain_v2(bytearray(frame), 0, len(frame))
    assert fast is not None
    assert type(fast) is type(ref)
    assert _state(fast) == _state(ref)


@settings(max_examples=300, deadline=None)
@given(plain_frame(), st.integers(0, 400), st.integers(1, 255))
def test_a_corrupted_frame_is_not_decoded_fast(frame, at, xor):
    """Any byte changed after the magic: the CRC catches it (or the header no longer names a plain
    message), so the fast decoder declines and pymavlink gets to name the fault."""
    buf = bytearray(frame)
    k = 1 + at % (len(buf) - 1)
    if k in (1, 2):  # the length and the flags size and route the frame: the parser's, not decode's
        return
    buf[k] ^= xor
    assert decode_plain_v2(buf, 0, len(buf)) is None


def _counts_and_messages(data: bytes, fast: bool):
    counters: dict[str, int] = {}
    p = FrameParser(mavlink.MAVLink(None, 0, 0), counters)
    p._fast = fast
    msgs = []
    for k in range(0, len(data), 97):  # in pieces, as a stream arrives
        msgs += p.feed(data[k : k + 97])
    return counters, [(type(m).__name__, _state(m)) for m in msgs]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.one_of(
            plain_frame(),
            plain_frame().map(lambda f: f[:-3]),  # cut short
            plain_frame().map(lambda f: f[:5] + bytes([f[5] ^ 0x5A]) + f[6:]),  # a bad CRC
            st.binary(max_size=60),  # garbage (with the odd magic byte)
            st.just(b"\xfd\x09\x00\x00\x00\x01\x01"),  # a bare header
            st.just(b"\xfd\x05\x04\x00\x00\x01\x01\x00\x00\x00"),  # bad incompatibility flags
        ),
        max_size=12,
    )
)
def test_the_parser_counts_and_returns_the_same_with_and_without_the_fast_decoder(pieces):
    data = b"".join(pieces)
    assert _counts_and_messages(data, True) == _counts_and_messages(data, False)


def test_signed_and_non_plain_frames_are_pymavlink_s():
    c = wire.WireCodec(3, 1, 2)
    q = wire.euler_to_quaternion(0.1, 0.0, 0.2)
    sp = c.pack(wire.Setpoint(1.0, 1, 1, wire.TYPEMASK_BODY_RATES_IGNORE, q, thrust=0.5).encode(c.mav))
    assert decode_plain_v2(bytearray(sp), 0, len(sp)) is None  # q is an array: not plain
    text = c.pack(c.mav.statustext_encode(6, b"hello"))
    assert decode_plain_v2(bytearray(text), 0, len(text)) is None  # a char field: not plain
    hb = bytearray(
        c.pack(c.mav.heartbeat_encode(**wire.heartbeat_fields(armed=True, guided=True, failsafe=False)))
    )
    hb[2] = mavlink.MAVLINK_IFLAG_SIGNED  # a signed frame never reaches the fast decoder
    counters: dict[str, int] = {}
    p = FrameParser(mavlink.MAVLink(None, 0, 0), counters)
    calls = []
    real = frames.decode_plain_v2
    frames.decode_plain_v2 = lambda *a: calls.append(a) or real(*a)
    try:
        p.feed(bytes(hb) + bytes(13))
    finally:
        frames.decode_plain_v2 = real
    assert calls == []


def test_the_station_s_datagram_decodes_fast():
    c = wire.WireCodec(7, 1, 2)
    pos = wire.GlobalPosition(
        time_s=2.5,
        lat_deg=47.1,
        lon_deg=8.2,
        alt_m=510.0,
        relative_alt_m=10.0,
        vel_ned_mps=(12.5, 0.1, -0.2),
        course_rad=0.1,
    )
    hb = c.mav.heartbeat_encode(**wire.heartbeat_fields(armed=True, guided=True, failsafe=False))
    data = bytearray(
        c.pack(hb) + c.pack(pos.encode(c.mav)) + c.pack(c.mav.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0))
    )
    i = 0
    for name in ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE"):
        n = 12 + data[i + 1]
        m = decode_plain_v2(data, i, n)
        assert m is not None and m.get_type() == name and m.get_srcSystem() == 7
        assert _state(m) == _state(mavlink.MAVLink(None, 0, 0).decode(bytearray(data[i : i + n])))
        i += n


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_the_table_crc_is_the_c_crc(data, start):
    assert crc16_mcrf4xx_table(data, start) == crc16_mcrf4xx(data, start)


def test_the_table_crc_check_value():
    assert crc16_mcrf4xx_table(b"123456789") == 0x6F91  # CRC-16/MCRF4XX's check value
    assert struct.pack("<H", crc16_mcrf4xx_table(b"")) == b"\xff\xff"


@pytest.mark.parametrize(
    "msgid", [mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
)
def test_the_station_s_messages_are_plain(msgid):
    assert msgid in frames._PLAIN
