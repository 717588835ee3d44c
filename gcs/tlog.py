"""pymavlink's telemetry log format (``.tlog``), written and read without pymavlink's IO.

Each record is an 8-byte big-endian unsigned timestamp in microseconds since the Unix epoch,
followed by one raw MAVLink frame (v1 or v2, as it crossed the wire), exactly as
``mavutil`` / MAVProxy write it; ``mavutil.mavlink_connection("x.tlog")`` reads it back and
stamps every message with ``_timestamp``.

Timestamps. A real-time run stamps wall-clock time (``epoch_s`` = ``time.time()`` at the start,
plus station seconds x ``scale``, with ``scale`` = 1 / speedup so that a run at ``--speedup K``
still logs wall time). The lockstep run is deterministic, so it stamps simulated seconds from
a fixed epoch, :data:`LOCKSTEP_EPOCH_S` (2010-01-01T00:00:00Z, the paper's year): the same run
writes the same bytes. mavutil resynchronises when two consecutive records are more than three
days apart, so a tlog must never mix the two.

MAVProxy uses the two lowest bits of the microsecond count for the link number; this writer
leaves them as the time gives them (one link).
"""

from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import BinaryIO

LOCKSTEP_EPOCH_S = 1262304000.0  # 2010-01-01T00:00:00Z
_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append (time, frame) records to a binary file object or an in-memory buffer.

    Parameters
    ----------
    fh : binary file object, optional
        Where to write; default an in-memory buffer (:meth:`getvalue`).
    epoch_s : float
        Unix time of station time 0.
    scale : float
        Wall seconds per station second (1 / speedup in real time; 1 in lockstep).
    """

    def __init__(
        self, fh: BinaryIO | None = None, epoch_s: float = LOCKSTEP_EPOCH_S, scale: float = 1.0
    ) -> None:
        if not scale > 0:
            raise ValueError(f"tlog scale must be > 0; got {scale!r}")
        self.fh = fh if fh is not None else io.BytesIO()
        self.epoch_s = float(epoch_s)
        self.scale = float(scale)
        self.records = 0
        self.bytes = 0
        self._flush_each = not isinstance(self.fh, io.BytesIO)

    @classmethod
    def open(cls, path: str | Path, epoch_s: float, scale: float = 1.0) -> TlogWriter:
        return cls(open(path, "wb"), epoch_s, scale)

    def write(self, time_s: float, frame: bytes) -> None:
        """One record: ``frame`` seen or sent at station time ``time_s``.

        A file is flushed after every record (one ``write`` of the whole record, then
        ``flush``): the loss bound after the process is killed (SIGKILL) is the record being
        written at that instant, which :func:`read_tlog` reports and drops; everything before
        it is in the kernel's hands. (A power cut can lose what the kernel has not written.)
        """
        usec = round((self.epoch_s + time_s * self.scale) * 1e6)
        self.fh.write(_STAMP.pack(max(0, usec)) + frame)
        if self._flush_each:
            self.fh.flush()
        self.records += 1
        self.bytes += _STAMP.size + len(frame)

    def write_frames(self, time_s: float, frames) -> None:
        """One record per frame of ``frames`` (a datagram's, seen at station time ``time_s``):
        the records of :meth:`write`, in one ``write`` and one ``flush`` (the loss bound is then
        the datagram being written, which :func:`read_tlog` reports and drops from its cut)."""
        if not frames:
            return
        stamp = _STAMP.pack(max(0, round((self.epoch_s + time_s * self.scale) * 1e6)))
        data = b"".join(stamp + bytes(f) for f in frames)
        self.fh.write(data)
        if self._flush_each:
            self.fh.flush()
        self.records += len(frames)
        self.bytes += len(data)

    def getvalue(self) -> bytes:
        """The bytes written so far (in-memory buffers only)."""
        if not isinstance(self.fh, io.BytesIO):
            raise TypeError("getvalue() needs the in-memory buffer")
        return self.fh.getvalue()

    def flush(self) -> None:
        self.fh.flush()

    def close(self) -> None:
        if not isinstance(self.fh, io.BytesIO):
            self.fh.close()


class TlogRecords(list):
    """The (unix time s, frame) records of a tlog; ``partial_tail_bytes`` is the size of a last
    record cut short (a writer killed mid-record), dropped from the list; 0 if none."""

    partial_tail_bytes: int = 0


def read_tlog(data: bytes) -> TlogRecords:
    """Split tlog bytes into (unix time s, frame) records; frames are delimited by their
    MAVLink header (length byte and signature flag).

    A last record cut short (the writer was killed while writing it) is dropped and reported
    in ``partial_tail_bytes``; anything else malformed raises ValueError."""
    out = TlogRecords()
    i = 0
    n = len(data)
    while i < n:
        if i + 9 > n:
            out.partial_tail_bytes = n - i
            break
        (usec,) = _STAMP.unpack_from(data, i)
        j = i + 8
        magic = data[j]
        if magic == 0xFD:
            if j + 3 > n:
                out.partial_tail_bytes = n - i
                break
            length = 10 + data[j + 1] + 2 + (13 if data[j + 2] & 0x01 else 0)
        elif magic == 0xFE:
            length = 6 + data[j + 1] + 2
        else:
            raise ValueError(f"tlog record at byte {i}: no MAVLink magic (0x{magic:02x})")
        if j + length > n:
            out.partial_tail_bytes = n - i
            break
        out.append((usec * 1e-6, bytes(data[j : j + length])))
        i = j + length
    return out
