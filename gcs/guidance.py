"""From the desired velocity field to attitude guidance (Eqs. 4-5), for n vehicles.

The ground station sends each vehicle U, phi, theta and psi (paper Sec. IV, "A ground station
sends guidance commands U, phi, theta and psi to each UAV"). From the desired velocity v_i of
``gcs.potential.velocity_field`` (local NED, over ground):

- **Speed, Eq. 4.** ``U_d = |v_i|`` (3-D), clamped to [U_min, U_max]. In still air (the paper)
  ground speed is airspeed; with wind the airspeed command would be |v_i - wind|, which needs a
  wind estimate the paper's avionics do not make.
- **Heading, Eq. 5.** ``psi_d = atan2(v_y, v_x)`` (NED: 0 = north, east positive). atan2, not
  the printed arctan(v_y / v_x), so that every quadrant is right.
- **Pitch.** ``theta_d = trim_pitch + gamma_d`` with flight-path angle
  ``gamma_d = atan2(-v_z, |v_xy|)``, clamped to +-pitch_max. At constant speed the angle of
  attack stays at trim, so pitching by gamma_d from the trim attitude gives that climb.
- **Roll.** The coordinated-turn bank for the turn the heading change asks for:
  ``phi_d = atan(U_d r_d / g)`` with ``r_d = sign(e) min(r_max, k_psi |e|, sqrt(2 rdot_max |e|))``,
  ``e = wrap(psi_d - course)`` (course over ground from the latest position report; wrapped to
  (-pi, pi], so from course 170 deg to psi_d -170 deg is +20 deg, a right bank),
  ``r_max = g tan(phi_max) / U_d`` and ``rdot_max = g roll_rate_max / U_d``: the turn rate the
  vehicle can still take out, at its roll-rate limit, before the heading error is gone (the
  braking curve of ``firmware_model/firmware/command_shaper.py``). Without it a vehicle that flies this
  roll (profile "ardupilot") overshoots every large heading change: measured on the paper
  scenario, phase-end radius errors 1.5 / 3.8 / 1.7 m and a 0.10 m minimum separation. The emulated firmware shapes its own heading reference at
  its loop rate and derives its bank from it (``firmware_model/firmware/command_shaper.py``); a real
  autopilot that flies attitude targets (ArduPlane) turns by this roll.

What each vehicle flies of these four is its command profile (``link/wire/``, "Command
profiles"): under "paper" U, theta and psi (the roll is carried, not flown); under "ardupilot"
phi and theta are the attitude the vehicle holds (ArduPlane ``ModeGuided::update``), psi is
carried unflown, and U is the airspeed target the ground sends with MAV_CMD_DO_CHANGE_SPEED
when it moved by more than ``speed_deadband_mps`` since the last one sent, at most once per
``speed_interval_s`` (``gcs/speed_command.py``). Under "ardupilot" the heading loop is this
module's: the roll above closes it, at the guidance rate, through the link.

The parameters are ground-station choices; none is airframe knowledge except the trim pitch,
which is the paper's trim condition and is a parameter here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from link.units import GRAVITY_MPS2
from link.validate import Check
from link.wire import AIRSPEED_MAX_MPS, AIRSPEED_MIN_MPS

LAWS = ("paper", "link", "track")


@dataclass(frozen=True)
class GuidanceParams:
    """Limits of the attitude guidance (assumed values, chosen for the paper's airframe)."""

    U_min_mps: float = AIRSPEED_MIN_MPS  # the wire contract's speed envelope (link.wire)
    U_max_mps: float = AIRSPEED_MAX_MPS
    pitch_max_deg: float = 15.0
    phi_max_deg: float = 30.0
    k_psi_per_s: float = 2.0  # same law as the firmware's shaper (command_shaper.py)
    # the roll rate the ground plans turns with: the vehicles' published roll_rate_max_dps
    # (gcs.config.VehicleFacts; the emulated firmware's 15 deg/s); ArduPlane: its roll rate limit
    roll_rate_dps: float = 15.0
    trim_pitch_deg: float = -0.447  # paper Sec. III.A: theta0 at the 12.5 m/s trim
    lead_s: float = 0.2  # evaluate the field this far ahead along each vehicle's velocity (see station.py)
    # "paper": the paper's literal law (with lead_s above): the baseline. "link": the guidance
    # designed for the link's delay and hold (gcs/formation.py, gcs/predictor.py); lead_s unused.
    law: str = "paper"
    # law "link": the expected time from the station's write of a guidance burst to the vehicles
    # applying it (the link budget's channel time of the burst; gcs.preflight.loop_margin)
    command_latency_s: float = 0.0
    # command profile "ardupilot" (the airspeed goes as MAV_CMD_DO_CHANGE_SPEED, not in every
    # setpoint): send a new airspeed when it moved by more than this since the last one sent
    # (ArduPlane keeps it in cm/s: new_airspeed_cm) ...
    speed_deadband_mps: float = 0.25
    # ... and at most once per this interval per vehicle (each costs an uplink COMMAND_LONG, a
    # COMMAND_ACK and ArduPlane's "Set airspeed" STATUSTEXT on the downlink); an unacknowledged
    # one is re-sent after it
    speed_interval_s: float = 1.0
    # command profile "ardupilot": ArduPlane flies DO_CHANGE_SPEED as an airspeed, so over the
    # ground it goes that times its ground/air ratio (1.068 measured on SITL at 22 m/s: the
    # airspeed is equivalent, not true, at the field's altitude). With this > 0 the station
    # estimates each vehicle's ratio from its reports (gcs/speed_command.py, first-order
    # filter of this time constant) and sends U / ratio; 0: off, U is sent as it is
    speed_ratio_tau_s: float = 0.0
    # command profile "ardupilot-course" (gcs/ground_setpoints.py CourseCommands): a new course
    # when it moved by more than this since the last one sent, or this long after it
    course_deadband_deg: float = 1.0
    course_refresh_s: float = 4.0
    # law "track" (gcs/reference_tracker.py): the tracking loop's gains and the reference's leash
    track_k_along_per_s: float = 0.15
    track_ki_along_per_s2: float = 0.01
    track_k_cross_per_s: float = 0.25
    track_leash_m: float = 25.0
    # command profile "ardupilot": send the pitch too (True), or the roll alone (False: pitch and
    # throttle to ArduPlane's TECS, flying the DO_CHANGE_SPEED airspeed and the guided altitude)
    ardupilot_pitch: bool = True

    def __post_init__(self) -> None:
        check = Check(self)
        check.one_of("law", LAWS)
        check.number("command_latency_s", ge=0, le=5)
        check.positive("U_min_mps", "pitch_max_deg", "phi_max_deg", "k_psi_per_s", "roll_rate_dps")
        check.number("U_max_mps")
        check.number("trim_pitch_deg")
        check.number("lead_s", ge=0, le=5)
        check.number("speed_deadband_mps", ge=0, le=5)
        check.number("speed_interval_s", ge=0, le=60)
        check.number("speed_ratio_tau_s", ge=0, le=600)
        check.number("course_deadband_deg", ge=0, le=90)
        check.number("course_refresh_s", gt=0, le=600)
        check.number("track_k_along_per_s", ge=0, le=10)
        check.number("track_ki_along_per_s2", ge=0, le=10)
        check.number("track_k_cross_per_s", ge=0, le=10)
        check.positive("track_leash_m")
        check.rule(
            self.U_max_mps > self.U_min_mps,
            f"U_max_mps must exceed U_min_mps ({self.U_min_mps}); got {self.U_max_mps}",
            "U_max_mps",
            "U_min_mps",
        )
        check.rule(self.phi_max_deg < 80, f"phi_max_deg must be < 80; got {self.phi_max_deg}", "phi_max_deg")


@dataclass
class AttitudeCommands:
    """Guidance for n vehicles: airspeed (m/s), roll, total pitch and heading (rad)."""

    U_mps: np.ndarray
    phi_rad: np.ndarray
    theta_rad: np.ndarray
    psi_rad: np.ndarray


@njit(cache=True)
def _commands_kernel(
    v, course, U_min, U_max, trim_pitch, pitch_max, tan_phi_max, k_psi, roll_rate, U, phi, theta, psi
):
    """Eqs. 4-5 and the pitch/roll rules, in place; the wrap is ``link.units.wrap_pi`` inline."""
    g = GRAVITY_MPS2  # a module global: numba compiles it in as a constant
    two_pi = 2.0 * np.pi
    for i in range(v.shape[0]):
        vh = np.hypot(v[i, 0], v[i, 1])
        Ui = min(max(np.sqrt(vh * vh + v[i, 2] * v[i, 2]), U_min), U_max)
        psi_i = np.arctan2(v[i, 1], v[i, 0])
        gamma = np.arctan2(-v[i, 2], vh)
        theta[i] = min(max(trim_pitch + gamma, -pitch_max), pitch_max)
        e = psi_i - course[i]
        e = np.pi - ((np.pi - e) % two_pi)
        r = min(min(g * tan_phi_max / Ui, k_psi * abs(e)), np.sqrt(2.0 * (g * roll_rate / Ui) * abs(e)))
        if e < 0:
            r = -r
        phi[i] = np.arctan(Ui * r / g)
        U[i] = Ui
        psi[i] = psi_i


def attitude_commands(v_ned: np.ndarray, course_rad: np.ndarray, params: GuidanceParams) -> AttitudeCommands:
    """Eqs. 4-5 and the pitch/roll rules above, for desired velocities ``v_ned`` (n, 3)."""
    p = params
    v = np.ascontiguousarray(v_ned, dtype=float)
    n = v.shape[0]
    out = AttitudeCommands(np.empty(n), np.empty(n), np.empty(n), np.empty(n))
    _commands_kernel(
        v,
        np.ascontiguousarray(course_rad, dtype=float),
        p.U_min_mps,
        p.U_max_mps,
        math.radians(p.trim_pitch_deg),
        math.radians(p.pitch_max_deg),
        math.tan(math.radians(p.phi_max_deg)),
        p.k_psi_per_s,
        math.radians(p.roll_rate_dps),
        out.U_mps,
        out.phi_rad,
        out.theta_rad,
        out.psi_rad,
    )
    return out
