"""The true minimum separation, from the emulators' truth side channel, and its alarm.

``firmware-model --truth URL`` sends each emulated vehicle's true position as
LOCAL_POSITION_NED (``firmware_model/world/truth_report.py``). :class:`SeparationMonitor` is the
sans-IO core: it keeps the latest true position per sysid, and after each update the smallest
pairwise distance among vehicles heard within ``max_age_s``; an alarm is raised when it falls
below the fleet's safety distance (the vehicles' wingspan plus the GPS's relative error,
``gcs.config.VehicleFacts``), and counted once per excursion. Vehicles without truth (a real
airframe) are monitored on the station's GPS view instead, by the caller.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from link import wire

TRACK_DT_S = 0.1  # the side channel's period (10 Hz): one sample per vehicle per period
TRACK_KEEP = 36_000  # samples kept per vehicle: one hour at 10 Hz (bounded memory)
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
        # the true track of each vehicle (truth_at): bounded rings, TRACK_KEEP samples each
        self.track_t = [deque(maxlen=TRACK_KEEP) for _ in range(n)]
        self.track_x = [deque(maxlen=TRACK_KEEP) for _ in range(n)]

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
                self._record(k, msg.time_boot_ms / 1000.0, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
            elif mid == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT and msg.name == "sp_lat":
                self.setpoint_latency_s[k] = float(msg.value)

    def _record(self, k: int, t_s: float, pos, vel) -> None:
        """Keep vehicle k's true state at its own time ``t_s`` (the vehicle clock; the bench's
        shared epoch makes it the station's), at most every ``TRACK_DT_S``, in a bounded ring."""
        last = self.track_t[k]
        if last and t_s - last[-1] < TRACK_DT_S - 1e-9:
            return
        self.track_t[k].append(t_s)
        self.track_x[k].append((*pos, *vel))

    def truth_at(self, times_s) -> np.ndarray | None:
        """Every vehicle's true position at each of ``times_s`` (T, n, 3): the latest sample at
        or before each time, moved on by its true velocity; None if a vehicle has no sample."""
        times = np.asarray(times_s, dtype=float)
        out = np.full((times.size, len(self.track_t), 3), np.nan)
        for k in range(len(self.track_t)):
            if not self.track_t[k]:
                return None
            t = np.asarray(self.track_t[k])
            x = np.asarray(self.track_x[k])
            j = np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 1)
            out[:, k, :] = x[j, :3] + x[j, 3:] * (times - t[j])[:, None]
        return out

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
