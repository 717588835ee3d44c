"""MAVLink 2 frame signing: the signer, the verifier and its verdicts (sans-IO cores).

The signing rules of the MAVLink specification (mavlink-devguide ``en/guide/message_signing.md``,
the text of mavlink.io's "Message Signing" page): :class:`Signer` turns an unsigned MAVLink 2
frame into a signed one, :class:`Verifier` gives one :class:`Verdict` per received frame.
Neither reads a clock, a file or a socket; the clock is injected (``timestamp_source`` /
``now_timestamp``). pymavlink's signing (``dialects/v20/common.py``: ``sign_packet``,
``check_signature``) is the reference implementation; the tests check byte-for-byte interop.

The frame (spec)
----------------
"For a signed packet the 0x01 bit of the incompatibility flag field is set true and an
additional 13 bytes of "signature" data appended to the packet": link ID (uint8), timestamp
(uint48, little-endian), signature (6 bytes). **Overhead: 13 bytes per frame**, so a
51-byte SET_ATTITUDE_TARGET becomes 64 bytes and a 40-byte GLOBAL_POSITION_INT 53 bytes.

- signature = first 48 bits of SHA-256(secret_key(32) + header + payload + CRC + link ID +
  timestamp), the header starting at the 0xFD magic (pymavlink and the C library hash from
  ``&msg->magic``).
- The incompatibility flags are header byte 2, which the X.25 CRC covers (bytes 1..9 plus
  payload plus CRC_EXTRA). Setting the signed flag therefore changes the CRC: :meth:`Signer.sign`
  recomputes it with the message's CRC_EXTRA (from pymavlink's v20 ``common`` dialect). The
  CRC does not cover the 13 signature bytes.
- Timestamp: "units of 10 microseconds since 1st January 2015 GMT", i.e. Unix seconds minus
  1420070400, times 100 000 (:func:`timestamp_from_unix`).

Sending (spec "timestamp" rules; ArduPilot ``GCS_Signing.cpp`` @62f4e2174687)
-------------------------------------------------------------------------
- "All timestamps generated must be at least 1 more than the previous timestamp sent". The
  :class:`Signer` sends ``max(previous + 1, now)``: +1 per frame, but never behind the clock.
  (pymavlink only adds 1 per frame after setup, so at a few frames per second its timestamp
  falls behind real time, and after a receiver restart its stream would be "too old";
  MAVProxy re-syncs to the clock every 10 s for that reason.)
- "The timestamp used on startup should be the maximum of the timestamp implied by the system
  clock and the stored timestamp". The stored timestamp comes from :class:`TimestampStore`,
  which adds ArduPilot's margin on load: ``load_signing_key()`` "use[s] a timestamp 1 minute past
  the last recorded timestamp. Combined with saving the key once every 30s this prevents a window
  for replay attacks" (``signing.timestamp = key.timestamp + 60UL * 100UL * 1000UL``).
- "When a correctly signed message is decoded the timestamp should be replaced by the timestamp
  of the incoming message if that timestamp is greater": :meth:`Signer.observe`.
- Why a stored timestamp is safe after a crash (the persistence bound):
  ``link/signing/timestamps.py``.

Receiving (spec "Accepting signed packets"; order as the C library ``mavlink_helpers.h``)
--------------------------------------------------------------------------------------
A stream is the tuple (link ID, sysid, compid) (pymavlink keys ``stream_timestamps`` the same
way). A signed frame is accepted when, in this order:

1. the signature matches (compared in constant time) -- else ``bad_signature``;
2. the stream is known and the timestamp is strictly greater than its last one -- else
   ``replay``; or the stream is new and its timestamp is "not more than 6 million (one minute)
   behind the current timestamp" -- else ``too_old``. The current timestamp is
   ``max(now_timestamp(), highest timestamp accepted so far)``.

Only then are the stream's timestamp and the current timestamp raised. pymavlink stores the
stream timestamp *before* checking the hash, so one forged frame with a huge timestamp makes
every genuine frame of that stream a "replay"; this module does not copy that (tested).
The stream table is an LRU of at most ``max_streams`` (256) entries; evictions are counted.
Only correctly signed frames create entries, so without the key it cannot grow at all; an
evicted stream is treated as new again (the 60 s rule still bounds a replay of it). The C
library instead refuses a 17th stream (``MAVLINK_MAX_SIGNING_STREAMS 16``).

Accepted unsigned: RADIO_STATUS (109) by default, as ``unsigned_allowed``. The spec advises
"RADIO_STATUS packets are always accepted without signing (to make life easier for telemetry
radios)": the status is injected by the local radio modem, which has no key and cannot sign.
ArduPilot's ``accept_list`` and MAVProxy also accept RADIO (166, ardupilotmega dialect, not in
``common``); pass ``accept_unsigned`` to change the set. As in pymavlink, the C library and
ArduPilot, a badly signed or replayed frame of an accepted-unsigned message is accepted too
(stripping the signature would make it unsigned anyway). "All other packets will be rejected if
not signed!": MAVLink 1 frames, which cannot carry a signature, are ``unsigned``.

Bad input on the wire is never raised: a frame whose length does not match its header, or
with unknown incompatibility flags, is a ``malformed`` verdict. Keys are never logged,
formatted into messages or shown in ``repr``.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as _dialect

from link.signing.keys import check_key
from link.signing.timestamps import TICKS_PER_S, TIMESTAMP_MAX, TimestampStore

SIGNATURE_BLOCK_LEN = 13  # link ID 1 + timestamp 6 + signature 6 (pymavlink MAVLINK_SIGNATURE_BLOCK_LEN)
IFLAG_SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED
NEW_STREAM_LIMIT = 60 * TICKS_PER_S  # spec: "6 million (one minute)"; C MAVLINK_SIGNING_TIMESTAMP_LIMIT 60
MAX_STREAMS = 256
RADIO_STATUS_MSGID = _dialect.MAVLINK_MSG_ID_RADIO_STATUS  # 109
DEFAULT_ACCEPT_UNSIGNED = frozenset({RADIO_STATUS_MSGID})

VERDICTS = (
    "ok",  # correctly signed, timestamp acceptable
    "unsigned",  # no signature (MAVLink 2 without the flag, or MAVLink 1) and not accept-listed
    "bad_signature",  # signature does not match the key
    "replay",  # known stream, timestamp not newer than its last one
    "too_old",  # new stream more than 60 s behind the current timestamp
    "unsigned_allowed",  # not correctly signed, but its message id is accepted unsigned
    "malformed",  # not one complete MAVLink frame (length/header inconsistent, unknown flags)
    "other_link",  # signed for another link ID (per-vehicle keys: another vehicle's stream)
)

_MAGIC_V1 = 0xFE
_MAGIC_V2 = 0xFD
_HEADER_V1 = 6
_HEADER_V2 = 10
_CRC_LEN = 2


def _crc_extra(msgid: int) -> int:
    try:
        return _dialect.mavlink_map[msgid].crc_extra
    except KeyError:
        raise ValueError(
            f"cannot sign message id {msgid}: not in the v20 common dialect (CRC_EXTRA unknown)"
        ) from None


def _stamp_block(key: bytes, signed_part: bytes) -> bytes:
    return hashlib.sha256(key + signed_part).digest()[:6]


class Signer:
    """Signs the outgoing MAVLink 2 frames of one link (sans-IO).

    Parameters
    ----------
    key
        The 32-byte secret key.
    link_id
        0..255, this link's ID in every signature block.
    timestamp_source
        Callable returning the clock's current signing timestamp (10 us units since 2015,
        e.g. ``unix_timestamp_source(time.time)``); never read anywhere else.
    store
        Optional :class:`TimestampStore`: the start is at least its resume timestamp, and it
        is given every timestamp before the frame carrying it is returned.
    """

    def __init__(
        self,
        key: bytes | None,
        link_id: int,
        timestamp_source: Callable[[], int],
        *,
        store: TimestampStore | None = None,
        link_keys=None,
    ) -> None:
        self._key = None if key is None else check_key(key)
        # per-vehicle keys: the key of each link ID (one timestamp sequence for all of them)
        self._link_keys = {int(k): check_key(v) for k, v in (link_keys or {}).items()}
        if self._key is None and not self._link_keys:
            raise ValueError("a Signer needs a key, or a key per link ID")
        if not isinstance(link_id, int) or not 0 <= link_id <= 255:
            raise ValueError(f"link_id must be an integer within 0..255; got {link_id!r}")
        if not callable(timestamp_source):
            raise ValueError("timestamp_source must be a callable returning a signing timestamp")
        self.link_id = link_id
        self._source = timestamp_source
        self._store = store
        resume = store.resume_timestamp() if store is not None else None
        self._last = -1 if resume is None else resume - 1  # next >= resume
        self.frames_signed = 0

    def __repr__(self) -> str:  # never the key
        return f"Signer(link_id={self.link_id}, last_timestamp={self.last_timestamp})"

    @property
    def last_timestamp(self) -> int | None:
        """The timestamp of the last frame signed (or the floor set by the store / observe)."""
        return None if self._last < 0 else self._last

    def observe(self, timestamp: int) -> None:
        """Spec: a correctly signed incoming timestamp higher than ours replaces ours."""
        self._last = max(self._last, int(timestamp))

    def _next_timestamp(self) -> int:
        now = int(self._source())
        ts = max(self._last + 1, now)
        if ts > TIMESTAMP_MAX:
            raise ValueError(
                f"signing timestamp {ts} overflows 48 bits (timestamp_source or "
                "an observed timestamp is beyond 2104)"
            )
        return ts

    def sign(self, frame: bytes, link_id: int | None = None) -> bytes:
        """The signed version of one complete, unsigned MAVLink 2 ``frame``.

        Sets incompat flag 0x01, recomputes the CRC (which covers the flags) and appends link
        ID (``link_id``, default this signer's), timestamp and signature. Raises ValueError
        for anything else (a MAVLink 1 frame, an already signed frame, a length that does not
        match the header): outgoing frames come from our own codec, so that is a programming
        error, not wire input.
        """
        frame = bytes(frame)
        if len(frame) < _HEADER_V2 + _CRC_LEN or frame[0] != _MAGIC_V2:
            raise ValueError("only MAVLink 2 frames can be signed")
        if frame[2] & IFLAG_SIGNED:
            raise ValueError("frame is already signed")
        if len(frame) != _HEADER_V2 + frame[1] + _CRC_LEN:
            raise ValueError(f"frame length {len(frame)} does not match its header (payload {frame[1]})")
        link = self.link_id if link_id is None else link_id
        if not isinstance(link, int) or not 0 <= link <= 255:
            raise ValueError(f"link_id must be an integer within 0..255; got {link!r}")
        key = self._link_keys.get(link, self._key)
        if key is None:
            raise ValueError(f"no signing key for link ID {link} (per-vehicle keys: no key is common)")
        msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        body = bytearray(frame[:-_CRC_LEN])
        body[2] |= IFLAG_SIGNED
        crc = _dialect.x25crc(body[1:])
        crc.accumulate(struct.pack("B", _crc_extra(msgid)))
        ts = self._next_timestamp()
        if self._store is not None:
            self._store.record(ts)  # before the frame leaves: the persistence bound relies on it
        self._last = ts
        signed = bytes(body) + struct.pack("<H", crc.crc) + struct.pack("<BQ", link, ts)[:7]
        self.frames_signed += 1
        return signed + _stamp_block(key, signed)

    def close(self) -> None:
        """Persist the last timestamp (a clean shutdown); the store's bound covers a crash."""
        if self._store is not None and self._last >= 0:
            self._store.save(self._last)


@dataclass(frozen=True, slots=True)
class Verdict:
    """What :meth:`Verifier.verify` decided about one frame. ``kind`` is one of
    :data:`VERDICTS`; ``link_id``/``timestamp`` are None for unsigned or malformed frames."""

    kind: str
    msgid: int | None = None
    sysid: int | None = None
    compid: int | None = None
    link_id: int | None = None
    timestamp: int | None = None

    @property
    def accepted(self) -> bool:
        return self.kind in ("ok", "unsigned_allowed")


class Verifier:
    """Checks received frames against the spec's acceptance rules (sans-IO).

    Parameters
    ----------
    key
        The 32-byte secret key.
    accept_unsigned
        Message ids accepted without a (valid) signature; default RADIO_STATUS (109).
    now_timestamp
        Callable returning the local clock's signing timestamp (the "current timestamp" the
        new-stream rule compares with, together with the highest timestamp accepted). A runner
        that also signs can pass its clock source here and feed ``ok`` verdicts to
        :meth:`Signer.observe`.
    max_streams
        Size of the (link ID, sysid, compid) -> last timestamp table; least recently used
        streams are evicted beyond it (counted in ``counters["evicted_streams"]``).
    counters
        Optional dict to count in (one key per verdict kind, plus ``evicted_streams``).
    counter_prefix
        Prepended to those keys (an endpoint counts ``signing_replay`` etc. among its own).
    """

    def __init__(
        self,
        key: bytes | None,
        *,
        accept_unsigned=DEFAULT_ACCEPT_UNSIGNED,
        now_timestamp: Callable[[], int],
        max_streams: int = MAX_STREAMS,
        counters: dict[str, int] | None = None,
        counter_prefix: str = "",
        sender_keys=None,
        link_filter: int | None = None,
    ) -> None:
        self._key = None if key is None else check_key(key)
        # per-vehicle keys: each sender's key by its sysid (a sender without one: ``key``)
        self._sender_keys = {int(k): check_key(v) for k, v in (sender_keys or {}).items()}
        if self._key is None and not self._sender_keys:
            raise ValueError("a Verifier needs a key, or a key per sender")
        # per-vehicle keys, a vehicle: only link 0 and this link ID are its streams
        self.link_filter = link_filter
        try:
            self.accept_unsigned = frozenset(int(m) for m in accept_unsigned)
        except (TypeError, ValueError):
            raise ValueError(
                f"accept_unsigned must be a set of message ids; got {accept_unsigned!r}"
            ) from None
        if not callable(now_timestamp):
            raise ValueError("now_timestamp must be a callable returning a signing timestamp")
        if not isinstance(max_streams, int) or max_streams < 1:
            raise ValueError(f"max_streams must be an integer >= 1; got {max_streams!r}")
        self._now = now_timestamp
        self.max_streams = max_streams
        self._streams: OrderedDict[tuple[int, int, int], int] = OrderedDict()
        self._highest = 0
        self.counters = counters if counters is not None else {}
        self._names = {kind: f"{counter_prefix}{kind}" for kind in VERDICTS + ("evicted_streams",)}
        for name in self._names.values():
            self.counters.setdefault(name, 0)

    def __repr__(self) -> str:  # never the key
        return f"Verifier(streams={len(self._streams)}, counters={self.counters})"

    @property
    def streams(self) -> int:
        """Number of streams in the table (at most ``max_streams``)."""
        return len(self._streams)

    def stream_timestamp(self, link_id: int, sysid: int, compid: int) -> int | None:
        """Last accepted timestamp of a stream, or None (unknown or evicted)."""
        return self._streams.get((link_id, sysid, compid))

    @property
    def current_timestamp(self) -> int:
        """max(local clock, highest timestamp accepted): the reference for new streams."""
        return max(int(self._now()), self._highest)

    def _count(self, verdict: Verdict) -> Verdict:
        self.counters[self._names[verdict.kind]] += 1
        return verdict

    def verify(self, frame: bytes) -> Verdict:
        """The verdict on one complete raw MAVLink frame (v1 or v2); never raises for bad
        bytes. Only an ``ok`` verdict changes the stream table."""
        frame = bytes(frame)
        n = len(frame)
        if n >= _HEADER_V1 + _CRC_LEN and frame[0] == _MAGIC_V1:
            if n != _HEADER_V1 + frame[1] + _CRC_LEN:
                return self._count(Verdict("malformed"))
            msgid, sysid, compid = frame[5], frame[3], frame[4]
            kind = "unsigned_allowed" if msgid in self.accept_unsigned else "unsigned"
            return self._count(Verdict(kind, msgid, sysid, compid))
        if n < _HEADER_V2 + _CRC_LEN or frame[0] != _MAGIC_V2 or frame[2] & ~IFLAG_SIGNED:
            return self._count(Verdict("malformed"))
        signed = bool(frame[2] & IFLAG_SIGNED)
        if n != _HEADER_V2 + frame[1] + _CRC_LEN + (SIGNATURE_BLOCK_LEN if signed else 0):
            return self._count(Verdict("malformed"))
        sysid, compid = frame[5], frame[6]
        msgid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
        if not signed:
            kind = "unsigned_allowed" if msgid in self.accept_unsigned else "unsigned"
            return self._count(Verdict(kind, msgid, sysid, compid))
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        if self.link_filter is not None and link_id not in (0, self.link_filter):
            kind = "other_link"
        else:
            kind = self._check_signed(frame, (link_id, sysid, compid), ts)
        if kind != "ok" and msgid in self.accept_unsigned:
            kind = "unsigned_allowed"
        return self._count(Verdict(kind, msgid, sysid, compid, link_id, ts))

    def _check_signed(self, frame: bytes, stream: tuple[int, int, int], ts: int) -> str:
        # 1. The hash first: nothing below runs for a frame signed without the key.
        key = self._sender_keys.get(stream[1], self._key)
        if key is None or not hmac.compare_digest(_stamp_block(key, frame[:-6]), frame[-6:]):
            return "bad_signature"
        # 2. The timestamp rules.
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts + NEW_STREAM_LIMIT < self.current_timestamp:
            return "too_old"
        # 3. Accepted: only now is any state changed.
        self._streams[stream] = ts
        self._streams.move_to_end(stream)
        if len(self._streams) > self.max_streams:
            self._streams.popitem(last=False)
            self.counters[self._names["evicted_streams"]] += 1
        self._highest = max(self._highest, ts)
        return "ok"
