"""The servo's perturbation states read from truth: x = [u, w, q, theta, v, p, r, phi, psi].

The Davison servo (Eqs. 11-16) is designed on the Eq. 17 perturbation model about trim, so an
autopilot that is fed truth (``autopilot_ideal``, ``autopilot_fixed_servo``) and the emulated
one's start-up alignment (``autopilot_avionics``) all need the same mapping from the truth
struct (``truth.py``) to that state vector::

    u = U_body - U0        w = W_body - W0 (W0 = U0 tan theta0)      q = pitch rate
    theta = pitch - theta0 v = V_body      p, r = roll and yaw rates  phi, psi = roll, heading

with the body velocity relative to the air mass (``TruthState.vel_body_air_mps``). A truth
without it (a hand-built one) gets the NED velocity rotated into body axes: still air.

This is a shared component: every autopilot imports it from here, none from another autopilot.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.world.airframe import Airframe
from firmware_model.world.dynamics import rotation_body_to_ned
from firmware_model.world.truth import TruthState

# the interface order of the nine states (the two channels of Eq. 17 stacked)
PERTURBATION_STATES = ("u", "w", "q", "theta", "v", "p", "r", "phi", "psi")


@njit(cache=True)
def perturbation_kernel(vb, rates, euler, U0, W0, theta0, out):
    """Fill out (n, 9) from body air velocity, body rates and Euler angles (for fused kernels)."""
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
    """(n, 9) [u, w, q, theta, v, p, r, phi, psi] of a truth (theta relative to theta0); without
    ``vel_body_air_mps`` the body velocity is the NED velocity rotated (still air)."""
    vb = truth.vel_body_air_mps
    if vb is None:
        e = truth.euler_rad
        R = rotation_body_to_ned(e[:, 0], e[:, 1], e[:, 2])
        vb = np.einsum("nji,nj->ni", R, truth.vel_ned_mps)
    out = np.empty((truth.n, 9))
    perturbation_kernel(
        vb, truth.body_rates_rps, truth.euler_rad, airframe.U0_mps, airframe.W0_mps, airframe.theta0_rad, out
    )
    return out
