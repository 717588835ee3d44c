"""IDG-300 / ADXL330 board model (imu.py): two gyro axes only, scale factors, offsets, noise, lag."""

import math

import numpy as np
import pytest

from firmware_model.sensors.adc import AdcParams, ideal_counts
from firmware_model.sensors.imu import (
    CHANNELS,
    AccelParams,
    GyroParams,
    ImuParams,
    imu_init,
    imu_sample,
)
from firmware_model.world.truth import TruthState
from link.units import GRAVITY_MPS2

G = GRAVITY_MPS2


def truth(n, rates=(0.0, 0.0, 0.0), f=(0.0, 0.0, -G)):
    return TruthState(
        time_s=0.0,
        pos_ned_m=np.zeros((n, 3)),
        vel_ned_mps=np.zeros((n, 3)),
        airspeed_mps=np.full(n, 12.5),
        euler_rad=np.zeros((n, 3)),
        body_rates_rps=np.tile(np.asarray(rates, dtype=float), (n, 1)),
        specific_force_body_mps2=np.tile(np.asarray(f, dtype=float), (n, 1)),
    )


def quiet():
    """Nominal board: no offsets spread, no noise, no scale error."""
    return ImuParams(
        GyroParams(zero_rate_sigma_v=0.0, noise_density_dps_rthz=0.0, sensitivity_sigma_frac=0.0),
        AccelParams(zero_g_sigma_v=0.0, noise_density_ug_rthz=(0.0, 0.0, 0.0), sensitivity_sigma_frac=0.0),
    )


@pytest.fixture
def rng():
    return np.random.default_rng(11)


def test_channels_gyro_has_no_yaw_axis(rng):
    assert CHANNELS == ("gyro_x", "gyro_y", "accel_x", "accel_y", "accel_z")
    p = ImuParams()
    st = imu_init(p, 4, rng)
    out = imu_sample(truth(4), p, st, rng, 0.01)
    assert out.gyro_v.shape == (4, 2)
    assert out.accel_v.shape == (4, 3)


def test_yaw_rate_never_reaches_the_outputs():
    p = ImuParams()
    outs = []
    for r in (0.0, 3.0):  # rad/s of yaw rate
        g = np.random.default_rng(3)
        st = imu_init(p, 2, g)
        outs.append(np.stack([imu_sample(truth(2, (0.1, -0.2, r)), p, st, g, 0.01).volts for _ in range(5)]))
    assert np.array_equal(outs[0], outs[1])


def test_gyro_scale_2mV_per_dps_and_clipping_at_500_dps(rng):
    p = quiet()
    st = imu_init(p, 1, rng)
    for dps, want in ((0.0, 1.5), (100.0, 1.7), (-250.0, 1.0), (500.0, 2.5), (1000.0, 2.5), (-900.0, 0.5)):
        st.volts = None
        v = imu_sample(truth(1, (math.radians(dps), math.radians(-dps), 0.0)), p, st, rng, 0.01)
        assert v.gyro_v[0, 0] == pytest.approx(want, abs=1e-9)
        assert v.gyro_v[0, 1] == pytest.approx(3.0 - want, abs=1e-9)


def test_accel_300mV_per_g_level_at_rest(rng):
    p = quiet()
    st = imu_init(p, 1, rng)
    v = imu_sample(truth(1), p, st, rng, 0.01).accel_v[0]
    assert v == pytest.approx([1.5, 1.5, 1.2], abs=1e-9)  # f = (0, 0, -g): z reads -1 g
    st.volts = None
    v = imu_sample(truth(1, f=(2 * G, -5 * G, 0.0)), p, st, rng, 0.01).accel_v[0]
    assert v == pytest.approx([1.5 + 0.6, 1.5 - 0.3 * 3.6, 1.5], abs=1e-9)  # -5 g clips at -3.6 g


def test_zero_rate_offsets_per_axis_per_vehicle():
    p = ImuParams()
    st = imu_init(p, 4000, np.random.default_rng(1))
    z = st.zero_v[:, :2]
    assert np.mean(z) == pytest.approx(1.5, abs=0.01)
    assert np.std(z) == pytest.approx(0.15, rel=0.05)
    assert np.corrcoef(z[:, 0], z[:, 1])[0, 1] == pytest.approx(0.0, abs=0.05)  # independent axes
    z_acc = st.zero_v[:, 2:]
    assert np.std(z_acc) == pytest.approx(0.05, rel=0.05)


def test_stationary_noise_matches_the_density(rng):
    p = ImuParams()
    n, T = 200, 1000
    st = imu_init(p, n, rng)
    tr = truth(n)
    v = np.stack([imu_sample(tr, p, st, rng, 0.01).volts for _ in range(T)])
    sd = (v - v.mean(axis=0)).std(axis=(0, 1))
    want = p.noise_sigma_v()
    # gyro placeholder: 0.014 deg/s/rtHz * sqrt(pi/2 * 140 Hz) * 2 mV/(deg/s) = 0.41 mV
    assert want[0] == pytest.approx(0.014 * math.sqrt(math.pi / 2 * 140) * 2e-3, rel=1e-9)
    # ADXL330: 280 ug/rtHz * sqrt(pi/2 * 50 Hz) * 300 mV/g = 0.74 mV (X, Y), 350 ug -> 0.93 mV (Z)
    assert want[2] == pytest.approx(280e-6 * math.sqrt(math.pi / 2 * 50) * 0.3, rel=1e-9)
    assert sd == pytest.approx(want, rel=0.03)
    # quantization dominates: one A/D count (3.22 mV) is several noise sigmas
    assert np.all(want < AdcParams().lsb_v / 3)


def test_first_order_lag_of_the_accelerometer(rng):
    p = quiet()
    st = imu_init(p, 1, rng)
    dt = 1e-4
    imu_sample(truth(1), p, st, rng, dt)  # settled at rest
    tau = 1.0 / (2 * math.pi * 50.0)
    k = int(round(tau / dt))
    for _ in range(k):
        v = imu_sample(truth(1, f=(G, 0.0, -G)), p, st, rng, dt)
    frac = (v.accel_v[0, 0] - 1.5) / 0.3
    assert frac == pytest.approx(1 - math.exp(-1), abs=0.01)


def test_one_gyro_count_is_about_1_6_dps():
    p, a = quiet(), AdcParams()
    rng = np.random.default_rng(0)
    st = imu_init(p, 1, rng)
    step_dps = a.lsb_v / p.gyro.sensitivity_v_per_dps
    counts = []
    for k in range(6):
        st.volts = None
        v = imu_sample(truth(1, (math.radians(k * step_dps + 0.1), 0.0, 0.0)), p, st, rng, 0.01)
        counts.append(int(ideal_counts(v.gyro_v, a)[0, 0]))
    assert np.all(np.diff(counts) == 1)
    assert step_dps == pytest.approx(1.61, abs=0.01)


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: ImuParams(GyroParams(sensitivity_v_per_dps=0.0)), "gyro.sensitivity_v_per_dps"),
        (lambda: ImuParams(accel=AccelParams(bandwidth_hz=-1.0)), "accel.bandwidth_hz"),
        (lambda: ImuParams(GyroParams(noise_density_dps_rthz=-1.0)), "gyro.noise_density_dps_rthz"),
        (lambda: ImuParams(supply_v=0.0), "supply_v"),
    ],
)
def test_bad_parameters_name_themselves(make, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        make()
