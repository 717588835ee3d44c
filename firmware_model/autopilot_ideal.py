"""The paper's simulation conditions: ideal sensors and the floating-point servo (Eqs. 9-16).

The reproduction of record (Figs. 7-9) runs with the autopilot seeing truth exactly: the
perturbation states x = [u, w, q, theta] and [v, p, r, phi, psi] are read from the truth
struct, and the discrete Davison servo runs in float (``servo.py``). Its emulated-avionics
twin, with the same interface, is ``autopilot_avionics.py`` (EB-85A GPS, IDG-300/ADXL330 via
the 10-bit A/D, fixed-point estimator and servo).

Interface shared by both (called by ``vehicle.Fleet`` once per loop tick)::

    reset(truth)                          # start at trim on this truth
    step(truth, ref, now_s) -> (surf_cmd, surf)
        ref (n, 4): [U_mps total airspeed, theta_rad perturbation from theta0, phi_rad, psi_rad]
        surf_cmd (n, 4): [de, dt, da, dr] the servo law's value before saturation
        surf (n, 4): what the autopilot outputs (saturated)
    estimate (n, 9)                       # [u, w, q, theta, v, p, r, phi, psi] it used
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.airframe import Airframe
from firmware_model.servo import FloatServo
from firmware_model.servo_design import ServoDesign
from firmware_model.truth import TruthState


@njit(cache=True)
def _perturbation_kernel(vb, rates, euler, U0, W0, theta0, out):
    for i in range(vb.shape[0]):
        out[i, 0] = vb[i, 0] - U0
        out[i, 1] = vb[i, 2] - W0
        out[i, 2] = rates[i, 1]
        out[i, 3] = euler[i, 1] - theta0
        out[i, 4] = vb[i, 1]
        out[i, 5] = rates[i, 0]
        out[i, 6] = rates[i, 2]
        out[i, 7] = euler[i, 0]
        out[i, 8] = euler[i, 2]


def perturbation_states(truth: TruthState, airframe: Airframe) -> np.ndarray:
    """(n, 9) [u, w, q, theta, v, p, r, phi, psi] from truth (theta relative to theta0)."""
    out = np.empty((truth.n, 9))
    W0 = airframe.U0_mps * np.tan(airframe.theta0_rad)
    _perturbation_kernel(truth.vel_body_air_mps, truth.body_rates_rps, truth.euler_rad,
                         airframe.U0_mps, W0, airframe.theta0_rad, out)
    return out


class IdealAutopilot:
    """Truth-fed float servo for n vehicles."""

    def __init__(self, design: ServoDesign, airframe: Airframe, n: int, **_unused) -> None:
        self.design = design
        self.airframe = airframe
        self.n = n
        self.lon = FloatServo(design.lon, n)
        self.lat = FloatServo(design.lat, n, wrap_outputs=(False, True), wrap_states=(False,) * 4 + (True,))
        self.estimate = np.zeros((n, 9))
        self._ref_lon = np.zeros((n, 2))
        self._ref_lat = np.zeros((n, 2))
        self._ref_offset = np.array([airframe.U0_mps, 0.0])
        self._U0 = airframe.U0_mps
        self._surf_cmd = np.zeros((n, 4))
        self._surf = np.zeros((n, 4))

    def _refs(self, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        np.subtract(ref[:, :2], self._ref_offset, out=self._ref_lon)  # servo output u is the perturbation
        self._ref_lat[:] = ref[:, 2:]
        return self._ref_lon, self._ref_lat

    def reset(self, truth: TruthState) -> None:
        x = perturbation_states(truth, self.airframe)
        self.estimate = x
        ref = np.stack([self._U0 + x[:, 0], x[:, 3], x[:, 7], x[:, 8]], axis=1)
        r_lon, r_lat = self._refs(ref)
        self.lon.reset(x[:, :4], r_lon)
        self.lat.reset(x[:, 4:], r_lat)

    def step(self, truth: TruthState, ref: np.ndarray, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        x = perturbation_states(truth, self.airframe)
        self.estimate = x
        r_lon, r_lat = self._refs(ref)
        c_lon, u_lon = self.lon.update(x[:, :4], r_lon)
        c_lat, u_lat = self.lat.update(x[:, 4:], r_lat)
        sc, s = self._surf_cmd, self._surf
        sc[:, :2] = c_lon
        sc[:, 2:] = c_lat
        s[:, :2] = u_lon
        s[:, 2:] = u_lat
        return sc, s
