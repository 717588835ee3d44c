"""The firmware's parameters: the MAVLink parameter protocol's table, sans-IO.

Every entry is a real tunable of the emulated SH7145F firmware: its getter reads and its setter
writes the live state of one vehicle (its endpoint, its command shaper's per-vehicle limits,
its fleet), so a PARAM_SET changes what the vehicle does from the next loop tick on. Names are
ArduPlane's where ArduPlane has one, so ground software that knows ArduPlane (MAVProxy, QGC,
Mission Planner, MAVSDK) shows them with its own help text; where the meaning differs the
entry says so. Read-only entries say why they cannot change at run time.

The endpoint's parameter service (``mavlink/parameters.py``) serves the table: PARAM_REQUEST_LIST,
PARAM_REQUEST_READ (by name or index) and PARAM_SET, answered with PARAM_VALUE. Values go on the wire as float32 cast from
the value (ArduPilot's convention, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST), with the type
of the entry. A refused PARAM_SET (read-only, out of range, not an integer for an integer
entry, a wrong type, NaN) is answered, as ArduPilot does, with a PARAM_VALUE carrying the
current value, plus a STATUSTEXT saying why; an unknown name gets no PARAM_VALUE (ArduPilot
sends nothing) but a STATUSTEXT.

=================== ====== ====== ================ =============================================
name                type   units  range            what it is (default)
=================== ====== ====== ================ =============================================
FS_LONG_TIMEOUT     REAL32 s      0.1..300         command-loss failsafe: GUIDED with no valid
                                                   setpoint this long (EndpointParams, 2 s;
                                                   ArduPlane: 5 s of RC/GCS loss)
FS_LONG_ACTN        INT8          0..2             its action: 0 continue = wings level, last
                                                   heading, AIRSPEED_CRUISE, resumes on the next
                                                   setpoint (ArduPlane's 0 continues GUIDED);
                                                   1 RTL (as ArduPlane); 2 LOITER where it
                                                   engaged (ArduPlane's 2 is Glide, which this
                                                   vehicle, with no engine cut, lacks). Default 0
SCHED_LOOP_RATE     INT16  Hz     read-only        autopilot loop rate (VehicleParams, 100 Hz):
                                                   the servo is designed for this period
                                                   (servo_design.py); ArduPilot too needs a reboot
SR0_POSITION        REAL32 Hz     -1..50           GLOBAL_POSITION_INT rate; 0 = one per new GPS
                                                   fix (this firmware's default; ArduPilot's 0 is
                                                   off), -1 = off (SET_MESSAGE_INTERVAL -1)
SR0_EXTRA1          REAL32 Hz     0..50            ATTITUDE rate, 0 = off (default 0)
SR0_EXT_STAT        REAL32 Hz     0..50            SYS_STATUS rate, 0 = off (default 1)
AIRSPEED_MIN        REAL32 m/s    9..12.5          the shaper's speed floor (ShaperParams.U_min_mps)
AIRSPEED_MAX        REAL32 m/s    12.5..17         the shaper's speed ceiling (U_max_mps); the
                                                   wire's thrust 0..1 still maps to 9..17 m/s
AIRSPEED_CRUISE     REAL32 m/s    MIN..MAX         the speed flown in LOITER, RTL and the
                                                   wings-level failsafe (default trim, 12.5 m/s,
                                                   Table 1 U0; the airframe's trim is fixed, this
                                                   is the autonomous modes' target)
ROLL_LIMIT_DEG      REAL32 deg    5..60            bank limit (ShaperParams.phi_max_deg, 30)
PTCH_LIM_MAX_DEG    REAL32 deg    1..45            total-pitch ceiling (pitch_max_deg, 15)
PTCH_LIM_MIN_DEG    REAL32 deg    -45..-1          total-pitch floor (-pitch_max_deg, -15)
RLL_RATE_MAX        REAL32 deg/s  1..20            roll-rate limit (roll_rate_dps, 15; full
                                                   aileron holds only 21.6 deg/s)
GPS_RATE_MS         INT16  ms     read-only        EB-85A fix interval (200 ms, paper Table 6):
                                                   the fleet's fixes share one epoch grid (gps.py)
WP_LOITER_RAD       INT16  m      +-30..+-1000     LOITER / RTL circle radius, + clockwise
                                                   (ArduPlane's default and sign, 60 m)
ARMING_CHECK        INT32         0..1             1: SYS_STATUS reports the pre-arm check
                                                   (healthy when every sensor present is, e.g. a
                                                   GPS fix); 0: not reported. The vehicle is
                                                   armed from the first tick, so nothing is ever
                                                   refused by it (ArduPlane: bitmask, 1 = all)
=================== ====== ====== ================ =============================================
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from firmware_model.firmware.loiter import LOITER_RADIUS_MIN_M
from link.wire import mavlink

PARAM_ID_LEN = 16  # MAVLink param_id: 16 chars, NUL-padded when shorter

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
INTEGER_TYPES = frozenset(
    {
        mavlink.MAV_PARAM_TYPE_UINT8,
        INT8,
        mavlink.MAV_PARAM_TYPE_UINT16,
        INT16,
        mavlink.MAV_PARAM_TYPE_UINT32,
        INT32,
    }
)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: how to read and write it on a vehicle's endpoint ``ep``."""

    name: str
    mav_type: int
    units: str
    lo: float
    hi: float
    get: Callable[[object], float]
    set: Callable[[object, float], None] | None  # None: read-only
    why: str  # one line: what it is, or why it is read-only
    check: Callable[[object, float], str | None] | None = None  # a cross-check: None, or why not

    @property
    def read_only(self) -> bool:
        return self.set is None

    def refusal(self, ep, value: float, param_type: int) -> str | None:
        """Why ``value`` (sent with ``param_type``) cannot be set on ``ep``, or None; short, for
        a STATUSTEXT (50 characters) that names the parameter first."""
        if self.read_only:
            return "read-only"
        if param_type not in (self.mav_type, REAL32):  # REAL32: tools that send every value as float
            return f"type {param_type}, not {self.mav_type}"
        if not math.isfinite(value):
            return "not a number"
        if self.mav_type in INTEGER_TYPES and value != round(value):
            return "not an integer"
        if not self.lo <= value <= self.hi:
            return f"range {self.lo:g}..{self.hi:g}"
        return None if self.check is None else self.check(ep, value)


# -- accessors of the vehicle objects (ep: firmware_model.firmware.endpoint.VehicleEndpoint) -----------------
def _shaper(ep):
    return ep.batch.shaper


def _shaper_get(attr: str, scale: Callable[[float], float] = float):
    return lambda ep: scale(float(getattr(_shaper(ep), attr)[ep.index]))


def _shaper_set(attr: str, scale: Callable[[float], float] = float):
    def setter(ep, value: float) -> None:
        getattr(_shaper(ep), attr)[ep.index] = scale(value)

    return setter


def _set_fs_timeout(ep, value: float) -> None:
    ep.failsafe_timeout_s = float(value)


def _set_fs_action(ep, value: float) -> None:
    ep.failsafe_action = int(value)


def _set_cruise(ep, value: float) -> None:
    ep.cruise_speed_mps = float(value)


def _set_loiter_radius(ep, value: float) -> None:
    ep.loiter_radius_m = float(value)


def _set_arming_check(ep, value: float) -> None:
    ep.arming_check = int(value)


def _check_speed_min(ep, value: float) -> str | None:
    if value > ep.cruise_speed_mps:
        return f"above AIRSPEED_CRUISE {ep.cruise_speed_mps:g}"
    return None


def _check_speed_max(ep, value: float) -> str | None:
    if value < ep.cruise_speed_mps:
        return f"below AIRSPEED_CRUISE {ep.cruise_speed_mps:g}"
    return None


def _check_cruise(ep, value: float) -> str | None:
    s = _shaper(ep)
    lo, hi = float(s.U_min[ep.index]), float(s.U_max[ep.index])
    if not lo <= value <= hi:
        return f"outside MIN..MAX {lo:g}..{hi:g}"
    return None


def _check_radius(ep, value: float) -> str | None:
    if abs(value) < LOITER_RADIUS_MIN_M:
        return f"|R| below {LOITER_RADIUS_MIN_M:g}"
    return None


#: The table, in index order (PARAM_VALUE.param_index).
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "FS_LONG_TIMEOUT",
        REAL32,
        "s",
        0.1,
        300.0,
        lambda ep: ep.failsafe_timeout_s,
        _set_fs_timeout,
        "command-loss failsafe timeout in GUIDED",
    ),
    ParamSpec(
        "FS_LONG_ACTN",
        INT8,
        "",
        0,
        2,
        lambda ep: ep.failsafe_action,
        _set_fs_action,
        "failsafe action: 0 wings level (continue), 1 RTL, 2 LOITER",
    ),
    ParamSpec(
        "SCHED_LOOP_RATE",
        INT16,
        "Hz",
        0,
        2000,
        lambda ep: ep.batch.params.loop_rate_hz,
        None,
        "the servo is designed for the loop period; set at start (--loop-rate)",
    ),
    ParamSpec(
        "SR0_POSITION",
        REAL32,
        "Hz",
        -1.0,
        50.0,
        lambda ep: ep.stream_rate_hz("position"),
        lambda ep, v: ep.set_stream_rate_hz("position", v),
        "GLOBAL_POSITION_INT rate; 0 one per GPS fix, -1 off",
    ),
    ParamSpec(
        "SR0_EXTRA1",
        REAL32,
        "Hz",
        0.0,
        50.0,
        lambda ep: ep.stream_rate_hz("attitude"),
        lambda ep, v: ep.set_stream_rate_hz("attitude", v),
        "ATTITUDE rate, 0 off",
    ),
    ParamSpec(
        "SR0_EXT_STAT",
        REAL32,
        "Hz",
        0.0,
        50.0,
        lambda ep: ep.stream_rate_hz("sys_status"),
        lambda ep, v: ep.set_stream_rate_hz("sys_status", v),
        "SYS_STATUS rate, 0 off",
    ),
    ParamSpec(
        "AIRSPEED_MIN",
        REAL32,
        "m/s",
        9.0,
        12.5,
        _shaper_get("U_min"),
        _shaper_set("U_min"),
        "the command shaper's speed floor",
        _check_speed_min,
    ),
    ParamSpec(
        "AIRSPEED_MAX",
        REAL32,
        "m/s",
        12.5,
        17.0,
        _shaper_get("U_max"),
        _shaper_set("U_max"),
        "the command shaper's speed ceiling",
        _check_speed_max,
    ),
    ParamSpec(
        "AIRSPEED_CRUISE",
        REAL32,
        "m/s",
        9.0,
        17.0,
        lambda ep: ep.cruise_speed_mps,
        _set_cruise,
        "speed of LOITER, RTL and the wings-level failsafe",
        _check_cruise,
    ),
    ParamSpec(
        "ROLL_LIMIT_DEG",
        REAL32,
        "deg",
        5.0,
        60.0,
        _shaper_get("phi_max", math.degrees),
        _shaper_set("phi_max", math.radians),
        "bank limit of the command shaper",
    ),
    ParamSpec(
        "PTCH_LIM_MAX_DEG",
        REAL32,
        "deg",
        1.0,
        45.0,
        _shaper_get("pitch_max", math.degrees),
        _shaper_set("pitch_max", math.radians),
        "total-pitch ceiling of the command shaper",
    ),
    ParamSpec(
        "PTCH_LIM_MIN_DEG",
        REAL32,
        "deg",
        -45.0,
        -1.0,
        _shaper_get("pitch_min", math.degrees),
        _shaper_set("pitch_min", math.radians),
        "total-pitch floor of the command shaper",
    ),
    ParamSpec(
        "RLL_RATE_MAX",
        REAL32,
        "deg/s",
        1.0,
        20.0,
        _shaper_get("roll_rate", math.degrees),
        _shaper_set("roll_rate", math.radians),
        "roll-rate limit of the command shaper",
    ),
    ParamSpec(
        "GPS_RATE_MS",
        INT16,
        "ms",
        0,
        10000,
        lambda ep: round(1000.0 / ep.batch.params.gps_rate_hz),
        None,
        "the fleet's GPS fixes share one epoch grid; set at start (VehicleParams.gps_rate_hz)",
    ),
    ParamSpec(
        "WP_LOITER_RAD",
        INT16,
        "m",
        -1000,
        1000,
        lambda ep: ep.loiter_radius_m,
        _set_loiter_radius,
        "LOITER / RTL radius, + clockwise",
        _check_radius,
    ),
    ParamSpec(
        "ARMING_CHECK",
        INT32,
        "",
        0,
        1,
        lambda ep: ep.arming_check,
        _set_arming_check,
        "1: SYS_STATUS reports the pre-arm check; 0: not",
    ),
)

BY_NAME: dict[str, int] = {p.name: i for i, p in enumerate(PARAMS)}

assert all(len(p.name) <= PARAM_ID_LEN for p in PARAMS)
assert len(BY_NAME) == len(PARAMS)


def param_name(raw) -> str:
    """A PARAM_* message's ``param_id`` as text (pymavlink gives str or bytes, NUL-padded)."""
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]
