"""Frame parsing: :class:`FrameParser` splits a byte stream into MAVLink frames and counts,
by cause, everything that is not one; and the raw ``thrust_body`` extension of a frame.

Part of the wire contract; the contract itself (messages, fields, profiles) is the ``link.wire``
package docstring.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

_crc_c: Callable[..., int] | None
try:  # the C CRC-16/MCRF4XX pymavlink itself uses when it is installed (its dependency)
    from fastcrc.crc16 import mcrf4xx as _crc_c
except ImportError:  # pragma: no cover - pymavlink installs fastcrc
    _crc_c = None

# thrust_body (float[3]) is the extension after the 39-byte base payload of SET_ATTITUDE_TARGET.
_SET_ATTITUDE_TARGET_BASE_LEN = 39

PARSER_COUNTERS = (
    "frames_ok",  # valid frames of known messages
    "garbage_bytes",  # bytes that belong to no frame (between frames, or a bad magic)
    "crc_errors",  # complete frames whose checksum is wrong
    "truncated_frames",  # frames cut short: a valid frame starts inside their span
    "unknown_msgids",  # frames of messages this dialect does not know (CRC not checkable)
    "bad_flags",  # MAVLink 2 frames with incompatibility flags we do not support
    "bad_payload",  # frames with a valid CRC that pymavlink could not decode
)

_MAGIC_V1 = mavlink.PROTOCOL_MARKER_V1  # 0xFE
_MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2  # 0xFD
_HEADER_V1 = 6
_HEADER_V2 = 10
_SIGNATURE_LEN = 13


# -- the fast decoder ------------------------------------------------------------------------------
# CRC-16/MCRF4XX (MAVLink's X.25 checksum: poly 0x1021 reflected, init 0xFFFF), one table lookup per
# byte; the C one above when present.
def _crc_table() -> tuple[int, ...]:
    table = []
    for b in range(256):
        crc = b
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_mcrf4xx_table(data: Iterable[int], crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data`` from ``crc``, by the precomputed table (the pure-Python path)."""
    table = _CRC_TABLE
    for b in data:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return crc


crc16_mcrf4xx: Callable[..., int] = _crc_c if _crc_c is not None else crc16_mcrf4xx_table


def _plain_messages() -> dict[int, tuple[Any, ...]]:
    """msgid -> (class, crc_extra, unpacker, field order, payload size) of every message of the
    dialect with no array and no char field: its decode is one struct unpack in field order."""
    out = {}
    for msgid, cls in mavlink.mavlink_map.items():
        if sum(cls.lengths) == len(cls.lengths) and "char" not in cls.fieldtypes:
            out[msgid] = (cls, cls.crc_extra, cls.unpacker, tuple(cls.orders), cls.unpacker.size)
    return out


_PLAIN = _plain_messages()
_Header = mavlink.MAVLink_header


def decode_plain_v2(buf: bytearray, i: int, n: int) -> mavlink.MAVLink_message | None:
    """The message of the unsigned MAVLink 2 frame ``buf[i:i+n]`` (incompatibility flags 0, ``n``
    its length from the header) if it is of a plain message (no array, no char: the station's
    HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, COMMAND_ACK, RADIO_STATUS, ...) and its CRC checks;
    else None, and the caller decodes it with pymavlink (which also counts what is wrong with it).

    The object is what ``pymavlink``'s ``MAVLink.decode`` builds from the same bytes, attribute for
    attribute (``tests/link/test_fast_decode.py`` holds the two equal on random and garbage
    frames); it skips decode's general steps (header unpack, array and string handling, a copy per
    slice)."""
    spec = _PLAIN.get(buf[i + 7] | buf[i + 8] << 8 | buf[i + 9] << 16)
    if spec is None:
        return None
    cls, crc_extra, unpacker, order, size = spec
    end = i + n - 2
    crc = buf[end] | buf[end + 1] << 8
    if crc16_mcrf4xx(bytes((crc_extra,)), crc16_mcrf4xx(memoryview(buf)[i + 1 : end])) != crc:
        return None
    mlen = buf[i + 1]
    payload = bytes(buf[i + 10 : end])
    if mlen < size:
        payload += bytes(size - mlen)  # MAVLink 2 drops trailing zero bytes
    t = unpacker.unpack_from(payload)
    m = cls(*[t[k] for k in order])
    msgbuf = bytearray(buf[i : i + n])
    m._signed = False
    m._msgbuf = msgbuf
    m._payload = msgbuf[6:-2]
    m._crc = crc
    m._header = _Header(cls.id, 0, buf[i + 3], mlen, buf[i + 4], buf[i + 5], buf[i + 6])
    return m


def holds_valid_frame(data: bytes) -> bool:
    """Does ``data`` (one datagram) hold at least one complete MAVLink frame whose CRC checks?
    A fresh parser each call: nothing is buffered between calls."""
    return bool(FrameParser(mavlink.MAVLink(None, srcSystem=0, srcComponent=0)).feed(bytes(data)))


class FrameParser:
    """Split a byte stream into MAVLink frames; count and drop everything that is not one.

    Rules (the byte stream may be a UDP datagram sequence, a pty or a serial line):

    - Bytes before a magic (0xFE v1, 0xFD v2) are ``garbage_bytes``.
    - A frame is decoded when all its bytes are buffered (header + payload + CRC [+ signature]).
      pymavlink checks length and CRC (with CRC_EXTRA).
    - *A valid frame beats a candidate that is not (yet) valid.* When a candidate fails its CRC,
      or is still incomplete, and a complete valid frame starts at a magic inside its span, the
      candidate was ``truncated_frames`` and parsing resumes at the valid frame. So a frame cut
      short (UDP datagram end, a serial dropout) costs one frame, not the next one too.
    - A failed candidate with no valid frame inside is a ``crc_errors``; parsing resumes at the
      next magic inside its span (never skipping a possible frame start); further failures that
      start inside that span are counted as garbage (their magic byte), not as more CRC errors,
      and the span's other bytes belong to the one failure counted, not to ``garbage_bytes``.
    - Unknown message ids cannot be checked (no CRC_EXTRA): counted as ``unknown_msgids`` and
      treated like a CRC failure, so a garbage magic that happens to name an unknown id cannot
      swallow the start of the valid frame behind it. (Most parsers consume such a frame whole.)

    Invariant: bytes are consumed without a rescan only when they belong to a frame whose CRC
    checked, or contain no magic byte. So no valid frame is lost to bad bytes before it.
    """

    def __init__(self, mav: mavlink.MAVLink, counters: dict[str, int] | None = None) -> None:
        self.mav = mav
        self.counters = counters if counters is not None else {}
        for key in PARSER_COUNTERS:
            self.counters.setdefault(key, 0)
        self.buf = bytearray()
        self._bad_until = 0  # index in buf up to which a CRC failure is already counted
        # the fast decoder (decode_plain_v2) for unsigned plain frames: this dialect's codec only
        # (signed frames, and every other, are pymavlink's: the reference)
        self._fast = type(mav) is mavlink.MAVLink

    @property
    def pending_bytes(self) -> int:
        """Bytes held while waiting for the rest of a frame."""
        return len(self.buf)

    def _frame_len(self, i: int) -> int | None:
        """Length of the candidate frame at buf[i] (a magic), or None if the header is short."""
        buf = self.buf
        if len(buf) - i < 3:
            return None
        if buf[i] == _MAGIC_V2:
            n = _HEADER_V2 + buf[i + 1] + 2
            if buf[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED:
                n += _SIGNATURE_LEN
            return n
        return _HEADER_V1 + buf[i + 1] + 2

    def _try_decode(self, i: int, n: int) -> tuple[mavlink.MAVLink_message | None, str | None]:
        """Decode buf[i:i+n]: (message, None) or (None, cause)."""
        buf = self.buf
        if buf[i] == _MAGIC_V2:
            flags = buf[i + 2]
            if flags & ~mavlink.MAVLINK_IFLAG_SIGNED:
                return None, "bad_flags"
            if not flags and self._fast and self.mav.signing.secret_key is None:
                msg = decode_plain_v2(buf, i, n)  # None: pymavlink decides (and names the cause)
                if msg is not None:
                    return msg, None
        try:
            msg = self.mav.decode(bytearray(buf[i : i + n]))
        except mavlink.MAVError as exc:
            return None, ("crc_errors" if "CRC" in str(exc) else "bad_payload")
        except Exception:  # noqa: BLE001 - struct/encoding errors inside pymavlink: bad input
            return None, "bad_payload"
        if isinstance(msg, mavlink.MAVLink_unknown):
            return None, "unknown_msgids"
        return msg, None

    def _valid_inside(self, i: int, end: int) -> int | None:
        """Start of the first complete valid frame beginning at a magic in (i, end), or None."""
        buf = self.buf
        j = i + 1
        limit = min(end, len(buf))
        while j < limit:
            b = buf[j]
            if b == _MAGIC_V1 or b == _MAGIC_V2:
                n = self._frame_len(j)
                if n is not None and j + n <= len(buf):
                    msg, cause = self._try_decode(j, n)
                    if msg is not None:
                        return j
            j += 1
        return None

    def _next_magic(self, i: int, end: int) -> int:
        buf = self.buf
        j1 = buf.find(bytes((_MAGIC_V1,)), i, end)
        j2 = buf.find(bytes((_MAGIC_V2,)), i, end)
        cands = [j for j in (j1, j2) if j >= 0]
        return min(cands) if cands else end

    def feed(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Append ``data``; return the valid messages completed by it, in order."""
        c = self.counters
        buf = self.buf
        buf += data
        out = []
        i = 0
        while True:
            j = self._next_magic(i, len(buf))
            c["garbage_bytes"] += j - max(i, min(j, self._bad_until))  # not a counted span
            i = j
            n = self._frame_len(i)
            if n is None:
                break  # no magic left, or a header too short to size: wait for more bytes
            if i + n > len(buf):
                # Incomplete candidate: a complete valid frame inside it proves it truncated.
                inside = self._valid_inside(i, i + n)
                if inside is None:
                    break  # wait for more bytes
                self._count_failure("truncated_frames", i, inside)
                i = inside
                continue
            msg, cause = self._try_decode(i, n)
            if msg is not None:
                c["frames_ok"] += 1
                out.append(msg)
                i += n
                continue
            inside = self._valid_inside(i, i + n)
            if inside is not None:
                self._count_failure("truncated_frames", i, inside)
                i = inside
                continue
            assert cause is not None  # _try_decode gives a message or a cause, never neither
            self._count_failure(cause, i, i + n)
            i = self._next_magic(i + 1, i + n)
        del buf[:i]
        self._bad_until = max(0, self._bad_until - i)
        return out

    def _count_failure(self, cause: str, start: int, end: int) -> None:
        """Count one failed candidate, unless it starts inside an already counted one."""
        if start < self._bad_until:
            self.counters["garbage_bytes"] += 1  # its magic byte: part of a frame already counted
        else:
            self.counters[cause] += 1
        self._bad_until = max(self._bad_until, end)


def thrust_body_x(frame: bytes) -> float | None:
    """thrust_body[0] of a SET_ATTITUDE_TARGET frame (MAVLink 2 extension field), or None.

    Read from the raw frame because pymavlink releases before the field drop it. MAVLink 2
    truncates trailing zero bytes, so a short extension means zeros; a MAVLink 1 frame, or a
    v2 frame that ends at the base payload, has no extension (None).
    """
    thrust_body = _thrust_body(frame)
    return None if thrust_body is None else thrust_body[0]


def _thrust_body(frame: bytes) -> tuple[float, float, float] | None:
    """The whole thrust_body of a SET_ATTITUDE_TARGET frame, or None (:func:`thrust_body_x`)."""
    frame = bytes(frame)
    if len(frame) < _HEADER_V1 + 2 or frame[0] != _MAGIC_V2:
        return None
    sig = _SIGNATURE_LEN if frame[2] & mavlink.MAVLINK_IFLAG_SIGNED else 0
    payload = frame[_HEADER_V2 : len(frame) - 2 - sig]
    if len(payload) <= _SET_ATTITUDE_TARGET_BASE_LEN:
        return None
    ext = payload[_SET_ATTITUDE_TARGET_BASE_LEN : _SET_ATTITUDE_TARGET_BASE_LEN + 12].ljust(12, b"\x00")
    return struct.unpack("<3f", ext)
