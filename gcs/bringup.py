"""Bring-up of real (or SITL) ArduPlane vehicles before the formation: a stated state machine.

Per vehicle, the states and what moves it on (every wait is re-asked every ``retry_s``)::

    HEARD      waiting for the autopilot's HEARTBEAT (sysid, compid 1)
      | heartbeat     -> ask the streams (SET_MESSAGE_INTERVAL): GLOBAL_POSITION_INT at the
      v                  guidance rate, GPS_RAW_INT, EKF_STATUS_REPORT and SYS_STATUS at 1 Hz,
    NAV                  SIM_STATE at ``simstate_rate_hz`` when asked (the SITL truth channel);
      |                  and PARAM_SET each of ``param_sets`` until its PARAM_VALUE echoes it
      | GPS fix >= 3D, EKF attitude + horizontal velocity + absolute position (horizontal and
      | vertical) flags, pre-arm checks healthy (SYS_STATUS), a GLOBAL_POSITION_INT seen,
      | every parameter set
      v
      +-- takeoff=False: LOITER_WAIT (armed, in LOITER / GUIDED / CIRCLE / AUTO, at least
      |                   ``min_alt_m`` above home: brought up by the user) -> READY
      +-- takeoff=True:  TAKEOFF_MODE (DO_SET_MODE TAKEOFF until the heartbeat says so)
                         -> ARM (COMPONENT_ARM_DISARM until armed)
                         -> CLIMB (until ``takeoff_alt_m`` less ``alt_tolerance_m``)
                         -> HOLD (DO_SET_MODE GUIDED, then MAV_CMD_DO_REPOSITION to the
                            vehicle's hold point; until within ``hold_radius_m`` and
                            ``alt_tolerance_m`` of it; or, with ``course_deg``, to a point
                            far along the course, until its ground course is on the
                            course: the fleet lined up) -> READY

The fleet is engaged together: :attr:`Bringup.ready` is true once every vehicle is READY (and
stays so: a READY vehicle is never demoted). The caller then starts the formation, whose time 0
and centre are the engagement's (``engagement``: the centroid of the vehicles' latest
positions), never a vehicle's boot.

A station never arms an aircraft unless told: ``takeoff`` is False by default and the
TAKEOFF/ARM states are then unreachable (:meth:`Bringup.commands` never emits an arm command).

Sans-IO: messages are handed in as pymavlink messages with the station time; the commands
come out as pymavlink messages for the caller to encode and write.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

# ArduPlane's custom modes (ArduPlane/mode.h, enum Mode::Number)
PLANE_MODE_CIRCLE = 1
PLANE_MODE_AUTO = 10
PLANE_MODE_LOITER = 12
PLANE_MODE_TAKEOFF = 13
PLANE_MODE_GUIDED = 15
ENGAGEABLE_MODES = (PLANE_MODE_CIRCLE, PLANE_MODE_AUTO, PLANE_MODE_LOITER, PLANE_MODE_GUIDED)
# EKF_STATUS_REPORT flags needed before takeoff (EKF_STATUS_FLAGS)
EKF_NEEDED = (
    mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_POS_HORIZ_ABS | mavlink.EKF_POS_VERT_ABS
)
PREARM_BIT = mavlink.MAV_SYS_STATUS_PREARM_CHECK


class State(enum.Enum):
    HEARD = "waiting for heartbeat"
    NAV = "waiting for GPS and EKF"
    LOITER_WAIT = "waiting for the user's loiter"
    TAKEOFF_MODE = "setting TAKEOFF"
    ARM = "arming"
    CLIMB = "climbing"
    HOLD = "flying to the hold point"
    READY = "ready"


@dataclass(frozen=True)
class BringupParams:
    takeoff: bool = False  # arm and take off (--takeoff); never by default
    guidance_rate_hz: float = 10.0  # GLOBAL_POSITION_INT rate asked for
    # ask for SIM_STATE too: SITL's true state (position, altitude, velocity, attitude); its
    # SIMSTATE has no altitude, so the 3-D truth is SIM_STATE's
    simstate: bool = False
    # its rate, whatever the guidance's: at the radio fleet's 0.5 Hz the truth monitor compared
    # samples up to 2 s apart and missed a crossing of the safety distance (3.48 m seen, below
    # 2.04 m between samples); the truth goes over a side channel, off the air
    simstate_rate_hz: float = 10.0
    takeoff_alt_m: float = 60.0  # TKOFF_ALT the SITL is given (above home)
    alt_tolerance_m: float = 8.0  # assumed: TECS settles within this of its target
    hold_radius_m: float = 150.0  # assumed: the loiter circle (WP_LOITER_RAD 60 m) and its approach
    min_alt_m: float = 20.0  # without takeoff: a vehicle this far above home is flying
    retry_s: float = 2.0  # a command not yet answered is sent again this often
    # None: hold by loitering at the hold point. A course (deg): line up instead, each vehicle
    # sent to a point ``line_up_m`` past its hold point along the course, READY once its
    # ground course is within ``course_tolerance_deg`` of it (at the hold altitude): engaged
    # from a loiter, a plane heading away runs a long tail chase of a centre moving at cruise
    course_deg: float | None = None
    line_up_m: float = 5000.0
    course_tolerance_deg: float = 15.0
    line_up_min_s: float = 8.0  # assumed: the turn onto the course and the roll's settling
    # parameters to set in NAV: (names, value), the names one parameter's across releases (the
    # first that echoes counts: ArduPilot answers a PARAM_SET of a name it has, and ignores one
    # it has not), e.g. (("SR0_POSITION", "MAV1_POSITION"), 0.0)
    param_sets: tuple[tuple[tuple[str, ...], float], ...] = ()


@dataclass
class VehicleBringup:
    """One vehicle's progress (the module docstring's machine)."""

    name: str
    sysid: int
    hold_lla: tuple[float, float, float] | None = None  # lat, lon, alt MSL of its hold point
    state: State = State.HEARD
    since_s: float = 0.0
    custom_mode: int | None = None
    armed: bool = False
    fix_type: int = 0
    ekf_flags: int = 0
    prearm_ok: bool | None = None  # None: no SYS_STATUS yet
    lla: tuple[float, float, float] | None = None  # latest GLOBAL_POSITION_INT (MSL)
    relative_alt_m: float = 0.0
    vel_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    last_sent_s: float = -math.inf
    history: list[tuple[float, str]] = field(default_factory=list)  # (time, state) entered
    params_set: set[int] = field(default_factory=set)  # indices of BringupParams.param_sets echoed

    def enter(self, state: State, now_s: float) -> None:
        self.state, self.since_s, self.last_sent_s = state, now_s, -math.inf
        self.history.append((now_s, state.name))


def _distance_m(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float]:
    """(horizontal, vertical) distance of two (lat, lon, alt) points (equirectangular: small fields)."""
    r = 6_378_137.0
    dn = math.radians(b[0] - a[0]) * r
    de = math.radians(b[1] - a[1]) * r * math.cos(math.radians(0.5 * (a[0] + b[0])))
    return math.hypot(dn, de), abs(b[2] - a[2])


class Bringup:
    """The fleet's bring-up: feed it messages (:meth:`on_message`), ask it for commands."""

    def __init__(self, vehicles: list[VehicleBringup], params: BringupParams, mav: mavlink.MAVLink) -> None:
        self.vehicles = {v.sysid: v for v in vehicles}
        self.params = params
        self.mav = mav  # the station's encoder (its sysid / compid): messages are built with it
        if params.takeoff and any(v.hold_lla is None for v in vehicles):
            raise ValueError("takeoff needs every vehicle's hold point")

    @property
    def ready(self) -> bool:
        return all(v.state is State.READY for v in self.vehicles.values())

    def states(self) -> dict[str, str]:
        return {v.name: v.state.name for v in self.vehicles.values()}

    # -- messages in -------------------------------------------------------------------------
    def on_message(self, msg, now_s: float) -> None:
        v = self.vehicles.get(msg.get_srcSystem())
        if v is None or msg.get_srcComponent() != 1:
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                return
            v.custom_mode = int(msg.custom_mode)
            v.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if v.state is State.HEARD:
                v.enter(State.NAV, now_s)
        elif kind == "GPS_RAW_INT":
            v.fix_type = int(msg.fix_type)
        elif kind == "EKF_STATUS_REPORT":
            v.ekf_flags = int(msg.flags)
        elif kind == "SYS_STATUS":
            if msg.onboard_control_sensors_present & PREARM_BIT:
                v.prearm_ok = bool(msg.onboard_control_sensors_health & PREARM_BIT)
        elif kind == "PARAM_VALUE":
            pid = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id
            for k, (names, value) in enumerate(self.params.param_sets):
                if pid in names and math.isclose(float(msg.param_value), value, abs_tol=1e-6):
                    v.params_set.add(k)
        elif kind == "GLOBAL_POSITION_INT":
            v.lla = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
            v.relative_alt_m = msg.relative_alt * 1e-3
            v.vel_ned_mps = (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
        self._advance(v, now_s)

    def _nav_ok(self, v: VehicleBringup) -> bool:
        return (
            v.fix_type >= 3
            and (v.ekf_flags & EKF_NEEDED) == EKF_NEEDED
            and not (v.ekf_flags & mavlink.EKF_UNINITIALIZED)
            and v.prearm_ok is not False
            and v.lla is not None
            and len(v.params_set) == len(self.params.param_sets)
        )

    def _advance(self, v: VehicleBringup, now_s: float) -> None:
        p = self.params
        s = v.state
        if s is State.NAV and self._nav_ok(v):
            v.enter(State.TAKEOFF_MODE if p.takeoff else State.LOITER_WAIT, now_s)
        elif s is State.LOITER_WAIT:
            if v.armed and v.custom_mode in ENGAGEABLE_MODES and v.relative_alt_m >= p.min_alt_m:
                v.enter(State.READY, now_s)
        elif s is State.TAKEOFF_MODE and v.custom_mode == PLANE_MODE_TAKEOFF:
            v.enter(State.ARM, now_s)
        elif s is State.ARM and v.armed:
            v.enter(State.CLIMB, now_s)
        elif s is State.CLIMB and v.relative_alt_m >= p.takeoff_alt_m - p.alt_tolerance_m:
            v.enter(State.HOLD, now_s)
        elif s is State.HOLD and v.custom_mode == PLANE_MODE_GUIDED and v.lla is not None:
            horiz, vert = _distance_m(v.lla, v.hold_lla)
            if p.course_deg is None:
                if horiz <= p.hold_radius_m and vert <= p.alt_tolerance_m:
                    v.enter(State.READY, now_s)
            elif vert <= p.alt_tolerance_m and now_s - v.since_s >= p.line_up_min_s:
                vn, ve, _ = v.vel_ned_mps
                err = (math.degrees(math.atan2(ve, vn)) - p.course_deg + 180.0) % 360.0 - 180.0
                if math.hypot(vn, ve) > 1.0 and abs(err) <= p.course_tolerance_deg:
                    v.enter(State.READY, now_s)

    # -- commands out ------------------------------------------------------------------------
    def commands(self, now_s: float) -> dict[int, list]:
        """sysid -> the messages due now (each state's request, re-sent every ``retry_s``)."""
        out: dict[int, list] = {}
        for v in self.vehicles.values():
            if v.state is State.READY or now_s - v.last_sent_s < self.params.retry_s:
                continue
            msgs = self._due(v)
            if msgs:
                v.last_sent_s = now_s
                out[v.sysid] = msgs
        return out

    def _command(self, v: VehicleBringup, command: int, *params: float):
        p = (list(params) + [0.0] * 7)[:7]
        return self.mav.command_long_encode(v.sysid, 1, command, 0, *p)

    def _interval(self, v: VehicleBringup, msg_id: int, rate_hz: float):
        return self._command(v, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)

    def _mode(self, v: VehicleBringup, mode: int):
        return self._command(v, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def _due(self, v: VehicleBringup) -> list:
        p = self.params
        s = v.state
        if s is State.HEARD:
            return []  # nothing to ask before the autopilot is heard
        if s is State.NAV or (s is State.LOITER_WAIT and v.lla is None):
            msgs = [
                self._interval(v, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, p.guidance_rate_hz),
                self._interval(v, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
                self._interval(v, mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1.0),
                self._interval(v, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
            ]
            if p.simstate:
                msgs.append(self._interval(v, mavlink.MAVLINK_MSG_ID_SIM_STATE, p.simstate_rate_hz))
            for k, (names, value) in enumerate(p.param_sets):
                if k not in v.params_set:
                    msgs += [
                        self.mav.param_set_encode(
                            v.sysid, 1, name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32
                        )
                        for name in names
                    ]
            return msgs
        if s is State.TAKEOFF_MODE:
            return [self._mode(v, PLANE_MODE_TAKEOFF)]
        if s is State.ARM:
            assert p.takeoff, "arming is reachable only with takeoff"
            return [self._command(v, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)]
        if s is State.HOLD:
            if v.custom_mode != PLANE_MODE_GUIDED:
                return [self._mode(v, PLANE_MODE_GUIDED)]
            lat, lon, alt = v.hold_lla
            if p.course_deg is not None:  # the line-up point, far along the course
                c = math.radians(p.course_deg)
                lat += math.degrees(p.line_up_m * math.cos(c) / 6_378_137.0)
                lon += math.degrees(p.line_up_m * math.sin(c) / (6_378_137.0 * math.cos(math.radians(lat))))
            return [
                self.mav.command_int_encode(
                    v.sysid,
                    1,
                    mavlink.MAV_FRAME_GLOBAL,
                    mavlink.MAV_CMD_DO_REPOSITION,
                    0,
                    0,
                    -1.0,  # speed: unchanged
                    mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                    0.0,  # loiter radius: the vehicle's own
                    math.nan,
                    round(lat * 1e7),
                    round(lon * 1e7),
                    float(alt),
                )
            ]
        return []

    # -- the engagement ------------------------------------------------------------------------
    def engagement(self) -> list[tuple[float, float, float]]:
        """Every vehicle's latest (lat, lon, alt MSL), in the order given (for the centroid)."""
        return [v.lla for v in self.vehicles.values()]
