"""The analytic link budget: bursts and packets, utilisation, the largest rate and fleet, latency.

Part of the bandwidth/latency budget of the paper's link: 429 MHz MU-2 radios, 4800 bps 2FSK, half duplex, one channel for the fleet; the traffic model these functions implement is
stated in ``link/budget.py``'s docstring (which re-exports them). Each packet costs carrier
sense + air time + turnaround (``analytic.packet_channel_time_s``); queueing is the
Pollaczek-Khinchine M/G/1 mean wait on the shared channel. :func:`max_rate_hz` finds the
largest guidance rate whose utilisation stays under a limit, :func:`slot_times` the channel
times of the slotted schedule (``link.stream_phases``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from link.budget_config import GUIDANCE, BudgetConfig
from link.radio import analytic
from link.stream_phases import SlotTimes


@dataclass
class Burst:
    """Frames one radio writes together, ``rate_hz`` times a second."""

    radio: str  # "ground" or "vehicle"
    rate_hz: float
    frames: list[tuple[str, int]]  # (message name, bytes), in write order
    packets: list[int] = field(default_factory=list)  # payload bytes of each packet

    @property
    def bytes(self) -> int:
        return sum(n for _, n in self.frames)


def pack_frames(sizes: list[int], packet_max: int) -> list[int]:
    """Frame-aware greedy packing (as ``modem.py``): whole frames per packet, big ones split."""
    packets, current = [], 0
    for size in sizes:
        if current and current + size > packet_max:
            packets.append(current)
            current = 0
        while size > packet_max - current:  # only when current == 0 and the frame is too big
            take = packet_max - current
            packets.append(current + take)
            size -= take
            current = 0
        current += size
    if current:
        packets.append(current)
    return packets


def bursts(cfg: BudgetConfig, n_vehicles: int | None = None, guidance_hz: float | None = None) -> list[Burst]:
    """The per-period bursts of the ground radio and of one vehicle radio."""
    n = cfg.n_vehicles if n_vehicles is None else n_vehicles
    out: list[Burst] = []
    ground: dict[float, list] = {}
    for name, rate in cfg.uplink.items():
        ground.setdefault(cfg.rate(rate, guidance_hz), []).append(("uplink", name))
    for name, rate in cfg.ground.items():
        ground.setdefault(cfg.rate(rate, guidance_hz), []).append(("ground", name))
    for rate, items in ground.items():
        frames = []
        for _vehicle in range(n):  # per vehicle, its uplink messages in order
            frames += [(name, cfg.frame(name)) for kind, name in items if kind == "uplink"]
        frames += [(name, cfg.frame(name)) for kind, name in items if kind == "ground"]
        out.append(Burst("ground", rate, frames))
    vehicle: dict[float, list] = {}
    for name, rate in cfg.downlink.items():
        vehicle.setdefault(cfg.rate(rate, guidance_hz), []).append((name, cfg.frame(name)))
    for rate, frames in vehicle.items():
        out.append(Burst("vehicle", rate, frames))
    for b in out:
        b.packets = pack_frames([s for _, s in b.frames], cfg.radio.packet_max_bytes)
    return out


def copies(b: Burst, n: int) -> int:
    return 1 if b.radio == "ground" else n


def utilisation(
    cfg: BudgetConfig, n_vehicles: int | None = None, guidance_hz: float | None = None
) -> tuple[float, float]:
    """(with overheads, zero overhead) fraction of channel time used."""
    n = cfg.n_vehicles if n_vehicles is None else n_vehicles
    p = cfg.radio
    rho = rho0 = 0.0
    for b in bursts(cfg, n, guidance_hz):
        k = copies(b, n) * b.rate_hz
        rho += k * sum(analytic.packet_channel_time_s(s, p) for s in b.packets)
        rho0 += k * b.bytes * 8.0 / p.air_bps
    return rho, rho0


def guidance_bytes_per_vehicle(cfg: BudgetConfig) -> int:
    """Bytes per guidance update per vehicle: its guidance-rate uplink + downlink frames."""
    up = sum(cfg.frame(n) for n, r in cfg.uplink.items() if r == GUIDANCE)
    down = sum(cfg.frame(n) for n, r in cfg.downlink.items() if r == GUIDANCE)
    return up + down


def physical_limit_hz(cfg: BudgetConfig, n_vehicles: int | None = None) -> float:
    """Largest guidance rate with zero overhead and no other traffic:
    (air_bps / 8) / (n x guidance bytes per vehicle)."""
    n = cfg.n_vehicles if n_vehicles is None else n_vehicles
    per = guidance_bytes_per_vehicle(cfg)
    return math.inf if per == 0 else cfg.radio.air_bps / 8.0 / (n * per)


def max_rate_hz(
    cfg: BudgetConfig,
    limit: float = 1.0,
    zero_overhead: bool = False,
    n_vehicles: int | None = None,
    step_hz: float = 0.001,
) -> float:
    """Largest guidance rate (on a ``step_hz`` grid) whose utilisation stays <= ``limit``.

    The utilisation grows with the guidance rate (the guidance bursts are sent more often),
    except at the rates of the other messages, where the guidance frames join their bursts and
    share their packets. So: a bisection over the grid for the first, and a look at each of
    those few rates for the second; the same answer as trying every grid rate up to the
    physical limit, in ~40 evaluations instead of up to top / step_hz (one per mHz: minutes
    for a fast radio)."""
    top = physical_limit_hz(cfg, n_vehicles)
    if math.isinf(top):
        return math.inf
    k_max = int(top / step_hz) + 1  # the grid is step_hz * (1 .. k_max)

    def fits(k: int) -> bool:
        rho, rho0 = utilisation(cfg, n_vehicles, k * step_hz)
        return (rho0 if zero_overhead else rho) <= limit + 1e-12

    fixed = {
        float(r) for table in (cfg.uplink, cfg.downlink, cfg.ground) for r in table.values() if r != GUIDANCE
    }
    shared = {
        k
        for r in fixed
        for k in range(int(r / step_hz) - 1, int(r / step_hz) + 2)
        if 1 <= k <= k_max and k * step_hz in fixed
    }
    lo, hi = 0, k_max + 1  # lo fits (0: none yet), hi does not, among the grid rates not shared
    while hi - lo > 1:
        mid = (lo + hi) // 2
        probe = next((k for k in range(mid, hi) if k not in shared), None)
        if probe is None:
            probe = next((k for k in range(mid - 1, lo, -1) if k not in shared), None)
        if probe is None:
            break
        if fits(probe):
            lo = probe
        else:
            hi = probe
    best = max([lo, *(k for k in shared if k > lo and fits(k))])
    return best * step_hz if best else 0.0


def max_vehicles(cfg: BudgetConfig, limit: float = 1.0, cap: int = 1000) -> int:
    n = 0
    while n < cap and utilisation(cfg, n + 1)[0] <= limit + 1e-12:
        n += 1
    return n


def direction(radio: str) -> str:
    """Row label suffix: "up" for ground -> vehicle, "down" for vehicle -> ground."""
    return "up" if radio == "ground" else "down"


def latency_table(cfg: BudgetConfig) -> dict[str, dict]:
    """Expected latency per message type (s): deterministic parts and the M/G/1 mean wait."""
    p = cfg.radio
    n = cfg.n_vehicles
    bl = bursts(cfg)
    lam = es2 = rho = 0.0
    for b in bl:
        k = copies(b, n) * b.rate_hz
        for s in b.packets:
            t = analytic.packet_channel_time_s(s, p)
            lam += k
            es2 += k * t * t
            rho += k * t
    wq = math.inf if rho >= 1 else es2 / (2.0 * (1.0 - rho))
    bt = p.uart_byte_s
    table: dict[str, dict] = {}
    for b in bl:
        # walk the burst's packets as the modem sends them back to back
        sizes, offsets = [], []
        t_free = -math.inf
        tx_end = []
        pos = 0
        for i, size in enumerate(b.packets):
            pos += size
            ready = pos * bt + (p.flush_gap_s if i == len(b.packets) - 1 else 0.0)
            start = max(ready, t_free + p.turnaround_s + analytic.back_to_back_gap_s(p)) + p.carrier_sense_s
            end = start + p.air_time_s(size)
            tx_end.append(end)
            t_free = end
            sizes.append(size)
            offsets.append(pos - size)
        # frame -> (packet index, end offset inside packet)
        pos = 0
        pkt, inside = 0, 0
        placement = []
        for name, size in b.frames:
            remaining = size
            while remaining:
                room = b.packets[pkt] - inside
                take = min(room, remaining)
                inside += take
                remaining -= take
                if inside == b.packets[pkt] and remaining:
                    pkt, inside = pkt + 1, 0
            placement.append((name, pkt, inside))
            if inside == b.packets[pkt] and pkt + 1 < len(b.packets):
                pkt, inside = pkt + 1, 0
        for name, i, end_in_pkt in placement:
            fixed = tx_end[i] + end_in_pkt * bt
            row = table.setdefault(f"{name} {direction(b.radio)}", {"fixed_s": 0.0})
            if fixed >= row["fixed_s"]:
                row.update(
                    fixed_s=fixed,
                    queueing_s=wq,
                    total_s=fixed + wq,
                    packet_bytes=sizes[i],
                    radio=b.radio,
                    rate_hz=b.rate_hz,
                )
    return table


SLOT_MARGIN_S = 0.02  # assumed: the station's margin after the last report (process wake-up jitter)


def slot_times(cfg: BudgetConfig, loop_tick_s: float, margin_s: float = SLOT_MARGIN_S) -> SlotTimes | None:
    """The channel times of the slotted schedule at the guidance rate (``link.stream_phases``).

    From the budget's bursts at the guidance rate: the ground's (its UART in, flush gap and each
    packet's channel time) and one vehicle's (the same, split into the lead before its radio
    keys up and the packets' channel time), and the tail after the last report: its UART out,
    one vehicle loop tick (``loop_tick_s``: a report leaves at the first tick on or after its
    due time) and ``margin_s``. None without a burst of each at the guidance rate.
    """
    p = cfg.radio
    at_rate = [b for b in bursts(cfg) if math.isclose(b.rate_hz, cfg.guidance_rate_hz)]
    ground = [b for b in at_rate if b.radio == "ground"]
    vehicle = [b for b in at_rate if b.radio == "vehicle"]
    if not ground or not vehicle:
        return None
    g, v = ground[0], vehicle[0]
    return SlotTimes(
        ground_burst_s=g.bytes * p.uart_byte_s
        + p.flush_gap_s
        + sum(analytic.packet_channel_time_s(k, p) for k in g.packets),
        report_lead_s=v.bytes * p.uart_byte_s + p.flush_gap_s,
        report_channel_s=sum(analytic.packet_channel_time_s(k, p) for k in v.packets),
        tail_s=v.bytes * p.uart_byte_s + loop_tick_s + margin_s,
    )
