"""A batch of n emulated vehicles: the autopilot loop of Fig. 5, sans-IO.

One ``VehicleBatch.tick()`` is one pass of the SH7145F loop for every vehicle, at ``loop_rate_hz``::

    setpoints (guidance: U, phi, theta, psi)
      -> command shaper (rate limits, coordinated bank)        command_shaper.py
      -> autopilot: sensors -> estimator -> servo (Eqs. 9-16)  autopilot.py (the seam and its table)
      -> actuators (saturation) -> airframe (Eq. 17) + kinematics  dynamics.py
      [-> wind, optional]                                       wind.py

Command profiles (``VehicleParams.command_profiles``, ``link/wire/`` "Command profiles"): a
"paper" vehicle flies U, theta and psi of its setpoint; an "ardupilot" vehicle flies phi and
theta (the shaper banks it to the commanded roll) and its airspeed target U, which its endpoint
sets from MAV_CMD_DO_CHANGE_SPEED. A throttle forced by SET_ATTITUDE_TARGET
(:meth:`VehicleBatch.set_forced_throttle`) replaces the airspeed target for
``guided_timeout_s`` (ArduPlane ``ModeGuided::update``: forced throttle, else TECS). The
emulated servo has no open-loop throttle path (speed and pitch are one MIMO loop, Eqs. 9-16),
so a throttle is flown as the airspeed it holds in steady flight at the commanded pitch: the
steady state of Eq. 17 (:func:`steady_speed_coefficients`), total thrust = throttle x the
thrust range (0 at the lower limit of dt). Same end state as ArduPlane's direct throttle; the
servo's dynamics on the way there instead of the motor's.

A steady turn is a ramp in heading, and the lateral servo (velocity form, ``servo.py``) holds a
ramp only with constant errors: ``K2 e = -K1[:, psi] r``, so phi settles ``c_phi r`` off its
reference (2.9 deg at the 20 deg bank of a 0.29 rad/s turn). A "paper" vehicle flies heading,
and this offset is part of its bank; an "ardupilot" vehicle flies the bank, so its roll
reference is fed to the servo ahead by that offset (:func:`roll_error_per_turn_rate`) and it
settles on the commanded roll, as ArduPlane's roll loop (integrator, RLL2SRV_I) does.

Vehicles are batched (struct of arrays) so one process can fly many of them: the lockstep
simulation and the real-time runner both drive this object, and neither it nor anything it
owns touches a socket or the wall clock. Randomness comes from the ``numpy.random.Generator``
passed in, split into one child generator per model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.autopilots.avionics import AvionicsAutopilot, AvionicsParams
from firmware_model.autopilots.fixed_servo import FixedServoAutopilot
from firmware_model.autopilots.ideal import IdealAutopilot
from firmware_model.autopilots.seam import AutopilotFactory
from firmware_model.firmware.command_shaper import CommandShaper
from firmware_model.firmware.servo_design import ServoDesign, design_servo
from firmware_model.sensors.gps import GpsFix, LocalGeodetic
from firmware_model.vehicle_params import InitialCondition, VehicleParams
from firmware_model.world.airframe import Airframe, load_airframe
from firmware_model.world.dynamics import AirframeDynamics
from firmware_model.world.wind import WindModel

#: ``VehicleParams.avionics`` -> the autopilot class; every one is built with the one signature
#: of ``autopilot.AutopilotFactory``, ``(design, airframe, n, rng, origin_lla)``.
AUTOPILOTS: dict[str, AutopilotFactory] = {
    "ideal": IdealAutopilot,
    "fixed-servo": FixedServoAutopilot,
    "emulated": AvionicsAutopilot,
}


@dataclass(frozen=True)
class VehicleFix:
    """One vehicle's latest position fix, as the firmware has it (what GLOBAL_POSITION_INT carries)."""

    time_s: float  # time of validity
    pos_ned_m: np.ndarray  # (3,)
    vel_ned_mps: np.ndarray  # (3,)
    ground_speed_mps: float
    course_rad: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    fix_seq: int


def _ideal_fix(truth, geo, seq: int) -> GpsFix:
    """An error-free, unquantised fix of every vehicle at the truth's time (ideal sensors)."""
    lat, lon, alt = geo.ned_to_lla(truth.pos_ned_m)
    v = truth.vel_ned_mps
    return GpsFix(
        time_s=truth.time_s,
        available_s=truth.time_s,
        lat_deg=np.asarray(lat),
        lon_deg=np.asarray(lon),
        alt_m=np.asarray(alt),
        pos_ned_m=truth.pos_ned_m.copy(),
        ground_speed_mps=np.hypot(v[:, 0], v[:, 1]),
        course_rad=np.mod(np.arctan2(v[:, 1], v[:, 0]), 2 * np.pi),
        vel_ned_mps=v.copy(),
        fix_seq=seq,
    )


#: Keyword options beyond the one signature, per kind, taken from the VehicleParams: the GPS
#: parameters reach the one kind with a receiver (the truth-fed kinds have none).
AUTOPILOT_OPTIONS = {
    "emulated": lambda p: {"params": AvionicsParams(gps=p.gps)},
}


def steady_speed_coefficients(airframe: Airframe) -> tuple[float, float]:
    """(du/d dt in m/s per N, du/d theta in m/s per rad) of the steady longitudinal state of
    Eq. 17 with q = 0: A x + B [de, dt] = 0 solved for u, w and de at given dt and theta."""
    A, B = airframe.lon.A, airframe.lon.B
    M = np.column_stack([A[:3, 0], A[:3, 1], B[:3, 0]])  # unknowns u, w, de (rows u', w', q')
    per_dt = np.linalg.solve(M, -B[:3, 1])
    per_theta = np.linalg.solve(M, -A[:3, 3])
    return float(per_dt[0]), float(per_theta[0])


def roll_error_per_turn_rate(design: ServoDesign) -> float:
    """phi - phi_ref (rad) per rad/s of steady turn under the lateral servo (module docstring):
    the phi component of ``-K2^-1 K1[:, psi]``."""
    lat = design.lat
    c = -np.linalg.solve(lat.K2, lat.K1[:, lat.channel.states.index("psi")])
    return float(c[lat.channel.outputs.index("phi")])


class VehicleBatch:
    """n emulated vehicles flying the paper's airframe under its robust servo."""

    def __init__(
        self,
        initial: list[InitialCondition],
        params: VehicleParams | None = None,
        rng: np.random.Generator | None = None,
        airframe: Airframe | None = None,
        design: ServoDesign | None = None,
    ) -> None:
        if not initial:
            raise ValueError("a VehicleBatch needs at least one vehicle")
        self.params = p = params or VehicleParams()
        self.airframe = af = airframe or load_airframe()
        self.design = design or design_servo(p.loop_rate_hz, af)
        self.n = n = len(initial)
        self.dt_s = 1.0 / p.loop_rate_hz
        rng = rng if rng is not None else np.random.default_rng(0)
        child = rng.spawn(3)
        pos = np.array([ic.pos_ned_m for ic in initial], dtype=float)
        psi = np.array([ic.heading_rad for ic in initial], dtype=float)
        dU = np.array([0.0 if ic.airspeed_mps is None else ic.airspeed_mps - af.U0_mps for ic in initial])
        self.dynamics = AirframeDynamics(af, n, self.dt_s, pos, psi, dU)
        profiles = p.command_profiles or ("paper",) * n
        if len(profiles) != n:
            raise ValueError(f"command_profiles has {len(profiles)} entries for {n} vehicles")
        self.command_profiles = profiles
        self.flies_attitude = np.array([q == "ardupilot" for q in profiles], dtype=bool)
        self.shaper = CommandShaper(n, self.dt_s, p.shaper, self.flies_attitude)
        options = AUTOPILOT_OPTIONS.get(p.avionics, lambda _: {})(p)
        self.autopilot = AUTOPILOTS[p.avionics](self.design, af, n, child[0], p.origin_lla, **options)
        self.wind = None
        if p.wind is not None:
            self.wind = WindModel(p.wind, n, child[1])

        self.truth = self.dynamics.truth  # updated in place every tick
        self.autopilot.reset(self.truth)
        U_now = self.truth.airspeed_mps
        theta_now = self.truth.euler_rad[:, 1]
        self.shaper.reset(U_now, theta_now, psi)
        # guidance setpoints: airspeed, roll, total pitch, heading
        self.sp_U = U_now.copy()
        self.sp_phi = np.zeros(n)
        self.sp_theta = theta_now.copy()
        self.sp_psi = psi.copy()
        # profile "ardupilot": a throttle forced by SET_ATTITUDE_TARGET (0..1), live until its time
        self.sp_throttle = np.zeros(n)
        self.throttle_until_s = np.full(n, -np.inf)
        self._speed_per_thrust, self._speed_per_pitch = steady_speed_coefficients(af)
        self._thrust_span = (float(af.lon.u_min[1]), float(af.lon.u_max[1]))  # dt at 0 and full throttle
        self._roll_error_per_rate = roll_error_per_turn_rate(self.design)
        self.ref = np.zeros((n, 4))  # shaped [U, theta (perturbation), phi, psi] fed to the servo
        self._fill_ref()
        self.surf_cmd = np.zeros((n, 4))
        self.surf = np.zeros((n, 4))
        self.ticks = 0
        # an autopilot fed truth has no GPS: the vehicle publishes an exact fix of truth every
        # 1 / gps_rate_hz (in loop ticks); otherwise it publishes the autopilot's own reports
        self._geo = LocalGeodetic(p.origin_lla)
        self._gps_every = max(1, int(round(p.loop_rate_hz / p.gps_rate_hz)))
        self._fix: GpsFix | None = None
        self._ideal_gps = self.autopilot.reads_truth
        if self._ideal_gps:
            self._fix = _ideal_fix(self.truth, self._geo, 0)
        for i, a, b in p.gps_dropouts:
            if not (0 <= i < n and 0 <= a < b):
                raise ValueError(f"gps_dropouts: ({i}, {a}, {b}) is not (vehicle index, start, end > start)")
        self._dropouts = p.gps_dropouts
        self._held: dict[int, VehicleFix | None] = {}  # vehicle index -> its fix held in a dropout

    # -- guidance in -----------------------------------------------------------------
    @property
    def trim_speed_mps(self) -> float:
        return self.airframe.U0_mps

    @property
    def time_s(self) -> float:
        return self.dynamics.time_s

    def set_setpoint(self, i: int, U_mps: float, phi_rad: float, theta_rad: float, psi_rad: float) -> None:
        """Guidance for vehicle i: airspeed, roll, total pitch and heading."""
        self.sp_U[i] = U_mps
        self.sp_phi[i] = phi_rad
        self.sp_theta[i] = theta_rad
        self.sp_psi[i] = psi_rad

    def set_setpoints(self, U_mps, phi_rad, theta_rad, psi_rad) -> None:
        """Guidance for all vehicles at once (arrays of shape (n,))."""
        self.sp_U[:] = U_mps
        self.sp_phi[:] = phi_rad
        self.sp_theta[:] = theta_rad
        self.sp_psi[:] = psi_rad

    def set_forced_throttle(self, i: int, throttle: float, now_s: float) -> None:
        """Profile "ardupilot": vehicle i flies ``throttle`` (0..1) instead of its airspeed
        target until ``now_s + guided_timeout_s`` (module docstring)."""
        if not self.flies_attitude[i]:
            raise ValueError(f"vehicle {i} flies command profile {self.command_profiles[i]!r}: no throttle")
        self.sp_throttle[i] = min(max(float(throttle), 0.0), 1.0)
        self.throttle_until_s[i] = float(now_s) + self.params.guided_timeout_s

    def throttle_airspeed_mps(self, throttle, theta_rad) -> np.ndarray:
        """The airspeed a throttle (0..1) holds at total pitch ``theta_rad`` in steady flight."""
        lo, hi = self._thrust_span
        dt = lo + np.asarray(throttle, dtype=float) * (hi - lo)
        dtheta = np.asarray(theta_rad, dtype=float) - self.airframe.theta0_rad
        return self.airframe.U0_mps + self._speed_per_thrust * dt + self._speed_per_pitch * dtheta

    def _speed_command(self, now_s: float) -> np.ndarray:
        forced = self.throttle_until_s > now_s + 1e-9
        if not forced.any():
            return self.sp_U
        return np.where(forced, self.throttle_airspeed_mps(self.sp_throttle, self.sp_theta), self.sp_U)

    def setpoint(self, i: int) -> tuple[float, float, float, float]:
        return (float(self.sp_U[i]), float(self.sp_phi[i]), float(self.sp_theta[i]), float(self.sp_psi[i]))

    # -- the loop ----------------------------------------------------------------------
    def _fill_ref(self) -> None:
        s = self.shaper
        self.ref[:, 0] = s.U_ref
        self.ref[:, 1] = s.theta_ref - self.airframe.theta0_rad
        self.ref[:, 2] = s.phi_ref
        self.ref[:, 3] = s.psi_ref
        if self.shaper._attitude_idx.size:  # "ardupilot": ahead by the turn's steady roll error
            idx = self.shaper._attitude_idx
            self.ref[idx, 2] = s.phi_ref[idx] - self._roll_error_per_rate * s.r_ref[idx]

    def tick(self) -> None:
        """One autopilot loop period for every vehicle."""
        now = self.dynamics.time_s
        self.shaper.update(self._speed_command(now), self.sp_theta, self.sp_psi, self.sp_phi)
        self._fill_ref()
        self.surf_cmd, self.surf = self.autopilot.step(self.truth, self.ref, now)
        wind_ned = gust_body = None
        if self.wind is not None:
            wind_ned, gust_body = self.wind.sample(now, self.truth.airspeed_mps, self.dt_s)
        self.dynamics.step(self.surf, wind_ned, gust_body)
        self.ticks += 1
        if self._dropouts:
            self._hold_dropped_fixes(self.dynamics.time_s)
        if self._ideal_gps:
            if self.ticks % self._gps_every == 0:
                self._fix = _ideal_fix(self.truth, self._geo, self._fix.fix_seq + 1)
        else:
            self._fix = self.autopilot.latest_fix or self._fix

    def _hold_dropped_fixes(self, now_s: float) -> None:
        """GPS dropouts (``VehicleParams.gps_dropouts``): on entering a window the vehicle's
        latest fix is held (before this tick's new one), and released when the window ends.
        What the firmware reports goes dark; the flight itself, on the autopilot's own sensors,
        goes on (the avionics' estimator is not deprived: a limit of this model)."""
        for i, a, b in self._dropouts:
            if a <= now_s < b:
                if i not in self._held:
                    self._held[i] = self._fix_of(i)
            elif i in self._held and not any(j == i and a2 <= now_s < b2 for j, a2, b2 in self._dropouts):
                del self._held[i]

    def in_gps_dropout(self, i: int) -> bool:
        return i in self._held

    # -- position out ------------------------------------------------------------------
    def latest_fix(self, i: int) -> VehicleFix | None:
        """Vehicle i's latest GPS fix available to the firmware (None before the first)."""
        if self._held and i in self._held:
            return self._held[i]
        return self._fix_of(i)

    def _fix_of(self, i: int) -> VehicleFix | None:
        f = self._fix
        if f is None:
            return None
        return VehicleFix(
            time_s=float(f.time_s),
            pos_ned_m=f.pos_ned_m[i].copy(),
            vel_ned_mps=f.vel_ned_mps[i].copy(),
            ground_speed_mps=float(f.ground_speed_mps[i]),
            course_rad=float(f.course_rad[i]),
            lat_deg=float(f.lat_deg[i]),
            lon_deg=float(f.lon_deg[i]),
            alt_m=float(f.alt_m[i]),
            fix_seq=int(f.fix_seq),
        )

    def truth_fix(self, i: int) -> VehicleFix:
        """Vehicle i's true state now, as a fix: what a vehicle without a GPS (ideal avionics:
        the paper's simulation) reports (``EndpointParams.position_source`` "truth")."""
        f = _ideal_fix(self.truth, self._geo, -1)
        return VehicleFix(
            time_s=float(f.time_s),
            pos_ned_m=f.pos_ned_m[i].copy(),
            vel_ned_mps=f.vel_ned_mps[i].copy(),
            ground_speed_mps=float(f.ground_speed_mps[i]),
            course_rad=float(f.course_rad[i]),
            lat_deg=float(f.lat_deg[i]),
            lon_deg=float(f.lon_deg[i]),
            alt_m=float(f.alt_m[i]),
            fix_seq=-1,
        )

    @property
    def latest_fixes(self) -> GpsFix | None:
        """The latest fix of every vehicle (batched), for in-process consumers."""
        return self._fix
