"""One MU-2-429 modem: host UART with RTS/CTS, frame-aware packetiser, CSMA state machine.

Owns everything inside one radio box; the shared medium is ``channel.py`` and the clock and
event ordering are ``network.py``'s. Sans-IO: times are passed in, randomness comes from the
injected ``numpy.random.Generator``.

Host side. Bytes the host writes wait in a host-side queue (the host's serial driver,
``host_queue_bytes``) and cross the UART one byte per ``uart_bits_per_byte / uart_baud``
seconds into the modem buffer (``modem_buffer_bytes``). With ``rtscts`` the modem drops CTS
when at most ``cts_off_free_bytes`` are free (``RadioParams.cts_off_level``) and the host's
UART stops until ``cts_on_free_bytes`` are free again; without it, bytes arriving at a full
buffer are lost (``overflow``). Received packets leave towards the host through the same UART rate.

Packetiser (frame-aware, as SiK in MAVLink mode). A packet carries at most
``packet_max_bytes`` and only whole MAVLink frames (``framing.py``); a frame longer than a
packet is split across packets. The modem keys up when it has a packet's worth of whole
frames, or when ``flush_gap_s`` has passed since the last byte arrived; an incomplete frame is
sent raw only after ``partial_flush_s`` of silence.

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
import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from link.radio import analytic, framing
from link.radio.channel import Channel, Transmission
from link.radio.metrics import RadioMetrics
from link.radio.params import RadioParams
from link.radio.radio_status import RadioStatus, RadioStatusEncoder
from link.state_table import StateMachine

TIME_EPS_S = 1e-9  # the model's clock resolution: events this close count as simultaneous
COUNT_EPS = 1e-6  # fraction of a byte time tolerated when counting completed UART bytes
INF = math.inf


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


@dataclass(slots=True)
class FrameMark:
    """Where a MAVLink frame (or one fragment of it) ends inside a packet's payload."""

    end: int  # index just past its last byte in the payload
    name: str  # message name, keys the latency statistics
    t_first_s: float  # when the host wrote its first byte
    key: tuple[int, int]  # (sending radio, frame serial) to reassemble fragments
    frag: int  # fragment number, 0 for the first
    last: bool  # this fragment ends the frame


@dataclass(slots=True)
class OutChunk:
    """Bytes leaving the modem towards its host, one byte per UART byte time from start_s."""

    data: bytes
    start_s: float
    marks: list  # (end index, name, t_first_s) of frames complete at this receiver
    sent: int = 0  # bytes already handed out by poll
    next_mark: int = 0
    injected: bool = False  # a RADIO_STATUS frame of this modem's own, not air data


def _pop_runs(runs: deque, n: int) -> list[list]:
    """Take ``n`` bytes' worth of [count, t_write] runs off the front of ``runs``."""
    taken = []
    while n > 0:
        run = runs[0]
        take = min(run[0], n)
        taken.append([take, run[1]])
        if take == run[0]:
            runs.popleft()
        else:
            run[0] -= take
        n -= take
    return taken


class Modem:
    """One radio: its UARTs, buffers, packetiser and CSMA state machine."""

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
        # host -> modem
        self._backlog = bytearray()
        self._backlog_runs: deque[list] = deque()  # [count, t_write]
        self._cts = True
        self._uart_next_done = INF  # completion time of the next backlog byte
        self._uart_free_s = -INF  # completion time of the last byte across the UART
        self._buf = bytearray()
        self._buf_runs: deque[list] = deque()
        self._last_in_s = -INF
        self._cont: tuple | None = None  # (remaining, key, name, t_first, next frag) of a split frame
        self._units: list | None = None  # scan cache of _buf
        self._serial = 0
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
        # modem -> host
        self.on_output = None  # callback(index) when bytes are queued towards the host
        self._out: deque[OutChunk] = deque()
        self._out_free_s = -INF
        self._frags: dict[tuple[int, int], int] = {}
        # link health, for RADIO_STATUS
        self._status = RadioStatusEncoder()
        self.avg_rssi = 0
        self._last_peer: int | None = None
        self._host_mavlink_version = 2

    # =================================================================== host -> modem
    def host_write(self, data: bytes, t: float) -> None:
        """The host wrote ``data`` to its serial port at ``t``."""
        m = self.metrics
        m.bytes_offered += len(data)
        room = self.p.host_queue_bytes - len(self._backlog)
        if len(data) > room:
            m.drop("host_overflow", len(data) - room)
            data = data[:room]
        if not data:
            return
        if not self._backlog and self._cts:
            self._uart_next_done = max(t, self._uart_free_s) + self._bt
        self._backlog += data
        self._backlog_runs.append([len(data), t])

    def host_room(self) -> int:
        """Bytes the host-side queue can still take (runners stop reading when 0)."""
        return self.p.host_queue_bytes - len(self._backlog)

    @property
    def cts(self) -> bool:
        return self._cts

    def queue_bytes(self) -> int:
        """Host bytes waiting for air: host queue + modem buffer."""
        return len(self._backlog) + len(self._buf)

    def advance_uart(self, t: float) -> None:
        """Move the bytes that have crossed the host UART by ``t`` into the modem buffer."""
        p = self.p
        while self._backlog and self._cts and self._uart_next_done <= t + TIME_EPS_S:
            first = self._uart_next_done
            k = min(len(self._backlog), int((t - first) / self._bt + COUNT_EPS) + 1)
            if p.rtscts:
                k = min(k, p.cts_off_level - len(self._buf))
            chunk = bytes(self._backlog[:k])
            del self._backlog[:k]
            runs = _pop_runs(self._backlog_runs, k)
            accepted = min(k, p.modem_buffer_bytes - len(self._buf))
            if accepted < k:  # no RTS/CTS: the tail of this burst met a full buffer
                self.metrics.drop("overflow", k - accepted)
                runs = _pop_runs(deque(runs), accepted)
            self._buf += chunk[:accepted]
            for run in runs:
                if self._buf_runs and self._buf_runs[-1][1] == run[1]:
                    self._buf_runs[-1][0] += run[0]
                else:
                    self._buf_runs.append(run)
            self.metrics.bytes_accepted += accepted
            last = first + (k - 1) * self._bt
            self._last_in_s = self._uart_free_s = last
            self._uart_next_done = last + self._bt if self._backlog else INF
            self._units = None
            if p.rtscts and len(self._buf) >= p.cts_off_level:
                self._cts = False
                self.metrics.cts_deasserts += 1

    def _release_cts(self, t: float) -> None:
        if not self._cts and len(self._buf) <= self.p.cts_on_level:
            self._cts = True
            if self._backlog:
                self._uart_next_done = max(t, self._uart_free_s) + self._bt

    # =================================================================== packetiser
    def _scan(self) -> list[framing.Unit]:
        """Units of the buffer (``framing.Unit``), kind in cont/frame/raw/partial: the rest of a
        split frame first, then what ``framing.scan`` finds; all raw without frame awareness
        (only a frame-aware modem splits frames, so then there is no rest)."""
        if self._units is None:
            if not self.p.frame_aware:
                self._units = [framing.Unit(0, len(self._buf), "raw")] if self._buf else []
            elif self._cont is None:
                self._units = framing.scan(self._buf)
            else:
                rest = self._cont[0]
                self._units = [framing.Unit(0, rest, "cont")] + framing.scan(self._buf, rest)
        return self._units

    def _formable(self) -> tuple[int, framing.Unit | None]:
        """Bytes that may go in a packet now (trailing partial frame excluded) and the partial."""
        units = self._scan()
        if units and units[-1].kind == "partial":
            return units[-1].start, units[-1]
        return len(self._buf), None

    def _predicted_last_in_s(self) -> float:
        """When the last byte now queued will have crossed the UART (inf if CTS holds it)."""
        if not self._backlog:
            return self._last_in_s
        if not self._cts:
            return INF
        return self._uart_next_done + (len(self._backlog) - 1) * self._bt

    def _time_buffer_reaches(self, n_bytes: int) -> float:
        if self.p.rtscts:  # the buffer stops at the CTS-off level, where it is ready anyway
            n_bytes = min(n_bytes, self.p.cts_off_level)
        need = n_bytes - len(self._buf)
        if need <= 0:
            return -INF
        if not self._cts or need > len(self._backlog):
            return INF
        return self._uart_next_done + (need - 1) * self._bt

    def _ready(self, t: float) -> bool:
        formable, partial = self._formable()
        p = self.p
        if formable >= p.packet_max_bytes or (not self._cts and self._buf):
            return True  # a packet's worth, or a full buffer holding CTS off: send now
        quiet = t + TIME_EPS_S >= self._last_in_s and not self._backlog
        if formable and quiet and t + TIME_EPS_S >= self._last_in_s + p.flush_gap_s:
            return True
        return bool(partial) and quiet and t + TIME_EPS_S >= self._last_in_s + p.partial_flush_s

    def _ready_time(self) -> float:
        """Earliest time the readiness test may change (an upper bound on being ready)."""
        p = self.p
        if not self._buf and not self._backlog:
            return INF
        formable, partial = self._formable()
        if formable >= p.packet_max_bytes or not self._cts:
            return -INF
        if partial is None:
            target = p.packet_max_bytes
        else:
            need = framing.frame_length(self._buf, partial.start)
            target = partial.start + (need if need else 3)
        last = self._predicted_last_in_s()
        coming = bool(self._backlog)  # bytes still crossing the UART may complete a frame
        t_gap = last + p.flush_gap_s if (formable or coming) else INF
        t_partial = last + p.partial_flush_s if (partial is not None or coming) else INF
        return min(self._time_buffer_reaches(target), t_gap, t_partial)

    def _take_packet(self, t: float) -> tuple[bytes, list[FrameMark], bool]:
        """Cut the next packet from the buffer: (payload, frame marks, host heartbeat seen)."""
        p = self.p
        room = p.packet_max_bytes
        allow_partial = self._ready_partial(t)
        marks: list[FrameMark] = []
        n = 0
        heartbeat = False
        new_cont = None
        for unit in self._scan():
            kind, start, length, msgid = unit.kind, unit.start, unit.length, unit.msgid
            if room == 0:
                break
            if kind == "cont":  # length: what is left of the split frame
                _, key, name, t_first, frag = self._cont
                take = min(length, room)
                last = take == length
                marks.append(FrameMark(n + take, name, t_first, key, frag, last))
                if not last:
                    new_cont = (length - take, key, name, t_first, frag + 1)
            elif kind == "frame":
                if length > room and n:
                    break
                take = min(length, room)
                name = framing.message_name(msgid)
                self._serial += 1
                key = (self.index, self._serial)
                t_first = self._t_write_at(start)
                marks.append(FrameMark(n + take, name, t_first, key, 0, take == length))
                if take < length:
                    new_cont = (length - take, key, name, t_first, 1)
                if msgid == framing.HEARTBEAT_ID and take == length:
                    heartbeat = True
                    self._host_mavlink_version = 1 if self._buf[start] == framing.MAGIC_V1 else 2
            elif kind == "raw" or (kind == "partial" and allow_partial):
                take = min(length, room)
            else:
                break
            n += take
            room -= take
        payload = bytes(self._buf[:n])
        del self._buf[:n]
        _pop_runs(self._buf_runs, n)
        self._cont = new_cont
        self._units = None
        self._release_cts(t)
        return payload, marks, heartbeat

    def _ready_partial(self, t: float) -> bool:
        """An incomplete frame may go raw: after partial_flush_s of silence, or when the
        buffer is full (CTS held off), which no frame can complete."""
        if not self._cts:
            return True
        return not self._backlog and t + TIME_EPS_S >= self._last_in_s + self.p.partial_flush_s

    def _t_write_at(self, index: int) -> float:
        """When the host wrote the byte now at ``_buf[index]``."""
        for count, t_write in self._buf_runs:  # noqa: B007 (the last one is the answer)
            if index < count:
                break
            index -= count
        return t_write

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
            if self.p.post_tx_backoff and self._ready(t):
                self._go("more", t, t + self._backoff_s())
            else:
                self._go("done", t)
                self._try_start(t)
        self.update_next(t, after_fire=True)

    def _try_start(self, t: float) -> None:
        if self._ready(t):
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
        payload, marks, heartbeat = self._take_packet(t)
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
            nxt = max(self._ready_time(), t)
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
            for mark in tx.marks:
                if mark.last and mark.frag:
                    self._frags.pop(mark.key, None)
            return
        if outcome == "fixed":
            m.fec_fixed += 1
        self.avg_rssi = (analytic.rssi_sik_units(rx_dbm) + 7 * self.avg_rssi) // 8
        self._last_peer = tx.src
        complete = []
        for mark in tx.marks:
            if mark.frag == 0 and mark.last:
                complete.append((mark.end, mark.name, mark.t_first_s))
            elif mark.last:
                if self._frags.pop(mark.key, 0) == mark.frag:
                    complete.append((mark.end, mark.name, mark.t_first_s))
            elif self._frags.get(mark.key, 0) == mark.frag:
                self._frags[mark.key] = mark.frag + 1
        if self.out_backlog(t) + len(tx.payload) > self.p.uart_out_buffer_bytes:
            m.drop("rx_overflow")
            return
        m.packets_received += 1
        self._push_out(tx.payload if payload is None else payload, complete, t)

    def out_backlog(self, t: float) -> int:
        """Bytes in the air->host buffer at model time ``t`` (not yet out of the UART),
        independent of when the runner polls."""
        if self._out_free_s <= t:
            return 0
        return int(math.ceil((self._out_free_s - t) / self._bt - COUNT_EPS))

    def _push_out(self, data: bytes, marks: list, t: float, injected: bool = False) -> None:
        start = max(t, self._out_free_s)
        self._out.append(OutChunk(data, start, marks, injected=injected))
        if self.on_output is not None:
            self.on_output(self.index)
        self._out_free_s = start + len(data) * self._bt

    def _inject_status(self, t: float) -> None:
        p = self.p
        free = p.modem_buffer_bytes - len(self._buf)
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
        frame = self._status.encode(status, self._host_mavlink_version)
        if self.out_backlog(t) + len(frame) > p.uart_out_buffer_bytes:
            return  # as SiK: never overflow the host side for a status report
        self.metrics.bytes_injected += len(frame)
        self._push_out(frame, [], t, injected=True)

    def out_next_s(self) -> float:
        """When the next whole frame (or chunk) will have left the UART towards the host."""
        if not self._out:
            return INF
        c = self._out[0]
        end = c.marks[c.next_mark][0] if c.next_mark < len(c.marks) else len(c.data)
        return c.start_s + end * self._bt

    def poll_out(self, t: float) -> bytes:
        """Bytes fully out of the UART by ``t``; records latency of frames completed."""
        parts = []
        m = self.metrics
        bt = self._bt
        while self._out:
            c = self._out[0]
            # a chunk not started by t has done <= 0: it yields nothing and ends the loop
            done = min(len(c.data), int((t - c.start_s) / bt + COUNT_EPS))
            while c.next_mark < len(c.marks) and c.marks[c.next_mark][0] <= done:
                end, name, t_first = c.marks[c.next_mark]
                m.add_latency(name, c.start_s + end * bt - t_first)
                c.next_mark += 1
            if done > c.sent:
                parts.append(c.data[c.sent : done])
                if not c.injected:
                    m.bytes_delivered += done - c.sent
                c.sent = done
            if done < len(c.data):
                break
            self._out.popleft()
        data = b"".join(parts)
        return data
