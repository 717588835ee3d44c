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
3. **Jump** (``jump``): a report must lie where the vehicle could have flown since each
   accepted report of the last ``track_window_s`` (the anchors, not only the latest one), to
   within the GPS error of two fixes, ``jump_allowance_m`` (the facts' position error):
   - the envelope: the distance from an anchor dt earlier must not exceed the largest
     distance the vehicle can fly in dt, ``min(largest ground speed, max(|v_a|, |v|) + A dt / 2
     + speed_allowance_mps) * dt``, from the two reported velocities v_a, v and the largest
     acceleration A (``accel_max_mps2``: the airframe's speed-up plus its turn at the bank
     limit, g tan(bank), plus ``gust_accel_mps2``). The largest ground speed is
     ``VehicleFacts.airspeed_max_mps`` + ``wind_max_mps``;
   - the reported velocity: the displacement must match the mean of the two reported velocities
     times dt, to within ``A dt^2 / 4 + speed_allowance_mps dt`` (the most a path with
     acceleration up to A departs from that mean over dt, and the velocity error).
   The GPS error is allowed once per anchor, never once per report: a fixed allowance between
   consecutive reports let a forged track walk 4 m per frame, hundreds of m/s at a high frame
   rate, and copied 0.4 s ahead of the real vehicle it made the real reports ``time_repeat``
   (the real vehicle locked out). A plausible forged fix 300 m east, 0.2 s after the last, is
   297 m over.

With a known clock offset the station's clock is exact: a report cannot be from its future by
more than ``ahead_known_s`` (the fix clock's rounding and the runner's tick, not a link
transit), so ``time_ahead`` uses that instead of ``clock_tolerance_s``.

What the gates cannot refuse: a forgery inside the bounds (a fix a few metres off). Signing
(MAVLink 2, ``link/signing.py``) is what refuses those.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from link import wire
from link.validate import Check

G_MPS2 = 9.80665  # standard gravity: a coordinated turn at bank phi accelerates g tan(phi)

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
    # the airframe's largest acceleration: its speed-up, VehicleFacts.accel_max_mps2, plus its turn
    # at the bank limit, g tan(VehicleFacts.bank_max_deg); defaults: 2 m/s^2 and 45 deg
    airspeed_accel_max_mps2: float = 2.0 + 9.80665
    gust_accel_mps2: float = 3.0  # assumed: what wind gusts add to the ground velocity's change
    track_window_s: float = 2.0  # accepted reports this recent are anchors of the jump gate
    track_anchors: int = 32  # at most this many anchors (the most recent)
    ahead_known_s: float = 0.2  # assumed: a fix clock's lead over a known-offset station (ticks)

    def __post_init__(self) -> None:
        check = Check(self, "plausibility.")
        check.positive(
            "airspeed_max_mps",
            "max_range_m",
            "clock_tolerance_s",
            "reboot_jump_s",
            "airspeed_accel_max_mps2",
            "ahead_known_s",
        )
        check.non_negative(
            "wind_max_mps", "gps_accuracy_m", "speed_allowance_mps", "gust_accel_mps2", "track_window_s"
        )
        check.integer("track_anchors", ge=1)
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
            airspeed_accel_max_mps2=float(facts.accel_max_mps2)
            + G_MPS2 * math.tan(math.radians(min(float(facts.bank_max_deg), 80.0))),
            **changes,
        )

    @property
    def ground_speed_max_mps(self) -> float:
        return self.airspeed_max_mps + self.wind_max_mps

    @property
    def accel_max_mps2(self) -> float:
        """The largest change of the ground velocity: the airframe's, plus the gusts'."""
        return self.airspeed_accel_max_mps2 + self.gust_accel_mps2

    def flyable_m(self, dt_s: float, speed_a: float, speed_b: float) -> float:
        """The largest distance the vehicle can fly in ``dt_s`` between reports of these speeds."""
        top = max(speed_a, speed_b) + 0.5 * self.accel_max_mps2 * dt_s + self.speed_allowance_mps
        return min(self.ground_speed_max_mps, top) * dt_s

    def track_error_m(self, dt_s: float) -> float:
        """The most a path departs in ``dt_s`` from the mean of its end velocities times dt."""
        return 0.25 * self.accel_max_mps2 * dt_s * dt_s + self.speed_allowance_mps * dt_s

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
        # accepted reports of the last track_window_s: (fix time, NED, NED velocity)
        self._anchors: deque = deque(maxlen=params.track_anchors)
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
        offset_known: bool = False,
    ) -> Verdict:
        """Judge one report. ``offset_s``: the vehicle's clock offset (station time - fix time)
        as the station has it (known, or its running minimum), None while it has none;
        ``offset_known``: it is known (exact), not estimated."""
        p = self.params
        reason = self._range(lat_deg, lon_deg, alt_m, vel_ned_mps)
        if reason is not None:
            return Verdict(False, reason, None)
        ned = wire.geodetic_to_ned(lat_deg, lon_deg, alt_m, self.origin_lla)
        if math.hypot(ned[0], ned[1]) > p.max_range_m:
            return Verdict(False, "distance_range", None)
        sample = received_s - boot_s
        tolerance = p.ahead_known_s if offset_known else p.clock_tolerance_s
        ahead = offset_s is not None and sample < offset_s - tolerance
        last = self.last_boot_s
        back = last is not None and boot_s < last - p.reboot_jump_s
        if back or ahead:
            return self._candidate_report(
                boot_s, sample, ned, vel_ned_mps, "time_back" if back else "time_ahead"
            )
        if last is not None and boot_s <= last:
            return Verdict(False, "time_repeat", ned)
        if last is not None and not self._on_track(boot_s, ned, vel_ned_mps):
            return Verdict(False, "jump", ned)
        self._candidate = None  # the old timeline goes on: an earlier jump was isolated
        self._accept(boot_s, ned, vel_ned_mps)
        return Verdict(True, None, ned)

    def _on_track(self, boot_s: float, ned, vel_ned_mps) -> bool:
        """Could the vehicle have flown to ``ned`` from every anchor (module docstring, Jump)?"""
        p = self.params
        e = p.jump_allowance_m
        n, e_, d = (float(x) for x in ned)
        vn, ve, vd = (float(x) for x in vel_ned_mps)
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        horizon = boot_s - p.track_window_s
        for k, (t, (an, ae, ad), (wn, we, wd), speed_a) in enumerate(reversed(self._anchors)):
            if k and t < horizon:
                break  # older than the window (the latest accepted report is always an anchor)
            dt = boot_s - t
            dn, de, dd = n - an, e_ - ae, d - ad
            if math.sqrt(dn * dn + de * de + dd * dd) > p.flyable_m(dt, speed_a, speed) + e:
                return False
            h = 0.5 * dt
            rn, re, rd = dn - h * (wn + vn), de - h * (we + ve), dd - h * (wd + vd)
            if math.sqrt(rn * rn + re * re + rd * rd) > p.track_error_m(dt) + e:
                return False
        return True

    def _range(self, lat_deg, lon_deg, alt_m, vel_ned_mps) -> str | None:
        p = self.params
        if not (math.isfinite(lat_deg) and abs(lat_deg) <= 90.0):
            return "lat_range"
        if not (math.isfinite(lon_deg) and abs(lon_deg) <= 180.0):
            return "lon_range"
        rel = alt_m - self.origin_lla[2]
        if not (math.isfinite(rel) and p.alt_band_m[0] <= rel <= p.alt_band_m[1]):
            return "alt_range"
        vn, ve, vd = (float(v) for v in vel_ned_mps)
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)  # the sum's bits: 0 + a*a is a*a
        if not (math.isfinite(speed) and speed <= p.ground_speed_max_mps + p.speed_allowance_mps):
            return "speed_range"
        return None

    def _candidate_report(self, boot_s: float, sample: float, ned, vel_ned_mps, reason: str) -> Verdict:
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
        self._anchors.clear()  # a new clock: the old timeline's reports are no anchors
        self._accept(boot_s, ned, vel_ned_mps)
        return Verdict(True, None, ned, new_timeline=True)

    def _accept(self, boot_s: float, ned, vel_ned_mps) -> None:
        self.last_boot_s = boot_s
        self.last_pos_ned_m = np.asarray(ned, dtype=float)
        vn, ve, vd = vel = (float(vel_ned_mps[0]), float(vel_ned_mps[1]), float(vel_ned_mps[2]))
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        self._anchors.append((boot_s, (float(ned[0]), float(ned[1]), float(ned[2])), vel, speed))
