"""Eq. 17 with Tables 1-2: the matrices, their modes, and the data-file choices (ERRATA)."""

import numpy as np
import pytest

from firmware_model.world.airframe import airframe_from_dict, load_airframe, modes


def test_longitudinal_modes_match_errata():
    ev = np.sort_complex(modes(load_airframe().lon))
    # ERRATA "Z_q": short period -17.5 +- 14.9j, phugoid -0.04 +- 0.74j
    short = ev[np.argmin(ev.real)]
    assert short.real == pytest.approx(-17.48, abs=0.05)
    assert abs(short.imag) == pytest.approx(14.93, abs=0.05)
    phugoid = ev[np.argmax(ev.real)]
    assert phugoid.real == pytest.approx(-0.042, abs=0.005)
    assert abs(phugoid.imag) == pytest.approx(0.742, abs=0.005)


def test_lateral_spiral_slightly_unstable_and_heading_integrator():
    ev = modes(load_airframe().lat)
    real = np.sort(ev.real)
    assert np.isclose(real, 0.0, atol=1e-9).sum() == 1  # psi integrates r
    spiral = max(v.real for v in ev if abs(v.imag) < 1e-9 and abs(v.real) > 1e-9 and v.real > 0)
    assert 0.01 <= spiral <= 0.03  # ERRATA: about +0.01 to +0.03 1/s


def test_mislabelled_rows_are_resolved():
    af = load_airframe()
    assert af.lat.A[0, 0] == -0.68  # Table 2 "Y_U" is Y_v
    assert af.lat.B[2, 1] == -226.79  # "N_dt" is N_dr
    assert af.lon.B[2, 0] == -205.25  # M_de
    assert np.all(af.lat.B[3:] == 0)  # phi and psi rows of the lateral B are zero


def test_y_r_reading_is_a_one_line_change():
    import tomllib
    from importlib import resources

    data = tomllib.loads((resources.files("firmware_model") / "data" / "airframe_savanna.toml").read_text())
    combined = airframe_from_dict(data)
    data["lateral"]["Y_r_is_combined"] = False
    literal = airframe_from_dict(data)
    assert combined.lat.A[0, 2] == pytest.approx(-12.2)
    assert literal.lat.A[0, 2] == pytest.approx(-24.7)


def test_limits_and_trim():
    af = load_airframe()
    assert af.U0_mps == 12.5
    assert np.rad2deg(af.theta0_rad) == pytest.approx(-0.447)
    np.testing.assert_allclose(af.surface_min, [-0.35, -0.35, -0.79, -0.79])
    np.testing.assert_allclose(af.surface_max, [0.35, 5.45, 0.79, 0.79])


def _paper_data() -> dict:
    import tomllib
    from importlib import resources

    return tomllib.loads((resources.files("firmware_model") / "data" / "airframe_savanna.toml").read_text())


def test_span():
    assert load_airframe().wingspan_m == pytest.approx(0.930)  # Table 7: span 930 mm


def test_trim_reads_as_zero_perturbation():
    """W0 = U0 tan(theta0) is the one trim body velocity of the truth and of the servo's states."""
    from firmware_model.firmware.perturbation import perturbation_states
    from firmware_model.world.dynamics import AirframeDynamics

    af = load_airframe()
    dyn = AirframeDynamics(af, 2, 0.01, np.zeros((2, 3)), np.array([0.0, 2.0]))
    assert dyn.truth.vel_body_air_mps[:, 2] == pytest.approx(af.W0_mps)
    assert af.W0_mps < 0  # level trim at theta0 < 0: alpha0 = theta0 is negative
    x = perturbation_states(dyn.truth, af)
    np.testing.assert_allclose(x[:, :8], 0.0, atol=1e-12)
    np.testing.assert_allclose(x[:, 8], [0.0, 2.0])


@pytest.mark.parametrize("span", [None, 0.0, -0.93, float("nan"), "0.93", True])
def test_a_missing_or_bad_span_is_an_error_naming_it(span):
    data = _paper_data()
    if span is None:
        del data["geometry"]
    else:
        data["geometry"]["wingspan_m"] = span
    with pytest.raises(ValueError, match="geometry.wingspan_m"):
        airframe_from_dict(data)
