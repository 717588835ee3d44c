"""Real-time runner: one ``VehicleBatch``, one MAVLink endpoint and one transport per vehicle.

This is the thin IO shell around the sans-IO cores (DESIGN "Sans-IO cores, thin runners"):

- the loop ticks the vehicle batch at its loop rate on ``time.monotonic()`` x ``speedup``
  (``link.loop.SpeedupClock``): tick k is due at ``t0 + k dt / speedup``; until then the
  runner waits (``link.loop.wait``) on every transport, feeding the bytes that arrive to their
  vehicle's endpoint;
- after each tick every endpoint is polled and what it returns is written to its transport;
- it measures (``link.loop.TickStats``, wall seconds) the loop-period jitter (|actual -
  nominal| tick-to-tick interval), how late each tick started, and how long the work took.

On a ``udpin:`` transport the runner binds its peer (``link/peer_binding.py``): telemetry goes
to the first address whose datagram carried a valid HEARTBEAT from the ground station's sysid
(255), not to whoever sent last; datagrams from any other address are then counted
(``peer_binding`` in the summary: ``foreign_frames_by_type["datagram"]``) and dropped unread.
Datagrams that arrive before any ground heartbeat are served (there is nothing to tell them
from yet) but answered nowhere. The binding moves to a new address only after the bound one
has been silent for ``link.peer_binding.REBIND_AFTER_S`` (a restarted station).

If the process falls more than ``max_lag_s`` behind (suspended, overloaded, or a speedup the
CPU cannot keep), the clock is re-anchored instead of bursting to catch up, and the slip is
counted: real time is then not being kept, and the statistics say so.
"""

from __future__ import annotations

import selectors
import time
from dataclasses import dataclass

from firmware_model.world.truth_report import TruthReport
from link.loop import MAX_WAIT_S, SpeedupClock, TickStats, open_selector, wait
from link.peer_binding import PeerBinding
from link.validate import Check

# What one wait's serve reads from a transport, at most: bytes arriving faster than they can be
# parsed (a flood, a babbling peer) wait in the kernel buffer instead of delaying the ticks.
READ_BYTES_PER_SERVE = 4096  # a stream read (pty, serial): ~1.5 ms of parsing
# A datagram from the ground is one station turn's frames for this vehicle (a few MAVLink frames
# of at most 280 B each, signed), or a radio's delivery of at most its UART out buffer (1024 B,
# link-emu): a larger one is not from the station, and is dropped before parsing (and counted).
MAX_DATAGRAM_BYTES = 2048


@dataclass(frozen=True)
class RunnerParams:
    """Real-time loop settings."""

    speedup: float = 1.0  # sim seconds per wall second
    max_lag_s: float = 0.25  # assumed: beyond this lag the schedule is re-anchored (a slip)

    def __post_init__(self) -> None:
        Check(self).positive("speedup", "max_lag_s")


class RealtimeRunner:
    """Drive ``batch`` and its ``endpoints`` over ``transports`` in real time.

    Parameters
    ----------
    batch : firmware_model.vehicle.VehicleBatch
    endpoints : list of firmware_model.firmware.endpoint.VehicleEndpoint
        One per transport (usually one per vehicle of the fleet).
    transports : list of link.transports.Transport
    params : RunnerParams
    clock : callable
        Wall clock in seconds (default ``time.monotonic``).
    """

    def __init__(
        self,
        batch,
        endpoints,
        transports,
        params: RunnerParams | None = None,
        clock=time.monotonic,
        truth=None,
        truth_rate_hz: float = 10.0,
        truth_networks=None,
    ) -> None:
        if len(endpoints) != len(transports):
            raise ValueError(
                f"need one transport per endpoint; got {len(endpoints)} endpoints, "
                f"{len(transports)} transports"
            )
        if not endpoints:
            raise ValueError("need at least one endpoint")
        self.batch = batch
        self.endpoints = list(endpoints)
        self.transports = list(transports)
        self.params = params or RunnerParams()
        self.clock = clock
        self.period_wall_s = batch.dt_s / self.params.speedup
        self.selector = open_selector(t.fileno() for t in self.transports)
        for ep, tr in zip(self.endpoints, self.transports):
            self.selector.register(tr.fileno(), selectors.EVENT_READ, (ep, tr))
        # udpin: the peer is bound to the ground station's first heartbeat (module docstring)
        self.bindings = {
            id(tr): PeerBinding() for tr in self.transports if getattr(tr, "scheme", None) == "udpin"
        }
        for tr in self.transports:
            if id(tr) in self.bindings:
                tr.follow_sender = False
        self.model_clock = SpeedupClock(self.params.speedup, clock, max_lag_s=self.params.max_lag_s)
        self._stop = False
        # the truth side channel (firmware_model/world/truth_report.py): never the radio
        self.truth = truth
        # truth_networks: each vehicle's MAVLink network index (the station's; None: all 0)
        self.truth_report = (
            TruthReport([ep.sysid for ep in self.endpoints], truth_networks) if truth is not None else None
        )
        self.truth_every = max(1, round(1.0 / (truth_rate_hz * batch.dt_s)))
        self.ticks = 0
        self.rx_bytes = 0
        self.oversize_datagrams = 0  # larger than MAX_DATAGRAM_BYTES: dropped unparsed
        self.tx_bytes = 0
        self.wall_elapsed_s = 0.0
        # wall seconds; a tick that starts more than one period late is an overrun
        self.timing = TickStats(period_s=self.period_wall_s, late_threshold=self.period_wall_s)
        # cold start (a tick that first runs a numba kernel compiles it, and is late by that):
        # the first tick's lateness, and the largest over the first
        # simulated second (ticks that first run a kernel: a GPS fix, an accelerometer sample),
        # wall seconds, taken before a slip's re-anchoring could report them as on time
        self.first_tick_lateness_s: float | None = None
        self.startup_max_lateness_s: float | None = None

    @property
    def overruns(self) -> int:
        """Ticks that started more than one period late (a slip's tick is not one)."""
        return self.timing.lateness.above

    @property
    def slips(self) -> int:
        """Times the clock was re-anchored (the loop fell more than ``max_lag_s`` behind)."""
        return self.model_clock.slips

    def stop(self) -> None:
        """Ask the loop to return after the current tick (safe from a signal handler)."""
        self._stop = True

    # -- IO -----------------------------------------------------------------------------------
    def _serve(self, timeout_s: float) -> None:
        events = wait(self.selector, timeout_s)
        now_s = self.batch.time_s
        for key, _mask in events:
            ep, tr = key.data
            datagram = getattr(tr, "datagram", False)
            data = tr.read(0.0) if datagram else tr.read(0.0, READ_BYTES_PER_SERVE)
            if datagram and len(data) > MAX_DATAGRAM_BYTES:
                self.oversize_datagrams += 1
                continue
            if data:
                self.rx_bytes += len(data)
                binding = self.bindings.get(id(tr))
                if binding is None:
                    ep.receive(data, now_s)
                else:
                    self._receive_bound(ep, tr, binding, data, now_s)

    @staticmethod
    def _receive_bound(ep, tr, binding: PeerBinding, data: bytes, now_s: float) -> None:
        """A udpin datagram: dropped if it is not from the bound peer, else served; a ground
        heartbeat in it binds its sender when the binding is free."""
        src = tr.last_source
        if binding.source is not None and src != binding.source and not binding.free(now_s):
            binding.offer(src, "datagram", False, now_s)  # counted as foreign
            return
        before = ep.ground_heartbeats
        ep.receive(data, now_s)
        heartbeat = ep.ground_heartbeats > before
        if src == binding.source or heartbeat or binding.source is None:
            binding.offer(src, "datagram", heartbeat, now_s)  # accept, (re)bind, or count as unbound
        tr.peer = binding.source

    def _send(self) -> None:
        now_s = self.batch.time_s
        for ep, tr in zip(self.endpoints, self.transports):
            out = ep.poll(now_s)
            if out:
                self.tx_bytes += len(out)
                tr.write(out)
            elif tr.pending_bytes:
                tr.flush_pending()

    # -- the loop ------------------------------------------------------------------------------
    def run(self, duration_s: float | None = None, start_wall_s: float | None = None) -> dict:
        """Run until :meth:`stop` (or ``duration_s`` of simulated time); return :meth:`summary`.

        ``start_wall_s``: the wall-clock time (this runner's ``clock``) at which simulated time
        0 is, shared with other processes on the same machine (``time.monotonic`` is
        system-wide): the bench gives the station and the vehicles one epoch, so their clocks
        agree as the lockstep's do. It waits for it first. None: now.
        """
        clock = self.clock
        mc = self.model_clock
        dt = self.batch.dt_s
        end_ticks = None if duration_s is None else self.ticks + int(round(duration_s / dt))
        if start_wall_s is not None:
            while not self._stop and clock() < start_wall_s:
                time.sleep(min(start_wall_s - clock(), MAX_WAIT_S))
        t_begin = clock() if start_wall_s is None else start_wall_s
        mc.anchor(0.0, t_begin)  # model seconds since this run began
        self.timing.pause()
        k = 0  # ticks this run
        self._send()  # first heartbeat at once, before the first tick
        while not self._stop and (end_ticks is None or self.ticks < end_ticks):
            due_s = (k + 1) * dt
            while True:
                timeout = mc.wall_at(due_s) - clock()
                if timeout <= 0:
                    self._serve(0.0)
                    break
                self._serve(min(timeout, MAX_WAIT_S))
                if self._stop:
                    break
            if self._stop:
                break
            start = clock()
            raw_late = start - mc.wall_at(due_s)
            if self.first_tick_lateness_s is None:
                self.first_tick_lateness_s = raw_late
            if due_s <= 1.0:
                self.startup_max_lateness_s = max(raw_late, self.startup_max_lateness_s or raw_late)
            late = mc.keep_pace(due_s, start)  # 0 after a slip: this tick is "on time"
            self.timing.started(start, max(late, 0.0))
            self.batch.tick()
            self.ticks += 1
            k += 1
            self._send()
            if self.truth is not None and self.ticks % self.truth_every == 0:
                self.truth.write(self.truth_report.frames(self.batch, self.endpoints))
            self.timing.finished(clock() - start)
        self.wall_elapsed_s += clock() - t_begin
        return self.summary()

    def summary(self) -> dict:
        """Timing statistics of the ticks and the endpoints' counters, as plain data.

        ``period_jitter_ms``, ``lateness_ms``, ``work_ms``: ``count``, ``p50``, ``p95``, ``p99``,
        ``mean`` (the most recent ``link.loop.SAMPLES`` ticks) and ``max`` (all), wall ms;
        ``busy``: the fraction of the wall time spent in tick work.
        """
        t = self.timing
        return {
            "vehicles": len(self.endpoints),
            "ticks": self.ticks,
            "sim_time_s": float(self.batch.time_s),
            "wall_time_s": float(self.wall_elapsed_s),
            "speedup": self.params.speedup,
            "period_wall_ms": self.period_wall_s * 1e3,
            "period_jitter_ms": t.jitter.quantiles(scale=1e3),
            "lateness_ms": t.lateness.quantiles(scale=1e3),
            "work_ms": t.work.quantiles(scale=1e3),
            "busy": t.work.total / self.wall_elapsed_s if self.wall_elapsed_s > 0 else 0.0,
            "overruns": self.overruns,
            "slips": self.slips,
            "first_tick_lateness_ms": None
            if self.first_tick_lateness_s is None
            else self.first_tick_lateness_s * 1e3,
            "startup_max_lateness_ms": None
            if self.startup_max_lateness_s is None
            else self.startup_max_lateness_s * 1e3,
            "rx_bytes": self.rx_bytes,
            "oversize_datagrams": self.oversize_datagrams,
            "tx_bytes": self.tx_bytes,
            "counters": [dict(ep.counters, sysid=ep.sysid) for ep in self.endpoints],
            # onboard guidance (firmware/onboard.py): each vehicle's own counters, None if it has none
            "onboard": [None if ep.onboard is None else ep.onboard.summary() for ep in self.endpoints],
            "peer_binding": [
                dict(self.bindings[id(tr)].summary(), sysid=ep.sysid)
                for ep, tr in zip(self.endpoints, self.transports)
                if id(tr) in self.bindings
            ],
        }

    def close(self) -> None:
        """Unregister and close every transport (idempotent)."""
        if self.truth is not None:
            self.truth.close()
        for tr in self.transports:
            try:
                self.selector.unregister(tr.fileno())
            except (KeyError, ValueError, OSError):
                pass
            tr.close()
        self.selector.close()
