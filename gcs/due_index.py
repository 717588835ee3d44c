"""The ground endpoint's timer heap: each vehicle's next due time, so a loop turn is O(log N).

The endpoint's per-vehicle timers (the GUIDED request's, the position stream request's and the
clock probe's retries, ``gcs/ground_handshake.py``; the stale timeout of a live link,
``gcs/ground_intake.py``) change only when the vehicle is heard, when one of its retries is
sent, or when the operator takes it over or hands it back. :class:`DueIndex` keeps each
vehicle's earliest due time in a binary heap with lazy invalidation (every entry carries the
vehicle's generation; an entry of an older generation is dropped when it reaches the top):

- :meth:`touch` marks a vehicle whose timers may have changed; its due time is computed again
  (``due_of(index)``) at the next :meth:`first_s` or :meth:`take_due`, O(log N) each;
- :meth:`first_s` is the earliest due time of all (``next_event_s``'s), amortised O(log N);
- :meth:`take_due` hands out, in index order, the vehicles due by a time, and marks them
  touched (what the caller does to them at that time changes their timers).

A vehicle not handed out by :meth:`take_due` has nothing due; the caller applies its own exact
predicates to those it is handed, so the heap only has to be conservative: ``limit_s`` may
reach a little past the caller's tolerance. The endpoint's answers are those of the full scans
it replaces, in the same order (the lockstep digest holds them bit for bit).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable


class DueIndex:
    """Earliest due time per vehicle index ``0..n-1``, in a heap (module docstring)."""

    def __init__(self, n: int, due_of: Callable[[int], float]) -> None:
        self._due_of = due_of
        self._gen = [0] * n
        self._heap: list[tuple[float, int, int]] = []  # (due_s, index, generation)
        self._dirty: set[int] = set(range(n))

    def touch(self, index: int) -> None:
        """Vehicle ``index``'s timers may have changed."""
        self._dirty.add(index)

    def touch_all(self) -> None:
        """Every vehicle's timers may have changed (a fleet-wide condition changed)."""
        self._dirty.update(range(len(self._gen)))

    def _refresh(self) -> None:
        if not self._dirty:
            return
        gen, heap, due_of = self._gen, self._heap, self._due_of
        for i in self._dirty:
            g = gen[i] = gen[i] + 1
            t = due_of(i)
            if t < math.inf:
                heapq.heappush(heap, (t, i, g))
        self._dirty.clear()

    def first_s(self) -> float:
        """The earliest due time of any vehicle (inf: none has a timer)."""
        self._refresh()
        heap, gen = self._heap, self._gen
        while heap and heap[0][2] != gen[heap[0][1]]:
            heapq.heappop(heap)
        return heap[0][0] if heap else math.inf

    def take_due(self, limit_s: float) -> list[int]:
        """The indices, ascending, of the vehicles due at or before ``limit_s`` (now touched)."""
        self._refresh()
        heap, gen = self._heap, self._gen
        out = []
        while heap and heap[0][0] <= limit_s:
            _t, i, g = heapq.heappop(heap)
            if g == gen[i]:
                out.append(i)
        out.sort()
        self._dirty.update(out)
        return out

    def __len__(self) -> int:
        """Heap entries held, current and outdated (for tests and the benchmark)."""
        return len(self._heap)
