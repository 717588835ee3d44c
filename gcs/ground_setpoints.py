"""The ground station's setpoints: one SET_ATTITUDE_TARGET per vehicle and guidance update, per
command profile (``link/wire/``, "Command profiles"; ``StationVehicle.command_profile``).

- profile "paper" (:func:`paper_setpoint`): ``target_system`` = the vehicle's sysid, compid 1,
  ``type_mask`` = body rates ignored (7, as MAVSDK), ``q`` from (phi, theta, psi) by
  ``wire.euler_to_quaternion``, ``thrust`` = ``wire.airspeed_to_thrust(U)`` (Eq. 4's U);
- profile "ardupilot" (:func:`ardupilot_setpoint`): ``type_mask`` = ``wire.TYPEMASK_ARDUPILOT``
  (body rates and throttle ignored: ArduPlane flies roll and pitch, TECS the throttle), yaw 0
  (ArduPlane reads the yaw as its rudder: 0 is neutral),
  ``thrust`` 0, and, in the same write, COMMAND_LONG MAV_CMD_DO_CHANGE_SPEED
  (``wire.change_speed_params(U)``) when ``gcs/speed_command.py`` says it is due (U moved by
  more than ``[guidance] speed_deadband_mps``, or the last is unacknowledged; at most once per
  ``speed_interval_s``);
- profile "ardupilot-course" (:func:`ardupilot_course_command`): no SET_ATTITUDE_TARGET but a
  COMMAND_INT MAV_CMD_GUIDED_CHANGE_HEADING with Eq. 5's course, ArduPlane holding it on board
  (``link/wire/`` "Command profiles"), and DO_CHANGE_SPEED as under "ardupilot".

Setpoints go to every vehicle of the step, guided or not yet (PX4 wants the stream before the
switch; ArduPlane and the emulated firmware refuse them until GUIDED), except with the slotted
schedule (``GroundParams.slotted``), where only engaged vehicles get them. The ground radio's
RADIO_STATUS ``txbuf`` holds whole bursts back (``gcs/stream_slowdown.py``), never for longer
than ``GroundParams.backoff_gap_max_s``. Sans-IO: ``now_s`` is given.
"""

from __future__ import annotations

import math

from gcs.ground_params import GroundParams
from gcs.ground_vehicle import VehicleLink
from gcs.speed_command import SpeedCommands
from gcs.stream_slowdown import StreamSlowdown
from link import wire
from link.units import GRAVITY_MPS2
from link.wire import mavlink


def paper_setpoint(
    mav, sysid: int, now_s: float, phi_rad: float, theta_rad: float, psi_rad: float, U_mps: float
):
    """Profile "paper": the attitude and the airspeed as ``thrust`` (a pymavlink message)."""
    q = wire.euler_to_quaternion(phi_rad, theta_rad, psi_rad)
    thrust = wire.airspeed_to_thrust(U_mps)
    return wire.Setpoint(
        now_s, sysid, wire.VEHICLE_COMPID, wire.TYPEMASK_BODY_RATES_IGNORE, q, thrust=thrust
    ).encode(mav)


def ardupilot_setpoint(
    mav, sysid: int, now_s: float, phi_rad: float, theta_rad: float, psi_rad: float, roll_only: bool = False
):
    """Profile "ardupilot": roll and pitch (throttle ignored; the airspeed goes by DO_CHANGE_SPEED).

    The yaw is sent as 0 whatever ``psi_rad`` is: ArduPlane's GUIDED takes the quaternion's yaw
    as its rudder demand (``Plane::calc_nav_yaw_coordinated``, ``link.wire`` "Command
    profiles"), and no mask bit turns that off, so 0 is the neutral rudder. ``psi_rad`` is kept
    in the signature so both profiles are called alike.

    ``roll_only`` (``[guidance] ardupilot_pitch = false``): ``wire.TYPEMASK_ARDUPILOT_ROLL``, so
    ArduPlane takes the roll alone; its TECS then flies the pitch for the airspeed target and the
    guided altitude. A forced pitch fixes the speed instead: flown on SITL, a plane held at the
    level-flight pitch of 20 m/s made 20.7 m/s over the ground whatever airspeed it was told
    (23.2-23.7 m/s)."""
    del psi_rad
    q = wire.euler_to_quaternion(phi_rad, theta_rad, 0.0)
    mask = wire.TYPEMASK_ARDUPILOT_ROLL if roll_only else wire.TYPEMASK_ARDUPILOT
    return wire.Setpoint(now_s, sysid, wire.VEHICLE_COMPID, mask, q).encode(mav)


def ardupilot_course_command(mav, sysid: int, psi_rad: float, bank_max_rad: float):
    """Profile "ardupilot-course": COMMAND_INT MAV_CMD_GUIDED_CHANGE_HEADING, the course over
    ground psi (deg in [0, 360)) and the lateral acceleration limit g tan(bank_max) (``link.wire``
    "Command profiles"); a pymavlink message."""
    deg = math.degrees(psi_rad) % 360.0
    if deg >= 360.0 - 1e-4:  # a hair below 360 is 360.0 as the wire's float32: ArduPlane refuses it
        deg = 0.0
    accel = GRAVITY_MPS2 * math.tan(bank_max_rad)
    return mav.command_int_encode(
        sysid,
        wire.VEHICLE_COMPID,
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_CMD_GUIDED_CHANGE_HEADING,
        0,
        0,
        float(mavlink.HEADING_TYPE_COURSE_OVER_GROUND),
        deg,
        accel,
        0.0,
        0,
        0,
        0.0,
    )


class CourseCommands:
    """When profile "ardupilot-course" sends a vehicle its course: ArduPlane holds the last one
    it took, so a new one only when the course moved by more than ``deadband_deg`` from the one
    sent, or ``refresh_s`` after it (a command lost on the radio is not acknowledged back to this
    rule: the refresh replaces it). Each costs a COMMAND_INT up and a COMMAND_ACK down, which on
    a shared half-duplex channel contend with everything else (measured through the MU-2 model
    with three SITL planes: 72-76 % of the channel and 160-220 collisions in 240 s with a
    command every update). Sans-IO."""

    def __init__(self, n: int, deadband_deg: float, refresh_s: float) -> None:
        self.deadband_rad = math.radians(deadband_deg)
        self.refresh_s = float(refresh_s)
        self.last_rad = [math.nan] * n
        self.last_s = [-math.inf] * n
        self.count = [0] * n

    def due(self, i: int, psi_rad: float, now_s: float) -> bool:
        if now_s - self.last_s[i] >= self.refresh_s or math.isnan(self.last_rad[i]):
            return True
        d = (psi_rad - self.last_rad[i] + math.pi) % (2.0 * math.pi) - math.pi
        return abs(d) > self.deadband_rad

    def sent(self, i: int, psi_rad: float, now_s: float) -> None:
        self.last_rad[i], self.last_s[i] = float(psi_rad), float(now_s)
        self.count[i] += 1


class Setpoints:
    """The setpoint stream of the module docstring, for every vehicle.

    Parameters
    ----------
    vehicles : list of VehicleLink
    params : GroundParams
    profiles : sequence of str or None
        One of ``wire.COMMAND_PROFILES`` per vehicle; None: all "paper".
    speed : SpeedCommands
        The DO_CHANGE_SPEED rule (its retries are in the vehicles' ``commands``).
    slowdown : StreamSlowdown
        Fed by the intake's RADIO_STATUS.
    mav, pack
        The encoder and the endpoint's frame writer ``pack(msg, now_s) -> bytes``.
    """

    def __init__(
        self,
        vehicles: list[VehicleLink],
        params: GroundParams,
        profiles,
        speed: SpeedCommands,
        slowdown: StreamSlowdown,
        mav,
        pack,
        roll_only: bool = False,
        bank_max_rad: float = math.radians(30.0),
        course_deadband_deg: float = 1.0,
        course_refresh_s: float = 4.0,
    ) -> None:
        self.bank_max_rad = bank_max_rad  # "ardupilot-course": the turn's bank limit
        self.course = CourseCommands(len(vehicles), course_deadband_deg, course_refresh_s)
        self.roll_only = roll_only  # "ardupilot": roll alone, pitch to TECS (ardupilot_setpoint)
        self.vehicles = vehicles
        self.params = params
        n = len(vehicles)
        self.profiles = tuple(profiles) if profiles is not None else ("paper",) * n
        if len(self.profiles) != n or any(q not in wire.COMMAND_PROFILES for q in self.profiles):
            raise ValueError(f"profiles must be {n} of {wire.COMMAND_PROFILES}; got {profiles!r}")
        self.speed = speed
        self.slowdown = slowdown
        self.mav = mav
        self.pack = pack

    def commands(self, step, now_s: float, period_s: float | None) -> dict[int, bytes]:
        """The frames for a ``gcs.formation.GuidanceStep``: {vehicle key: bytes} (the key is
        ``gcs.ground_vehicle.vehicle_key(network, sysid)``: the sysid on a station of one network).

        ``period_s``: the stream's period (the guidance period); None: no back-off.
        """
        period = period_s
        if (
            self.params.radio_backoff
            and period is not None
            and not self.slowdown.due(now_s, period, self.params.backoff_gap_max_s)
        ):
            return {}  # held back: the ground radio's buffer is filling (gcs/stream_slowdown.py)
        c = step.commands
        out = {}
        for v in self.vehicles:
            if self.params.slotted and not v.engaged:
                continue  # refused until guided: no channel time for it in the slotted burst
            i = v.index
            phi, theta, psi = float(c.phi_rad[i]), float(c.theta_rad[i]), float(c.psi_rad[i])
            U_mps = float(c.U_mps[i])
            if self.profiles[i] in ("ardupilot", "ardupilot-course"):
                if self.profiles[i] == "ardupilot":
                    msg = ardupilot_setpoint(self.mav, v.sysid, now_s, phi, theta, psi, self.roll_only)
                    frames = self.pack(msg, now_s)
                elif self.course.due(i, psi, now_s):  # ArduPlane holds the last one: only a change
                    msg = ardupilot_course_command(self.mav, v.sysid, psi, self.bank_max_rad)
                    self.course.sent(i, psi, now_s)
                    frames = self.pack(msg, now_s)
                else:
                    frames = b""
                U_air = self.speed.airspeed_for(i, U_mps, v.report, now_s)
                if self.speed.due(i, U_air, now_s):
                    frames += self.pack(self.speed.send(i, self.mav, U_air, now_s), now_s)
            else:
                frames = self.pack(paper_setpoint(self.mav, v.sysid, now_s, phi, theta, psi, U_mps), now_s)
            if frames:
                out[v.key] = frames
                v.setpoints_sent += 1
        return out
