"""The radio link as one sans-IO object: the ground radio, one radio per vehicle, one medium.

Owns the clock discipline and event order for the modems (``modem.py``) and the shared
channel (``channel.py``). The same object is driven by the real-time relay (``link-emu``)
and by the lockstep simulation's discrete-event scheduler, through three methods:

``receive(radio_id, data, now_s)``
    The host attached to ``radio_id`` wrote ``data`` to the radio's serial port at ``now_s``.
``poll(now_s) -> list[(radio_id, bytes)]``
    Bytes that have left each radio's UART towards its host by ``now_s`` (received air data
    and injected RADIO_STATUS frames), in radio order, radios with nothing omitted.
``next_event_s() -> float``
    The earliest model time at which something happens: a modem changes state, or a whole
    frame finishes leaving a UART towards its host. ``math.inf`` when the link is idle. A
    scheduler sleeps until then (or until it has host bytes to ``receive``) and calls
    ``poll`` at that time; calling ``poll`` more often is harmless.

Time must not go backwards: a ``now_s`` earlier than the last one is treated as the last one
(and counted in ``clock_regressions``). All latencies are computed from event times, not poll
times, so in lockstep they are exact to the clock resolution (``modem.TIME_EPS_S``).

Example
-------
>>> import numpy as np
>>> net = RadioNetwork(["gcs", "A"], RadioParams(), rng=np.random.default_rng(1))
>>> net.receive("gcs", frame_bytes, 0.0)                                # doctest: +SKIP
>>> t = net.next_event_s(); out = net.poll(t)                          # doctest: +SKIP
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Mapping, Sequence

import numpy as np

from link.radio.channel import Channel
from link.radio.modem import TIME_EPS_S, Modem
from link.radio.params import RadioParams

FIRST = object()  # sentinel: the first radio named is the hub


class RadioNetwork:
    """All radios of one link.

    Parameters
    ----------
    names
        Radio ids, ground radio first by convention (e.g. ``["gcs", "A", "B", "C"]``).
    params
        One :class:`RadioParams` for all radios, or a mapping id -> params (missing ids get
        ``RadioParams()``); e.g. to put one radio on another channel.
    rng
        The link's random generator (backoff slots, bit errors). Seed it for reproducibility.
    hub
        The radio whose packets everyone delivers and which delivers everyone's (MU-2
        destination addressing, star topology). Default: the first name. ``None``: every
        radio delivers everything it hears (broadcast mesh).
    start_s
        Model time at which the link starts (for utilisation figures).
    outages
        (start, end) model-time windows in which every packet on air is lost (``channel.py``;
        the fleet's ``[[fault]] radio_outage``).
    """

    def __init__(
        self,
        names: Sequence[str],
        params: RadioParams | Mapping[str, RadioParams] | None = None,
        *,
        rng: np.random.Generator,
        hub=FIRST,
        start_s: float = 0.0,
        outages: tuple[tuple[float, float], ...] = (),
    ) -> None:
        names = list(names)
        if not names:
            raise ValueError("RadioNetwork needs at least one radio name")
        if len(set(names)) != len(names):
            raise ValueError(f"RadioNetwork radio names must be unique, got {names}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError("RadioNetwork rng must be a numpy.random.Generator")
        if isinstance(params, Mapping):
            unknown = set(params) - set(names)
            if unknown:
                raise ValueError(f"RadioNetwork params given for unknown radios {sorted(unknown)}")
            plist = [params.get(n, RadioParams()) for n in names]
        else:
            plist = [params or RadioParams()] * len(names)
        if hub is FIRST:
            hub = names[0]
        if hub is not None and hub not in names:
            raise ValueError(f"RadioNetwork hub {hub!r} is not one of {names}")
        self.names = names
        self.hub = hub
        self._index = {n: i for i, n in enumerate(names)}
        self.channel = Channel(plist, rng, None if hub is None else self._index[hub], outages)
        self.modems = [Modem(i, n, plist[i], rng, self.channel) for i, n in enumerate(names)]
        for m in self.modems:
            m.peers = self.modems
            m.on_output = self._out_active_add
        # internal events: a heap of (time, radio index, version), stale entries skipped
        self._heap: list[tuple[float, int, int]] = []
        self._version = [0] * len(self.modems)
        self._out_active: set[int] = set()  # radios with bytes still to leave towards the host
        self.start_s = start_s
        self.now_s = start_s
        self.events = 0  # internal events processed (for the lockstep benchmark)
        self.clock_regressions = 0

    # ------------------------------------------------------------------ drive API
    def receive(self, radio_id: str, data: bytes, now_s: float) -> None:
        """Host bytes into ``radio_id``'s UART at ``now_s`` (see the module docstring)."""
        m = self.modems[self._modem_index(radio_id)]
        now_s = self._advance(now_s)
        if data:
            m.advance_uart(now_s)
            m.host_write(bytes(data), now_s)
            m.update_next(now_s)
            self._schedule(m)

    def poll(self, now_s: float) -> list[tuple[str, bytes]]:
        """Bytes out of the radios' UARTs towards their hosts by ``now_s``."""
        now_s = self._advance(now_s)
        out = []
        for i in sorted(self._out_active):
            m = self.modems[i]
            data = m.poll_out(now_s)
            if data:
                out.append((m.name, data))
            if not m.host_out.chunks:
                self._out_active.discard(i)
        return out

    def next_event_s(self) -> float:
        """Earliest model time something happens (``math.inf`` if nothing is pending)."""
        t = self._heap_top()
        for i in self._out_active:
            t = min(t, self.modems[i].out_next_s())
        return max(t, self.now_s) if t < math.inf else math.inf

    # ------------------------------------------------------------------ helpers
    def set_position(self, radio_id: str, pos_ned_m) -> None:
        """Place a radio (local NED, m) for the distance-based link budget; None = unknown."""
        self.channel.set_position(self._modem_index(radio_id), pos_ned_m)

    def host_room(self, radio_id: str) -> int:
        """Bytes ``radio_id``'s host-side queue can take now; runners stop reading at 0, so
        RTS/CTS backpressure reaches the writer (a pty writer then blocks, as on a real port)."""
        return self.modems[self._modem_index(radio_id)].host_room()

    def modem(self, radio_id: str) -> Modem:
        return self.modems[self._modem_index(radio_id)]

    def stats(self) -> dict:
        """Per-radio and channel figures at the current model time (JSON-serialisable)."""
        elapsed = self.now_s - self.start_s
        return {
            "time_s": self.now_s,
            "elapsed_s": elapsed,
            "channel": {
                "busy_s": self.channel.busy_time_s,
                "utilisation": self.channel.busy_time_s / elapsed if elapsed > 0 else 0.0,
                "transmissions": self.channel.transmissions,
                "collided_transmissions": self.channel.collided,
            },
            "radios": {m.name: m.metrics.summary(elapsed, m.queue_bytes()) for m in self.modems},
        }

    def _modem_index(self, radio_id: str) -> int:
        try:
            return self._index[radio_id]
        except KeyError:
            raise KeyError(f"unknown radio {radio_id!r}; radios are {self.names}") from None

    def _out_active_add(self, index: int) -> None:
        self._out_active.add(index)

    def _schedule(self, m: Modem) -> None:
        """(Re)file ``m``'s next internal event; older heap entries for it become stale."""
        self._version[m.index] += 1
        if m.next_s < math.inf:
            heapq.heappush(self._heap, (m.next_s, m.index, self._version[m.index]))

    def _heap_top(self) -> float:
        heap = self._heap
        while heap and heap[0][2] != self._version[heap[0][1]]:
            heapq.heappop(heap)
        return heap[0][0] if heap else math.inf

    def _advance(self, now_s: float) -> float:
        """Process every internal event due by ``now_s``, in (time, radio index) order."""
        if now_s < self.now_s:
            self.clock_regressions += 1
            now_s = self.now_s
        limit = now_s + TIME_EPS_S
        heap = self._heap
        while self._heap_top() <= limit:
            t_e, index, _ = heapq.heappop(heap)
            m = self.modems[index]
            t_e = max(t_e, self.now_s)
            self.now_s = t_e
            m.fire(t_e)
            self._schedule(m)
            self.events += 1
        self.now_s = now_s
        return now_s
