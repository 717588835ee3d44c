"""COMMAND_LONG / COMMAND_INT / SET_MODE: the commands the vehicle takes, each answered with a
COMMAND_ACK to its sender (SET_MODE's with command = 11, as ArduPilot does).

=================================== =============================================================
command                             result
=================================== =============================================================
DO_SET_MODE                         the mode change (``navigation.py``): ACCEPTED or DENIED
COMPONENT_ARM_DISARM                arm: ACCEPTED (armed already, airborne); disarm: DENIED
SET_MESSAGE_INTERVAL                the stream's new interval (``streams.py``), or DENIED
REQUEST_MESSAGE                     ACCEPTED and the message (``telemetry.REQUESTABLE``);
                                    TEMPORARILY_REJECTED for a position before the first fix;
                                    FAILED for any other id, as ArduPilot answers a message it
                                    has no id for (PROTOCOL_VERSION, COMPONENT_METADATA,
                                    AVAILABLE_MODES: QGroundControl's connect asks for them)
REQUEST_AUTOPILOT_CAPABILITIES      ACCEPTED and AUTOPILOT_VERSION
GET_HOME_POSITION                   ACCEPTED and HOME_POSITION
DO_CHANGE_SPEED                     the airspeed target, as ArduPlane (``_cmd_do_change_speed``)
REQUEST_PROTOCOL_VERSION            UNSUPPORTED, as ArduPilot (it has no handler for it)
USER_1, USER_2, USER_3              a part of a formation change (``link.wire.FormationChange``)
                                    to a vehicle flying onboard guidance: ACCEPTED or DENIED
                                    (malformed); UNSUPPORTED without onboard guidance
anything else                       UNSUPPORTED
=================================== =============================================================

COMMAND_INT's x / y are taken as params 5 / 6 (floats), z as param 7. The table is ``_COMMANDS``.
"""

from __future__ import annotations

import math

from firmware_model.firmware.mavlink.navigation import Navigation
from firmware_model.firmware.mavlink.outbox import Outbox
from firmware_model.firmware.mavlink.streams import Streams
from firmware_model.firmware.mavlink.telemetry import REQUESTABLE, Telemetry
from firmware_model.firmware.mode import Mode, ModeMachine
from link import wire
from link.wire import mavlink
from link.wire.formation import change_index


class Commands:
    """Runs the commands addressed to vehicle ``index`` of ``batch`` (the endpoint has checked
    the addressing) and acknowledges each.

    Parameters
    ----------
    batch, index : the vehicle (``setpoint``, ``set_setpoint``, ``trim_speed_mps``)
    mode : ModeMachine
    navigation : Navigation
        Mode changes.
    streams : Streams
        SET_MESSAGE_INTERVAL.
    telemetry : Telemetry
        The messages REQUEST_MESSAGE and the capability / home requests answer with.
    outbox : Outbox
        The COMMAND_ACKs, the answers, the STATUSTEXTs.
    counters : dict
        The endpoint's (``commands``, ``unsupported_commands``).
    onboard : firmware_model.firmware.onboard.OnboardGuidance, optional
        Takes the formation changes (None: the vehicle does not fly the field itself).
    """

    def __init__(
        self,
        batch,
        index: int,
        mode: ModeMachine,
        navigation: Navigation,
        streams: Streams,
        telemetry: Telemetry,
        outbox: Outbox,
        counters: dict[str, int],
        onboard=None,
    ) -> None:
        self.onboard = onboard
        self.batch = batch
        self.index = index
        self.mode = mode
        self.navigation = navigation
        self.streams = streams
        self.telemetry = telemetry
        self.outbox = outbox
        self.counters = counters

    # -- messages in --------------------------------------------------------------------------
    def on_command_long(self, msg, now_s: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg.command, params, msg, now_s)

    def on_command_int(self, msg, now_s: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg.command, params, msg, now_s)

    def on_set_mode(self, msg, now_s: float) -> None:
        result = self.navigation.request_mode(float(msg.base_mode), float(msg.custom_mode), now_s)
        self._ack(mavlink.MAVLINK_MSG_ID_SET_MODE, result, msg)

    def _command(self, command: int, params: tuple, msg, now_s: float) -> None:
        self.counters["commands"] += 1
        if self.onboard is not None and command in wire.FORMATION_COMMANDS:
            # a part of a formation change (firmware/onboard.py): ACCEPTED, or DENIED if
            # malformed; result_param2 names the change (the ground matches retransmissions)
            result = self.onboard.on_change_part(command, params, now_s)
            k = change_index(params)
            self._ack(command, result, msg, -1 if k is None else k)
            return
        handler = _COMMANDS.get(command)
        if handler is None:
            self.counters["unsupported_commands"] += 1
            self._ack(command, mavlink.MAV_RESULT_UNSUPPORTED, msg)
            return
        result, follow_up = handler(self, params, now_s)
        self._ack(command, result, msg)
        for m in follow_up:
            self.outbox.send(m)

    def _ack(self, command: int, result: int, msg, result_param2: int = 0) -> None:
        self.outbox.send(
            self.outbox.mav.command_ack_encode(
                command, result, 0, result_param2, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )

    # -- the commands: (params 1-7, now) -> (MAV_RESULT, messages to send after the ACK) -------
    def _cmd_do_set_mode(self, params: tuple, now_s: float):
        return self.navigation.request_mode(params[0], params[1], now_s), ()

    def _cmd_arm_disarm(self, params: tuple, now_s: float):
        if params[0] == 1.0:
            return mavlink.MAV_RESULT_ACCEPTED, ()  # already armed: airborne from the start
        self.outbox.statustext(mavlink.MAV_SEVERITY_WARNING, "Disarm refused: airborne", now_s)
        return mavlink.MAV_RESULT_DENIED, ()

    def _cmd_set_message_interval(self, params: tuple, now_s: float):
        return self.streams.set_message_interval(params[0], params[1], now_s), ()

    def _cmd_request_message(self, params: tuple, now_s: float):
        msg_id = int(params[0]) if math.isfinite(params[0]) else -1
        if msg_id not in REQUESTABLE:
            return mavlink.MAV_RESULT_FAILED, ()  # ArduPilot: an id it has no message for
        m = self.telemetry.message(msg_id, now_s)
        if m is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, ()  # e.g. no GPS fix yet
        return mavlink.MAV_RESULT_ACCEPTED, (m,)

    def _cmd_autopilot_capabilities(self, params: tuple, now_s: float):
        return mavlink.MAV_RESULT_ACCEPTED, (self.telemetry.autopilot_version(),)

    def _cmd_get_home_position(self, params: tuple, now_s: float):
        return mavlink.MAV_RESULT_ACCEPTED, (self.telemetry.home_position(),)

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
            speed = self.batch.trim_speed_mps
        elif not wire.AIRSPEED_MIN_MPS <= speed <= wire.AIRSPEED_MAX_MPS:
            return mavlink.MAV_RESULT_FAILED, ()
        _U, phi, theta, psi = self.batch.setpoint(self.index)
        self.batch.set_setpoint(self.index, speed, phi, theta, psi)
        self.outbox.statustext(mavlink.MAV_SEVERITY_INFO, f"Set airspeed {int(speed)} m/s", now_s)
        return mavlink.MAV_RESULT_ACCEPTED, ()


#: MAV_CMD -> its handler (a new command: a ``_cmd_*`` method and a line here)
_COMMANDS = {
    mavlink.MAV_CMD_DO_SET_MODE: Commands._cmd_do_set_mode,
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: Commands._cmd_arm_disarm,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: Commands._cmd_set_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: Commands._cmd_request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Commands._cmd_autopilot_capabilities,
    mavlink.MAV_CMD_GET_HOME_POSITION: Commands._cmd_get_home_position,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: Commands._cmd_do_change_speed,
}
