"""The two host sides of one MU-2-429 modem: the UART in with RTS/CTS, the UART out with reassembly.

The modem of the paper's link (429 MHz, 4800 bps 2FSK MU-2 radios, half duplex) talks to its
host over a serial UART; this module holds both directions of it, and ``modem.py`` composes them
with the packetiser (``packetiser.py``) and the channel access state machine. Sans-IO: times
are passed in.

Host -> modem (:class:`HostInput`). Bytes the host writes wait in a host-side queue (the host's
serial driver, ``host_queue_bytes``) and cross the UART one byte per
``uart_bits_per_byte / uart_baud`` seconds into the modem buffer (``modem_buffer_bytes``). With
``rtscts`` the modem drops CTS when at most ``cts_off_free_bytes`` are free
(``RadioParams.cts_off_level``) and the host's UART stops until ``cts_on_free_bytes`` are free
again; without it, bytes arriving at a full buffer are lost (``overflow``). Each byte keeps the
time the host wrote it (runs of ``[count, t_write]``), for the latency statistics.

Modem -> host (:class:`HostOutput`). Received packets leave towards the host through the same
UART rate, in :class:`OutChunk` s; the fragments of a frame split across packets are counted
back together (``frags``), so a frame's latency is recorded when its last byte is out.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from link.radio.metrics import RadioMetrics
from link.radio.params import RadioParams

TIME_EPS_S = 1e-9  # the model's clock resolution: events this close count as simultaneous
COUNT_EPS = 1e-6  # fraction of a byte time tolerated when counting completed UART bytes
INF = math.inf


def pop_runs(runs: deque, n: int) -> list[list]:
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


class HostInput:
    """Host -> modem: the host-side queue, the UART with RTS/CTS, and the modem buffer."""

    def __init__(self, params: RadioParams, metrics: RadioMetrics) -> None:
        self.p = params
        self.metrics = metrics
        self._bt = params.uart_byte_s
        self.backlog = bytearray()  # the host-side queue
        self.backlog_runs: deque[list] = deque()  # [count, t_write]
        self.cts = True
        self.uart_next_done = INF  # completion time of the next backlog byte
        self.uart_free_s = -INF  # completion time of the last byte across the UART
        self.buf = bytearray()  # the modem buffer
        self.buf_runs: deque[list] = deque()
        self.last_in_s = -INF

    def write(self, data: bytes, t: float) -> None:
        """The host wrote ``data`` to its serial port at ``t``."""
        m = self.metrics
        m.bytes_offered += len(data)
        room = self.p.host_queue_bytes - len(self.backlog)
        if len(data) > room:
            m.drop("host_overflow", len(data) - room)
            data = data[:room]
        if not data:
            return
        if not self.backlog and self.cts:
            self.uart_next_done = max(t, self.uart_free_s) + self._bt
        self.backlog += data
        self.backlog_runs.append([len(data), t])

    def room(self) -> int:
        """Bytes the host-side queue can still take."""
        return self.p.host_queue_bytes - len(self.backlog)

    def advance(self, t: float) -> bool:
        """Move the bytes that have crossed the UART by ``t`` into the modem buffer; True when
        any did (the buffer changed)."""
        p = self.p
        moved = False
        while self.backlog and self.cts and self.uart_next_done <= t + TIME_EPS_S:
            first = self.uart_next_done
            k = min(len(self.backlog), int((t - first) / self._bt + COUNT_EPS) + 1)
            if p.rtscts:
                k = min(k, p.cts_off_level - len(self.buf))
            chunk = bytes(self.backlog[:k])
            del self.backlog[:k]
            runs = pop_runs(self.backlog_runs, k)
            accepted = min(k, p.modem_buffer_bytes - len(self.buf))
            if accepted < k:  # no RTS/CTS: the tail of this burst met a full buffer
                self.metrics.drop("overflow", k - accepted)
                runs = pop_runs(deque(runs), accepted)
            self.buf += chunk[:accepted]
            for run in runs:
                if self.buf_runs and self.buf_runs[-1][1] == run[1]:
                    self.buf_runs[-1][0] += run[0]
                else:
                    self.buf_runs.append(run)
            self.metrics.bytes_accepted += accepted
            last = first + (k - 1) * self._bt
            self.last_in_s = self.uart_free_s = last
            self.uart_next_done = last + self._bt if self.backlog else INF
            moved = True
            if p.rtscts and len(self.buf) >= p.cts_off_level:
                self.cts = False
                self.metrics.cts_deasserts += 1
        return moved

    def take(self, n: int, t: float) -> bytes:
        """Remove the first ``n`` bytes of the modem buffer (a packet) and let CTS rise again."""
        payload = bytes(self.buf[:n])
        del self.buf[:n]
        pop_runs(self.buf_runs, n)
        if not self.cts and len(self.buf) <= self.p.cts_on_level:
            self.cts = True
            if self.backlog:
                self.uart_next_done = max(t, self.uart_free_s) + self._bt
        return payload

    def predicted_last_in_s(self) -> float:
        """When the last byte now queued will have crossed the UART (inf if CTS holds it)."""
        if not self.backlog:
            return self.last_in_s
        if not self.cts:
            return INF
        return self.uart_next_done + (len(self.backlog) - 1) * self._bt

    def time_buffer_reaches(self, n_bytes: int) -> float:
        """When the modem buffer will hold ``n_bytes`` (-inf: already; inf: not by the UART)."""
        if self.p.rtscts:  # the buffer stops at the CTS-off level, where it is ready anyway
            n_bytes = min(n_bytes, self.p.cts_off_level)
        need = n_bytes - len(self.buf)
        if need <= 0:
            return -INF
        if not self.cts or need > len(self.backlog):
            return INF
        return self.uart_next_done + (need - 1) * self._bt

    def t_write_at(self, index: int) -> float:
        """When the host wrote the byte now at ``buf[index]``."""
        for count, t_write in self.buf_runs:  # noqa: B007 (the last one is the answer)
            if index < count:
                break
            index -= count
        return t_write


@dataclass(slots=True)
class OutChunk:
    """Bytes leaving the modem towards its host, one byte per UART byte time from start_s."""

    data: bytes
    start_s: float
    marks: list  # (end index, name, t_first_s) of frames complete at this receiver
    sent: int = 0  # bytes already handed out by poll
    next_mark: int = 0
    injected: bool = False  # a RADIO_STATUS frame of this modem's own, not air data


class HostOutput:
    """Modem -> host: the received chunks leaving through the UART, and frame reassembly."""

    def __init__(self, params: RadioParams, metrics: RadioMetrics) -> None:
        self.metrics = metrics
        self._bt = params.uart_byte_s
        self.chunks: deque[OutChunk] = deque()
        self.free_s = -INF  # when the last queued byte will be out of the UART
        self.frags: dict[tuple[int, int], int] = {}  # (radio, frame serial) -> next fragment

    def complete_frames(self, marks: list) -> list[tuple[int, str, float]]:
        """(end, name, t_first_s) of the frames a received packet's ``marks`` complete here:
        whole frames, and the last fragment of a split frame whose earlier fragments all came."""
        frags = self.frags
        complete = []
        for mark in marks:
            if mark.frag == 0 and mark.last:
                complete.append((mark.end, mark.name, mark.t_first_s))
            elif mark.last:
                if frags.pop(mark.key, 0) == mark.frag:
                    complete.append((mark.end, mark.name, mark.t_first_s))
            elif frags.get(mark.key, 0) == mark.frag:
                frags[mark.key] = mark.frag + 1
        return complete

    def forget_frames(self, marks: list) -> None:
        """A packet was lost: the frames it would have ended can no longer complete."""
        for mark in marks:
            if mark.last and mark.frag:
                self.frags.pop(mark.key, None)

    def backlog(self, t: float) -> int:
        """Bytes in the air->host buffer at model time ``t`` (not yet out of the UART)."""
        if self.free_s <= t:
            return 0
        return int(math.ceil((self.free_s - t) / self._bt - COUNT_EPS))

    def push(self, data: bytes, marks: list, t: float, injected: bool = False) -> None:
        """Queue ``data`` towards the host at ``t``, after what is queued already."""
        start = max(t, self.free_s)
        self.chunks.append(OutChunk(data, start, marks, injected=injected))
        self.free_s = start + len(data) * self._bt

    def next_s(self) -> float:
        """When the next whole frame (or chunk) will have left the UART towards the host."""
        if not self.chunks:
            return INF
        c = self.chunks[0]
        end = c.marks[c.next_mark][0] if c.next_mark < len(c.marks) else len(c.data)
        return c.start_s + end * self._bt

    def poll(self, t: float) -> bytes:
        """Bytes fully out of the UART by ``t``; records latency of frames completed."""
        parts = []
        m = self.metrics
        bt = self._bt
        while self.chunks:
            c = self.chunks[0]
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
            self.chunks.popleft()
        return b"".join(parts)
