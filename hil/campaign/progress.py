"""The campaign's progress line: runs done, failures, runs per minute and the ETA.

``gcs sweep: 120/400 runs, 3 failed, 512 runs/min, ETA 0:33``. On a terminal ``rich.progress``
draws it in place beside a bar (refreshed every quarter second, put away at the end); on
anything else it is one line every ``interval_s``, for logs. The rate is counted from the first
run back, so that the workers' one-off setup does not drag the ETA; both displays show the same
line (:meth:`Progress.line`).
"""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

TTY_REFRESH_S = 0.25


def _clock(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Progress:
    """``sweep: 120/400 runs, 3 failed, 512 runs/min, ETA 0:33`` on ``stream``.

    ``total`` and ``t0`` may be set after construction (``hil/campaign/run.py`` does, once it
    knows how many runs the table lacks); the display starts at the first :meth:`update` and
    ends at :meth:`close`.
    """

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
        self._live: Any = None  # the rich.progress display on a terminal, from the first update
        self._task: Any = None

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
        if self.tty:
            self._draw()
        elif now - self._shown >= self.interval_s or self.done == self.total:
            self._shown = now
            self._print()

    def _draw(self) -> None:
        """Start the terminal display if need be, and move its bar to the runs done."""
        if self._live is None:
            from rich.console import Console  # rich: only on a terminal
            from rich.progress import BarColumn, ProgressColumn
            from rich.progress import Progress as RichProgress
            from rich.text import Text

            owner = self

            class LineColumn(ProgressColumn):
                """This progress line's own text (its rate and ETA, not rich's estimates)."""

                def render(self, task) -> Text:  # noqa: ARG002 - the line is the owner's
                    return Text(owner.line(), no_wrap=True, overflow="ellipsis")

            self._live = RichProgress(
                LineColumn(),
                BarColumn(bar_width=20),
                console=Console(file=self.stream),
                refresh_per_second=1.0 / TTY_REFRESH_S,
                redirect_stdout=False,
                redirect_stderr=False,
            )
            self._task = self._live.add_task(self.prog, total=self.total or None)
            self._live.update(self._task, completed=self.done)
            self._live.start()
        else:
            self._live.update(self._task, total=self.total or None, completed=self.done)

    def _print(self) -> None:
        self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            if self._live is None:  # nothing came back: the line once, as on a log
                self._print()
            else:
                self._live.update(self._task, completed=self.done)
                self._live.stop()  # the last drawing stays on the terminal
        elif self._shown < 0 or self.done != self.total:
            self._print()
