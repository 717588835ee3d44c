"""The messages the vehicle builds from its own state, for its streams and on request.

HEARTBEAT (truthful about armed / guided / failsafe and the mode), ATTITUDE (the true attitude
and body rates), GLOBAL_POSITION_INT (a GPS fix, ``link.wire.GlobalPosition``), SYS_STATUS
(``sys_status.py``), AUTOPILOT_VERSION and HOME_POSITION (the fleet origin).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

from firmware_model.firmware.mode import Mode, ModeMachine
from firmware_model.firmware.sys_status import GPS_STALE_S, sys_status_encode
from link import wire
from link.wire import mavlink

MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
MSG_GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION
MSG_HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
MSG_SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
#: what REQUEST_MESSAGE may ask for
REQUESTABLE = (
    MSG_AUTOPILOT_VERSION,
    MSG_HOME_POSITION,
    MSG_HEARTBEAT,
    MSG_ATTITUDE,
    MSG_GLOBAL_POSITION_INT,
    MSG_SYS_STATUS,
)
#: mode -> the custom_mode the HEARTBEAT reports when not flying guidance (GUIDED is the wire's)
HOLDING_MODE = {
    Mode.CRUISE: wire.CUSTOM_MODE_CRUISE,
    Mode.GUIDED: wire.CUSTOM_MODE_CRUISE,  # not used: GUIDED reports GUIDED
    Mode.FAILSAFE: wire.CUSTOM_MODE_CRUISE,  # the wings-level hold
    Mode.LOITER: wire.CUSTOM_MODE_LOITER,
    Mode.RTL: wire.CUSTOM_MODE_RTL,
}
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 "official" (FIRMWARE_VERSION_TYPE)


class Telemetry:
    """Builds vehicle ``index``'s messages (unpacked: the ``Outbox`` packs them).

    Parameters
    ----------
    codec : link.wire.WireCodec
        Its ``mav`` encodes; its ``version`` decides AUTOPILOT_VERSION's MAVLINK2 capability.
    sysid : int
    batch, index : the vehicle (``truth``, ``latest_fix``)
    mode : ModeMachine
        The vehicle's mode, shared with the services that change it.
    origin_lla : (lat deg, lon deg, alt m)
        Home: HOME_POSITION, and the reference of GLOBAL_POSITION_INT's ``relative_alt``.
    avionics : str
        What SYS_STATUS says the vehicle has (``sys_status.py``).
    counters : dict
        The endpoint's counters (SYS_STATUS reports the drop rate from them).
    """

    def __init__(
        self,
        codec,
        sysid: int,
        batch,
        index: int,
        mode: ModeMachine,
        origin_lla: tuple[float, float, float],
        avionics: str,
        counters: dict[str, int],
    ) -> None:
        self.codec = codec
        self.mav = codec.mav
        self.sysid = sysid
        self.batch = batch
        self.index = index
        self.mode = mode
        self.origin_lla = origin_lla
        self.avionics = avionics
        self.counters = counters
        self.armed = True  # airborne from the first tick (endpoint.py's docstring)
        self.arming_check = 1  # ARMING_CHECK (params.py)

    def heartbeat_fields(self) -> dict[str, int]:
        return wire.heartbeat_fields(
            self.armed, self.mode.guided, self.mode.failsafe, HOLDING_MODE[self.mode.state]
        )

    def status(self) -> wire.VehicleStatus:
        """What the next HEARTBEAT will say."""
        return wire.decode_heartbeat(SimpleNamespace(**self.heartbeat_fields()))

    def heartbeat(self):
        return self.mav.heartbeat_encode(**self.heartbeat_fields())

    def attitude(self, now_s: float):
        t = self.batch.truth
        phi, theta, psi = (float(v) for v in t.euler_rad[self.index])
        p, q, r = (float(v) for v in t.body_rates_rps[self.index])
        psi = math.atan2(math.sin(psi), math.cos(psi))
        return self.mav.attitude_encode(wire.boot_ms(now_s), phi, theta, psi, p, q, r)

    def global_position(self, fix):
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

    def autopilot_version(self):
        # what the vehicle serves, no more: the mission protocol with MISSION_REQUEST_INT
        # (mission.py; no MISSION_FENCE or MISSION_RALLY, for it keeps neither list, nor
        # MISSION_FLOAT, FTP or COMPASS_CALIBRATION, which ArduPlane also says)
        caps = (
            mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        )  # PARAM_VALUE: float cast, as ArduPilot
        if self.codec.version == 2:
            caps |= mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        return self.mav.autopilot_version_encode(
            caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid
        )

    def home_position(self):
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

    def sys_status(self, now_s: float):
        fix = self.batch.latest_fix(self.index)
        gps_ok = fix is not None and now_s - fix.time_s <= GPS_STALE_S
        return sys_status_encode(
            self.mav, self.avionics, gps_ok, self.mode.navigating, bool(self.arming_check), self.counters
        )

    def message(self, msg_id: int, now_s: float):
        """The message REQUEST_MESSAGE asks for, or None (not REQUESTABLE, or no GPS fix yet)."""
        if msg_id == MSG_AUTOPILOT_VERSION:
            return self.autopilot_version()
        if msg_id == MSG_HOME_POSITION:
            return self.home_position()
        if msg_id == MSG_HEARTBEAT:
            return self.heartbeat()
        if msg_id == MSG_ATTITUDE:
            return self.attitude(now_s)
        if msg_id == MSG_GLOBAL_POSITION_INT:
            fix = self.batch.latest_fix(self.index)
            return None if fix is None else self.global_position(fix)
        if msg_id == MSG_SYS_STATUS:
            return self.sys_status(now_s)
        return None
