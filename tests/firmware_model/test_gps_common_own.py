"""The EB-85A error's fleet-common and own parts (firmware_model/sensors/gps.py).

What is pinned: the default split is the textbook budget's midpoints; the parts add up to the
2.6 m total; the difference of two receivers' errors has variance 2 sigma_own^2 and the fleet
mean of n receivers sigma_common^2 + sigma_own^2 / n; each part has its own correlation time;
the common part is one per fleet (the same in every receiver, model and process, seeded by the
fleet seed alone); common_fraction = 0 is the independent model, bit for bit; the total still
reads 2.6 m as CEP.

Statistical tolerances: the sample variance of N independent normal draws has a relative
standard deviation of sqrt(2 / N); for a Gauss-Markov series with step coefficient a, a run of
N steps counts as N (1 - a^2) / (1 + a^2) independent draws. Each tolerance is about four such
standard deviations (worked out beside it). Every test is seeded, hence deterministic.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from firmware_model.sensors.gps import (
    BUDGET_COMMON_FRACTION,
    CEP_PER_SIGMA,
    GPS_COMMON_SPAWN_KEY,
    CommonGpsError,
    GpsModel,
    GpsParams,
    advance_error,
    gps_fix,
    gps_init,
)
from tests.firmware_model.test_gps import ORIGIN, geo, truth  # noqa: F401  (geo: a fixture)

SIGMA_H = 2.6 / CEP_PER_SIGMA  # the total per-axis sigma, the 2.6 m read as CEP


# -- the split --------------------------------------------------------------------------------------
def test_default_split_is_the_textbook_budget_at_its_midpoints():
    # hardware.md, 1-sigma user-range errors: clock and ephemeris 1-2 m, ionosphere 2-5 m,
    # troposphere 0.2-0.5 m (shared by nearby receivers); multipath 0.5-1 m, receiver noise
    # 0.1-0.5 m (each receiver's own)
    common = 1.5**2 + 3.5**2 + 0.35**2
    own = 0.75**2 + 0.3**2
    assert BUDGET_COMMON_FRACTION == pytest.approx(common / (common + own), rel=1e-12)
    assert GpsParams().common_fraction == BUDGET_COMMON_FRACTION
    assert BUDGET_COMMON_FRACTION > 0.5  # "most of the 2.6 m is common to the fleet" (hardware.md)


@pytest.mark.parametrize("f", [0.0, 0.3, BUDGET_COMMON_FRACTION, 1.0])
def test_the_parts_add_up_to_the_2_6_m_total(f):
    p = GpsParams(common_fraction=f)
    np.testing.assert_allclose(p.sigma_ned_m, [SIGMA_H, SIGMA_H, 1.5 * SIGMA_H], rtol=1e-12)
    np.testing.assert_allclose(p.common_sigma_ned_m**2 + p.own_sigma_ned_m**2, p.sigma_ned_m**2, rtol=1e-12)
    np.testing.assert_allclose(p.common_sigma_ned_m**2, f * p.sigma_ned_m**2, rtol=1e-12, atol=1e-15)
    # the own part's accuracy is read as the total is: the CEP of the own per-axis sigma
    assert p.own_accuracy_m == pytest.approx(p.own_sigma_ned_m[0] * CEP_PER_SIGMA, abs=1e-12)
    assert p.own_accuracy_m == pytest.approx(2.6 * math.sqrt(1.0 - f), abs=1e-12)


# -- the statistics across receivers ------------------------------------------------------------------
def _ensemble(f: float, seeds: int, n: int, t_s: float) -> np.ndarray:
    """(seeds, n, 3) errors at ``t_s``, one independent fleet (its own fleet seed) per seed."""
    out = np.empty((seeds, n, 3))
    for s in range(seeds):
        p = GpsParams(common_fraction=f, common_seed=s)
        rng = np.random.default_rng(10_000 + s)
        st = gps_init(p, n, rng)
        advance_error(p, st, 0.0, rng)
        out[s] = advance_error(p, st, t_s, rng)  # propagated: own one step, common 30 epochs
    return out


@pytest.mark.parametrize("f", [0.0, 0.5, BUDGET_COMMON_FRACTION])
def test_difference_and_fleet_mean_variances_over_many_fleets(f):
    """Var(e_i - e_j) = 2 sigma_own^2; Var(mean of n) = sigma_c^2 + sigma_own^2 / n (per axis)."""
    seeds, n = 3000, 8
    e = _ensemble(f, seeds, n, 6.0) / GpsParams().sigma_ned_m  # per axis, in units of the total sigma
    diff = e[:, 0::2, :] - e[:, 1::2, :]  # 4 disjoint pairs per fleet: independent own parts
    mean = e.mean(axis=1)
    # N = 3000 x 4 x 3 = 36000 differences: relative sd sqrt(2/N) = 0.75 %, tolerance 3 %
    assert np.mean(diff**2) == pytest.approx(2.0 * (1.0 - f), rel=0.03)
    # N = 3000 x 3 = 9000 fleet means: relative sd 1.5 %, tolerance 6 %
    assert np.mean(mean**2) == pytest.approx(f + (1.0 - f) / n, rel=0.06)
    # the total per receiver is still the whole variance: N = 72000, relative sd 0.5 %
    assert np.mean(e**2) == pytest.approx(1.0, rel=0.02)


def test_long_run_variances_and_the_two_correlation_times():
    """One fleet of 8 flown 4000 s at 5 Hz, with time constants short relative to the run
    (own 0.6 s, common 2 s) so that one run holds many independent samples of both parts."""
    tau_o, tau_c, dt, steps, n = 0.6, 2.0, 0.2, 20_000, 8
    p = GpsParams(own_correlation_time_s=tau_o, common_correlation_time_s=tau_c, common_seed=11)
    f = p.common_fraction
    rng = np.random.default_rng(12)
    st = gps_init(p, n, rng)
    e = np.stack([advance_error(p, st, k * dt, rng).copy() for k in range(steps)]) / p.sigma_ned_m
    diff = e[:, 0::2, :] - e[:, 1::2, :]  # (steps, 4, 3): own parts only
    mean = e.mean(axis=1)  # (steps, 3): the common part + own / n
    a_o, a_c = math.exp(-dt / tau_o), math.exp(-dt / tau_c)
    n_diff = 12 * steps * (1 - a_o**2) / (1 + a_o**2)  # 77,000 independent: rel. sd 0.5 %, tol. 3 %
    n_mean = 3 * steps * (1 - a_c**2) / (1 + a_c**2)  # 6,000 independent: rel. sd 1.8 %, tol. 8 %
    assert math.sqrt(2 / n_diff) < 0.0075 and math.sqrt(2 / n_mean) < 0.02
    assert np.mean(diff**2) == pytest.approx(2.0 * (1.0 - f), rel=0.03)
    assert np.mean(mean**2) == pytest.approx(f + (1.0 - f) / n, rel=0.08)

    def autocorr(x, lag):
        return float(np.mean(x[:-lag] * x[lag:]) / np.mean(x * x))

    lag_o, lag_c = round(tau_o / dt), round(tau_c / dt)
    # the difference decorrelates with the own time constant, not the common one
    assert autocorr(diff, lag_o) == pytest.approx(math.exp(-1.0), abs=0.03)
    assert autocorr(diff, lag_c) == pytest.approx(math.exp(-tau_c / tau_o), abs=0.03)
    # the fleet mean with the common one (its small own share decorrelates faster)
    w_c, w_o = f, (1.0 - f) / n
    expected = (w_c * math.exp(-1.0) + w_o * math.exp(-tau_c / tau_o)) / (w_c + w_o)
    assert autocorr(mean, lag_c) == pytest.approx(expected, abs=0.06)  # sd about 0.015


# -- one common part per fleet ---------------------------------------------------------------------
def _fly(model: GpsModel, n: int, start_s: float, rate_hz: float, end_s: float) -> dict[int, np.ndarray]:
    """Poll a model from ``start_s`` at ``rate_hz``; the common part (total - own, per
    receiver) at every epoch it took a fix, by epoch index."""
    got: dict[int, np.ndarray] = {}
    seq = model.state.fix_seq
    for k in range(int(round((end_s - start_s) * rate_hz)) + 1):
        now = start_s + k / rate_hz
        model.poll(truth(n, now), now)
        st = model.state
        if st.fix_seq != seq:
            seq = st.fix_seq
            got[st.common.epoch(st.last_time_s)] = st.pos_error_ned_m - st.own_error_ned_m
    return got


def test_every_receiver_and_every_model_of_a_fleet_sees_the_same_common_part(geo):
    p = GpsParams(common_seed=7)
    a = GpsModel(p, 3, np.random.default_rng(1), ORIGIN, geo)
    b = GpsModel(p, 1, np.random.default_rng(2), ORIGIN, geo)  # another vehicle generator, started late
    got_a = _fly(a, 3, 0.0, 100.0, 4.0)
    got_b = _fly(b, 1, 1.3, 50.0, 4.0)
    assert set(got_b) < set(got_a) and min(got_b) == 7  # b's first epoch: 1.4 s
    fresh = CommonGpsError(p)
    for k, c in got_a.items():
        np.testing.assert_allclose(c, np.tile(fresh.at(k), (3, 1)), rtol=0, atol=1e-12)  # all receivers
        if k in got_b:
            np.testing.assert_allclose(got_b[k][0], c[0], rtol=0, atol=1e-12)  # both models
    assert not np.allclose(a.state.own_error_ned_m[0], b.state.own_error_ned_m[0])  # own parts differ
    # the documented recipe: the fleet seed's stream with the fixed spawn key, from epoch 0
    z = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(GPS_COMMON_SPAWN_KEY,))).standard_normal(3)
    assert np.array_equal(CommonGpsError(p).at(0), p.common_sigma_ned_m * z)


def test_the_common_part_is_the_same_in_another_process(geo):
    code = (  # a vehicle of the same fleet in another process: 2 receivers, its own generator
        "import json, numpy as np\n"
        "from firmware_model.sensors.gps import GpsParams, advance_error, gps_init\n"
        "p, rng = GpsParams(common_seed=5), np.random.default_rng(123)\n"
        "st = gps_init(p, 2, rng)\n"
        "for k in range(16):\n"
        "    advance_error(p, st, 0.2 * k, rng)\n"
        "print(json.dumps([st.common.k, [float(v) for v in st.common.value]]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    k, value = json.loads(out.stdout)
    here = GpsModel(GpsParams(common_seed=5), 4, np.random.default_rng(999), ORIGIN, geo)
    _fly(here, 4, 0.0, 25.0, 3.0)  # other receivers, another vehicle generator, another loop rate
    assert k == here.state.common.k == 15  # the epoch of the fix at 3.0 s
    assert [float(v) for v in here.state.common.value] == value  # bit for bit (json floats round-trip)


def test_the_common_part_depends_on_the_fleet_seed_alone():
    c1 = CommonGpsError(GpsParams(common_seed=1))
    c2 = CommonGpsError(GpsParams(common_seed=2))
    assert not np.allclose(c1.at(10), c2.at(10))
    # a pure function of (seed, epoch): asked out of order, it gives the same values
    later, earlier = c1.at(40).copy(), c1.at(3).copy()
    fresh = CommonGpsError(GpsParams(common_seed=1))
    assert np.array_equal(fresh.at(3), earlier) and np.array_equal(fresh.at(40), later)
    # it never draws from the vehicle's generator: the generator ends where it ends without it
    rngs = {}
    for f in (0.0, 0.9):
        p = GpsParams(common_fraction=f, common_seed=4)
        rng = np.random.default_rng(3)
        st = gps_init(p, 2, rng)
        for k in range(12):
            advance_error(p, st, 0.2 * k, rng)
        rngs[f] = rng.bit_generator.state
    assert rngs[0.0] == rngs[0.9]


def test_the_vehicle_carries_its_gps_parameters_into_the_emulated_autopilot():
    from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams

    gps = GpsParams(common_fraction=0.3, common_seed=9)
    params = VehicleParams(avionics="emulated", gps=gps)
    batch = VehicleBatch([InitialCondition()], params, np.random.default_rng(1))
    assert batch.autopilot.gps.params == gps
    # its common part is the fleet seed's, whatever the vehicle's generator
    assert np.array_equal(batch.autopilot.gps.state.common.at(25), CommonGpsError(gps).at(25))
    with pytest.raises(ValueError, match="gps.rate_hz"):  # one GPS rate for the vehicle and its receiver
        VehicleParams(gps=GpsParams(rate_hz=10.0))


# -- common_fraction = 0: today's independent model ------------------------------------------------
def test_zero_common_fraction_is_the_independent_model_bit_for_bit(geo):
    """The own part consumes the vehicle generator exactly as the single process did."""
    p = GpsParams(common_fraction=0.0)
    n, times = 3, [0.0, 0.2, 0.4, 0.6, 1.0, 1.2, 30.0, 30.2]
    rng, twin = np.random.default_rng(21), np.random.default_rng(21)
    st = gps_init(p, n, rng)
    assert st.common is None
    # the single Gauss-Markov process of the independent model, written out
    sigma = np.array([p.horizontal_sigma_m] * 2 + [p.vertical_sigma_m])
    e = sigma * twin.standard_normal((n, 3))
    last = None
    for t in times:
        if last is not None:
            a = math.exp(-max(t - last, 0.0) / p.own_correlation_time_s)
            e = a * e + sigma * math.sqrt(1.0 - a * a) * twin.standard_normal((n, 3))
        vel_noise = twin.standard_normal((n, 2))  # the fix's velocity noise comes next
        last = t
        fix = gps_fix(truth(n, t), p, st, rng, geo)
        assert np.array_equal(st.pos_error_ned_m, e)
        vel = np.array([12.5, 0.0]) + p.velocity_sigma_mps * vel_noise
        half_step = 0.005 * 1852 / 3600  # speed is quantized to 0.01 kn
        assert np.max(np.abs(fix.ground_speed_mps - np.hypot(vel[:, 0], vel[:, 1]))) <= half_step + 1e-12
    assert rng.bit_generator.state == twin.bit_generator.state


# -- the total still reads 2.6 m as CEP --------------------------------------------------------------
def test_total_error_is_still_2_6_m_cep_over_many_fleets(geo):
    """With the default split the common part is one draw per fleet, so the spread of the total
    needs many fleets: 6000 fleet seeds, one receiver and one fix each."""
    seeds = 6000
    err = np.empty((seeds, 3))
    pos_rng = np.random.default_rng(31)
    for s in range(seeds):
        p = GpsParams(common_seed=s)
        rng = np.random.default_rng(20_000 + s)
        pos = pos_rng.uniform(-2000, 2000, (1, 3)) * [1, 1, 0.1]
        st = gps_init(p, 1, rng)
        err[s] = gps_fix(truth(1, 0.0, pos=pos), p, st, rng, geo).pos_ned_m[0] - pos[0]
    radius = np.hypot(err[:, 0], err[:, 1])
    # the median of N = 6000 Rayleigh radii: sd 0.849 sigma / sqrt(N) = 0.9 % of the median; 3 %
    assert np.median(radius) == pytest.approx(2.6, rel=0.03)
    # per-axis sd: relative sd 1 / sqrt(2 N) = 0.9 %; 3.5 %
    assert err[:, :2].std(axis=0) == pytest.approx([SIGMA_H, SIGMA_H], rel=0.035)
    assert err[:, 2].std() == pytest.approx(1.5 * SIGMA_H, rel=0.035)
