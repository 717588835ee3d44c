"""The vehicle's MAVLink endpoint: sans-IO, one per emulated vehicle of a ``VehicleBatch``.

Owns what one vehicle says and hears on the wire (issue 3, section 3), as the SH7145F's
telemetry task would: it never touches a socket or the clock. The runner feeds it bytes with
``receive(data, now_s)`` and sends what ``poll(now_s)`` returns; ``now_s`` is the fleet's time.

What it does (field meanings and scalings are the wire contract's, ``link/wire/``):

- HEARTBEAT at 1 Hz, truthful about armed / guided / failsafe and the mode (mode machine:
  ``mode.py``; ``custom_mode`` ArduPlane's number: CRUISE 7, RTL 11, LOITER 12, GUIDED 15).
- GLOBAL_POSITION_INT once per new GPS fix (``VehicleBatch.latest_fix``), or at a configured rate.
- ATTITUDE when asked (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE).
- SYS_STATUS at 1 Hz (``SR0_EXT_STAT``), also on request: the sensors and control loops the
  vehicle has and their health (``sys_status.py``).
- Parameters: PARAM_REQUEST_LIST (the whole table, paced at ``param_rate_hz``),
  PARAM_REQUEST_READ (by name or index) and PARAM_SET, answered with PARAM_VALUE; the table and
  its refusals are ``params.py``.
- LOITER and RTL: the firmware's own navigation (``loiter.py``) turns the circle into heading
  and pitch setpoints at 10 Hz, at AIRSPEED_CRUISE; LOITER circles where it was entered, RTL
  circles home (the fleet origin, HOME_POSITION), both at WP_LOITER_RAD.
- SET_ATTITUDE_TARGET: accepted when addressed to this sysid or 0 and the vehicle is GUIDED;
  ``type_mask`` honoured; the quaternion becomes (phi, theta, psi) and ``thrust`` the commanded
  airspeed (``wire.thrust_to_airspeed``), handed to ``VehicleBatch.set_setpoint``. The firmware's
  command shaper turns them into servo references (``command_shaper.py``). That is command
  profile "paper"; a vehicle of profile "ardupilot" reads it as ArduPlane does
  (``mavlink/setpoint.py``: angles per ``wire.ardupilot_axes``, ``thrust`` a throttle) and
  takes its airspeed from MAV_CMD_DO_CHANGE_SPEED (``mavlink/commands.py``).
- COMMAND_LONG / COMMAND_INT / SET_MODE -> COMMAND_ACK (``mavlink/commands.py``, its ``_COMMANDS``).
- The mission protocol for the mission, fence and rally lists, all empty (``mavlink/mission.py``):
  MISSION_COUNT 0, an upload of n > 0 refused NO_SPACE, as ArduPlane answers them.
- Command-loss failsafe: in GUIDED with no valid setpoint for ``failsafe_timeout_s``
  (FS_LONG_TIMEOUT) the failsafe action (FS_LONG_ACTN) runs. 0 (default): the setpoint becomes
  wings level, the last commanded heading, AIRSPEED_CRUISE (trim unless set) and trim pitch;
  HEARTBEAT reports it (system_status CRITICAL, custom_mode CRUISE); the next valid setpoint
  resumes GUIDED, announced again. 1: RTL, 2: LOITER (custom_mode RTL / LOITER, CRITICAL), which
  stay until the next mode change, as ArduPlane's long failsafe does. STATUSTEXT announces it.
- Onboard guidance (``onboard_law=``, ``firmware/onboard.py``): the vehicle evaluates the
  formation field itself; it takes every neighbour's GLOBAL_POSITION_INT it overhears and the
  ground's formation changes (COMMAND_LONG MAV_CMD_USER_1..3, ``link.wire.FormationChange``),
  and its own output is a setpoint like a ground one.
- Bad input is counted in ``counters`` by cause and dropped, never raised.
- Signing (with a key, ``signing=``; ``link/signing.py``): every frame sent is signed, and
  every frame received must be correctly signed, or it is dropped before any handler and
  counted by kind (``signing_unsigned``, ``signing_bad_signature``, ``signing_replay``,
  ``signing_too_old``). That covers SET_ATTITUDE_TARGET, COMMAND_LONG / COMMAND_INT, SET_MODE,
  PARAM_SET, and the requests too: PARAM_REQUEST_LIST / _READ, REQUEST_MESSAGE and
  SET_MESSAGE_INTERVAL change what the vehicle puts on a 4800 bps channel (a forged
  PARAM_REQUEST_LIST alone is 20 frames a second), and a ground HEARTBEAT is what the vehicle
  believes about its ground station. Only RADIO_STATUS is taken unsigned (the local modem's,
  which has no key), as the spec advises and ArduPilot does.

The vehicle is airborne from the first tick, so it is armed throughout: an arm command is
acknowledged (already armed), a disarm is refused (``MAV_RESULT_DENIED``), as ArduPlane refuses
to disarm in flight; the model has no engine-off state to go to.

Where it lives: this module is the dispatch. :class:`VehicleEndpoint` parses, drops what is
addressed to another system or component (counted), and routes each message to the service that
owns it (``VehicleEndpoint._routes``); ``poll`` runs the services' periodic parts in a fixed
order. The services are ``firmware/mavlink/`` (its ``__init__`` has the map): ``outbox.py``
(frames out, the TDMA slot, STATUSTEXT), ``telemetry.py`` (the messages built from the vehicle's
state), ``streams.py`` (the stream schedule), ``parameters.py`` (the PARAM_* protocol),
``commands.py``, ``mission.py`` (MISSION_*), ``setpoint.py`` (SET_ATTITUDE_TARGET) and ``navigation.py`` (mode changes, the
failsafe, LOITER / RTL).
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model.firmware.loiter import LOITER_RADIUS_DEFAULT_M, LoiterTarget
from firmware_model.firmware.mavlink.commands import Commands
from firmware_model.firmware.mavlink.mission import MissionService
from firmware_model.firmware.mavlink.navigation import FAILSAFE_ACTIONS, MODE_REQUESTS, Navigation
from firmware_model.firmware.mavlink.outbox import STATUSTEXT_KEEP, Outbox
from firmware_model.firmware.mavlink.parameters import ParameterService
from firmware_model.firmware.mavlink.setpoint import SetpointIntake
from firmware_model.firmware.mavlink.streams import STREAMABLE, STREAMS, Streams
from firmware_model.firmware.mavlink.telemetry import (
    FLIGHT_SW_VERSION,
    HOLDING_MODE,
    MSG_ATTITUDE,
    MSG_AUTOPILOT_VERSION,
    MSG_GLOBAL_POSITION_INT,
    MSG_HEARTBEAT,
    MSG_HOME_POSITION,
    MSG_SYS_STATUS,
    REQUESTABLE,
    Telemetry,
)
from firmware_model.firmware.mode import Mode, ModeMachine
from firmware_model.firmware.onboard import OnboardGuidance, OnboardParams
from link import wire
from link.validate import Check
from link.wire import mavlink

__all__ = [
    "VehicleEndpoint",
    "EndpointParams",
    "ENDPOINT_COUNTERS",
    # the services' names, as they were when all of it lived here
    "FAILSAFE_ACTIONS",
    "MODE_REQUESTS",
    "HOLDING_MODE",
    "FLIGHT_SW_VERSION",
    "STATUSTEXT_KEEP",
    "STREAMABLE",
    "STREAMS",
    "REQUESTABLE",
    "MSG_HEARTBEAT",
    "MSG_ATTITUDE",
    "MSG_GLOBAL_POSITION_INT",
    "MSG_AUTOPILOT_VERSION",
    "MSG_HOME_POSITION",
    "MSG_SYS_STATUS",
]

#: what a message must be addressed to before its handler sees it (``VehicleEndpoint._routes``)
_UNADDRESSED = "unaddressed"  # HEARTBEAT
_SYSTEM = "system"  # target_system this sysid or 0 (SET_MODE has no target_component)
_COMPONENT = "component"  # and target_component this compid (1) or 0


class _Delegated:
    """An endpoint attribute kept by one of its services: ``ep.<name>`` reads and writes
    ``ep.<service>.<attr>`` (``attr`` defaults to the same name)."""

    def __init__(self, service: str, attr: str | None = None) -> None:
        self.service = service
        self.attr = attr

    def __set_name__(self, owner, name: str) -> None:
        self.attr = self.attr or name

    def __get__(self, ep, owner=None):
        if ep is None:
            return self
        return getattr(getattr(ep, self.service), self.attr)

    def __set__(self, ep, value) -> None:
        setattr(getattr(ep, self.service), self.attr, value)


ENDPOINT_COUNTERS = (
    "other_sysid",  # messages addressed to another system (commands, setpoints, mode changes)
    "other_compid",  # addressed to this system but another component
    "setpoints_applied",
    "setpoint_not_guided",  # valid setpoints refused because the mode is not GUIDED
    "bad_setpoints",  # quaternion not a rotation, NaN thrust
    "empty_setpoints",  # both attitude and thrust ignored by type_mask
    "thrust_clamped",  # thrust outside 0..1, clamped
    "commands",
    "unsupported_commands",
    "ignored_messages",  # valid messages this vehicle has no use for
    "tx_frames",
    "tx_bytes",
    "tx_overflow_bytes",  # frames dropped because poll() was not called for too long
    "failsafe_engaged",
    "failsafe_cleared",
    "statustexts",  # STATUSTEXT messages announced (the latest STATUSTEXT_KEEP are kept)
    "param_values_sent",  # PARAM_VALUE messages queued (list, read, set answers)
    "param_sets",  # PARAM_SET applied
    "param_sets_refused",  # PARAM_SET answered with the unchanged value (read-only, range, type)
    "param_unknown",  # PARAM_REQUEST_READ / PARAM_SET naming no parameter (or a bad index)
    "mission_requests",  # MISSION_REQUEST_LIST / _REQUEST(_INT) / COUNT / CLEAR_ALL (mission/mission.py)
    "mission_refused",  # of them answered with a MISSION_ACK other than ACCEPTED
)


@dataclass(frozen=True)
class EndpointParams:
    """How a vehicle's MAVLink endpoint behaves (defaults and their sources)."""

    failsafe_timeout_s: float = (
        2.0  # assumed: between PX4 COM_OF_LOSS_T (1 s) and ArduPlane (3 s), hardware.md
    )
    heartbeat_rate_hz: float = 1.0  # confirmed: MAVLink microservice convention, 1 Hz
    position_rate_hz: float = 0.0  # 0: one GLOBAL_POSITION_INT per new GPS fix (EB-85A 5 Hz, paper)
    attitude_rate_hz: float = 0.0  # 0: ATTITUDE only on request
    initial_mode: str = "CRUISE"  # assumed: airborne, holding, until a GCS selects GUIDED
    origin_lla: tuple[float, float, float] | None = None  # None: the fleet's (VehicleParams.origin_lla)
    tx_queue_limit_bytes: int = 65536  # assumed: bounds memory if poll() stalls
    failsafe_action: int = 0  # FS_LONG_ACTN: 0 wings level (the behaviour of record), 1 RTL, 2 LOITER
    loiter_radius_m: float = LOITER_RADIUS_DEFAULT_M  # WP_LOITER_RAD: ArduPlane's 60 m, + clockwise
    sys_status_rate_hz: float = 1.0  # SR0_EXT_STAT: ArduPilot streams SYS_STATUS at 1-2 Hz
    param_rate_hz: float = 20.0  # assumed: PARAM_VALUEs per second while sending the whole list
    # True: heartbeats are spread over the first period by vehicle index (i / n), so a process
    # flying many vehicles does not send them all in one tick. False: the first heartbeat goes
    # at the start time, with the position stream's first report: a slotted schedule
    # (link/stream_phases.py) starts each vehicle there, so its heartbeat shares its report's
    # radio packet and slot instead of keying up in another vehicle's.
    heartbeat_stagger: bool = True
    # > 0: a TDMA slot. The vehicle transmits only at its start time + k x this period (the
    # slotted schedule, link/stream_phases.py: its report's slot); whatever it has to say in
    # between (a COMMAND_ACK, a STATUSTEXT) waits for the next slot and goes in that packet,
    # instead of keying up in another vehicle's. 0: every poll sends what it has.
    tx_slot_period_s: float = 0.0
    # "fix": GLOBAL_POSITION_INT carries the latest GPS fix. "truth": the true state at the
    # send time (a vehicle without a GPS, ideal avionics: the paper's simulation, whose station
    # has the truth at every guidance update); it needs a position rate.
    position_source: str = "fix"

    def __post_init__(self) -> None:
        check = Check(self, "endpoint.")
        check.positive("failsafe_timeout_s", "heartbeat_rate_hz", "tx_queue_limit_bytes", "param_rate_hz")
        check.non_negative("position_rate_hz", "attitude_rate_hz", "sys_status_rate_hz", "tx_slot_period_s")
        check.rule(
            self.failsafe_action in FAILSAFE_ACTIONS,
            f"failsafe_action must be one of {sorted(FAILSAFE_ACTIONS)}; got {self.failsafe_action!r}",
            "failsafe_action",
        )
        try:
            LoiterTarget((0.0, 0.0), self.loiter_radius_m)
        except ValueError as exc:
            check.fail(f"loiter_radius_m: {exc}", "loiter_radius_m")
        check.rule(
            self.position_source in ("fix", "truth"),
            f"position_source must be 'fix' or 'truth'; got {self.position_source!r}",
            "position_source",
        )
        check.rule(
            self.position_source != "truth" or bool(self.position_rate_hz),
            "position_source 'truth' needs a position_rate_hz > 0",
            "position_rate_hz",
        )
        check.rule(
            self.initial_mode in ("CRUISE", "GUIDED"),
            f"initial_mode must be 'CRUISE' or 'GUIDED'; got {self.initial_mode!r}",
            "initial_mode",
        )


class VehicleEndpoint:
    """MAVLink endpoint of vehicle ``index`` of ``batch``, speaking as ``sysid``/compid 1.

    The services (``firmware/mavlink/``) are its attributes ``outbox``, ``telemetry``,
    ``streams``, ``parameters``, ``navigation``, ``setpoints`` and ``commands``; the vehicle's
    state they share is ``mode`` and ``counters``. The tunables the parameter table reads and
    writes, and the state logs read, are the endpoint's attributes as before, kept by the
    service that uses them (``_Delegated``).

    Parameters
    ----------
    batch : firmware_model.vehicle.VehicleBatch
        Uses ``setpoint``, ``set_setpoint``, ``latest_fix``, ``truth``, ``trim_speed_mps``,
        ``time_s`` and ``params.origin_lla``.
    index : int
        The vehicle within the batch.
    sysid : int
        MAVLink system id, 1..250.
    mavlink_version : 1 or 2
        Wire version of what this endpoint sends (it parses both).
    params : EndpointParams
    now_s : float, optional
        Start time (default ``batch.time_s``).
    signing : link.signing.LinkSigning, optional
        The fleet's key: everything sent is signed, and only correctly signed frames are acted
        on (module docstring, "Signing").
    onboard_law : firmware_model.firmware.onboard.OnboardLaw, optional
        Given: the vehicle flies the field itself (``onboard``, an ``OnboardGuidance``) with
        ``onboard_params`` (default ``OnboardParams()``), its neighbours the other sysids of
        ``fleet_sysids``.
    """

    # the parameter table's tunables (params.py)
    failsafe_timeout_s = _Delegated("navigation")  # FS_LONG_TIMEOUT
    failsafe_action = _Delegated("navigation")  # FS_LONG_ACTN
    loiter_radius_m = _Delegated("navigation")  # WP_LOITER_RAD
    cruise_speed_mps = _Delegated("navigation")  # AIRSPEED_CRUISE
    arming_check = _Delegated("telemetry")  # ARMING_CHECK
    # state
    nav = _Delegated("navigation")  # the LOITER / RTL navigator, when flying one
    armed = _Delegated("telemetry")
    avionics = _Delegated("telemetry")
    origin_lla = _Delegated("telemetry")
    statustexts = _Delegated("outbox")  # the latest STATUSTEXT_KEEP announcements
    last_setpoint_latency_s = _Delegated("setpoints", "last_latency_s")

    def __init__(
        self,
        batch,
        index: int,
        sysid: int,
        mavlink_version: int = 2,
        params: EndpointParams | None = None,
        now_s: float | None = None,
        signing=None,
        onboard_law=None,
        onboard_params: OnboardParams | None = None,
        fleet_sysids=(),
    ) -> None:
        if not isinstance(sysid, int) or not wire.SYSID_MIN <= sysid <= wire.SYSID_MAX:
            raise ValueError(
                f"sysid must be an integer within {wire.SYSID_MIN}..{wire.SYSID_MAX}; got {sysid!r}"
            )
        if not 0 <= index < batch.n:
            raise ValueError(f"index must be within 0..{batch.n - 1}; got {index!r}")
        self.batch = batch
        self.index = index
        self.sysid = sysid
        self.params = p = params or EndpointParams()
        self.counters: dict[str, int] = {key: 0 for key in ENDPOINT_COUNTERS}
        self.codec = wire.WireCodec(
            sysid, wire.VEHICLE_COMPID, mavlink_version, self.counters, signing=signing
        )
        self.mav = self.codec.mav
        now = batch.time_s if now_s is None else float(now_s)
        self.mode = ModeMachine(Mode[p.initial_mode], now)
        batch_params = getattr(batch, "params", None)
        origin_lla = p.origin_lla or tuple(getattr(batch_params, "origin_lla", (0.0, 0.0, 0.0)))
        avionics = getattr(batch_params, "avionics", "ideal")
        counters = self.counters
        self.outbox = Outbox(self.codec, counters, p.tx_queue_limit_bytes, p.tx_slot_period_s, now)
        self.telemetry = Telemetry(self.codec, sysid, batch, index, self.mode, origin_lla, avionics, counters)
        self.streams = Streams(p, self.telemetry, self.outbox, batch, index, now)
        self.parameters = ParameterService(self, self.outbox, counters, p.param_rate_hz, now)
        self.navigation = Navigation(
            batch,
            index,
            self.mode,
            self.outbox,
            counters,
            p.failsafe_timeout_s,
            p.failsafe_action,
            p.loiter_radius_m,
            now,
        )
        self.setpoints = SetpointIntake(batch, index, self.mode, self.navigation, counters, now)
        self.onboard: OnboardGuidance | None = None
        if onboard_law is not None:
            self.onboard = OnboardGuidance(
                batch,
                index,
                sysid,
                fleet_sysids,
                self.mode,
                self.navigation,
                onboard_law,
                onboard_params or OnboardParams(),
                origin_lla,
                now,
            )
        self.commands = Commands(
            batch,
            index,
            self.mode,
            self.navigation,
            self.streams,
            self.telemetry,
            self.outbox,
            counters,
            self.onboard,
        )
        self.mission = MissionService(self.outbox, mavlink_version, counters)
        self.last_gcs_heartbeat_s: float | None = None
        # HEARTBEATs from the ground station's sysid (255): what binds a udpin runner's peer
        # (firmware_model/runner.py, link/peer_binding.py)
        self.ground_heartbeats = 0
        self._handlers = self._routes()

    def _routes(self) -> dict:
        """The handler table: message id -> (the service's handler, the addressing it needs)."""
        routes = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: (self._on_heartbeat, _UNADDRESSED),
            mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: (self.setpoints.on_set_attitude_target, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_COMMAND_LONG: (self.commands.on_command_long, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_COMMAND_INT: (self.commands.on_command_int, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_SET_MODE: (self.commands.on_set_mode, _SYSTEM),
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: (self.parameters.on_request_list, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: (self.parameters.on_request_read, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_PARAM_SET: (self.parameters.on_set, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: (self.mission.on_request_list, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: (self.mission.on_request_item, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: (self.mission.on_request_item, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_COUNT: (self.mission.on_count, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: (self.mission.on_clear_all, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: (self.mission.on_item, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_ITEM: (self.mission.on_item, _COMPONENT),
            mavlink.MAVLINK_MSG_ID_MISSION_ACK: (self.mission.on_ack, _COMPONENT),
        }
        if self.onboard is not None:  # the neighbours' reports: broadcasts, overheard
            routes[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] = (
                self.onboard.on_global_position,
                _UNADDRESSED,
            )
        return routes

    # -- state ---------------------------------------------------------------------------
    @property
    def guided(self) -> bool:
        return self.mode.guided

    @property
    def failsafe(self) -> bool:
        return self.mode.failsafe

    def status(self) -> wire.VehicleStatus:
        """What the next HEARTBEAT will say."""
        return self.telemetry.status()

    def stream_rate_hz(self, stream: str) -> float:
        """An SR0_* parameter's value (``Streams.rate_hz``)."""
        return self.streams.rate_hz(stream)

    def set_stream_rate_hz(self, stream: str, rate_hz: float) -> None:
        self.streams.set_rate_hz(stream, rate_hz)

    # -- bytes in ------------------------------------------------------------------------
    def receive(self, data: bytes, now_s: float) -> None:
        """Parse ``data`` and act on every complete message; bad input is only counted."""
        for msg in self.codec.parse(data):
            route = self._handlers.get(msg.get_msgId())
            if route is None:
                self.counters["ignored_messages"] += 1
                continue
            handler, addressing = route
            if addressing != _UNADDRESSED and not self._addressed(msg, addressing):
                continue
            handler(msg, float(now_s))

    def _addressed(self, msg, addressing: str) -> bool:
        """Whether ``msg`` is for this vehicle (its sysid or 0; compid 1 or 0), counted if not."""
        if msg.target_system not in (0, self.sysid):
            self.counters["other_sysid"] += 1
            return False
        if addressing == _COMPONENT and msg.target_component not in (0, wire.VEHICLE_COMPID):
            self.counters["other_compid"] += 1
            return False
        return True

    def _on_heartbeat(self, msg, now_s: float) -> None:
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == wire.VEHICLE_COMPID:
            self.counters["ignored_messages"] += 1  # our own echo on a shared channel
            return
        if msg.type == mavlink.MAV_TYPE_GCS:
            self.last_gcs_heartbeat_s = now_s
            if msg.get_srcSystem() == wire.GCS_SYSID:
                self.ground_heartbeats += 1
        else:
            self.counters["ignored_messages"] += 1

    # -- the periodic part -------------------------------------------------------------------
    def poll(self, now_s: float) -> bytes:
        """Run the failsafe timer and the periodic messages; return the bytes to send now."""
        now_s = float(now_s)
        if self.onboard is not None:
            self.onboard.poll(now_s)  # its own guidance, a setpoint before the failsafe timer
        self.navigation.poll(now_s)  # the failsafe timer, then LOITER / RTL
        self.streams.poll(now_s)  # HEARTBEAT, GLOBAL_POSITION_INT, ATTITUDE, SYS_STATUS
        self.parameters.poll(now_s)  # the rest of a PARAM_REQUEST_LIST
        return self.outbox.take(now_s)  # held for the TDMA slot, if there is one
