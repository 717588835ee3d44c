"""Polled position reports: the ground asks each vehicle for its GLOBAL_POSITION_INT in that
vehicle's own slot, sans-IO.

Why. Over a shared half-duplex radio (the MU-2) reports that the vehicles stream on their own
clocks key up at random phases and collide: ArduPlane's streams (SRx_* rates, or
SET_MESSAGE_INTERVAL) cannot be phased. The emulated firmware phases its stream to a slot after
the ground's burst (``link/stream_phases.py``, "slotted"); a real autopilot cannot. So the
ground polls instead: one ``COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(GLOBAL_POSITION_INT)`` per
vehicle and guidance period, vehicle k of n at ``(k + 1) / (n + 1)`` of the period after the
guidance update (the "staggered" rule: the ground's burst keeps phase 0). ArduPilot answers a
REQUEST_MESSAGE at once (``GCS_MAVLINK::handle_command_request_message``): the report and a
COMMAND_ACK, in the vehicle's slot and nowhere else, so the channel's schedule is the ground's.
The budget prices both (``[link] uplink`` COMMAND_LONG and ``downlink`` COMMAND_ACK at the
guidance rate).

The guidance goes in the slot too. A vehicle answers every command at once (COMMAND_ACK), so a
burst of commands to every vehicle at phase 0 draws every vehicle's answer at the same instant,
where they collide (measured through the MU-2 model with three ArduPlane SITL planes: 58
collisions in 72 s). So under polling the ground holds each vehicle's guidance frames
(:meth:`ReportPolls.hold`) and sends them with that vehicle's poll, in its slot: the vehicle's
answers (the commands' ACKs, the report) go on air one vehicle after another. The price is
latency: vehicle k's command waits (k + 1) / (n + 1) of the period.

The heartbeats go in the slots too. A vehicle's own HEARTBEAT (ArduPilot's, 1 Hz on every
channel) keys its radio up at its boot's phase, wherever the slots are: with three ArduPlane
SITL planes through the MU-2 model, 153 of 1518 transmissions collided, most of them
heartbeats. So with its first polls the ground asks each vehicle for its HEARTBEAT at a whole
number of guidance periods (``GroundParams.vehicle_heartbeat_interval_s``, the budget's
``downlink`` HEARTBEAT rate; ``gcs/ground_handshake.py`` ``heartbeat_phase``), from its first
poll until answered (the real-time station's guidance runs on the polls' grid from its start,
so the anchoring below moves it by the first update's lateness only):
ArduPilot counts a deferred message's interval from the command's receipt and keeps that
clock (``GCS_MAVLINK::set_ap_message_interval``), so each heartbeat then follows the vehicle's
report in its own slot. The station's own heartbeat goes out only with a poll's burst.

That phase is the receipt's, and the receipt may not be in the slot: with three ArduPlane SITL
planes the ground's first polls queued behind the start's traffic and went out in one packet,
and all three heartbeats then came at one phase (colliding every few periods). So the ground
checks each heartbeat against the vehicle's latest polled report (:meth:`ReportPolls.
heartbeat_heard`): one more than ``PHASE_TOLERANCE`` of a slot away from it is out of phase,
and the ground asks again with the next poll (``rephased`` counts these).

One poll after another. The slots are nearly full (the ground's burst and the vehicle's
answer, 0.4-0.7 s of a 0.5 s slot with three planes at 0.5 Hz), so an answer that ends late
meets the next slot's poll; when the two radios key up within the MU-2's 2 ms sensing delay
they collide (2 of the 7 collisions in 240 s with three ArduPlane SITL planes). So vehicle
k's poll waits for vehicle k - 1's report of the same round, and ``CHAIN_GUARD_S`` after it,
but never longer than ``CHAIN_WAIT`` of a slot after its own slot time (a lost answer holds
nothing up); the first vehicle of a period waits for nothing.

The grid. Until the first guidance update the polls run on a grid from the endpoint's start
(the station needs every vehicle's position before it can guide any); from the first update on,
on the updates' grid (:meth:`ReportPolls.anchor`). A poll whose report does not come is not
repeated: the next period's poll is the retry.
"""

from __future__ import annotations

import math

from link import wire
from link.wire import mavlink

# assumed: of a slot, period / (n + 1): a heartbeat this far from its report is out of phase
PHASE_TOLERANCE = 0.5
# hub polling: a poll waits for the previous vehicle's report, and this long after it for the
# packets that may trail it (the MU-2 model's post-TX backoff is 1-8 slots of 10 ms, then its
# 2 ms turnaround): assumed
CHAIN_GUARD_S = 0.1
CHAIN_WAIT = 0.5  # assumed: of a slot, the longest a poll waits for the previous vehicle's report


class ReportPolls:
    """The polls of the module docstring for the vehicles ``sysids`` (fleet order; the ground
    endpoint passes its vehicle keys, ``gcs.ground_vehicle.vehicle_key``, which are the sysids on
    a station of one network)."""

    def __init__(self, sysids, period_s: float, start_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s must be > 0; got {period_s!r}")
        self.sysids = [int(s) for s in sysids]
        self.period_s = float(period_s)
        n = len(self.sysids)
        self.offsets_s = [(k + 1) * self.period_s / (n + 1) for k in range(n)]
        self.origin_s = float(start_s)
        self.anchored = False
        self.sent = dict.fromkeys(self.sysids, 0)
        self._next = [self.origin_s + o for o in self.offsets_s]
        self.held: dict[int, bytes] = {}  # sysid -> guidance frames to send with its next poll
        self.report_rx_s: dict[int, float] = {}  # sysid -> when its latest report came
        self.rephased = dict.fromkeys(self.sysids, 0)  # heartbeats found out of phase
        self.tolerance_s = PHASE_TOLERANCE * self.period_s / (n + 1)
        self.wait_s = CHAIN_WAIT * self.period_s / (n + 1)
        self._sent_s = [-math.inf] * n  # when each one's latest poll went
        self.waited = dict.fromkeys(self.sysids, 0)  # polls held for the previous one's report

    def hold(self, frames: dict[int, bytes]) -> None:
        """The guidance frames of an update ({sysid: bytes}), each sent with its vehicle's next
        poll (a newer update's frames replace older ones not yet sent)."""
        for sysid, b in frames.items():
            if b:
                self.held[sysid] = b

    def anchor(self, update_s: float) -> None:
        """The first guidance update was at ``update_s``: poll on its grid from now on."""
        if self.anchored:
            return
        self.anchored = True
        self.origin_s = float(update_s)
        self._next = [self.origin_s + o for o in self.offsets_s]

    def _due_s(self, k: int) -> float:
        """When vehicle ``k``'s next poll may go: its slot time, held for vehicle ``k - 1``'s
        report when that one was polled this round (module docstring, "One poll after another")."""
        t = self._next[k]
        if k == 0:
            return t
        asked = self._sent_s[k - 1]
        if asked <= t - self.period_s:  # not polled this round (skipped): nothing to wait for
            return t
        heard = self.report_rx_s.get(self.sysids[k - 1], -math.inf)
        if heard >= asked:
            return max(t, min(heard + CHAIN_GUARD_S, t + self.wait_s))
        return t + self.wait_s

    def next_s(self) -> float:
        """The earliest poll due (station time)."""
        return min(self._due_s(k) for k in range(len(self._next))) if self._next else math.inf

    def take_due(self, now_s: float) -> list[int]:
        """The sysids whose poll is due by ``now_s``; each moves to its next period (a missed
        period is skipped, never sent late in a burst)."""
        out = []
        for k, t in enumerate(self._next):
            due = self._due_s(k)
            if due <= now_s:
                out.append(self.sysids[k])
                self.sent[self.sysids[k]] += 1
                self.waited[self.sysids[k]] += due > t
                self._sent_s[k] = now_s
                periods = math.floor((now_s - t) / self.period_s) + 1
                self._next[k] = t + periods * self.period_s
        return out

    def report_heard(self, sysid: int, now_s: float) -> None:
        """Vehicle ``sysid``'s GLOBAL_POSITION_INT came at ``now_s`` (its answer to a poll)."""
        self.report_rx_s[sysid] = float(now_s)

    def heartbeat_heard(self, sysid: int, now_s: float) -> bool:
        """Vehicle ``sysid``'s HEARTBEAT came at ``now_s``: is it out of phase with its report
        (more than ``tolerance_s`` from it, modulo the period)? Counted in ``rephased``."""
        last = self.report_rx_s.get(sysid)
        if last is None:
            return False
        d = (float(now_s) - last + 0.5 * self.period_s) % self.period_s - 0.5 * self.period_s
        if abs(d) <= self.tolerance_s:
            return False
        self.rephased[sysid] = self.rephased.get(sysid, 0) + 1
        return True

    @staticmethod
    def request(mav, sysid: int):
        """The poll for vehicle ``sysid``: REQUEST_MESSAGE(GLOBAL_POSITION_INT), a pymavlink message."""
        return mav.command_long_encode(
            sysid,
            wire.VEHICLE_COMPID,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
            0,
            float(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
            0,
            0,
            0,
            0,
            0,
            0,
        )
