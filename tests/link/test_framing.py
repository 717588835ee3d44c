"""The frame scanner a frame-aware modem uses (link/radio/framing.py)."""

from __future__ import annotations

from hypothesis import example, given, settings
from hypothesis import strategies as st

from link.radio import framing


def test_v1_v2_and_signed_frames_are_found_whole(frames):
    stream = frames.heartbeat(1) + frames.set_attitude_target(2) + frames.big_signed()
    units = framing.scan(stream)
    assert [(u.kind, u.length, u.msgid, u.version) for u in units] == [
        ("frame", 17, 0, 1),
        ("frame", 51, 82, 2),
        ("frame", 279, 110, 2),
    ]


def test_junk_between_frames_is_raw_and_tail_is_partial(frames):
    hb = frames.heartbeat()
    stream = b"\x00\x11junk" + hb + b"zz" + hb[:10]
    kinds = [(u.kind, u.start, u.length) for u in framing.scan(stream)]
    assert kinds == [("raw", 0, 6), ("frame", 6, 21), ("raw", 27, 2), ("partial", 29, 10)]


def test_magic_with_unknown_incompat_flag_is_not_a_frame():
    assert framing.frame_length(b"\xfd\x09\x02", 0) == 0
    assert framing.frame_length(b"\xfd\x09", 0) is None
    assert framing.frame_length(b"\xfe", 0) is None


def test_message_names_come_from_the_dialect():
    assert framing.message_name(33) == "GLOBAL_POSITION_INT"
    assert framing.message_name(82) == "SET_ATTITUDE_TARGET"
    assert framing.message_name(0xFFFFFF) == "MSG_16777215"


def _sample_frames() -> dict[str, bytes]:
    from pymavlink.dialects.v10 import common as mavlink1
    from pymavlink.dialects.v20 import common as mavlink2

    v1 = mavlink1.MAVLink(None, srcSystem=1, srcComponent=1)
    v2 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signed = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key = bytes(32)
    signed.signing.sign_outgoing = True
    signed.signing.link_id = 0xFD  # the signature starts with a magic byte
    return {
        "hb1": v1.heartbeat_encode(6, 8, 0, 0, 4).pack(v1),
        "hb2": v2.heartbeat_encode(6, 8, 0, 0, 4).pack(v2),
        "gpi": v2.global_position_int_encode(1, 2, 3, 4, 5, 6, 7, 8, 9).pack(v2),
        "big": signed.file_transfer_protocol_encode(1, 1, 1, [7] * 251).pack(signed),
        "hbs": signed.heartbeat_encode(6, 8, 0, 0, 4).pack(signed),  # 21 + 13 B signature
    }


SAMPLES = _sample_frames()
NO_MAGIC = st.binary(max_size=5).filter(lambda b: 0xFD not in b and 0xFE not in b)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(sorted(SAMPLES)), NO_MAGIC), max_size=8))
@example([])
@example([("hbs", b""), ("hb2", b"")])  # signed then unsigned, back to back
@example([("big", b""), ("hbs", b"\x00"), ("big", b"")])
@example([("hb1", b""), ("hb2", b""), ("gpi", b""), ("hbs", b"")])
def test_units_tile_the_stream_and_recover_every_frame(pieces):
    stream = b"".join(SAMPLES[name] + junk for name, junk in pieces)
    units = framing.scan(stream)
    pos = 0
    for u in units:  # contiguous, non-overlapping, covering the whole stream
        assert u.start == pos and u.length > 0
        pos = u.end
    assert pos == len(stream)
    found = [stream[u.start : u.end] for u in units if u.kind == "frame"]
    assert found == [SAMPLES[name] for name, _ in pieces]
    assert not any(u.kind == "partial" for u in units)
