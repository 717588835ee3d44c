"""The Davison servo design (Eqs. 11-16): rank test, pole placement, discrete loop."""

import numpy as np
import pytest

from firmware_model.firmware.servo_design import LAT_POLES, LON_POLES, design_servo, rank_test, servo_report
from firmware_model.world.airframe import load_airframe


def test_rank_test_eq15_both_channels():
    af = load_airframe()
    assert rank_test(af.lon) == (6, 6)
    assert rank_test(af.lat) == (7, 7)


@pytest.mark.parametrize("rate", [50.0, 100.0])
def test_discrete_closed_loop_eigenvalues_are_the_mapped_pole_set(rate):
    d = design_servo(rate)
    for servo, poles in ((d.lon, LON_POLES), (d.lat, LAT_POLES)):
        z = np.sort_complex(servo.closed_loop_z)
        want = np.sort_complex(np.exp(np.array(poles) / rate).astype(complex))
        np.testing.assert_allclose(z, want, atol=1e-6)
        assert np.max(np.abs(z)) < 1.0


def test_poles_are_a_cluster_near_minus_ten_repeated_at_most_twice():
    for poles in (LON_POLES, LAT_POLES):
        values, counts = np.unique(poles, return_counts=True)
        assert counts.max() <= 2
        assert np.all((values <= -10.0) & (values >= -11.5))


def test_continuous_design_places_eq14_poles():
    af = load_airframe()
    d = design_servo(100.0)
    for servo, ch, poles in ((d.lon, af.lon, LON_POLES), (d.lat, af.lat, LAT_POLES)):
        n, p = ch.A.shape[0], ch.C.shape[0]
        Aa = np.block([[ch.A, np.zeros((n, p))], [ch.C, np.zeros((p, p))]])
        Ba = np.vstack([ch.B, np.zeros((p, 2))])
        K = np.hstack([servo.K1_continuous, servo.K2_continuous])
        got = np.sort_complex(np.linalg.eigvals(Aa - Ba @ K))
        np.testing.assert_allclose(got, np.sort_complex(np.array(poles, dtype=complex)), atol=1e-6)


def test_report_is_plain_data():
    import json

    r = servo_report(design_servo(100.0))
    json.dumps(r)
    assert r["longitudinal"]["rank_eq15"] == 6 and r["lateral"]["rank_eq15"] == 7
    assert r["lateral"]["max_abs_z"] == pytest.approx(np.exp(-10 / 100), rel=1e-6)


def test_bad_loop_rate_is_rejected():
    with pytest.raises(ValueError, match="loop_rate_hz"):
        design_servo(0.0)
