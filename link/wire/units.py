"""Units and scaling of the wire contract: ``thrust`` <-> commanded airspeed, ``time_boot_ms``,
the attitude quaternion (3-2-1 Euler) and local NED <-> WGS-84.

Part of the wire contract; the contract itself (messages, fields, profiles) is the ``link.wire``
package docstring.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import lru_cache

import numpy as np
import pymap3d

# -- thrust <-> commanded airspeed -------------------------------------------------------------
# Piecewise linear through three points: the firmware's speed limits at 0 and 1 (the command
# shaper clamps to the same range: ShaperParams.U_min_mps / U_max_mps, assumed values, checked
# equal by tests/link/test_wire.py) and trim at exactly 0.5. Why this shape:
# - the whole 0..1 range maps onto speeds the firmware can actually fly (no dead band);
# - a generic ground station's "half throttle" (MAVSDK examples, MAVProxy sliders) is trim,
#   12.5 m/s (Table 1 U0), so a tool that knows nothing of this contract still flies level;
# - it is monotonic and exactly invertible, and float32 thrust resolves ~1e-6 m/s.
AIRSPEED_MIN_MPS = 9.0  # assumed: above stall of the 290 g, 0.93 m-span airframe
AIRSPEED_TRIM_MPS = 12.5  # confirmed: paper Table 1, U0
AIRSPEED_MAX_MPS = 17.0  # assumed
THRUST_AT_TRIM = 0.5
_THRUST_POINTS = (0.0, THRUST_AT_TRIM, 1.0)
_AIRSPEED_POINTS = (AIRSPEED_MIN_MPS, AIRSPEED_TRIM_MPS, AIRSPEED_MAX_MPS)


def thrust_to_airspeed(thrust: float) -> float:
    """Commanded airspeed (m/s) for a SET_ATTITUDE_TARGET ``thrust`` in 0..1.

    Values outside 0..1 are clamped to the speed limits. Raises ValueError for NaN.
    """
    t = float(thrust)
    if math.isnan(t):
        raise ValueError("thrust is NaN")
    return float(np.interp(t, _THRUST_POINTS, _AIRSPEED_POINTS))


def airspeed_to_thrust(airspeed_mps: float) -> float:
    """``thrust`` (0..1) that commands ``airspeed_mps``; clamped to the speed limits."""
    u = float(airspeed_mps)
    if math.isnan(u):
        raise ValueError("airspeed_mps is NaN")
    return float(np.interp(u, _AIRSPEED_POINTS, _THRUST_POINTS))


def boot_ms(now_s: float) -> int:
    """``time_boot_ms`` for a clock reading in seconds: whole milliseconds, wrapped to uint32;
    a (never expected) negative reading is clamped to 0."""
    return round(max(0.0, float(now_s)) * 1000) & 0xFFFFFFFF


# -- attitude ------------------------------------------------------------------------------------
def euler_to_quaternion(
    phi_rad: float, theta_rad: float, psi_rad: float
) -> tuple[float, float, float, float]:
    """[w, x, y, z] of the 3-2-1 rotation (yaw psi, then pitch theta, then roll phi), body in NED."""
    cf, sf = math.cos(phi_rad / 2), math.sin(phi_rad / 2)
    ct, st = math.cos(theta_rad / 2), math.sin(theta_rad / 2)
    cp, sp = math.cos(psi_rad / 2), math.sin(psi_rad / 2)
    return (
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    )


def quaternion_to_euler(q: Iterable[float]) -> tuple[float, float, float]:
    """(phi, theta, psi) in rad from [w, x, y, z]; psi in (-pi, pi].

    The quaternion is normalised first. Raises ValueError when it is not finite or its norm is
    outside 0.5..1.5 (not an attitude: a ground station bug, not rounding).
    """
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or not 0.5 <= norm <= 1.5:
        raise ValueError(f"quaternion norm {norm!r} is not a rotation")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


def ned_to_geodetic(
    pos_ned_m: Iterable[float], origin_lla: tuple[float, float, float]
) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m MSL) of a local NED point relative to the fleet origin (pymap3d)."""
    n, e, d = (float(v) for v in pos_ned_m)
    lat, lon, alt = pymap3d.ned2geodetic(n, e, d, *origin_lla)
    return float(lat), float(lon), float(alt)


@lru_cache(maxsize=64)
def _origin_ecef(lat0: float, lon0: float, h0: float) -> tuple[float, float, float]:
    x, y, z = pymap3d.geodetic2ecef(lat0, lon0, h0)
    return x, y, z


# WGS-84 as pymap3d has it (Ellipsoid.from_name("wgs84")): its geodetic2ecef's constants
_WGS84_A = 6378137.0
_WGS84_B = 6356752.31424518


@lru_cache(maxsize=64)
def _origin_rotation(lat0: float, lon0: float) -> tuple[float, float, float, float]:
    """cos and sin of the origin's latitude and longitude (pymap3d.uvw2enu's, once per origin)."""
    la, lo = math.radians(lat0), math.radians(lon0)
    return math.cos(la), math.sin(la), math.cos(lo), math.sin(lo)


def _geodetic2ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """``pymap3d.geodetic2ecef`` on WGS-84 for one point, its steps in its order on Python floats
    (``math`` for its numpy scalar calls, numpy's hypot: the same bits, a third of the time)."""
    a, b = _WGS84_A, _WGS84_B
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    cl, sl = math.cos(lat), math.sin(lat)
    n = a**2 / float(np.hypot(a * cl, b * sl))
    return (n + alt_m) * cl * math.cos(lon), (n + alt_m) * cl * math.sin(lon), (n * (b / a) ** 2 + alt_m) * sl


def geodetic_to_ned(
    lat_deg: float, lon_deg: float, alt_m: float, origin_lla: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Local NED (m) relative to the fleet origin of a WGS-84 point (pymap3d's answer).

    ``pymap3d.geodetic2ned``'s own steps (the point's ECEF minus the origin's, rotated into the
    origin's ENU), with the origin's ECEF and rotation computed once per origin, and the point's
    ECEF on Python floats (:func:`_geodetic2ecef`) when it is a geodetic point (finite, latitude
    and longitude in range): the station converts every position report, and these are the same
    calls on the same numbers (``tests/link/test_wire_edges.py`` holds them bit for bit)."""
    lat0, lon0, h0 = origin_lla
    if -90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0 and math.isfinite(alt_m):
        x1, y1, z1 = _geodetic2ecef(float(lat_deg), float(lon_deg), float(alt_m))
    else:  # not a point on the Earth: pymap3d's numpy answer (NaN where it has one), as ever
        x1, y1, z1 = pymap3d.geodetic2ecef(lat_deg, lon_deg, alt_m)
    x2, y2, z2 = _origin_ecef(lat0, lon0, h0)
    u, v, w = x1 - x2, y1 - y2, z1 - z2
    cla, sla, clo, slo = _origin_rotation(lat0, lon0)
    t = clo * u + slo * v
    east = -slo * u + clo * v
    up = cla * t + sla * w
    north = -sla * t + cla * w
    return float(north), float(east), float(-up)
