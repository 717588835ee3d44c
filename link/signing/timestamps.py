"""MAVLink 2 signing timestamps: the unit, the clock source, and the persisted timestamp.

Spec (mavlink-devguide ``en/guide/message_signing.md``): the timestamp is "units of 10
microseconds since 1st January 2015 GMT", i.e. Unix seconds minus 1420070400, times 100 000
(:func:`timestamp_from_unix`), in a 48-bit field. Cores never read a clock: a runner hands them
``unix_timestamp_source(time.time)``, lockstep its virtual clock.

"The timestamp used on startup should be the maximum of the timestamp implied by the system
clock and the stored timestamp". :class:`TimestampStore` stores it and adds ArduPilot's margin
on load (``GCS_Signing.cpp`` @62f4e2174687): ``load_signing_key()`` "use[s] a timestamp 1
minute past the last recorded timestamp. Combined with saving the key once every 30s this
prevents a window for replay attacks" (``signing.timestamp = key.timestamp + 60UL * 100UL *
1000UL``).

Persistence bound (:class:`TimestampStore`): a timestamp is written, atomically and *before*
the frame that carries it is handed out, whenever it is at least ``save_every`` (default
3 000 000 units = 30 s, ArduPilot's save period) past the last one written. So every
timestamp sent is < written + ``save_every`` <= written + ``margin`` (6 000 000 = 60 s):
after a crash or SIGKILL the restarted signer starts above everything sent before, and a
second crash right after the restart is covered too (its first frame is written). Writes
happen at most once per 30 s of timestamp, i.e. once per 30 s of wall clock (plus one at
start and one after a forward clock jump); a timestamp outruns the clock only above 100 000
frames/s. The spec's "store two copies, update the smaller" tip is replaced by an atomic
``os.replace``.

Timestamp files. The station persists its signer's timestamp (:func:`timestamp_file_for`:
``KEYFILE.gcs-timestamp`` next to the key file), so its timestamps stay monotonic across
restarts and clock steps back. The vehicles do not persist theirs: their timestamps never lag
the wall clock (``max(previous + 1, now)``), so a restarted vehicle starts above everything it
sent before unless the wall clock went back or it sent more than 100 000 frames per second.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

EPOCH_2015_UNIX_S = 1420070400  # spec: "an offset in seconds of 1420070400"
TICKS_PER_S = 100_000  # 10 us units
TIMESTAMP_MAX = (1 << 48) - 1  # 48-bit field: about 89 years after 2015
RESTART_MARGIN = 60 * TICKS_PER_S  # ArduPilot load_signing_key(): stored + 60 s
SAVE_EVERY = 30 * TICKS_PER_S  # ArduPilot save_signing_timestamp(): every 30 s


class TimestampStoreError(ValueError):
    """A signing timestamp file that cannot be read or written; the message names the file."""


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


def timestamp_file_for(key_file, owner: str = "gcs") -> Path:
    """Where ``owner``'s signing timestamp is persisted: ``KEYFILE.<owner>-timestamp``, next to
    the key file (one per key, so a new key starts afresh)."""
    key_file = Path(key_file)
    return key_file.with_name(f"{key_file.name}.{owner}-timestamp")
