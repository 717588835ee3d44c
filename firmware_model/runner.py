"""Real-time runner: one ``VehicleBatch``, one MAVLink endpoint and one transport per vehicle.

This is the thin IO shell around the sans-IO cores (DESIGN "Sans-IO cores, thin runners"):

- the loop ticks the fleet at its loop rate on ``time.monotonic()`` x ``speedup``: tick k is
  due at ``t0 + k dt / speedup``; until then the runner waits in a selector on every
  transport, feeding the bytes that arrive to their vehicle's endpoint;
- after each tick every endpoint is polled and what it returns is written to its transport;
- it measures the loop-period jitter (|actual - nominal| tick-to-tick interval), how late each
  tick started, and how long the work took.

If the process falls more than ``max_lag_s`` behind (suspended, overloaded, or a speedup the
CPU cannot keep), the schedule is re-anchored instead of bursting to catch up, and the slip
is counted: real time is then not being kept, and the statistics say so.

The selector is ``select()``-based while every descriptor fits in an fd_set, because its timeout
has microsecond resolution; ``epoll``'s millisecond timeout would add up to 1 ms of wake-up
jitter on its own.
"""

from __future__ import annotations

import selectors
import time
from dataclasses import dataclass

import numpy as np

SAMPLES = 1 << 16  # ring of recent ticks kept for the statistics (~11 min at 100 Hz)
FD_SETSIZE = 1024


@dataclass(frozen=True)
class RunnerParams:
    """Real-time loop settings."""

    speedup: float = 1.0  # sim seconds per wall second
    max_lag_s: float = 0.25  # assumed: beyond this lag the schedule is re-anchored (a slip)

    def __post_init__(self) -> None:
        if not (isinstance(self.speedup, (int, float)) and np.isfinite(self.speedup) and self.speedup > 0):
            raise ValueError(f"speedup must be a finite number > 0; got {self.speedup!r}")
        if not (np.isfinite(self.max_lag_s) and self.max_lag_s > 0):
            raise ValueError(f"max_lag_s must be > 0; got {self.max_lag_s!r}")


class _Ring:
    def __init__(self, size: int = SAMPLES) -> None:
        self.a = np.zeros(size)
        self.n = 0

    def add(self, v: float) -> None:
        self.a[self.n % self.a.size] = v
        self.n += 1

    def values(self) -> np.ndarray:
        return self.a[: min(self.n, self.a.size)]


def _quantiles_ms(x: np.ndarray) -> dict[str, float]:
    if x.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    p50, p99 = np.percentile(x, [50, 99])
    return {"p50": float(p50 * 1e3), "p99": float(p99 * 1e3), "max": float(x.max() * 1e3)}


class RealtimeRunner:
    """Drive ``fleet`` and its ``endpoints`` over ``transports`` in real time.

    Parameters
    ----------
    fleet : firmware_model.vehicle.VehicleBatch
    endpoints : list of firmware_model.endpoint.VehicleEndpoint
        One per transport (usually one per vehicle of the fleet).
    transports : list of link.transports.Transport
    params : RunnerParams
    clock : callable
        Wall clock in seconds (default ``time.monotonic``).
    """

    def __init__(self, fleet, endpoints, transports, params: RunnerParams | None = None,
                 clock=time.monotonic) -> None:
        if len(endpoints) != len(transports):
            raise ValueError(f"need one transport per endpoint; got {len(endpoints)} endpoints, "
                             f"{len(transports)} transports")
        if not endpoints:
            raise ValueError("need at least one endpoint")
        self.fleet = fleet
        self.endpoints = list(endpoints)
        self.transports = list(transports)
        self.params = params or RunnerParams()
        self.clock = clock
        self.period_wall_s = fleet.dt_s / self.params.speedup
        fds = [t.fileno() for t in self.transports]
        self.selector = (selectors.SelectSelector() if max(fds) < FD_SETSIZE
                         else selectors.DefaultSelector())
        for ep, tr in zip(self.endpoints, self.transports):
            self.selector.register(tr.fileno(), selectors.EVENT_READ, (ep, tr))
        self._stop = False
        self.ticks = 0
        self.slips = 0
        self.overruns = 0  # ticks that started more than one period late
        self.rx_bytes = 0
        self.tx_bytes = 0
        self.wall_elapsed_s = 0.0
        self._starts = _Ring()
        self._lateness = _Ring()
        self._work = _Ring()

    def stop(self) -> None:
        """Ask the loop to return after the current tick (safe from a signal handler)."""
        self._stop = True

    # -- IO -----------------------------------------------------------------------------------
    def _serve(self, timeout_s: float) -> None:
        events = self.selector.select(timeout_s)
        now_s = self.fleet.time_s
        for key, _mask in events:
            ep, tr = key.data
            data = tr.read(0.0)
            if data:
                self.rx_bytes += len(data)
                ep.receive(data, now_s)

    def _send(self) -> None:
        now_s = self.fleet.time_s
        for ep, tr in zip(self.endpoints, self.transports):
            out = ep.poll(now_s)
            if out:
                self.tx_bytes += len(out)
                tr.write(out)
            elif tr.pending_bytes:
                tr.flush_pending()

    # -- the loop ------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> dict:
        """Run until :meth:`stop` (or ``duration_s`` of simulated time); return :meth:`summary`."""
        clock = self.clock
        period = self.period_wall_s
        end_ticks = None if duration_s is None else self.ticks + int(round(duration_s / self.fleet.dt_s))
        t_begin = clock()
        anchor = t_begin
        k = 0  # ticks since the anchor
        self._send()  # first heartbeat at once, before the first tick
        while not self._stop and (end_ticks is None or self.ticks < end_ticks):
            due = anchor + (k + 1) * period
            while True:
                timeout = due - clock()
                if timeout <= 0:
                    self._serve(0.0)
                    break
                self._serve(timeout)
                if self._stop:
                    break
            if self._stop:
                break
            start = clock()
            late = start - due
            if late > self.params.max_lag_s:
                self.slips += 1
                anchor = start - (k + 1) * period  # re-anchor: this tick is "on time"
                late = 0.0
            elif late > period:
                self.overruns += 1
            self._starts.add(start)
            self._lateness.add(late)
            self.fleet.tick()
            self.ticks += 1
            k += 1
            self._send()
            self._work.add(clock() - start)
        self.wall_elapsed_s += clock() - t_begin
        return self.summary()

    def summary(self) -> dict:
        """Timing statistics of the recent ticks and the endpoints' counters, as plain data."""
        starts = self._starts.values()
        if self._starts.n > self._starts.a.size:  # ring wrapped: order by time
            starts = np.sort(starts)
        periods = np.diff(starts)
        jitter = np.abs(periods - self.period_wall_s)
        return {
            "vehicles": len(self.endpoints),
            "ticks": self.ticks,
            "sim_time_s": float(self.fleet.time_s),
            "wall_time_s": float(self.wall_elapsed_s),
            "speedup": self.params.speedup,
            "period_wall_ms": self.period_wall_s * 1e3,
            "period_jitter_ms": _quantiles_ms(jitter),
            "lateness_ms": _quantiles_ms(np.maximum(self._lateness.values(), 0.0)),
            "work_ms": _quantiles_ms(self._work.values()),
            "overruns": self.overruns,
            "slips": self.slips,
            "rx_bytes": self.rx_bytes,
            "tx_bytes": self.tx_bytes,
            "counters": [dict(ep.counters, sysid=ep.sysid) for ep in self.endpoints],
        }

    def close(self) -> None:
        """Unregister and close every transport (idempotent)."""
        for tr in self.transports:
            try:
                self.selector.unregister(tr.fileno())
            except (KeyError, ValueError, OSError):
                pass
            tr.close()
        self.selector.close()
