"""The EB-85A GPS module (Transystem, MediaTek family): 5 Hz fixes as its NMEA output carries them.

Owns the error model and the NMEA-resolution quantization of the fixes the autopilot and the
ground station see (paper Sec. IV / Table 6: 5 Hz, -158 dBm, "positional accuracy 2.6 m").

Error model (all per vehicle, batched over n):

- **Horizontal position**: a first-order Gauss-Markov process per axis (north, east),
  ``e[k+1] = a e[k] + sigma sqrt(1 - a^2) w``, a = exp(-dt / tau), drawn from its stationary
  distribution at start. GPS error is time-correlated, not white (hardware.md).
  **We read the paper's 2.6 m as CEP** (the 50 % circle, how MediaTek-family datasheets quote
  accuracy; assumed): per-axis sigma = CEP / 1.1774 = 2.21 m, since the radius of a circular
  Gaussian error has median sigma * sqrt(2 ln 2) = 1.1774 sigma. ``accuracy_is_cep = False``
  reads it as 1 sigma per axis instead.
- **Vertical**: the same process with sigma = 1.5 x the horizontal per-axis sigma (assumed).
- **Velocity**: white noise per fix on the true NED velocity (0.1 m/s per horizontal axis,
  assumed; independent of the position error), from which ground speed and course over ground
  are computed, as the module derives them from Doppler. Vertical velocity is not in
  GGA/RMC/VTG: the firmware takes it from successive (quantized) altitudes.
- **Latency**: a fix taken at ``time_s`` (its time of validity) becomes available
  ``latency_s`` later (assumed 0.1 s: module output delay plus the UART).

Quantization at NMEA resolution (assumed MediaTek formats, hardware.md): latitude ddmm.mmmm
and longitude dddmm.mmmm (0.0001 arcmin = 1/600000 deg, 0.185 m of latitude), altitude 0.1 m,
speed 0.01 kn, course 0.01 deg. The quantized latitude/longitude are converted back to local
NED (``pos_ned_m``), which is what the firmware and GLOBAL_POSITION_INT use.

Geodetic conversion: WGS-84 by pymap3d. pymap3d costs about 0.3 ms per call, too much for the
lockstep fleet, so :class:`LocalGeodetic` fits a cubic expansion of pymap3d's own conversion
about the fleet origin (both directions) once, and checks it: within +-5 km horizontally and
+-1 km vertically it agrees with pymap3d to about a micrometre. Points outside that box go
through pymap3d directly.

Sans-IO: :func:`gps_fix` is a pure function of truth, the parameters, the error state
(:class:`GpsState`) and a seeded Generator; :class:`GpsModel` adds the 5 Hz schedule and the
latency queue, driven by ``now_s``.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pymap3d
from numba import njit

from firmware_model.truth import TruthState

KNOT_MPS = 1852.0 / 3600.0
DEFAULT_ORIGIN_LLA = (35.0, 139.0, 0.0)  # assumed fleet origin (WGS-84 deg, deg, m): the paper gives no site
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))  # 1.1774: median radius of a 2-D Gaussian / sigma


@dataclass(frozen=True)
class GpsParams:
    """EB-85A. Each default says whether it is confirmed or assumed."""

    rate_hz: float = 5.0  # confirmed: paper Table 6
    accuracy_m: float = 2.6  # confirmed number (paper Table 6); its reading is below
    accuracy_is_cep: bool = True  # assumed: 2.6 m read as CEP (see module docstring)
    vertical_factor: float = 1.5  # assumed: vertical sigma / horizontal per-axis sigma
    correlation_time_s: float = 60.0  # assumed: Gauss-Markov time constant of position error
    velocity_sigma_mps: float = 0.1  # assumed: per horizontal axis, white per fix
    latency_s: float = 0.1  # assumed: time of validity -> available to the firmware
    phase_s: float = 0.0  # fix epochs at phase_s + k / rate_hz
    latlon_resolution_arcmin: float = 1e-4  # assumed: NMEA ddmm.mmmm / dddmm.mmmm
    alt_resolution_m: float = 0.1  # assumed: GGA altitude
    speed_resolution_kn: float = 0.01  # assumed: RMC/VTG speed
    course_resolution_deg: float = 0.01  # assumed: RMC/VTG course

    def __post_init__(self) -> None:
        for name in (
            "rate_hz",
            "accuracy_m",
            "correlation_time_s",
            "latlon_resolution_arcmin",
            "alt_resolution_m",
            "speed_resolution_kn",
            "course_resolution_deg",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"GpsParams.{name} must be > 0; got {getattr(self, name)}")
        for name in ("vertical_factor", "velocity_sigma_mps", "latency_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"GpsParams.{name} must be >= 0; got {getattr(self, name)}")

    @property
    def horizontal_sigma_m(self) -> float:
        """Per-axis 1-sigma of the horizontal error (2.6 / 1.1774 = 2.21 m as CEP)."""
        return self.accuracy_m / CEP_PER_SIGMA if self.accuracy_is_cep else self.accuracy_m

    @property
    def vertical_sigma_m(self) -> float:
        return self.vertical_factor * self.horizontal_sigma_m

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass
class GpsFix:
    """One fix for n vehicles (all vehicles share the module schedule)."""

    time_s: float  # time of validity
    available_s: float  # when the firmware has it (time_s + latency)
    lat_deg: np.ndarray  # (n,) quantized to 0.0001 arcmin
    lon_deg: np.ndarray  # (n,)
    alt_m: np.ndarray  # (n,) quantized to 0.1 m (height above the ellipsoid, origin-relative datum)
    pos_ned_m: np.ndarray  # (n, 3) the quantized fix converted back to local NED
    ground_speed_mps: np.ndarray  # (n,) quantized to 0.01 kn
    course_rad: np.ndarray  # (n,) course over ground in [0, 2 pi), quantized to 0.01 deg
    vel_ned_mps: np.ndarray  # (n, 3) from speed and course; down from altitude differences
    fix_seq: int  # 0, 1, 2, ... per fix


@njit(cache=True)
def _cubic_eval(x, scale, coef, out):
    """out[i] = features(x[i] / scale) @ coef (the 64 products of [1, x, y, z] taken three at a
    time, in ``LocalGeodetic._features`` order); returns True if some point left the box."""
    outside = False
    xa = np.empty(4)
    xa[0] = 1.0
    for i in range(x.shape[0]):
        for j in range(3):
            xa[j + 1] = x[i, j] / scale[j]
            if abs(xa[j + 1]) > 1.0:
                outside = True
        for m in range(coef.shape[1]):
            acc = 0.0
            for a in range(4):
                for b in range(4):
                    ab = xa[a] * xa[b]
                    for c in range(4):
                        acc += ab * xa[c] * coef[a * 16 + b * 4 + c, m]
            out[i, m] = acc
    return outside


class LocalGeodetic:
    """Local NED about ``origin_lla`` <-> WGS-84 geodetic, via pymap3d (see module docstring)."""

    DEGREE = 3

    def __init__(
        self,
        origin_lla: tuple[float, float, float],
        extent_m: float = 5000.0,
        vertical_extent_m: float = 1000.0,
    ) -> None:
        lat0, lon0, h0 = (float(v) for v in origin_lla)
        if not -89.0 <= lat0 <= 89.0:
            raise ValueError(f"origin_lla latitude must be within +-89 deg; got {lat0}")
        if not (extent_m > 0 and vertical_extent_m > 0):
            raise ValueError("LocalGeodetic extent_m and vertical_extent_m must be > 0")
        self.origin_lla = (lat0, lon0, h0)
        self._scale_ned = np.array([extent_m, extent_m, vertical_extent_m])
        g = np.linspace(-1.0, 1.0, 9)
        grid = np.array(list(itertools.product(g, g, g)))
        ned = grid * self._scale_ned
        lat, lon, alt = pymap3d.ned2geodetic(ned[:, 0], ned[:, 1], ned[:, 2], lat0, lon0, h0)
        dlla = np.stack([lat - lat0, lon - lon0, alt - h0], axis=1)
        self._coef_fwd, *_ = np.linalg.lstsq(self._features(grid), dlla, rcond=None)
        self._scale_lla = np.abs(dlla).max(axis=0)
        self._coef_inv, *_ = np.linalg.lstsq(self._features(dlla / self._scale_lla), ned, rcond=None)
        self.max_fit_error_m = self._check_fit()

    @staticmethod
    def _features(x: np.ndarray) -> np.ndarray:
        """All products of three factors from [1, x, y, z]: every monomial of degree <= 3
        (with repeats; the least-squares fit takes the minimum-norm coefficients)."""
        n = x.shape[0]
        xa = np.empty((n, 4))
        xa[:, 0] = 1.0
        xa[:, 1:] = x
        o2 = xa[:, :, None] * xa[:, None, :]
        return (o2[:, :, :, None] * xa[:, None, None, :]).reshape(n, 64)

    def _check_fit(self) -> float:
        t = np.random.default_rng(0).uniform(-1.0, 1.0, (500, 3)) * self._scale_ned
        lat0, lon0, h0 = self.origin_lla
        lat, lon, alt = pymap3d.ned2geodetic(t[:, 0], t[:, 1], t[:, 2], lat0, lon0, h0)
        la, lo, al = self.ned_to_lla(t)
        m_per_deg = 111_000.0
        err = max(
            float(np.max(np.abs(la - lat))) * m_per_deg,
            float(np.max(np.abs(lo - lon))) * m_per_deg,
            float(np.max(np.abs(al - alt))),
            float(np.max(np.abs(self.lla_to_ned(lat, lon, alt) - t))),
        )
        if err > 1e-3:
            raise RuntimeError(f"LocalGeodetic fit error {err} m exceeds 1 mm; reduce the extent")
        return err

    def ned_to_lla(self, ned: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ned = np.ascontiguousarray(ned, dtype=float)
        d = np.empty((ned.shape[0], 3))
        outside = _cubic_eval(ned, self._scale_ned, self._coef_fwd, d)
        lat0, lon0, h0 = self.origin_lla
        lat, lon, alt = d[:, 0] + lat0, d[:, 1] + lon0, d[:, 2] + h0
        if outside:
            out = np.any(np.abs(ned / self._scale_ned) > 1.0, axis=1)
            lat[out], lon[out], alt[out] = pymap3d.ned2geodetic(
                ned[out, 0], ned[out, 1], ned[out, 2], lat0, lon0, h0
            )
        return lat, lon, alt

    def lla_to_ned(self, lat, lon, alt) -> np.ndarray:
        lat0, lon0, h0 = self.origin_lla
        dlla = np.stack([np.asarray(lat) - lat0, np.asarray(lon) - lon0, np.asarray(alt) - h0], axis=1)
        ned = np.empty((dlla.shape[0], 3))
        outside = _cubic_eval(dlla, self._scale_lla, self._coef_inv, ned)
        if outside:
            out = np.any(np.abs(dlla / self._scale_lla) > 1.0, axis=1)
            n, e, d = pymap3d.geodetic2ned(
                np.asarray(lat)[out], np.asarray(lon)[out], np.asarray(alt)[out], lat0, lon0, h0
            )
            ned[out] = np.stack([n, e, d], axis=1)
        return ned


@dataclass
class GpsState:
    """The module's error processes and the last fix (for the altitude-difference climb rate)."""

    pos_error_ned_m: np.ndarray  # (n, 3) Gauss-Markov position error
    last_time_s: float | None = None
    last_alt_m: np.ndarray | None = None
    fix_seq: int = 0


def gps_init(params: GpsParams, n: int, rng: np.random.Generator) -> GpsState:
    """Start the error processes from their stationary distribution."""
    if n < 1:
        raise ValueError(f"gps_init needs n >= 1; got {n}")
    sigma = np.array([params.horizontal_sigma_m] * 2 + [params.vertical_sigma_m])
    return GpsState(pos_error_ned_m=sigma * rng.standard_normal((n, 3)))


def quantize(x: np.ndarray, step: float) -> np.ndarray:
    """Round to the nearest multiple of ``step`` (what printing to a fixed decimal does)."""
    return np.rint(np.asarray(x) / step) * step


def gps_fix(
    truth: TruthState,
    params: GpsParams,
    state: GpsState,
    rng: np.random.Generator,
    geo: LocalGeodetic,
) -> GpsFix:
    """Take one fix valid at ``truth.time_s``; advances the error state (module docstring)."""
    n = truth.n
    t = float(truth.time_s)
    sigma = np.array([params.horizontal_sigma_m] * 2 + [params.vertical_sigma_m])
    if state.last_time_s is not None:
        dt = max(t - state.last_time_s, 0.0)
        a = math.exp(-dt / params.correlation_time_s)
        state.pos_error_ned_m = a * state.pos_error_ned_m + sigma * math.sqrt(1.0 - a * a) * rng.standard_normal((n, 3))
    measured = truth.pos_ned_m + state.pos_error_ned_m
    lat, lon, alt = geo.ned_to_lla(measured)
    step_deg = params.latlon_resolution_arcmin / 60.0
    lat_q = quantize(lat, step_deg)  # |deg| + minutes: integer degrees are multiples of the step
    lon_q = quantize(lon, step_deg)
    alt_q = quantize(alt, params.alt_resolution_m)
    pos_q = geo.lla_to_ned(lat_q, lon_q, alt_q)

    vel = truth.vel_ned_mps[:, :2] + params.velocity_sigma_mps * rng.standard_normal((n, 2))
    speed_kn = quantize(np.hypot(vel[:, 0], vel[:, 1]) / KNOT_MPS, params.speed_resolution_kn)
    course_deg = quantize(np.degrees(np.arctan2(vel[:, 1], vel[:, 0])) % 360.0, params.course_resolution_deg)
    course_deg = np.where(course_deg >= 360.0, course_deg - 360.0, course_deg)
    speed = speed_kn * KNOT_MPS
    course = np.radians(course_deg)
    if state.last_alt_m is None or t <= state.last_time_s:
        vd = np.zeros(n)
    else:
        vd = -(alt_q - state.last_alt_m) / (t - state.last_time_s)
    vel_ned = np.stack([speed * np.cos(course), speed * np.sin(course), vd], axis=1)

    fix = GpsFix(
        time_s=t,
        available_s=t + params.latency_s,
        lat_deg=lat_q,
        lon_deg=lon_q,
        alt_m=alt_q,
        pos_ned_m=pos_q,
        ground_speed_mps=speed,
        course_rad=course,
        vel_ned_mps=vel_ned,
        fix_seq=state.fix_seq,
    )
    state.last_time_s = t
    state.last_alt_m = alt_q
    state.fix_seq += 1
    return fix


class GpsModel:
    """The module: takes a fix on each 5 Hz epoch and releases it ``latency_s`` later.

    Drive it with :meth:`poll` once per loop tick; the fix's time of validity is the truth
    sample time of the tick that crossed the epoch.
    """

    def __init__(
        self,
        params: GpsParams,
        n: int,
        rng: np.random.Generator,
        origin_lla: tuple[float, float, float] = DEFAULT_ORIGIN_LLA,
        geo: LocalGeodetic | None = None,
    ) -> None:
        self.params = params
        self.rng = rng
        self.geo = geo or LocalGeodetic(origin_lla)
        self.state = gps_init(params, n, rng)
        self._pending: deque[GpsFix] = deque()
        self._next_epoch_s: float | None = None

    def restart(self, now_s: float) -> None:
        """Clear the queue and take the next fix on the first epoch at or after ``now_s``."""
        self._pending.clear()
        p = self.params
        k = math.ceil((now_s - p.phase_s) / p.period_s - 1e-9)
        self._next_epoch_s = p.phase_s + k * p.period_s

    def poll(self, truth: TruthState, now_s: float) -> GpsFix | None:
        """Take a fix if an epoch has come; return the newest fix that became available."""
        if self._next_epoch_s is None:
            self.restart(now_s)
        if now_s >= self._next_epoch_s - 1e-9:
            self._pending.append(gps_fix(truth, self.params, self.state, self.rng, self.geo))
            period = self.params.period_s
            k = math.floor((now_s - self._next_epoch_s) / period + 1e-9) + 1  # skip missed epochs
            self._next_epoch_s += k * period
        out = None
        while self._pending and self._pending[0].available_s <= now_s + 1e-9:
            out = self._pending.popleft()
        return out
