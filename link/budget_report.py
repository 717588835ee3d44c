"""The link budget's result: :class:`BudgetReport` (what ``link.budget.compute`` finds) and its
readable text, :func:`format_report`.

Part of the bandwidth/latency budget of the paper's link: 429 MHz MU-2 radios, 4800 bps 2FSK, half duplex, one channel for the fleet: the inputs, the wire sizes, the traffic per
radio, the utilisation and the largest guidance rate and fleet, the latency per message type,
the emulator check when run, and the verdict; its tables laid out by rich (``link.text_table``).
"""

from __future__ import annotations

from dataclasses import dataclass

from link.budget_analytic import guidance_bytes_per_vehicle
from link.budget_config import BudgetConfig
from link.text_table import text_table


@dataclass
class BudgetReport:
    cfg: BudgetConfig
    sizes: dict[str, dict]
    per_radio: list[dict]
    utilisation: float
    utilisation_zero_overhead: float
    physical_limit_hz: float
    max_rate_zero_overhead_hz: float
    max_rate_hz: float
    max_rate_design_hz: float
    max_vehicles: int
    max_vehicles_design: int
    latency: dict[str, dict]
    verdict: str
    headroom: float
    simulation: dict | None = None

    def to_dict(self) -> dict:
        d = {
            k: getattr(self, k)
            for k in (
                "sizes",
                "per_radio",
                "utilisation",
                "utilisation_zero_overhead",
                "physical_limit_hz",
                "max_rate_zero_overhead_hz",
                "max_rate_hz",
                "max_rate_design_hz",
                "max_vehicles",
                "max_vehicles_design",
                "latency",
                "verdict",
                "headroom",
                "simulation",
            )
        }
        c = self.cfg
        d["inputs"] = {
            "n_vehicles": c.n_vehicles,
            "guidance_rate_hz": c.guidance_rate_hz,
            "mavlink_version": c.mavlink_version,
            "signing": c.signing,
            "mavlink_extensions": c.mavlink_extensions,
            "max_utilisation": c.max_utilisation,
            "uplink": c.uplink,
            "downlink": c.downlink,
            "ground": c.ground,
            **({"onboard": True} if c.onboard else {}),
            "air_bps": c.radio.air_bps,
            "fec": c.radio.fec,
        }
        return d


def format_report(rep: BudgetReport) -> str:
    """The report as readable text, its tables laid out by rich (``link.text_table``)."""
    c, p = rep.cfg, rep.cfg.radio
    L = []
    add = L.append
    add(
        f"Link budget: {c.n_vehicles} vehicles, guidance {c.guidance_rate_hz:g} Hz, MAVLink {c.mavlink_version}"
        f"{' signed' if c.signing else ''}, air {p.air_bps:g} bps{' + RS(255,247) FEC' if p.fec else ''},"
        f" UART {p.uart_baud} baud, channel {p.channel} ({p.frequency_hz / 1e6:.4f} MHz)"
    )
    if c.onboard:
        add(
            "Onboard guidance: the vehicles evaluate the field; the uplink carries no setpoints, and the"
            ' "guidance" rate below is the vehicles\' report rate (what their loop closes on)'
        )
    add("")
    add("Wire size per frame (bytes)")
    L += text_table(
        ("message", "v1", "v2", "v2+sig", "used"),
        [
            (name, "-" if s["v1"] is None else s["v1"], s["v2"], s["v2_signed"], s["used"])
            for name, s in rep.sizes.items()
        ],
        right=(1, 2, 3, 4),
    )
    add(
        "  (MAVLink 2 truncates trailing zero payload bytes, so real frames can be shorter;"
        " signing adds 13 B; RADIO_STATUS is injected locally and never goes on air)"
    )
    add("")
    add(
        f"Per packet: {p.preamble_bytes}+{p.sync_bytes}+{p.header_bytes}+{p.crc_bytes} B framing"
        f", carrier sense {p.carrier_sense_s * 1e3:g} ms, turnaround {p.turnaround_s * 1e3:g} ms;"
        f" air time of a full {p.packet_max_bytes} B packet {p.air_time_s(p.packet_max_bytes) * 1e3:.1f} ms"
    )
    add("Traffic (bursts = frames written together; frame-aware packing into packets):")
    L += text_table(
        ("radio", "rate Hz", "burst B", "in packets B", "channel per burst ms"),
        [
            (
                "ground radio" if r["radio"] == "ground" else f"each vehicle (x{r['copies']})",
                f"{r['rate_hz']:.3g}",
                r["burst_bytes"],
                r["packets"],
                f"{r['channel_s_per_burst'] * 1e3:.1f}",
            )
            for r in rep.per_radio
        ],
        right=(1, 2, 4),
    )
    add("")
    add(
        f"Channel utilisation: {rep.utilisation * 100:.1f}% with overheads,"
        f" {rep.utilisation_zero_overhead * 100:.1f}% zero-overhead (MAVLink bytes x 8 / air_bps)"
    )
    gb = guidance_bytes_per_vehicle(c)
    add(
        f"Physical limit (zero overhead, guidance frames only, {gb} B per vehicle per update):"
        f" {rep.physical_limit_hz:.3f} Hz for {c.n_vehicles} vehicles = {p.air_bps / 8:g} B/s / ({c.n_vehicles} x {gb} B)"
    )
    what = "report" if c.onboard else "guidance"
    add(f"Largest {what} rate, zero overhead, all streams:  {rep.max_rate_zero_overhead_hz:.3f} Hz")
    add(f"Largest {what} rate with the modelled overheads:  {rep.max_rate_hz:.3f} Hz (utilisation 100%)")
    add(
        f"                         at the design limit {c.max_utilisation * 100:.0f}%:   {rep.max_rate_design_hz:.3f} Hz"
    )
    add(
        f"Largest fleet at {c.guidance_rate_hz:g} Hz: {rep.max_vehicles} vehicles (100%),"
        f" {rep.max_vehicles_design} within the design limit"
    )
    add("")
    add(
        "Expected latency (s), up = ground->vehicle, down = vehicle->ground, for the frame last in its burst:"
    )
    add("  fixed = UART in + flush gap + carrier sense + air + UART out;")
    add(
        "  queueing = Pollaczek-Khinchine M/G/1 mean wait on the shared channel (Poisson packets;"
        " collisions not included)"
    )
    L += text_table(
        ("message", "fixed", "queueing", "total", "radio", "packet B"),
        [
            (
                name,
                f"{row['fixed_s']:.3f}",
                f"{row['queueing_s']:.3f}",
                f"{row['total_s']:.3f}",
                row["radio"],
                row["packet_bytes"],
            )
            for name, row in rep.latency.items()
        ],
        right=(1, 2, 3, 5),
    )
    if rep.simulation:
        s = rep.simulation
        add("")
        add(
            f"Emulator check ({s['duration_s']:g} s on a virtual clock, seed {s['seed']}, {s['phases']} vehicle phases):"
            f" utilisation {s['utilisation'] * 100:.1f}%, {s['transmissions']} packets,"
            f" {s['collided_transmissions']} collided, drops { ({k: v for k, v in s['drops'].items() if v}) }"
        )
        lost = sum(s["drops"].values())
        if lost > 0.01 * s["transmissions"]:
            add(
                f"  WARNING: {lost} packet receptions lost ({', '.join(k for k, v in s['drops'].items() if v)})"
                f" with {s['phases']} vehicle phases: radios keying up within the sensing delay collide;"
                " schedule the vehicles' sends (--phases staggered: vehicle i at i/(n+1) of the period)"
            )
        add("  measured latency (s):")
        L += text_table(
            ("message", "mean", "p50", "p95", "n"),
            [
                (name, f"{row['mean_s']:.3f}", f"{row['p50_s']:.3f}", f"{row['p95_s']:.3f}", row["count"])
                for name, row in sorted(s["latency"].items())
            ],
            right=(1, 2, 3, 4),
        )
    add("")
    add(
        f"Verdict: {rep.verdict}: {rep.utilisation * 100:.1f}% of the channel,"
        f" headroom {rep.headroom * 100:.1f}% (design limit {c.max_utilisation * 100:.0f}%)"
    )
    return "\n".join(L)
