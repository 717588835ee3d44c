"""The campaign's progress line: runs done, failures, runs per minute and the ETA.

``gcs sweep: 120/400 runs, 3 failed, 512 runs/min, ETA 0:33``: rewritten in place on a
terminal (every quarter second), else one line every ``interval_s``. The rate is counted from
the first run back, so that the workers' one-off setup does not drag the ETA.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

TTY_REFRESH_S = 0.25


def _clock(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """``sweep: 120/400 runs, 3 failed, 512 runs/min, ETA 0:33`` on ``stream``."""

    def __init__(
        self, total: int, stream: TextIO | None = None, interval_s: float = 10.0, prog: str = "sweep"
    ) -> None:
        self.total, self.prog = total, prog
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = TTY_REFRESH_S if self.tty else interval_s
        self.t0 = time.monotonic()
        self.done = self.failed = 0
        self._first = self.t0
        self._shown = -1.0

    def rate_per_min(self) -> float:
        """Runs per minute since the first run came back (the workers' setup left out), else overall."""
        now = time.monotonic()
        if self.done >= 2 and now > self._first:
            return (self.done - 1) / (now - self._first) * 60.0
        return self.done / (now - self.t0) * 60.0 if self.done and now > self.t0 else 0.0

    def line(self) -> str:
        rate = self.rate_per_min()
        eta = _clock((self.total - self.done) / (rate / 60.0)) if rate > 0 else "?"
        return (
            f"{self.prog}: {self.done}/{self.total} runs, {self.failed} failed, "
            f"{rate:.0f} runs/min, ETA {eta}"
        )

    def update(self, failed: bool = False) -> None:
        self.done += 1
        self.failed += bool(failed)
        now = time.monotonic()
        if self.done == 1:
            self._first = now
        if now - self._shown >= self.interval_s or self.done == self.total:
            self._shown = now
            self._print()

    def _print(self, end: str = "") -> None:
        if self.tty:
            self.stream.write("\r" + self.line() + "\x1b[K" + end)
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self._print("\n")
        elif self._shown < 0 or self.done != self.total:
            self._print()
