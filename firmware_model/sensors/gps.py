"""The EB-85A GPS module (Transystem, MediaTek family): 5 Hz fixes as its NMEA output carries them.

Owns the error model and the NMEA-resolution quantization of the fixes the autopilot and the
ground station see (paper Sec. IV / Table 6: 5 Hz, -158 dBm, "positional accuracy 2.6 m").

Error model (batched over n vehicles):

- **Total accuracy.** **We read the paper's 2.6 m as CEP** (the 50 % circle, how
  MediaTek-family datasheets quote accuracy; assumed): per-axis sigma = CEP / 1.1774 = 2.21 m,
  since the radius of a circular Gaussian error has median sigma * sqrt(2 ln 2) = 1.1774 sigma.
  ``accuracy_is_cep = False`` reads it as 1 sigma per axis instead. Vertically sigma is 1.5 x
  the horizontal per-axis sigma (assumed).
- **A common and an own part.** The position error of each receiver is the sum of two
  independent first-order Gauss-Markov processes per axis (north, east, down),
  ``e[k+1] = a e[k] + sigma sqrt(1 - a^2) w``, a = exp(-dt / tau), each started from its
  stationary distribution. GPS error is time-correlated, not white (hardware.md).

  - the **common** part, one process shared by every receiver of the fleet: satellite clock
    and ephemeris, ionosphere, troposphere (receivers metres apart tracking the same
    satellites see the same range errors, hardware.md); variance ``common_fraction`` x the
    total;
  - the **own** part, one process per receiver: multipath and receiver noise; variance
    (1 - ``common_fraction``) x the total.

  So sigma_common^2 + sigma_own^2 = sigma_total^2 on every axis, the total still reads the
  2.6 m as above, and ``common_fraction = 0`` is the fully independent model (each receiver's
  error its own; the worst case for a formation's shape).
- **The split** (``common_fraction``, default :data:`BUDGET_COMMON_FRACTION` = 0.957): from
  the single-frequency user-range error budget of the GPS textbooks (Parkinson and Spilker;
  Misra and Enge; the 1-sigma ranges quoted in hardware.md), taking the midpoint of each range
  (table :data:`ERROR_BUDGET_M`): common = clock/ephemeris 1.5 m, ionosphere 3.5 m,
  troposphere 0.35 m; own = multipath 0.75 m, receiver noise 0.3 m; common fraction =
  (1.5^2 + 3.5^2 + 0.35^2) / (that + 0.75^2 + 0.3^2) = 14.62 / 15.28 = 0.957. The ranges are
  user-range errors; every part passes through the same satellite geometry (DOP) into
  position, so the variance fraction carries over to each position axis, horizontal and
  vertical alike (assumed). The EB-85A's own split is not published: assumed, as hardware.md
  says. The own part is then 0.207 of the total sigma: 0.456 m per horizontal axis, 0.54 m
  CEP (:attr:`GpsParams.own_accuracy_m`); the difference of two receivers' errors has
  sqrt(2) x that per axis.
- **Time constants.** Own part ``own_correlation_time_s`` = 60 s (assumed; today's single
  process kept, so that ``common_fraction = 0`` reproduces the independent model exactly). It
  agrees with the measured autocorrelation of a consumer receiver's horizontal error, which
  bends near 1 minute before a slower long-term part (D. L. Wilson, "Correlation of errors",
  erols.com/dlwilson/gpscorr.htm: a Garmin 12XL over 20 days, SA off), and lies within the
  10-900 s range of raw code multipath time constants used in integrity simulations
  (NAVIGATION, the ION journal, navi.ion.org, table "Multipath and troposphere error models",
  after Joerger and Pervan 2016/2020). For a moving aircraft multipath
  decorrelates faster; 60 s is the slow, pessimistic end for a formation. Common part
  ``common_correlation_time_s`` = 1800 s (assumed): the same ION table gives 900-2700 s for
  the troposphere; no source was found for one number for the broadcast ionosphere
  (Klobuchar) residual and the clock/ephemeris error, which change over tens of minutes to
  hours (ephemeris uploads, the diurnal ionosphere). Over a run of minutes the common part is
  nearly a constant offset of the whole fleet.
- **Seeding of the common part** (why every receiver of one fleet sees the same one, even in
  different processes): it never draws from the vehicle's generator. Its generator is
  ``default_rng(SeedSequence(common_seed, spawn_key=(GPS_COMMON_SPAWN_KEY,)))``, where
  ``common_seed`` is the fleet's seed (``hil.compose.vehicle_params`` sets it from
  ``[fleet] seed``). The process is sampled on the module's epoch grid t_k = phase_s + k /
  rate_hz, k = 0, 1, 2, ..., from k = 0: its value at a fix is that of the fix's epoch, a pure
  function of (common_seed, k), whichever fixes a process takes, however many vehicles it
  flies, and whenever it starts (:class:`CommonGpsError`). The own part draws from the
  vehicle's generator exactly as the single process did (the same calls, in the same order,
  with sigma scaled by sqrt(1 - common_fraction)), so ``common_fraction = 0`` gives
  bit-identical fixes for the same seed.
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
through pymap3d directly. The fit's coefficients are kept in the design cache
(``link/design_cache.py``) per origin and extent; the check runs every time.

Sans-IO: :func:`gps_fix` is a pure function of truth, the parameters, the error state
(:class:`GpsState`, which holds the common part's own generator) and a seeded Generator (the
own part's); :func:`advance_error` is its error-process step alone; :class:`GpsModel` adds the
5 Hz schedule and the latency queue, driven by ``now_s``.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pymap3d
from numba import njit

from firmware_model.world.truth import TruthState
from link.design_cache import cached_arrays, library_versions, source_digest
from link.validate import Check

KNOT_MPS = 1852.0 / 3600.0
DEFAULT_ORIGIN_LLA = (35.0, 139.0, 0.0)  # assumed fleet origin (WGS-84 deg, deg, m): the paper gives no site
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))  # 1.1774: median radius of a 2-D Gaussian / sigma
GPS_COMMON_SPAWN_KEY = 0x47505343  # "GPSC": the fleet-common GPS error's stream of the fleet seed

#: The single-frequency user-range error budget, 1 sigma in metres (low, high), and whether
#: two receivers metres apart share the part (hardware.md, from Parkinson and Spilker; Misra
#: and Enge). The default split uses the midpoint of each range (module docstring).
ERROR_BUDGET_M: tuple[tuple[str, float, float, bool], ...] = (
    ("satellite clock and ephemeris", 1.0, 2.0, True),
    ("ionosphere after the Klobuchar correction", 2.0, 5.0, True),
    ("troposphere", 0.2, 0.5, True),
    ("multipath", 0.5, 1.0, False),
    ("receiver noise", 0.1, 0.5, False),
)


def budget_common_fraction(budget=ERROR_BUDGET_M) -> float:
    """The variance fraction of the shared parts, each part at the midpoint of its range."""
    var = {True: 0.0, False: 0.0}
    for _, low, high, shared in budget:
        var[shared] += (0.5 * (low + high)) ** 2
    return var[True] / (var[True] + var[False])


BUDGET_COMMON_FRACTION = budget_common_fraction()  # 14.6225 / 15.275 = 0.9573 (assumed split)


@dataclass(frozen=True)
class GpsParams:
    """EB-85A. Each default says whether it is confirmed or assumed."""

    rate_hz: float = 5.0  # confirmed: paper Table 6
    accuracy_m: float = 2.6  # confirmed number (paper Table 6); its reading is below
    accuracy_is_cep: bool = True  # assumed: 2.6 m read as CEP (see module docstring)
    vertical_factor: float = 1.5  # assumed: vertical sigma / horizontal per-axis sigma
    # the split of that total (module docstring): variance fraction shared by the fleet's
    # receivers; assumed, from the textbook budget's midpoints; 0 = fully independent errors
    common_fraction: float = BUDGET_COMMON_FRACTION
    own_correlation_time_s: float = 60.0  # assumed: time constant of each receiver's own part
    common_correlation_time_s: float = 1800.0  # assumed: time constant of the fleet-common part
    common_seed: int = 0  # the fleet's seed: seeds the common part alone (hil.compose sets it)
    velocity_sigma_mps: float = 0.1  # assumed: per horizontal axis, white per fix
    latency_s: float = 0.1  # assumed: time of validity -> available to the firmware
    phase_s: float = 0.0  # fix epochs at phase_s + k / rate_hz
    latlon_resolution_arcmin: float = 1e-4  # assumed: NMEA ddmm.mmmm / dddmm.mmmm
    alt_resolution_m: float = 0.1  # assumed: GGA altitude
    speed_resolution_kn: float = 0.01  # assumed: RMC/VTG speed
    course_resolution_deg: float = 0.01  # assumed: RMC/VTG course

    def __post_init__(self) -> None:
        check = Check(self, "GpsParams.")
        check.positive(
            "rate_hz",
            "accuracy_m",
            "own_correlation_time_s",
            "common_correlation_time_s",
            "latlon_resolution_arcmin",
            "alt_resolution_m",
            "speed_resolution_kn",
            "course_resolution_deg",
        )
        check.non_negative("vertical_factor", "velocity_sigma_mps", "latency_s")
        check.number("common_fraction", ge=0, le=1)
        check.integer("common_seed", ge=0)

    @property
    def horizontal_sigma_m(self) -> float:
        """Per-axis 1-sigma of the total horizontal error (2.6 / 1.1774 = 2.21 m as CEP)."""
        return self.accuracy_m / CEP_PER_SIGMA if self.accuracy_is_cep else self.accuracy_m

    @property
    def vertical_sigma_m(self) -> float:
        """1-sigma of the total vertical error."""
        return self.vertical_factor * self.horizontal_sigma_m

    @property
    def sigma_ned_m(self) -> np.ndarray:
        """Total 1-sigma per axis [north, east, down]."""
        return np.array([self.horizontal_sigma_m] * 2 + [self.vertical_sigma_m])

    @property
    def own_sigma_ned_m(self) -> np.ndarray:
        """1-sigma per axis of each receiver's own part: total x sqrt(1 - common_fraction)."""
        return self.sigma_ned_m * math.sqrt(1.0 - self.common_fraction)

    @property
    def common_sigma_ned_m(self) -> np.ndarray:
        """1-sigma per axis of the fleet-common part: total x sqrt(common_fraction)."""
        return self.sigma_ned_m * math.sqrt(self.common_fraction)

    @property
    def own_accuracy_m(self) -> float:
        """The own part's accuracy, read as ``accuracy_m`` is (CEP, or 1 sigma per axis):
        accuracy_m x sqrt(1 - common_fraction), 0.54 m CEP by default."""
        return self.accuracy_m * math.sqrt(1.0 - self.common_fraction)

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


_FIT_CHECKED: dict[tuple, float] = {}  # LocalGeodetic fits checked in this process -> their error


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
        fit = cached_arrays(
            "geodetic",
            (
                *self.origin_lla,
                self._scale_ned,
                library_versions("numpy", "pymap3d"),
                source_digest(__name__),
            ),
            self._fit,
        )
        self._coef_fwd, self._scale_lla, self._coef_inv = fit["coef_fwd"], fit["scale_lla"], fit["coef_inv"]
        # the check is a pure function of the fit: once per process and fit (every vehicle
        # build of a campaign's flights makes the same ones)
        checked = (self.origin_lla, *(a.tobytes() for a in (self._scale_ned, *fit.values())))
        err = _FIT_CHECKED.get(checked)
        if err is None:
            err = _FIT_CHECKED[checked] = self._check_fit()
        self.max_fit_error_m = err

    def _fit(self) -> dict[str, np.ndarray]:
        """The two least-squares fits over a 9 x 9 x 9 grid (kept in the design cache,
        ``link/design_cache.py``: on a loaded machine one lstsq can take 0.5 s)."""
        lat0, lon0, h0 = self.origin_lla
        g = np.linspace(-1.0, 1.0, 9)
        grid = np.array(list(itertools.product(g, g, g)))
        ned = grid * self._scale_ned
        lat, lon, alt = pymap3d.ned2geodetic(ned[:, 0], ned[:, 1], ned[:, 2], lat0, lon0, h0)
        dlla = np.stack([lat - lat0, lon - lon0, alt - h0], axis=1)
        coef_fwd, *_ = np.linalg.lstsq(self._features(grid), dlla, rcond=None)
        scale_lla = np.abs(dlla).max(axis=0)
        coef_inv, *_ = np.linalg.lstsq(self._features(dlla / scale_lla), ned, rcond=None)
        return {"coef_fwd": coef_fwd, "scale_lla": scale_lla, "coef_inv": coef_inv}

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


class CommonGpsError:
    """The fleet-common part of the error: one Gauss-Markov process per axis, shared by every
    receiver of the fleet, sampled on the epoch grid t_k = phase_s + k / rate_hz (k >= 0).

    Its generator is its own, seeded from ``params.common_seed`` (the fleet's seed) with the
    fixed spawn key :data:`GPS_COMMON_SPAWN_KEY`; :meth:`at` is a pure function of
    (common_seed, k): any model of any process built with the same parameters returns the same
    values at the same epochs, whatever it asked before (module docstring).
    """

    def __init__(self, params: GpsParams) -> None:
        self.params = params
        self.sigma_ned_m = params.common_sigma_ned_m
        self.a = math.exp(-params.period_s / params.common_correlation_time_s)
        self._drive = self.sigma_ned_m * math.sqrt(1.0 - self.a * self.a)
        self._start()

    def _start(self) -> None:
        seq = np.random.SeedSequence(self.params.common_seed, spawn_key=(GPS_COMMON_SPAWN_KEY,))
        self._rng = np.random.default_rng(seq)
        self.k = 0
        self.value = self.sigma_ned_m * self._rng.standard_normal(3)  # stationary at epoch 0

    def epoch(self, time_s: float) -> int:
        """The grid index of the epoch a fix valid at ``time_s`` belongs to (0 before the grid)."""
        p = self.params
        return max(0, math.floor((time_s - p.phase_s) * p.rate_hz + 1e-6))

    def at(self, k: int) -> np.ndarray:
        """(3,) the common error [n, e, d] at epoch k (do not modify the array)."""
        if k < self.k:  # asked about an earlier epoch: replay the stream from its start
            self._start()
        while self.k < k:
            self.value = self.a * self.value + self._drive * self._rng.standard_normal(3)
            self.k += 1
        return self.value


@dataclass
class GpsState:
    """The module's error processes and the last fix (for the altitude-difference climb rate)."""

    own_error_ned_m: np.ndarray  # (n, 3) each receiver's own Gauss-Markov part
    common: CommonGpsError | None  # the fleet-common part; None when common_fraction = 0
    pos_error_ned_m: np.ndarray  # (n, 3) the total error at the last fix (own + common)
    error_time_s: float | None = None  # when the error processes were last advanced
    last_time_s: float | None = None  # the last fix's time of validity
    last_alt_m: np.ndarray | None = None
    fix_seq: int = 0


def gps_init(params: GpsParams, n: int, rng: np.random.Generator) -> GpsState:
    """Start the error processes from their stationary distribution (the own part from
    ``rng``, the common part from its own generator, module docstring)."""
    if n < 1:
        raise ValueError(f"gps_init needs n >= 1; got {n}")
    own = params.own_sigma_ned_m * rng.standard_normal((n, 3))
    common = CommonGpsError(params) if params.common_fraction > 0 else None
    total = own if common is None else own + common.at(0)
    return GpsState(own_error_ned_m=own, common=common, pos_error_ned_m=total)


def advance_error(params: GpsParams, state: GpsState, time_s: float, rng: np.random.Generator) -> np.ndarray:
    """Advance the error processes to a fix valid at ``time_s``; returns the (n, 3) total error.

    The own part steps from the last time it was advanced (not before the first fix: the
    stationary start is the first fix's); the common part is its value at the fix's epoch.
    """
    own = state.own_error_ned_m
    if state.error_time_s is not None:
        dt = max(time_s - state.error_time_s, 0.0)
        a = math.exp(-dt / params.own_correlation_time_s)
        own = a * own + params.own_sigma_ned_m * math.sqrt(1.0 - a * a) * rng.standard_normal(own.shape)
        state.own_error_ned_m = own
    state.error_time_s = time_s
    if state.common is None:
        state.pos_error_ned_m = own
    else:
        state.pos_error_ned_m = own + state.common.at(state.common.epoch(time_s))
    return state.pos_error_ned_m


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
    measured = truth.pos_ned_m + advance_error(params, state, t, rng)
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
