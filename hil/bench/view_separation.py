"""The separation alarm from the station's own view, for vehicles the bench does not emulate.

A real airframe (or a SITL whose truth is late or lost) has no side channel, so the station's
GPS view is all there is. A pair is compared at the later of its two latest reports (never
after the present): that report as it is, the other moved to that instant along its reported
velocity. The separation in that view is uncertain by the view's error bound, the two GPS
receivers' relative error (``gcs.config.VehicleFacts.gps_relative_m``) plus what the dead
reckoning can have missed, half the largest acceleration times the time it moved the older
report, squared. The alarm fires when the pair *may* be closer than the safety distance:
separation - bound < safety. One alarm per excursion (it clears 10 % above).

Why not both moved to the present. Under polled reports at 0.5 Hz (ArduPlane SITL through the
MU-2 model) a report is up to 2.5 s old when the station looks: moved on at a 45 deg bank's
9.8 m/s^2 that is 31 m of bound for each plane, and the alarm fired in normal flight for pairs
53-72 m apart (bounds 52-71 m). Compared at the newer report, only the stagger between the
two slots is dead-reckoned (at most (n - 1) / (n + 1) of the period: 1 s, 4.9 m). The price is
that the alarm looks back by the newer report's age, at most a period.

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
    time_s: float  # when the station saw it
    pair: tuple[str, str]
    separation_m: float  # in the station's view
    bound_m: float  # the view's error bound for the pair
    at_s: float  # the instant the view is of: the later of the pair's reports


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
        fresh = [
            r if r is not None and now_s - r.time_station_s <= MAX_REPORT_AGE_S else None for r in reports
        ]
        raised = []
        for i in range(n):
            for j in range(i + 1, n):
                ri, rj = fresh[i], fresh[j]
                if ri is None or rj is None:
                    continue
                at_s = min(max(ri.time_station_s, rj.time_station_s), now_s)
                pi, ei = self._moved(ri, at_s, i)
                pj, ej = self._moved(rj, at_s, j)
                sep = float(np.linalg.norm(pi - pj))
                bound = float(max(self.relative_m[i], self.relative_m[j]) + ei + ej)
                margin = sep - bound - self.safety_m
                self.min_separation_m = min(self.min_separation_m, sep)
                self.min_margin_m = min(self.min_margin_m, margin)
                key = (i, j)
                if margin < 0.0 and key not in self._in_alarm:
                    self._in_alarm.add(key)
                    a = ViewAlarm(now_s, (self.names[i], self.names[j]), sep, bound, at_s)
                    self.alarms.append(a)
                    raised.append(a)
                elif key in self._in_alarm and sep - bound > self.safety_m * (1.0 + ALARM_HYSTERESIS):
                    self._in_alarm.discard(key)
        return raised

    def _moved(self, r, at_s: float, i: int) -> tuple[np.ndarray, float]:
        """Report ``r`` of vehicle ``i`` dead-reckoned to ``at_s``, and what that can have missed."""
        dt = max(0.0, at_s - r.time_station_s)
        return np.asarray(r.pos_ned_m) + np.asarray(r.vel_ned_mps) * dt, 0.5 * self.accel[i] * dt * dt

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
                    "at_s": a.at_s,
                }
                for a in self.alarms[:ALARMS_LISTED]
            ],
        }
