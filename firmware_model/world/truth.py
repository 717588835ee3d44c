"""The truth a vehicle's sensors see: one struct, units on every field.

Truth crosses from the airframe model (``dynamics.py``) to the sensor models (``gps.py``,
``imu.py``) through this struct only, as ArduPilot SITL passes one state struct to its
simulated devices. Every array is batched over the n vehicles of a fleet (first axis).

Frames: positions and velocities are local NED (north, east, down) relative to the fleet
origin, in metres and m/s. Body axes are x forward, y right, z down. Euler angles are the
3-2-1 (yaw, pitch, roll) sequence, *total* angles (trim included), in radians. The specific
force is relative to standard gravity, ``link.units.GRAVITY_MPS2`` (its one home).

The servo's perturbation states read from this struct are ``perturbation.py``'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class TruthState:
    """Batched truth for n vehicles at time ``time_s``."""

    time_s: float
    pos_ned_m: np.ndarray  # (n, 3) local NED position
    vel_ned_mps: np.ndarray  # (n, 3) inertial velocity, NED, wind included
    airspeed_mps: np.ndarray  # (n,) true airspeed
    euler_rad: np.ndarray  # (n, 3) roll phi, pitch theta, yaw psi (total angles)
    body_rates_rps: np.ndarray  # (n, 3) p, q, r
    specific_force_body_mps2: np.ndarray  # (n, 3) what an ideal accelerometer reads (f = a - g)
    # (n, 3) body-axis velocity relative to the air mass, trim included: (U0 + u, v, W0 + w)
    vel_body_air_mps: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.pos_ned_m.shape[0]

    def copy(self) -> TruthState:
        return TruthState(
            self.time_s,
            self.pos_ned_m.copy(),
            self.vel_ned_mps.copy(),
            self.airspeed_mps.copy(),
            self.euler_rad.copy(),
            self.body_rates_rps.copy(),
            self.specific_force_body_mps2.copy(),
            None if self.vel_body_air_mps is None else self.vel_body_air_mps.copy(),
        )
