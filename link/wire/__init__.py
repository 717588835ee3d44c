"""The wire contract: which MAVLink messages cross the link and what every field means.

Both sides import this package: the vehicle (``firmware_model/firmware/endpoint.py``) and the ground
station (``gcs/``). Nothing else in the project defines a MAVLink scaling, a mode number or the
``thrust`` <-> airspeed mapping. It owns no state beyond the frame parser's buffer.

Its modules, by concern: ``identity`` (ids, mode numbers, type_mask bits), ``units`` (scaling,
attitude, geodetic), ``profiles`` (command profiles), ``position`` (GLOBAL_POSITION_INT),
``setpoint`` (SET_ATTITUDE_TARGET), ``formation`` (the formation change of onboard guidance), ``heartbeat``, ``frames`` (the frame parser) and ``codec``
(the per-codec version and signing); every public name is re-exported here.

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
                                USER_1..3 (31010-31012): one formation change for a vehicle
                                that evaluates the field itself (onboard guidance; each part
                                acknowledged): :class:`FormationChange`, ``formation.py``.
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
    3 s (a fixed 3000 ms in ArduPlane 4.6 and 4.7-dev: there is no GUIDED_TIMEOUT parameter;
    measured on 4.6.2 SITL, wings left level 3.08 s after the last setpoint) becomes
    ``nav_roll_cd``, clamped to
    +-``roll_limit_cd``; a forced pitch becomes ``nav_pitch_cd`` within the pitch limits; a
    forced throttle is output directly (only when ``THR_CRUISE`` > 1), else TECS
    (``calc_throttle``) flies the airspeed target. The forced *yaw* is **the rudder**:
    ``ArduPlane/Attitude.cpp`` ``Plane::calc_nav_yaw_coordinated`` outputs
    ``forced_rpy_cd.z`` (the quaternion's yaw in centidegrees) as the rudder demand for 3 s,
    in place of the yaw damper. Its selection bit cannot turn it off while the attitude bit is
    clear (``mask & 0b10000100`` is then true), so the neutral rudder is a quaternion whose
    yaw is 0: :func:`gcs.ground_setpoints.ardupilot_setpoint` sends roll and pitch with yaw 0
    (a heading there held full rudder: a plane so commanded skidded 103 deg in 8 s).
  * ``GCS_MAVLINK_Plane::handle_command_DO_CHANGE_SPEED`` and ``Plane::do_change_speed``
    (``ArduPlane/commands_logic.cpp``): refused (MAV_RESULT_FAILED) outside GUIDED / AUTO;
    speed type 0 sets the airspeed target (``new_airspeed_cm``) when within ARSPD_FBW_MIN..MAX
    (-2: back to the default), announcing "Set airspeed N m/s" in a STATUSTEXT; a throttle
    param3 in 0 < % <= 100 sets THR_CRUISE.

- ``"ardupilot-course"``: ArduPlane holds the course itself. Per guidance update the ground
  sends no SET_ATTITUDE_TARGET but a COMMAND_INT MAV_CMD_GUIDED_CHANGE_HEADING (43002): param1
  HEADING_TYPE_COURSE_OVER_GROUND, param2 the course psi of Eq. 5 in [0, 360) deg, param3 the
  lateral acceleration limit g tan(phi_max). ``GCS_MAVLINK_Plane::handle_command_int_guided_slew_commands``
  (ArduPlane 4.1+, COMMAND_INT only, only in GUIDED) stores it, and ``ModeGuided::update``
  banks by the ``GUIDED_`` PID on the course error at the autopilot's loop rate, the bank
  limited to atan(param3 / g), for as long as no forced roll (a SET_ATTITUDE_TARGET younger
  than 3 s) overrides it. So the heading loop is closed on board, not through the link: what
  a slow radio needs. There is no timeout: a plane that stops hearing the ground keeps its
  course until ArduPlane's own GCS failsafe (FS_GCS_ENABL, off by default) acts. The airspeed
  goes by DO_CHANGE_SPEED as under "ardupilot". Only a real ArduPlane flies it: the fleet file
  refuses it for emulated vehicles.

  So under "ardupilot" the ground sends roll and pitch in ``q`` (yaw 0: neutral rudder),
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

from pymavlink.dialects.v20 import common as mavlink

from link.wire.codec import WireCodec, signing_verdict
from link.wire.formation import FORMATION_COMMANDS, FormationChange, FormationParts
from link.wire.frames import PARSER_COUNTERS, FrameParser, holds_valid_frame, thrust_body_x
from link.wire.heartbeat import VehicleStatus, decode_heartbeat, heartbeat_fields
from link.wire.identity import (
    BASE_MODE_ALWAYS,
    CUSTOM_MODE_CRUISE,
    CUSTOM_MODE_GUIDED,
    CUSTOM_MODE_LOITER,
    CUSTOM_MODE_RTL,
    GCS_COMPID,
    GCS_SYSID,
    MODE_NAMES,
    SYSID_MAX,
    SYSID_MIN,
    TYPEMASK_ATTITUDE_IGNORE,
    TYPEMASK_BODY_PITCH_RATE_IGNORE,
    TYPEMASK_BODY_RATES_IGNORE,
    TYPEMASK_BODY_ROLL_RATE_IGNORE,
    TYPEMASK_BODY_YAW_RATE_IGNORE,
    TYPEMASK_THROTTLE_IGNORE,
    TYPEMASK_THRUST_BODY_SET,
    VEHICLE_AUTOPILOT,
    VEHICLE_COMPID,
    VEHICLE_MAV_TYPE,
)
from link.wire.position import HDG_UNKNOWN, GlobalPosition
from link.wire.profiles import (
    ARDUPLANE_ONLY_PROFILES,
    COMMAND_PROFILES,
    GUIDED_HEADING_P_DEG_PER_RAD,
    GUIDED_TIMEOUT_S,
    SPEED_DEFAULT,
    SPEED_TYPE_AIRSPEED,
    TYPEMASK_ARDUPILOT,
    TYPEMASK_ARDUPILOT_ROLL,
    ArdupilotAxes,
    ardupilot_axes,
    change_speed_params,
    decode_change_speed,
    thrust_to_throttle,
)
from link.wire.setpoint import Setpoint
from link.wire.units import (
    AIRSPEED_MAX_MPS,
    AIRSPEED_MIN_MPS,
    AIRSPEED_TRIM_MPS,
    THRUST_AT_TRIM,
    airspeed_to_thrust,
    boot_ms,
    euler_to_quaternion,
    geodetic_to_ned,
    ned_to_geodetic,
    quaternion_to_euler,
    thrust_to_airspeed,
)

__all__ = [
    "mavlink",
    "FORMATION_COMMANDS",
    "FormationChange",
    "FormationParts",
    "signing_verdict",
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
    "ARDUPLANE_ONLY_PROFILES",
    "GUIDED_HEADING_P_DEG_PER_RAD",
    "GUIDED_TIMEOUT_S",
    "TYPEMASK_ARDUPILOT",
    "TYPEMASK_ARDUPILOT_ROLL",
    "SPEED_TYPE_AIRSPEED",
    "SPEED_DEFAULT",
    "ArdupilotAxes",
    "ardupilot_axes",
    "thrust_to_throttle",
    "change_speed_params",
    "decode_change_speed",
    "SYSID_MIN",
    "SYSID_MAX",
    "BASE_MODE_ALWAYS",
    "HDG_UNKNOWN",
    "holds_valid_frame",
]
