"""MAVLink 2 message signing: key files, the signer, the verifier, the persisted timestamp.

Owns the signing rules of the MAVLink specification (mavlink-devguide
``en/guide/message_signing.md``, the text of mavlink.io's "Message Signing" page) as sans-IO
cores: :class:`Signer` turns an unsigned MAVLink 2 frame into a signed one, :class:`Verifier`
gives one :class:`Verdict` per received frame. Neither reads a clock, a file or a socket; the
clock is injected (``timestamp_source`` / ``now_timestamp``: callables returning the current
timestamp in signing units, e.g. ``unix_timestamp_source(time.time)`` in a runner). The thin IO
pieces are the key file (:func:`load_key_file`, :func:`write_key_file`) and the
:class:`TimestampStore`. pymavlink's signing (``dialects/v20/common.py``: ``sign_packet``,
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
- Persistence bound (:class:`TimestampStore`): a timestamp is written, atomically and *before*
  the frame that carries it is handed out, whenever it is at least ``save_every`` (default
  3 000 000 units = 30 s, ArduPilot's save period) past the last one written. So every
  timestamp sent is < written + ``save_every`` <= written + ``margin`` (6 000 000 = 60 s):
  after a crash or SIGKILL the restarted signer starts above everything sent before, and a
  second crash right after the restart is covered too (its first frame is written). Writes
  happen at most once per 30 s of timestamp, i.e. once per 30 s of wall clock (plus one at
  start and one after a forward clock jump); a timestamp outruns the clock only above 100 000
  frames/s. The spec's "store two copies, update the smaller" tip is replaced by an atomic
  ``os.replace``.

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

On an endpoint (:class:`LinkSigning`, used by ``link.wire.WireCodec``)
-----------------------------------------------------------------------
One :class:`LinkSigning` per endpoint says everything: the key, the clock, the optional
timestamp file. The codec signs every frame it packs and verifies every frame it parses; a
frame whose verdict is not accepted is counted (``signing_<kind>`` among the endpoint's
counters: ``signing_unsigned``, ``signing_bad_signature``, ``signing_replay``,
``signing_too_old``, ``signing_malformed``; accepted: ``signing_ok``,
``signing_unsigned_allowed``) and dropped before any handler sees it, so with a key nothing
but RADIO_STATUS acts on an endpoint unless correctly signed -- requests included (the spec:
"All other packets will be rejected if not signed!"; see ``firmware_model/firmware/endpoint.py``).

Link IDs. With ``link_id=None`` (the default) each frame is signed with link ID = its
``target_system`` (0 for a message without one, as HEARTBEAT): the runners group an
endpoint's output per destination (``GroundEndpoint.poll``'s keys) and may reorder it
*between* destinations (sorted keys in lockstep, per-address datagrams in real time), but
never within one. Every destination's bytes are then one stream (link ID, sysid, compid) whose
timestamps increase in the order they reach the wire, which the receivers' replay rule needs.
A receiver keeps a separate last timestamp per link ID, so a frame meant for vehicle 2 can
never make a frame for vehicle 1 look like a replay.

Per-vehicle keys. A fleet may give each vehicle its own key (``[[vehicle]] signing_key_file``),
so that one airframe's key, if it is lost, commands no other. The station then signs each
vehicle's stream with that vehicle's key (``LinkSigning.link_keys``: link ID -> key; its
HEARTBEAT goes once per vehicle, link ID = the vehicle's sysid, as no key is common) and
verifies each sender with its own (``LinkSigning.sender_keys``: sysid -> key). A vehicle with
its own key takes only the frames signed for its link ID or link 0 (``LinkSigning.link_filter``):
the others on a shared radio are another vehicle's (``other_link``, counted, never verified).

Timestamp files. The station persists its signer's timestamp (:func:`timestamp_file_for`:
``KEYFILE.gcs-timestamp`` next to the key file), so its timestamps stay monotonic across
restarts and clock steps back. The vehicles do not persist theirs: their timestamps never lag
the wall clock (``max(previous + 1, now)``), so a restarted vehicle starts above everything it
sent before unless the wall clock went back or it sent more than 100 000 frames per second.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import stat
import struct
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as _dialect

from link.validate import Check

__all__ = [
    "KEY_LEN",
    "SIGNATURE_BLOCK_LEN",
    "IFLAG_SIGNED",
    "EPOCH_2015_UNIX_S",
    "TICKS_PER_S",
    "TIMESTAMP_MAX",
    "NEW_STREAM_LIMIT",
    "RESTART_MARGIN",
    "SAVE_EVERY",
    "MAX_STREAMS",
    "RADIO_STATUS_MSGID",
    "DEFAULT_ACCEPT_UNSIGNED",
    "VERDICTS",
    "SigningKeyError",
    "TimestampStoreError",
    "load_key_file",
    "write_key_file",
    "key_from_passphrase",
    "timestamp_from_unix",
    "unix_timestamp_source",
    "TimestampStore",
    "Signer",
    "Verdict",
    "Verifier",
    "LinkSigning",
    "link_id_of",
    "timestamp_file_for",
]

KEY_LEN = 32  # spec: "The secret key is 32 bytes of binary data"
SIGNATURE_BLOCK_LEN = 13  # link ID 1 + timestamp 6 + signature 6 (pymavlink MAVLINK_SIGNATURE_BLOCK_LEN)
IFLAG_SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED
EPOCH_2015_UNIX_S = 1420070400  # spec: "an offset in seconds of 1420070400"
TICKS_PER_S = 100_000  # 10 us units
TIMESTAMP_MAX = (1 << 48) - 1  # 48-bit field: about 89 years after 2015
NEW_STREAM_LIMIT = 60 * TICKS_PER_S  # spec: "6 million (one minute)"; C MAVLINK_SIGNING_TIMESTAMP_LIMIT 60
RESTART_MARGIN = 60 * TICKS_PER_S  # ArduPilot load_signing_key(): stored + 60 s
SAVE_EVERY = 30 * TICKS_PER_S  # ArduPilot save_signing_timestamp(): every 30 s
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
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


class SigningKeyError(ValueError):
    """A signing key file that cannot be used; the message names the file and the problem."""


class TimestampStoreError(ValueError):
    """A signing timestamp file that cannot be read or written; the message names the file."""


# -- keys ----------------------------------------------------------------------------------------
def _check_key(key) -> bytes:
    if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_LEN:
        got = f"{len(key)} bytes" if isinstance(key, (bytes, bytearray)) else type(key).__name__
        raise ValueError(f"signing key must be {KEY_LEN} bytes; got {got}")
    return bytes(key)


def load_key_file(path) -> bytes:
    """The 32-byte key in ``path``: 64 hex characters on one line (surrounding whitespace ok).

    Raises :class:`SigningKeyError`, naming the file and the problem, when the file is missing,
    unreadable, not a regular file, readable or writable by group or others (``mode & 0o077``),
    or not 64 hex characters. The key itself never appears in a message.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise SigningKeyError(f"signing key file {path}: does not exist") from None
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot be read ({exc.strerror})") from None
    try:
        st = os.fstat(fd)  # the file opened, not whatever the name points to by now
        if not stat.S_ISREG(st.st_mode):
            raise SigningKeyError(f"signing key file {path}: not a regular file")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise SigningKeyError(
                f"signing key file {path}: mode {mode:#o} lets group or others read or write it; "
                f"it must be 0o600 or stricter (chmod 600 {path})"
            )
        try:
            raw = os.read(fd, 4096)
        except OSError as exc:
            raise SigningKeyError(f"signing key file {path}: cannot be read ({exc.strerror})") from None
    finally:
        os.close(fd)
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise SigningKeyError(f"signing key file {path}: not ASCII; expected 64 hex characters") from None
    if "\n" in text or "\r" in text:
        raise SigningKeyError(f"signing key file {path}: more than one line; expected 64 hex characters")
    if not _HEX_KEY.fullmatch(text):
        what = f"{len(text)} characters" if len(text) != 64 else "64 characters, not all hex digits"
        raise SigningKeyError(f"signing key file {path}: holds {what}; expected 64 hex characters")
    return bytes.fromhex(text)


def write_key_file(path, key: bytes) -> None:
    """Create ``path`` with mode 0o600 holding ``key`` as 64 hex characters and a newline.

    Refuses (SigningKeyError) to overwrite an existing file.
    """
    key = _check_key(key)
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningKeyError(f"signing key file {path}: already exists; not overwritten") from None
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot be created ({exc.strerror})") from None
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        os.write(fd, (key.hex() + "\n").encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of a passphrase: the spec's recommended key, MAVProxy's ``passphrase_to_key``."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


# -- timestamps ------------------------------------------------------------------------------------
def timestamp_from_unix(unix_s: float) -> int:
    """Signing timestamp (10 us since 2015-01-01 00:00:00 UTC) of a Unix time in seconds.

    Times before 2015 give 0 (as pymavlink's ``max(time.time(), epoch_offset)``).
    """
    return max(0, int((float(unix_s) - EPOCH_2015_UNIX_S) * TICKS_PER_S))


def unix_timestamp_source(clock: Callable[[], float]) -> Callable[[], int]:
    """A ``timestamp_source`` for :class:`Signer` / :class:`Verifier` from a Unix clock
    (a runner passes ``time.time``; tests pass a fake)."""
    return lambda: timestamp_from_unix(clock())


class TimestampStore:
    """The last signing timestamp of one signer, persisted in a file (one decimal line).

    :meth:`resume_timestamp` gives the stored value + ``margin`` (ArduPilot: 60 s);
    :meth:`record` writes a timestamp atomically when it is at least ``save_every`` (30 s of
    units) past the last written one; :meth:`save` writes unconditionally. With
    ``margin >= save_every`` every timestamp handed out is below the next start (module
    docstring). One file per signer (per link ID).
    """

    def __init__(self, path, *, save_every: int = SAVE_EVERY, margin: int = RESTART_MARGIN) -> None:
        if int(save_every) < 1:
            raise ValueError(f"save_every must be >= 1 timestamp unit; got {save_every!r}")
        if int(margin) < int(save_every):
            raise ValueError(
                f"margin ({margin!r}) must be >= save_every ({save_every!r}), "
                "else a crash can reuse timestamps"
            )
        self.path = Path(path)
        self.save_every = int(save_every)
        self.margin = int(margin)
        self.writes = 0
        self._saved: int | None = None  # last value written or loaded

    def _read(self) -> int | None:
        try:
            text = self.path.read_text(encoding="ascii")
        except FileNotFoundError:
            return None
        except (OSError, UnicodeDecodeError) as exc:
            raise TimestampStoreError(f"signing timestamp file {self.path}: cannot be read ({exc})") from None
        try:
            value = int(text.strip())
        except ValueError:
            raise TimestampStoreError(
                f"signing timestamp file {self.path}: not one decimal integer"
            ) from None
        if not 0 <= value <= TIMESTAMP_MAX:
            raise TimestampStoreError(f"signing timestamp file {self.path}: {value} is outside 0..2**48-1")
        return value

    def resume_timestamp(self) -> int | None:
        """The stored timestamp + margin (the lowest timestamp safe to send), or None when no
        file exists yet. Raises TimestampStoreError for a corrupt file."""
        stored = self._read()
        if stored is None:
            return None
        self._saved = stored
        return min(stored + self.margin, TIMESTAMP_MAX)

    def record(self, timestamp: int) -> bool:
        """Call before sending ``timestamp``; writes it when due. True if it wrote."""
        if self._saved is not None and timestamp < self._saved + self.save_every:
            return False
        self.save(timestamp)
        return True

    def save(self, timestamp: int) -> None:
        """Write ``timestamp`` atomically (temporary file, fsync, os.replace); never lowers it."""
        value = int(timestamp) if self._saved is None else max(int(timestamp), self._saved)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "w", encoding="ascii") as fh:
                fh.write(f"{value}\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.path)
        except OSError as exc:
            try:
                tmp.unlink()
            except OSError:
                pass
            raise TimestampStoreError(
                f"signing timestamp file {self.path}: cannot be written ({exc})"
            ) from None
        try:  # make the rename itself durable; not every filesystem allows fsync on a directory
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError:
            pass
        self._saved = value
        self.writes += 1


# -- frames ------------------------------------------------------------------------------------------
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
        self._key = None if key is None else _check_key(key)
        # per-vehicle keys: the key of each link ID (one timestamp sequence for all of them)
        self._link_keys = {int(k): _check_key(v) for k, v in (link_keys or {}).items()}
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
        self._key = None if key is None else _check_key(key)
        # per-vehicle keys: each sender's key by its sysid (a sender without one: ``key``)
        self._sender_keys = {int(k): _check_key(v) for k, v in (sender_keys or {}).items()}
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


# -- one endpoint's signing ------------------------------------------------------------------------
def link_id_of(msg) -> int:
    """The link ID a frame of ``msg`` is signed with: its ``target_system`` (0 when the message
    has none, or it is out of range); see "Link IDs" in the module docstring."""
    target = getattr(msg, "target_system", 0)
    return target if isinstance(target, int) and 0 <= target <= 255 else 0


def timestamp_file_for(key_file, owner: str = "gcs") -> Path:
    """Where ``owner``'s signing timestamp is persisted: ``KEYFILE.<owner>-timestamp``, next to
    the key file (one per key, so a new key starts afresh)."""
    key_file = Path(key_file)
    return key_file.with_name(f"{key_file.name}.{owner}-timestamp")


@dataclass(frozen=True)
class LinkSigning:
    """How one endpoint signs what it sends and verifies what it hears.

    Parameters
    ----------
    key
        The 32-byte secret key (never in ``repr``).
    timestamp_source
        The clock in signing units: ``unix_timestamp_source(time.time)`` in real time, the
        virtual clock in lockstep.
    store_path
        Optional :class:`TimestampStore` file for the signer (the station's).
    accept_unsigned
        Message ids accepted without a valid signature (default RADIO_STATUS).
    link_id
        None: per frame, the message's target system (:func:`link_id_of`); else this one.
    link_keys, sender_keys
        Per-vehicle keys (module docstring), the station's: the key to sign each link ID with,
        and each sender's (sysid) to verify with; ``key`` may then be None (no common key).
    link_filter
        Per-vehicle keys, a vehicle's: its sysid (frames signed for another link ID are
        ``other_link``).
    """

    key: bytes | None = field(repr=False)
    timestamp_source: Callable[[], int] = field(repr=False)
    store_path: Path | None = None
    accept_unsigned: frozenset = DEFAULT_ACCEPT_UNSIGNED
    link_id: int | None = None
    link_keys: dict | None = field(default=None, repr=False)
    sender_keys: dict | None = field(default=None, repr=False)
    link_filter: int | None = None

    def __post_init__(self) -> None:
        check = Check(self)
        if self.key is not None or not (self.link_keys and self.sender_keys):
            try:
                _check_key(self.key)
            except ValueError as exc:
                check.fail(str(exc), "key")
        check.rule(
            callable(self.timestamp_source),
            "timestamp_source must be a callable returning a signing timestamp",
            "timestamp_source",
        )
        if self.link_id is not None:
            check.integer("link_id", ge=0, le=255)

    def signer(self) -> Signer:
        """A new :class:`Signer` (resuming from the store, when there is one)."""
        store = None if self.store_path is None else TimestampStore(self.store_path)
        return Signer(
            self.key,
            0 if self.link_id is None else self.link_id,
            self.timestamp_source,
            store=store,
            link_keys=self.link_keys,
        )

    def verifier(self, counters: dict[str, int] | None = None, counter_prefix: str = "signing_") -> Verifier:
        """A new :class:`Verifier` counting into ``counters`` as ``signing_<kind>``."""
        return Verifier(
            self.key,
            accept_unsigned=self.accept_unsigned,
            now_timestamp=self.timestamp_source,
            counters=counters,
            counter_prefix=counter_prefix,
            sender_keys=self.sender_keys,
            link_filter=self.link_filter,
        )

    @property
    def per_vehicle(self) -> bool:
        """Per-vehicle keys on the station's side: no key is common, so nothing is broadcast."""
        return self.key is None

    def link_id_for(self, msg) -> int:
        return link_id_of(msg) if self.link_id is None else self.link_id
