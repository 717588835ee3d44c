"""The vehicle's MAVLink endpoint: sans-IO, one per emulated vehicle of a ``VehicleBatch``.

Owns what one vehicle says and hears on the wire (issue 3, section 3), as the SH7145F's
telemetry task would: it never touches a socket or the clock. The runner feeds it bytes with
``receive(data, now_s)`` and sends what ``poll(now_s)`` returns; ``now_s`` is the fleet's time.

What it does (field meanings and scalings are the wire contract's, ``link/wire.py``):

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
  (``_on_ardupilot_target``: angles per ``wire.ardupilot_axes``, ``thrust`` a throttle) and
  takes its airspeed from MAV_CMD_DO_CHANGE_SPEED (``_cmd_do_change_speed``).
- COMMAND_LONG / COMMAND_INT / SET_MODE -> COMMAND_ACK (see ``_COMMANDS``).
- Command-loss failsafe: in GUIDED with no valid setpoint for ``failsafe_timeout_s``
  (FS_LONG_TIMEOUT) the failsafe action (FS_LONG_ACTN) runs. 0 (default): the setpoint becomes
  wings level, the last commanded heading, AIRSPEED_CRUISE (trim unless set) and trim pitch;
  HEARTBEAT reports it (system_status CRITICAL, custom_mode CRUISE); the next valid setpoint
  resumes GUIDED, announced again. 1: RTL, 2: LOITER (custom_mode RTL / LOITER, CRITICAL), which
  stay until the next mode change, as ArduPlane's long failsafe does. STATUSTEXT announces it.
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
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from firmware_model.firmware.loiter import (
    LOITER_RADIUS_DEFAULT_M,
    LoiterNavigator,
    LoiterTarget,
    height_hold_pitch,
)
from firmware_model.firmware.mode import ACCEPTS_SETPOINTS, Event, Mode, ModeMachine
from firmware_model.firmware.params import BY_NAME, PARAMS, param_name
from firmware_model.firmware.sys_status import GPS_STALE_S, sys_status_encode
from link import wire
from link.validate import Check
from link.wire import mavlink

MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
MSG_GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
MSG_HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
MSG_SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
STREAMABLE = (MSG_ATTITUDE, MSG_GLOBAL_POSITION_INT, MSG_SYS_STATUS)  # SET_MESSAGE_INTERVAL accepts these
REQUESTABLE = (
    MSG_AUTOPILOT_VERSION,
    MSG_HOME_POSITION,
    MSG_HEARTBEAT,
    MSG_ATTITUDE,
    MSG_GLOBAL_POSITION_INT,
    MSG_SYS_STATUS,
)
#: the streams as the SR0_* parameters name them (params.py)
STREAMS = {"position": MSG_GLOBAL_POSITION_INT, "attitude": MSG_ATTITUDE, "sys_status": MSG_SYS_STATUS}

#: custom_mode number -> the mode-change event (DO_SET_MODE / SET_MODE with CUSTOM_MODE_ENABLED)
MODE_REQUESTS = {
    wire.CUSTOM_MODE_GUIDED: Event.SET_GUIDED,
    wire.CUSTOM_MODE_CRUISE: Event.SET_CRUISE,
    wire.CUSTOM_MODE_LOITER: Event.SET_LOITER,
    wire.CUSTOM_MODE_RTL: Event.SET_RTL,
}
#: mode -> the custom_mode the HEARTBEAT reports when not flying guidance (GUIDED is the wire's)
HOLDING_MODE = {
    Mode.CRUISE: wire.CUSTOM_MODE_CRUISE,
    Mode.GUIDED: wire.CUSTOM_MODE_CRUISE,  # not used: GUIDED reports GUIDED
    Mode.FAILSAFE: wire.CUSTOM_MODE_CRUISE,  # the wings-level hold
    Mode.LOITER: wire.CUSTOM_MODE_LOITER,
    Mode.RTL: wire.CUSTOM_MODE_RTL,
}
#: FS_LONG_ACTN -> the failsafe event (params.py: 0 continue = wings level, 1 RTL, 2 LOITER)
FAILSAFE_ACTIONS = {
    0: Event.SETPOINT_TIMEOUT,
    1: Event.SETPOINT_TIMEOUT_RTL,
    2: Event.SETPOINT_TIMEOUT_LOITER,
}

STATUSTEXT_KEEP = 32  # announcements kept for logs (all are counted)
_EPS_S = 1e-6  # due-time tolerance: loop times are sums of float periods

FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 "official" (FIRMWARE_VERSION_TYPE)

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
    """MAVLink endpoint of vehicle ``index`` of ``fleet``, speaking as ``sysid``/compid 1.

    Parameters
    ----------
    fleet : firmware_model.vehicle.VehicleBatch
        Uses ``setpoint``, ``set_setpoint``, ``latest_fix``, ``truth``, ``trim_speed_mps``,
        ``time_s`` and ``params.origin_lla``.
    index : int
        The vehicle within the fleet.
    sysid : int
        MAVLink system id, 1..250.
    mavlink_version : 1 or 2
        Wire version of what this endpoint sends (it parses both).
    params : EndpointParams
    now_s : float, optional
        Start time (default ``fleet.time_s``).
    signing : link.signing.LinkSigning, optional
        The fleet's key: everything sent is signed, and only correctly signed frames are acted
        on (module docstring, "Signing").
    """

    def __init__(
        self,
        fleet,
        index: int,
        sysid: int,
        mavlink_version: int = 2,
        params: EndpointParams | None = None,
        now_s: float | None = None,
        signing=None,
    ) -> None:
        if not isinstance(sysid, int) or not wire.SYSID_MIN <= sysid <= wire.SYSID_MAX:
            raise ValueError(
                f"sysid must be an integer within {wire.SYSID_MIN}..{wire.SYSID_MAX}; got {sysid!r}"
            )
        if not 0 <= index < fleet.n:
            raise ValueError(f"index must be within 0..{fleet.n - 1}; got {index!r}")
        self.fleet = fleet
        self.index = index
        self.sysid = sysid
        self.params = p = params or EndpointParams()
        self.counters: dict[str, int] = {key: 0 for key in ENDPOINT_COUNTERS}
        self.codec = wire.WireCodec(
            sysid, wire.VEHICLE_COMPID, mavlink_version, self.counters, signing=signing
        )
        self.mav = self.codec.mav
        now = fleet.time_s if now_s is None else float(now_s)
        self.mode = ModeMachine(Mode[p.initial_mode], now)
        self.armed = True
        self.origin_lla = p.origin_lla or tuple(
            getattr(getattr(fleet, "params", None), "origin_lla", (0.0, 0.0, 0.0))
        )
        U0, _phi0, theta0, psi0 = fleet.setpoint(index)
        self._trim_theta_rad = theta0  # the fleet starts trimmed: its first pitch setpoint is trim
        self._last_psi_rad = psi0
        # the tunables (params.py reads and writes these; the shaper's limits live in the fleet)
        self.failsafe_timeout_s = p.failsafe_timeout_s  # FS_LONG_TIMEOUT
        self.failsafe_action = p.failsafe_action  # FS_LONG_ACTN
        self.loiter_radius_m = p.loiter_radius_m  # WP_LOITER_RAD
        self.cruise_speed_mps = fleet.trim_speed_mps  # AIRSPEED_CRUISE
        self.arming_check = 1  # ARMING_CHECK
        self.avionics = getattr(getattr(fleet, "params", None), "avionics", "ideal")
        self.nav: LoiterNavigator | None = None  # LOITER / RTL navigation, when flying one
        self._nav_height_m: float | None = None  # the height LOITER / RTL holds (where it was
        # entered; None: entered before any fix, the first fix's height is then held)
        self._param_queue: deque[int] = deque()  # indices still to send of a PARAM_REQUEST_LIST
        self._next_param_s = now
        self._timer_ref_s = now  # last valid setpoint, or the switch into GUIDED
        self._out = bytearray()
        # Vehicle 0 sends its first HEARTBEAT at once; the others are spread over the first
        # period unless the schedule is slotted (EndpointParams.heartbeat_stagger).
        stagger = index / fleet.n if p.heartbeat_stagger else 0.0
        self._next_heartbeat_s = now + stagger / p.heartbeat_rate_hz
        self._intervals_s: dict[int, float | None] = {
            MSG_GLOBAL_POSITION_INT: _interval(p.position_rate_hz, per_fix=True),
            MSG_ATTITUDE: _interval(p.attitude_rate_hz, per_fix=False),
            MSG_SYS_STATUS: _interval(p.sys_status_rate_hz, per_fix=False),
        }
        self._next_due_s: dict[int, float] = {
            MSG_GLOBAL_POSITION_INT: now,
            MSG_ATTITUDE: now,
            MSG_SYS_STATUS: now + (index / fleet.n) / max(p.sys_status_rate_hz, 1.0),
        }
        self._next_slot_s = now  # the first TDMA slot (EndpointParams.tx_slot_period_s)
        self._setpoint_sent_s = now
        self.last_setpoint_latency_s: float | None = None
        self._last_fix_seq = None
        self.last_gcs_heartbeat_s: float | None = None
        # HEARTBEATs from the ground station's sysid (255): what binds a udpin runner's peer
        # (firmware_model/runner.py, link/peer_binding.py)
        self.ground_heartbeats = 0
        # the latest STATUSTEXT_KEEP announcements, for logs: bounded, since the wire (a flood of
        # refused mode changes) drives them; counters["statustexts"] counts them all
        self.statustexts: deque[tuple[float, int, str]] = deque(maxlen=STATUSTEXT_KEEP)

    # -- state ---------------------------------------------------------------------------
    @property
    def guided(self) -> bool:
        return self.mode.guided

    @property
    def failsafe(self) -> bool:
        return self.mode.failsafe

    def status(self) -> wire.VehicleStatus:
        """What the next HEARTBEAT will say."""
        return wire.decode_heartbeat(_Fields(self._heartbeat_fields()))

    # -- bytes in ------------------------------------------------------------------------
    def receive(self, data: bytes, now_s: float) -> None:
        """Parse ``data`` and act on every complete message; bad input is only counted."""
        for msg in self.codec.parse(data):
            handler = _HANDLERS.get(msg.get_msgId())
            if handler is None:
                self.counters["ignored_messages"] += 1
                continue
            handler(self, msg, float(now_s))

    def _addressed(self, target_system: int, target_component: int) -> bool:
        if target_system not in (0, self.sysid):
            self.counters["other_sysid"] += 1
            return False
        if target_component not in (0, wire.VEHICLE_COMPID):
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

    def _on_set_attitude_target(self, msg, now_s: float) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        if self.mode.state not in ACCEPTS_SETPOINTS:
            self.counters["setpoint_not_guided"] += 1
            self.mode.fire(Event.SETPOINT, now_s)  # legal and changes nothing: refused
            return
        self._setpoint_sent_s = msg.time_boot_ms / 1000.0  # the sender's clock (the bench shares it)
        if _profile(self.fleet, self.index) == "ardupilot":
            self._on_ardupilot_target(msg, now_s)
            return
        mask = int(msg.type_mask)
        use_attitude = not mask & wire.TYPEMASK_ATTITUDE_IGNORE
        use_thrust = not mask & wire.TYPEMASK_THROTTLE_IGNORE
        if not (use_attitude or use_thrust):
            self.counters["empty_setpoints"] += 1
            return
        U, phi, theta, psi = self.fleet.setpoint(self.index)
        try:
            if use_attitude:
                phi, theta, psi = wire.quaternion_to_euler(msg.q)
            if use_thrust:
                thrust = msg.thrust
                if mask & wire.TYPEMASK_THRUST_BODY_SET:
                    thrust = _thrust_body_x(msg, thrust)
                if not math.isfinite(thrust):
                    raise ValueError("thrust is not finite")
                if not 0.0 <= thrust <= 1.0:
                    self.counters["thrust_clamped"] += 1
                U = wire.thrust_to_airspeed(thrust)
        except ValueError:
            self.counters["bad_setpoints"] += 1
            return
        self.fleet.set_setpoint(self.index, U, phi, theta, psi)
        self._setpoint_taken(psi, now_s)

    def _on_ardupilot_target(self, msg, now_s: float) -> None:
        """Command profile "ardupilot": SET_ATTITUDE_TARGET as ArduPlane reads it
        (``GCS_MAVLINK_Plane::handle_set_attitude_target``; ``link/wire.py`` "Command
        profiles"): each angle as ``wire.ardupilot_axes`` selects it, ``thrust`` a throttle
        fraction forced for GUIDED_TIMEOUT (``VehicleBatch.set_forced_throttle``), body rates
        and thrust_body never read; the airspeed target is DO_CHANGE_SPEED's, untouched here."""
        axes = wire.ardupilot_axes(msg.type_mask)
        if not (axes.roll or axes.pitch or axes.yaw or axes.throttle):
            self.counters["empty_setpoints"] += 1
            return
        U, phi, theta, psi = self.fleet.setpoint(self.index)
        try:
            if axes.roll or axes.pitch or axes.yaw:
                q_phi, q_theta, q_psi = wire.quaternion_to_euler(msg.q)
                phi = q_phi if axes.roll else phi
                theta = q_theta if axes.pitch else theta
                psi = q_psi if axes.yaw else psi
            if axes.throttle:
                throttle = wire.thrust_to_throttle(msg.thrust)
                if throttle != msg.thrust:
                    self.counters["thrust_clamped"] += 1
        except ValueError:
            self.counters["bad_setpoints"] += 1
            return
        self.fleet.set_setpoint(self.index, U, phi, theta, psi)
        if axes.throttle:
            self.fleet.set_forced_throttle(self.index, throttle, now_s)
        self._setpoint_taken(psi, now_s)

    def _setpoint_taken(self, psi: float, now_s: float) -> None:
        """A valid setpoint was applied (either profile): failsafe timer, counters, mode."""
        self._last_psi_rad = psi
        self._timer_ref_s = now_s
        self.counters["setpoints_applied"] += 1
        # from the setpoint's time_boot_ms to its use: its latency when the two clocks agree
        self.last_setpoint_latency_s = (
            now_s + self.fleet.dt_s - self._setpoint_sent_s
        )  # used by the next tick
        if self.mode.state is Mode.FAILSAFE:
            self.mode.fire(Event.SETPOINT, now_s)
            self.counters["failsafe_cleared"] += 1
            self._statustext(mavlink.MAV_SEVERITY_NOTICE, "Failsafe cleared: setpoints resumed", now_s)
        else:
            self.mode.fire(Event.SETPOINT, now_s)

    def _on_command_long(self, msg, now_s: float) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg.command, params, msg, now_s)

    def _on_command_int(self, msg, now_s: float) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg.command, params, msg, now_s)

    def _on_set_mode(self, msg, now_s: float) -> None:
        if msg.target_system not in (0, self.sysid):
            self.counters["other_sysid"] += 1
            return
        result = self._set_mode(float(msg.base_mode), float(msg.custom_mode), now_s)
        self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, msg)

    # -- commands ------------------------------------------------------------------------
    def _command(self, command: int, params: tuple, msg, now_s: float) -> None:
        self.counters["commands"] += 1
        handler = _COMMANDS.get(command)
        if handler is None:
            self.counters["unsupported_commands"] += 1
            self._ack(command, mavlink.MAV_RESULT_UNSUPPORTED, msg)
            return
        result, follow_up = handler(self, params, now_s)
        self._ack(command, result, msg)
        for m in follow_up:
            self._send(m)

    def _ack(self, command: int, result: int, msg) -> None:
        self._send(
            self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _set_mode(self, base_mode: float, custom_mode: float, now_s: float) -> int:
        base = int(base_mode) if math.isfinite(base_mode) else 0
        if base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            custom = int(custom_mode) if math.isfinite(custom_mode) else -1
            event = MODE_REQUESTS.get(custom)
        elif base & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED:
            event = Event.SET_GUIDED  # base-mode-only request (pymavlink set_mode_flag)
        else:
            event = None
        if event is None:
            self._statustext(
                mavlink.MAV_SEVERITY_WARNING,
                f"Mode change refused: base {base} custom {custom_mode:g}",
                now_s,
            )
            return mavlink.MAV_RESULT_DENIED
        if event in (Event.SET_LOITER, Event.SET_RTL) and self.fleet.latest_fix(self.index) is None:
            self._statustext(
                mavlink.MAV_SEVERITY_WARNING, f"Mode {event.name[4:]} refused: no GPS fix", now_s
            )
            return mavlink.MAV_RESULT_DENIED  # as ArduPlane refuses position modes without one
        was_failsafe = self.mode.failsafe
        new = self.mode.fire(event, now_s)
        if new is Mode.GUIDED:
            self._timer_ref_s = now_s  # the setpoint timer starts at the switch
        self._start_navigation(now_s)
        if was_failsafe and not self.mode.failsafe:
            self.counters["failsafe_cleared"] += 1
            self._statustext(mavlink.MAV_SEVERITY_NOTICE, f"Failsafe cleared: mode {new.name}", now_s)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_do_set_mode(self, params: tuple, now_s: float):
        return self._set_mode(params[0], params[1], now_s), ()

    def _cmd_arm_disarm(self, params: tuple, now_s: float):
        if params[0] == 1.0:
            return mavlink.MAV_RESULT_ACCEPTED, ()  # already armed: airborne from the start
        self._statustext(mavlink.MAV_SEVERITY_WARNING, "Disarm refused: airborne", now_s)
        return mavlink.MAV_RESULT_DENIED, ()

    def _cmd_set_message_interval(self, params: tuple, now_s: float):
        msg_id, interval_us = params[0], params[1]
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)) or int(msg_id) not in STREAMABLE:
            return mavlink.MAV_RESULT_DENIED, ()
        msg_id = int(msg_id)
        if interval_us < 0:
            self._intervals_s[msg_id] = None
        elif interval_us == 0:
            rate = {
                MSG_GLOBAL_POSITION_INT: self.params.position_rate_hz,
                MSG_ATTITUDE: self.params.attitude_rate_hz,
                MSG_SYS_STATUS: self.params.sys_status_rate_hz,
            }[msg_id]
            self._intervals_s[msg_id] = _interval(rate, per_fix=msg_id == MSG_GLOBAL_POSITION_INT)
        else:
            self._intervals_s[msg_id] = interval_us * 1e-6
        self._next_due_s[msg_id] = now_s
        return mavlink.MAV_RESULT_ACCEPTED, ()

    def _cmd_request_message(self, params: tuple, now_s: float):
        msg_id = int(params[0]) if math.isfinite(params[0]) else -1
        if msg_id not in REQUESTABLE:
            return mavlink.MAV_RESULT_DENIED, ()
        m = self._message(msg_id, now_s)
        if m is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, ()  # e.g. no GPS fix yet
        return mavlink.MAV_RESULT_ACCEPTED, (m,)

    def _cmd_autopilot_capabilities(self, params: tuple, now_s: float):
        return mavlink.MAV_RESULT_ACCEPTED, (self._autopilot_version(),)

    def _cmd_do_change_speed(self, params: tuple, now_s: float):
        """MAV_CMD_DO_CHANGE_SPEED as ArduPlane takes it (``GCS_MAVLINK_Plane::
        handle_command_DO_CHANGE_SPEED``, ``Plane::do_change_speed``): FAILED outside GUIDED;
        speed type 0 (airspeed) within the wire's speed envelope (ARSPD_FBW_MIN..MAX there) sets
        the airspeed target and announces "Set airspeed N m/s", -2 restores trim; anything
        else FAILED. Speed type 1 (ground speed: ArduPlane's minimum ground speed) and the
        throttle param3 (ArduPlane's THR_CRUISE) have nothing to set here: UNSUPPORTED / FAILED."""
        if self.mode.state is not Mode.GUIDED:
            return mavlink.MAV_RESULT_FAILED, ()
        try:
            speed_type, speed, _throttle = wire.decode_change_speed(params)
        except ValueError:
            return mavlink.MAV_RESULT_FAILED, ()
        if speed_type != wire.SPEED_TYPE_AIRSPEED:
            return mavlink.MAV_RESULT_UNSUPPORTED, ()
        if speed == wire.SPEED_DEFAULT:
            speed = self.fleet.trim_speed_mps
        elif not wire.AIRSPEED_MIN_MPS <= speed <= wire.AIRSPEED_MAX_MPS:
            return mavlink.MAV_RESULT_FAILED, ()
        _U, phi, theta, psi = self.fleet.setpoint(self.index)
        self.fleet.set_setpoint(self.index, speed, phi, theta, psi)
        self._statustext(mavlink.MAV_SEVERITY_INFO, f"Set airspeed {int(speed)} m/s", now_s)
        return mavlink.MAV_RESULT_ACCEPTED, ()

    def _cmd_get_home_position(self, params: tuple, now_s: float):
        return mavlink.MAV_RESULT_ACCEPTED, (self._home_position(),)

    # -- messages out ----------------------------------------------------------------------
    def _send(self, msg) -> None:
        frame = self.codec.pack(msg)
        if len(self._out) + len(frame) > self.params.tx_queue_limit_bytes:
            self.counters["tx_overflow_bytes"] += len(frame)
            return
        self._out += frame
        self.counters["tx_frames"] += 1
        self.counters["tx_bytes"] += len(frame)

    def _statustext(self, severity: int, text: str, now_s: float) -> None:
        self.statustexts.append((now_s, severity, text))
        self.counters["statustexts"] += 1
        self._send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _heartbeat_fields(self) -> dict[str, int]:
        return wire.heartbeat_fields(
            self.armed, self.mode.guided, self.mode.failsafe, HOLDING_MODE[self.mode.state]
        )

    def _heartbeat(self):
        return self.mav.heartbeat_encode(**self._heartbeat_fields())

    def _attitude(self, now_s: float):
        t = self.fleet.truth
        phi, theta, psi = (float(v) for v in t.euler_rad[self.index])
        p, q, r = (float(v) for v in t.body_rates_rps[self.index])
        psi = math.atan2(math.sin(psi), math.cos(psi))
        return self.mav.attitude_encode(wire.boot_ms(now_s), phi, theta, psi, p, q, r)

    def _global_position(self, fix):
        pos = wire.GlobalPosition(
            time_s=float(fix.time_s),
            lat_deg=float(fix.lat_deg),
            lon_deg=float(fix.lon_deg),
            alt_m=float(fix.alt_m),
            relative_alt_m=float(fix.alt_m) - self.origin_lla[2],
            vel_ned_mps=tuple(float(v) for v in fix.vel_ned_mps),
            course_rad=float(fix.course_rad),
        )
        return pos.encode(self.mav)

    def _autopilot_version(self):
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        )  # PARAM_VALUE: float cast, as ArduPilot
        if self.codec.version == 2:
            caps |= mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        return self.mav.autopilot_version_encode(
            caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid
        )

    def _home_position(self):
        lat, lon, alt = self.origin_lla
        return self.mav.home_position_encode(
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000)),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
        )

    def _message(self, msg_id: int, now_s: float):
        if msg_id == MSG_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id == MSG_HOME_POSITION:
            return self._home_position()
        if msg_id == MSG_HEARTBEAT:
            return self._heartbeat()
        if msg_id == MSG_ATTITUDE:
            return self._attitude(now_s)
        if msg_id == MSG_GLOBAL_POSITION_INT:
            fix = self.fleet.latest_fix(self.index)
            return None if fix is None else self._global_position(fix)
        if msg_id == MSG_SYS_STATUS:
            return self._sys_status(now_s)
        return None

    def _sys_status(self, now_s: float):
        fix = self.fleet.latest_fix(self.index)
        gps_ok = fix is not None and now_s - fix.time_s <= GPS_STALE_S
        return sys_status_encode(
            self.mav, self.avionics, gps_ok, self.mode.navigating, bool(self.arming_check), self.counters
        )

    # -- parameters (params.py) ---------------------------------------------------------------
    def stream_rate_hz(self, stream: str) -> float:
        """An SR0_* parameter's value: Hz; for position 0 = one per fix, -1 = off; else 0 = off."""
        interval = self._intervals_s[STREAMS[stream]]
        if interval is None:
            return -1.0 if stream == "position" else 0.0
        return 0.0 if interval == 0.0 else 1.0 / interval

    def set_stream_rate_hz(self, stream: str, rate_hz: float) -> None:
        msg_id = STREAMS[stream]
        if rate_hz < 0 or (rate_hz == 0 and stream != "position"):
            self._intervals_s[msg_id] = None
        else:
            self._intervals_s[msg_id] = 0.0 if rate_hz == 0 else 1.0 / rate_hz
        self._next_due_s[msg_id] = self.fleet.time_s

    def _param_value(self, index: int):
        spec = PARAMS[index]
        self.counters["param_values_sent"] += 1
        return self.mav.param_value_encode(
            spec.name.encode("ascii"), float(spec.get(self)), spec.mav_type, len(PARAMS), index
        )

    def _on_param_request_list(self, msg, now_s: float) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        self._param_queue = deque(range(len(PARAMS)))  # a new request restarts the list
        self._next_param_s = now_s

    def _on_param_request_read(self, msg, now_s: float) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        index = int(msg.param_index)
        if index < 0:
            index = BY_NAME.get(param_name(msg.param_id), -1)
        if not 0 <= index < len(PARAMS):
            self.counters["param_unknown"] += 1  # ArduPilot sends nothing either
            return
        self._send(self._param_value(index))

    def _on_param_set(self, msg, now_s: float) -> None:
        if not self._addressed(msg.target_system, msg.target_component):
            return
        name = param_name(msg.param_id)
        index = BY_NAME.get(name)
        if index is None:
            self.counters["param_unknown"] += 1
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"Unknown parameter {name}", now_s)
            return
        spec = PARAMS[index]
        value = float(msg.param_value)
        why = spec.refusal(self, value, int(msg.param_type))
        if why is None:
            spec.set(self, value)
            self.counters["param_sets"] += 1
        else:
            self.counters["param_sets_refused"] += 1
            self._statustext(mavlink.MAV_SEVERITY_WARNING, f"{spec.name} refused: {why}", now_s)
        self._send(self._param_value(index))  # the value now in force, as ArduPilot answers

    def _poll_params(self, now_s: float) -> None:
        while self._param_queue and now_s + _EPS_S >= self._next_param_s:
            self._send(self._param_value(self._param_queue.popleft()))
            self._next_param_s += 1.0 / self.params.param_rate_hz
            if self._next_param_s <= now_s - 1.0:  # fell far behind: do not burst
                self._next_param_s = now_s

    # -- LOITER / RTL navigation (loiter.py) ----------------------------------------------------
    def _position_now(self, now_s: float):
        """The firmware's position (NED m) and ground speed, its latest fix dead-reckoned to now."""
        fix = self.fleet.latest_fix(self.index)
        if fix is None:
            return None
        return fix.pos_ned_m + fix.vel_ned_mps * max(0.0, now_s - fix.time_s), fix.ground_speed_mps

    def _start_navigation(self, now_s: float) -> None:
        """On entering LOITER (centre: here) or RTL (centre: home), or leaving them."""
        if not self.mode.navigating:
            self.nav = None
            return
        here = self._position_now(now_s)
        if here is None:  # no fix yet (a failsafe before the first): circle home until one comes,
            centre = (0.0, 0.0)  # at the height where that fix finds the vehicle (not at 0 m)
            self._nav_height_m = None
        else:
            pos = here[0]
            centre = (0.0, 0.0) if self.mode.state is Mode.RTL else (float(pos[0]), float(pos[1]))
            self._nav_height_m = -float(pos[2])
        self.nav = LoiterNavigator(
            LoiterTarget(centre, self.loiter_radius_m), self.fleet.shaper.p.k_psi_per_s, now_s
        )

    def _poll_navigation(self, now_s: float) -> None:
        here = self._position_now(now_s)
        if here is None:
            return
        pos, speed = here
        if self._nav_height_m is None:  # entered before the first fix: hold the height it gives
            self._nav_height_m = -float(pos[2])
        if self.nav.target.radius_m != self.loiter_radius_m:  # WP_LOITER_RAD changed in flight
            self.nav.target = LoiterTarget(self.nav.target.centre_ne_m, self.loiter_radius_m)
        psi = self.nav.update(now_s, (float(pos[0]), float(pos[1])), max(float(speed), 1.0))
        if psi is None:
            return
        theta = height_hold_pitch(self._nav_height_m, -float(pos[2]), self._trim_theta_rad)
        self.fleet.set_setpoint(self.index, self.cruise_speed_mps, 0.0, theta, psi)

    # -- the periodic part -------------------------------------------------------------------
    def poll(self, now_s: float) -> bytes:
        """Run the failsafe timer and the periodic messages; return the bytes to send now."""
        now_s = float(now_s)
        if self.mode.state is Mode.GUIDED and now_s - self._timer_ref_s > self.failsafe_timeout_s:
            self._engage_failsafe(now_s)
        if self.nav is not None:
            self._poll_navigation(now_s)
        if now_s + _EPS_S >= self._next_heartbeat_s:
            self._send(self._heartbeat())
            period = 1.0 / self.params.heartbeat_rate_hz
            self._next_heartbeat_s += period
            if self._next_heartbeat_s <= now_s:  # fell behind (a stall): do not burst
                self._next_heartbeat_s = now_s + period
        self._poll_position(now_s)
        self._poll_attitude(now_s)
        self._poll_sys_status(now_s)
        if self._param_queue:
            self._poll_params(now_s)
        slot = self.params.tx_slot_period_s
        if slot > 0:
            if now_s + _EPS_S < self._next_slot_s:
                return b""  # held for the slot
            while self._next_slot_s <= now_s + _EPS_S:  # whole periods: the slot keeps its phase
                self._next_slot_s += slot
        if not self._out:
            return b""
        out = bytes(self._out)
        self._out.clear()
        return out

    def _engage_failsafe(self, now_s: float) -> None:
        new = self.mode.fire(FAILSAFE_ACTIONS[self.failsafe_action], now_s)
        self.counters["failsafe_engaged"] += 1
        timeout = f"Failsafe: no setpoint {self.failsafe_timeout_s:g}s"
        if new is Mode.FAILSAFE:  # FS_LONG_ACTN 0: wings level, last heading
            speed = self.cruise_speed_mps
            self.fleet.set_setpoint(self.index, speed, 0.0, self._trim_theta_rad, self._last_psi_rad)
            hdg = math.degrees(self._last_psi_rad) % 360.0
            self._statustext(mavlink.MAV_SEVERITY_CRITICAL, f"{timeout}, hdg {hdg:03.0f} {speed:g}m/s", now_s)
            return
        self._start_navigation(now_s)
        self._statustext(mavlink.MAV_SEVERITY_CRITICAL, f"{timeout}, {new.name}", now_s)

    def _poll_sys_status(self, now_s: float) -> None:
        interval = self._intervals_s[MSG_SYS_STATUS]
        if interval is None or now_s + _EPS_S < self._next_due_s[MSG_SYS_STATUS]:
            return
        self._send(self._sys_status(now_s))
        self._next_due_s[MSG_SYS_STATUS] = _next_due(
            self._next_due_s[MSG_SYS_STATUS], max(interval, 1e-6), now_s
        )

    def _poll_position(self, now_s: float) -> None:
        interval = self._intervals_s[MSG_GLOBAL_POSITION_INT]
        if interval is None:
            return
        if interval == 0.0:  # one per new fix
            batch = getattr(self.fleet, "latest_fixes", None)  # cheap check before building a fix
            if batch is not None and batch.fix_seq == self._last_fix_seq:
                return
            fix = self.fleet.latest_fix(self.index)
            if fix is not None and fix.fix_seq != self._last_fix_seq:
                self._last_fix_seq = fix.fix_seq
                self._send(self._global_position(fix))
            return
        if now_s + _EPS_S >= self._next_due_s[MSG_GLOBAL_POSITION_INT]:
            if self.params.position_source == "truth":
                fix = self.fleet.truth_fix(self.index)
            else:
                fix = self.fleet.latest_fix(self.index)
            due = _next_due(self._next_due_s[MSG_GLOBAL_POSITION_INT], interval, now_s)
            if fix is None:
                return
            if fix.fix_seq >= 0 and fix.fix_seq == self._last_fix_seq:
                self._next_due_s[MSG_GLOBAL_POSITION_INT] = due  # no new fix (a GPS dropout): none sent
                return
            self._last_fix_seq = fix.fix_seq
            self._send(self._global_position(fix))
            self._next_due_s[MSG_GLOBAL_POSITION_INT] = due

    def _poll_attitude(self, now_s: float) -> None:
        interval = self._intervals_s[MSG_ATTITUDE]
        if interval is None or now_s + _EPS_S < self._next_due_s[MSG_ATTITUDE]:
            return
        self._send(self._attitude(now_s))
        self._next_due_s[MSG_ATTITUDE] = _next_due(self._next_due_s[MSG_ATTITUDE], max(interval, 1e-6), now_s)


def _profile(fleet, index: int) -> str:
    """Vehicle ``index``'s command profile (``VehicleBatch.command_profiles``; "paper" for a
    fleet that has none)."""
    profiles = getattr(fleet, "command_profiles", None)
    return profiles[index] if profiles else "paper"


def _thrust_body_x(msg, thrust: float) -> float:
    """thrust_body[0] of a SET_ATTITUDE_TARGET with THRUST_BODY_SET (PX4's fixed-wing thrust).

    A MAVLink 2 frame whose extension was truncated away carries zeros. A MAVLink 1 frame has
    no extension at all, so the plain ``thrust`` is used.
    """
    tb = getattr(msg, "thrust_body", None)  # pymavlink releases that know the field
    if tb is not None:
        return float(tb[0])
    frame = msg.get_msgbuf()
    if frame[0] != mavlink.PROTOCOL_MARKER_V2:
        return thrust
    x = wire.thrust_body_x(frame)
    return 0.0 if x is None else x


def _interval(rate_hz: float, per_fix: bool) -> float | None:
    """Interval (s) for a rate: 0 Hz means per fix (position) or off (attitude)."""
    if rate_hz > 0:
        return 1.0 / rate_hz
    return 0.0 if per_fix else None


def _next_due(due_s: float, interval_s: float, now_s: float) -> float:
    due_s += interval_s
    return due_s if due_s > now_s else now_s + interval_s


class _Fields:
    """Attribute view of a field dict (to decode our own heartbeat fields)."""

    def __init__(self, fields: dict) -> None:
        self.__dict__.update(fields)


_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: VehicleEndpoint._on_heartbeat,
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: VehicleEndpoint._on_set_attitude_target,
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG: VehicleEndpoint._on_command_long,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT: VehicleEndpoint._on_command_int,
    mavlink.MAVLINK_MSG_ID_SET_MODE: VehicleEndpoint._on_set_mode,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: VehicleEndpoint._on_param_request_list,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: VehicleEndpoint._on_param_request_read,
    mavlink.MAVLINK_MSG_ID_PARAM_SET: VehicleEndpoint._on_param_set,
}

_COMMANDS = {
    mavlink.MAV_CMD_DO_SET_MODE: VehicleEndpoint._cmd_do_set_mode,
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: VehicleEndpoint._cmd_arm_disarm,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: VehicleEndpoint._cmd_set_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: VehicleEndpoint._cmd_request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: VehicleEndpoint._cmd_autopilot_capabilities,
    mavlink.MAV_CMD_GET_HOME_POSITION: VehicleEndpoint._cmd_get_home_position,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: VehicleEndpoint._cmd_do_change_speed,
}
