"""The integer arithmetic of the SH7145F's estimator: Q formats, accelerometer attitude, the tick kernel.

What ``estimator_fixed.py`` (steps 1-3 of its docstring) runs on every loop tick, as an FPU-less
SH-2 would: the conversion of the float design (``estimator_design.py``) to fixed point
(:func:`q_matrix`, :func:`q_columns`, :func:`const_q`), the accelerometer attitude with the
centripetal and along-track compensation (:func:`accel_attitude_q16`, the numpy reference;
gravity g_b = a - f, ``phi_acc = atan2(g_y, g_z)``, ``theta_acc = asin(-g_x / g) - theta0``
with the integer ``atan2_q16`` / ``asin_q16``), and :func:`imu_kernel`, steps 1-3 for n
vehicles in one compiled pass with the same integer operations in the same order.

Fixed-point formats: states Q16.16 (int32 range; saturated when stored). The prediction matrix
[Ad; Bd] has one Q per output column, every gain matrix one Q per matrix, each with
``ceil(log2(terms))`` bits of headroom, so every 64-bit accumulation is overflow-free for any
int32 operands (see ``servo_fixed.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from firmware_model.firmware.fixed_point import (
    INT32_MAX,
    INT32_MIN,
    STATE_FRAC,
    asin_q16,
    asin_q16_nb,
    atan2_q16,
    atan2_q16_nb,
    frac_bits_for,
    to_q,
)
from firmware_model.world.airframe import Airframe
from link.units import GRAVITY_MPS2


def _headroom(terms: int) -> int:
    return max(1, math.ceil(math.log2(terms)))


def q_matrix(M: np.ndarray, terms: int) -> tuple[int, np.ndarray]:
    """One Q format for a whole (stack of) matrix, headroom for ``terms``-term sums."""
    f = frac_bits_for(float(np.max(np.abs(M))), headroom_bits=_headroom(terms))
    return f, to_q(M, f)


def q_columns(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Q format per column of M (its rows are the terms of each sum)."""
    h = _headroom(M.shape[0])
    f = np.array([frac_bits_for(float(np.max(np.abs(M[:, j]))), headroom_bits=h) for j in range(M.shape[1])])
    return f.astype(np.int64), np.stack([to_q(M[:, j], int(f[j])) for j in range(M.shape[1])], axis=1)


def const_q(x: float) -> tuple[int, int]:
    """A positive constant as (frac bits, int) with 30 significant bits."""
    f = frac_bits_for(abs(x), headroom_bits=1)
    return f, int(to_q(x, f))


@dataclass(frozen=True)
class AttitudeConstants:
    """Integer constants of :func:`accel_attitude_q16` (built from the airframe)."""

    U0_q: int  # Q16 m/s
    W0_q: int  # Q16 m/s, trim body w = U0 tan(theta0) (level trim, alpha0 = theta0)
    theta0_q: int  # Q16 rad
    invg_frac: int
    invg: int  # 1/g in Q(invg_frac)

    @classmethod
    def for_airframe(cls, airframe: Airframe) -> AttitudeConstants:
        f, inv = const_q(1.0 / GRAVITY_MPS2)
        U0, th0 = airframe.U0_mps, airframe.theta0_rad
        return cls(
            int(to_q(U0, STATE_FRAC)),
            int(to_q(U0 * math.tan(th0), STATE_FRAC)),
            int(to_q(th0, STATE_FRAC)),
            f,
            inv,
        )


def accel_attitude_q16(
    f_q: np.ndarray,
    x_hat: np.ndarray,
    ax_q: np.ndarray,
    c: AttitudeConstants,
    compensate: bool = True,
) -> np.ndarray:
    """(n, 2) [theta_acc (perturbation from theta0), phi_acc], Q16 rad, from the specific force.

    ``f_q`` (n, 3) Q16 m/s^2; ``x_hat`` (n, >= 9) Q16 state in INTERNAL order; ``ax_q`` (n,)
    the GPS along-track acceleration, Q16. Gravity g_b = a - f with
    a = (a_x, 0, 0) + omega x V_body (module docstring); ``compensate=False`` takes a = 0
    (the raw accelerometer attitude, for comparison).
    """
    if compensate:
        U = c.U0_q + x_hat[:, 0]
        p, q, w, v, r = (x_hat[:, i] for i in (4, 5, 6, 7, 8))
        W = c.W0_q + w
        h = 1 << 15
        gx = ax_q + ((q * W - r * v + h) >> 16) - f_q[:, 0]  # a_x + (q W - r v)
        gy = ((r * U - p * W + h) >> 16) - f_q[:, 1]  # r U - p W: centripetal V r
        gz = ((p * v - q * U + h) >> 16) - f_q[:, 2]  # p v - q U
    else:
        gx, gy, gz = -f_q[:, 0], -f_q[:, 1], -f_q[:, 2]
    phi = atan2_q16(gy, gz)
    s = (-gx * c.invg + (1 << (c.invg_frac - 1))) >> c.invg_frac  # sin(theta) = -g_x / g, Q16
    theta = asin_q16(s) - c.theta0_q
    return np.stack((theta, phi), axis=1)


@njit(cache=True)
def imu_kernel(
    counts,
    xe,
    Mpred,
    pred_frac,
    zero,
    kg,
    gyro_frac,
    L,
    gain_frac,
    full,
    acc_sum,
    acc_cnt,
    ka,
    accel_frac,
    U0_q,
    W0_q,
    th0_q,
    invg,
    invg_frac,
    ax,
    att,
    x_out,
):
    """Steps 1-3 of the module docstring for n vehicles in one compiled pass; the same integer
    operations, in the same order, as :meth:`FixedPointEstimator.step_reference`."""
    n = counts.shape[0]
    nx = x_out.shape[1]
    nin = xe.shape[1]
    xm = np.empty((n, nx), dtype=np.int64)
    nu = np.empty((n, 4), dtype=np.int64)
    hg = np.int64(1) << (gyro_frac - 1)
    for i in range(n):
        for j in range(nx):
            acc = np.int64(0)
            for k in range(nin):
                acc += xe[i, k] * Mpred[k, j]
            xm[i, j] = (acc + (np.int64(1) << (pred_frac[j] - 1))) >> pred_frac[j]
        for a in range(2):
            z = (((counts[i, a] << 16) - zero[i, a]) * kg + hg) >> gyro_frac
            nu[i, a] = z - xm[i, 4 + a] - xm[i, 9 + a]
        for a in range(3):
            acc_sum[i, a] += counts[i, 2 + a]
    m = 2
    if full:
        m = 4
        ha = np.int64(1) << (accel_frac - 1)
        gx = np.empty(n, dtype=np.int64)
        gy = np.empty(n, dtype=np.int64)
        gz = np.empty(n, dtype=np.int64)
        for i in range(n):
            f0 = ((((acc_sum[i, 0] << 16) // acc_cnt) - zero[i, 2]) * ka + ha) >> accel_frac
            f1 = ((((acc_sum[i, 1] << 16) // acc_cnt) - zero[i, 3]) * ka + ha) >> accel_frac
            f2 = ((((acc_sum[i, 2] << 16) // acc_cnt) - zero[i, 4]) * ka + ha) >> accel_frac
            U = U0_q + xm[i, 0]
            W = W0_q + xm[i, 6]
            p, q, v, r = xm[i, 4], xm[i, 5], xm[i, 7], xm[i, 8]
            gx[i] = ax[i] + ((q * W - r * v + (1 << 15)) >> 16) - f0
            gy[i] = ((r * U - p * W + (1 << 15)) >> 16) - f1
            gz[i] = ((p * v - q * U + (1 << 15)) >> 16) - f2
            acc_sum[i, 0] = 0
            acc_sum[i, 1] = 0
            acc_sum[i, 2] = 0
        phi = atan2_q16_nb(gy, gz)
        sn = (-gx * invg + (np.int64(1) << (invg_frac - 1))) >> invg_frac
        theta = asin_q16_nb(sn) - th0_q
        for i in range(n):
            att[i, 0] = theta[i]
            att[i, 1] = phi[i]
            nu[i, 2] = theta[i] - xm[i, 1]
            nu[i, 3] = phi[i] - xm[i, 2]
    hl = np.int64(1) << (gain_frac - 1)
    for i in range(n):
        for j in range(nx):
            acc = np.int64(0)
            for k in range(m):
                acc += nu[i, k] * L[k, j]
            v = xm[i, j] + ((acc + hl) >> gain_frac)
            x_out[i, j] = min(max(v, INT32_MIN), INT32_MAX)
