"""The paper's simulation conditions: ideal sensors and the floating-point servo (Eqs. 9-16).

The reproduction of record (Figs. 7-9) runs with the autopilot seeing truth exactly: the
perturbation states x = [u, w, q, theta] and [v, p, r, phi, psi] are read from the truth
struct (``perturbation.py``), and the discrete Davison servo runs in float (``servo.py``).
Kind "ideal" of the autopilot seam (``autopilot.py``, where the per-tick contract is written);
its twins there are ``autopilot_fixed_servo.py`` (the same truth, SH7145F fixed point) and
``autopilot_avionics.py`` (EB-85A GPS, IDG-300/ADXL330 via the 10-bit A/D, fixed-point
estimator and servo).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.firmware.perturbation import perturbation_kernel, perturbation_states
from firmware_model.firmware.servo import FloatServo, _velocity_form_kernel
from firmware_model.firmware.servo_design import ServoDesign
from firmware_model.world.airframe import Airframe
from firmware_model.world.truth import TruthState


@njit(cache=True)
def _ideal_step_kernel(vb, rates, euler, U0, W0, theta0, ref, x, r_lon, r_lat, lon, lat, surf_cmd, surf):
    """perturbation states -> both channels' velocity-form servo, in one call (n vehicles)."""
    perturbation_kernel(vb, rates, euler, U0, W0, theta0, x)
    for i in range(x.shape[0]):
        r_lon[i, 0] = ref[i, 0] - U0  # the servo's output u is the speed perturbation
        r_lon[i, 1] = ref[i, 1]
        r_lat[i, 0] = ref[i, 2]
        r_lat[i, 1] = ref[i, 3]
    (K1T, K2dtT, out_idx, wrap_out, wrap_state, u_min, u_max, x_prev, e_prev, u_prev, u_cmd) = lon
    _velocity_form_kernel(
        x[:, :4],
        r_lon,
        x_prev,
        e_prev,
        u_prev,
        K1T,
        K2dtT,
        out_idx,
        wrap_out,
        wrap_state,
        u_min,
        u_max,
        u_cmd,
    )
    surf_cmd[:, :2] = u_cmd
    surf[:, :2] = u_prev
    (K1T, K2dtT, out_idx, wrap_out, wrap_state, u_min, u_max, x_prev, e_prev, u_prev, u_cmd) = lat
    _velocity_form_kernel(
        x[:, 4:],
        r_lat,
        x_prev,
        e_prev,
        u_prev,
        K1T,
        K2dtT,
        out_idx,
        wrap_out,
        wrap_state,
        u_min,
        u_max,
        u_cmd,
    )
    surf_cmd[:, 2:] = u_cmd
    surf[:, 2:] = u_prev


class IdealAutopilot:
    """Truth-fed float servo for n vehicles (an ``autopilot.Autopilot``)."""

    reads_truth = True  # no GPS of its own: the vehicle publishes ideal fixes of truth
    latest_fix = None

    def __init__(
        self,
        design: ServoDesign,
        airframe: Airframe,
        n: int,
        rng: np.random.Generator | None = None,  # unused: no random model
        origin_lla: tuple[float, float, float] | None = None,  # unused: no GPS
    ) -> None:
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
        self._W0 = airframe.W0_mps

    def _refs(self, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        np.subtract(ref[:, :2], self._ref_offset, out=self._ref_lon)  # servo output u is the perturbation
        self._ref_lat[:] = ref[:, 2:]
        return self._ref_lon, self._ref_lat

    def reset(self, truth: TruthState) -> None:
        x = perturbation_states(truth, self.airframe)
        self.estimate = x.copy()
        ref = np.stack([self._U0 + x[:, 0], x[:, 3], x[:, 7], x[:, 8]], axis=1)
        r_lon, r_lat = self._refs(ref)
        self.lon.reset(x[:, :4], r_lon)
        self.lat.reset(x[:, 4:], r_lat)

    def step(self, truth: TruthState, ref: np.ndarray, now_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One tick: the same law as ``FloatServo.update`` on both channels, fused in one call."""
        af = self.airframe
        _ideal_step_kernel(
            truth.vel_body_air_mps,
            truth.body_rates_rps,
            truth.euler_rad,
            af.U0_mps,
            self._W0,
            af.theta0_rad,
            np.ascontiguousarray(ref),
            self.estimate,
            self._ref_lon,
            self._ref_lat,
            self.lon.kernel_state(),
            self.lat.kernel_state(),
            self._surf_cmd,
            self._surf,
        )
        return self._surf_cmd, self._surf
