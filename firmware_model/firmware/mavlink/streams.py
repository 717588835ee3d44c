"""Stream scheduling: which periodic messages the vehicle sends, and when.

HEARTBEAT at ``heartbeat_rate_hz`` (staggered over the first period by vehicle index unless the
schedule is slotted); GLOBAL_POSITION_INT once per new GPS fix or at a rate (from the latest fix,
or the truth for a vehicle without a GPS); ATTITUDE and SYS_STATUS at a rate or off. The rates
are set by the ``EndpointParams``, changed by SET_MESSAGE_INTERVAL and the SR0_* parameters
(``params.py``), and catch up without bursting after a stall.
"""

from __future__ import annotations

import math

from firmware_model.firmware.mavlink.outbox import Outbox
from firmware_model.firmware.mavlink.telemetry import (
    MSG_ATTITUDE,
    MSG_GLOBAL_POSITION_INT,
    MSG_SYS_STATUS,
    Telemetry,
)
from firmware_model.firmware.mavlink.timing import EPS_S, next_due
from link.wire import mavlink

STREAMABLE = (MSG_ATTITUDE, MSG_GLOBAL_POSITION_INT, MSG_SYS_STATUS)  # SET_MESSAGE_INTERVAL accepts these
#: the streams as the SR0_* parameters name them (params.py)
STREAMS = {"position": MSG_GLOBAL_POSITION_INT, "attitude": MSG_ATTITUDE, "sys_status": MSG_SYS_STATUS}


def interval(rate_hz: float, per_fix: bool) -> float | None:
    """Interval (s) for a rate: 0 Hz means per fix (position) or off (attitude)."""
    if rate_hz > 0:
        return 1.0 / rate_hz
    return 0.0 if per_fix else None


class Streams:
    """The periodic messages of vehicle ``index`` of ``batch``.

    An interval per stream: None off, 0.0 one per new fix (position only), else seconds.

    Parameters
    ----------
    params : firmware_model.firmware.endpoint.EndpointParams
        The rates at start (and what SET_MESSAGE_INTERVAL's "default" restores), the heartbeat
        stagger, the position source.
    telemetry : Telemetry
        Builds the messages.
    outbox : Outbox
        Where they go.
    batch, index : the vehicle (``n``, ``time_s``, ``latest_fix``, ``latest_fixes``, ``truth_fix``)
    now_s : float
        Start time.
    """

    def __init__(self, params, telemetry: Telemetry, outbox: Outbox, batch, index: int, now_s: float):
        self.params = p = params
        self.telemetry = telemetry
        self.outbox = outbox
        self.batch = batch
        self.index = index
        # Vehicle 0 sends its first HEARTBEAT at once; the others are spread over the first
        # period unless the schedule is slotted (EndpointParams.heartbeat_stagger).
        stagger = index / batch.n if p.heartbeat_stagger else 0.0
        self._next_heartbeat_s = now_s + stagger / p.heartbeat_rate_hz
        self._intervals_s: dict[int, float | None] = {
            MSG_GLOBAL_POSITION_INT: interval(p.position_rate_hz, per_fix=True),
            MSG_ATTITUDE: interval(p.attitude_rate_hz, per_fix=False),
            MSG_SYS_STATUS: interval(p.sys_status_rate_hz, per_fix=False),
        }
        self._next_due_s: dict[int, float] = {
            MSG_GLOBAL_POSITION_INT: now_s,
            MSG_ATTITUDE: now_s,
            MSG_SYS_STATUS: now_s + (index / batch.n) / max(p.sys_status_rate_hz, 1.0),
        }
        self._last_fix_seq = None

    # -- the rates ----------------------------------------------------------------------------
    def rate_hz(self, stream: str) -> float:
        """An SR0_* parameter's value: Hz; for position 0 = one per fix, -1 = off; else 0 = off."""
        interval_s = self._intervals_s[STREAMS[stream]]
        if interval_s is None:
            return -1.0 if stream == "position" else 0.0
        return 0.0 if interval_s == 0.0 else 1.0 / interval_s

    def set_rate_hz(self, stream: str, rate_hz: float) -> None:
        msg_id = STREAMS[stream]
        if rate_hz < 0 or (rate_hz == 0 and stream != "position"):
            self._intervals_s[msg_id] = None
        else:
            self._intervals_s[msg_id] = 0.0 if rate_hz == 0 else 1.0 / rate_hz
        self._next_due_s[msg_id] = self.batch.time_s

    def set_message_interval(self, msg_id: float, interval_us: float, now_s: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL (param1 message id, param2 us: -1 off, 0 default): its result."""
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)) or int(msg_id) not in STREAMABLE:
            return mavlink.MAV_RESULT_DENIED
        msg_id = int(msg_id)
        if interval_us < 0:
            self._intervals_s[msg_id] = None
        elif interval_us == 0:
            rate = {
                MSG_GLOBAL_POSITION_INT: self.params.position_rate_hz,
                MSG_ATTITUDE: self.params.attitude_rate_hz,
                MSG_SYS_STATUS: self.params.sys_status_rate_hz,
            }[msg_id]
            self._intervals_s[msg_id] = interval(rate, per_fix=msg_id == MSG_GLOBAL_POSITION_INT)
        else:
            self._intervals_s[msg_id] = interval_us * 1e-6
        self._next_due_s[msg_id] = now_s
        return mavlink.MAV_RESULT_ACCEPTED

    # -- the periodic part --------------------------------------------------------------------
    def poll(self, now_s: float) -> None:
        """Queue whatever is due: HEARTBEAT, then GLOBAL_POSITION_INT, ATTITUDE, SYS_STATUS."""
        if now_s + EPS_S >= self._next_heartbeat_s:
            self.outbox.send(self.telemetry.heartbeat())
            period = 1.0 / self.params.heartbeat_rate_hz
            self._next_heartbeat_s += period
            if self._next_heartbeat_s <= now_s:  # fell behind (a stall): do not burst
                self._next_heartbeat_s = now_s + period
        self._poll_position(now_s)
        self._poll_attitude(now_s)
        self._poll_sys_status(now_s)

    def _poll_sys_status(self, now_s: float) -> None:
        interval_s = self._intervals_s[MSG_SYS_STATUS]
        if interval_s is None or now_s + EPS_S < self._next_due_s[MSG_SYS_STATUS]:
            return
        self.outbox.send(self.telemetry.sys_status(now_s))
        self._next_due_s[MSG_SYS_STATUS] = next_due(
            self._next_due_s[MSG_SYS_STATUS], max(interval_s, 1e-6), now_s
        )

    def _poll_position(self, now_s: float) -> None:
        interval_s = self._intervals_s[MSG_GLOBAL_POSITION_INT]
        if interval_s is None:
            return
        if interval_s == 0.0:  # one per new fix
            fixes = getattr(self.batch, "latest_fixes", None)  # cheap check before building a fix
            if fixes is not None and fixes.fix_seq == self._last_fix_seq:
                return
            fix = self.batch.latest_fix(self.index)
            if fix is not None and fix.fix_seq != self._last_fix_seq:
                self._last_fix_seq = fix.fix_seq
                self.outbox.send(self.telemetry.global_position(fix))
            return
        if now_s + EPS_S >= self._next_due_s[MSG_GLOBAL_POSITION_INT]:
            if self.params.position_source == "truth":
                fix = self.batch.truth_fix(self.index)
            else:
                fix = self.batch.latest_fix(self.index)
            due = next_due(self._next_due_s[MSG_GLOBAL_POSITION_INT], interval_s, now_s)
            if fix is None:
                return
            if fix.fix_seq >= 0 and fix.fix_seq == self._last_fix_seq:
                self._next_due_s[MSG_GLOBAL_POSITION_INT] = due  # no new fix (a GPS dropout): none sent
                return
            self._last_fix_seq = fix.fix_seq
            self.outbox.send(self.telemetry.global_position(fix))
            self._next_due_s[MSG_GLOBAL_POSITION_INT] = due

    def _poll_attitude(self, now_s: float) -> None:
        interval_s = self._intervals_s[MSG_ATTITUDE]
        if interval_s is None or now_s + EPS_S < self._next_due_s[MSG_ATTITUDE]:
            return
        self.outbox.send(self.telemetry.attitude(now_s))
        self._next_due_s[MSG_ATTITUDE] = next_due(
            self._next_due_s[MSG_ATTITUDE], max(interval_s, 1e-6), now_s
        )
