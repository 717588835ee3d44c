"""A batch of n emulated vehicles: the autopilot loop of Fig. 5, sans-IO.

One ``VehicleBatch.tick()`` is one pass of the SH7145F loop for every vehicle, at ``loop_rate_hz``::

    setpoints (guidance: U, phi, theta, psi)
      -> command shaper (rate limits, coordinated bank)        command_shaper.py
      -> autopilot: sensors -> estimator -> servo (Eqs. 9-16)  autopilot.py (the seam and its table)
      -> actuators (saturation) -> airframe (Eq. 17) + kinematics  dynamics.py
      [-> wind, optional]                                       wind.py

Vehicles are batched (struct of arrays) so one process can fly many of them: the lockstep
simulation and the real-time runner both drive this object, and neither it nor anything it
owns touches a socket or the wall clock. Randomness comes from the ``numpy.random.Generator``
passed in, split into one child generator per model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from firmware_model.airframe import Airframe, load_airframe
from firmware_model.autopilot import AutopilotFactory
from firmware_model.autopilot_avionics import AvionicsAutopilot, AvionicsParams
from firmware_model.autopilot_fixed_servo import FixedServoAutopilot
from firmware_model.autopilot_ideal import IdealAutopilot
from firmware_model.command_shaper import CommandShaper
from firmware_model.dynamics import AirframeDynamics
from firmware_model.gps import GpsFix, LocalGeodetic
from firmware_model.servo_design import ServoDesign, design_servo
from firmware_model.vehicle_params import InitialCondition, VehicleParams
from firmware_model.wind import WindModel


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
        dU = np.array(
            [0.0 if ic.airspeed_mps is None else ic.airspeed_mps - af.U0_mps for ic in initial]
        )
        self.dynamics = AirframeDynamics(af, n, self.dt_s, pos, psi, dU)
        self.shaper = CommandShaper(n, self.dt_s, p.shaper)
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

    def setpoint(self, i: int) -> tuple[float, float, float, float]:
        return (float(self.sp_U[i]), float(self.sp_phi[i]), float(self.sp_theta[i]), float(self.sp_psi[i]))

    # -- the loop ----------------------------------------------------------------------
    def _fill_ref(self) -> None:
        s = self.shaper
        self.ref[:, 0] = s.U_ref
        self.ref[:, 1] = s.theta_ref - self.airframe.theta0_rad
        self.ref[:, 2] = s.phi_ref
        self.ref[:, 3] = s.psi_ref

    def tick(self) -> None:
        """One autopilot loop period for every vehicle."""
        now = self.dynamics.time_s
        self.shaper.update(self.sp_U, self.sp_theta, self.sp_psi)
        self._fill_ref()
        self.surf_cmd, self.surf = self.autopilot.step(self.truth, self.ref, now)
        wind_ned = gust_body = None
        if self.wind is not None:
            wind_ned, gust_body = self.wind.sample(now, self.truth.airspeed_mps, self.dt_s)
        self.dynamics.step(self.surf, wind_ned, gust_body)
        self.ticks += 1
        if self._ideal_gps:
            if self.ticks % self._gps_every == 0:
                self._fix = _ideal_fix(self.truth, self._geo, self._fix.fix_seq + 1)
        else:
            self._fix = self.autopilot.latest_fix or self._fix

    # -- position out ------------------------------------------------------------------
    def latest_fix(self, i: int) -> VehicleFix | None:
        """Vehicle i's latest GPS fix available to the firmware (None before the first)."""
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

    @property
    def latest_fixes(self) -> GpsFix | None:
        """The latest fix of every vehicle (batched), for in-process consumers."""
        return self._fix
