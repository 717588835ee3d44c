"""The ground station's MAVLink face: ``GroundEndpoint``, sans-IO, for every vehicle of a fleet.

Owns what the ground says and hears on the wire; every field meaning and scaling is the wire
contract's (``link/wire/``), used, never redefined. It never touches a socket or a clock: the
runner (``hil/lockstep/mavlink_link.py`` on the virtual clock, ``gcs/realtime_station.py`` on
``time.monotonic()``) feeds it bytes with ``receive(data, now_s)`` and sends what ``poll`` and
``commands`` return. ``now_s`` is the station clock.

The endpoint parses, dispatches and composes; each MAVLink service is a module of its own, as
ArduPilot's GCS_MAVLink keeps one file per protocol behind ``GCS_Common``:

=============================  ===============================================================
``gcs/ground_params.py``       :class:`GroundParams`, how the endpoint behaves
``gcs/ground_vehicle.py``      :class:`VehicleLink`, what the ground knows of one vehicle
``gcs/command_retry.py``       ``CommandRetry``: every retried COMMAND_LONG (MAVSDK's
                               MavlinkCommandSender: command, target, timeout, result by id)
``gcs/ground_handshake.py``    heartbeat, GUIDED requests, position stream rate, clock probes,
                               and every COMMAND_ACK
``gcs/ground_intake.py``       HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, STATUSTEXT,
                               RADIO_STATUS; report times and clock offsets; the plausibility
                               gate; route binding ("Identities")
``gcs/ground_alarms.py``       alarms, and the mode rule with its takeovers
``gcs/ground_setpoints.py``    SET_ATTITUDE_TARGET per command profile ("paper", "ardupilot"),
                               DO_CHANGE_SPEED (``gcs/speed_command.py``), the radio back-off
``gcs/ground_summary.py``      the summary
``gcs/formation_commander.py`` onboard guidance: the formation's changes (MAV_CMD_USER_1..3)
                               instead of setpoints, and the separation alarm
=============================  ===============================================================

Heard (from any vehicle, one byte stream or many; frames are told apart by their sysid): the
handlers of ``_handlers`` for frames of compid 1 from a sysid of the fleet; RADIO_STATUS from the
ground radio (sysid 51); everything else valid is counted as ignored; frames from sysids the
fleet does not list are counted as ``unknown_sysid``; bad bytes are counted by cause
(``wire.FrameParser``) and dropped. Nothing on the wire raises.

Sent (sysid 255, compid 190): what the handshake's retries produce (:meth:`poll`, key 0 for
every vehicle, else the vehicle's sysid) and the setpoints (:meth:`commands`).

Which vehicles it expects comes from the fleet's ``[[vehicle]]`` sysids (:meth:`from_config`).

Signing (``signing=``, a ``link.signing.LinkSigning``): everything sent is signed, one stream
per destination (link ID = target sysid, 0 for the broadcast heartbeat; with per-vehicle keys
each heartbeat goes to one vehicle in turn, ``gcs/ground_handshake.py``); what is received must
be correctly signed (RADIO_STATUS excepted) or it is dropped before any handler and counted
(``signing_<kind>`` in ``counters``). Each message :meth:`receive` returns carries its verdict
(``wire.signing_verdict(msg).kind == "ok"``: signed), for binding a route on the first signed
frame. Refused frames raise the alarm ``unsigned_frames`` (no signature) or ``bad_signature``
(a signature not made with the key, or a malformed one), one alarm per frame, one line per kind
at most every ``gcs.ground_alarms.ALARM_PERIOD_S``: a flood of them is an attack the summary
shows, as ``foreign_source`` shows one on an unsigned fleet. The real-time station persists its
timestamp next to the key (``link/signing.py``). The runner routes a vehicle's frames to its bound address (:meth:`bound_source`).
"""

from __future__ import annotations

import math
from collections import Counter

from gcs.config import StationConfig
from gcs.due_index import DueIndex
from gcs.formation import FormationGuidance
from gcs.formation_commander import FormationCommander, formation_changes
from gcs.ground_alarms import ALARM_PERIOD_S, ALARMS_KEEP, TAKEOVER_WINDOW_S, AlarmLog, ModeRule
from gcs.ground_handshake import Handshake
from gcs.ground_intake import RADIO_SYSID, ClockOffsets, RouteBinding, TelemetryIntake
from gcs.ground_params import STALE_PERIODS, GroundParams
from gcs.ground_setpoints import Setpoints
from gcs.ground_summary import ground_summary
from gcs.ground_vehicle import (
    NETWORK_STRIDE,
    STATUSTEXT_KEEP,
    PositionReport,
    VehicleLink,
    vehicle_links,
)
from gcs.guidance import GuidanceParams
from gcs.report_polls import ReportPolls
from gcs.safety import safety_distance
from gcs.speed_command import SpeedCommands
from gcs.stream_slowdown import StreamSlowdown
from link import wire
from link.wire import mavlink

__all__ = [
    "ALARMS_KEEP",
    "ALARM_PERIOD_S",
    "GROUND_COUNTERS",
    "RADIO_SYSID",
    "STALE_PERIODS",
    "STATUSTEXT_KEEP",
    "TAKEOVER_WINDOW_S",
    "GroundEndpoint",
    "GroundParams",
    "PositionReport",
    "VehicleLink",
]

# a formation part unanswered for this many guidance periods is sent again: its COMMAND_ACK
# waits for the vehicle's report slot (up to a period) and crosses the channel once more
FORMATION_RETRY_PERIODS = 3
# poll() looks at the vehicles the heap has due up to now + this: wider than the retries' and the
# stale timeout's own tolerances (1e-9 s), so none is missed; each is then judged exactly
_DUE_MARGIN_S = 1e-6

GROUND_COUNTERS = (
    "unknown_sysid",  # valid frames from a sysid the fleet does not list
    "ignored_messages",  # valid frames the ground has no use for
    "acks_for_others",  # COMMAND_ACKs addressed to another ground station
    "positions",
    "rejected_positions",  # GLOBAL_POSITION_INT refused by the plausibility gates (by reason per vehicle)
    "rejected_probes",  # ATTITUDE clock probes ahead of the clock offset
    "foreign_source_frames",  # frames of a bound vehicle's sysid from another source, dropped
    "unbound_frames",  # frames of a vehicle before its first binding frame, dropped
    "heartbeats",
    "tx_frames",
    "tx_bytes",
)
# refused frames that raise an alarm: (counter of link/signing, alarm kind)
SIGNING_ALARMS = (
    ("signing_unsigned", "unsigned_frames"),
    ("signing_bad_signature", "bad_signature"),
    ("signing_malformed", "bad_signature"),
)


class GroundEndpoint:
    """The ground's end of the MAVLink link to the vehicles ``(name, sysid)``, in fleet order
    (index i: the station's vehicle i), around the fleet origin ``origin_lla`` (lat_deg, lon_deg,
    alt_m: local NED is relative to it), from station time ``now_s`` (first heartbeat due then).

    ``tlog`` (``gcs.tlog.TlogWriter``): every frame received and sent is appended, stamped with
    the station time. ``profiles``: one of ``link.wire.COMMAND_PROFILES`` per vehicle (None: all
    "paper"), with the DO_CHANGE_SPEED rule ``speed_deadband_mps`` / ``speed_interval_s``
    (``gcs/speed_command.py``). ``signing``: a ``link.signing.LinkSigning``. ``facts``: one
    ``gcs.config.VehicleFacts`` per vehicle, the plausibility gates' bounds (None: the wire's
    speed envelope and the EB-85A's error, ``gcs.plausibility.PlausibilityParams``).
    """

    def __init__(
        self,
        vehicles,
        origin_lla,
        params: GroundParams | None = None,
        now_s: float = 0.0,
        tlog=None,
        profiles=None,
        speed_deadband_mps: float = GuidanceParams.speed_deadband_mps,
        speed_interval_s: float = GuidanceParams.speed_interval_s,
        speed_ratio_tau_s: float = GuidanceParams.speed_ratio_tau_s,
        ardupilot_pitch: bool = GuidanceParams.ardupilot_pitch,
        bank_max_deg: float = GuidanceParams.phi_max_deg,
        course_deadband_deg: float = GuidanceParams.course_deadband_deg,
        course_refresh_s: float = GuidanceParams.course_refresh_s,
        signing=None,
        facts=None,
    ) -> None:
        self.params = p = params or GroundParams()
        self.origin_lla = tuple(float(v) for v in origin_lla)
        now_s = float(now_s)
        self.vehicles = vehicle_links(vehicles, self.origin_lla, now_s, facts)
        # by vehicle key (network * 256 + sysid, gcs.ground_vehicle.vehicle_key): the sysid on a
        # station of one network
        self.by_key = {v.key: v for v in self.vehicles}
        self.counters: dict[str, int] = {k: 0 for k in GROUND_COUNTERS}
        # signing (link.signing.LinkSigning): sign all, accept only correctly signed (+ RADIO_STATUS)
        self.codec = wire.WireCodec(
            wire.GCS_SYSID, wire.GCS_COMPID, p.mavlink_version, self.counters, signing=signing
        )
        self.mav = self.codec.mav
        self.tlog = tlog
        self.start_s = self.now_s = now_s
        self.networks: tuple[str, ...] = ()  # the fleet's network names (the summary names them)
        self.tx_types: Counter = Counter()
        self.rx_types: Counter = Counter()
        self._held: dict[int, bytearray] = {}  # poll()'s output for the next burst (slotted)
        # the setpoint stream's period (the guidance period, from_config); None: no back-off
        self.setpoint_period_s: float | None = None
        # the services (module docstring), sharing the vehicle records and the counters
        self.alarm_log = AlarmLog()
        self.mode_rule = ModeRule(self.alarm_log, p.engage_together)
        self.handshake = Handshake(
            self.vehicles, p, self.codec, self._pack, self.mode_rule, self.counters, now_s
        )
        self.clocks = ClockOffsets(p, self.alarm_log, self.counters)
        self.routes = RouteBinding(self.alarm_log, self.counters)
        self.slowdown = StreamSlowdown()
        self.intake = TelemetryIntake(
            self.vehicles, p, self.clocks, self.mode_rule, self.alarm_log, self.slowdown, self.counters
        )
        self.speed = SpeedCommands(
            [v.sysid for v in self.vehicles], speed_deadband_mps, speed_interval_s, speed_ratio_tau_s
        )
        for v, state in zip(self.vehicles, self.speed.vehicles):
            v.commands[mavlink.MAV_CMD_DO_CHANGE_SPEED] = state.retry  # its ACKs find it by id
        self.setpoints = Setpoints(
            self.vehicles,
            p,
            profiles,
            self.speed,
            self.slowdown,
            self.mav,
            self._pack,
            roll_only=not ardupilot_pitch,
            bank_max_rad=math.radians(bank_max_deg),
            course_deadband_deg=course_deadband_deg,
            course_refresh_s=course_refresh_s,
        )
        self.profiles = self.setpoints.profiles  # command profiles (link.wire.COMMAND_PROFILES)
        self.alarm_counts = self.alarm_log.counts  # alarm kind -> how many
        self.alarms = self.alarm_log.lines  # the latest alarm lines (now_s, vehicle, kind, text)
        self._handlers = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.intake.on_heartbeat,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.intake.on_global_position,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self.clocks.on_attitude,
            mavlink.MAVLINK_MSG_ID_COMMAND_ACK: self.handshake.on_command_ack,
            mavlink.MAVLINK_MSG_ID_STATUSTEXT: self.intake.on_statustext,
        }
        self.commander: FormationCommander | None = None  # onboard guidance (command_formation)
        self.polls: ReportPolls | None = None  # polled reports (GroundParams.poll_reports, from_config)
        # the per-vehicle timers in a heap (gcs/due_index.py), so a loop turn costs O(log N):
        # touched when a vehicle is heard, sent to, taken over or handed back; all of them
        # once, when the last vehicle's first position makes the fleet "all reported"
        self._unreported = {v.index for v in self.vehicles if v.last_position_rx_s is None}
        self._due = DueIndex(len(self.vehicles), self._vehicle_due_s)
        self._changed: set[int] = set()  # heard or timed since take_changed(): the runner's status lines

    @classmethod
    def from_config(
        cls,
        config: StationConfig,
        params: GroundParams | None = None,
        now_s: float = 0.0,
        tlog=None,
        signing=None,
    ) -> GroundEndpoint:
        """The vehicles of a station configuration, in its (the fleet file's) order."""
        g = config.guidance
        ground = cls(
            [(v.name, v.sysid, v.network) for v in config.vehicles],
            config.origin_lla,
            params,
            now_s,
            tlog,
            profiles=[v.command_profile for v in config.vehicles],
            speed_deadband_mps=g.speed_deadband_mps,
            speed_interval_s=g.speed_interval_s,
            speed_ratio_tau_s=g.speed_ratio_tau_s,
            ardupilot_pitch=g.ardupilot_pitch,
            bank_max_deg=g.phi_max_deg,
            course_deadband_deg=g.course_deadband_deg,
            course_refresh_s=g.course_refresh_s,
            signing=signing,
            facts=config.facts,
        )
        ground.setpoint_period_s = 1.0 / config.guidance_rate_hz
        ground.networks = tuple(config.networks)
        if ground.params.poll_reports:
            keys = [v.key for v in ground.vehicles]
            ground.poll_reports_with(ReportPolls(keys, ground.setpoint_period_s, float(now_s)))
        if config.guidance_where == "onboard":
            centre = FormationGuidance(config).centre_at
            safety = safety_distance(config.facts).safety_m  # span + 95 % relative error
            ground.command_formation(formation_changes(config.phases, centre), safety)
        return ground

    def poll_reports_with(self, polls: ReportPolls) -> None:
        """Polled reports (``gcs/report_polls.py``): ``polls`` decides when each vehicle is asked,
        and hears each report and heartbeat (a heartbeat out of phase is asked for again)."""
        self.polls = polls
        on_heartbeat, on_position = self.intake.on_heartbeat, self.intake.on_global_position

        def heartbeat(v, msg, now_s: float) -> None:
            on_heartbeat(v, msg, now_s)
            if polls.heartbeat_heard(v.key, now_s) and v.stream.result is not None:
                v.stream.result = None  # heartbeat_phase sends it again, with the next poll

        def position(v, msg, now_s: float) -> None:
            on_position(v, msg, now_s)
            polls.report_heard(v.key, now_s)

        self._handlers[mavlink.MAVLINK_MSG_ID_HEARTBEAT] = heartbeat
        self._handlers[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] = position

    def command_formation(self, changes, safety_m: float) -> None:
        """Onboard guidance: send ``changes`` (``link.wire.FormationChange``, schedule order)
        instead of setpoints, ask a vehicle for GUIDED once it holds the first, and raise the
        separation alarm below ``safety_m`` (``gcs/formation_commander.py``)."""
        period = self.setpoint_period_s or 1.0 / self.params.heartbeat_rate_hz
        self.commander = FormationCommander(
            self.vehicles,
            changes,
            FORMATION_RETRY_PERIODS * max(period, self.params.mode_retry_s),
            period,
            self._pack,
            self.mav,
            self.alarm_log,
            safety_m,
        )
        self.mode_rule.ready = self.commander.ready
        for command in wire.FORMATION_COMMANDS:
            self.handshake.answers[command] = self.commander.answered

    # -- what the services hold, as the endpoint's attributes ------------------------------------
    @property
    def epoch_s(self) -> float | None:
        """Station time of the formation's t = 0 (``gcs/ground_intake.py``)."""
        return self.clocks.epoch_s

    @property
    def radio_status(self) -> dict | None:
        return self.intake.radio_status

    @property
    def radio_status_count(self) -> int:
        return self.intake.radio_status_count

    # -- clocks ----------------------------------------------------------------------------------
    def fix_epoch(self, epoch_s: float) -> None:
        """The formation's t = 0 is station time ``epoch_s``, not the first reporter's boot
        (the bench: the station and the vehicles it spawned share one epoch)."""
        self.clocks.fix_epoch(epoch_s)

    def formation_time(self, now_s: float) -> float:
        """The formation schedule's time at station time ``now_s`` (``gcs/ground_intake.py``)."""
        return self.clocks.formation_time(now_s)

    # -- bytes in --------------------------------------------------------------------------------
    def receive(self, data: bytes, now_s: float, source=None, network: int = 0) -> list:
        """Parse ``data`` (from any vehicle of MAVLink network ``network``) and act on every
        complete frame.

        ``source``: where the bytes came from (hashable, e.g. ``(port index, address)``), for
        the identity binding (``gcs/ground_intake.py``, "Identities"); None: one trusted stream.
        ``network``: which network's sysids the frames carry (the vehicles' ``network``; the
        runner knows it from the port the bytes came in on).
        Returns the valid messages decoded (pymavlink objects; dropped ones included). Bad
        input is counted in ``counters``, never raised.
        """
        now_s = float(now_s)
        self.now_s = max(self.now_s, now_s)
        c = self.counters
        refused = [c.get(counter, 0) for counter, _ in SIGNING_ALARMS]
        msgs = self.codec.parse(data)
        for (counter, kind), before in zip(SIGNING_ALARMS, refused):
            if c.get(counter, 0) > before:
                self.alarm_log.raise_station(
                    kind,
                    f"{c[counter] - before} frame(s) refused ({counter}, {c[counter]} so far)"
                    + (f" from {source}" if source is not None else ""),
                    now_s,
                    c[counter] - before,
                )
        touched: dict[int, VehicleLink] = {}
        heard: dict[int, VehicleLink] = {}
        base = network * NETWORK_STRIDE
        by_key = self.by_key
        if self.tlog is not None:  # the datagram's frames, in one write
            self.tlog.write_frames(now_s, [m.get_msgbuf() for m in msgs])
        for msg in msgs:
            kind = msg.get_type()
            self.rx_types[kind] += 1
            src = msg.get_srcSystem()
            v = by_key.get(base + src)
            if v is None:
                if kind == "RADIO_STATUS" and src == RADIO_SYSID:
                    self.intake.on_radio_status(msg)
                elif src == wire.GCS_SYSID:
                    self.counters["ignored_messages"] += 1  # our own echo, or another ground
                else:
                    self.counters["unknown_sysid"] += 1
                continue
            if source is not None and not self.routes.admit(v, msg, kind, source, now_s):
                continue
            v.heard_s = now_s
            heard[v.index] = v
            v.rx_types[kind] += 1
            handler = self._handlers.get(msg.get_msgId())
            if handler is None or msg.get_srcComponent() != wire.VEHICLE_COMPID:
                self.counters["ignored_messages"] += 1
                continue
            handler(v, msg, now_s)
            touched[v.index] = v
        # the vehicles this datagram spoke for; every other vehicle's timeout is poll()'s (each
        # turn), so a datagram costs O(its frames), not O(fleet): the station carries more vehicles
        for v in touched.values():
            self.intake.check_stale(v, now_s)
        self._changed.update(heard)
        for i, v in heard.items():
            self._due.touch(i)
            if self._unreported and v.last_position_rx_s is not None and i in self._unreported:
                self._unreported.discard(i)
                if not self._unreported:
                    self._due.touch_all()  # all reported: GUIDED may now be asked of every vehicle
        return msgs

    def bound_source(self, key: int):
        """The source vehicle ``key``'s sysid is bound to (what the runner routes its frames to),
        or None. ``key``: ``gcs.ground_vehicle.vehicle_key(network, sysid)``, the sysid on a
        station of one network."""
        v = self.by_key.get(key)
        return None if v is None else v.binding.source

    # -- alarms and the operator -----------------------------------------------------------------
    def take_alarms(self) -> list:
        """Alarm lines (now_s, vehicle, kind, text) raised since the last call (at most ALARMS_KEEP)."""
        return self.alarm_log.take()

    def take_over(self, index: int, reason: str, now_s: float | None = None) -> None:
        """The station's operator has vehicle ``index``: the station stops asking it for GUIDED."""
        self.mode_rule.take_over(self.vehicles[index], reason, self.now_s if now_s is None else float(now_s))
        self._due.touch(index)
        self._changed.add(index)

    def hand_back(self, index: int) -> None:
        """Vehicle ``index`` is the station's again: GUIDED is asked for if it is not in it."""
        self.mode_rule.hand_back(self.vehicles[index], self.now_s)
        self._due.touch(index)
        self._changed.add(index)

    # -- reports out -----------------------------------------------------------------------------
    def feed_station(self, station) -> int:
        """Hand every report new since the last call to ``station`` (formation time); returns how many."""
        return self.intake.feed_station(station)

    def report_age_s(self, now_s: float):
        """(n,) age of each vehicle's latest report at station time ``now_s`` (NaN: none yet)."""
        return self.intake.report_age_s(now_s)

    # -- bytes out -------------------------------------------------------------------------------
    def _pack(self, msg, now_s: float, link_id: int | None = None) -> bytes:
        frame = self.codec.pack(msg, link_id)
        if self.tlog is not None:
            self.tlog.write(now_s, frame)
        self.tx_types[msg.get_type()] += 1
        self.counters["tx_frames"] += 1
        self.counters["tx_bytes"] += len(frame)
        return frame

    def _vehicle_due_s(self, index: int) -> float:
        """Vehicle ``index``'s earliest timer: a request's retry or its link's stale timeout."""
        v = self.vehicles[index]
        return min(self.handshake.vehicle_due_s(v, not self._unreported), self.intake.stale_due_s(v))

    def next_event_s(self) -> float:
        """Earliest station time at which :meth:`poll` has something to do."""
        # under polled reports the heartbeat waits for a poll's burst (ground_handshake.py)
        t = (
            self._due.first_s()
            if self.polls is not None
            else min(self.handshake.next_heartbeat_s, self._due.first_s())
        )
        if self.commander is not None:
            t = min(t, self.commander.next_event_s())
        if self.polls is not None:
            t = min(t, self.polls.next_s())
        return max(t, self.now_s)

    def poll(self, now_s: float) -> dict[int, bytes]:
        """Heartbeat, mode-switch and stream-request retries due by ``now_s``; stale checks.

        Returns ``{0: bytes for every vehicle, key: bytes for that vehicle}`` (the vehicle key,
        ``gcs.ground_vehicle.vehicle_key``: its sysid on a station of one network; keys with
        nothing to send are left out). Only the vehicles the timer heap has due by ``now_s``
        are looked at (in index order); every other one has nothing due.
        """
        now_s = float(now_s)
        self.now_s = max(self.now_s, now_s)
        out: dict[int, bytearray] = {}
        polled = self.polls.take_due(now_s) if self.polls is not None else None
        if polled is None or polled:  # polled reports: only in a poll's burst, in a slot
            self.handshake.heartbeat(now_s, out)
        due_index = self._due.take_due(now_s + _DUE_MARGIN_S)
        self._changed.update(due_index)
        due = [self.vehicles[i] for i in due_index]
        self.intake.check_all_stale(now_s, due)  # before or after the requests: they do not read it
        self.handshake.requests(now_s, not self._unreported, out, due)
        if self.commander is not None:
            self.commander.requests(now_s, out)
        if polled:  # each vehicle's guidance, its poll and its heartbeat's phase, in its slot
            for key in polled:  # vehicle keys (the sysids on a station of one network)
                v = self.by_key[key]
                frames = out.setdefault(key, bytearray())
                frames.extend(self.polls.held.pop(key, b""))
                frames.extend(self._pack(ReportPolls.request(self.mav, v.sysid), now_s))
                self.handshake.heartbeat_phase(v, now_s, out)
        if self.params.slotted:
            for k, b in out.items():
                self._held.setdefault(k, bytearray()).extend(b)
            return {}
        return {k: bytes(b) for k, b in out.items()}

    def take_changed(self) -> list:
        """The vehicles (``VehicleLink``, in index order) heard, timed out or handed over since
        the last call: the only ones whose link state or engagement can have changed."""
        changed = [self.vehicles[i] for i in sorted(self._changed)]
        self._changed.clear()
        return changed

    def take_held(self) -> dict[int, bytes]:
        """What poll() held for the guidance burst (``GroundParams.slotted``), and forget it."""
        held = {k: bytes(b) for k, b in self._held.items() if b}
        self._held.clear()
        return held

    def commands(self, step, now_s: float) -> dict[int, bytes]:
        """The setpoints for a ``gcs.formation.GuidanceStep`` (``gcs/ground_setpoints.py``): {vehicle key: bytes}.

        Onboard guidance: no setpoints; the reports are checked for the separation alarm."""
        if self.commander is not None:
            self.commander.monitor(float(now_s))
            return {}
        if self.polls is not None:  # held for each vehicle's slot (gcs/report_polls.py)
            self.polls.anchor(float(now_s))
            self.polls.hold(self.setpoints.commands(step, float(now_s), self.setpoint_period_s))
            return {}
        return self.setpoints.commands(step, float(now_s), self.setpoint_period_s)

    # -- summary ---------------------------------------------------------------------------------
    def summary(self, now_s: float) -> dict:
        """What the ground saw, per vehicle and in total (JSON-serialisable; ``gcs/ground_summary.py``)."""
        out = ground_summary(self, now_s)
        if self.polls is not None:
            names = {v.key: v.name for v in self.vehicles}
            out["report_polls"] = {names[s]: n for s, n in self.polls.sent.items()}
            out["heartbeats_rephased"] = {names[s]: n for s, n in self.polls.rephased.items()}
            out["polls_waited"] = {names[s]: n for s, n in self.polls.waited.items()}
        return out
