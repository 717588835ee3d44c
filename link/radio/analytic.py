"""Closed-form link formulas shared by the channel model, the budget and the tests.

Owns: packet air time and channel occupancy, the isolated-frame latency, single-sender
saturation throughput, free-space path loss at 429 MHz, the bit-error rate a received power
implies, and the packet success probability with and without RS(255,247) FEC.

Models used (stated so the budget can quote them):

* Air time: ``(preamble + sync + coded(header + payload + CRC)) x 8 / air_bps``; each packet
  also costs ``carrier_sense_s`` before and ``turnaround_s`` after it.
* Free-space path loss: ``FSPL = 20 log10(4 pi d f / c)`` dB.
* Bit errors from received power: non-coherent 2FSK, ``BER = 0.5 exp(-Eb/N0 / 2)``, with
  Eb/N0 anchored so that ``BER = ber_at_sensitivity`` at ``sensitivity_dbm``.
* Packet errors: independent bit errors; without FEC a packet survives only with zero errors
  in sync + header + payload + CRC; with FEC each RS block (<= k data bytes + n-k parity)
  survives up to (n-k)/2 byte errors, the sync word is uncoded.
"""

from __future__ import annotations

import math

from link.radio.params import RadioParams

SPEED_OF_LIGHT_MPS = 299_792_458.0


def packet_channel_time_s(payload_bytes: int, p: RadioParams) -> float:
    """Channel time one packet costs its sender: carrier sense + air time + turnaround."""
    return p.carrier_sense_s + p.air_time_s(payload_bytes) + p.turnaround_s


def isolated_frame_latency_s(frame_bytes: int, p: RadioParams) -> float:
    """Latency of one frame on an idle link, first byte into the sending UART to last byte
    out of the receiving one: UART in + flush gap + carrier sense + air time + UART out.

    Exact for the model when the frame fits one packet and nothing else is queued.
    """
    if frame_bytes > p.packet_max_bytes:
        raise ValueError(f"frame of {frame_bytes} B does not fit one {p.packet_max_bytes} B packet")
    uart = frame_bytes * p.uart_byte_s
    return uart + p.flush_gap_s + p.carrier_sense_s + p.air_time_s(frame_bytes) + uart


def back_to_back_gap_s(p: RadioParams) -> float:
    """Mean wait between the end of a radio's turnaround and its next carrier sense when it
    has more queued: the random post-TX backoff (its mean), or 0 without one."""
    return p.mean_backoff_s if p.post_tx_backoff else 0.0


def saturation_throughput_Bps(p: RadioParams, payload_bytes: int | None = None) -> float:
    """Payload bytes/s one sender achieves (mean) with a full buffer and an otherwise idle
    channel: back-to-back packets of ``payload_bytes`` (default: full packets), each cycle
    being carrier sense + air time + turnaround + the mean post-TX backoff.
    """
    n = p.packet_max_bytes if payload_bytes is None else payload_bytes
    return n / (packet_channel_time_s(n, p) + back_to_back_gap_s(p))


def fspl_db(distance_m: float, frequency_hz: float) -> float:
    """Free-space path loss in dB (distance floored at 1 m)."""
    d = max(distance_m, 1.0)
    return 20.0 * math.log10(4.0 * math.pi * d * frequency_hz / SPEED_OF_LIGHT_MPS)


def rx_power_dbm(distance_m: float, p: RadioParams) -> float:
    """Received power over free space between two such radios."""
    return p.tx_power_dbm + 2.0 * p.antenna_gain_dbi - p.extra_loss_db - fspl_db(distance_m, p.frequency_hz)


def ber_from_rx_power(rx_dbm: float, p: RadioParams) -> float:
    """Non-coherent 2FSK BER at ``rx_dbm``, anchored at the receiver's sensitivity."""
    ebn0_at_sens = -2.0 * math.log(2.0 * p.ber_at_sensitivity)
    ebn0 = ebn0_at_sens * 10.0 ** ((rx_dbm - p.sensitivity_dbm) / 10.0)
    return min(0.5, 0.5 * math.exp(-ebn0 / 2.0))


def combine_ber(a: float, b: float) -> float:
    """BER of two independent error sources."""
    return 1.0 - (1.0 - a) * (1.0 - b)


def fec_blocks(payload_bytes: int, p: RadioParams) -> list[int]:
    """Sizes (data + parity bytes) of the RS blocks covering header + payload + CRC."""
    m = p.header_bytes + payload_bytes + p.crc_bytes
    blocks = []
    while m > 0:
        k = min(m, p.fec_k)
        blocks.append(k + p.fec_n - p.fec_k)
        m -= k
    return blocks


def packet_success_prob(payload_bytes: int, ber: float, p: RadioParams) -> float:
    """Probability a packet of ``payload_bytes`` survives independent bit errors at ``ber``."""
    if ber <= 0.0:
        return 1.0
    if not p.fec:
        bits = 8 * (p.sync_bytes + p.header_bytes + payload_bytes + p.crc_bytes)
        return (1.0 - ber) ** bits
    t = (p.fec_n - p.fec_k) // 2
    p_byte = 1.0 - (1.0 - ber) ** 8
    prob = (1.0 - ber) ** (8 * p.sync_bytes)
    for n_block in fec_blocks(payload_bytes, p):  # P(at most t byte errors in the block)
        prob *= sum(math.comb(n_block, i) * p_byte**i * (1.0 - p_byte) ** (n_block - i) for i in range(t + 1))
    return prob


def rssi_sik_units(dbm: float) -> int:
    """dBm -> the SiK RSSI scale that RADIO_STATUS carries (dBm ~= rssi / 1.9 - 127, SiK docs)."""
    return int(min(255, max(0, round((dbm + 127.0) * 1.9))))
