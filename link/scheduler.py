"""A deterministic discrete-event scheduler on a virtual clock.

The lockstep simulation is a set of events on one clock: vehicle loop ticks, guidance
updates, formation-schedule changes, and (as the avionics and the radio plug in) GPS fixes,
MAVLink deliveries and radio packet ends. Nothing here reads the wall clock.

Determinism. Events are ordered by (time, priority, insertion order), so equal-time events
always run in the same order. Periodic events are timed as ``start + k * period`` from an
integer counter, never by accumulating floats, so a 100 Hz tick is at exactly k/100 s.

Plugging a component in. A :class:`ClockedComponent` (a ``next_event_s()`` and a
``poll(now_s)``: the sans-IO shape of the radio network, the ideal link and the ground
endpoint) is driven by :meth:`Scheduler.attach`: after each of its polls, and whenever the
``wake()`` that ``attach`` returns says its inputs changed, the scheduler asks again when it
next needs the clock.

Jittered periodic events (``every(..., jitter=)``) keep their nominal times on the exact grid
and run ``jitter()`` after them; each draw is made right after the previous occurrence has run,
so random draws interleave with the other events in time order, not in insertion order.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

# Priorities at equal times: lower runs first (hil/lockstep places its events between them).
PRIORITY_DELIVERY = 10  # link deliveries: what arrives at t is there for everything else at t
PRIORITY_GUIDANCE = 20
PRIORITY_VEHICLE = 30


class ClockedComponent(Protocol):
    """The seam :meth:`Scheduler.attach` drives: a sans-IO core that says when it next needs
    the clock and does its work when polled at that time."""

    def next_event_s(self) -> float | None:
        """Earliest time it needs to be polled; ``math.inf`` or None: idle until woken."""
        ...

    def poll(self, now_s: float) -> object:
        """Do what is due by ``now_s``; the result goes to ``attach``'s ``on_output``."""
        ...


@dataclass(order=True)
class _Event:
    time_s: float
    priority: int
    seq: int
    action: Callable[[float], None] = field(compare=False)
    cancelled: bool = field(default=False, compare=False)


class Scheduler:
    """Runs callbacks ``fn(now_s)`` in time order."""

    def __init__(self) -> None:
        self.now_s = 0.0
        self._heap: list[_Event] = []
        self._seq = 0
        self.events_run = 0
        self._component_events: dict[int, _Event] = {}

    def at(self, time_s: float, fn: Callable[[float], None], priority: int = PRIORITY_DELIVERY) -> _Event:
        """Run ``fn(time_s)`` at ``time_s`` (not before now)."""
        if not math.isfinite(time_s):
            raise ValueError(f"event time must be finite; got {time_s!r}")
        if time_s < self.now_s:
            raise ValueError(f"cannot schedule in the past: {time_s} < now {self.now_s}")
        ev = _Event(time_s, priority, self._seq, fn)
        self._seq += 1
        heapq.heappush(self._heap, ev)
        return ev

    def every(
        self,
        period_s: float,
        fn: Callable[[float], None],
        start_s: float = 0.0,
        priority: int = PRIORITY_VEHICLE,
        until_s: float | None = None,
        jitter: Callable[[], float] | None = None,
    ) -> None:
        """Run ``fn`` at ``start_s + k * period_s`` for k = 0, 1, ... (while that is <= ``until_s``).

        With ``jitter``, occurrence k runs ``jitter()`` seconds after its nominal time instead:
        drawn here for k = 0, and for k + 1 right after occurrence k has run. The nominal
        times stay on the grid; an occurrence never runs before the previous one (a jittered
        time already past runs at once).
        """
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period must be > 0; got {period_s!r}")
        k = 0

        def fire(now: float) -> None:
            nonlocal k
            fn(now)
            k += 1
            t_next = start_s + k * period_s
            if until_s is None or t_next <= until_s + 1e-12:
                self.at(max(t_next + jitter(), self.now_s) if jitter else t_next, fire, priority)

        self.at(max(start_s + jitter(), self.now_s) if jitter else start_s, fire, priority)

    def attach(
        self,
        component: ClockedComponent,
        on_output: Callable[[float, object], None],
        priority: int = PRIORITY_DELIVERY,
    ) -> Callable[[], None]:
        """Drive ``component``: poll it at its ``next_event_s()`` and hand each result to
        ``on_output(now, out)``; returns a ``wake()`` to call when its inputs change."""
        key = id(component)

        def run(now: float) -> None:
            self._component_events.pop(key, None)
            out = component.poll(now)
            on_output(now, out)
            reschedule()

        def reschedule() -> None:
            t = component.next_event_s()
            old = self._component_events.get(key)
            if t is None or t == math.inf:  # idle until woken
                if old is not None:
                    old.cancelled = True
                    del self._component_events[key]
                return
            t = max(t, self.now_s)
            if old is not None:
                if old.time_s == t:
                    return
                old.cancelled = True
            self._component_events[key] = self.at(t, run, priority)

        return reschedule

    def run_until(self, end_s: float) -> None:
        """Run every event with time <= ``end_s``; the clock ends at ``end_s``."""
        heap = self._heap
        while heap and heap[0].time_s <= end_s:
            ev = heapq.heappop(heap)
            if ev.cancelled:
                continue
            self.now_s = ev.time_s
            ev.action(ev.time_s)
            self.events_run += 1
        self.now_s = max(self.now_s, end_s)
