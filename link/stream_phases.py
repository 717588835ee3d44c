"""When each vehicle's periodic report stream starts within its period: one set of rules.

Both the budget's emulator check (``link/budget.py`` ``simulate``) and the lockstep link
(``hil/lockstep/mavlink_link.py``) place the vehicles' report streams with these rules, so
"aligned" or "staggered" means the same thing in both. The ground's guidance burst is at
phase 0 of each period.

- ``staggered``: vehicle i at (i + 1) / (n + 1) of the period (a TDMA-like spread that leaves
  phase 0 to the ground);
- ``aligned``: every vehicle at half the period: vehicles reporting on GPS-time-aligned fixes.
  They key up within the radio's sensing delay of each other and collide. Real receivers
  output aligned fixes a little apart: ``scatter_s`` adds |N(0, scatter_s)| once per vehicle
  (the lockstep link, whose streams are then strictly periodic); the budget's emulator check
  instead scatters each write by ``ALIGNED_JITTER_S``;
- ``random``: an independent uniform phase per vehicle (free-running clocks), from ``rng``;
- ``slotted`` (it needs the channel time of the ground's burst, ``t_g``, and of a vehicle's
  report, :class:`SlotTimes` from ``link.budget.slot_times``): a TDMA-like schedule after the
  ground's burst. The vehicles' packets go on the air one after another, each keyed up a guard
  gap ``g`` after the previous one ends: vehicle i keys up at ``t_g + g + i (c + g)`` (``c``:
  its packet's channel time) and starts writing ``lead`` earlier (UART in + flush gap), and the
  last packet is out of the ground radio's UART by ``tail`` (UART out + one vehicle loop tick +
  the station's margin) before the next burst, so every report of period k is used at update
  k + 1. The spare time is shared equally: ``g = (P - t_g - n c - tail) / (n + 1)``. Without
  slot times, or when they do not fit (``g < 0``: the period is too short for the traffic), it
  is ``staggered``; :func:`slotted_fits` says which.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

STREAM_PHASES = ("slotted", "staggered", "aligned", "random")
ALIGNED_JITTER_S = 0.001  # assumed: scatter of GPS-aligned fix outputs across vehicles (1 sigma)


@dataclass(frozen=True)
class SlotTimes:
    """The channel times a slotted schedule is laid out with (``link.budget.slot_times``)."""

    ground_burst_s: float  # from the ground's write of its burst to the end of its air time
    report_lead_s: float  # from a vehicle's write of its report to its radio keying up
    report_channel_s: float  # the report packet's channel time (carrier sense + air + turnaround)
    tail_s: float  # after the last report's air time: its UART out, a loop tick and a margin

    def guard_s(self, n: int, period_s: float) -> float:
        """The guard gap between packets (negative: the schedule does not fit the period)."""
        return (period_s - self.ground_burst_s - n * self.report_channel_s - self.tail_s) / (n + 1)


def slotted_fits(n: int, period_s: float, slots: SlotTimes | None) -> bool:
    """Whether the slotted schedule fits (else ``stream_phases_s`` falls back to staggered)."""
    return slots is not None and n > 0 and slots.guard_s(n, period_s) >= 0.0


def stream_phases_s(
    kind: str,
    n: int,
    period_s: float,
    rng: np.random.Generator | None = None,
    slots: SlotTimes | None = None,
    scatter_s: float = 0.0,
) -> list[float]:
    """Start time (s, within the first period) of each of ``n`` vehicles' streams."""
    if kind not in STREAM_PHASES:
        raise ValueError(f"stream phases must be one of {', '.join(STREAM_PHASES)}; got {kind!r}")
    if kind == "slotted" and slotted_fits(n, period_s, slots):
        g = slots.guard_s(n, period_s)
        return [
            slots.ground_burst_s + g + i * (slots.report_channel_s + g) - slots.report_lead_s
            for i in range(n)
        ]
    if kind in ("slotted", "staggered"):
        return [period_s * (i + 1) / (n + 1) for i in range(n)]
    if (kind == "random" or scatter_s > 0) and rng is None:
        raise ValueError(f"{kind} stream phases need a random generator")
    if kind == "aligned":
        if scatter_s > 0:
            return [period_s / 2 + abs(float(rng.normal(0.0, scatter_s))) for _ in range(n)]
        return [period_s / 2] * n
    return [float(x) for x in rng.uniform(0.0, period_s, n)]
