"""The link budget: what the fleet's MAVLink traffic costs on the radio channel, analytically.

Owns the wire sizes of the messages, the traffic per radio, channel utilisation, the largest
feasible guidance rate and fleet size, the expected latency per message type, and a verdict.
Optionally checks itself against the emulator (``simulate``) on the scheduler's virtual clock.
The link is the paper's link: 429 MHz MU-2 radios, 4800 bps 2FSK, half duplex, one channel for the fleet.

This module holds the traffic model (below), :class:`BudgetReport` and :func:`compute`; the
parts live in ``budget_config.py`` (wire sizes, :class:`BudgetConfig`), ``budget_analytic.py``
(bursts, utilisation, ``max_rate_hz``, latency, slot times), ``budget_simulate.py`` (the
emulator check) and ``budget_report.py`` (the text report), and their public names are
re-exported here.

Traffic model (stated in every report):

* The ground radio sends each ``uplink`` message once per vehicle, plus its own ``ground``
  messages; each vehicle radio sends its ``downlink`` messages. Rates are Hz or "guidance".
* Messages of one radio with equal rates are written back-to-back (one burst per period) and
  the frame-aware modem packs a burst into as few packets as whole frames allow
  (<= ``packet_max_bytes``); streams of different rates go in separate packets.
* Each packet costs carrier sense + air time + turnaround (``analytic.packet_channel_time_s``);
  "zero overhead" counts only the MAVLink bytes at ``air_bps``.
* Wire sizes: MAVLink 1 = 8 + payload; MAVLink 2 = 12 + payload with extension fields
  truncated as zeros (``mavlink_extensions`` counts them), + 13 when signed. MAVLink 2 also
  truncates trailing zero bytes of the base payload, so real frames can be shorter; the
  budget does not count on that (conservative).
* Latency of a message: the frame last in its burst, from the host's write to the last byte
  out of the far UART: UART in + flush gap + queueing + carrier sense + air time + UART out.
  Queueing is the Pollaczek-Khinchine M/G/1 mean wait on the shared channel,
  ``Wq = sum(lambda_i E[S_i^2]) / (2 (1 - rho))``, treating packets as Poisson arrivals
  (conservative for periodic traffic); collisions and backoff are not in it (see simulate).
* RADIO_STATUS is injected by each modem to its own host and never goes on air.
"""

from __future__ import annotations

from pymavlink.dialects.v10 import common as mavlink1

from link.budget_analytic import (
    SLOT_MARGIN_S,
    Burst,
    bursts,
    copies,
    direction,
    guidance_bytes_per_vehicle,
    latency_table,
    max_rate_hz,
    max_vehicles,
    pack_frames,
    physical_limit_hz,
    slot_times,
    utilisation,
)
from link.budget_config import (
    DEFAULT_DOWNLINK,
    DEFAULT_GROUND,
    DEFAULT_UPLINK,
    GUIDANCE,
    KNOWN_EXTENSION_BYTES,
    SIGNATURE,
    V1_OVERHEAD,
    V2_OVERHEAD,
    BudgetConfig,
    BudgetError,
    frame_bytes,
    message_class,
    with_radio,
)
from link.budget_report import BudgetReport, format_report
from link.budget_simulate import MAX_SIMULATED_WRITES, PHASES, sample_frame, simulate, simulated_writes
from link.radio import analytic

__all__ = [
    "DEFAULT_DOWNLINK",
    "DEFAULT_GROUND",
    "DEFAULT_UPLINK",
    "GUIDANCE",
    "KNOWN_EXTENSION_BYTES",
    "MAX_SIMULATED_WRITES",
    "PHASES",
    "SIGNATURE",
    "SLOT_MARGIN_S",
    "V1_OVERHEAD",
    "V2_OVERHEAD",
    "BudgetConfig",
    "BudgetError",
    "BudgetReport",
    "Burst",
    "bursts",
    "compute",
    "direction",
    "format_report",
    "frame_bytes",
    "guidance_bytes_per_vehicle",
    "latency_table",
    "max_rate_hz",
    "max_vehicles",
    "pack_frames",
    "physical_limit_hz",
    "sample_frame",
    "simulate",
    "simulated_writes",
    "slot_times",
    "utilisation",
    "with_radio",
]


def compute(cfg: BudgetConfig) -> BudgetReport:
    """The whole budget for ``cfg``."""
    names = dict.fromkeys(list(cfg.uplink) + list(cfg.downlink) + list(cfg.ground))
    sizes = {}
    for name in names:
        row = {
            "v1": frame_bytes(name, 1) if message_class(mavlink1, name) else None,
            "v2": frame_bytes(name, 2),
            "v2_signed": frame_bytes(name, 2, True),
            "used": cfg.frame(name),
        }
        sizes[name] = row
    per_radio = []
    p = cfg.radio
    for b in bursts(cfg):
        per_radio.append(
            {
                "radio": b.radio,
                "rate_hz": b.rate_hz,
                "frames": [n for n, _ in b.frames],
                "burst_bytes": b.bytes,
                "packets": b.packets,
                "copies": copies(b, cfg.n_vehicles),
                "channel_s_per_burst": sum(analytic.packet_channel_time_s(s, p) for s in b.packets),
            }
        )
    rho, rho0 = utilisation(cfg)
    verdict = (
        "FITS"
        if rho <= cfg.max_utilisation
        else "MARGINAL (fits the channel, not the design limit)"
        if rho < 1
        else "DOES NOT FIT"
    )
    return BudgetReport(
        cfg,
        sizes,
        per_radio,
        rho,
        rho0,
        physical_limit_hz(cfg),
        max_rate_hz(cfg, 1.0, zero_overhead=True),
        max_rate_hz(cfg, 1.0),
        max_rate_hz(cfg, cfg.max_utilisation),
        max_vehicles(cfg, 1.0),
        max_vehicles(cfg, cfg.max_utilisation),
        latency_table(cfg),
        verdict,
        1.0 - rho,
    )
