"""Eq. 7 direction cosine matrix: a proper rotation (ERRATA fix of element (2,2))."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from gcs.dcm import dcm

angle_deg = st.floats(min_value=-360.0, max_value=360.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(angle_deg, angle_deg, angle_deg)
def test_dcm_is_orthonormal_with_det_plus_one(phi, theta, psi):
    R = dcm((phi, theta, psi))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)


@settings(max_examples=100, deadline=None)
@given(angle_deg, angle_deg, angle_deg)
def test_dcm_matches_an_independent_3_2_1_rotation(phi, theta, psi):
    # r' = R r maps NED components to the frame reached by yaw psi, pitch theta, roll phi.
    expected = Rotation.from_euler("ZYX", [psi, theta, phi], degrees=True).as_matrix().T
    np.testing.assert_allclose(dcm((phi, theta, psi)), expected, atol=1e-13)


def test_errata_element_2_2_is_plus_cos_phi_cos_psi():
    # Regression for the paper's misprint (ERRATA "DCM"): with all angles zero the printed
    # matrix has -1 at (2,2) and flips y; the standard DCM is the identity.
    np.testing.assert_array_equal(dcm((0.0, 0.0, 0.0)), np.eye(3))
    phi, theta, psi = np.radians([10.0, 20.0, 30.0])
    expected_22 = np.sin(phi) * np.sin(theta) * np.sin(psi) + np.cos(phi) * np.cos(psi)
    assert dcm((phi, theta, psi), degrees=False)[1, 1] == pytest.approx(expected_22, rel=1e-15)


def test_yaw_90_maps_east_to_formation_x():
    # Psi = 90 deg: the formation's x' axis points east.
    R = dcm((0.0, 0.0, 90.0))
    np.testing.assert_allclose(R @ [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("bad", [(1.0, 2.0), (1.0, 2.0, 3.0, 4.0), (0.0, float("nan"), 0.0)])
def test_dcm_rejects_bad_angles(bad):
    with pytest.raises(ValueError, match="euler"):
        dcm(bad)
