"""MAVLink frame boundaries in a byte stream: what a frame-aware modem sees.

A SiK radio in MAVLink mode (and the MU-2 model here) packs whole MAVLink frames into radio
packets. It needs only the frame *lengths*, not the CRCs: the start marker, the payload length
and, for MAVLink 2, the signed flag. This module owns that scan and the message names used to
key the latency statistics. It checks no CRC, as the radio does not, so junk that happens to
look like a header is taken for a frame, exactly as a real frame-aware radio would.

Frame layouts (common.xml, confirmed):

* v1: ``0xFE len seq sys comp msgid payload[len] crc[2]`` -> ``8 + len`` bytes
* v2: ``0xFD len incompat compat seq sys comp msgid[3] payload[len] crc[2] [sig[13]]``
  -> ``12 + len`` bytes, ``+ 13`` if ``incompat & 0x01`` (signed)
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as _mavlink2

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
V1_OVERHEAD_BYTES = 8  # header 6 + CRC 2
V2_OVERHEAD_BYTES = 12  # header 10 + CRC 2
SIGNATURE_BYTES = 13
V2_FLAG_SIGNED = 0x01
MAX_FRAME_BYTES = V2_OVERHEAD_BYTES + 255 + SIGNATURE_BYTES  # 280
HEARTBEAT_ID = 0

# msgid -> name, from pymavlink's common dialect (the codec, not the structure, is borrowed)
MESSAGE_NAMES: dict[int, str] = {mid: cls.msgname for mid, cls in _mavlink2.mavlink_map.items()}
RAW = "RAW"  # bytes that are not part of a recognised frame


def message_name(msgid: int) -> str:
    return MESSAGE_NAMES.get(msgid, f"MSG_{msgid}")


@dataclass(frozen=True, slots=True)
class Unit:
    """A run of bytes in the stream: a whole frame, junk, or an incomplete frame at the end."""

    start: int  # index into the scanned buffer
    length: int
    kind: str  # "frame" | "raw" | "partial"
    msgid: int = -1
    version: int = 0  # 1 or 2 for frames

    @property
    def end(self) -> int:
        return self.start + self.length


def frame_length(buf: bytes | bytearray, i: int) -> int | None:
    """Length of the frame starting at ``buf[i]``; 0 if ``buf[i]`` starts no frame; None if
    more bytes are needed to tell."""
    magic = buf[i]
    n = len(buf) - i
    if magic == MAGIC_V1:
        if n < 2:
            return None
        return V1_OVERHEAD_BYTES + buf[i + 1]
    if magic == MAGIC_V2:
        if n < 3:
            return None
        incompat = buf[i + 2]
        if incompat & ~V2_FLAG_SIGNED:
            return 0  # unknown incompatibility flag: not a frame we can carry as one
        return V2_OVERHEAD_BYTES + buf[i + 1] + (SIGNATURE_BYTES if incompat & V2_FLAG_SIGNED else 0)
    return 0


def scan(buf: bytes | bytearray, start: int = 0) -> list[Unit]:
    """Split ``buf[start:]`` into frame, raw and (at most one, last) partial units."""
    units: list[Unit] = []
    i = start
    n = len(buf)
    raw_from = -1
    while i < n:
        length = frame_length(buf, i)
        if length == 0:
            if raw_from < 0:
                raw_from = i
            i += 1
            continue
        if raw_from >= 0:
            units.append(Unit(raw_from, i - raw_from, "raw"))
            raw_from = -1
        if length is None or i + length > n:
            units.append(Unit(i, n - i, "partial"))
            return units
        if buf[i] == MAGIC_V1:
            msgid, version = buf[i + 5], 1
        else:
            msgid, version = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16), 2
        units.append(Unit(i, length, "frame", msgid, version))
        i += length
    if raw_from >= 0:
        units.append(Unit(raw_from, n - raw_from, "raw"))
    return units
