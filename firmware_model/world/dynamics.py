"""Truth: the Eq. 17 airframe about trim plus nonlinear navigation kinematics, n vehicles.

Attitude and velocity perturbations follow the linear longitudinal and lateral models of
Eq. 17 (``airframe.py``), integrated exactly for inputs held over each loop period (zero-order
hold: the actuators hold their command between autopilot ticks). Heading is the model's psi
state and is *not* small: formation flight turns through large angles, so position is
integrated from the nonlinear kinematics, not the linear model::

    V_body = (U0 + u, v, W0 + w)           W0 = U0 tan(theta0): level trim, alpha0 = theta0
    v_ned  = R_b2n(phi, theta0 + theta, psi) V_body + wind_steady
    p[k+1] = p[k] + dt (v_ned[k] + v_ned[k+1]) / 2        (trapezoid)

so the track follows total speed, heading and flight-path angle (gamma = theta - alpha) at any
heading. The specific force an accelerometer reads is f = dV_body/dt + omega x V_body - g_body,
with dV/dt from the linear model at the end of the step.

Actuators saturate here (physical limits of Sec. III.B): de +-0.35 rad, da/dr +-0.79 rad,
-0.35 < dt < 5.45 N, as deflections from trim.

Wind (optional, ``wind.py``): the steady part moves the track; the gust part (body axes,
u_g, v_g, w_g) enters the aerodynamics as the air-relative perturbation, i.e. the linear model
sees x - x_gust in its u, v, w columns: ``xdot = A (x - G g) + B u``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_model.world.airframe import Airframe, block_diag, zoh
from firmware_model.world.truth import TruthState
from link.units import GRAVITY_MPS2

# Stacked state: [u, w, q, theta | v, p, r, phi, psi]
IDX_U, IDX_W, IDX_Q, IDX_THETA, IDX_V, IDX_P, IDX_R, IDX_PHI, IDX_PSI = range(9)


def rotation_body_to_ned(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices, 3-2-1 Euler angles (the transpose of the Eq. 7 DCM)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    R = np.empty(phi.shape + (3, 3))
    R[..., 0, 0] = ct * cp
    R[..., 0, 1] = sf * st * cp - cf * sp
    R[..., 0, 2] = cf * st * cp + sf * sp
    R[..., 1, 0] = ct * sp
    R[..., 1, 1] = sf * st * sp + cf * cp
    R[..., 1, 2] = cf * st * sp - sf * cp
    R[..., 2, 0] = -st
    R[..., 2, 1] = sf * ct
    R[..., 2, 2] = cf * ct
    return R


@njit(cache=True)
def _step_kernel(
    x,
    pos,
    vel,
    xdot,
    u_cmd,
    u_out,
    gust,
    wind,
    AdT,
    BdT,
    GdT,
    AT,
    BT,
    GT,
    u_min,
    u_max,
    U0,
    W0,
    theta0,
    dt,
    euler,
    rates,
    vb_air,
    airspeed,
    f_body,
):
    """One ZOH step of the stacked Eq. 17 model + trapezoid kinematics, in place, n vehicles."""
    n = x.shape[0]
    g = GRAVITY_MPS2  # a module global: numba compiles it in as a constant
    xn = np.empty(9)
    for i in range(n):
        for k in range(4):
            v = u_cmd[i, k]
            if v < u_min[k]:
                v = u_min[k]
            elif v > u_max[k]:
                v = u_max[k]
            u_out[i, k] = v
        for j in range(9):
            acc = 0.0
            for k in range(9):
                acc += x[i, k] * AdT[k, j]
            for k in range(4):
                acc += u_out[i, k] * BdT[k, j]
            for k in range(3):
                acc += gust[i, k] * GdT[k, j]
            xn[j] = acc
        psi = xn[8]
        xn[8] = psi - 2.0 * np.pi * np.floor((psi + np.pi) / (2.0 * np.pi))
        for j in range(9):
            x[i, j] = xn[j]
        for j in range(9):
            acc = 0.0
            for k in range(9):
                acc += xn[k] * AT[k, j]
            for k in range(4):
                acc += u_out[i, k] * BT[k, j]
            for k in range(3):
                acc += gust[i, k] * GT[k, j]
            xdot[i, j] = acc
        phi = xn[7]
        theta = theta0 + xn[3]
        psi = xn[8]
        cf, sf = np.cos(phi), np.sin(phi)
        ct, st = np.cos(theta), np.sin(theta)
        cp, sp = np.cos(psi), np.sin(psi)
        ub = U0 + xn[0]
        vb = xn[4]
        wb = W0 + xn[1]
        vn = ct * cp * ub + (sf * st * cp - cf * sp) * vb + (cf * st * cp + sf * sp) * wb + wind[i, 0]
        ve = ct * sp * ub + (sf * st * sp + cf * cp) * vb + (cf * st * sp - sf * cp) * wb + wind[i, 1]
        vd = -st * ub + sf * ct * vb + cf * ct * wb + wind[i, 2]
        pos[i, 0] += 0.5 * dt * (vel[i, 0] + vn)
        pos[i, 1] += 0.5 * dt * (vel[i, 1] + ve)
        pos[i, 2] += 0.5 * dt * (vel[i, 2] + vd)
        vel[i, 0] = vn
        vel[i, 1] = ve
        vel[i, 2] = vd
        euler[i, 0] = phi
        euler[i, 1] = theta
        euler[i, 2] = psi
        p, q, r = xn[5], xn[2], xn[6]
        rates[i, 0] = p
        rates[i, 1] = q
        rates[i, 2] = r
        ua, va, wa = ub - gust[i, 0], vb - gust[i, 1], wb - gust[i, 2]
        vb_air[i, 0] = ua
        vb_air[i, 1] = va
        vb_air[i, 2] = wa
        airspeed[i] = np.sqrt(ua * ua + va * va + wa * wa)
        # specific force f = dV/dt + omega x V - g_body
        f_body[i, 0] = xdot[i, 0] + (q * wb - r * vb) + g * st
        f_body[i, 1] = xdot[i, 4] + (r * ub - p * wb) - g * sf * ct
        f_body[i, 2] = xdot[i, 1] + (p * vb - q * ub) - g * cf * ct


class AirframeDynamics:
    """Batched truth integrator for n vehicles at a fixed step ``dt_s``.

    ``truth`` is one ``TruthState`` whose arrays are updated in place at every step (no
    per-tick allocation); copy it (``truth.copy()``) to keep a snapshot.
    """

    def __init__(
        self,
        airframe: Airframe,
        n: int,
        dt_s: float,
        pos_ned_m: np.ndarray,
        heading_rad: np.ndarray,
        speed_offset_mps: np.ndarray | None = None,
    ) -> None:
        self.airframe = airframe
        self.n = n
        self.dt_s = dt_s
        A = block_diag(airframe.lon.A, airframe.lat.A)
        B = block_diag(airframe.lon.B, airframe.lat.B)
        G = -A[:, [IDX_U, IDX_V, IDX_W]]  # gust (u_g, v_g, w_g) as a disturbance input
        Ad, BGd = zoh(A, np.hstack([B, G]), dt_s)
        self._AT, self._BT, self._GT = A.T.copy(), B.T.copy(), G.T.copy()
        self._AdT = Ad.T.copy()
        self._BdT = BGd[:, :4].T.copy()
        self._GdT = BGd[:, 4:].T.copy()
        self.u_min = airframe.surface_min.astype(float)
        self.u_max = airframe.surface_max.astype(float)
        self.U0 = airframe.U0_mps
        self.theta0 = airframe.theta0_rad
        self.W0 = airframe.W0_mps

        self.x = np.zeros((n, 9))
        self.x[:, IDX_PSI] = heading_rad
        if speed_offset_mps is not None:
            self.x[:, IDX_U] = speed_offset_mps
        self.ticks = 0
        self.wind_ned = np.zeros((n, 3))
        self.gust_body = np.zeros((n, 3))
        self.u_applied = np.zeros((n, 4))
        self._xdot = np.zeros((n, 9))
        self.truth = TruthState(
            time_s=0.0,
            pos_ned_m=np.array(pos_ned_m, dtype=float).reshape(n, 3).copy(),
            vel_ned_mps=np.zeros((n, 3)),
            airspeed_mps=np.zeros(n),
            euler_rad=np.zeros((n, 3)),
            body_rates_rps=np.zeros((n, 3)),
            specific_force_body_mps2=np.zeros((n, 3)),
            vel_body_air_mps=np.zeros((n, 3)),
        )
        self._refresh_truth()

    @property
    def time_s(self) -> float:
        return self.truth.time_s

    @property
    def pos(self) -> np.ndarray:
        return self.truth.pos_ned_m

    def _refresh_truth(self) -> None:
        """Fill the truth arrays from x without moving (a zero-length step)."""
        t = self.truth
        saved = t.pos_ned_m.copy()
        x0 = self.x.copy()
        AdT = np.eye(9)
        zeros = np.zeros_like(self._BdT)
        _step_kernel(
            self.x,
            t.pos_ned_m,
            t.vel_ned_mps,
            self._xdot,
            self.u_applied,
            self.u_applied,
            self.gust_body,
            self.wind_ned,
            AdT,
            zeros,
            np.zeros_like(self._GdT),
            self._AT,
            self._BT,
            self._GT,
            self.u_min,
            self.u_max,
            self.U0,
            self.W0,
            self.theta0,
            0.0,
            t.euler_rad,
            t.body_rates_rps,
            t.vel_body_air_mps,
            t.airspeed_mps,
            t.specific_force_body_mps2,
        )
        self.x[:] = x0
        t.pos_ned_m[:] = saved

    def step(
        self, surf: np.ndarray, wind_ned: np.ndarray | None = None, gust_body: np.ndarray | None = None
    ) -> np.ndarray:
        """Advance one period with surface commands (n, 4) held; returns what was applied."""
        if wind_ned is not None:
            self.wind_ned[:] = wind_ned
        if gust_body is not None:
            self.gust_body[:] = gust_body
        t = self.truth
        _step_kernel(
            self.x,
            t.pos_ned_m,
            t.vel_ned_mps,
            self._xdot,
            np.asarray(surf, dtype=float),
            self.u_applied,
            self.gust_body,
            self.wind_ned,
            self._AdT,
            self._BdT,
            self._GdT,
            self._AT,
            self._BT,
            self._GT,
            self.u_min,
            self.u_max,
            self.U0,
            self.W0,
            self.theta0,
            self.dt_s,
            t.euler_rad,
            t.body_rates_rps,
            t.vel_body_air_mps,
            t.airspeed_mps,
            t.specific_force_body_mps2,
        )
        self.ticks += 1
        t.time_s = self.ticks * self.dt_s
        return self.u_applied
