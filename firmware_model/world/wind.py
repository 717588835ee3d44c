"""Wind: an optional steady wind plus Dryden turbulence, for n vehicles (not in the paper's runs).

The paper's scenario has no wind (ERRATA "Scenario"); this model is for robustness runs. It
owns the air-mass motion that ``dynamics.py`` adds to the vehicles' truth: the steady part moves
the track (NED), the gust part is the body-axis air velocity perturbation (u_g, v_g, w_g) that
the aerodynamics see.

Dryden, MIL-F-8785C / MIL-HDBK-1797 **low-altitude** form (10 ft < h < 1000 ft), h in feet::

    L_w = h,     L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

with W20 the wind speed at 20 ft: 15 kt light, 30 kt moderate, 45 kt severe. Shaping filters
(T = L / V, V the vehicle's airspeed)::

    H_u(s) ~ 1 / (1 + T_u s)                       R_u(tau) = sigma_u^2 exp(-tau/T_u)
    H_v(s), H_w(s) ~ (1 + sqrt(3) T s) / (1 + T s)^2   R(tau) = sigma^2 (1 - tau/(2T)) exp(-tau/T)

normalised so that each component's variance is sigma^2. The second-order filters are realised
as two cascaded lags z1, z2 with output sqrt(3) z1 + (1 - sqrt(3)) z2, and every filter is
discretised *exactly* for the step dt (transition matrix and process-noise covariance in closed
form, a series for tiny dt/T), so the statistics do not depend on the step. The coefficients
are recomputed only when a vehicle's airspeed has moved by more than ``recompute_tol`` since
the last computation (they depend on V through T = L/V). The gusts are applied along the body
axes (u along x, v along y, w along z), the usual simplification for a small aircraft.
Rotational gust components (p_g, q_g, r_g) are not modelled.

Sans-IO: ``WindModel(params, n, rng).sample(now_s, airspeed_mps, dt_s)``; the state is the
filters', randomness the Generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from link.validate import Check

FT = 0.3048
KNOT_MPS = 1852.0 / 3600.0
W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}  # MIL-F-8785C 3.7.3.4
LOW_ALTITUDE_RANGE_M = (10.0 * FT, 1000.0 * FT)
SQRT3 = math.sqrt(3.0)


@dataclass(frozen=True)
class WindParams:
    """Steady wind and turbulence. Defaults: no steady wind, light turbulence at 100 m."""

    steady_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # air-mass velocity, NED
    intensity: str = "light"  # none | light | moderate | severe (MIL-F-8785C W20)
    altitude_m: float = 100.0  # height above ground for the low-altitude scale lengths
    w20_mps: float | None = None  # overrides the intensity's W20 (wind speed at 20 ft)
    recompute_tol: float = 0.01  # relative airspeed change that triggers new filter coefficients
    min_airspeed_mps: float = 1.0  # T = L / max(V, this)

    def __post_init__(self) -> None:
        check = Check(self, "WindParams.")
        check.one_of("intensity", tuple(W20_KT))
        lo, hi = LOW_ALTITUDE_RANGE_M
        check.rule(
            lo <= self.altitude_m <= hi,
            f"altitude_m must be within {lo:.2f}..{hi:.1f} m (the Dryden low-altitude "
            f"model, 10..1000 ft); got {self.altitude_m}",
            "altitude_m",
        )
        check.number("w20_mps", ge=0, optional=True)
        check.vector("steady_ned_mps", 3, "north, east, down, m/s")
        check.non_negative("recompute_tol")
        check.positive("min_airspeed_mps")

    @property
    def w20(self) -> float:
        return self.w20_mps if self.w20_mps is not None else W20_KT[self.intensity] * KNOT_MPS

    def scales(self) -> dict[str, float]:
        """Scale lengths (m) and intensities (m/s) at ``altitude_m``."""
        h = self.altitude_m / FT
        k = 0.177 + 0.000823 * h
        sigma_w = 0.1 * self.w20
        return {
            "L_u_m": h / k**1.2 * FT,
            "L_v_m": h / k**1.2 * FT,
            "L_w_m": h * FT,
            "sigma_u_mps": sigma_w / k**0.4,
            "sigma_v_mps": sigma_w / k**0.4,
            "sigma_w_mps": sigma_w,
        }


def _lag2_integrals(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """I_m(h) = int_0^h s^m exp(-2 s) ds for m = 0, 1, 2 (closed form; series for small h)."""
    e = np.exp(-2.0 * h)
    i0 = 0.5 * (1.0 - e)
    i1 = 0.25 * (1.0 - e * (1.0 + 2.0 * h))
    i2 = 0.25 * (1.0 - e * (1.0 + 2.0 * h + 2.0 * h * h))
    small = h < 1e-2
    if np.any(small):
        hs = h[small]
        s0 = np.zeros_like(hs)
        s1 = np.zeros_like(hs)
        s2 = np.zeros_like(hs)
        term = np.ones_like(hs)  # (-2)^k / k!
        for k in range(12):
            s0 += term * hs ** (k + 1) / (k + 1)
            s1 += term * hs ** (k + 2) / (k + 2)
            s2 += term * hs ** (k + 3) / (k + 3)
            term = term * (-2.0) / (k + 1)
        i0[small], i1[small], i2[small] = s0, s1, s2
    return i0, i1, i2


class WindModel:
    """Steady wind + Dryden gusts for n vehicles (module docstring)."""

    def __init__(self, params: WindParams, n: int, rng: np.random.Generator) -> None:
        if n < 1:
            raise ValueError(f"WindModel needs n >= 1; got {n}")
        self.params = params
        self.n = n
        self.rng = rng
        sc = params.scales()
        self.L = np.array([sc["L_u_m"], sc["L_v_m"], sc["L_w_m"]])
        self.sigma = np.array([sc["sigma_u_mps"], sc["sigma_v_mps"], sc["sigma_w_mps"]])
        self.steady = np.broadcast_to(np.asarray(params.steady_ned_mps, dtype=float), (n, 3))
        self._u = np.zeros(n)  # first-order state of u_g
        self._z = np.zeros((n, 2, 2))  # [component v/w, lag z1/z2]
        self._V = None  # airspeed the coefficients were computed for
        self._dt = None
        self.gust_body = np.zeros((n, 3))

    def _coefficients(self, V: np.ndarray, dt: float) -> None:
        T = self.L[None, :] / V[:, None]  # (n, 3)
        a = np.exp(-dt / T)  # lag pole over one step
        self._a = a
        self._b_u = self.sigma[0] * np.sqrt(1.0 - a[:, 0] ** 2)
        h = dt / T[:, 1:]  # (n, 2)
        i0, i1, i2 = _lag2_integrals(h.ravel())
        l11 = np.sqrt(i0)
        l21 = i1 / l11
        l22 = np.sqrt(np.maximum(i2 - l21 * l21, 0.0))
        shape = h.shape
        s = self.sigma[1:][None, :]
        # z[k+1] = a [[1, 0], [h, 1]] z[k] + sigma chol(Q) w,  Q in units of sigma^2
        self._h = h
        self._l11 = l11.reshape(shape) * s
        self._l21 = l21.reshape(shape) * s
        self._l22 = l22.reshape(shape) * s
        self._V = V.copy()
        self._dt = dt

    def _stationary_start(self) -> None:
        """Draw the filter states from their stationary distribution (first sample)."""
        w = self.rng.standard_normal((self.n, 5))
        self._u = self.sigma[0] * w[:, 0]
        # stationary covariance of (z1, z2) in units of sigma^2: [[1/2, 1/4], [1/4, 1/4]]
        c11, c21, c22 = math.sqrt(0.5), 0.25 / math.sqrt(0.5), math.sqrt(0.25 - 0.125)
        s = self.sigma[1:][None, :]
        self._z[:, :, 0] = s * c11 * w[:, 1:3]
        self._z[:, :, 1] = s * (c21 * w[:, 1:3] + c22 * w[:, 3:5])

    def sample(self, now_s: float, airspeed_mps: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance the gusts by ``dt_s`` at the vehicles' airspeeds; returns
        (wind_ned_mps (n, 3) steady part, gust_body_mps (n, 3) [u_g, v_g, w_g])."""
        if not dt_s > 0:
            raise ValueError(f"WindModel.sample: dt_s must be > 0; got {dt_s}")
        V = np.maximum(np.asarray(airspeed_mps, dtype=float).reshape(self.n), self.params.min_airspeed_mps)
        first = self._V is None
        if first or dt_s != self._dt or np.any(np.abs(V - self._V) > self.params.recompute_tol * self._V):
            self._coefficients(V, dt_s)
        if first:
            self._stationary_start()
        else:
            w = self.rng.standard_normal((self.n, 5))
            a = self._a
            self._u = a[:, 0] * self._u + self._b_u * w[:, 0]
            z1, z2 = self._z[:, :, 0], self._z[:, :, 1]
            ab = a[:, 1:]
            z2n = ab * (self._h * z1 + z2) + self._l21 * w[:, 1:3] + self._l22 * w[:, 3:5]
            z1n = ab * z1 + self._l11 * w[:, 1:3]
            self._z[:, :, 0] = z1n
            self._z[:, :, 1] = z2n
        g = self.gust_body
        g[:, 0] = self._u
        g[:, 1:] = SQRT3 * self._z[:, :, 0] + (1.0 - SQRT3) * self._z[:, :, 1]
        return self.steady.copy(), g.copy()
