"""What the link reports, per radio: bytes, air time, queue depth, drops by cause, latency.

Owns the counters only; the modem and channel update them. Memory is bounded: latency keeps
running totals plus the most recent ``LATENCY_WINDOW`` samples per message type.

Drop causes (``DROP_CAUSES``):

* ``overflow``      host bytes lost because the modem buffer was full (no RTS/CTS)
* ``host_overflow`` host bytes lost because the host-side queue was full (CTS held off longer
                    than the host could buffer; a runner that cannot block its writer, e.g. UDP)
* ``rx_overflow``   a received packet lost because the modem's air->host buffer was full
* ``collision``     a packet lost at this receiver because another audible carrier overlapped
* ``bit_errors``    a packet lost at this receiver to bit errors (BER and/or link budget)
* ``half_duplex``   a packet missed because this radio was transmitting or turning around
* ``out_of_range``  a packet addressed to this radio arrived below its sensitivity
* ``outage``        a packet on air during a radio outage (``[[fault]] radio_outage``)

Not a drop: ``corrupted_packets``, delivered with bit errors by a modem without a CRC
(``crc_bytes = 0``), for the MAVLink checksum to catch.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

LATENCY_WINDOW = 4096
DROP_CAUSES = (
    "overflow",
    "host_overflow",
    "rx_overflow",
    "collision",
    "bit_errors",
    "half_duplex",
    "out_of_range",
    "outage",
)
BYTE_DROPS = ("overflow", "host_overflow")  # counted in bytes; the others in packets


LATENCY_NAMES_KEPT = 64  # message names with their own latency figures; the rest share "OTHER"


class LatencyStats:
    """Latency samples of one message type (seconds)."""

    def __init__(self) -> None:
        self.count = 0
        self.total_s = 0.0
        self.min_s = float("inf")
        self.max_s = 0.0
        self.recent: deque[float] = deque(maxlen=LATENCY_WINDOW)

    def add(self, latency_s: float) -> None:
        self.count += 1
        self.total_s += latency_s
        self.min_s = min(self.min_s, latency_s)
        self.max_s = max(self.max_s, latency_s)
        self.recent.append(latency_s)

    def summary(self) -> dict:
        if not self.count:
            return {"count": 0}
        arr = np.fromiter(self.recent, float)
        p50, p95, p99 = np.percentile(arr, [50, 95, 99])
        return {
            "count": self.count,
            "mean_s": self.total_s / self.count,
            "min_s": self.min_s,
            "p50_s": float(p50),
            "p95_s": float(p95),
            "p99_s": float(p99),
            "max_s": self.max_s,
        }


@dataclass
class RadioMetrics:
    """Counters of one radio. Bytes are MAVLink/host bytes (payload), not air bytes."""

    bytes_offered: int = 0  # host -> modem, as written by the host
    bytes_accepted: int = 0  # entered the modem buffer through the UART
    bytes_sent: int = 0  # put on air as packet payload
    packets_sent: int = 0
    bytes_delivered: int = 0  # air -> this radio's host, out of its UART
    bytes_injected: int = 0  # RADIO_STATUS bytes this modem wrote to its own host
    packets_received: int = 0  # addressed packets received intact
    air_time_s: float = 0.0  # carrier-on time of this radio's transmitter
    busy_senses: int = 0  # carrier sense found the channel busy
    backoffs: int = 0
    holds: int = 0  # ARIB transmit-time limit pauses
    cts_deasserts: int = 0
    queue_max_bytes: int = 0
    queue_samples: int = 0
    queue_sum_bytes: int = 0
    fec_fixed: int = 0  # packets with byte errors that FEC corrected (RADIO_STATUS.fixed)
    corrupted_packets: int = 0  # delivered with bit errors (no radio CRC: crc_bytes = 0)
    drops: dict[str, int] = field(default_factory=lambda: {c: 0 for c in DROP_CAUSES})
    latency: dict[str, LatencyStats] = field(default_factory=dict)

    def drop(self, cause: str, n: int = 1) -> None:
        self.drops[cause] += n

    def sample_queue(self, depth_bytes: int) -> None:
        self.queue_samples += 1
        self.queue_sum_bytes += depth_bytes
        self.queue_max_bytes = max(self.queue_max_bytes, depth_bytes)

    def add_latency(self, name: str, latency_s: float) -> None:
        if name not in self.latency and len(self.latency) >= LATENCY_NAMES_KEPT:
            name = "OTHER"  # bounded: invented message ids on the wire do not grow the table
        stats = self.latency.get(name)
        if stats is None:
            stats = self.latency[name] = LatencyStats()
        stats.add(latency_s)

    @property
    def rx_errors(self) -> int:
        """Packets this receiver lost to collisions and bit errors (RADIO_STATUS.rxerrors)."""
        return self.drops["collision"] + self.drops["bit_errors"]

    def summary(self, elapsed_s: float, queue_now_bytes: int) -> dict:
        return {
            "bytes_offered": self.bytes_offered,
            "bytes_accepted": self.bytes_accepted,
            "bytes_sent": self.bytes_sent,
            "packets_sent": self.packets_sent,
            "bytes_delivered": self.bytes_delivered,
            "bytes_injected": self.bytes_injected,
            "packets_received": self.packets_received,
            "air_time_s": self.air_time_s,
            "air_utilisation": self.air_time_s / elapsed_s if elapsed_s > 0 else 0.0,
            "queue_bytes": queue_now_bytes,
            "queue_max_bytes": self.queue_max_bytes,
            "queue_mean_bytes": self.queue_sum_bytes / self.queue_samples if self.queue_samples else 0.0,
            "busy_senses": self.busy_senses,
            "backoffs": self.backoffs,
            "holds": self.holds,
            "cts_deasserts": self.cts_deasserts,
            "fec_fixed": self.fec_fixed,
            "corrupted_packets": self.corrupted_packets,
            "drops": dict(self.drops),
            "latency": {name: s.summary() for name, s in sorted(self.latency.items())},
        }
