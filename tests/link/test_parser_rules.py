"""FrameParser rules (link/wire/) that a one-line bug breaks silently: signed MAVLink 2
frames, one count per bad region, and a valid frame behind a failed candidate in any split.

Reference frames come from pymavlink (the project's codec), signed frames from pymavlink's
own signing (``MAVLink.signing``), so the tests do not share the parser's idea of a frame.
Splits are enumerated explicitly: every test here is deterministic.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from link import wire

KEY = bytes(range(100, 132))  # 32-byte secret key
# A link id and timestamp whose bytes are MAVLink magics: the signature itself then holds
# frame starts (0xFD, 0xFE) that a parser blind to the signature would stumble on.
LINK_ID = 0xFD
TIMESTAMP = 0x01FE05FDFE05  # 48-bit, little-endian on the wire: 05 FE FD 05 FE 01

FAILURES = ("crc_errors", "truncated_frames", "unknown_msgids", "bad_flags", "bad_payload")


def signing_mav(sysid: int = 3, link_id: int = LINK_ID, timestamp: int = TIMESTAMP) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.signing.secret_key = KEY
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return mav


def heartbeat(mav) -> bytes:
    return bytes(mav.heartbeat_encode(**wire.heartbeat_fields(True, True, False)).pack(mav))


def gpi(mav, k: int) -> bytes:
    return bytes(
        mav.global_position_int_encode(k, 350000000 + k, 1390000000, 100000, 1000, 3, -2, 1, 9000).pack(mav)
    )


def sat(mav, k: int) -> bytes:
    return bytes(mav.set_attitude_target_encode(k, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5).pack(mav))


def parser():
    counters: dict[str, int] = {}
    return wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, counters=counters).parser, counters


def fed_in_two(data: bytes, k: int):
    p, c = parser()
    msgs = p.feed(data[:k]) + p.feed(data[k:])
    return msgs, c, p.pending_bytes


def clean(counters: dict[str, int], frames_ok: int) -> dict[str, int]:
    """The counters of a stream of ``frames_ok`` valid frames and nothing else."""
    return {k: (frames_ok if k == "frames_ok" else 0) for k in counters}


# ------------------------------------------------------------------ signed frames
def test_reference_signed_heartbeat_is_what_pymavlink_verifies():
    """The premise: the frame is signed (flag 0x01, 13 more bytes) and pymavlink, holding the
    key, accepts its signature."""
    signed = heartbeat(signing_mav())
    plain = heartbeat(mavlink2.MAVLink(None, srcSystem=3, srcComponent=1))
    assert signed[2] & mavlink2.MAVLINK_IFLAG_SIGNED and not plain[2]
    assert len(signed) == len(plain) + 13
    assert signed[-13] == LINK_ID and wire.mavlink.PROTOCOL_MARKER_V2 in signed[-13:]
    verifier = mavlink2.MAVLink(None)
    verifier.signing.secret_key = KEY
    verifier.signing.allow_unsigned_callback = lambda mav, msgid: False
    (msg,) = verifier.parse_buffer(signed)
    assert msg.get_type() == "HEARTBEAT"
    assert verifier.signing.goodsig_count == 1 and verifier.signing.badsig_count == 0


def test_signed_heartbeat_is_one_frame_in_every_split():
    signed = heartbeat(signing_mav())
    for k in range(len(signed) + 1):
        msgs, c, pending = fed_in_two(signed, k)
        assert [(m.get_type(), m.get_srcSystem()) for m in msgs] == [("HEARTBEAT", 3)], k
        assert c == clean(c, 1), k
        assert pending == 0


def _mixed_parts() -> list[tuple[bytes, tuple[str, int]]]:
    """Signed v2 frames from two vehicles interleaved with unsigned v2 and v1 frames, each
    with the (type, sysid) it carries."""
    s3, s4 = signing_mav(3), signing_mav(4, link_id=0xFE, timestamp=0xFDFDFEFE)
    u5 = mavlink2.MAVLink(None, srcSystem=5, srcComponent=1)
    v6 = mavlink1.MAVLink(None, srcSystem=6, srcComponent=1)
    parts = [
        (heartbeat(s3), ("HEARTBEAT", 3), True),
        (gpi(u5, 1), ("GLOBAL_POSITION_INT", 5), False),
        (sat(s4, 2), ("SET_ATTITUDE_TARGET", 4), True),
        (heartbeat(v6), ("HEARTBEAT", 6), False),
        (gpi(s3, 3), ("GLOBAL_POSITION_INT", 3), True),
        (gpi(s4, 4), ("GLOBAL_POSITION_INT", 4), True),
        (heartbeat(u5), ("HEARTBEAT", 5), False),
        (sat(s3, 5), ("SET_ATTITUDE_TARGET", 3), True),
        (gpi(v6, 6), ("GLOBAL_POSITION_INT", 6), False),
        (heartbeat(s4), ("HEARTBEAT", 4), True),
    ]
    for frame, _, signed in parts:
        assert bool(frame[0] == 0xFD and frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED) is signed
    return [(frame, what) for frame, what, _ in parts]


MIXED = _mixed_parts()
MIXED_DATA = b"".join(f for f, _ in MIXED)
MIXED_EXPECTED = [what for _, what in MIXED]


def _kinds(msgs) -> list[tuple[str, int]]:
    return [(m.get_type(), m.get_srcSystem()) for m in msgs]


@pytest.mark.parametrize("chunk", [None, 1, 2, 3, 7, 13, 20, 34, 51, 64])
def test_signed_frames_interleaved_with_unsigned_ones(chunk):
    p, c = parser()
    step = chunk or len(MIXED_DATA)
    msgs = []
    for i in range(0, len(MIXED_DATA), step):
        msgs += p.feed(MIXED_DATA[i : i + step])
    assert _kinds(msgs) == MIXED_EXPECTED
    assert c == clean(c, len(MIXED))
    assert p.pending_bytes == 0


def test_signed_frames_interleaved_with_unsigned_ones_in_every_split():
    for k in range(len(MIXED_DATA) + 1):
        msgs, c, pending = fed_in_two(MIXED_DATA, k)
        assert _kinds(msgs) == MIXED_EXPECTED and c == clean(c, len(MIXED)) and pending == 0, k


@given(
    st.lists(st.binary(max_size=20), min_size=10, max_size=10),
    st.lists(st.integers(1, 60), min_size=1, max_size=8),
)
@example(garbage=[b"\xfd\x09\x01"] + [b""] * 9, chunks=[15])  # a signed header cut short
@example(garbage=[b""] * 10, chunks=[21])  # the signature arrives after its unsigned length
@example(garbage=[b"\xfe\x05"] * 10, chunks=[14])  # the split-frame case before signed frames
@example(garbage=[b"\xfd"] * 10, chunks=[1])
def test_signed_stream_survives_garbage_in_any_chunking(garbage, chunks):
    """Arbitrary bytes between the frames of the mixed stream never cost a valid frame."""
    data = b"".join(g + f for g, (f, _) in zip(garbage, MIXED))
    p, c = parser()
    msgs, i, k = [], 0, 0
    while i < len(data):
        step = chunks[k % len(chunks)]
        msgs += p.feed(data[i : i + step])
        i += step
        k += 1
    assert _kinds(msgs) == MIXED_EXPECTED
    assert c["frames_ok"] == len(MIXED)
    if not any(garbage):
        assert c == clean(c, len(MIXED))


# ------------------------------------------------------------------ one bad region, one count
def _v2_frame(msgid: int, payload: bytes, crc_extra: int, seq: int = 0, sysid: int = 9) -> bytes:
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, sysid, 1, msgid & 0xFFFF, msgid >> 16)
    crc = wire.mavlink.x25crc(header[1:] + payload + bytes([crc_extra])).crc
    return header + payload + struct.pack("<H", crc)


def _bad_frame_holding(inner: bytes, at: int) -> bytes:
    """A GLOBAL_POSITION_INT frame (40 B) whose payload holds ``inner`` at payload offset
    ``at``, with its CRC then broken."""
    payload = bytearray(range(1, 29))  # 28 bytes, no magic
    payload[at : at + len(inner)] = inner
    payload = bytes(payload[:28])
    frame = bytearray(_v2_frame(33, payload, wire.mavlink.MAVLink_global_position_int_message.crc_extra))
    frame[-1] ^= 0x55
    assert frame[-2] not in (0xFD, 0xFE) and frame[-1] not in (0xFD, 0xFE)
    return bytes(frame)


# A v1 HEARTBEAT-id candidate of 6 + 3 + 2 = 11 bytes whose CRC is wrong.
INNER_SHORT = bytes([0xFE, 3, 0, 1, 1, 0, 10, 11, 12, 0x20, 0x21])
# A v1 candidate claiming 16 payload bytes (24 in all): it reaches past the outer frame's end.
INNER_LONG_HEADER = bytes([0xFE, 16, 0, 1, 1, 0, 10, 11])


def _trailer() -> bytes:
    return heartbeat(mavlink2.MAVLink(None, srcSystem=7, srcComponent=1))


@pytest.mark.parametrize(
    "inner,at",
    [
        (INNER_SHORT, 4),  # wholly inside the outer frame's span
        (INNER_LONG_HEADER, 20),  # starts inside, ends 14 bytes into the next (valid) frame
    ],
    ids=["inside", "overhanging"],
)
def test_a_bad_region_with_a_failing_candidate_inside_is_one_crc_error(inner, at):
    outer = _bad_frame_holding(inner, at)
    data = outer + _trailer()
    # the premise: alone, the inner candidate is one failure (so a second count would show)
    j = 10 + at
    n = 6 + inner[1] + 2
    p, c = parser()
    p.feed(data[j : j + n])
    assert sum(c[f] for f in FAILURES) == 1 and c["frames_ok"] == 0
    expected = {
        **{k: 0 for k in wire.PARSER_COUNTERS},
        "frames_ok": 1,
        "crc_errors": 1,
        "garbage_bytes": 1,
    }  # the inner magic byte
    for k in range(len(data) + 1):
        msgs, c, pending = fed_in_two(data, k)
        assert [m.get_srcSystem() for m in msgs] == [7], k
        assert c == expected, k
        assert pending == 0


# ------------------------------------------------------------------ split frame regression
def _real_frames() -> dict[str, bytes]:
    return {
        "v2": heartbeat(mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)),
        "v1": heartbeat(mavlink1.MAVLink(None, srcSystem=7, srcComponent=1)),
        "signed": heartbeat(signing_mav(7)),
        "gpi": gpi(mavlink2.MAVLink(None, srcSystem=7, srcComponent=1), 1),
    }


@pytest.mark.parametrize("kind", sorted(_real_frames()))
def test_a_frame_behind_fe05_survives_every_split(kind):
    """b"\\xfe\\x05" is a v1 candidate of 13 bytes that swallows the real frame's first 11.
    When the candidate is complete before the frame is, it fails alone (a CRC error) and the
    frame must still be found at the magic inside its span; otherwise the complete frame
    proves the candidate truncated."""
    frame = _real_frames()[kind]
    data = b"\xfe\x05" + frame
    candidate_end = 6 + 5 + 2
    for k in range(len(data) + 1):
        msgs, c, pending = fed_in_two(data, k)
        assert [bytes(m.get_msgbuf()) for m in msgs] == [frame], k
        judged_alone = candidate_end <= k < len(data)
        assert c == {
            **clean(c, 1),
            "crc_errors": int(judged_alone),
            "truncated_frames": int(not judged_alone),
        }, k
        assert pending == 0
