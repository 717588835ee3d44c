"""The separation alarm from the station's own view, for vehicles the bench does not emulate.

A real airframe (or a SITL whose truth is late or lost) has no side channel, so the station's
GPS view is all there is. Each vehicle's latest report is moved to the present along its
reported velocity; the pair's separation in that view is uncertain by the view's error bound,
the two GPS receivers' relative error (``gcs.config.VehicleFacts.gps_relative_m``) plus what
the dead reckoning can have missed, half the largest acceleration times the report's age
squared, for each of the two. The alarm fires when the pair *may* be closer than the safety
distance: separation - bound < safety. One alarm per excursion (it clears 10 % above).
Sans-IO: the caller hands in the reports and the station time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ALARM_HYSTERESIS = 0.1  # assumed, as the truth monitor's: clears 10 % above the distance
MAX_REPORT_AGE_S = 3.0  # assumed: an older report bounds nothing useful (the pair is skipped)
ALARMS_LISTED = 32  # the summary lists the first this many alarms (all are counted)


@dataclass(frozen=True)
class ViewAlarm:
    time_s: float
    pair: tuple[str, str]
    separation_m: float  # in the station's view
    bound_m: float  # the view's error bound for the pair


class ViewSeparation:
    """The minimum separation in the station's view of ``names`` and its alarm."""

    def __init__(
        self, names: list[str], safety_m: float, relative_m: list[float], accel_max_mps2: list[float]
    ) -> None:
        self.names = list(names)
        self.safety_m = float(safety_m)
        self.relative_m = np.asarray(relative_m, dtype=float)
        self.accel = np.asarray(accel_max_mps2, dtype=float)
        self.min_margin_m = math.inf  # separation - bound - safety, the least seen
        self.min_separation_m = math.inf
        self.alarms: list[ViewAlarm] = []
        self._in_alarm: set[tuple[int, int]] = set()

    def update(self, reports: list, now_s: float) -> list[ViewAlarm]:
        """``reports``: per vehicle (in ``names`` order) a ``gcs.ground_vehicle.PositionReport``
        or None. Returns the alarms this update raised."""
        n = len(self.names)
        pos = np.full((n, 3), np.nan)
        err = np.full(n, np.nan)
        for i, r in enumerate(reports):
            if r is None:
                continue
            age = max(0.0, now_s - r.time_station_s)
            if age > MAX_REPORT_AGE_S:
                continue
            pos[i] = np.asarray(r.pos_ned_m) + np.asarray(r.vel_ned_mps) * age
            err[i] = 0.5 * self.accel[i] * age * age
        raised = []
        for i in range(n):
            for j in range(i + 1, n):
                if np.isnan(pos[i, 0]) or np.isnan(pos[j, 0]):
                    continue
                sep = float(np.linalg.norm(pos[i] - pos[j]))
                bound = float(max(self.relative_m[i], self.relative_m[j]) + err[i] + err[j])
                margin = sep - bound - self.safety_m
                self.min_separation_m = min(self.min_separation_m, sep)
                self.min_margin_m = min(self.min_margin_m, margin)
                key = (i, j)
                if margin < 0.0 and key not in self._in_alarm:
                    self._in_alarm.add(key)
                    a = ViewAlarm(now_s, (self.names[i], self.names[j]), sep, bound)
                    self.alarms.append(a)
                    raised.append(a)
                elif key in self._in_alarm and sep - bound > self.safety_m * (1.0 + ALARM_HYSTERESIS):
                    self._in_alarm.discard(key)
        return raised

    def summary(self) -> dict:
        return {
            "view_min_separation_m": None if math.isinf(self.min_separation_m) else self.min_separation_m,
            "view_min_margin_m": None if math.isinf(self.min_margin_m) else self.min_margin_m,
            "view_separation_alarms": len(self.alarms),
            # each excursion's first moment: station time, pair, separation in the view, its bound
            "view_separation_alarms_at": [
                {
                    "time_s": a.time_s,
                    "pair": list(a.pair),
                    "separation_m": a.separation_m,
                    "bound_m": a.bound_m,
                }
                for a in self.alarms[:ALARMS_LISTED]
            ],
        }
