"""SH7145F 10-bit A/D model (adc.py): integer counts, clipping, LSB size, the +-4 LSB error budget."""

import numpy as np
import pytest

from firmware_model.sensors.adc import AdcParams, adc_convert, adc_init, ideal_counts
from firmware_model.sensors.imu import GyroParams


@pytest.fixture
def rng():
    return np.random.default_rng(20240601)


def test_counts_are_integers_and_clipped(rng):
    p = AdcParams()
    st = adc_init(p, 2, 4, rng)
    volts = np.array([[-1.0, 0.0, 3.3, 5.0], [-0.001, 1.65, 3.2999, 100.0]])
    c = adc_convert(volts, p, st, rng)
    assert np.issubdtype(c.dtype, np.integer)
    assert c.min() >= 0 and c.max() <= 1023
    assert c[0, 0] == 0 and c[1, 0] == 0  # below 0 V
    assert c[0, 3] == 1023 and c[1, 3] == 1023  # above the reference


def test_lsb_is_3_22_mV_and_one_gyro_count_is_1_6_dps():
    p = AdcParams()
    assert p.lsb_v == pytest.approx(3.3 / 1024)
    assert p.lsb_v * 1e3 == pytest.approx(3.223, abs=1e-3)
    dps_per_count = p.lsb_v / GyroParams().sensitivity_v_per_dps
    assert dps_per_count == pytest.approx(1.611, abs=1e-3)  # hardware.md: ~1.6 deg/s


def test_error_free_converter_rounds_to_the_nearest_code(rng):
    p = AdcParams(offset_error_lsb=0.0, gain_error_lsb=0.0, random_error_lsb=0)
    st = adc_init(p, 1, 1, rng)
    v = np.linspace(-0.1, 3.4, 50001).reshape(-1, 1)
    st_many = adc_init(p, v.shape[0], 1, rng)
    c = adc_convert(v, p, st_many, rng)
    assert np.array_equal(c, ideal_counts(v, p))
    assert np.all(np.diff(c[:, 0]) >= 0)  # monotonic
    codes = np.unique(c)
    assert codes[0] == 0 and codes[-1] == 1023 and len(codes) == 1024  # every code reached
    assert adc_convert(np.array([[p.lsb_v * 100.49]]), p, st, rng)[0, 0] == 100
    assert adc_convert(np.array([[p.lsb_v * 100.51]]), p, st, rng)[0, 0] == 101


def test_total_error_within_4_lsb_and_random_part_is_plus_minus_one(rng):
    p = AdcParams()
    assert p.max_error_lsb == 4
    n, ch, T = 200, 5, 400
    st = adc_init(p, n, ch, rng)
    v = rng.uniform(0.05, 3.25, (n, ch))  # held inputs, away from the clip
    samples = np.stack([adc_convert(v, p, st, rng) for _ in range(T)])  # (T, n, ch)
    err = samples - ideal_counts(v, p)[None]
    assert np.max(np.abs(err)) <= 4
    # the random part: around each channel's fixed part, exactly {-1, 0, +1}, about 1/3 each
    fixed = np.floor(v * st.scale + st.offset_lsb + 0.5).astype(np.int64)
    rand = samples - fixed[None]
    assert set(np.unique(rand).tolist()) == {-1, 0, 1}
    freq = np.array([np.mean(rand == k) for k in (-1, 0, 1)])
    assert np.all(np.abs(freq - 1 / 3) < 0.01)
    # the fixed part differs between channels and vehicles (drawn once), but not in time
    mean_err = err.mean(axis=0)
    assert np.std(mean_err) > 0.5
    assert np.max(np.abs(mean_err - (fixed - ideal_counts(v, p)))) < 0.2


def test_fixed_errors_are_drawn_once_per_channel(rng):
    p = AdcParams()
    st = adc_init(p, 3, 5, rng)
    assert st.offset_lsb.shape == (3, 5)
    assert np.all(np.abs(st.offset_lsb) <= p.offset_error_lsb)
    assert np.all(np.abs(st.gain_error * p.max_count) <= p.gain_error_lsb)


def test_seeded_runs_repeat():
    p = AdcParams()
    v = np.full((3, 5), 1.5)
    out = []
    for _ in range(2):
        r = np.random.default_rng(5)
        st = adc_init(p, 3, 5, r)
        out.append(np.stack([adc_convert(v, p, st, r) for _ in range(300)]))
    assert np.array_equal(out[0], out[1])


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"bits": 0}, "bits"),
        ({"vref_v": 0.0}, "vref_v"),
        ({"offset_error_lsb": -1.0}, "offset_error_lsb"),
        ({"random_error_lsb": 1.5}, "random_error_lsb"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        AdcParams(**kwargs)
