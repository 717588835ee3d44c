"""The total potential, its gradient and the desired velocity field (Eqs. 1-3 in 3-D).

``v_i = -grad_i (F^S + F^R_i + F^P_i) + u_c (cos chi, sin chi, 0)``: the steering term of Eq. 6
through the pattern coordinate of Eq. 7, the repulsion of Eq. 8 and the optional plane hold,
plus the virtual leader's velocity (Eq. 2), with the exact, vectorised and KD-cutoff paths
described in "Scale (repulsion)" of the ``gcs.potential`` package docstring; and the moving
formation centre (virtual leader) itself.
"""

from __future__ import annotations

import math

import numpy as np

from gcs.potential.pattern import Pattern, _as_positions, _rotated
from gcs.potential.repulsion import _repulsion, _repulsion_cutoff, _repulsion_exact
from gcs.potential.steering import steering_potential

# Largest n for the plain-float kernel of velocity_field (measured with
# tools/bench_potential.py: it beats the numpy path up to about this n on the dev machine).
_SCALAR_MAX_N = 10


def total_potential(positions, pattern: Pattern) -> np.ndarray:
    """Per-vehicle F^S(rho_i) + F^R_i (+ F^P_i if ``pattern.plane_hold``), shape (n,).

    ``positions`` (n, 3): local NED metres relative to the formation centre. The repulsion uses
    the exact sum for n <= ``pattern.all_pairs_max_n`` and the cutoff above (see module doc).
    The derivative of element i with respect to r_i is ``total_gradient(...)[i]``.
    """
    pos = _as_positions(positions)
    p = pattern
    d = p._derived
    rp = _rotated(pos, d)
    x = rp[:, 0]
    rho = d.T0 * np.hypot(x, rp[:, 1]) + d.T1 * x
    out = steering_potential(rho, p.rho_d, p.mu, p.C_h, p.C_e, p.L_e)
    if d.C_p:
        z = rp[:, 2]
        out = out + d.C_p * np.sqrt(z * z + 1.0)
    out = out + _repulsion(pos, p.C_r, p.L_r, p.cutoff_for(pos.shape[0]), True, False)[0]
    return out


def _attractive_gradient(pos: np.ndarray, p: Pattern) -> np.ndarray:
    """grad_i (F^S + F^P) with respect to r_i, (n, 3), analytic."""
    d = p._derived
    rp = _rotated(pos, d)
    x = rp[:, 0]
    y = rp[:, 1]
    l = np.hypot(x, y)
    rho = d.T0 * l + d.T1 * x
    e = rho - p.rho_d
    ee = e * e
    dF = e * (p.C_h / np.sqrt(ee + 1.0) - d.k * np.exp(ee * (-1.0 / p.L_e)))  # dF^S/drho
    g = np.empty_like(rp)
    if d.T0 != 0.0:
        # d rho / d(x', y') = T0 (x', y') / l + (T1, 0); the l-part is 0 at l = 0 (convention).
        s = np.divide(dF * d.T0, l, out=np.zeros_like(l), where=l > 0.0)
        g[:, 0] = s * x + dF * d.T1
        g[:, 1] = s * y
    else:
        g[:, 0] = dF * d.T1
        g[:, 1] = 0.0
    if d.C_p:
        z = rp[:, 2]
        g[:, 2] = d.C_p * z / np.sqrt(z * z + 1.0)
    else:
        g[:, 2] = 0.0
    # r' = R r, so grad_r = R^T grad_r'; row-wise g_r = g' @ R.
    return g if d.flat else g @ d.R


def total_gradient(positions, pattern: Pattern) -> np.ndarray:
    """grad_i (F^S + F^R_i [+ F^P_i]) with respect to r_i, shape (n, 3), analytic."""
    pos = _as_positions(positions)
    g = _attractive_gradient(pos, pattern)
    rep = _repulsion(pos, pattern.C_r, pattern.L_r, pattern.cutoff_for(pos.shape[0]), False, True)[1]
    return g + rep


def velocity_field(positions, pattern: Pattern) -> np.ndarray:
    """Desired velocity of each vehicle over ground, shape (n, 3), NED [m/s] (Eqs. 1-3, 3-D).

    ``v_i = -grad_i F^S(rho_i) - grad_i F^R_i - grad_i F^P_i + u_c (cos chi, sin chi, 0)``

    Terms
    -----
    - ``-grad_i F^S(rho_i)``: Eq. 6 through Eq. 7; in-plane part set to 0 on the formation axis
      (l_i = 0) where grad l is undefined.
    - ``-grad_i F^R_i``: Eq. 8, gradient of vehicle i's own repulsion sum only (Eq. 1); exact
      for n <= ``pattern.all_pairs_max_n``, else pairs within r_c (error bound in the module
      doc, ``cutoff_error_bound``). Coincident pairs contribute 0.
    - ``-grad_i F^P_i`` (optional, ``pattern.plane_hold``, default on; extension beyond the
      paper): ``F^P = C_p sqrt(z'^2 + 1)``, holds the rotated plane z' = 0 (altitude hold on the
      centre's altitude for a flat pattern). Its pull saturates at C_p m/s.
    - ``u_c (cos chi, sin chi, 0)``: the formation centre's velocity, ``u_c = speed_mps``,
      ``chi = course_deg`` (Eq. 2 adds u_c along x = north when chi = 0). v_z = -dF/dz (z down).

    ``positions`` (n, 3) are NED metres relative to the moving formation centre
    (``formation_centre``). Speed and heading commands (Eqs. 4-5) are the guidance module's job.
    """
    pos = _as_positions(positions)
    p = pattern
    n = pos.shape[0]
    if n <= _SCALAR_MAX_N:
        v = _velocity_scalar(pos, p)
        return v if p.C_s == 0.0 else v + ring_spacing_velocity(pos, p)
    v = _attractive_gradient(pos, p)
    if n > 1 and p.C_r != 0.0:
        if n <= p.all_pairs_max_n:
            v += _repulsion_exact(pos, p.C_r, p.L_r, False, True)[1]
        else:
            v += _repulsion_cutoff(pos, p.C_r, p.L_r, p._derived.cutoff_m, False, True)[1]
    np.negative(v, out=v)
    v += p._derived.drift
    if p.C_s != 0.0:
        v += ring_spacing_velocity(pos, p)
    return v


def ring_spacing_velocity(positions, pattern: Pattern) -> np.ndarray:
    """The ring spacing term (``Pattern.C_s``), shape (n, 3), NED [m/s].

    For a ring (T = [1 0], rho_d > 0) and n >= 2: with theta_i each vehicle's angle in the
    formation plane about the centre, sorted around the ring, ``g+`` the angular gap to the
    next vehicle and ``g-`` to the previous one, vehicle i moves along the ring (tangent
    ``(-y', x') / l`` in the plane) at ``w = C_s l_i (g+ - g-) / 2``, bounded as the steering
    term's radial pull is, at C_h: ``w / sqrt(1 + (w / C_h)^2)``. On angles this is the
    consensus ``theta_i' = C_s (theta_{i+1} - 2 theta_i + theta_{i-1}) / 2``, whose fixed point
    is every gap 2 pi / n (even spacing) and whose slowest mode decays at
    ``C_s (1 - cos(2 pi / n))`` (n = 3: 1.5 C_s). It moves no vehicle off the ring and vanishes
    on an evenly spaced one. Zero for any other pattern, a vehicle on the axis, or C_s = 0.
    """
    pos = _as_positions(positions)
    p = pattern
    n = pos.shape[0]
    out = np.zeros((n, 3))
    d = p._derived
    if p.C_s == 0.0 or n < 2 or d.T1 != 0.0 or d.T0 == 0.0 or p.rho_d <= 0.0:
        return out
    rp = _rotated(pos, d)
    x, y = rp[:, 0], rp[:, 1]
    l = np.hypot(x, y)
    theta = np.arctan2(y, x)
    order = np.argsort(theta, kind="stable")
    th = theta[order]
    ahead = np.roll(th, -1) - th
    ahead[-1] += 2.0 * np.pi
    behind = np.roll(ahead, 1)
    speed = np.empty(n)
    speed[order] = 0.5 * p.C_s * (ahead - behind)
    safe = np.where(l > 0.0, l, 1.0)
    t = np.zeros((n, 3))
    t[:, 0] = np.where(l > 0.0, -y / safe, 0.0)
    t[:, 1] = np.where(l > 0.0, x / safe, 0.0)
    raw = speed * l
    if p.C_h > 0.0:  # bounded as the steering term's radial pull is: at C_h m/s
        raw = raw / np.sqrt(1.0 + (raw / p.C_h) ** 2)
    out = raw[:, None] * t
    return out if d.flat else out @ d.R


def _velocity_scalar(pos: np.ndarray, p: Pattern) -> np.ndarray:
    """``velocity_field`` for a handful of vehicles, in plain floats.

    The same formulas as the vectorised path (exact all-pairs repulsion, same conventions at
    l = 0 and r_ij = 0); at n = 3 numpy's per-call overhead (about 1-4 us per ufunc here)
    would dominate, so this loop is several times faster. Tests check both paths agree.
    """
    d = p._derived
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = d.R9
    T0, T1, k, C_p = d.T0, d.T1, d.k, d.C_p
    rho_d, C_h, inv_Le = p.rho_d, p.C_h, 1.0 / p.L_e
    ux, uy, uz = d.drift.tolist()
    flat = d.flat
    sqrt, exp = math.sqrt, math.exp
    rows = pos.tolist()
    out = []
    for a, b, c in rows:
        if flat:
            x, y, z = a, b, c
        else:
            x = R00 * a + R01 * b + R02 * c
            y = R10 * a + R11 * b + R12 * c
            z = R20 * a + R21 * b + R22 * c
        l = sqrt(x * x + y * y)
        e = T0 * l + T1 * x - rho_d
        ee = e * e
        dF = e * (C_h / sqrt(ee + 1.0) - k * exp(-ee * inv_Le))
        if T0 != 0.0 and l > 0.0:
            s = dF * T0 / l
            gx = s * x + dF * T1
            gy = s * y
        else:
            gx = dF * T1
            gy = 0.0
        gz = C_p * z / sqrt(z * z + 1.0) if C_p else 0.0
        if not flat:
            gx, gy, gz = (
                R00 * gx + R10 * gy + R20 * gz,
                R01 * gx + R11 * gy + R21 * gz,
                R02 * gx + R12 * gy + R22 * gz,
            )
        out.append([ux - gx, uy - gy, uz - gz])
    n = len(rows)
    if n > 1 and p.C_r != 0.0:
        cr_lr, inv_Lr = p.C_r / p.L_r, 1.0 / p.L_r
        for i in range(n):
            xi, yi, zi = rows[i]
            vi = out[i]
            for j in range(i + 1, n):
                xj, yj, zj = rows[j]
                dx, dy, dz = xi - xj, yi - yj, zi - zj
                r = sqrt(dx * dx + dy * dy + dz * dz)
                if r > 0.0:
                    w = cr_lr * exp(-r * inv_Lr) / r  # -grad_i pushes i away from j
                    vj = out[j]
                    vi[0] += w * dx
                    vi[1] += w * dy
                    vi[2] += w * dz
                    vj[0] -= w * dx
                    vj[1] -= w * dy
                    vj[2] -= w * dz
    return np.array(out, dtype=np.float64).reshape(n, 3)


# --------------------------------------------------------------------------------------------
# Moving formation centre (virtual leader)
# --------------------------------------------------------------------------------------------


def formation_centre(t_s, pattern: Pattern, centre0=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Virtual-leader position at time ``t_s``: ``centre0 + u_c t (cos chi, sin chi, 0)`` (NED m).

    Valid while ``speed_mps`` and ``course_deg`` are constant since ``centre0`` (t = 0). For a
    schedule whose phases change speed or course, carry the centre across phases with
    ``advance_centre``. ``t_s`` may be an array (shape (T,)); the result is then (T, 3).
    Positions given to ``velocity_field`` are ``r_ned - formation_centre(...)``.
    """
    c0 = np.asarray(centre0, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    return c0 + t[..., None] * pattern._derived.drift if t.ndim else c0 + float(t) * pattern._derived.drift


def advance_centre(centre, dt_s: float, pattern: Pattern) -> np.ndarray:
    """Virtual-leader position ``dt_s`` seconds later, moving at this pattern's u_c and course."""
    return np.asarray(centre, dtype=np.float64) + float(dt_s) * pattern._derived.drift
