"""What the vehicle has to send: frames packed, queued within a bound, held for the TDMA slot."""

from __future__ import annotations

from collections import deque

from firmware_model.firmware.mavlink.timing import EPS_S

STATUSTEXT_KEEP = 32  # announcements kept for logs (all are counted)


class Outbox:
    """The endpoint's transmit queue; every service sends through it.

    Parameters
    ----------
    codec : link.wire.WireCodec
        Packs (and signs) each message.
    counters : dict
        The endpoint's counters (``tx_frames``, ``tx_bytes``, ``tx_overflow_bytes``, ``statustexts``).
    limit_bytes : int
        Bytes queued at most (``EndpointParams.tx_queue_limit_bytes``): a frame beyond is dropped.
    slot_period_s : float
        > 0: the queue goes out only at the start time + k x this period (``EndpointParams.
        tx_slot_period_s``); 0: whenever it is taken.
    now_s : float
        Start time: the first slot.
    """

    def __init__(self, codec, counters: dict[str, int], limit_bytes: int, slot_period_s: float, now_s: float):
        self.codec = codec
        self.mav = codec.mav
        self.counters = counters
        self.limit_bytes = limit_bytes
        self.slot_period_s = slot_period_s
        self._out = bytearray()
        self._next_slot_s = now_s  # the first TDMA slot
        # the latest STATUSTEXT_KEEP announcements, for logs: bounded, since the wire (a flood of
        # refused mode changes) drives them; counters["statustexts"] counts them all
        self.statustexts: deque[tuple[float, int, str]] = deque(maxlen=STATUSTEXT_KEEP)

    def send(self, msg) -> None:
        """Pack ``msg`` and queue it, or count it dropped if the queue is full."""
        frame = self.codec.pack(msg)
        if len(self._out) + len(frame) > self.limit_bytes:
            self.counters["tx_overflow_bytes"] += len(frame)
            return
        self._out += frame
        self.counters["tx_frames"] += 1
        self.counters["tx_bytes"] += len(frame)

    def statustext(self, severity: int, text: str, now_s: float) -> None:
        """Announce ``text`` (STATUSTEXT, at most 50 ASCII characters on the wire) and log it."""
        self.statustexts.append((now_s, severity, text))
        self.counters["statustexts"] += 1
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def take(self, now_s: float) -> bytes:
        """Everything queued, if it may go now (its slot has come, or there is no slot)."""
        slot = self.slot_period_s
        if slot > 0:
            if now_s + EPS_S < self._next_slot_s:
                return b""  # held for the slot
            while self._next_slot_s <= now_s + EPS_S:  # whole periods: the slot keeps its phase
                self._next_slot_s += slot
        if not self._out:
            return b""
        out = bytes(self._out)
        self._out.clear()
        return out
