"""The real-time loop: speed-up clock, selector, and timing statistics, for the three runners.

Owns what a thin real-time runner (``link/relay.py``, ``firmware_model/runner.py``,
``gcs/realtime_station.py``) needs besides its transports and its sans-IO core:

- :class:`SpeedupClock`: model seconds = ``(clock() - t0) * speedup``; the wall time until a
  model time; and, when the loop falls more than ``max_lag_s`` wall seconds behind (the process
  was stopped, overloaded, or asked for a speedup the CPU cannot keep), re-anchoring: ``t0``
  moves so the late event is on time, and a *slip* is counted, instead of bursting through the
  missed events to catch up. Sans-IO: the wall clock is an injected callable.
- :func:`open_selector` and :func:`wait`: the one way a runner waits for bytes or a deadline.
  ``select()`` while every descriptor fits in an fd_set (``FD_SETSIZE``), because its timeout
  has microsecond resolution; beyond that the platform's default selector (``epoll`` on Linux),
  whose timeout is rounded up to whole milliseconds, so a wake-up can then be up to 1 ms late
  (visible in the lateness statistics). There is no sleep-the-remainder trick: with the
  ``select()`` selector it is not needed, and no runner opens 1024 descriptors.
- :class:`Samples` and :class:`TickStats`: lateness, period jitter and work time in bounded
  ring buffers (memory fixed however long the run), with quantiles and counts.
- ``MAX_WAIT_S``: the longest any runner waits before looking at its stop flag and deadlines.
- :func:`fifo_priority`: the calling thread under the SCHED_FIFO real-time scheduler for a
  block, so that another process on the same cores (a browser drawing the live view) cannot
  delay the loop's wake-ups; processes it forks meanwhile start with the default policy.

Nothing here knows MAVLink, radios or vehicles.
"""

from __future__ import annotations

import math
import os
import selectors
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager

import numpy as np

MAX_WAIT_S = 0.05  # wall seconds: a loop looks at its stop flag and deadlines at least this often
FD_SETSIZE = 1024  # select() handles descriptors below this (Linux/glibc fd_set)
SAMPLES = 1 << 16  # samples kept per statistic (~11 min of a 100 Hz loop)


@contextmanager
def fifo_priority(priority: int | None) -> Iterator[None]:
    """Within the block the calling thread runs under SCHED_FIFO at ``priority`` (1..99; None:
    unchanged), then under its policy from before. Threads it starts meanwhile inherit the
    policy; processes it forks start with the default one (SCHED_RESET_ON_FORK). Raises
    OSError when the system refuses it (it needs root or CAP_SYS_NICE)."""
    if priority is None:
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(int(priority)))
    try:
        yield
    finally:
        os.sched_setscheduler(0, policy & ~os.SCHED_RESET_ON_FORK, param)


class SpeedupClock:
    """Model time on a wall clock running ``speedup`` times faster, re-anchored on a slip.

    Parameters
    ----------
    speedup : float
        Model seconds per wall second (> 0, finite).
    clock : callable
        Wall clock, seconds (default ``time.monotonic``); read once here for ``t0``.
    max_lag_s : float
        Wall seconds an event may be late before :meth:`keep_pace` re-anchors (> 0);
        ``math.inf``: never re-anchor (lateness is only measured).
    """

    def __init__(
        self, speedup: float = 1.0, clock: Callable[[], float] = time.monotonic, max_lag_s: float = math.inf
    ) -> None:
        if (
            isinstance(speedup, bool)
            or not isinstance(speedup, (int, float))
            or not (math.isfinite(speedup) and speedup > 0)
        ):
            raise ValueError(f"speedup must be a finite number > 0; got {speedup!r}")
        if not max_lag_s > 0:
            raise ValueError(f"max_lag_s must be > 0; got {max_lag_s!r}")
        self.speedup = float(speedup)
        self.clock = clock
        self.max_lag_s = max_lag_s
        self.t0 = clock()
        self.slips = 0

    def now_s(self) -> float:
        """Model seconds now."""
        return (self.clock() - self.t0) * self.speedup

    def wall_at(self, model_s: float) -> float:
        """The wall-clock reading at which model time ``model_s`` is reached."""
        return self.t0 + model_s / self.speedup

    def anchor(self, model_s: float = 0.0, wall_s: float | None = None) -> None:
        """Make the model time ``model_s`` at wall time ``wall_s`` (default: now)."""
        wall = self.clock() if wall_s is None else wall_s
        self.t0 = wall - model_s / self.speedup

    def wait_s(self, model_s: float | None, max_wait_s: float = MAX_WAIT_S) -> float:
        """Wall seconds from now until model time ``model_s``, within [0, ``max_wait_s``];
        ``None`` or ``math.inf`` (nothing due): ``max_wait_s``."""
        if model_s is None or model_s == math.inf:
            return max_wait_s
        return min(max_wait_s, max(0.0, self.wall_at(model_s) - self.clock()))

    def keep_pace(self, due_s: float, wall_s: float) -> float:
        """Wall seconds by which an event due at model time ``due_s`` is late at wall time
        ``wall_s``. Later than ``max_lag_s``: re-anchor so that it is on time, count a slip,
        and return 0 (the jump is a slip, not lateness)."""
        late = wall_s - self.wall_at(due_s)
        if late > self.max_lag_s:
            self.anchor(due_s, wall_s)
            self.slips += 1
            return 0.0
        return late


def open_selector(fds: Iterable[int]) -> selectors.BaseSelector:
    """A selector for descriptors ``fds``: ``select()`` (microsecond timeouts) while every one
    is below ``FD_SETSIZE``, else the default selector (millisecond timeouts)."""
    fds = list(fds)
    if all(0 <= fd < FD_SETSIZE for fd in fds):
        return selectors.SelectSelector()
    return selectors.DefaultSelector()


def wait(selector: selectors.BaseSelector, timeout_s: float) -> list:
    """Wait up to ``timeout_s`` wall seconds (clamped at 0) for a registered descriptor; the
    ready ``(key, events)``. With nothing registered this is a plain sleep (POSIX select)."""
    return selector.select(max(0.0, timeout_s))


class Samples:
    """A statistic of one kind of sample (seconds, say) in a bounded ring buffer.

    Keeps the most recent ``size`` samples for the quantiles and the mean, and over every
    sample ever added: ``count``, ``max``, ``total`` and ``above`` (how many exceeded
    ``threshold``). Memory is fixed at construction.
    """

    def __init__(self, size: int = SAMPLES, threshold: float = math.inf) -> None:
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"size must be an integer >= 1; got {size!r}")
        self._ring = np.zeros(size)
        self.threshold = threshold
        self.count = 0
        self.above = 0
        self.max = -math.inf
        self.total = 0.0

    @property
    def size(self) -> int:
        return self._ring.size

    def add(self, value: float) -> None:
        self._ring[self.count % self._ring.size] = value
        self.count += 1
        self.total += value
        if value > self.max:
            self.max = value
        if value > self.threshold:
            self.above += 1

    def values(self) -> np.ndarray:
        """The samples kept (at most ``size``), oldest first."""
        n = self._ring.size
        if self.count <= n:
            return self._ring[: self.count].copy()
        i = self.count % n
        return np.concatenate((self._ring[i:], self._ring[:i]))

    def quantiles(self, scale: float = 1.0, suffix: str = "") -> dict:
        """``count`` (all samples) and ``p50``, ``p95``, ``p99``, ``mean`` (the kept ones) and
        ``max`` (all), each times ``scale`` and named with ``suffix`` (e.g. ``"_s"``); the
        values are None before the first sample."""
        keys = [k + suffix for k in ("p50", "p95", "p99", "max", "mean")]
        if self.count == 0:
            return {"count": 0, **dict.fromkeys(keys)}
        kept = self.values()
        p50, p95, p99 = np.percentile(kept, [50, 95, 99])
        vals = (p50, p95, p99, self.max, kept.mean())
        return {"count": self.count, **{k: float(v * scale) for k, v in zip(keys, vals)}}


class TickStats:
    """How a loop keeps its deadlines: per event, its lateness (start - due), the jitter of
    the interval since the previous start (| interval - ``period_s`` |, when the loop has a
    period) and the work time, each in a :class:`Samples` ring.

    Times are in whatever unit the caller uses (wall or model seconds), consistently.
    """

    def __init__(
        self, period_s: float | None = None, size: int = SAMPLES, late_threshold: float = math.inf
    ) -> None:
        self.period_s = period_s
        self.lateness = Samples(size, late_threshold)
        self.jitter = Samples(size)
        self.work = Samples(size)
        self._last_start: float | None = None

    def started(self, start: float, late: float) -> None:
        """An event started at ``start``, ``late`` after it was due."""
        self.lateness.add(late)
        if self.period_s is not None and self._last_start is not None:
            self.jitter.add(abs(start - self._last_start - self.period_s))
        self._last_start = start

    def finished(self, work: float) -> None:
        """The event's work took ``work``."""
        self.work.add(work)

    def pause(self) -> None:
        """The loop stops for a while (between runs): the next interval is not jitter."""
        self._last_start = None


def quantiles_s(x) -> dict:
    """count, p50, p95, max and mean of the finite values of ``x`` (seconds), for summaries."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"count": 0}
    p50, p95 = np.percentile(a, [50, 95])
    return {
        "count": int(a.size),
        "p50_s": float(p50),
        "p95_s": float(p95),
        "max_s": float(a.max()),
        "mean_s": float(a.mean()),
    }


def achieved_rate_hz(times_s) -> float | None:
    """Events per second over a run: (count - 1) over first-to-last; None for fewer than two."""
    t = np.asarray(times_s, dtype=float)
    if t.size < 2 or not t[-1] > t[0]:
        return None
    return float((t.size - 1) / (t[-1] - t[0]))
