"""The shared half-duplex medium: who hears whom, collisions, bit and packet errors.

Owns the transmissions on air and the fate of each at each receiver. The modems decide when
to key up (``modem.py``); this module answers "is the channel busy for radio r?" and, when a
transmission ends, "what happened to it at every other radio?".

Rules (parameters in ``params.py``):

* Radios on different channel indices (429.25 + 0.0125 k MHz) do not hear each other.
* With ``link_budget`` on, a radio hears another only if the free-space received power
  (10 mW, FSPL at the carrier, antenna gains, extra loss) reaches its sensitivity; the power
  margin also sets a bit-error rate (``analytic.ber_from_rx_power``) added to ``ber``.
* Carrier sense: radio r finds the channel busy over its listening window [t0, t1] if an
  audible carrier was on air in that window and had started at least ``sense_delay_s`` before
  t1. A carrier younger than that goes unseen, so two radios keying up within the sensing
  delay both transmit and collide.
* A packet is lost at a receiver if any other audible carrier overlaps it (collision: both
  packets are lost where both are heard; no capture effect), if the receiver was itself
  transmitting or turning around (half duplex), or by bit errors.
* Radio CRC: the modem's CRC (``crc_bytes`` > 0) drops a packet with bit errors
  (``"bit_errors"``). A modem without one (``crc_bytes = 0``, no FEC) delivers it with its
  errors (``"corrupted"``: the drawn bits flipped), and the MAVLink checksum, and with signing
  the signature, are all that stand between the flipped bits and the autopilot.
* Outages (``outages``: fleet-time windows, the fleet's ``[[fault]] radio_outage``): every
  packet on air during one is lost at every receiver (``"outage"``), as under a jammer or a
  blocked antenna; carrier sense still hears the carriers.
* Addressing: with a ``hub`` (the ground radio, MU-2 destination IDs, assumed) vehicle radios
  deliver only the hub's packets and the hub delivers everyone's; without one every radio
  delivers everything it hears. Unaddressed packets still occupy the channel and collide.

Each transmission's end is told to ``on_finish`` (tx, collided), when set: link-emu's air log
(``air_log.py``) writes one line per packet on air from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from link.radio import analytic
from link.radio.params import RadioParams

OK = "ok"


@dataclass(slots=True)
class Transmission:
    """One packet on air."""

    src: int
    channel: int
    start_s: float
    end_s: float  # carrier off
    deaf_end_s: float  # end of the sender's turnaround
    payload: bytes
    marks: list = field(default_factory=list)  # FrameMark list (modem.py)


@dataclass(frozen=True, slots=True)
class LinkInfo:
    audible: bool
    rx_dbm: float
    ber: float  # total bit-error rate src -> dst


class Channel:
    """The medium shared by ``len(params)`` radios, indexed 0..n-1."""

    def __init__(
        self,
        params: list[RadioParams],
        rng: np.random.Generator,
        hub: int | None,
        outages: tuple[tuple[float, float], ...] = (),
    ) -> None:
        self.params = params
        self.outages = tuple((float(a), float(b)) for a, b in outages)
        self.n = len(params)
        self.rng = rng
        self.hub = hub
        self.positions: list[np.ndarray | None] = [None] * self.n
        self._links: dict[tuple[int, int], LinkInfo] = {}
        self._recent: list[Transmission] = []
        self._horizon_s = 2.0 * max(p.max_air_time_s + p.carrier_sense_s + p.turnaround_s for p in params)
        self.busy_time_s = 0.0  # union of carrier-on intervals, all channel indices
        self._busy_until = -np.inf
        self.transmissions = 0
        self.collided = 0  # transmissions overlapped by another on the same channel index
        # called with (tx, collided) as each transmission ends: link-emu's air log
        self.on_finish: Callable[[Transmission, bool], None] | None = None

    # -- geometry ------------------------------------------------------------------------
    def set_position(self, index: int, pos_m) -> None:
        self.positions[index] = None if pos_m is None else np.asarray(pos_m, float).reshape(3)
        self._links = {k: v for k, v in self._links.items() if index not in k}

    def distance_m(self, a: int, b: int) -> float:
        pa, pb = self.positions[a], self.positions[b]
        if pa is None or pb is None:
            return self.params[b].nominal_range_m
        return float(np.linalg.norm(pa - pb))

    def link(self, src: int, dst: int) -> LinkInfo:
        key = (src, dst)
        info = self._links.get(key)
        if info is None:
            ps, pd = self.params[src], self.params[dst]
            rx = analytic.rx_power_dbm(self.distance_m(src, dst), ps)
            audible = ps.channel == pd.channel
            ber = pd.ber
            if pd.link_budget:
                audible = audible and rx >= pd.sensitivity_dbm
                ber = analytic.combine_ber(ber, analytic.ber_from_rx_power(rx, pd))
            info = self._links[key] = LinkInfo(audible, rx, ber)
        return info

    def addressed(self, src: int, dst: int) -> bool:
        return self.hub is None or src == self.hub or dst == self.hub

    # -- carrier sense -------------------------------------------------------------------
    def busy(self, dst: int, t0: float, t1: float) -> bool:
        delay = self.params[dst].sense_delay_s
        for q in self._recent:
            if q.src != dst and q.end_s > t0 and q.start_s + delay <= t1 and self.link(q.src, dst).audible:
                return True
        return False

    # -- transmissions -------------------------------------------------------------------
    def start(self, tx: Transmission) -> None:
        cutoff = tx.start_s - self._horizon_s
        if self._recent and self._recent[0].deaf_end_s < cutoff:
            self._recent = [q for q in self._recent if q.deaf_end_s >= cutoff]
        self._recent.append(tx)
        self.transmissions += 1
        self.busy_time_s += max(0.0, tx.end_s - max(tx.start_s, self._busy_until))
        self._busy_until = max(self._busy_until, tx.end_s)

    def in_outage(self, tx: Transmission) -> bool:
        return any(a < tx.end_s and tx.start_s < b for a, b in self.outages)

    def finish(self, tx: Transmission) -> list[tuple[int, str, LinkInfo, bytes | None]]:
        """Fate of ``tx`` at every other radio: (dst, outcome, link, payload), outcome one of
        ``"ok"``, ``"collision"``, ``"half_duplex"``, ``"bit_errors"``, ``"out_of_range"``,
        ``"outage"``, ``"fixed"`` (delivered after FEC corrected byte errors) or
        ``"corrupted"`` (delivered with bit errors: no radio CRC; ``payload`` is what arrives,
        else None: ``tx.payload``). Unaddressed and other-channel radios are left out."""
        outage = bool(self.outages) and self.in_outage(tx)
        overlapping = [
            q for q in self._recent if q is not tx and q.start_s < tx.end_s and q.deaf_end_s > tx.start_s
        ]
        collided = any(
            q.channel == tx.channel and q.src != tx.src and q.end_s > tx.start_s for q in overlapping
        )
        self.collided += collided
        if self.on_finish is not None:
            self.on_finish(tx, collided)
        fates = []
        for dst in range(self.n):
            if dst == tx.src or self.params[dst].channel != tx.channel or not self.addressed(tx.src, dst):
                continue
            info = self.link(tx.src, dst)
            if not info.audible:
                fates.append((dst, "out_of_range", info, None))
                continue
            if outage:
                fates.append((dst, "outage", info, None))
                continue
            outcome = OK
            for q in overlapping:
                if q.src == dst:  # dst transmitting or turning around during tx
                    outcome = "half_duplex"
                    break
            if outcome == OK:
                for q in overlapping:
                    if (
                        q.src != tx.src
                        and q.channel == tx.channel
                        and q.end_s > tx.start_s
                        and self.link(q.src, dst).audible
                    ):
                        outcome = "collision"
                        break
            payload = None
            if outcome == OK and info.ber > 0.0:
                p = self.params[dst]
                if not p.fec and p.crc_bytes == 0:
                    payload = self._flip_bits(tx.payload, info.ber, p)
                    if payload is None:
                        outcome = "bit_errors"  # the sync word or header: the packet is not found
                    elif payload != tx.payload:
                        outcome = "corrupted"
                    else:
                        payload = None
                else:
                    outcome = self._draw_errors(len(tx.payload), info.ber, p)
            fates.append((dst, outcome, info, payload))
        return fates

    def _flip_bits(self, payload: bytes, ber: float, p: RadioParams) -> bytes | None:
        """The payload as a receiver without a radio CRC gets it: each bit flipped with
        probability ``ber``; an error in the sync word or header loses the packet (None)."""
        rng = self.rng
        if rng.binomial(8 * (p.sync_bytes + p.header_bytes), ber):
            return None
        n = rng.binomial(8 * len(payload), ber)
        if not n:
            return payload
        data = bytearray(payload)
        for bit in rng.choice(8 * len(payload), size=n, replace=False):
            data[bit // 8] ^= 1 << (bit % 8)
        return bytes(data)

    def _draw_errors(self, payload_bytes: int, ber: float, p: RadioParams) -> str:
        rng = self.rng
        if not p.fec:
            bits = 8 * (p.sync_bytes + p.header_bytes + payload_bytes + p.crc_bytes)
            return "bit_errors" if rng.binomial(bits, ber) else OK
        if rng.binomial(8 * p.sync_bytes, ber):
            return "bit_errors"
        t = (p.fec_n - p.fec_k) // 2
        p_byte = 1.0 - (1.0 - ber) ** 8
        errors = rng.binomial(analytic.fec_blocks(payload_bytes, p), p_byte)
        if np.any(errors > t):
            return "bit_errors"
        return "fixed" if np.any(errors) else OK
