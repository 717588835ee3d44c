"""The bench's alarm lines: every alarm counted, the lines bounded and rate-limited.

An alarm has a kind (``separation``, ``view-separation``, ``truth-foreign``, ``truth-time``,
``radio-foreign``) and a
line. The first ``FIRST_LINES`` of each kind are shown as they come; after that, at most one
summary line per kind per ``SUMMARY_EVERY_S`` (station seconds) says how many more there were,
and :meth:`AlarmLog.finish` says what is left. A flood of forged frames therefore costs a few
lines, never one line per frame; the count of each kind is exact. The lines kept for the
screen are the latest ``KEEP_LINES``.
"""

from __future__ import annotations

from collections import Counter, deque

FIRST_LINES = 10  # lines shown per kind before they are summarised
SUMMARY_EVERY_S = 10.0  # station seconds between two summary lines of one kind
KEEP_LINES = 50  # lines kept for the screen's view


class AlarmLog:
    """Counts alarms by kind and decides which lines are shown; ``show(line)`` shows one."""

    def __init__(self, show, first: int = FIRST_LINES, every_s: float = SUMMARY_EVERY_S) -> None:
        self.show_line = show
        self.first = int(first)
        self.every_s = float(every_s)
        self.counts: Counter = Counter()
        self.held: Counter = Counter()  # alarms of a kind not yet shown nor summarised
        self._next_summary: dict[str, float] = {}
        self.lines: deque = deque(maxlen=KEEP_LINES)
        self.lines_shown = 0

    def _show(self, line: str) -> None:
        self.lines.append(line)
        self.lines_shown += 1
        self.show_line(line)

    def alarm(self, kind: str, now_s: float, line: str, count: int = 1) -> None:
        """``count`` alarms of ``kind`` at station time ``now_s``; ``line`` describes the latest."""
        if count <= 0:
            return
        self.counts[kind] += count
        if self.counts[kind] - count < self.first:
            self._show(line)
            self._next_summary[kind] = now_s + self.every_s
            return
        self.held[kind] += count
        if now_s >= self._next_summary.get(kind, 0.0):
            self._summarise(kind, now_s)

    def _summarise(self, kind: str, now_s: float) -> None:
        n = self.held.pop(kind, 0)
        if n:
            self._show(
                f"[{now_s:7.2f} s] ALARM {kind}: {n} more since the last line ({self.counts[kind]} in all)"
            )
        self._next_summary[kind] = now_s + self.every_s

    def finish(self, now_s: float) -> None:
        """The summary line of every kind that still has alarms not shown."""
        for kind in sorted(self.held):
            self._summarise(kind, now_s)

    def summary(self) -> dict:
        return {"by_kind": dict(sorted(self.counts.items())), "lines_shown": self.lines_shown}
