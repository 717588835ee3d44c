"""MAVLink 2 signing (link/signing/), with pymavlink's signing as the reference implementation."""

from __future__ import annotations

import os
import stat

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from link import signing, wire
from link.signing import (
    NEW_STREAM_LIMIT,
    Signer,
    SigningKeyError,
    TimestampStore,
    TimestampStoreError,
    Verifier,
    load_key_file,
    write_key_file,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
T0 = 3_000_000_000_000  # about 2024-07 in 10 us units since 2015


def clock(value: int = T0):
    """A settable fake clock: call it for the time, set ``.t`` to move it."""

    class _Clock:
        t = value

        def __call__(self) -> int:
            return self.t

    return _Clock()


def v2(sysid: int = 255, compid: int = 190) -> mavlink2.MAVLink:
    return mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def sat_frame(mav=None, i: int = 1) -> bytes:
    """An unsigned SET_ATTITUDE_TARGET frame (the command an attacker without the key forges)."""
    mav = mav or v2()
    return bytes(mav.set_attitude_target_encode(i, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5).pack(mav))


def radio_status_frame(mav=None) -> bytes:
    mav = mav or v2(51, 68)
    return bytes(mav.radio_status_encode(200, 190, 80, 10, 5, 3, 1).pack(mav))


def pymavlink_signer(
    key: bytes = KEY, link_id: int = 0, timestamp: int = T0, sysid: int = 255, compid: int = 190
) -> mavlink2.MAVLink:
    mav = v2(sysid, compid)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return mav


def pymavlink_receiver(key: bytes = KEY) -> mavlink2.MAVLink:
    mav = v2(1, 1)
    mav.robust_parsing = True  # a refused frame comes back as MAVLink_bad_data, not raised
    mav.signing.secret_key = key
    return mav


def verifier(key: bytes = KEY, now: int = T0, **kw) -> Verifier:
    return Verifier(key, now_timestamp=lambda: now, **kw)


def with_timestamp(frame: bytes, ts: int, key: bytes | None = None) -> bytes:
    """``frame`` with its signature block's timestamp replaced; re-signed with ``key`` or left
    with the old (now wrong) signature."""
    body = frame[:-12] + ts.to_bytes(6, "little")
    sig = signing.frames._stamp_block(key, body) if key is not None else frame[-6:]
    return body + sig


# -- the frame: byte-identical to pymavlink ------------------------------------------------------
def test_signed_frames_are_byte_identical_to_pymavlink():
    ours = Signer(KEY, 3, clock(T0))
    ref = pymavlink_signer(link_id=3, timestamp=T0)
    plain = v2()
    for i in range(3):
        unsigned = sat_frame(plain, i)
        plain.seq += 1
        expected = bytes(ref.set_attitude_target_encode(i, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(ref))
        ref.seq += 1
        got = ours.sign(unsigned)
        assert got == expected
        assert len(got) == len(unsigned) + signing.SIGNATURE_BLOCK_LEN == 51 + 13
    assert ours.last_timestamp == T0 + 2  # +1 per frame while the clock stands still


def test_setting_the_flag_changes_the_crc():
    """The CRC covers header byte 2 (incompat flags): flag set without a new CRC is a CRC error."""
    unsigned = sat_frame()
    signed = Signer(KEY, 0, clock()).sign(unsigned)
    assert signed[-15:-13] != unsigned[-2:]
    flag_only = bytearray(signed)
    flag_only[-15:-13] = unsigned[-2:]
    rx = v2(1, 1)
    with pytest.raises(mavlink2.MAVError, match="CRC"):
        rx.decode(bytearray(flag_only))


def test_pymavlink_accepts_our_frames_and_refuses_a_wrong_key():
    ours = Signer(KEY, 7, clock())
    frames = [ours.sign(sat_frame(i=i)) for i in range(1, 4)]
    rx = pymavlink_receiver()
    msgs = rx.parse_buffer(b"".join(frames))
    assert [m.get_type() for m in msgs] == ["SET_ATTITUDE_TARGET"] * 3
    assert all(m.get_signed() and m.get_link_id() == 7 for m in msgs)
    assert rx.signing.goodsig_count == 3 and rx.signing.badsig_count == 0
    bad = pymavlink_receiver(OTHER_KEY).parse_buffer(frames[0])
    assert [m.get_type() for m in bad] == ["BAD_DATA"]


def test_our_verifier_accepts_pymavlink_frames():
    ref = pymavlink_signer(link_id=2)
    ver = verifier()
    for i in range(3):
        frame = ref.set_attitude_target_encode(i, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(ref)
        verdict = ver.verify(frame)
        assert verdict.kind == "ok" and verdict.accepted
        assert (verdict.msgid, verdict.sysid, verdict.compid, verdict.link_id) == (82, 255, 190, 2)
        assert verdict.timestamp == T0 + i
    assert ver.stream_timestamp(2, 255, 190) == T0 + 2
    assert ver.counters["ok"] == 3


# -- rejections ------------------------------------------------------------------------------------
def test_wrong_key_and_flipped_payload_byte_are_bad_signatures():
    frame = Signer(OTHER_KEY, 0, clock()).sign(sat_frame())
    ver = verifier()
    assert ver.verify(frame).kind == "bad_signature"
    good = Signer(KEY, 0, clock()).sign(sat_frame())
    flipped = bytearray(good)
    flipped[12] ^= 0x01  # a payload byte
    assert ver.verify(bytes(flipped)).kind == "bad_signature"
    assert ver.streams == 0  # no stream learnt from a bad signature
    assert ver.verify(good).kind == "ok"
    assert ver.counters["bad_signature"] == 2 and ver.counters["ok"] == 1


def test_the_same_frame_twice_is_a_replay_and_an_older_timestamp_too():
    signer = Signer(KEY, 0, clock())
    first, second = signer.sign(sat_frame(i=1)), signer.sign(sat_frame(i=2))
    ver = verifier()
    assert ver.verify(second).kind == "ok"
    assert ver.verify(second).kind == "replay"  # equal timestamp: strictly increasing rule
    assert ver.verify(first).kind == "replay"  # older, correctly signed
    assert ver.counters["replay"] == 2


def test_streams_are_per_link_sysid_compid():
    """The same timestamp on another link ID, sysid or compid is another stream, not a replay."""
    ts_clock = clock()
    frames = [
        Signer(KEY, link, ts_clock).sign(sat_frame(v2(sysid, compid)))
        for link, sysid, compid in [(0, 255, 190), (1, 255, 190), (0, 254, 190), (0, 255, 191)]
    ]
    ver = verifier()
    assert [ver.verify(f).kind for f in frames] == ["ok"] * 4
    assert ver.streams == 4


def test_new_stream_more_than_60_s_behind_is_too_old():
    ver = verifier(now=T0 + NEW_STREAM_LIMIT)
    exactly_60_s = Signer(KEY, 0, clock(T0)).sign(sat_frame())
    assert ver.verify(exactly_60_s).kind == "ok"  # "not more than 6 million behind"
    ver = verifier(now=T0 + NEW_STREAM_LIMIT + 1)
    verdict = ver.verify(Signer(KEY, 0, clock(T0)).sign(sat_frame()))
    assert verdict.kind == "too_old" and not verdict.accepted
    assert ver.streams == 0


def test_current_timestamp_follows_the_highest_accepted():
    """Spec: a correctly signed timestamp above ours becomes ours, so a second stream far
    behind the first is too old even when the local clock is behind too."""
    ver = verifier(now=0)
    ahead = Signer(KEY, 0, clock(T0)).sign(sat_frame())
    behind = Signer(KEY, 1, clock(T0 - NEW_STREAM_LIMIT - 1)).sign(sat_frame())
    assert ver.verify(ahead).kind == "ok"
    assert ver.current_timestamp == T0
    assert ver.verify(behind).kind == "too_old"


def test_forged_huge_timestamp_does_not_block_the_genuine_stream():
    """Hash before update: pymavlink stores the stream timestamp before it checks the hash."""
    signer = Signer(KEY, 0, clock())
    first = signer.sign(sat_frame(i=1))
    forged = with_timestamp(signer.sign(sat_frame(i=2)), signing.TIMESTAMP_MAX)  # old signature
    genuine = signer.sign(sat_frame(i=3))
    ver = verifier()
    assert ver.verify(first).kind == "ok"
    assert ver.verify(forged).kind == "bad_signature"
    assert ver.stream_timestamp(0, 255, 190) == T0
    assert ver.verify(genuine).kind == "ok"
    assert ver.current_timestamp == T0 + 2

    # The same sequence into pymavlink: the forged frame pushes the stream forward, and the
    # genuine frame is refused. If this starts failing, pymavlink fixed its ordering.
    rx = pymavlink_receiver()
    kinds = [m.get_type() for f in (first, forged, genuine) for m in rx.parse_buffer(f)]
    assert kinds == ["SET_ATTITUDE_TARGET", "BAD_DATA", "BAD_DATA"]


def test_unsigned_command_is_refused_and_unsigned_radio_status_accepted():
    ver = verifier()
    sat_v2, sat_v1 = sat_frame(), sat_frame(mavlink1.MAVLink(None, 255, 190))
    assert sat_v1[0] == 0xFE
    for frame in (sat_v2, sat_v1):
        verdict = ver.verify(frame)
        assert verdict.kind == "unsigned" and not verdict.accepted and verdict.msgid == 82
    rs_v1 = bytes(
        mavlink1.MAVLink(None, 51, 68)
        .radio_status_encode(200, 190, 80, 10, 5, 3, 1)
        .pack(mavlink1.MAVLink(None, 51, 68))
    )
    for frame in (radio_status_frame(), rs_v1):
        verdict = ver.verify(frame)
        assert verdict.kind == "unsigned_allowed" and verdict.accepted and verdict.msgid == 109
    assert ver.counters["unsigned"] == 2 and ver.counters["unsigned_allowed"] == 2
    strict = verifier(accept_unsigned=frozenset())
    assert strict.verify(radio_status_frame()).kind == "unsigned"


def test_badly_signed_radio_status_is_accepted_as_unsigned():
    """As pymavlink, the C library and ArduPilot: the accept-unsigned list covers bad
    signatures too (stripping the signature would make the frame unsigned anyway)."""
    bad = Signer(OTHER_KEY, 0, clock()).sign(radio_status_frame())
    verdict = verifier().verify(bad)
    assert verdict.kind == "unsigned_allowed"


def test_malformed_frames_are_counted_not_raised():
    good = Signer(KEY, 0, clock()).sign(sat_frame())
    ver = verifier()
    for frame in (
        b"",
        b"\xfd",
        good[:-1],
        good + b"\x00",
        b"\x00" * 20,
        bytes([0xFD, good[1], 0x02]) + good[3:],
    ):  # unknown incompat flag
        assert ver.verify(frame).kind == "malformed"
    assert ver.counters["malformed"] == 6


# -- bounded memory ---------------------------------------------------------------------------------
def test_stream_table_is_an_lru_with_evictions_counted():
    ver = verifier(max_streams=4)
    ts_clock = clock()
    firsts = {s: Signer(KEY, 0, ts_clock).sign(sat_frame(v2(s, 1))) for s in range(1, 6)}
    for s in (1, 2, 3, 4):
        assert ver.verify(firsts[s]).kind == "ok"
    ts_clock.t += 1
    assert ver.verify(Signer(KEY, 0, ts_clock).sign(sat_frame(v2(1, 1)))).kind == "ok"  # 1 used again
    assert ver.verify(firsts[5]).kind == "ok"  # evicts 2, the least recently used
    assert ver.streams == 4 and ver.counters["evicted_streams"] == 1
    assert ver.stream_timestamp(0, 2, 1) is None and ver.stream_timestamp(0, 1, 1) == T0 + 1
    # An evicted stream is new again: its last frame passes the 60 s rule once more.
    assert ver.verify(firsts[2]).kind == "ok"
    assert ver.verify(firsts[1]).kind == "replay"  # 1 was kept


def test_invented_sysids_do_not_grow_the_table():
    ver = verifier()
    attacker = Signer(OTHER_KEY, 0, clock())
    for s in range(1, 1001):
        ver.verify(attacker.sign(sat_frame(v2(s % 256, s // 256))))
    assert ver.streams == 0 and ver.counters["bad_signature"] == 1000
    insider = Signer(KEY, 0, clock())
    for s in range(1000):
        ver.verify(insider.sign(sat_frame(v2(s % 256, s // 256))))
    assert ver.streams == signing.MAX_STREAMS
    assert ver.counters["evicted_streams"] == 1000 - signing.MAX_STREAMS


# -- property: one flipped bit anywhere -------------------------------------------------------------
def _signed_sample(sysid: int, link_id: int, thrust: float, ts: int) -> bytes:
    mav = v2(sysid, 1)
    frame = mav.set_attitude_target_encode(1, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, thrust).pack(mav)
    return Signer(KEY, link_id, clock(ts)).sign(frame)


@settings(max_examples=300, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    sysid=st.integers(1, 250),
    link_id=st.integers(0, 255),
    thrust=st.floats(0.0, 1.0, allow_nan=False),
    ts=st.integers(T0 - 10**6, T0),
    where=st.floats(0.0, 1.0, exclude_max=True),
    bit=st.integers(0, 7),
)
def test_any_single_bit_flip_is_rejected(sysid, link_id, thrust, ts, where, bit):
    signed = _signed_sample(sysid, link_id, thrust, ts)
    flipped = bytearray(signed)
    flipped[int(where * len(signed))] ^= 1 << bit
    ver = verifier()
    assert not ver.verify(bytes(flipped)).accepted
    assert ver.verify(signed).kind == "ok"  # and the rejected frame left no trace


def test_every_single_bit_flip_of_one_frame_is_rejected():
    signed = _signed_sample(7, 5, 0.5, T0)
    kinds = {}
    for bit in range(len(signed) * 8):
        flipped = bytearray(signed)
        flipped[bit // 8] ^= 1 << (bit % 8)
        kind = verifier().verify(bytes(flipped)).kind
        kinds[kind] = kinds.get(kind, 0) + 1
    # magic, length and flag bits make it no frame; every other bit breaks the signature
    assert set(kinds) == {"malformed", "bad_signature"}
    assert kinds["malformed"] == 3 * 8


# -- key files --------------------------------------------------------------------------------------
def test_key_file_round_trip_with_mode_600(tmp_path):
    path = tmp_path / "fleet.key"
    write_key_file(path, KEY)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert path.read_text() == KEY.hex() + "\n"
    assert load_key_file(path) == KEY
    with pytest.raises(SigningKeyError, match="already exists"):
        write_key_file(path, OTHER_KEY)


def test_key_file_surrounding_whitespace_and_upper_case_hex_are_fine(tmp_path):
    path = tmp_path / "k"
    path.write_text("  \n" + KEY.hex().upper() + "  \r\n")
    path.chmod(0o400)
    assert load_key_file(path) == KEY


@pytest.mark.parametrize("mode", [0o640, 0o644, 0o604, 0o620, 0o602])
def test_key_file_open_to_group_or_others_is_refused(tmp_path, mode):
    path = tmp_path / "k"
    path.write_text(KEY.hex())
    path.chmod(mode)
    with pytest.raises(SigningKeyError) as err:
        load_key_file(path)
    assert str(path) in str(err.value) and f"{mode:#o}" in str(err.value)
    assert KEY.hex() not in str(err.value)


@pytest.mark.parametrize(
    "text, problem",
    [
        ("abc", "holds 3 characters"),
        (KEY.hex()[:-1] + "g", "not all hex"),
        (KEY.hex() + "00", "holds 66 characters"),
        (KEY.hex()[:32] + "\n" + KEY.hex()[32:], "more than one line"),
        ("", "holds 0 characters"),
    ],
)
def test_key_file_that_is_not_64_hex_characters_is_refused(tmp_path, text, problem):
    path = tmp_path / "k"
    path.write_text(text)
    path.chmod(0o600)
    with pytest.raises(SigningKeyError, match=problem) as err:
        load_key_file(path)
    assert str(path) in str(err.value)
    if len(text) > 8:
        assert text.strip()[:16] not in str(err.value)  # the content is never echoed


def test_missing_and_unreadable_key_files_are_refused(tmp_path):
    with pytest.raises(SigningKeyError, match="does not exist"):
        load_key_file(tmp_path / "nope")
    with pytest.raises(SigningKeyError, match="not a regular file"):
        load_key_file(tmp_path)
    path = tmp_path / "k"
    path.write_text(KEY.hex())
    path.chmod(0o000)
    if os.geteuid() == 0:
        pytest.skip("root reads any file")
    with pytest.raises(SigningKeyError, match="cannot be read"):
        load_key_file(path)


def test_signing_key_error_is_a_value_error_and_keys_are_not_in_repr():
    assert issubclass(SigningKeyError, ValueError)
    assert KEY.hex() not in repr(Signer(KEY, 0, clock())) + repr(verifier())
    assert str(list(KEY)) not in repr(Signer(KEY, 0, clock()))
    with pytest.raises(ValueError, match="32 bytes"):
        Signer(KEY[:31], 0, clock())
    with pytest.raises(ValueError, match="link_id"):
        Signer(KEY, 256, clock())


def test_passphrase_key_is_mavproxys():
    import hashlib

    assert signing.key_from_passphrase("secret") == hashlib.sha256(b"secret").digest()


# -- timestamps across restarts ---------------------------------------------------------------------
def test_timestamp_from_unix_uses_the_2015_epoch():
    assert signing.timestamp_from_unix(1420070400.0) == 0
    assert signing.timestamp_from_unix(1420070401.5) == 150_000
    assert signing.timestamp_from_unix(0.0) == 0  # a clock before 2015
    src = signing.unix_timestamp_source(lambda: 1420070400.00001)
    assert src() == 1


def test_timestamps_follow_the_clock_and_never_repeat():
    c = clock()
    signer = Signer(KEY, 0, c)
    got = [int.from_bytes(signer.sign(sat_frame())[-12:-6], "little") for _ in range(3)]
    c.t = T0 + 500  # the clock moves on
    got.append(int.from_bytes(signer.sign(sat_frame())[-12:-6], "little"))
    c.t = T0 - 10_000  # and jumps back
    got.append(int.from_bytes(signer.sign(sat_frame())[-12:-6], "little"))
    assert got == [T0, T0 + 1, T0 + 2, T0 + 500, T0 + 501]


def test_observe_raises_the_signers_timestamp():
    signer = Signer(KEY, 0, clock())
    signer.observe(T0 + 1000)
    signer.observe(5)  # lower: ignored
    assert int.from_bytes(signer.sign(sat_frame())[-12:-6], "little") == T0 + 1001


def _sent_ts(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


def test_store_keeps_timestamps_monotonic_across_crashes(tmp_path):
    """Two restarts without a clean shutdown, with the clock going *back* each time."""
    path = tmp_path / "gcs.ts"
    ver = verifier()
    c = clock()
    first = Signer(KEY, 0, c, store=TimestampStore(path, save_every=100, margin=100))
    sent = [first.sign(sat_frame()) for _ in range(250)]  # saved at T0, T0+100, T0+200
    c.t = T0 - 1_000_000
    second = Signer(KEY, 0, c, store=TimestampStore(path, save_every=100, margin=100))
    sent += [second.sign(sat_frame()) for _ in range(3)]  # crash right after the restart
    third = Signer(KEY, 0, c, store=TimestampStore(path, save_every=100, margin=100))
    sent.append(third.sign(sat_frame()))
    stamps = [_sent_ts(f) for f in sent]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert [ver.verify(f).kind for f in sent] == ["ok"] * len(sent)  # no replay at any restart


def test_store_with_default_margin_starts_60_s_after_the_last_saved(tmp_path):
    path = tmp_path / "gcs.ts"
    c = clock()
    s1 = Signer(KEY, 0, c, store=TimestampStore(path))
    for _ in range(5):
        s1.sign(sat_frame())
    s1.close()
    assert int(path.read_text()) == T0 + 4
    s2 = Signer(KEY, 0, clock(T0 - 10), store=TimestampStore(path))
    assert _sent_ts(s2.sign(sat_frame())) == T0 + 4 + signing.RESTART_MARGIN
    # ... unless the clock is further ahead.
    s3 = Signer(KEY, 0, clock(T0 + 10**9), store=TimestampStore(path))
    assert _sent_ts(s3.sign(sat_frame())) == T0 + 10**9


def test_store_writes_at_most_once_per_save_interval(tmp_path):
    store = TimestampStore(tmp_path / "ts", save_every=1000, margin=1000)
    c = clock()
    signer = Signer(KEY, 0, c, store=store)
    for i in range(5000):
        c.t = T0 + i // 2  # timestamps run ahead of a slow clock: +1 per frame
        signer.sign(sat_frame())
    assert store.writes == 5  # T0, +1000, ..., +4000
    assert int((tmp_path / "ts").read_text()) == T0 + 4000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ts"]  # no temporary file left


def test_corrupt_or_bad_store_is_an_error_naming_the_file(tmp_path):
    path = tmp_path / "ts"
    path.write_text("twelve\n")
    with pytest.raises(TimestampStoreError, match=str(path)):
        Signer(KEY, 0, clock(), store=TimestampStore(path))
    path.write_text(str(1 << 48))
    with pytest.raises(TimestampStoreError, match="outside"):
        TimestampStore(path).resume_timestamp()
    with pytest.raises(ValueError, match="margin"):
        TimestampStore(path, save_every=100, margin=99)


def test_sign_refuses_frames_it_cannot_sign():
    signer = Signer(KEY, 0, clock())
    with pytest.raises(ValueError, match="MAVLink 2"):
        signer.sign(sat_frame(mavlink1.MAVLink(None, 255, 190)))
    with pytest.raises(ValueError, match="already signed"):
        signer.sign(signer.sign(sat_frame()))
    with pytest.raises(ValueError, match="does not match"):
        signer.sign(sat_frame()[:-1])
    assert signer.frames_signed == 1


# -- the current FrameParser and signed frames ------------------------------------------------------
def test_current_frame_parser_parses_signed_frames_whole():
    """link/wire/ as it stands: a signed frame (13 bytes longer) is one frame, and a garbage
    signature passes too -- the parser never checks signatures
    (verifying is the endpoints' job, with ``link.signing.Verifier``)."""
    codec = wire.WireCodec(1, 1)
    unsigned = sat_frame()
    signed = Signer(KEY, 0, clock()).sign(unsigned)
    forged = signed[:-6] + b"\x00" * 6
    assert len(signed) == len(unsigned) + 13
    msgs = codec.parse(signed + forged + unsigned)
    assert [m.get_type() for m in msgs] == ["SET_ATTITUDE_TARGET"] * 3
    assert codec.parser.counters["frames_ok"] == 3 and codec.parser.pending_bytes == 0
    assert bytes(msgs[0].get_msgbuf()) == signed  # the raw frame a verifier would be given
    assert sum(v for k, v in codec.parser.counters.items() if k != "frames_ok") == 0


def test_a_restarted_receiver_accepts_a_signer_that_has_run_for_an_hour():
    """The Signer never lags the clock, so the new-stream rule of a receiver restarted an hour
    later passes; pymavlink's +1-per-frame timestamp (1 frame/s here) would be too old."""
    c = clock()
    ours = Signer(KEY, 0, c)
    ref = pymavlink_signer(link_id=1, timestamp=T0)  # its own stream
    for _ in range(3600):  # one hour at 1 frame/s
        c.t += signing.TICKS_PER_S
        ours.sign(sat_frame())
        ref.signing.timestamp += 1  # what pymavlink's sign_packet does per frame
    restarted = verifier(now=c.t)
    assert restarted.verify(ours.sign(sat_frame())).kind == "ok"
    late = ref.set_attitude_target_encode(1, 1, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(ref)
    assert restarted.verify(late).kind == "too_old"


# -- one endpoint's signing: LinkSigning in the WireCodec -------------------------------------------
def link_signing(key: bytes = KEY, c=None, **kw) -> signing.LinkSigning:
    return signing.LinkSigning(key, c or clock(), **kw)


def test_codec_signs_every_frame_and_pymavlink_verifies_them():
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, signing=link_signing())
    mav = codec.mav
    frames = [
        codec.pack(mav.heartbeat_encode(6, 8, 0, 0, 4)),
        codec.pack(mav.set_attitude_target_encode(1, 2, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5)),
        codec.pack(mav.command_long_encode(3, 1, 176, 0, 1, 15, 0, 0, 0, 0, 0)),
    ]
    rx = pymavlink_receiver()
    rx.signing.allow_unsigned_callback = lambda mav, msgid: False
    got = [m for f in frames for m in rx.parse_buffer(f)]
    assert [m.get_type() for m in got] == ["HEARTBEAT", "SET_ATTITUDE_TARGET", "COMMAND_LONG"]
    assert rx.signing.goodsig_count == 3 and rx.signing.badsig_count == 0
    # link ID = the target system: one stream per destination (module docstring, "Link IDs")
    assert [f[-13] for f in frames] == [0, 2, 3]
    stamps = [_sent_ts(f) for f in frames]
    assert stamps == [T0, T0 + 1, T0 + 2]


def test_codec_accepts_pymavlink_signed_frames_and_tags_them():
    ref = pymavlink_signer(sysid=1, compid=1, link_id=7)
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, signing=link_signing())
    hb = bytes(ref.heartbeat_encode(1, 3, 0, 15, 4).pack(ref))
    msgs = codec.parse(hb)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    verdict = wire.signing_verdict(msgs[0])
    assert verdict.kind == "ok" and verdict.link_id == 7 and verdict.sysid == 1
    assert codec.parse(hb) == []  # the same frame again: a replay, dropped
    assert codec.parser.counters["signing_ok"] == 1 and codec.parser.counters["signing_replay"] == 1
    # a correctly signed incoming timestamp ahead of ours becomes ours (spec), +1
    out = codec.pack(codec.mav.heartbeat_encode(6, 8, 0, 0, 4))
    assert _sent_ts(out) == ref.signing.timestamp


def test_codec_drops_unsigned_and_badly_signed_frames_counted_by_kind():
    codec = wire.WireCodec(1, 1, signing=link_signing())
    forged = Signer(OTHER_KEY, 0, clock()).sign(sat_frame())
    got = codec.parse(sat_frame() + forged + radio_status_frame())
    assert [m.get_type() for m in got] == ["RADIO_STATUS"]  # accepted unsigned (spec)
    assert wire.signing_verdict(got[0]).kind == "unsigned_allowed"
    c = codec.parser.counters
    assert (c["signing_unsigned"], c["signing_bad_signature"], c["signing_unsigned_allowed"]) == (1, 1, 1)
    assert c["frames_ok"] == 3  # the parser saw three valid frames; the verifier kept one


def test_codec_without_signing_tags_nothing_and_refuses_signing_with_mavlink1():
    codec = wire.WireCodec(1, 1)
    msgs = codec.parse(Signer(OTHER_KEY, 0, clock()).sign(sat_frame()))
    assert len(msgs) == 1 and wire.signing_verdict(msgs[0]) is None
    assert not any(k.startswith("signing_") for k in codec.parser.counters)
    with pytest.raises(ValueError, match="MAVLink 2"):
        wire.WireCodec(1, 1, 1, signing=link_signing())


def test_codec_fixed_link_id_and_verifier_prefix():
    codec = wire.WireCodec(1, 1, signing=link_signing(link_id=9))
    frame = codec.pack(codec.mav.command_ack_encode(176, 0, 0, 0, 255, 190))
    assert frame[-13] == 9
    counters: dict = {}
    ver = link_signing().verifier(counters, counter_prefix="sig.")
    ver.verify(sat_frame())
    assert counters["sig.unsigned"] == 1 and "unsigned" not in counters
    with pytest.raises(ValueError, match="link_id"):
        link_signing(link_id=256)
    assert KEY.hex() not in repr(link_signing())


def test_codec_timestamp_store_resumes_above_a_crashed_run(tmp_path):
    path = signing.timestamp_file_for(tmp_path / "fleet.key")
    assert path.name == "fleet.key.gcs-timestamp"
    c = clock()
    first = wire.WireCodec(255, 190, signing=link_signing(c=c, store_path=path))
    sent = [first.pack(first.mav.heartbeat_encode(6, 8, 0, 0, 4)) for _ in range(5)]
    # no close(): a crash; the restart's clock is 10 s behind
    c.t = T0 - 10 * signing.TICKS_PER_S
    second = wire.WireCodec(255, 190, signing=link_signing(c=c, store_path=path))
    sent.append(second.pack(second.mav.heartbeat_encode(6, 8, 0, 0, 4)))
    rx = wire.WireCodec(1, 1, signing=link_signing(c=clock()))
    assert len(rx.parse(b"".join(sent))) == 6 and rx.parser.counters["signing_replay"] == 0
    assert _sent_ts(sent[-1]) == T0 + signing.RESTART_MARGIN
    second.close()
    assert int(path.read_text()) == T0 + signing.RESTART_MARGIN
