"""Steady wind + Dryden turbulence (wind.py): intensities, scale lengths, variance, correlation."""

import math

import numpy as np
import pytest

from firmware_model.world.wind import FT, KNOT_MPS, WindModel, WindParams, _lag2_integrals


def run(params, n, steps, dt, V, seed=0):
    wm = WindModel(params, n, np.random.default_rng(seed))
    out = np.empty((steps, n, 3))
    for k in range(steps):
        wind, gust = wm.sample(k * dt, np.full(n, V), dt)
        out[k] = gust
    return wm, out


def test_low_altitude_scales_and_intensities():
    p = WindParams(intensity="moderate", altitude_m=100.0)
    sc = p.scales()
    h = 100.0 / FT
    k = 0.177 + 0.000823 * h
    assert sc["L_w_m"] == pytest.approx(100.0)
    assert sc["L_u_m"] == pytest.approx(h / k**1.2 * FT)
    assert sc["sigma_w_mps"] == pytest.approx(0.1 * 30 * KNOT_MPS)  # 0.1 W20, W20 = 30 kt
    assert sc["sigma_u_mps"] == pytest.approx(sc["sigma_w_mps"] / k**0.4)
    light, severe = WindParams(intensity="light").scales(), WindParams(intensity="severe").scales()
    assert severe["sigma_w_mps"] == pytest.approx(3 * light["sigma_w_mps"])
    assert WindParams(intensity="none").scales()["sigma_u_mps"] == 0.0


@pytest.mark.parametrize("dt", [0.01, 0.05])
def test_gust_variance_and_correlation_match_the_dryden_spectrum(dt):
    p = WindParams(intensity="moderate", altitude_m=5.0)  # L_u = L_v = 36.5 m, L_w = 5 m
    V = 20.0  # T = L / V: 1.8 s and 0.25 s, about 20 and 160 correlation times per run
    n, T_s = 300, 40.0
    wm, g = run(p, n, int(T_s / dt), dt, V, seed=1)
    assert wm.L == pytest.approx([36.5, 36.5, 5.0], abs=0.1)
    sd = g.std(axis=(0, 1))
    assert sd == pytest.approx(wm.sigma, rel=0.04)
    assert np.abs(g.mean(axis=(0, 1))).max() < 0.05 * wm.sigma.max()
    T = wm.L / V
    for c in range(3):
        for mult in (0.5, 1.0, 2.0):
            lag = int(round(mult * T[c] / dt))
            tau = lag * dt
            x = g[:, :, c]
            rho = np.mean(x[:-lag] * x[lag:]) / np.mean(x * x)
            want = math.exp(-tau / T[c]) * (1.0 if c == 0 else 1.0 - tau / (2 * T[c]))
            assert rho == pytest.approx(want, abs=0.04), (c, mult)


def test_statistics_do_not_depend_on_airspeed_changes():
    """Coefficients follow V (T = L / V): at a new speed the correlation time follows."""
    p = WindParams(intensity="light", altitude_m=15.0)
    wm = WindModel(p, 400, np.random.default_rng(2))
    for k in range(300):
        wm.sample(0.01 * k, np.full(400, 10.0), 0.01)
    g = np.array([wm.sample(0.01 * k, np.full(400, 20.0), 0.01)[1] for k in range(3000)])
    T = wm.L[2] / 20.0
    lag = int(round(T / 0.01))
    x = g[:, :, 2]
    rho = np.mean(x[:-lag] * x[lag:]) / np.mean(x * x)
    assert rho == pytest.approx(0.5 * math.exp(-1.0), abs=0.04)
    assert x.std() == pytest.approx(wm.sigma[2], rel=0.05)


def test_steady_wind_and_still_air():
    p = WindParams(steady_ned_mps=(3.0, -1.0, 0.0), intensity="none")
    wm = WindModel(p, 2, np.random.default_rng(0))
    wind, gust = wm.sample(0.0, np.array([12.5, 12.0]), 0.01)
    assert wind.shape == (2, 3) and gust.shape == (2, 3)
    assert np.allclose(wind, [[3.0, -1.0, 0.0]] * 2)
    assert np.all(gust == 0.0)


def test_seeded_and_sans_io():
    p = WindParams(intensity="severe")
    a = run(p, 3, 200, 0.01, 12.5, seed=4)[1]
    b = run(p, 3, 200, 0.01, 12.5, seed=4)[1]
    c = run(p, 3, 200, 0.01, 12.5, seed=5)[1]
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_lag_integrals_series_and_closed_form_agree():
    h = np.array([1e-4, 5e-3, 9.99e-3, 1.001e-2, 0.5, 3.0])
    i0, i1, i2 = _lag2_integrals(h)
    for k, hk in enumerate(h):
        s = np.linspace(0.0, hk, 200001)
        e = np.exp(-2 * s)
        for got, f in ((i0[k], e), (i1[k], s * e), (i2[k], s * s * e)):
            assert got == pytest.approx(np.trapezoid(f, s), rel=1e-6)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"intensity": "storm"}, "intensity"),
        ({"altitude_m": 1000.0}, "altitude_m"),
        ({"altitude_m": 1.0}, "altitude_m"),
        ({"w20_mps": -1.0}, "w20_mps"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        WindParams(**kwargs)
