"""One MU-2-429 modem: its channel access state machine, composed with its host UART and packetiser.

The paper's link is 429 MHz, 4800 bps 2FSK MU-2 radios, half duplex, one channel shared by the
ground and every vehicle. This module owns one radio box; the shared medium is ``channel.py``
and the clock and event ordering are ``network.py``'s. Sans-IO: times are passed in, randomness
comes from the injected ``numpy.random.Generator``. The parts of the box:

- the host UART both ways (``host_uart.py``): the host-side queue, RTS/CTS and the modem
  buffer in; received packets out at the UART rate, with the reassembly of split frames;
- the frame-aware packetiser (``packetiser.py``): when the buffer holds a packet to send, and
  what one packet carries;
- here, :class:`Modem`: channel access, the packet's air time, reception and RADIO_STATUS.

Channel access. Listen ``carrier_sense_s`` before keying up; busy -> random backoff of
1..``backoff_max_slots`` slots; after its own packet, with more queued, a random backoff too
(``post_tx_backoff``). Each packet is followed by ``turnaround_s`` during which the radio is
deaf. With ``tx_limit_s`` set, a burst longer than that is followed by ``tx_pause_s`` of
silence (ARIB STD-T67, unconfirmed numbers).

Status. After each HEARTBEAT from its host the modem writes a RADIO_STATUS frame back to the
host (``radio_status.py``), as SiK does; it never goes on air.

Radio state machine, a table of data (``TRANSITIONS``, run by ``link.state_table.StateMachine``;
an illegal transition raises :class:`RadioStateError`)::

    IDLE --data_ready--> CS --clear--> TX --sent--> TURNAROUND --done--> IDLE
                         CS --busy--> BACKOFF --expired--> CS
                                     TURNAROUND --more--> BACKOFF   (post-TX backoff, more queued)
                         CS --hold--> HOLD --expired--> CS      (ARIB transmit-time limit)
                         CS --empty--> IDLE                     (nothing formable after all)
"""

from __future__ import annotations

import functools
from enum import Enum

import numpy as np

from link.radio import analytic
from link.radio.channel import Channel, Transmission
from link.radio.host_uart import COUNT_EPS, INF, TIME_EPS_S, HostInput, HostOutput, OutChunk
from link.radio.metrics import RadioMetrics
from link.radio.packetiser import FrameMark, Packetiser
from link.radio.params import RadioParams
from link.radio.radio_status import RadioStatus, RadioStatusEncoder
from link.state_table import StateMachine

__all__ = [
    "COUNT_EPS",
    "INF",
    "TIME_EPS_S",
    "TRANSITIONS",
    "FrameMark",
    "Modem",
    "OutChunk",
    "RadioState",
    "RadioStateError",
]


class RadioState(str, Enum):
    IDLE = "IDLE"
    CS = "CS"  # listening before talking
    BACKOFF = "BACKOFF"
    TX = "TX"  # carrier on
    TURNAROUND = "TURNAROUND"  # TX -> RX switch, deaf
    HOLD = "HOLD"  # silent after the ARIB transmit-time limit


TRANSITIONS: dict[tuple[RadioState, str], RadioState] = {
    (RadioState.IDLE, "data_ready"): RadioState.CS,
    (RadioState.CS, "clear"): RadioState.TX,
    (RadioState.CS, "busy"): RadioState.BACKOFF,
    (RadioState.CS, "hold"): RadioState.HOLD,
    (RadioState.CS, "empty"): RadioState.IDLE,
    (RadioState.BACKOFF, "expired"): RadioState.CS,
    (RadioState.HOLD, "expired"): RadioState.CS,
    (RadioState.TX, "sent"): RadioState.TURNAROUND,
    (RadioState.TURNAROUND, "done"): RadioState.IDLE,
    (RadioState.TURNAROUND, "more"): RadioState.BACKOFF,  # post-TX backoff, more queued
}


class RadioStateError(RuntimeError):
    """An event the radio state machine has no transition for."""


def _illegal(radio: str, state: RadioState, event: str) -> str:
    return f"radio {radio}: no transition from {state.value} on {event!r}"


class Modem:
    """One radio: its UARTs and packetiser (composed), and its CSMA state machine."""

    def __init__(
        self, index: int, name: str, params: RadioParams, rng: np.random.Generator, channel: Channel
    ) -> None:
        self.index = index
        self.name = name
        self.p = params
        self.rng = rng
        self.channel = channel
        self.metrics = RadioMetrics()
        self.peers: list[Modem] = []  # all modems, set by the network
        self._bt = params.uart_byte_s
        self.host_in = HostInput(params, self.metrics)  # host -> modem
        self.packetiser = Packetiser(index, params, self.host_in)
        self.host_out = HostOutput(params, self.metrics)  # modem -> host
        # state machine: no history kept (a transition per packet; the metrics count what matters)
        self._radio = StateMachine(
            TRANSITIONS,
            RadioState.IDLE,
            error=RadioStateError,
            message=functools.partial(_illegal, name),
            history_keep=0,
        )
        self.timer_s = INF
        self._cs_start_s = 0.0
        self._tx: Transmission | None = None
        self._burst_start_s = -INF
        self._last_deaf_end_s = -INF
        self.next_s = INF  # cached time of this modem's next internal event
        self.spin_guards = 0  # times update_next had to step past a stuck instant (a bug if > 0)
        self.on_output = None  # callback(index) when bytes are queued towards the host
        # link health, for RADIO_STATUS
        self._status = RadioStatusEncoder()
        self.avg_rssi = 0
        self._last_peer: int | None = None

    # =================================================================== host -> modem
    def host_write(self, data: bytes, t: float) -> None:
        """The host wrote ``data`` to its serial port at ``t``."""
        self.host_in.write(data, t)

    def host_room(self) -> int:
        """Bytes the host-side queue can still take (runners stop reading when 0)."""
        return self.host_in.room()

    @property
    def cts(self) -> bool:
        return self.host_in.cts

    def queue_bytes(self) -> int:
        """Host bytes waiting for air: host queue + modem buffer."""
        return len(self.host_in.backlog) + len(self.host_in.buf)

    def advance_uart(self, t: float) -> None:
        """Move the bytes that have crossed the host UART by ``t`` into the modem buffer."""
        if self.host_in.advance(t):
            self.packetiser.units = None

    # =================================================================== state machine
    @property
    def state(self) -> RadioState:
        return self._radio.state

    def _go(self, event: str, t: float, timer_s: float = INF) -> None:
        """Take the transition ``event`` at ``t``; the new state's timer runs out at ``timer_s``."""
        self._radio.fire(event, t)
        self.timer_s = timer_s

    def fire(self, t: float) -> None:
        """Handle this modem's event due at ``t`` (its ``next_s``)."""
        self.advance_uart(t)
        st = self.state
        if st is RadioState.IDLE:
            self._try_start(t)
        elif st is RadioState.CS:
            self._end_carrier_sense(t)
        elif st is RadioState.BACKOFF:
            self._go("expired", t, t + self.p.carrier_sense_s)
            self._cs_start_s = t
        elif st is RadioState.HOLD:
            self._go("expired", t, t + self.p.carrier_sense_s)
            self._cs_start_s = t
        elif st is RadioState.TX:
            self._end_tx(t)
        elif st is RadioState.TURNAROUND:
            if self.p.post_tx_backoff and self.packetiser.ready(t):
                self._go("more", t, t + self._backoff_s())
            else:
                self._go("done", t)
                self._try_start(t)
        self.update_next(t, after_fire=True)

    def _try_start(self, t: float) -> None:
        if self.packetiser.ready(t):
            self._go("data_ready", t, t + self.p.carrier_sense_s)
            self._cs_start_s = t

    def _end_carrier_sense(self, t: float) -> None:
        p = self.p
        if self.channel.busy(self.index, self._cs_start_s, t):
            self.metrics.busy_senses += 1
            self.metrics.backoffs += 1
            self._go("busy", t, t + self._backoff_s())
            return
        if p.tx_limit_s:
            if t - self._last_deaf_end_s >= p.tx_pause_s - p.turnaround_s:
                self._burst_start_s = t
            elif t + p.max_air_time_s - self._burst_start_s > p.tx_limit_s:
                self.metrics.holds += 1
                self._go("hold", t, self._last_deaf_end_s - p.turnaround_s + p.tx_pause_s)
                return
        self.metrics.sample_queue(self.queue_bytes())
        payload, marks, heartbeat = self.packetiser.take_packet(t)
        if not payload:
            self._go("empty", t)
            return
        air = p.air_time_s(len(payload))
        tx = Transmission(self.index, p.channel, t, t + air, t + air + p.turnaround_s, payload, marks)
        self._tx = tx
        self.channel.start(tx)
        m = self.metrics
        m.bytes_sent += len(payload)
        m.packets_sent += 1
        m.air_time_s += air
        self._go("clear", t, tx.end_s)
        if heartbeat and p.radio_status:
            self._inject_status(t)

    def _backoff_s(self) -> float:
        """One random backoff: uniform in 1..backoff_max_slots slots."""
        slots = 1 + int(self.rng.random() * self.p.backoff_max_slots)  # random() is the cheap draw
        return min(slots, self.p.backoff_max_slots) * self.p.backoff_slot_s

    def _end_tx(self, t: float) -> None:
        tx = self._tx
        self._tx = None
        self._last_deaf_end_s = tx.deaf_end_s
        self._go("sent", t, tx.deaf_end_s)
        for dst, outcome, info, payload in self.channel.finish(tx):
            self.peers[dst].on_air_packet(tx, outcome, info.rx_dbm, t, payload)

    def update_next(self, t: float, after_fire: bool = False) -> None:
        """Recompute ``next_s``; after :meth:`fire` an IDLE modem must look strictly ahead."""
        if self.state is RadioState.IDLE:
            nxt = max(self.packetiser.ready_time(), t)
            if after_fire and nxt <= t + TIME_EPS_S:
                self.spin_guards += 1  # defensive: never spin on one instant
                nxt = t + self._bt
            self.next_s = nxt
        else:
            self.next_s = self.timer_s

    # =================================================================== air -> host
    def on_air_packet(
        self, tx: Transmission, outcome: str, rx_dbm: float, t: float, payload: bytes | None = None
    ) -> None:
        """The channel's verdict on ``tx`` at this radio, at the end of its carrier;
        ``payload``: what arrived, when it is not ``tx.payload`` (``"corrupted"``)."""
        m = self.metrics
        if outcome == "corrupted":
            m.corrupted_packets += 1
        elif outcome not in ("ok", "fixed"):
            m.drop(outcome)
            self.host_out.forget_frames(tx.marks)
            return
        if outcome == "fixed":
            m.fec_fixed += 1
        self.avg_rssi = (analytic.rssi_sik_units(rx_dbm) + 7 * self.avg_rssi) // 8
        self._last_peer = tx.src
        complete = self.host_out.complete_frames(tx.marks)
        if self.out_backlog(t) + len(tx.payload) > self.p.uart_out_buffer_bytes:
            m.drop("rx_overflow")
            return
        m.packets_received += 1
        self._push_out(tx.payload if payload is None else payload, complete, t)

    def out_backlog(self, t: float) -> int:
        """Bytes in the air->host buffer at model time ``t`` (not yet out of the UART),
        independent of when the runner polls."""
        return self.host_out.backlog(t)

    def _push_out(self, data: bytes, marks: list, t: float, injected: bool = False) -> None:
        self.host_out.push(data, marks, t, injected)
        if self.on_output is not None:
            self.on_output(self.index)

    def _inject_status(self, t: float) -> None:
        p = self.p
        free = p.modem_buffer_bytes - len(self.host_in.buf)
        peer = self.peers[self._last_peer] if self._last_peer is not None else None
        noise = analytic.rssi_sik_units(p.noise_floor_dbm)
        status = RadioStatus(
            rssi=self.avg_rssi,
            remrssi=peer.avg_rssi if peer else 0,
            txbuf=int(100 * free / p.modem_buffer_bytes),
            noise=noise,
            remnoise=analytic.rssi_sik_units(peer.p.noise_floor_dbm) if peer else 0,
            rxerrors=self.metrics.rx_errors,
            fixed=self.metrics.fec_fixed,
        )
        frame = self._status.encode(status, self.packetiser.host_mavlink_version)
        if self.out_backlog(t) + len(frame) > p.uart_out_buffer_bytes:
            return  # as SiK: never overflow the host side for a status report
        self.metrics.bytes_injected += len(frame)
        self._push_out(frame, [], t, injected=True)

    def out_next_s(self) -> float:
        """When the next whole frame (or chunk) will have left the UART towards the host."""
        return self.host_out.next_s()

    def poll_out(self, t: float) -> bytes:
        """Bytes fully out of the UART by ``t``; records latency of frames completed."""
        return self.host_out.poll(t)
