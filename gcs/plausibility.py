"""Plausibility gates on a vehicle's position reports, sans-IO.

A GLOBAL_POSITION_INT is a claim made by whoever could key a radio on the channel. Before the
station flies the formation (Eqs. 1-8) with it, each report of a vehicle passes
:class:`ReportGate` (one per vehicle, fed by ``gcs/ground_intake.py``); a report that fails
is not followed: it is counted by reason, the vehicle's last accepted report stays the one
dead-reckoned (``gcs/formation.py``), and when nothing plausible arrives for the stale timeout
the vehicle goes STALE (``gcs/link_state.py``), the rule the station applies to any vehicle
it cannot see. Nothing here reads a clock or a socket: the receive time is passed in.

The gates, in the order they are applied (the first failing one names the reason):

1. **Range** (``lat_range``, ``lon_range``, ``alt_range``, ``distance_range``,
   ``speed_range``): |lat| <= 90 deg, |lon| <= 180 deg (GLOBAL_POSITION_INT's int32 fields
   reach +-214.7 deg); altitude within ``alt_band_m`` of the fleet origin's; horizontal
   distance from the origin <= ``max_range_m``; reported 3-D speed <= the largest ground speed
   (below) + ``speed_allowance_mps``. Non-finite values fail the same gates.
2. **Time** (``time_repeat``, ``time_back``, ``time_ahead``). ``time_boot_ms`` is the fix time
   on the vehicle's clock. A report must be newer than the last accepted one (``time_repeat``:
   not newer, by less than ``reboot_jump_s``, a duplicate or a reordered frame), and not from
   the future: receive time - fix time must not fall below the vehicle's clock offset (known,
   or the endpoint's running minimum) by more than ``clock_tolerance_s`` (``time_ahead``;
   a forged time_boot_ms 1.95 s ahead would otherwise pull the running minimum, and with it
   the formation clock, 1.95 s early). A fix time more than ``reboot_jump_s`` behind the last
   one (``time_back``) is a reboot or a forgery. They are told apart by what follows:
   - a **reboot**: the new timeline goes on, ``reboot_confirm`` further reports each newer
     than the one before with the same clock offset (within ``clock_tolerance_s``), and no
     report of the old timeline arrives in between (a rebooted vehicle has no old clock). The
     confirming report is accepted with ``new_timeline`` set, and the gate starts afresh
     (the endpoint restarts the clock-offset estimate);
   - a **forgery**: an isolated jump. The next report of the old timeline is accepted and the
     candidate forgotten, so a forger interleaving frames with a live vehicle never confirms.
   A report "ahead" (``time_ahead``) opens a candidate the same way: a station whose first
   offset sample was delayed by more than the tolerance re-synchronises after
   ``reboot_confirm`` consistent reports, while an isolated forged one is refused.
3. **Jump** (``jump``): the distance from the last accepted report must not exceed the
   largest ground speed times the time between the two fixes, plus ``jump_allowance_m``
   (GPS error). The largest ground speed is ``VehicleFacts.airspeed_max_mps`` +
   ``wind_max_mps``. A plausible forged fix 300 m east, 0.2 s after the last, is 297 m over.

What the gates cannot refuse: a forgery inside the bounds (a fix a few metres off). Signing
(MAVLink 2, ``link/signing.py``) is what refuses those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from link import wire
from link.validate import Check

REASONS = (
    "lat_range",
    "lon_range",
    "alt_range",
    "distance_range",
    "speed_range",
    "time_repeat",
    "time_back",
    "time_ahead",
    "jump",
)


@dataclass(frozen=True)
class PlausibilityParams:
    """The gates' bounds (defaults and their sources)."""

    airspeed_max_mps: float = wire.AIRSPEED_MAX_MPS  # the vehicle's, VehicleFacts.airspeed_max_mps
    wind_max_mps: float = 10.0  # assumed: a strong breeze, over half the airframe's top airspeed
    gps_accuracy_m: float = 2.6  # the vehicle's stated error, VehicleFacts.gps_accuracy_m (EB-85A)
    speed_allowance_mps: float = 3.0  # assumed: GPS velocity error and climb on top of ground speed
    alt_band_m: tuple[float, float] = (-500.0, 5000.0)  # assumed: about the origin's altitude
    max_range_m: float = 50_000.0  # assumed: ten times the MU-2-429's few-km reach
    clock_tolerance_s: float = 0.5  # assumed: delivery jitter of a report over the MU-2 (slots)
    reboot_jump_s: float = 1.0  # a fix time this far behind the last: a new timeline
    reboot_confirm: int = 2  # consistent reports after the jump that confirm a new timeline

    def __post_init__(self) -> None:
        check = Check(self, "plausibility.")
        check.positive("airspeed_max_mps", "max_range_m", "clock_tolerance_s", "reboot_jump_s")
        check.non_negative("wind_max_mps", "gps_accuracy_m", "speed_allowance_mps")
        lo, hi = self.alt_band_m
        check.rule(
            math.isfinite(lo) and math.isfinite(hi) and lo < hi,
            f"alt_band_m must be (low, high) with low < high; got {self.alt_band_m!r}",
            "alt_band_m",
        )
        check.integer("reboot_confirm", ge=1)

    @classmethod
    def for_vehicle(cls, facts, **changes) -> PlausibilityParams:
        """The bounds for a vehicle's published description (``gcs.config.VehicleFacts``)."""
        return cls(
            airspeed_max_mps=float(facts.airspeed_max_mps),
            gps_accuracy_m=float(facts.gps_accuracy_m),
            **changes,
        )

    @property
    def ground_speed_max_mps(self) -> float:
        return self.airspeed_max_mps + self.wind_max_mps

    @property
    def jump_allowance_m(self) -> float:
        """Two fixes, each off by up to twice the stated error, plus 1 m (rounding, dead reckoning)."""
        return 4.0 * self.gps_accuracy_m + 1.0


@dataclass(frozen=True)
class Verdict:
    """What the gate made of one report."""

    accepted: bool
    reason: str | None  # one of REASONS when refused
    pos_ned_m: tuple[float, float, float] | None  # local NED from the fleet origin (None: out of range)
    new_timeline: bool = False  # accepted as the first report of a new clock (a reboot)


@dataclass
class _Timeline:
    boot_s: float
    offset_s: float  # receive time - fix time of its latest report
    reports: int


class ReportGate:
    """The gates for one vehicle's reports.

    Parameters
    ----------
    params : PlausibilityParams
    origin_lla : (lat_deg, lon_deg, alt_m)
        The fleet origin (local NED is relative to it).
    """

    def __init__(self, params: PlausibilityParams, origin_lla) -> None:
        self.params = params
        self.origin_lla = tuple(float(v) for v in origin_lla)
        self.last_boot_s: float | None = None
        self.last_pos_ned_m: np.ndarray | None = None
        self._candidate: _Timeline | None = None
        self.new_timelines = 0

    def check(
        self,
        boot_s: float,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        vel_ned_mps,
        received_s: float,
        offset_s: float | None,
    ) -> Verdict:
        """Judge one report. ``offset_s``: the vehicle's clock offset (station time - fix time)
        as the station has it (known, or its running minimum), None while it has none."""
        p = self.params
        reason = self._range(lat_deg, lon_deg, alt_m, vel_ned_mps)
        if reason is not None:
            return Verdict(False, reason, None)
        ned = wire.geodetic_to_ned(lat_deg, lon_deg, alt_m, self.origin_lla)
        if math.hypot(ned[0], ned[1]) > p.max_range_m:
            return Verdict(False, "distance_range", None)
        sample = received_s - boot_s
        ahead = offset_s is not None and sample < offset_s - p.clock_tolerance_s
        last = self.last_boot_s
        back = last is not None and boot_s < last - p.reboot_jump_s
        if back or ahead:
            return self._candidate_report(boot_s, sample, ned, "time_back" if back else "time_ahead")
        if last is not None and boot_s <= last:
            return Verdict(False, "time_repeat", ned)
        if last is not None:
            bound = p.ground_speed_max_mps * (boot_s - last) + p.jump_allowance_m
            if float(np.linalg.norm(np.asarray(ned) - self.last_pos_ned_m)) > bound:
                return Verdict(False, "jump", ned)
        self._candidate = None  # the old timeline goes on: an earlier jump was isolated
        self._accept(boot_s, ned)
        return Verdict(True, None, ned)

    def _range(self, lat_deg, lon_deg, alt_m, vel_ned_mps) -> str | None:
        p = self.params
        if not (math.isfinite(lat_deg) and abs(lat_deg) <= 90.0):
            return "lat_range"
        if not (math.isfinite(lon_deg) and abs(lon_deg) <= 180.0):
            return "lon_range"
        rel = alt_m - self.origin_lla[2]
        if not (math.isfinite(rel) and p.alt_band_m[0] <= rel <= p.alt_band_m[1]):
            return "alt_range"
        speed = math.sqrt(sum(float(v) ** 2 for v in vel_ned_mps))
        if not (math.isfinite(speed) and speed <= p.ground_speed_max_mps + p.speed_allowance_mps):
            return "speed_range"
        return None

    def _candidate_report(self, boot_s: float, sample: float, ned, reason: str) -> Verdict:
        """A report off the current timeline: refused, unless it confirms a new one."""
        p = self.params
        c = self._candidate
        if c is not None and boot_s > c.boot_s and abs(sample - c.offset_s) <= p.clock_tolerance_s:
            c.boot_s, c.offset_s, c.reports = boot_s, sample, c.reports + 1
        else:
            self._candidate = c = _Timeline(boot_s, sample, 1)
        if c.reports <= p.reboot_confirm:
            return Verdict(False, reason, ned)
        self._candidate = None
        self.new_timelines += 1
        self._accept(boot_s, ned)
        return Verdict(True, None, ned, new_timeline=True)

    def _accept(self, boot_s: float, ned) -> None:
        self.last_boot_s = boot_s
        self.last_pos_ned_m = np.asarray(ned, dtype=float)
