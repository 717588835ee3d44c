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
- ``slotted`` (lockstep only: it needs the channel time of the ground's burst, ``t_g``):
  vehicle i at ``t_g + i (P - t_g) / n``, the slots after the ground's burst. Without a usable
  ``t_g`` (no radio, another rate, or a burst longer than the period) it is ``staggered``.
"""

from __future__ import annotations

import numpy as np

STREAM_PHASES = ("slotted", "staggered", "aligned", "random")
ALIGNED_JITTER_S = 0.001  # assumed: scatter of GPS-aligned fix outputs across vehicles (1 sigma)


def stream_phases_s(kind: str, n: int, period_s: float, rng: np.random.Generator | None = None,
                    ground_burst_s: float | None = None, scatter_s: float = 0.0) -> list[float]:
    """Start time (s, within the first period) of each of ``n`` vehicles' streams."""
    if kind not in STREAM_PHASES:
        raise ValueError(f"stream phases must be one of {', '.join(STREAM_PHASES)}; got {kind!r}")
    if kind == "slotted" and ground_burst_s is not None and ground_burst_s < period_s:
        return [ground_burst_s + i * (period_s - ground_burst_s) / n for i in range(n)]
    if kind in ("slotted", "staggered"):
        return [period_s * (i + 1) / (n + 1) for i in range(n)]
    if (kind == "random" or scatter_s > 0) and rng is None:
        raise ValueError(f"{kind} stream phases need a random generator")
    if kind == "aligned":
        if scatter_s > 0:
            return [period_s / 2 + abs(float(rng.normal(0.0, scatter_s))) for _ in range(n)]
        return [period_s / 2] * n
    return [float(x) for x in rng.uniform(0.0, period_s, n)]
