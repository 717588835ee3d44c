"""The frame-aware packetiser of one MU-2-429 modem: when to key up, and what one packet carries.

On the paper's link (429 MHz, 4800 bps 2FSK MU-2 radios, half duplex) every packet costs a
carrier sense, a preamble and a turnaround, so the modem gathers bytes before keying up. It is
frame-aware, as SiK in MAVLink mode: a packet carries at most ``packet_max_bytes`` and only
whole MAVLink frames (``framing.py``); a frame longer than a packet is split across packets. The
modem is ready when it has a packet's worth of whole frames, or when ``flush_gap_s`` has passed
since the last byte arrived; an incomplete frame is sent raw only after ``partial_flush_s`` of
silence (or when a full buffer holds CTS off, which no frame can complete).

:class:`Packetiser` reads the modem buffer of ``host_uart.HostInput`` and cuts packets from it;
``modem.py`` asks it :meth:`~Packetiser.ready` and :meth:`~Packetiser.take_packet` from its
channel access state machine. Sans-IO: times are passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

from link.radio import framing
from link.radio.host_uart import INF, TIME_EPS_S, HostInput
from link.radio.params import RadioParams


@dataclass(slots=True)
class FrameMark:
    """Where a MAVLink frame (or one fragment of it) ends inside a packet's payload."""

    end: int  # index just past its last byte in the payload
    name: str  # message name, keys the latency statistics
    t_first_s: float  # when the host wrote its first byte
    key: tuple[int, int]  # (sending radio, frame serial) to reassemble fragments
    frag: int  # fragment number, 0 for the first
    last: bool  # this fragment ends the frame


class Packetiser:
    """Readiness rules and packet cutting over one modem's buffer."""

    def __init__(self, index: int, params: RadioParams, host_in: HostInput) -> None:
        self.index = index
        self.p = params
        self.host_in = host_in
        self.cont: tuple | None = None  # (remaining, key, name, t_first, next frag) of a split frame
        self.units: list | None = None  # scan cache of the buffer; None when it changed
        self._serial = 0
        self.host_mavlink_version = 2  # of the host's last HEARTBEAT, for RADIO_STATUS

    def scan(self) -> list[framing.Unit]:
        """Units of the buffer (``framing.Unit``), kind in cont/frame/raw/partial: the rest of a
        split frame first, then what ``framing.scan`` finds; all raw without frame awareness
        (only a frame-aware modem splits frames, so then there is no rest)."""
        if self.units is None:
            buf = self.host_in.buf
            if not self.p.frame_aware:
                self.units = [framing.Unit(0, len(buf), "raw")] if buf else []
            elif self.cont is None:
                self.units = framing.scan(buf)
            else:
                rest = self.cont[0]
                self.units = [framing.Unit(0, rest, "cont")] + framing.scan(buf, rest)
        return self.units

    def formable(self) -> tuple[int, framing.Unit | None]:
        """Bytes that may go in a packet now (trailing partial frame excluded) and the partial."""
        units = self.scan()
        if units and units[-1].kind == "partial":
            return units[-1].start, units[-1]
        return len(self.host_in.buf), None

    def ready(self, t: float) -> bool:
        """The buffer holds a packet to send at ``t``."""
        formable, partial = self.formable()
        p = self.p
        h = self.host_in
        if formable >= p.packet_max_bytes or (not h.cts and h.buf):
            return True  # a packet's worth, or a full buffer holding CTS off: send now
        quiet = t + TIME_EPS_S >= h.last_in_s and not h.backlog
        if formable and quiet and t + TIME_EPS_S >= h.last_in_s + p.flush_gap_s:
            return True
        return bool(partial) and quiet and t + TIME_EPS_S >= h.last_in_s + p.partial_flush_s

    def ready_time(self) -> float:
        """Earliest time the readiness test may change (an upper bound on being ready)."""
        p = self.p
        h = self.host_in
        if not h.buf and not h.backlog:
            return INF
        formable, partial = self.formable()
        if formable >= p.packet_max_bytes or not h.cts:
            return -INF
        if partial is None:
            target = p.packet_max_bytes
        else:
            need = framing.frame_length(h.buf, partial.start)
            target = partial.start + (need if need else 3)
        last = h.predicted_last_in_s()
        coming = bool(h.backlog)  # bytes still crossing the UART may complete a frame
        t_gap = last + p.flush_gap_s if (formable or coming) else INF
        t_partial = last + p.partial_flush_s if (partial is not None or coming) else INF
        return min(h.time_buffer_reaches(target), t_gap, t_partial)

    def take_packet(self, t: float) -> tuple[bytes, list[FrameMark], bool]:
        """Cut the next packet from the buffer: (payload, frame marks, host heartbeat seen)."""
        p = self.p
        h = self.host_in
        room = p.packet_max_bytes
        allow_partial = self._ready_partial(t)
        marks: list[FrameMark] = []
        n = 0
        heartbeat = False
        new_cont = None
        for unit in self.scan():
            kind, start, length, msgid = unit.kind, unit.start, unit.length, unit.msgid
            if room == 0:
                break
            if kind == "cont":  # length: what is left of the split frame
                _, key, name, t_first, frag = self.cont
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
                t_first = h.t_write_at(start)
                marks.append(FrameMark(n + take, name, t_first, key, 0, take == length))
                if take < length:
                    new_cont = (length - take, key, name, t_first, 1)
                if msgid == framing.HEARTBEAT_ID and take == length:
                    heartbeat = True
                    self.host_mavlink_version = 1 if h.buf[start] == framing.MAGIC_V1 else 2
            elif kind == "raw" or (kind == "partial" and allow_partial):
                take = min(length, room)
            else:
                break
            n += take
            room -= take
        self.cont = new_cont
        self.units = None
        payload = h.take(n, t)
        return payload, marks, heartbeat

    def _ready_partial(self, t: float) -> bool:
        """An incomplete frame may go raw: after partial_flush_s of silence, or when the
        buffer is full (CTS held off), which no frame can complete."""
        h = self.host_in
        if not h.cts:
            return True
        return not h.backlog and t + TIME_EPS_S >= h.last_in_s + self.p.partial_flush_s
