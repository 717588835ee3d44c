"""The real-time runner: real transports on one side, a sans-IO link model on the other.

Owns the file descriptors, nothing else; the clock, the selector and the lateness statistics
are ``link/loop.py``'s. Model time is ``(time.monotonic() - t0) * speedup``, never
re-anchored: the model processes a late event late, and the lag is measured. Each turn waits
on every transport (``link.loop.wait``) until the model's ``next_event_s()`` or incoming
bytes, hands the bytes to ``model.receive``, and writes what ``model.poll`` returns.

A radio whose host-side queue is full (``host_room == 0``: CTS held off) is not read, so a
pty writer blocks exactly as it would on a real serial port with RTS/CTS; UDP writers cannot
be held off (their datagrams would only be lost unseen in the kernel), so UDP is always read
and the excess is counted as ``host_overflow``. With ``output_backpressure`` (the ideal link,
which has no rate of its own) inputs are also not read while an output transport holds
unsent bytes, so a plain pty pair is lossless end to end.

Every endpoint has one peer. A UDP server endpoint (``udpin``) that replied to whoever sent
last would hand the return path to any local process that sends it one datagram, empty or
not; so the relay binds each such endpoint to its first sender (``UdpInTransport.bind_first_valid``),
never moves it, and counts the datagrams of other senders (:meth:`Relay.stats` ``foreign_datagrams``), with a warning line through ``warn`` at
most every ``WARN_EVERY_S`` wall seconds per endpoint. The first sender must send a valid
MAVLink frame or an empty datagram (how a UDP client that has nothing to say yet announces
itself: ``udpout`` peers and the tests' MAVLink peers do): junk binds nothing. Either way the
binding is trust on first use, like any UDP port without keys: a process that speaks before
the real peer wins it (an attacker's empty datagram did, before the bench's vehicles spoke:
no vehicle ever reported). So whoever started the peers names them instead
(``UdpInTransport.bind_to``; the bench on link-emu's start line, ``start T NAME=udp:H:P``).
"""

from __future__ import annotations

import json
import math
import select
import selectors
import sys
import time
from collections.abc import Callable, Mapping

from link.loop import MAX_WAIT_S, Samples, SpeedupClock, open_selector, wait
from link.transports import Transport
from link.wire import holds_valid_frame

LATE_S = 0.005  # wall seconds: an event handled later than this counts as late
OUTPUT_PAUSE_BYTES = 16384  # with output_backpressure: stop reading while an output holds more
WARN_EVERY_S = 5.0  # wall seconds between two foreign-sender warnings of one endpoint


def announces_or_holds_frame(data: bytes) -> bool:
    """May ``data``, a first datagram, bind an endpoint: empty (an announcement) or a valid frame."""
    return not data or holds_valid_frame(data)


class Relay:
    """Relays bytes between ``transports`` (name -> Transport) through ``model``."""

    def __init__(
        self,
        transports: Mapping[str, Transport],
        model,
        speedup: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
        output_backpressure: bool = False,
        warn: Callable[[str], None] | None = None,
    ) -> None:
        self.transports = dict(transports)
        self.warn = warn
        for t in self.transports.values():  # one peer per endpoint (the module docstring)
            if hasattr(t, "bind_first_valid") and t.peer is None:
                t.bind_first_valid(announces_or_holds_frame)
        self._warned: dict[str, tuple[int, float]] = {}  # name -> (foreign count warned, wall time)
        self.model = model
        self.model_clock = SpeedupClock(speedup, clock)
        self.speedup = self.model_clock.speedup
        self.clock = clock
        self.stop_requested = False
        self.turns = 0
        self.output_backpressure = output_backpressure
        self._sel = open_selector(t.fileno() for t in self.transports.values())
        self._registered: dict[str, int] = {}  # name -> selector event mask
        # lateness of each model event after it was due, model seconds (the relay's health)
        self.lag = Samples(threshold=LATE_S * self.speedup)
        self.dropped_before_start = 0  # bytes the endpoints held at the start (drain_before_start)

    def drain_before_start(self) -> int:
        """Discard what the endpoints received before the start: the radios were off then. A
        peer that talks before the start (an ArduPlane SITL streams from its boot, through the
        bring-up on its side channel) would otherwise have the radio carry minutes of stale
        frames at 4800 bps once it starts. An endpoint bound on first use binds to its first
        valid sender here, as it would on the first read. Returns the bytes dropped."""
        n = 0
        for t in self.transports.values():
            # read while the descriptor is readable: a read may return nothing for a datagram
            # it refused (a foreign or unbound sender) with more behind it
            # (bounded: a stream whose peer is gone stays readable with nothing to read)
            for _ in range(100_000):
                if not select.select([t.fileno()], [], [], 0.0)[0]:
                    break
                data = t.read(0.0)
                n += len(data)
                if not data and not t.datagram:
                    break
        self.dropped_before_start += n
        return n

    def drain_until(self, start_s: float, clock=time.monotonic) -> int:
        """:meth:`drain_before_start` until the monotonic instant ``start_s``, waking for each
        datagram, and not after it: what a peer sends at or after the start is relayed (a
        drain after the sleep dropped the first frames of peers that started on time, and any
        frame sent once a start already past was read). A start already past drains nothing.
        Returns the bytes dropped."""
        n = 0
        fds = [t.fileno() for t in self.transports.values()]
        while (left := start_s - clock()) > 0:
            if select.select(fds, [], [], left)[0] and clock() < start_s:
                got = self.drain_before_start()
                n += got
                if not got:  # readable with nothing to read (a stream whose peer is gone)
                    time.sleep(min(0.01, max(0.0, start_s - clock())))
        return n

    def model_now_s(self) -> float:
        return self.model_clock.now_s()

    def _update_registrations(self) -> None:
        """Read a transport unless its radio holds CTS off (or, with ``output_backpressure``,
        some output is backed up); watch for writability while it holds unsent bytes."""
        backed_up = self.output_backpressure and any(
            t.pending_bytes > OUTPUT_PAUSE_BYTES for t in self.transports.values()
        )
        for name, t in self.transports.items():
            read = t.datagram or (self.model.host_room(name) > 0 and not backed_up)
            mask = (selectors.EVENT_READ if read else 0) | (selectors.EVENT_WRITE if t.pending_bytes else 0)
            old = self._registered.get(name, 0)
            if mask == old:
                continue
            if not mask:
                self._sel.unregister(t.fileno())
                del self._registered[name]
            elif not old:
                self._sel.register(t.fileno(), mask, name)
                self._registered[name] = mask
            else:
                self._sel.modify(t.fileno(), mask, name)
                self._registered[name] = mask

    def turn(self, max_wait_s: float = MAX_WAIT_S) -> None:
        """One wait-read-model-write cycle."""
        self.turns += 1
        self._update_registrations()
        nxt = self.model.next_event_s()
        ready = wait(self._sel, self.model_clock.wait_s(nxt, max_wait_s))
        now = self.model_now_s()
        if nxt <= now:
            self.lag.add(now - nxt)
        for key, events in ready:
            name = key.data
            t = self.transports[name]
            if not events & selectors.EVENT_READ:
                continue
            room = self.model.host_room(name)
            if room <= 0 and not t.datagram:
                continue
            data = t.read(0.0, max_bytes=max(room, 1))
            if data:
                self.model.receive(name, data, now)
            elif getattr(t, "foreign_datagrams", 0):
                self._warn_foreign(name, t)
        for name, data in self.model.poll(now):
            self.transports[name].write(data)
        for t in self.transports.values():
            if t.pending_bytes:
                t.flush_pending()

    def run(
        self,
        duration_s: float | None = None,
        stats_every_s: float = 0.0,
        on_stats: Callable[[dict], None] | None = None,
    ) -> None:
        """Relay until :attr:`stop_requested` or ``duration_s`` wall seconds."""
        t_end = None if duration_s is None else self.clock() + duration_s
        next_stats = self.clock() + stats_every_s if stats_every_s > 0 else math.inf
        while not self.stop_requested:
            wall = self.clock()
            if t_end is not None and wall >= t_end:
                break
            limit = min(MAX_WAIT_S, next_stats - wall, math.inf if t_end is None else t_end - wall)
            self.turn(max(0.0, limit))
            if self.clock() >= next_stats and on_stats:
                on_stats(dict(self.model.stats(), relay=self.stats()))
                next_stats += stats_every_s

    def _warn_foreign(self, name: str, t) -> None:
        warned, at = self._warned.get(name, (0, -math.inf))
        wall = self.clock()
        if t.foreign_datagrams > warned and wall - at >= WARN_EVERY_S:
            self._warned[name] = (t.foreign_datagrams, wall)
            if self.warn is not None:
                src = t.last_foreign
                self.warn(
                    f"endpoint {name}: {t.foreign_datagrams - warned} datagram(s) from a foreign sender"
                    f" ({src[0]}:{src[1]}) dropped; bound to {t.peer[0]}:{t.peer[1]}"
                    f" ({t.foreign_datagrams} in all)"
                )

    def stats(self) -> dict:
        """The relay's own health: ``turns`` taken; ``max_lag_s``, the worst lateness of a model
        event (model seconds, 0 before the first); ``late_events``, those handled more than
        ``LATE_S`` wall seconds late; ``lag_s``, the lateness quantiles (model seconds)."""
        return {
            "turns": self.turns,
            "dropped_before_start_bytes": self.dropped_before_start,
            "max_lag_s": max(0.0, self.lag.max),
            "late_events": self.lag.above,
            "speedup": self.speedup,
            "lag_s": self.lag.quantiles(suffix="_s"),
            "foreign_datagrams": {
                n: t.foreign_datagrams for n, t in self.transports.items() if hasattr(t, "foreign_datagrams")
            },
            "unbound_datagrams": {
                n: t.unbound_datagrams for n, t in self.transports.items() if hasattr(t, "unbound_datagrams")
            },
        }

    def close(self) -> None:
        self._sel.close()
        for t in self.transports.values():
            t.close()


def print_endpoints(transports: dict, as_json: bool) -> None:
    """Every endpoint a runner made, one ``NAME ENDPOINT`` line each (or one JSON object), flushed."""
    if as_json:
        print(json.dumps({"endpoints": {n: t.endpoint for n, t in transports.items()}}))
    else:
        for n, t in transports.items():
            print(f"{n} {t.endpoint}")
    sys.stdout.flush()
