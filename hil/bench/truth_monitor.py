"""The true minimum separation, from the emulators' truth side channel, and its alarm.

``firmware-model --truth URL`` sends each emulated vehicle's true position as
LOCAL_POSITION_NED (``firmware_model/truth_report.py``). :class:`SeparationMonitor` is the
sans-IO core: it keeps the latest true position per sysid, and after each update the smallest
pairwise distance among vehicles heard within ``max_age_s``; an alarm is raised when it falls
below the fleet's safety distance (the vehicles' wingspan plus the GPS's relative error,
``gcs.config.VehicleFacts``), and counted once per excursion. Vehicles without truth (a real
airframe) are monitored on the station's GPS view instead, by the caller.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from link import wire


ALARM_HYSTERESIS = 0.1  # assumed: an alarm clears 10 % above the safety distance (one alarm per excursion)


class SeparationMonitor:
    """Latest true positions per sysid; the minimum separation so far; alarms."""

    def __init__(self, sysids: list[int], names: list[str], safety_m: float, max_age_s: float = 0.5) -> None:
        self.index = {sid: k for k, sid in enumerate(sysids)}
        self.names = names
        self.safety_m = float(safety_m)
        self.max_age_s = max_age_s
        n = len(sysids)
        self.pos = np.full((n, 3), np.nan)
        self.time_s = np.full(n, -math.inf)
        self.min_m = math.inf
        self.min_at_s: float | None = None
        self.min_pair: tuple[int, int] | None = None  # vehicle indices, as lockstep's summary
        self.current_m = math.inf
        self.alarms = 0
        self.in_alarm = False
        self.last_alarm: tuple[float, float] | None = None  # (station time, separation) of the latest alarm
        self.updates = 0
        self.codec = wire.WireCodec(0, 0)
        self.foreign = 0  # frames for a sysid that is not an emulated vehicle of the fleet
        self.setpoint_latency_s: list[float | None] = [None] * n  # each vehicle's last setpoint

    def feed(self, data: bytes, now_s: float) -> None:
        """Bytes from the side channel at station time ``now_s``."""
        for msg in self.codec.parse(data):
            k = self.index.get(msg.get_srcSystem())
            if k is None:
                self.foreign += 1
                continue
            mid = msg.get_msgId()
            if mid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                self.update(k, (msg.x, msg.y, msg.z), now_s)
            elif mid == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT and msg.name == "sp_lat":
                self.setpoint_latency_s[k] = float(msg.value)

    def update(self, k: int, pos_ned_m, now_s: float) -> None:
        self.pos[k] = pos_ned_m
        self.time_s[k] = now_s
        self.updates += 1
        fresh = np.flatnonzero(now_s - self.time_s <= self.max_age_s)
        if fresh.size < 2:
            return
        p = self.pos[fresh]
        d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
        iu = np.triu_indices(fresh.size, 1)
        j = int(np.argmin(d[iu]))
        self.current_m = float(d[iu][j])
        if self.current_m < self.min_m:
            self.min_m = self.current_m
            self.min_at_s = now_s
            a, b = fresh[iu[0][j]], fresh[iu[1][j]]
            self.min_pair = (int(a), int(b))
        if not self.in_alarm and self.current_m < self.safety_m:
            self.alarms += 1
            self.in_alarm = True
            self.last_alarm = (now_s, self.current_m)
        elif self.in_alarm and self.current_m > self.safety_m * (1.0 + ALARM_HYSTERESIS):
            self.in_alarm = False

    def summary(self) -> dict:
        return {
            "true_min_separation_m": None if math.isinf(self.min_m) else self.min_m,
            "true_min_separation_at_s": self.min_at_s,
            "true_min_separation_pair": list(self.min_pair) if self.min_pair else None,
            "safety_distance_m": self.safety_m,
            "separation_alarms": self.alarms,
            "truth_updates": self.updates,
            "truth_foreign_frames": self.foreign,
        }
