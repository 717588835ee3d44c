"""The true minimum separation, from the emulators' truth side channel, and its alarm.

``firmware-model --truth URL`` sends each emulated vehicle's true position as
LOCAL_POSITION_NED (``firmware_model/world/truth_report.py``). :class:`SeparationMonitor` is the
sans-IO core: it keeps the latest true position per sysid, and after each update the smallest
pairwise distance among vehicles heard within ``max_age_s``; an alarm is raised when it falls
below the fleet's safety distance (the vehicles' wingspan plus the GPS's relative error,
``gcs.config.VehicleFacts``), and counted once per excursion. Vehicles without truth (a real
airframe) are monitored on the station's GPS view instead, by the caller.

The channel is plain UDP on loopback, unsigned, so anyone on the machine can send to it. The
monitor therefore binds its sender (``link/peer_binding.py``): the first source whose datagram
holds a valid LOCAL_POSITION_NED of a fleet sysid (the firmware-model process, which speaks
first: it sends from its first tick), never re-bound. Datagrams from any other source are
dropped unparsed and counted (``foreign_datagrams``). A bound frame whose ``time_boot_ms``
moves backwards, or lies ahead of the station's clock by more than ``time_slack_s`` (the
bench's one epoch makes the two clocks the same; the slack covers a late turn of the
station), is refused and counted (``time_jumps``): one forged time far ahead would otherwise
stop the track from taking any later sample. Each frame is judged against the station's
clock, not against the last accepted frame, so a refusal never makes the next one likelier.

Trust on first use alone would hand the channel to a process that speaks before the
firmware-model does (the bench opens the port before it starts the vehicles), so the bench
also vouches for the sender: :func:`owned_by` tells whether a local UDP address is a socket
of the firmware-model process it started (Linux ``/proc``), and only such a source may bind.

The true track (:class:`TruthTrack`) covers the whole run in bounded memory: the recent
``RECENT_SAMPLES`` at the full rate, older samples decimated by two per level.
"""

from __future__ import annotations

import math
import os
from collections import deque

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from gcs.ground_vehicle import vehicle_key
from link import wire
from link.peer_binding import ACCEPT, BOUND, PeerBinding

TRACK_DT_S = 0.1  # the side channel's period (10 Hz): one sample per vehicle per period
RECENT_SAMPLES = 6_000  # full-rate samples kept per vehicle: the last 10 minutes at 10 Hz
LEVEL_SAMPLES = 3_000  # samples per older level; level j keeps every 2**j-th sample
TIME_SLACK_S = 2.0  # assumed: station seconds a frame's vehicle time may lead the station's clock
ALARM_HYSTERESIS = 0.1  # assumed: an alarm clears 10 % above the safety distance (one alarm per excursion)


class TruthTrack:
    """One vehicle's true states over the whole run, in bounded memory.

    Level 0 holds the most recent ``recent`` samples (the full rate); a sample leaving a full
    level goes to the next, which keeps every second one it receives (level j: every 2**j-th
    sample, ``level`` of them). Memory grows with the logarithm of the run's length; a 4-hour
    run at 10 Hz needs 6 levels. Samples are (time, (x, y, z, vx, vy, vz)).
    """

    def __init__(self, recent: int = RECENT_SAMPLES, level: int = LEVEL_SAMPLES) -> None:
        if recent < 1 or level < 1:
            raise ValueError(f"recent and level must be >= 1; got {recent!r}, {level!r}")
        self.caps = (recent, level)
        self.levels: list[deque] = [deque()]
        self.received = [0]
        self.last_t: float | None = None
        self.count = 0

    def __len__(self) -> int:
        return sum(len(lv) for lv in self.levels)

    def append(self, t_s: float, state) -> None:
        self.last_t = t_s
        self.count += 1
        self._push(0, (t_s, tuple(state)))

    def _push(self, j: int, item) -> None:
        if j == len(self.levels):
            self.levels.append(deque())
            self.received.append(0)
        if j > 0:
            self.received[j] += 1
            if self.received[j] % 2 == 0:  # keep the first of every two
                return
        lv = self.levels[j]
        lv.append(item)
        if len(lv) > self.caps[0 if j == 0 else 1]:
            self._push(j + 1, lv.popleft())

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Times (m,) and states (m, 6) of every kept sample, oldest first."""
        items = [it for lv in reversed(self.levels) for it in lv]
        t = np.array([it[0] for it in items], dtype=float)
        x = np.array([it[1] for it in items], dtype=float).reshape(len(items), 6)
        return t, x


def truth_key(msg) -> int:
    """The vehicle key (``gcs.ground_vehicle.vehicle_key``: network * 256 + sysid) of a truth
    frame: its network is its component id less 1 (``firmware_model.world.truth_report.truth_compid``)."""
    return vehicle_key(msg.get_srcComponent() - wire.VEHICLE_COMPID, msg.get_srcSystem())


# up to this many vehicles the separation is evaluated after every frame, over all pairs (as
# ever); a larger fleet once per truth datagram, by each vehicle's nearest neighbour (a KD-tree):
# all pairs after every frame is O(n^3) per datagram and starved the station at 300 vehicles
PER_FRAME_MAX = 64


class SeparationMonitor:
    """Latest true positions per vehicle key (the sysid on one network; :func:`truth_key`); the
    minimum separation so far; alarms."""

    def __init__(
        self,
        sysids: list[int],
        names: list[str],
        safety_m: float,
        max_age_s: float = 0.5,
        time_slack_s: float = TIME_SLACK_S,
        vouch=None,
    ) -> None:
        self.time_slack_s = float(time_slack_s)
        # vouch(source) -> bool: may this source bind (the bench: a socket of its firmware-model)?
        self.vouch = vouch
        self._refused_sources: dict = {}  # sources vouch refused (bounded: a flood cannot grow it)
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
        # the one sender of the channel: bound on its first valid frame, never moved
        self.sender = PeerBinding(rebind_after_s=math.inf)
        self.foreign_datagrams = 0  # from another source than the bound sender: dropped unread
        self.time_jumps = 0  # bound frames refused for an implausible time_boot_ms
        self._vehicle_t = [-math.inf] * n  # vehicle time of each vehicle's last accepted frame
        # the true track of each vehicle (truth_at), the whole run in bounded memory
        self.tracks = [TruthTrack() for _ in range(n)]
        self.extrapolated = {"before_first": 0, "after_last": 0, "max_s": 0.0}
        self._pending = False  # a position stored and its separation not yet evaluated

    def feed(self, data: bytes, now_s: float, source=None) -> None:
        """One datagram from the side channel, from ``source`` (its address), at station time
        ``now_s``. ``source`` None: one caller-vouched source (a test feeding bytes)."""
        source = "caller" if source is None else source
        if self.sender.source is None:
            msgs = wire.WireCodec(0, 0).parse(data)  # a parser of its own: nothing buffered
            binding = any(
                m.get_msgId() == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED and truth_key(m) in self.index
                for m in msgs
            )
            if binding and self.vouch is not None:
                binding = source not in self._refused_sources and bool(self.vouch(source))
                if not binding and len(self._refused_sources) < 256:
                    self._refused_sources[source] = True
            if self.sender.offer(source, "datagram", binding, now_s) != BOUND:
                self.foreign_datagrams += 1
                return
        elif self.sender.offer(source, "datagram", False, now_s) != ACCEPT:
            self.foreign_datagrams += 1
            return
        else:
            msgs = self.codec.parse(data)
        for msg in msgs:
            k = self.index.get(truth_key(msg))
            if k is None:
                self.foreign += 1
                continue
            mid = msg.get_msgId()
            if mid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                t_s = msg.time_boot_ms / 1000.0
                if not self._plausible(k, t_s, now_s):
                    self.time_jumps += 1
                    continue
                self.update(k, (msg.x, msg.y, msg.z), now_s)
                self._record(k, t_s, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
            elif mid == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT and msg.name == "sp_lat":
                self.setpoint_latency_s[k] = float(msg.value)
        if self._pending:
            self.evaluate(now_s)

    def _plausible(self, k: int, t_s: float, now_s: float) -> bool:
        """Vehicle k's clock may not run backwards, nor lead the station's clock by more than
        ``time_slack_s`` (the bench's shared epoch)."""
        if t_s < self._vehicle_t[k] - 1e-3 or t_s > now_s + self.time_slack_s:
            return False
        self._vehicle_t[k] = max(self._vehicle_t[k], t_s)
        return True

    def _record(self, k: int, t_s: float, pos, vel) -> None:
        """Keep vehicle k's true state at its own time ``t_s`` (the vehicle clock; the bench's
        shared epoch makes it the station's), at most every ``TRACK_DT_S``."""
        track = self.tracks[k]
        if track.last_t is not None and t_s - track.last_t < TRACK_DT_S - 1e-9:
            return
        track.append(t_s, (*pos, *vel))

    def truth_at(self, times_s) -> np.ndarray | None:
        """Every vehicle's true position at each of ``times_s`` (T, n, 3); None if a vehicle has
        no sample.

        Exact at a kept sample. Between two kept samples at most 1.5 ``TRACK_DT_S`` apart, the
        earlier one moved on by its true velocity; between decimated (older) samples, the cubic
        Hermite curve through both (positions and velocities). Outside the span of the history
        (before a vehicle's first sample, or more than 2 ``TRACK_DT_S`` after its last) the
        nearest sample is moved along its velocity, and that is counted in
        :attr:`extrapolated` (``before_first``, ``after_last``, ``max_s``), which the summary
        reports."""
        times = np.asarray(times_s, dtype=float)
        out = np.full((times.size, len(self.tracks), 3), np.nan)
        for k, track in enumerate(self.tracks):
            if not len(track):
                return None
            t, x = track.arrays()
            j = np.searchsorted(t, times, side="right") - 1
            before = j < 0
            j = np.clip(j, 0, t.size - 1)
            dt = times - t[j]
            out[:, k, :] = x[j, :3] + x[j, 3:] * dt[:, None]
            nxt = np.minimum(j + 1, t.size - 1)
            gap = t[nxt] - t[j]
            wide = (~before) & (nxt > j) & (gap > 1.5 * TRACK_DT_S + 1e-9)
            if wide.any():
                out[wide, k, :] = _hermite(t[j[wide]], x[j[wide]], t[nxt[wide]], x[nxt[wide]], times[wide])
            after = (j == t.size - 1) & (dt > 2 * TRACK_DT_S)
            ex = self.extrapolated
            ex["before_first"] += int(before.sum())
            ex["after_last"] += int(after.sum())
            if before.any() or after.any():
                ex["max_s"] = max(ex["max_s"], float(np.max(np.abs(dt[before | after]))))
        return out

    def observe(self, sysid: int, pos_ned_m, vel_ned_mps, now_s: float) -> None:
        """A true state from another channel than the side channel (an ArduPlane SITL's
        SIM_STATE on its own link), at station time ``now_s``: the same separation and track."""
        k = self.index.get(sysid)
        if k is None:
            self.foreign += 1
            return
        self.update(k, pos_ned_m, now_s)
        if self._pending:
            self.evaluate(now_s)
        self._record(k, now_s, tuple(pos_ned_m), tuple(vel_ned_mps))

    def update(self, k: int, pos_ned_m, now_s: float) -> None:
        """Vehicle k's true position at station time ``now_s``; then the separation (in a
        fleet of more than PER_FRAME_MAX vehicles, the caller's :meth:`evaluate` once per datagram)."""
        self.pos[k] = pos_ned_m
        self.time_s[k] = now_s
        self.updates += 1
        if len(self.pos) <= PER_FRAME_MAX:
            self.evaluate(now_s)
        else:
            self._pending = True

    def evaluate(self, now_s: float) -> None:
        """The separation of the fresh positions (at most ``max_age_s`` old) and the alarm."""
        self._pending = False
        fresh = np.flatnonzero(now_s - self.time_s <= self.max_age_s)
        if fresh.size < 2:
            return
        p = self.pos[fresh]
        if fresh.size <= PER_FRAME_MAX:
            d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
            iu = np.triu_indices(fresh.size, 1)
            j = int(np.argmin(d[iu]))
            current, a, b = float(d[iu][j]), fresh[iu[0][j]], fresh[iu[1][j]]
        else:  # all pairs would be O(n^2) per datagram: each vehicle's nearest neighbour (KD-tree)
            from scipy.spatial import cKDTree

            dist, idx = cKDTree(p).query(p, k=2)
            j = int(np.argmin(dist[:, 1]))
            current, a, b = float(dist[j, 1]), fresh[min(j, idx[j, 1])], fresh[max(j, idx[j, 1])]
        self.current_m = current
        if self.current_m < self.min_m:
            self.min_m = self.current_m
            self.min_at_s = now_s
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
            "truth_foreign_frames": self.foreign + self.foreign_datagrams,
            "truth_foreign_sysid_frames": self.foreign,
            "truth_foreign_datagrams": self.foreign_datagrams,
            "truth_sender": None if self.sender.source is None else str(self.sender.source),
            "truth_time_jumps": self.time_jumps,
            "truth_track_samples": [len(tr) for tr in self.tracks],
            "truth_at_extrapolated": dict(self.extrapolated),
        }


def _hermite(t0, x0, t1, x1, t) -> np.ndarray:
    """Positions on the cubic Hermite curves through states x0 at t0 and x1 at t1 ((m, 6) each)."""
    h = (t1 - t0)[:, None]
    s = ((t - t0)[:, None]) / h
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * x0[:, :3] + h10 * h * x0[:, 3:] + h01 * x1[:, :3] + h11 * h * x1[:, 3:]


def owned_by(pid: int, source, proto: str = "udp") -> bool:
    """Is ``source`` (host, port) a ``proto`` ("udp" or "tcp") socket of process ``pid``? Linux
    ``/proc``: the socket's inode from ``/proc/net/udp`` (IPv4) or ``udp6`` (``tcp``, ``tcp6``),
    then ``pid``'s descriptors. False when the answer cannot be had."""
    if not (isinstance(source, tuple) and len(source) >= 2) or proto not in ("udp", "tcp"):
        return False
    port = int(source[1])
    inodes = set()
    for table in (f"/proc/net/{proto}", f"/proc/net/{proto}6"):
        try:
            with open(table) as fh:
                next(fh, None)
                for row in fh:
                    cols = row.split()
                    if len(cols) > 9 and int(cols[1].rsplit(":", 1)[1], 16) == port:
                        inodes.add(cols[9])
        except OSError:
            continue
    if not inodes:
        return False
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return False
    for fd in fds:
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:[") and link[8:-1] in inodes:
            return True
    return False
