"""The wire contract: which MAVLink messages cross the link and what every field means.

Both sides import this module: the vehicle (``firmware_model/firmware/endpoint.py``) and the ground
station (``gcs/``). Nothing else in the project defines a MAVLink scaling, a mode number or the
``thrust`` <-> airspeed mapping. It owns no state beyond the frame parser's buffer.

Identity
--------
- Vehicle: sysid from configuration (1..250), compid 1 = ``MAV_COMP_ID_AUTOPILOT1``. MAVSDK finds
  an autopilot from any HEARTBEAT of component 1 (hardware.md).
- Ground station: sysid 255, compid 190 = ``MAV_COMP_ID_MISSIONPLANNER`` (the MAVProxy/QGC
  convention).
- HEARTBEAT ``type`` = MAV_TYPE_FIXED_WING, ``autopilot`` = MAV_AUTOPILOT_ARDUPILOTMEGA, so
  MAVProxy and QGroundControl decode ``custom_mode`` with ArduPlane's mode table and *name* the
  modes (GUIDED = 15, CRUISE = 7). No other ArduPilot behaviour is implied.

Messages (MAVLink 2 by default, MAVLink 1 per codec; sizes in hardware.md)
--------------------------------------------------------------------------
===================== ========= ===================================================================
message               direction meaning of the fields used
===================== ========= ===================================================================
HEARTBEAT (0)         vehicle   1 Hz. ``base_mode`` = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED,
                      -> gcs    + SAFETY_ARMED when armed, + GUIDED_ENABLED when flying guidance
                                setpoints. ``custom_mode`` = GUIDED (15) while guidance is live,
                                CRUISE (7) when holding (not guided, or the command-loss
                                failsafe's wings-level hold), LOITER (12), RTL (11).
                                ``system_status`` = ACTIVE, or CRITICAL in failsafe (also in a
                                LOITER / RTL the failsafe chose, until the next mode change).
                                :func:`decode_heartbeat` turns it into a :class:`VehicleStatus`.
GLOBAL_POSITION_INT   vehicle   one per GPS fix (EB-85A, 5 Hz) or at a configured rate.
(33)                  -> gcs    ``time_boot_ms`` fix time; ``lat``/``lon`` degE7 (WGS-84);
                                ``alt`` mm above MSL; ``relative_alt`` mm above home (= the fleet
                                origin); ``vx``/``vy``/``vz`` cm/s NED ground velocity;
                                ``hdg`` cdeg course over ground 0..35999, 65535 = unknown.
                                Scaling: :class:`GlobalPosition`.
ATTITUDE (30)         vehicle   on request only (SET_MESSAGE_INTERVAL / REQUEST_MESSAGE): roll,
                      -> gcs    pitch, yaw rad (3-2-1, total angles) and body rates rad/s.
SET_ATTITUDE_TARGET   gcs ->    guidance setpoint. Accepted only when ``target_system`` is the
(82)                  vehicle   vehicle's sysid or 0 (as PX4) and the vehicle is in GUIDED (as
                                ArduPlane). ``q`` = [w, x, y, z] attitude of body in NED, read
                                as 3-2-1 Euler (phi roll, theta *total* pitch, psi heading);
                                ``thrust`` 0..1 = commanded airspeed through
                                :func:`thrust_to_airspeed`. ``type_mask``: body-rate bits are
                                always treated as set (rates ignored, as ArduPlane);
                                ATTITUDE_IGNORE (128) keeps the current attitude setpoint;
                                THROTTLE_IGNORE (64) keeps the current speed setpoint;
                                THRUST_BODY_SET (32, PX4) takes ``thrust_body[0]`` instead of
                                ``thrust`` (decoded from the raw payload when the installed
                                pymavlink predates the field). Fields: :class:`Setpoint`.
COMMAND_LONG (76) /   gcs ->    DO_SET_MODE (param1 base_mode with CUSTOM_MODE_ENABLED, param2
COMMAND_INT (75)      vehicle   custom_mode 15 GUIDED, 7 CRUISE, 12 LOITER, 11 RTL), SET_MESSAGE_INTERVAL (param1
                                message id, param2 interval us, -1 off, 0 default),
                                REQUEST_MESSAGE (param1 message id: AUTOPILOT_VERSION,
                                HOME_POSITION, HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT),
                                COMPONENT_ARM_DISARM, REQUEST_AUTOPILOT_CAPABILITIES,
                                GET_HOME_POSITION. Anything else: MAV_RESULT_UNSUPPORTED.
                                DO_CHANGE_SPEED (178; profile "ardupilot": param1 speed type 0 =
                                airspeed, param2 m/s within the speed envelope, -2 = back to
                                trim, param3 throttle % or -1; only in GUIDED, as ArduPlane:
                                :func:`change_speed_params` / :func:`decode_change_speed`).
SET_MODE (11)         gcs ->    legacy mode switch, same meaning as DO_SET_MODE; acknowledged
                      vehicle   with COMMAND_ACK(command=11) as ArduPilot does.
COMMAND_ACK (77)      vehicle   one per command addressed to the vehicle (or to sysid 0);
                      -> gcs    ``target_system``/``target_component`` = the sender.
STATUSTEXT (253)      vehicle   human-readable events: failsafe engaged (severity CRITICAL) and
                      -> gcs    cleared (NOTICE), refused commands (WARNING).
AUTOPILOT_VERSION     vehicle   on request. ``capabilities`` = MAVLINK2 (when speaking v2) |
(148)                 -> gcs    SET_ATTITUDE_TARGET | COMMAND_INT; ``uid`` = sysid.
HOME_POSITION (242)   vehicle   on request: the fleet origin (lat/lon degE7, alt mm MSL), local
                      -> gcs    x = y = z = 0, q = identity.
SYS_STATUS (1)        vehicle   1 Hz (off through the MU-2 radio, whose budget has no room), on
                      -> gcs    request: sensor present / enabled / health bits
                                (``firmware_model/firmware/sys_status.py``); battery "unknown".
PARAM_REQUEST_LIST    gcs ->    the parameter protocol (``firmware_model/firmware/params.py``): the list
(21) / _READ (20) /   vehicle   paced at 20 per s, read by name or index, set answered with the
PARAM_SET (23)                  value in force; PARAM_VALUE (22) back, float-cast values.
RADIO_STATUS (109)    radio     sent by the radio modem emulation (``link``), never by the vehicle
                      -> gcs    endpoint: ``rssi``/``remrssi`` 0..254, ``txbuf`` % free,
                                ``rxerrors``, ``fixed`` (corrected packets), SiK conventions.
===================== ========= ===================================================================

Command profiles: what SET_ATTITUDE_TARGET means
------------------------------------------------
Each vehicle has one (the fleet file's ``command_profile``, per ``[[vehicle]]``, default
``[vehicles] command_profile``, default "paper"; :data:`COMMAND_PROFILES`):

- ``"paper"``: the paper's SH7145F (Sec. IV: "guidance commands U, phi, theta and psi"). The
  vehicle tracks U, theta and psi; ``thrust`` is the commanded airspeed
  (:func:`thrust_to_airspeed`); the roll in ``q`` is carried but the firmware derives its bank
  from its own shaped heading (``firmware_model/firmware/command_shaper.py``). The table above.
- ``"ardupilot"``: what ArduPlane reads, confirmed in its source (ArduPilot/ardupilot master):

  * ``ArduPlane/GCS_Mavlink.cpp`` ``GCS_MAVLINK_Plane::handle_set_attitude_target``: only in
    GUIDED; ``type_mask`` is inverted (``^ 0xFF``) and ``attitude_mask = mask & 0b10000111``;
    roll is taken from ``q`` when ATTITUDE_IGNORE (128) *or* BODY_ROLL_RATE_IGNORE (1) is clear,
    pitch when 128 or BODY_PITCH_RATE_IGNORE (2) is clear, yaw when 128 or
    BODY_YAW_RATE_IGNORE (4) is clear: the rate bits select angles, no rate value is ever read.
    ``thrust`` is taken when THROTTLE_IGNORE (64) is clear, as ``forced_throttle = thrust *
    100`` (percent). Each axis is stamped with its own time (``last_forced_rpy_ms.x/y/z``,
    ``last_forced_throttle_ms``). :func:`ardupilot_axes` is that decision.
  * ``ArduPlane/mode_guided.cpp`` ``ModeGuided::update``: a forced roll younger than
    ``GUIDED_TIMEOUT`` (default 3 s, ``ArduPlane/Parameters.cpp`` ParametersG2; hard-coded 3000 ms
    in older releases, ``Plane::calc_nav_roll``) becomes ``nav_roll_cd``, clamped to
    +-``roll_limit_cd``; a forced pitch becomes ``nav_pitch_cd`` within the pitch limits; a
    forced throttle is output directly (only when ``THR_CRUISE`` > 1), else TECS
    (``calc_throttle``) flies the airspeed target. The forced *yaw* is stored and read by no
    fixed-wing controller: heading follows from the bank (coordinated turn).
  * ``GCS_MAVLINK_Plane::handle_command_DO_CHANGE_SPEED`` and ``Plane::do_change_speed``
    (``ArduPlane/commands_logic.cpp``): refused (MAV_RESULT_FAILED) outside GUIDED / AUTO;
    speed type 0 sets the airspeed target (``new_airspeed_cm``) when within ARSPD_FBW_MIN..MAX
    (-2: back to the default), announcing "Set airspeed N m/s" in a STATUSTEXT; a throttle
    param3 in 0 < % <= 100 sets THR_CRUISE.

  So under "ardupilot" the ground sends roll and pitch in ``q`` (the heading too, unflown),
  THROTTLE_IGNORE set (:data:`TYPEMASK_ARDUPILOT`), and the airspeed with DO_CHANGE_SPEED
  (``gcs/ground_endpoint.py``: when it moved by more than a deadband, at most once per
  interval). A sender that clears THROTTLE_IGNORE flies a throttle fraction 0..1
  (:func:`thrust_to_throttle`), not an airspeed.

Signing (MAVLink 2 message signing, ``link/signing.py``): a :class:`WireCodec` given a
``LinkSigning`` signs every frame it packs (incompat flag 0x01, CRC recomputed, 13-byte
signature; link ID = the message's ``target_system``) and drops, counted by kind, every
received frame that is not correctly signed, RADIO_STATUS excepted. A message kept carries its
verdict (:func:`signing_verdict`), so a receiver can tell a signed frame from one accepted
unsigned. Without a key nothing is signed and nothing checked (signatures are ignored).

Bad input is never raised: :class:`FrameParser` counts it by cause (garbage bytes, CRC failures,
truncated frames, unknown message ids, bad flags) and drops it.

MAVLink 1 vs 2 in pymavlink
---------------------------
pymavlink chooses the wire version per *process*: ``mavutil`` imports
``pymavlink.dialects.v10.*`` or ``v20.*`` depending on the ``MAVLINK20`` environment variable,
and the dialect module's global ``WIRE_PROTOCOL_VERSION`` decides how frames are packed. The
v20 module, however, *parses* both versions and packs v1 when asked
(``msg.pack(mav, force_mavlink1=True)``), so :class:`WireCodec` always uses
``dialects.v20.common`` and makes the version a per-codec choice: many vehicles with different
versions can live in one process.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import common as mavlink

from link.signing import LinkSigning, Verdict

__all__ = [
    "signing_verdict",
    "mavlink",
    "GCS_SYSID",
    "GCS_COMPID",
    "VEHICLE_COMPID",
    "VEHICLE_MAV_TYPE",
    "VEHICLE_AUTOPILOT",
    "CUSTOM_MODE_GUIDED",
    "CUSTOM_MODE_CRUISE",
    "CUSTOM_MODE_RTL",
    "CUSTOM_MODE_LOITER",
    "MODE_NAMES",
    "TYPEMASK_BODY_ROLL_RATE_IGNORE",
    "TYPEMASK_BODY_PITCH_RATE_IGNORE",
    "TYPEMASK_BODY_YAW_RATE_IGNORE",
    "TYPEMASK_BODY_RATES_IGNORE",
    "TYPEMASK_THRUST_BODY_SET",
    "TYPEMASK_THROTTLE_IGNORE",
    "TYPEMASK_ATTITUDE_IGNORE",
    "AIRSPEED_MIN_MPS",
    "AIRSPEED_TRIM_MPS",
    "AIRSPEED_MAX_MPS",
    "THRUST_AT_TRIM",
    "thrust_to_airspeed",
    "airspeed_to_thrust",
    "euler_to_quaternion",
    "quaternion_to_euler",
    "GlobalPosition",
    "Setpoint",
    "ned_to_geodetic",
    "geodetic_to_ned",
    "VehicleStatus",
    "heartbeat_fields",
    "decode_heartbeat",
    "WireCodec",
    "FrameParser",
    "PARSER_COUNTERS",
    "thrust_body_x",
    "boot_ms",
    "COMMAND_PROFILES",
    "GUIDED_TIMEOUT_S",
    "TYPEMASK_ARDUPILOT",
    "SPEED_TYPE_AIRSPEED",
    "SPEED_DEFAULT",
    "ArdupilotAxes",
    "ardupilot_axes",
    "thrust_to_throttle",
    "change_speed_params",
    "decode_change_speed",
]

# -- identity ----------------------------------------------------------------------------------
GCS_SYSID = 255  # MAVProxy / QGroundControl convention
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
VEHICLE_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1: MAVSDK's test for "an autopilot"
VEHICLE_MAV_TYPE = mavlink.MAV_TYPE_FIXED_WING
VEHICLE_AUTOPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # so GCSs name modes with ArduPlane's table
SYSID_MIN, SYSID_MAX = 1, 250  # 0 is broadcast; 251..255 are by convention ground software

# -- modes (ArduPlane custom_mode numbers, so MAVProxy/QGC display the names) -------------------
CUSTOM_MODE_CRUISE = 7  # ArduPlane CRUISE: hold heading and speed (our "holding")
CUSTOM_MODE_GUIDED = 15  # ArduPlane GUIDED: fly the ground station's attitude targets
CUSTOM_MODE_RTL = 11  # ArduPlane RTL: fly to home (the fleet origin) and loiter there
CUSTOM_MODE_LOITER = 12  # ArduPlane LOITER: circle the point where the mode was entered
#: The modes the emulated vehicle has (no MANUAL, CIRCLE, AUTO: it flies no mission and has no RC).
MODE_NAMES = {
    CUSTOM_MODE_CRUISE: "CRUISE",
    CUSTOM_MODE_GUIDED: "GUIDED",
    CUSTOM_MODE_RTL: "RTL",
    CUSTOM_MODE_LOITER: "LOITER",
}

BASE_MODE_ALWAYS = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED

# -- SET_ATTITUDE_TARGET type_mask bits (pymavlink's ATTITUDE_TARGET_TYPEMASK) ------------------
# The one definition of the bits: :class:`Setpoint` and :func:`ardupilot_axes` read a mask with
# these names, the ground builds one from them; no other module spells a bit.
TYPEMASK_BODY_ROLL_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE  # 1
TYPEMASK_BODY_PITCH_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE  # 2
TYPEMASK_BODY_YAW_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE  # 4
TYPEMASK_BODY_RATES_IGNORE = (
    TYPEMASK_BODY_ROLL_RATE_IGNORE | TYPEMASK_BODY_PITCH_RATE_IGNORE | TYPEMASK_BODY_YAW_RATE_IGNORE
)  # = 7, what MAVSDK sends
# THRUST_BODY_SET (32) is in current common.xml but not in every pymavlink release.
TYPEMASK_THRUST_BODY_SET = getattr(mavlink, "ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET", 32)
TYPEMASK_THROTTLE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
TYPEMASK_ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
# thrust_body (float[3]) is the extension after the 39-byte base payload of SET_ATTITUDE_TARGET.
_SET_ATTITUDE_TARGET_BASE_LEN = 39

# -- thrust <-> commanded airspeed -------------------------------------------------------------
# Piecewise linear through three points: the firmware's speed limits at 0 and 1 (the command
# shaper clamps to the same range: ShaperParams.U_min_mps / U_max_mps, assumed values, checked
# equal by tests/link/test_wire.py) and trim at exactly 0.5. Why this shape:
# - the whole 0..1 range maps onto speeds the firmware can actually fly (no dead band);
# - a generic ground station's "half throttle" (MAVSDK examples, MAVProxy sliders) is trim,
#   12.5 m/s (Table 1 U0), so a tool that knows nothing of this contract still flies level;
# - it is monotonic and exactly invertible, and float32 thrust resolves ~1e-6 m/s.
AIRSPEED_MIN_MPS = 9.0  # assumed: above stall of the 290 g, 0.93 m-span airframe
AIRSPEED_TRIM_MPS = 12.5  # confirmed: paper Table 1, U0
AIRSPEED_MAX_MPS = 17.0  # assumed
THRUST_AT_TRIM = 0.5
_THRUST_POINTS = (0.0, THRUST_AT_TRIM, 1.0)
_AIRSPEED_POINTS = (AIRSPEED_MIN_MPS, AIRSPEED_TRIM_MPS, AIRSPEED_MAX_MPS)


def thrust_to_airspeed(thrust: float) -> float:
    """Commanded airspeed (m/s) for a SET_ATTITUDE_TARGET ``thrust`` in 0..1.

    Values outside 0..1 are clamped to the speed limits. Raises ValueError for NaN.
    """
    t = float(thrust)
    if math.isnan(t):
        raise ValueError("thrust is NaN")
    return float(np.interp(t, _THRUST_POINTS, _AIRSPEED_POINTS))


def airspeed_to_thrust(airspeed_mps: float) -> float:
    """``thrust`` (0..1) that commands ``airspeed_mps``; clamped to the speed limits."""
    u = float(airspeed_mps)
    if math.isnan(u):
        raise ValueError("airspeed_mps is NaN")
    return float(np.interp(u, _AIRSPEED_POINTS, _THRUST_POINTS))


# -- command profiles (module docstring, "Command profiles") -----------------------------------
COMMAND_PROFILES = ("paper", "ardupilot")
GUIDED_TIMEOUT_S = 3.0  # confirmed: ArduPlane GUIDED_TIMEOUT default (ParametersG2, Parameters.cpp)
#: the "ardupilot" profile's SET_ATTITUDE_TARGET mask: body rates and throttle ignored (7 | 64);
#: ArduPlane then takes roll, pitch and yaw from q (attitude bit clear) and keeps TECS on throttle
TYPEMASK_ARDUPILOT = TYPEMASK_BODY_RATES_IGNORE | TYPEMASK_THROTTLE_IGNORE
SPEED_TYPE_AIRSPEED = 0  # MAV_CMD_DO_CHANGE_SPEED param1 (SPEED_TYPE_AIRSPEED)
SPEED_DEFAULT = -2.0  # DO_CHANGE_SPEED param2: back to the default airspeed (Plane::do_change_speed)
_NO_CHANGE = -1.0  # DO_CHANGE_SPEED param3 (throttle): no change


@dataclass(frozen=True)
class ArdupilotAxes:
    """Which parts of a SET_ATTITUDE_TARGET ArduPlane takes (``handle_set_attitude_target``)."""

    roll: bool
    pitch: bool
    yaw: bool  # stored by ArduPlane, flown by no fixed-wing controller
    throttle: bool


def ardupilot_axes(type_mask: int) -> ArdupilotAxes:
    """ArduPlane's reading of ``type_mask``, bit by bit (GCS_Mavlink.cpp, see the docstring).

    The mask is inverted (only its low byte, the wire's uint8); an angle is taken when the
    attitude bit (128) or that axis's body-rate bit (1 roll, 2 pitch, 4 yaw) is clear; the
    throttle when bit 64 is clear. Bits 8, 16, 32 play no part."""
    taken = (int(type_mask) & 0xFF) ^ 0xFF  # ArduPlane's ``^ 0xFF``: a set bit is a field taken
    attitude = bool(taken & TYPEMASK_ATTITUDE_IGNORE)  # attitude taken: every angle
    return ArdupilotAxes(
        roll=attitude or bool(taken & TYPEMASK_BODY_ROLL_RATE_IGNORE),
        pitch=attitude or bool(taken & TYPEMASK_BODY_PITCH_RATE_IGNORE),
        yaw=attitude or bool(taken & TYPEMASK_BODY_YAW_RATE_IGNORE),
        throttle=bool(taken & TYPEMASK_THROTTLE_IGNORE),
    )


def thrust_to_throttle(thrust: float) -> float:
    """Profile "ardupilot": the throttle fraction 0..1 a ``thrust`` commands (ArduPlane's
    ``forced_throttle = thrust * 100`` percent, its output range 0..100: clamped to 0..1).
    Raises ValueError for NaN."""
    t = float(thrust)
    if math.isnan(t):
        raise ValueError("thrust is NaN")
    return min(max(t, 0.0), 1.0)


def change_speed_params(airspeed_mps: float) -> tuple[float, float, float, float, float, float, float]:
    """COMMAND_LONG params 1-7 of MAV_CMD_DO_CHANGE_SPEED setting the airspeed target."""
    u = float(airspeed_mps)
    if not math.isfinite(u):
        raise ValueError(f"airspeed_mps must be finite; got {airspeed_mps!r}")
    return (float(SPEED_TYPE_AIRSPEED), u, _NO_CHANGE, 0.0, 0.0, 0.0, 0.0)


def decode_change_speed(params: Sequence[float]) -> tuple[int, float, float]:
    """(speed type, speed m/s, throttle %) of DO_CHANGE_SPEED params; ValueError if not finite."""
    speed_type, speed, throttle = (float(params[0]), float(params[1]), float(params[2]))
    if not (math.isfinite(speed_type) and math.isfinite(speed) and math.isfinite(throttle)):
        raise ValueError("DO_CHANGE_SPEED params are not finite")
    return int(speed_type), speed, throttle


def boot_ms(now_s: float) -> int:
    """``time_boot_ms`` for a clock reading in seconds: whole milliseconds, wrapped to uint32;
    a (never expected) negative reading is clamped to 0."""
    return round(max(0.0, float(now_s)) * 1000) & 0xFFFFFFFF


# -- attitude ------------------------------------------------------------------------------------
def euler_to_quaternion(
    phi_rad: float, theta_rad: float, psi_rad: float
) -> tuple[float, float, float, float]:
    """[w, x, y, z] of the 3-2-1 rotation (yaw psi, then pitch theta, then roll phi), body in NED."""
    cf, sf = math.cos(phi_rad / 2), math.sin(phi_rad / 2)
    ct, st = math.cos(theta_rad / 2), math.sin(theta_rad / 2)
    cp, sp = math.cos(psi_rad / 2), math.sin(psi_rad / 2)
    return (
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    )


def quaternion_to_euler(q: Iterable[float]) -> tuple[float, float, float]:
    """(phi, theta, psi) in rad from [w, x, y, z]; psi in (-pi, pi].

    The quaternion is normalised first. Raises ValueError when it is not finite or its norm is
    outside 0.5..1.5 (not an attitude: a ground station bug, not rounding).
    """
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or not 0.5 <= norm <= 1.5:
        raise ValueError(f"quaternion norm {norm!r} is not a rotation")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


# -- position ------------------------------------------------------------------------------------
HDG_UNKNOWN = 65535  # GLOBAL_POSITION_INT.hdg "unknown"
_INT16 = (-32768, 32767)
_INT32 = (-(2**31), 2**31 - 1)


def _clamp_int(value: float, lo_hi: tuple[int, int]) -> int:
    return int(min(max(round(value), lo_hi[0]), lo_hi[1]))


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT in SI units, with its scaling (resolutions in the field comments).

    ``course_rad`` None means unknown (hdg = 65535).
    """

    time_s: float  # since vehicle boot; 1 ms
    lat_deg: float  # 1e-7 deg
    lon_deg: float  # 1e-7 deg
    alt_m: float  # above MSL; 1 mm
    relative_alt_m: float  # above home (the fleet origin); 1 mm
    vel_ned_mps: tuple[float, float, float]  # 0.01 m/s, int16 range
    course_rad: float | None  # 0.01 deg, wrapped to [0, 2 pi)

    RESOLUTION = {
        "time_s": 1e-3,
        "lat_deg": 1e-7,
        "lon_deg": 1e-7,
        "alt_m": 1e-3,
        "relative_alt_m": 1e-3,
        "vel_ned_mps": 1e-2,
        "course_rad": math.radians(0.01),
    }

    def fields(self) -> dict[str, int]:
        """Integer message fields, rounded to the nearest LSB and clamped to the field range."""
        if self.course_rad is None or not math.isfinite(self.course_rad):
            hdg = HDG_UNKNOWN
        else:
            hdg = int(round(math.degrees(self.course_rad % (2 * math.pi)) * 100)) % 36000
        vn, ve, vd = self.vel_ned_mps
        return {
            "time_boot_ms": boot_ms(self.time_s),
            "lat": _clamp_int(self.lat_deg * 1e7, _INT32),
            "lon": _clamp_int(self.lon_deg * 1e7, _INT32),
            "alt": _clamp_int(self.alt_m * 1000, _INT32),
            "relative_alt": _clamp_int(self.relative_alt_m * 1000, _INT32),
            "vx": _clamp_int(vn * 100, _INT16),
            "vy": _clamp_int(ve * 100, _INT16),
            "vz": _clamp_int(vd * 100, _INT16),
            "hdg": hdg,
        }

    def encode(self, mav: mavlink.MAVLink) -> mavlink.MAVLink_global_position_int_message:
        return mav.global_position_int_encode(**self.fields())

    @classmethod
    def from_msg(cls, msg: mavlink.MAVLink_global_position_int_message) -> GlobalPosition:
        """Decode a GLOBAL_POSITION_INT message (any object with its fields)."""
        course = None if msg.hdg == HDG_UNKNOWN else math.radians(msg.hdg / 100.0)
        return cls(
            time_s=msg.time_boot_ms / 1000.0,
            lat_deg=msg.lat / 1e7,
            lon_deg=msg.lon / 1e7,
            alt_m=msg.alt / 1000.0,
            relative_alt_m=msg.relative_alt / 1000.0,
            vel_ned_mps=(msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
            course_rad=course,
        )


# -- guidance setpoint ---------------------------------------------------------------------------
#: pymavlink releases that know SET_ATTITUDE_TARGET's ``thrust_body`` extension decode (and encode)
#: it; the others drop it, and :meth:`Setpoint.from_msg` reads it from the raw frame instead.
_PYMAVLINK_THRUST_BODY = "thrust_body" in mavlink.MAVLink_set_attitude_target_message.fieldnames
_NO_THRUST_BODY = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Setpoint:
    """SET_ATTITUDE_TARGET: the ground's guidance setpoint, its fields in wire order.

    ``time_s`` goes as ``time_boot_ms`` (1 ms, :func:`boot_ms`); ``q``, the rates and the thrusts
    are float32 on the wire. What a vehicle takes of it is the ``type_mask`` (the TYPEMASK_*
    bits, read by the properties below, or by :func:`ardupilot_axes` for the "ardupilot"
    profile) and its command profile (the module docstring): neither side reads a bit itself.
    """

    time_s: float  # the sender's clock (time_boot_ms)
    target_system: int  # the vehicle's sysid, or 0: every vehicle
    target_component: int  # VEHICLE_COMPID, or 0
    type_mask: int  # TYPEMASK_* bits: the fields to ignore, or THRUST_BODY_SET
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # [w, x, y, z], body in NED
    body_rates_rps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw; never flown
    thrust: float = 0.0  # 0..1: airspeed (profile "paper") or throttle ("ardupilot")
    # the MAVLink 2 extension (PX4's fixed-wing thrust); zeros when a v2 frame's extension was
    # truncated away, None when the frame has none (MAVLink 1)
    thrust_body: tuple[float, float, float] | None = _NO_THRUST_BODY

    @property
    def uses_attitude(self) -> bool:
        """ATTITUDE_IGNORE clear: ``q`` is the attitude setpoint."""
        return not self.type_mask & TYPEMASK_ATTITUDE_IGNORE

    @property
    def uses_thrust(self) -> bool:
        """THROTTLE_IGNORE clear: the thrust is the speed (or throttle) setpoint."""
        return not self.type_mask & TYPEMASK_THROTTLE_IGNORE

    @property
    def thrust_body_set(self) -> bool:
        """THRUST_BODY_SET (PX4): ``thrust_body[0]`` instead of ``thrust``."""
        return bool(self.type_mask & TYPEMASK_THRUST_BODY_SET)

    def euler_rad(self) -> tuple[float, float, float]:
        """(phi, theta, psi) of ``q`` (:func:`quaternion_to_euler`: ValueError if not a rotation)."""
        return quaternion_to_euler(self.q)

    def commanded_thrust(self) -> float:
        """The thrust flown: ``thrust_body[0]`` with THRUST_BODY_SET, unless the frame has no
        extension at all (MAVLink 1), where the plain ``thrust`` is all there is."""
        if self.thrust_body_set and self.thrust_body is not None:
            return self.thrust_body[0]
        return self.thrust

    def encode(self, mav: mavlink.MAVLink) -> mavlink.MAVLink_set_attitude_target_message:
        """The pymavlink message. A non-zero ``thrust_body`` needs a pymavlink that knows the
        field (ValueError otherwise); zeros are what MAVLink 2 sends without one."""
        extension = {}
        if self.thrust_body is not None and any(self.thrust_body):
            if not _PYMAVLINK_THRUST_BODY:
                raise ValueError("this pymavlink predates SET_ATTITUDE_TARGET.thrust_body")
            extension["thrust_body"] = list(self.thrust_body)
        roll_rate, pitch_rate, yaw_rate = self.body_rates_rps
        return mav.set_attitude_target_encode(
            boot_ms(self.time_s),
            self.target_system,
            self.target_component,
            self.type_mask,
            self.q,
            roll_rate,
            pitch_rate,
            yaw_rate,
            self.thrust,
            **extension,
        )

    @classmethod
    def from_msg(cls, msg: mavlink.MAVLink_set_attitude_target_message) -> Setpoint:
        """Decode a SET_ATTITUDE_TARGET as parsed (its frame tells MAVLink 1 from 2)."""
        return cls(
            time_s=msg.time_boot_ms / 1000.0,
            target_system=int(msg.target_system),
            target_component=int(msg.target_component),
            type_mask=int(msg.type_mask),
            q=(float(msg.q[0]), float(msg.q[1]), float(msg.q[2]), float(msg.q[3])),
            body_rates_rps=(float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate)),
            thrust=float(msg.thrust),
            thrust_body=_thrust_body_of(msg),
        )


def _thrust_body_of(msg: mavlink.MAVLink_set_attitude_target_message) -> tuple[float, float, float] | None:
    """``thrust_body`` of a parsed SET_ATTITUDE_TARGET: None for a MAVLink 1 frame (or a message
    never framed), else pymavlink's field where it has one, else the raw extension."""
    frame = msg.get_msgbuf()
    if not frame or frame[0] != _MAGIC_V2:
        return None
    if _PYMAVLINK_THRUST_BODY:
        x, y, z = msg.thrust_body
        return (float(x), float(y), float(z))
    return _thrust_body(frame) or _NO_THRUST_BODY  # a v2 frame ending at the base: zeros truncated


def ned_to_geodetic(
    pos_ned_m: Iterable[float], origin_lla: tuple[float, float, float]
) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m MSL) of a local NED point relative to the fleet origin (pymap3d)."""
    n, e, d = (float(v) for v in pos_ned_m)
    lat, lon, alt = pymap3d.ned2geodetic(n, e, d, *origin_lla)
    return float(lat), float(lon), float(alt)


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, alt_m: float, origin_lla: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Local NED (m) relative to the fleet origin of a WGS-84 point (pymap3d)."""
    n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, *origin_lla)
    return float(n), float(e), float(d)


# -- heartbeat -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class VehicleStatus:
    """What a HEARTBEAT says about a vehicle, decoded with this contract."""

    armed: bool
    guided: bool  # flying the ground station's setpoints
    failsafe: bool  # command-loss failsafe engaged (system_status CRITICAL)
    custom_mode: int
    mode_name: str


def heartbeat_fields(
    armed: bool, guided: bool, failsafe: bool, holding_mode: int = CUSTOM_MODE_CRUISE
) -> dict[str, int]:
    """HEARTBEAT fields for a vehicle state (see the table in the module docstring).

    ``holding_mode``: the custom_mode reported when not flying guidance setpoints (CRUISE,
    LOITER or RTL; the command-loss failsafe's wings-level hold is CRUISE)."""
    base_mode = BASE_MODE_ALWAYS
    if armed:
        base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if guided and not failsafe:
        base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    custom_mode = CUSTOM_MODE_GUIDED if guided and not failsafe else int(holding_mode)
    if failsafe:
        status = mavlink.MAV_STATE_CRITICAL
    elif armed:
        status = mavlink.MAV_STATE_ACTIVE
    else:
        status = mavlink.MAV_STATE_STANDBY
    return {
        "type": VEHICLE_MAV_TYPE,
        "autopilot": VEHICLE_AUTOPILOT,
        "base_mode": base_mode,
        "custom_mode": custom_mode,
        "system_status": status,
    }


def decode_heartbeat(msg: mavlink.MAVLink_heartbeat_message) -> VehicleStatus:
    """A vehicle's HEARTBEAT as a :class:`VehicleStatus`."""
    base = int(msg.base_mode)
    custom = int(msg.custom_mode)
    return VehicleStatus(
        armed=bool(base & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        guided=bool(base & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED) and custom == CUSTOM_MODE_GUIDED,
        failsafe=int(msg.system_status) == mavlink.MAV_STATE_CRITICAL,
        custom_mode=custom,
        mode_name=MODE_NAMES.get(custom, f"MODE({custom})"),
    )


# -- codec ---------------------------------------------------------------------------------------
class _NullFile:
    """pymavlink's MAVLink wants a file for ``send``; the codec only packs, so writes vanish."""

    def write(self, data: bytes) -> None:  # pragma: no cover - never called by WireCodec
        pass


class WireCodec:
    """A pymavlink ``MAVLink`` codec with a per-codec wire version; sans-IO.

    ``pack(msg)`` returns the frame bytes (and advances the sequence number); ``parser`` turns
    bytes back into messages with bad input counted (:class:`FrameParser`).
    """

    def __init__(
        self,
        sysid: int,
        compid: int,
        mavlink_version: int = 2,
        counters: dict[str, int] | None = None,
        signing: LinkSigning | None = None,
    ) -> None:
        if mavlink_version not in (1, 2):
            raise ValueError(f"mavlink_version must be 1 or 2; got {mavlink_version!r}")
        if signing is not None and mavlink_version != 2:
            raise ValueError("signing needs MAVLink 2: MAVLink 1 frames cannot carry a signature")
        if not 0 <= int(sysid) <= 255:
            raise ValueError(f"sysid must be within 0..255; got {sysid!r}")
        if not 0 <= int(compid) <= 255:
            raise ValueError(f"compid must be within 0..255; got {compid!r}")
        self.version = mavlink_version
        self.mav = mavlink.MAVLink(_NullFile(), int(sysid), int(compid))
        self.mav.robust_parsing = True
        self.parser = FrameParser(self.mav, counters)
        # MAVLink 2 signing (link/signing.py): sign every frame packed, verify every frame parsed
        self.signing = signing
        self.signer = None if signing is None else signing.signer()
        self.verifier = None if signing is None else signing.verifier(self.parser.counters)

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self.mav.srcComponent)

    def pack(self, msg: mavlink.MAVLink_message, link_id: int | None = None) -> bytes:
        """Frame ``msg`` in this codec's version with the next sequence number; with signing,
        signed on ``link_id`` (default: the signing's rule, ``LinkSigning.link_id_for``)."""
        buf = msg.pack(self.mav, force_mavlink1=self.version == 1)
        if self.signing is not None and self.signer is not None:
            buf = self.signer.sign(buf, self.signing.link_id_for(msg) if link_id is None else link_id)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.mav.total_packets_sent += 1
        self.mav.total_bytes_sent += len(buf)
        return bytes(buf)

    def parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """All complete, valid messages in ``data`` (plus what was buffered before).

        With signing, only the frames the verifier accepts (correctly signed, or accepted
        unsigned: RADIO_STATUS); each carries its verdict (:func:`signing_verdict`). The others
        are counted by kind (``signing_<kind>``) and dropped here, before any handler.
        """
        msgs = self.parser.feed(data)
        if self.verifier is None:
            return msgs
        kept: list[mavlink.MAVLink_message] = []
        for msg in msgs:
            verdict = self.verifier.verify(msg.get_msgbuf())
            if not verdict.accepted:
                continue
            msg.signing_verdict = verdict
            if verdict.kind == "ok" and self.signer is not None and verdict.timestamp is not None:
                self.signer.observe(verdict.timestamp)  # spec: a newer incoming timestamp is ours
            kept.append(msg)
        return kept

    def close(self) -> None:
        """Persist the signer's timestamp (a clean shutdown); a no-op without signing."""
        if self.signer is not None:
            self.signer.close()


def signing_verdict(msg: mavlink.MAVLink_message) -> Verdict | None:
    """The signing verdict of a message a signing :class:`WireCodec` accepted (``kind`` "ok":
    correctly signed; "unsigned_allowed": RADIO_STATUS), or None when nothing verified it."""
    return getattr(msg, "signing_verdict", None)


PARSER_COUNTERS = (
    "frames_ok",  # valid frames of known messages
    "garbage_bytes",  # bytes that belong to no frame (between frames, or a bad magic)
    "crc_errors",  # complete frames whose checksum is wrong
    "truncated_frames",  # frames cut short: a valid frame starts inside their span
    "unknown_msgids",  # frames of messages this dialect does not know (CRC not checkable)
    "bad_flags",  # MAVLink 2 frames with incompatibility flags we do not support
    "bad_payload",  # frames with a valid CRC that pymavlink could not decode
)

_MAGIC_V1 = mavlink.PROTOCOL_MARKER_V1  # 0xFE
_MAGIC_V2 = mavlink.PROTOCOL_MARKER_V2  # 0xFD
_HEADER_V1 = 6
_HEADER_V2 = 10
_SIGNATURE_LEN = 13


def holds_valid_frame(data: bytes) -> bool:
    """Does ``data`` (one datagram) hold at least one complete MAVLink frame whose CRC checks?
    A fresh parser each call: nothing is buffered between calls."""
    return bool(FrameParser(mavlink.MAVLink(None, srcSystem=0, srcComponent=0)).feed(bytes(data)))


class FrameParser:
    """Split a byte stream into MAVLink frames; count and drop everything that is not one.

    Rules (the byte stream may be a UDP datagram sequence, a pty or a serial line):

    - Bytes before a magic (0xFE v1, 0xFD v2) are ``garbage_bytes``.
    - A frame is decoded when all its bytes are buffered (header + payload + CRC [+ signature]).
      pymavlink checks length and CRC (with CRC_EXTRA).
    - *A valid frame beats a candidate that is not (yet) valid.* When a candidate fails its CRC,
      or is still incomplete, and a complete valid frame starts at a magic inside its span, the
      candidate was ``truncated_frames`` and parsing resumes at the valid frame. So a frame cut
      short (UDP datagram end, a serial dropout) costs one frame, not the next one too.
    - A failed candidate with no valid frame inside is a ``crc_errors``; parsing resumes at the
      next magic inside its span (never skipping a possible frame start); further failures that
      start inside that span are counted as garbage (their magic byte), not as more CRC errors,
      and the span's other bytes belong to the one failure counted, not to ``garbage_bytes``.
    - Unknown message ids cannot be checked (no CRC_EXTRA): counted as ``unknown_msgids`` and
      treated like a CRC failure, so a garbage magic that happens to name an unknown id cannot
      swallow the start of the valid frame behind it. (Most parsers consume such a frame whole.)

    Invariant: bytes are consumed without a rescan only when they belong to a frame whose CRC
    checked, or contain no magic byte. So no valid frame is lost to bad bytes before it.
    """

    def __init__(self, mav: mavlink.MAVLink, counters: dict[str, int] | None = None) -> None:
        self.mav = mav
        self.counters = counters if counters is not None else {}
        for key in PARSER_COUNTERS:
            self.counters.setdefault(key, 0)
        self.buf = bytearray()
        self._bad_until = 0  # index in buf up to which a CRC failure is already counted

    @property
    def pending_bytes(self) -> int:
        """Bytes held while waiting for the rest of a frame."""
        return len(self.buf)

    def _frame_len(self, i: int) -> int | None:
        """Length of the candidate frame at buf[i] (a magic), or None if the header is short."""
        buf = self.buf
        if len(buf) - i < 3:
            return None
        if buf[i] == _MAGIC_V2:
            n = _HEADER_V2 + buf[i + 1] + 2
            if buf[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED:
                n += _SIGNATURE_LEN
            return n
        return _HEADER_V1 + buf[i + 1] + 2

    def _try_decode(self, i: int, n: int) -> tuple[mavlink.MAVLink_message | None, str | None]:
        """Decode buf[i:i+n]: (message, None) or (None, cause)."""
        buf = self.buf
        if buf[i] == _MAGIC_V2 and buf[i + 2] & ~mavlink.MAVLINK_IFLAG_SIGNED:
            return None, "bad_flags"
        try:
            msg = self.mav.decode(bytearray(buf[i : i + n]))
        except mavlink.MAVError as exc:
            return None, ("crc_errors" if "CRC" in str(exc) else "bad_payload")
        except Exception:  # noqa: BLE001 - struct/encoding errors inside pymavlink: bad input
            return None, "bad_payload"
        if isinstance(msg, mavlink.MAVLink_unknown):
            return None, "unknown_msgids"
        return msg, None

    def _valid_inside(self, i: int, end: int) -> int | None:
        """Start of the first complete valid frame beginning at a magic in (i, end), or None."""
        buf = self.buf
        j = i + 1
        limit = min(end, len(buf))
        while j < limit:
            b = buf[j]
            if b == _MAGIC_V1 or b == _MAGIC_V2:
                n = self._frame_len(j)
                if n is not None and j + n <= len(buf):
                    msg, cause = self._try_decode(j, n)
                    if msg is not None:
                        return j
            j += 1
        return None

    def _next_magic(self, i: int, end: int) -> int:
        buf = self.buf
        j1 = buf.find(bytes((_MAGIC_V1,)), i, end)
        j2 = buf.find(bytes((_MAGIC_V2,)), i, end)
        cands = [j for j in (j1, j2) if j >= 0]
        return min(cands) if cands else end

    def feed(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Append ``data``; return the valid messages completed by it, in order."""
        c = self.counters
        buf = self.buf
        buf += data
        out = []
        i = 0
        while True:
            j = self._next_magic(i, len(buf))
            c["garbage_bytes"] += j - max(i, min(j, self._bad_until))  # not a counted span
            i = j
            n = self._frame_len(i)
            if n is None:
                break  # no magic left, or a header too short to size: wait for more bytes
            if i + n > len(buf):
                # Incomplete candidate: a complete valid frame inside it proves it truncated.
                inside = self._valid_inside(i, i + n)
                if inside is None:
                    break  # wait for more bytes
                self._count_failure("truncated_frames", i, inside)
                i = inside
                continue
            msg, cause = self._try_decode(i, n)
            if msg is not None:
                c["frames_ok"] += 1
                out.append(msg)
                i += n
                continue
            inside = self._valid_inside(i, i + n)
            if inside is not None:
                self._count_failure("truncated_frames", i, inside)
                i = inside
                continue
            assert cause is not None  # _try_decode gives a message or a cause, never neither
            self._count_failure(cause, i, i + n)
            i = self._next_magic(i + 1, i + n)
        del buf[:i]
        self._bad_until = max(0, self._bad_until - i)
        return out

    def _count_failure(self, cause: str, start: int, end: int) -> None:
        """Count one failed candidate, unless it starts inside an already counted one."""
        if start < self._bad_until:
            self.counters["garbage_bytes"] += 1  # its magic byte: part of a frame already counted
        else:
            self.counters[cause] += 1
        self._bad_until = max(self._bad_until, end)


def thrust_body_x(frame: bytes) -> float | None:
    """thrust_body[0] of a SET_ATTITUDE_TARGET frame (MAVLink 2 extension field), or None.

    Read from the raw frame because pymavlink releases before the field drop it. MAVLink 2
    truncates trailing zero bytes, so a short extension means zeros; a MAVLink 1 frame, or a
    v2 frame that ends at the base payload, has no extension (None).
    """
    thrust_body = _thrust_body(frame)
    return None if thrust_body is None else thrust_body[0]


def _thrust_body(frame: bytes) -> tuple[float, float, float] | None:
    """The whole thrust_body of a SET_ATTITUDE_TARGET frame, or None (:func:`thrust_body_x`)."""
    frame = bytes(frame)
    if len(frame) < _HEADER_V1 + 2 or frame[0] != _MAGIC_V2:
        return None
    sig = _SIGNATURE_LEN if frame[2] & mavlink.MAVLINK_IFLAG_SIGNED else 0
    payload = frame[_HEADER_V2 : len(frame) - 2 - sig]
    if len(payload) <= _SET_ATTITUDE_TARGET_BASE_LEN:
        return None
    ext = payload[_SET_ATTITUDE_TARGET_BASE_LEN : _SET_ATTITUDE_TARGET_BASE_LEN + 12].ljust(12, b"\x00")
    return struct.unpack("<3f", ext)
