"""The link budget: what the fleet's MAVLink traffic costs on the radio channel, analytically.

Owns the wire sizes of the messages, the traffic per radio, channel utilisation, the largest
feasible guidance rate and fleet size, the expected latency per message type, and a verdict.
Optionally checks itself against the emulator (``simulate``) on the scheduler's virtual clock.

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

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from link.radio import analytic
from link.radio.network import RadioNetwork
from link.radio.params import RadioParams
from link.scheduler import PRIORITY_DELIVERY, Scheduler
from link.stream_phases import ALIGNED_JITTER_S, SlotTimes, stream_phases_s
from link.text_table import text_table
from link.validate import Check, ParamError, is_number

GUIDANCE = "guidance"
V1_OVERHEAD, V2_OVERHEAD, SIGNATURE = 8, 12, 13
# Extension bytes newer common.xml defines that an older installed pymavlink may lack.
KNOWN_EXTENSION_BYTES = {"SET_ATTITUDE_TARGET": 12}  # thrust_body[3] (hardware.md)
DEFAULT_UPLINK = {"SET_ATTITUDE_TARGET": GUIDANCE}
DEFAULT_DOWNLINK = {"GLOBAL_POSITION_INT": GUIDANCE, "HEARTBEAT": 1.0}
DEFAULT_GROUND = {"HEARTBEAT": 1.0}


class BudgetError(ParamError):
    """Bad budget input; the message names the key (``field``: the BudgetConfig field)."""


def _message_class(dialect, name: str):
    return getattr(dialect, f"MAVLink_{name.lower()}_message", None)


def frame_bytes(name: str, mavlink_version: int = 2, signing: bool = False, extensions: bool = False) -> int:
    """Wire size of one frame of message ``name`` (see the module docstring for the rules)."""
    cls2 = _message_class(mavlink2, name)
    if cls2 is None:
        raise BudgetError(f"unknown MAVLink message {name!r}")
    cls1 = _message_class(mavlink1, name)
    base = cls1.unpacker.size if cls1 is not None else cls2.unpacker.size
    if mavlink_version == 1:
        if cls1 is None:
            raise BudgetError(f"message {name!r} does not exist in MAVLink 1")
        if signing:
            raise BudgetError("signing: MAVLink 1 frames cannot be signed", "signing")
        return V1_OVERHEAD + base
    if mavlink_version != 2:
        raise BudgetError(f"mavlink_version: must be 1 or 2, got {mavlink_version!r}", "mavlink_version")
    ext = max(cls2.unpacker.size - base, KNOWN_EXTENSION_BYTES.get(name.upper(), 0))
    return V2_OVERHEAD + base + (ext if extensions else 0) + (SIGNATURE if signing else 0)


@dataclass
class BudgetConfig:
    """Inputs of the budget (the fleet's ``[link]`` keys, documented in hil/fleet/)."""

    n_vehicles: int = 3
    guidance_rate_hz: float = 1.0
    mavlink_version: int = 2
    signing: bool = False
    mavlink_extensions: bool = False
    max_utilisation: float = 0.8  # assumed design limit: headroom for retries, jitter, collisions
    uplink: dict = field(default_factory=lambda: dict(DEFAULT_UPLINK))
    downlink: dict = field(default_factory=lambda: dict(DEFAULT_DOWNLINK))
    ground: dict = field(default_factory=lambda: dict(DEFAULT_GROUND))
    radio: RadioParams = field(default_factory=RadioParams)

    def __post_init__(self) -> None:
        check = Check(self, error=BudgetError)
        check.integer("n_vehicles", ge=1)
        check.number("guidance_rate_hz", gt=0, label="guidance_rate_hz:")
        check.number("max_utilisation", gt=0, le=1, label="max_utilisation:")
        for key in ("uplink", "downlink", "ground"):
            table = getattr(self, key)
            check.rule(isinstance(table, dict), f"{key}: must be a table of message = rate_hz", key)
            for name, rate in table.items():
                check.rule(
                    rate == GUIDANCE or (is_number(rate) and rate > 0),
                    f'{key}.{name}: rate must be > 0 Hz or "guidance", got {rate!r}',
                    key,
                )
                try:
                    frame_bytes(name, self.mavlink_version, self.signing, self.mavlink_extensions)
                except BudgetError as exc:
                    if exc.field is not None:  # mavlink_version, signing: the setting, not the table
                        raise
                    check.fail(f"{key}.{name}: {exc}", key)

    @classmethod
    def from_table(
        cls,
        budget: dict,
        radio: RadioParams,
        n_vehicles: int,
        where: str = "[link]",
        base: BudgetConfig | None = None,
    ) -> BudgetConfig:
        """The budget of ``budget``'s keys (over ``base``'s values, else the defaults); a
        refusal is a BudgetError whose message starts with ``where``."""
        kwargs = dict(budget)
        try:
            if base is not None:
                return replace(base, n_vehicles=n_vehicles, radio=radio, **kwargs)
            return cls(n_vehicles=n_vehicles, radio=radio, **kwargs)
        except (BudgetError, TypeError) as exc:
            raise BudgetError(f"{where} {exc}") from None

    def frame(self, name: str) -> int:
        return frame_bytes(name, self.mavlink_version, self.signing, self.mavlink_extensions)

    def rate(self, value, guidance_hz: float | None = None) -> float:
        return (guidance_hz or self.guidance_rate_hz) if value == GUIDANCE else float(value)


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


def _copies(b: Burst, n: int) -> int:
    return 1 if b.radio == "ground" else n


def utilisation(
    cfg: BudgetConfig, n_vehicles: int | None = None, guidance_hz: float | None = None
) -> tuple[float, float]:
    """(with overheads, zero overhead) fraction of channel time used."""
    n = cfg.n_vehicles if n_vehicles is None else n_vehicles
    p = cfg.radio
    rho = rho0 = 0.0
    for b in bursts(cfg, n, guidance_hz):
        k = _copies(b, n) * b.rate_hz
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
        k = _copies(b, n) * b.rate_hz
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
            "air_bps": c.radio.air_bps,
            "fec": c.radio.fec,
        }
        return d


def compute(cfg: BudgetConfig) -> BudgetReport:
    """The whole budget for ``cfg``."""
    names = dict.fromkeys(list(cfg.uplink) + list(cfg.downlink) + list(cfg.ground))
    sizes = {}
    for name in names:
        row = {
            "v1": frame_bytes(name, 1) if _message_class(mavlink1, name) else None,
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
                "copies": _copies(b, cfg.n_vehicles),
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


# ---------------------------------------------------------------------- emulator check
def _nonzero_value(ftype: str):
    """A value whose every little-endian byte is non-zero (so nothing gets truncated)."""
    if ftype in ("float", "double"):
        return 1.0
    size = {
        "int8_t": 1,
        "uint8_t": 1,
        "uint8_t_mavlink_version": 1,
        "int16_t": 2,
        "uint16_t": 2,
        "int32_t": 4,
        "uint32_t": 4,
        "int64_t": 8,
        "uint64_t": 8,
    }.get(ftype, 1)
    return int.from_bytes(b"\x01" * size, "little")


def sample_frame(name: str, mav) -> bytes:
    """A frame of ``name`` with every base field non-zero (so MAVLink 2 truncates nothing of
    them) and extension fields zero (truncated), i.e. ``frame_bytes(name, 2)`` long."""
    cls = _message_class(mavlink2, name)
    cls1 = _message_class(mavlink1, name)
    base = set(cls1.fieldnames) if cls1 is not None else set(cls.fieldnames)
    args = []
    for fname, ftype, alen in zip(
        cls.fieldnames,
        cls.fieldtypes,
        [cls.array_lengths[cls.ordered_fieldnames.index(f)] for f in cls.fieldnames],
    ):
        if fname not in base:  # a MAVLink 2 extension field: left zero, so it is truncated
            args.append("" if ftype == "char" else ([0] * alen if alen else 0))
        elif ftype == "char":
            args.append("x" * max(1, alen))
        else:
            value = _nonzero_value(ftype)
            args.append([value] * alen if alen else value)
    msg = cls(*args)
    return msg.pack(mav, force_mavlink1=False)


PHASES = ("random", "staggered", "aligned")  # link.stream_phases rules (the budget has no "slotted")


MAX_SIMULATED_WRITES = 200_000  # about 20 s of CPU at ~0.1 ms a write (the emulator's cost per burst)


def simulated_writes(cfg: BudgetConfig, duration_s: float) -> float:
    """How many bursts :func:`simulate` writes in ``duration_s``: its cost, known beforehand."""
    return duration_s * sum(_copies(b, cfg.n_vehicles) * b.rate_hz for b in bursts(cfg))


def simulate(cfg: BudgetConfig, duration_s: float = 120.0, seed: int = 0, phases: str = "random") -> dict:
    """Run the emulator on a virtual clock with the budget's traffic; measured figures.

    Ground bursts start at t = 0. Vehicle streams start at ``phases``:

    * ``random``: an independent random phase per vehicle (free-running clocks);
    * ``staggered``: vehicle i at i / (n + 1) of the period (a TDMA-like schedule);
    * ``aligned``: all at half a period, each write scattered by ``ALIGNED_JITTER_S``
      (vehicles that send on GPS-time-aligned fixes).

    The clock is ``link.scheduler.Scheduler``: the radio network is attached to it, and each
    burst stream is an ``every`` at ``phase + k * period`` (plus |N(0, jitter)|, drawn after the
    previous write). At equal times the radios' own events run first, then the writes in
    stream order (the ground's bursts, then each vehicle burst for V1..Vn). Frames carry
    non-zero fields, so their sizes equal the budget's.
    """
    if phases not in PHASES:
        raise BudgetError(f"phases: must be one of {', '.join(PHASES)}, got {phases!r}")
    writes = simulated_writes(cfg, duration_s)
    if writes > MAX_SIMULATED_WRITES:
        raise BudgetError(
            f"simulate: {duration_s:g} s of this traffic is {writes:.3g} bursts to emulate, more than "
            f"{MAX_SIMULATED_WRITES} (about 20 s of CPU): shorten it or lower the rates"
        )
    rng = np.random.default_rng(seed)
    names = ["gcs"] + [f"V{i + 1}" for i in range(cfg.n_vehicles)]
    net = RadioNetwork(names, cfg.radio, rng=np.random.default_rng(seed + 1), hub="gcs")
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    if cfg.signing:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 1
        mav.signing.timestamp = 1
    v1 = mavlink1.MAVLink(None, srcSystem=1, srcComponent=1)

    def frame(name: str) -> bytes:
        if cfg.mavlink_version == 1:
            cls = _message_class(mavlink1, name)
            args = [
                ("x" * max(1, a)) if t == "char" else ([_nonzero_value(t)] * a if a else _nonzero_value(t))
                for t, a in zip(
                    cls.fieldtypes,
                    [cls.array_lengths[cls.ordered_fieldnames.index(f)] for f in cls.fieldnames],
                )
            ]
            return cls(*args).pack(v1)
        return sample_frame(name, mav)

    streams = []  # (start_s, period_s, radio, [message names], jitter_s)
    for b in bursts(cfg):
        period = 1.0 / b.rate_hz
        if b.radio == "ground":
            streams.append((0.0, period, "gcs", [n for n, _ in b.frames], 0.0))
        else:
            jitter = ALIGNED_JITTER_S if phases == "aligned" else 0.0
            for v, phase in zip(names[1:], stream_phases_s(phases, cfg.n_vehicles, period, rng)):
                streams.append((phase, period, v, [n for n, _ in b.frames], jitter))

    sched = Scheduler()
    # The bytes the radios hand their hosts are not needed: the figures are in net.stats().
    wake = sched.attach(net, lambda now, out: None, priority=PRIORITY_DELIVERY)

    def writer(radio: str, messages: list[str]) -> Callable[[float], None]:
        def write(now: float) -> None:
            net.receive(radio, b"".join(frame(n) for n in messages), now)
            wake()

        return write

    def scatter(sigma: float) -> Callable[[], float]:
        return lambda: abs(float(rng.normal(0.0, sigma)))

    # After the radios' own events at equal times, and in stream order among themselves.
    for k, (start, period, radio, messages, jitter) in enumerate(streams):
        sched.every(
            period,
            writer(radio, messages),
            start_s=start,
            priority=PRIORITY_DELIVERY + 1 + k,
            jitter=scatter(jitter) if jitter else None,
        )
    sched.run_until(duration_s)
    net.poll(duration_s)
    st = net.stats()
    lat: dict[str, dict] = {}
    for radio, r in st["radios"].items():
        for name, l in r["latency"].items():
            if l.get("count"):
                key = f"{name} {'down' if radio == 'gcs' else 'up'}"
                row = lat.setdefault(key, {"count": 0, "p50_s": [], "p95_s": [], "mean_s": [], "max_s": []})
                row["count"] += l["count"]
                for k in ("p50_s", "p95_s", "mean_s", "max_s"):
                    row[k].append(l[k])
    for row in lat.values():  # the worst receiver of each kind
        for k in ("p50_s", "p95_s", "mean_s", "max_s"):
            row[k] = max(row[k])
    drops: dict[str, int] = {}
    for r in st["radios"].values():
        for k, v in r["drops"].items():
            drops[k] = drops.get(k, 0) + v
    return {
        "duration_s": duration_s,
        "seed": seed,
        "phases": phases,
        "utilisation": st["channel"]["utilisation"],
        "transmissions": st["channel"]["transmissions"],
        "collided_transmissions": st["channel"]["collided_transmissions"],
        "drops": drops,
        "latency": lat,
    }


# ---------------------------------------------------------------------- text report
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
    add(f"Largest guidance rate, zero overhead, all streams:  {rep.max_rate_zero_overhead_hz:.3f} Hz")
    add(f"Largest guidance rate with the modelled overheads:  {rep.max_rate_hz:.3f} Hz (utilisation 100%)")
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


def with_radio(cfg: BudgetConfig, **changes) -> BudgetConfig:
    return replace(cfg, radio=cfg.radio.replace(**changes))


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
