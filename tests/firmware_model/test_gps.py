"""EB-85A model (gps.py): 2.6 m CEP Gauss-Markov error, NMEA quantization, latency, geodesy.

The split of the error into a fleet-common and an own part has its own tests
(test_gps_common_own.py); the tests here that sample the error across receivers at one instant
use independent receivers (``common_fraction = 0``), where one fix of many receivers samples
the whole error distribution."""

import math

import numpy as np
import pymap3d
import pytest

from firmware_model.sensors.gps import (
    CEP_PER_SIGMA,
    KNOT_MPS,
    GpsModel,
    GpsParams,
    LocalGeodetic,
    gps_fix,
    gps_init,
)
from firmware_model.world.truth import TruthState

ORIGIN = (35.0, 139.0, 0.0)


def truth(n, t=0.0, pos=None, vel=(12.5, 0.0, 0.0)):
    return TruthState(
        time_s=t,
        pos_ned_m=np.zeros((n, 3)) if pos is None else np.asarray(pos, dtype=float),
        vel_ned_mps=np.tile(np.asarray(vel, dtype=float), (n, 1)),
        airspeed_mps=np.full(n, 12.5),
        euler_rad=np.zeros((n, 3)),
        body_rates_rps=np.zeros((n, 3)),
        specific_force_body_mps2=np.zeros((n, 3)),
    )


@pytest.fixture(scope="module")
def geo():
    return LocalGeodetic(ORIGIN)


def test_horizontal_error_is_2_6_m_cep(geo):
    p = GpsParams(common_fraction=0.0)  # independent receivers (the default split: test_gps_common_own.py)
    assert p.horizontal_sigma_m == pytest.approx(2.6 / 1.1774, rel=1e-4)
    rng = np.random.default_rng(1)
    n = 20000
    pos = rng.uniform(-2000, 2000, (n, 3)) * [1, 1, 0.1]
    st = gps_init(p, n, rng)
    fix = gps_fix(truth(n, pos=pos), p, st, rng, geo)
    err = fix.pos_ned_m - pos
    radius = np.hypot(err[:, 0], err[:, 1])
    assert np.median(radius) == pytest.approx(2.6, rel=0.03)  # CEP: half the fixes within 2.6 m
    assert err[:, :2].std(axis=0) == pytest.approx([2.208, 2.208], rel=0.03)
    assert err[:, 2].std() == pytest.approx(1.5 * 2.208, rel=0.03)  # vertical: 1.5 x (assumed)
    assert np.abs(err.mean(axis=0)).max() < 0.1


def test_one_sigma_reading_is_selectable():
    p = GpsParams(accuracy_is_cep=False)
    assert p.horizontal_sigma_m == 2.6
    assert GpsParams().horizontal_sigma_m * CEP_PER_SIGMA == pytest.approx(2.6)


def test_error_is_gauss_markov_correlated(geo):
    p = GpsParams(common_fraction=0.0)  # the whole error is each receiver's own process
    rng = np.random.default_rng(2)
    n = 6000
    st = gps_init(p, n, rng)
    e0 = gps_fix(truth(n, 0.0), p, st, rng, geo).pos_ned_m
    e1 = gps_fix(truth(n, 0.2), p, st, rng, geo).pos_ned_m  # next 5 Hz fix
    e2 = gps_fix(truth(n, 0.2 + p.own_correlation_time_s), p, st, rng, geo).pos_ned_m
    r_fix = np.corrcoef(e0[:, 0], e1[:, 0])[0, 1]
    r_tau = np.corrcoef(e1[:, 1], e2[:, 1])[0, 1]
    assert r_fix == pytest.approx(math.exp(-0.2 / 60.0), abs=0.002)  # not white: 0.9967
    assert r_tau == pytest.approx(math.exp(-1.0), abs=0.03)
    # a long seeded run at 5 Hz (100 vehicles x 600 s): spread and autocorrelation at tau
    m = 100
    st1 = gps_init(p, m, np.random.default_rng(9))
    r1 = np.random.default_rng(9)
    track = np.stack([gps_fix(truth(m, 0.2 * k), p, st1, r1, geo).pos_ned_m for k in range(3000)])
    assert track[:, :, :2].std() == pytest.approx(p.horizontal_sigma_m, rel=0.1)
    lag = int(p.own_correlation_time_s / 0.2)
    x = track[:, :, 0]
    rho = np.mean(x[:-lag] * x[lag:]) / np.mean(x * x)
    assert rho == pytest.approx(math.exp(-1.0), abs=0.08)


def test_nmea_quantization_steps(geo):
    p = GpsParams()
    rng = np.random.default_rng(3)
    n = 500
    st = gps_init(p, n, rng)
    vel = (7.3, -3.1, 0.4)
    f = gps_fix(truth(n, pos=rng.uniform(-500, 500, (n, 3)), vel=vel), p, st, rng, geo)
    for value, step in (
        (f.lat_deg, 1e-4 / 60),
        (f.lon_deg, 1e-4 / 60),
        (f.alt_m, 0.1),
        (f.ground_speed_mps / KNOT_MPS, 0.01),
        (np.degrees(f.course_rad), 0.01),
    ):
        k = value / step
        assert np.max(np.abs(k - np.rint(k))) < 1e-6
    # 0.0001 arcmin of latitude is 0.185 m
    assert 1e-4 / 60 * 111_000 == pytest.approx(0.185, abs=0.001)
    assert np.all((f.course_rad >= 0) & (f.course_rad < 2 * math.pi))


def test_speed_course_and_velocity(geo):
    p = GpsParams()
    rng = np.random.default_rng(4)
    n = 4000
    st = gps_init(p, n, rng)
    f = gps_fix(truth(n, vel=(10.0, 10.0, 0.0)), p, st, rng, geo)
    assert f.ground_speed_mps.mean() == pytest.approx(math.hypot(10, 10), abs=0.01)
    assert f.ground_speed_mps.std() == pytest.approx(0.1, rel=0.1)
    assert np.degrees(f.course_rad).mean() == pytest.approx(45.0, abs=0.05)
    vel = f.vel_ned_mps
    assert np.allclose(vel[:, 0], f.ground_speed_mps * np.cos(f.course_rad))
    assert np.allclose(vel[:, 2], 0.0)  # first fix: no altitude difference yet
    # climb: down velocity from successive altitudes
    st2 = gps_init(GpsParams(accuracy_m=1e-9), 1, rng)
    p2 = GpsParams(accuracy_m=1e-9)
    gps_fix(truth(1, 0.0, pos=[[0, 0, 0.0]]), p2, st2, rng, geo)
    f2 = gps_fix(truth(1, 0.2, pos=[[0, 0, -0.4]]), p2, st2, rng, geo)
    assert f2.vel_ned_mps[0, 2] == pytest.approx(-2.0, abs=1e-6)


def test_fix_back_in_ned_is_truth_plus_error_within_quantization(geo):
    p = GpsParams()
    rng = np.random.default_rng(5)
    n = 1000
    pos = rng.uniform(-3000, 3000, (n, 3)) * [1, 1, 0.05]
    st = gps_init(p, n, rng)
    err_state = st.pos_error_ned_m.copy()
    f = gps_fix(truth(n, pos=pos), p, st, rng, geo)
    resid = f.pos_ned_m - (pos + err_state)  # first fix: no propagation of the error
    assert np.max(np.abs(resid[:, 0])) <= 0.5 * 0.1853 + 1e-3
    assert np.max(np.abs(resid[:, 1])) <= 0.5 * 0.1853 * math.cos(math.radians(35)) + 1e-3
    assert np.max(np.abs(resid[:, 2])) <= 0.05 + 1e-3


def test_schedule_5_hz_and_latency():
    p = GpsParams(latency_s=0.1)
    gps = GpsModel(p, 2, np.random.default_rng(6), ORIGIN)
    got = []
    for k in range(101):  # 1 s of a 100 Hz loop
        now = k * 0.01
        f = gps.poll(truth(2, now), now)
        if f is not None:
            got.append((now, f))
    assert len(got) == 5  # epochs 0.0 .. 0.8 have become available by 1.0 s (0.9 s + 0.1 s)
    for i, (now, f) in enumerate(got):
        assert f.fix_seq == i
        assert f.time_s == pytest.approx(0.2 * i)
        assert f.available_s == pytest.approx(f.time_s + 0.1)
        assert now == pytest.approx(f.available_s)  # released at the first tick that reaches it


def test_local_geodetic_agrees_with_pymap3d(geo):
    assert geo.max_fit_error_m < 1e-3
    rng = np.random.default_rng(7)
    ned = rng.uniform(-1, 1, (2000, 3)) * [5000, 5000, 1000]
    ned[:5] *= 3  # outside the fitted box: pymap3d itself
    lat, lon, alt = geo.ned_to_lla(ned)
    lat0, lon0, h0 = ORIGIN
    la, lo, al = pymap3d.ned2geodetic(ned[:, 0], ned[:, 1], ned[:, 2], lat0, lon0, h0)
    assert np.max(np.abs(lat - la)) * 111e3 < 1e-3
    assert np.max(np.abs(lon - lo)) * 111e3 < 1e-3
    assert np.max(np.abs(alt - al)) < 1e-3
    back = geo.lla_to_ned(la, lo, al)
    assert np.max(np.abs(back - ned)) < 1e-3


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"accuracy_m": -1.0}, "accuracy_m"),
        ({"latency_s": -0.1}, "latency_s"),
        ({"own_correlation_time_s": 0.0}, "own_correlation_time_s"),
        ({"common_correlation_time_s": -1.0}, "common_correlation_time_s"),
        ({"common_fraction": -0.01}, "common_fraction"),
        ({"common_fraction": 1.01}, "common_fraction"),
        ({"common_seed": -1}, "common_seed"),
        ({"common_seed": 1.5}, "common_seed"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        GpsParams(**kwargs)
