"""The budget's emulator check: the budget's traffic through the radio model on a virtual clock.

Part of the bandwidth/latency budget of the paper's link: 429 MHz MU-2 radios, 4800 bps 2FSK, half duplex, one channel for the fleet. :func:`simulate` writes the bursts of
``link.budget_analytic.bursts`` into ``link.radio.network.RadioNetwork`` (the MU-2 modem and
channel model) on ``link.scheduler.Scheduler``, with the vehicles' stream phases of
``link.stream_phases``, and measures what the analytic budget leaves out: collisions, backoff,
the latency distribution. Frames carry non-zero fields (:func:`sample_frame`), so their sizes
equal the budget's.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from link.budget_analytic import bursts, copies
from link.budget_config import BudgetConfig, BudgetError, message_class
from link.radio.network import RadioNetwork
from link.scheduler import PRIORITY_DELIVERY, Scheduler
from link.stream_phases import ALIGNED_JITTER_S, stream_phases_s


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
    cls = message_class(mavlink2, name)
    cls1 = message_class(mavlink1, name)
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
    return duration_s * sum(copies(b, cfg.n_vehicles) * b.rate_hz for b in bursts(cfg))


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
            cls = message_class(mavlink1, name)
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
