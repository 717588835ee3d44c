"""The ground station's alarms, and the mode rule with its takeovers: sans-IO, ``now_s`` given.

Alarms (:class:`AlarmLog`) are counted by kind (``counts``); one line per vehicle and kind at
most every ``ALARM_PERIOD_S`` goes to :meth:`AlarmLog.take` (the real-time station prints
them), and the latest ``ALARMS_KEEP`` lines to the summary.

The mode rule (:class:`ModeRule`): the station wants every vehicle in GUIDED unless a person
has taken it over. It re-requests GUIDED (``gcs/ground_handshake.py`` sends the request) from
any heard vehicle whose latest HEARTBEAT (or the ACK of its own request) shows another mode,
except:

- **taken over**: an engaged vehicle left GUIDED for a mode an operator chose *and the change
  is explained*: a COMMAND_ACK (ACCEPTED) to a mode change (DO_SET_MODE, SET_MODE) addressed to
  another ground station (target sysid 251..254: ground software by convention, not ours),
  overheard within ``TAKEOVER_WINDOW_S`` before the HEARTBEAT that shows the new mode (ArduPilot
  acknowledges to the GCS that asked, and a shared radio carries that to every station), or the
  station's own operator said so (:meth:`ModeRule.take_over`, for a CLI or the fleet's
  tooling). It lasts until the vehicle is back in GUIDED (handed back), reboots (a new clock
  timeline, ``gcs/ground_intake.py``), or :meth:`ModeRule.hand_back`. Alarm ``taken_over``;
- **the wings-level command-loss failsafe** (HEARTBEAT CRITICAL with CRUISE, FS_LONG_ACTN 0) of
  an engaged vehicle: the next setpoint resumes it, no mode switch is needed.

So a vehicle never engaged is engaged whatever it reports (the first time once every vehicle
has reported a position, ``GroundParams.engage_together``); a restarted vehicle (back in
CRUISE), one whose GUIDED was a forged HEARTBEAT, and one switched to CRUISE by an unexplained
command (a third process, or a command from sysid 255 that was not ours) are asked again (alarm
``mode_lost``). A vehicle whose failsafe chose LOITER or RTL (FS_LONG_ACTN 2 / 1: CRITICAL with
LOITER / RTL) is recovering, not taken over: it is asked for GUIDED again as long as it is heard,
so as soon as its link is live again. Limits: an operator's change the station cannot hear
explained (another GCS on a separate link) is fought until the station is told
(:meth:`ModeRule.take_over`); an unsigned forger commanding as another GCS sysid is
indistinguishable from an operator (with signing the vehicle refuses its command in the first
place).
"""

from __future__ import annotations

from collections import Counter, deque

from gcs.ground_vehicle import VehicleLink
from link import wire
from link.wire import mavlink

TAKEOVER_WINDOW_S = 3.0  # assumed: an operator's mode ACK explains a HEARTBEAT this much later (1 Hz)
ALARM_PERIOD_S = 1.0  # one alarm line per vehicle and kind at most this often (all are counted)
ALARMS_KEEP = 32  # latest alarm lines kept for the summary
MODE_COMMANDS = (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAVLINK_MSG_ID_SET_MODE)  # what a mode ACK answers


class AlarmLog:
    """Alarms by kind, and their rate-limited lines (now_s, vehicle, kind, text)."""

    def __init__(self) -> None:
        self.counts: Counter = Counter()  # alarm kind -> how many (every one, lines or not)
        self.lines: deque = deque(maxlen=ALARMS_KEEP)  # the latest lines
        self._new: deque = deque(maxlen=ALARMS_KEEP)  # lines not yet taken by take()
        self._station_s: dict[str, float] = {}  # kind -> time of its latest station line

    def raise_(self, v: VehicleLink, kind: str, text: str, now_s: float) -> None:
        """Count an alarm of ``kind`` for ``v``; a line unless one went out within ALARM_PERIOD_S."""
        self.counts[kind] += 1
        last = v.alarm_s.get(kind)
        if last is not None and now_s - last < ALARM_PERIOD_S:
            return
        v.alarm_s[kind] = now_s
        line = (round(now_s, 6), f"{v.name}({v.sysid})", kind, text)
        self.lines.append(line)
        self._new.append(line)

    def raise_station(self, kind: str, text: str, now_s: float, count: int = 1) -> None:
        """Count ``count`` alarms of ``kind`` that no vehicle's record holds (frames refused
        before their sender is known, e.g. unsigned to a signed station); a line at most every
        ALARM_PERIOD_S per kind."""
        if count <= 0:
            return
        self.counts[kind] += count
        last = self._station_s.get(kind)
        if last is not None and now_s - last < ALARM_PERIOD_S:
            return
        self._station_s[kind] = now_s
        line = (round(now_s, 6), "station", kind, text)
        self.lines.append(line)
        self._new.append(line)

    def take(self) -> list:
        """Alarm lines raised since the last call (at most ALARMS_KEEP)."""
        out = list(self._new)
        self._new.clear()
        return out


class ModeRule:
    """Which vehicles the station asks for GUIDED, and which a person has (module docstring)."""

    def __init__(self, alarms: AlarmLog, engage_together: bool) -> None:
        self.alarms = alarms
        self.engage_together = engage_together
        # before its first engagement a vehicle must also be ready for GUIDED (onboard guidance:
        # it holds the formation, gcs/formation_commander.py); by default every vehicle is
        self.ready = lambda v: True

    def wants_guided(self, v: VehicleLink, all_reported: bool) -> bool:
        """Should GUIDED be asked of ``v`` now?"""
        if v.heard_s is None or v.guided_now or v.taken_over is not None:
            return False
        if not v.engaged:
            return (all_reported or not self.engage_together) and self.ready(v)
        s = v.status
        # the wings-level command-loss failsafe: the next setpoint resumes it
        return not (s is not None and s.failsafe and s.custom_mode == wire.CUSTOM_MODE_CRUISE)

    def engage(self, v: VehicleLink, now_s: float) -> None:
        """``v`` is in GUIDED (its HEARTBEAT, or the ACCEPTED answer to our request)."""
        if v.engaged and not v.guided_now:
            v.reengagements += 1
        v.guided_now = True
        v.mode.close()
        v.taken_over = None  # back in GUIDED: handed back
        if not v.engaged:
            v.engaged = True
            v.engaged_s = now_s

    def left_guided(self, v: VehicleLink, status: wire.VehicleStatus, now_s: float) -> None:
        """A HEARTBEAT in another mode than GUIDED: taken over, or asked again."""
        was_guided, v.guided_now = v.guided_now, False
        if not v.engaged or v.taken_over is not None or status.failsafe:
            return  # never engaged: engage it; a failsafe: recovery, not a takeover
        ack = v.foreign_mode_ack
        if ack is not None and now_s - ack[0] <= TAKEOVER_WINDOW_S:
            v.foreign_mode_ack = None
            v.takeovers += 1
            v.taken_over = f"mode {status.mode_name} set by GCS {ack[1]}"
            self.alarms.raise_(v, "taken_over", v.taken_over, now_s)
        elif was_guided:
            v.mode_lost += 1
            self.alarms.raise_(
                v, "mode_lost", f"left GUIDED for {status.mode_name}, unexplained: GUIDED asked again", now_s
            )

    def on_ack_for_other_gcs(self, v: VehicleLink, msg, now_s: float) -> None:
        """A COMMAND_ACK from ``v`` to another ground station: an operator's mode change?"""
        if (
            msg.command in MODE_COMMANDS
            and msg.result == mavlink.MAV_RESULT_ACCEPTED
            and wire.SYSID_MAX < msg.target_system < wire.GCS_SYSID
        ):
            v.foreign_mode_ack = (now_s, int(msg.target_system))  # an operator's mode change
            s = v.status
            if v.engaged and v.taken_over is None and s is not None and not s.guided and not s.failsafe:
                self.left_guided(v, s, now_s)  # its HEARTBEAT came first

    def take_over(self, v: VehicleLink, reason: str, now_s: float) -> None:
        """The station's operator has ``v``: the station stops asking it for GUIDED."""
        if v.taken_over is None:
            v.takeovers += 1
        v.taken_over = str(reason)
        self.alarms.raise_(v, "taken_over", v.taken_over, now_s)

    def hand_back(self, v: VehicleLink, now_s: float) -> None:
        """``v`` is the station's again: GUIDED is asked for if it is not in it."""
        v.taken_over = None
        v.mode.expedite(now_s)
