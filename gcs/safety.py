"""The safety distance: how close two vehicles' reported positions may come before their true
positions may touch, as a bound (95 %), from the vehicles' published span and GPS error model.

Two vehicles touch when their centres are closer than a wingspan. The station sees positions
from the vehicles' reports, so it must keep the reported distance above the span plus what
the reports of two vehicles can differ from the truth of the two: the **relative error**
``d = g_i - g_j`` of their position errors ``g``. The safety distance is

    safety = span + R95(d),

with ``R95`` the radius of the sphere that holds ``d`` with probability 0.95 (3-D: the pattern
may put two vehicles apart in any direction). It is not a CEP, which is a median.

The GPS model (``firmware_model/sensors/gps.py``; its parameters reach the station as the
vehicle's facts, :class:`GpsErrorModel`): each receiver's error is a fleet-common part, variance
``common_fraction`` x the total, plus an own part, variance ``(1 - common_fraction)`` x the
total, independent per axis (north, east, down) with total 1-sigma ``sigma_ned_m``. Between two
receivers of one fleet the common part cancels, and the own parts (correlation ``rho`` between
the two receivers' own parts; 0 in the model) leave per axis

    var(d_a) = sigma_own_i,a^2 + sigma_own_j,a^2 - 2 rho sigma_own_i,a sigma_own_j,a
               + (q_i,a^2 + q_j,a^2) / 12,
    sigma_own,a^2 = (1 - common_fraction) sigma_a^2,

the last term the two fixes' quantization (step ``q`` per axis, uniform and independent; the
EB-85A's NMEA 0.185 m of latitude and 0.1 m of altitude), which alone is what two receivers
differ by with ``common_fraction = 1``.

A vehicle without GPS error (ideal sensors: it reports its truth) contributes nothing but its
position report's own error (``position_report_error_m``, a bound: the report's resolution),
which is added to R95 as a bound. Between a vehicle with GPS and one without, nothing cancels:
the first one's whole error (common and own) is relative error.

``R95`` of a zero-mean Gaussian with independent axes of sigmas ``(s1, s2, s3)`` is found by
Brent's method on ``P(|d| <= R)``, computed by Gauss-Legendre quadrature of the Gaussian over the
two last axes with the first one's probability in closed form (erf); for ``s = (s, s, 0)`` it
is ``s sqrt(-2 ln 0.05) = 2.448 s``. For the paper's EB-85A (2.6 m CEP, vertical 1.5 x,
common fraction 0.957, own parts independent): sigma_own = 0.456 m per horizontal axis and
0.684 m vertically, relative 0.650 / 0.650 / 0.969 m with the quantization, R95 = 2.21 m
(horizontal alone: 1.59 m), and with the 0.93 m span and the reports' 0.016 m a safety
distance of 3.15 m.

Sans-IO; :func:`safety_distance` is a function of (span, GPS model, report error) per vehicle,
so facts published per vehicle plug in unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

PROBABILITY = 0.95
_NODES = 48  # Gauss-Legendre nodes per axis: R95 to better than 1e-6 relative


@dataclass(frozen=True)
class GpsErrorModel:
    """A receiver's position error model, as a vehicle publishes it.

    ``sigma_ned_m``: total 1-sigma per axis (north, east, down) [m]; ``common_fraction``: the
    variance fraction shared by every receiver of the fleet; ``own_correlation``: the
    correlation between two receivers' own parts (0: independent).
    """

    sigma_ned_m: tuple[float, float, float]
    common_fraction: float
    own_correlation: float = 0.0
    resolution_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the fix's quantization step per axis

    @property
    def own_sigma_ned_m(self) -> np.ndarray:
        return np.asarray(self.sigma_ned_m, dtype=float) * math.sqrt(max(0.0, 1.0 - self.common_fraction))


def relative_sigma_ned_m(a: GpsErrorModel | None, b: GpsErrorModel | None) -> np.ndarray:
    """Per-axis 1-sigma of the difference of two vehicles' GPS errors (module docstring)."""
    if a is None and b is None:
        return np.zeros(3)
    if a is None or b is None:  # nothing cancels against a vehicle that reports its truth
        return np.asarray((a or b).sigma_ned_m, dtype=float)
    sa, sb = a.own_sigma_ned_m, b.own_sigma_ned_m
    rho = min(a.own_correlation, b.own_correlation)
    quant = (
        np.asarray(a.resolution_ned_m, dtype=float) ** 2 + np.asarray(b.resolution_ned_m, dtype=float) ** 2
    ) / 12.0
    return np.sqrt(np.maximum(sa**2 + sb**2 - 2.0 * rho * sa * sb, 0.0) + quant)


def _gauss_legendre() -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(_NODES)
    return x, w


def _phi(x: np.ndarray, s: float) -> np.ndarray:
    return np.exp(-0.5 * (x / s) ** 2) / (s * math.sqrt(2.0 * math.pi))


def _inside(radius: float, s: np.ndarray) -> float:
    """P(|d| <= radius) for d ~ N(0, diag(s^2)), s sorted descending (s[0] > 0): the first
    axis in closed form, the others by Gauss-Legendre over the disc and interval they span."""
    x, w = _gauss_legendre()
    s1, s2, s3 = s
    if s3 > 0:  # z over [-R, R], then y over [-sqrt(R^2 - z^2), +]
        z = radius * x
        wz = radius * w * _phi(z, s3)
    else:
        z, wz = np.zeros(1), np.ones(1)
    ry = np.sqrt(np.maximum(radius**2 - z**2, 0.0))  # (k,)
    if s2 > 0:
        y = ry[:, None] * x[None, :]
        wy = ry[:, None] * w[None, :] * _phi(y, s2)
    else:
        y, wy = np.zeros((z.size, 1)), np.ones((z.size, 1))
    half = np.sqrt(np.maximum(ry[:, None] ** 2 - y**2, 0.0))
    from scipy.special import erf  # here: a fleet with no GPS error never needs scipy (0.2 s to import)

    return float(np.einsum("k,kj,kj->", wz, wy, erf(half / (s1 * math.sqrt(2.0)))))


@lru_cache(maxsize=256)
def _r95(s: tuple[float, float, float], p: float) -> float:
    arr = np.sort(np.asarray(s, dtype=float))[::-1]
    if arr[0] <= 0:
        return 0.0
    hi = 8.0 * float(np.linalg.norm(arr))
    from scipy.optimize import brentq  # here: see _inside

    return float(brentq(lambda r: _inside(r, arr) - p, 1e-9 * hi, hi, xtol=1e-10 * hi))


def radius_95_m(sigma_ned_m, probability: float = PROBABILITY) -> float:
    """Radius holding a zero-mean Gaussian with independent axes of these sigmas with the given
    probability (3-D; pass a 0 sigma for an axis that has no error)."""
    s = tuple(float(v) for v in np.abs(np.asarray(sigma_ned_m, dtype=float)))
    return _r95(s, float(probability))


@dataclass(frozen=True)
class SafetyDistance:
    """The safety distance and how it was found (module docstring)."""

    safety_m: float
    span_m: float  # the largest span of the fleet
    relative_m: float  # R95 of the worst pair's relative error plus their report errors
    relative_sigma_ned_m: tuple[float, float, float]  # that pair's per-axis 1-sigma
    report_error_m: float  # that pair's position-report errors, summed (a bound)
    common_fraction: float | None  # that pair's split (None: no GPS on either)
    probability: float = PROBABILITY

    def derivation(self) -> str:
        """The derivation in words and numbers, for ``gcs check``."""
        s = self.relative_sigma_ned_m
        if self.common_fraction is None and not any(s):
            gps = "no GPS error (ideal sensors: the vehicles report their truth)"
        else:
            gps = (
                f"relative error of two receivers per axis 1-sigma N {s[0]:.3f} / E {s[1]:.3f} / D {s[2]:.3f} m "
                f"(common fraction {self.common_fraction if self.common_fraction is not None else 0:.3g} cancels, "
                f"own parts add), its {self.probability:.0%} radius (3-D) "
                f"{self.relative_m - self.report_error_m:.2f} m"
            )
        return (
            f"safety distance {self.safety_m:.2f} m = wingspan {self.span_m:g} m + "
            f"{self.relative_m:.2f} m: {gps}; + position-report error {self.report_error_m:.3f} m"
        )


def safety_distance(facts) -> SafetyDistance:
    """The safety distance of a fleet from its vehicles' facts (``gcs.config.VehicleFacts``:
    ``wingspan_m``, ``gps_error_model()``, ``position_report_error_m``): the largest span plus
    the largest, over pairs of vehicles, R95 of their relative error plus their report errors."""
    facts = list(facts)
    span = max(float(f.wingspan_m) for f in facts)
    models = [(f.gps_error_model(), float(f.position_report_error_m)) for f in facts]
    pairs = [(models[i], models[j]) for i in range(len(models)) for j in range(i + 1, len(models))]
    if not pairs:  # one vehicle: no pair to keep apart; its own figures, for the record
        pairs = [(models[0], models[0])]
    best = None
    for (a, ra), (b, rb) in pairs:
        sig = relative_sigma_ned_m(a, b)
        rel = radius_95_m(sig) + ra + rb
        if best is None or rel > best[0]:
            if a is None and b is None:
                cf = None
            elif a is None or b is None:
                cf = 0.0  # nothing cancels against a vehicle without GPS
            else:
                cf = min(a.common_fraction, b.common_fraction)
            best = (rel, sig, ra + rb, cf)
    rel, sig, report, cf = best
    return SafetyDistance(
        safety_m=span + rel,
        span_m=span,
        relative_m=rel,
        relative_sigma_ned_m=tuple(float(v) for v in sig),
        report_error_m=report,
        common_fraction=cf,
    )
