"""Truth: linear perturbations about trim plus nonlinear navigation kinematics."""

import numpy as np
import pytest

from firmware_model.world.airframe import load_airframe
from firmware_model.world.dynamics import AirframeDynamics, rotation_body_to_ned
from link.units import GRAVITY_MPS2


def make(heading_deg, n=1):
    af = load_airframe()
    return AirframeDynamics(af, n, 0.01, np.zeros((n, 3)), np.full(n, np.deg2rad(heading_deg)))


@pytest.mark.parametrize("heading_deg", [0.0, 90.0, 180.0, -135.0])
def test_trim_flight_is_straight_and_level_at_any_heading(heading_deg):
    dyn = make(heading_deg)
    for _ in range(1000):
        dyn.step(np.zeros((1, 4)))
    t = dyn.truth
    psi = np.deg2rad(heading_deg)
    # the trim point of Eq. 17 is an equilibrium: level flight along the heading. U0 = 12.5 m/s
    # is the body-x component; at alpha0 = theta0 the flight speed is U0 / cos(theta0).
    V = 12.5 / np.cos(load_airframe().theta0_rad)
    expected = 10.0 * V * np.array([np.cos(psi), np.sin(psi)])
    np.testing.assert_allclose(t.pos_ned_m[0, :2], expected, atol=1e-6)
    assert abs(t.pos_ned_m[0, 2]) < 1e-6
    assert t.airspeed_mps[0] == pytest.approx(V, abs=1e-9)


def test_specific_force_at_trim_is_minus_gravity_in_body_axes():
    dyn = make(0.0)
    f = dyn.truth.specific_force_body_mps2[0]
    th0 = load_airframe().theta0_rad
    np.testing.assert_allclose(f, [GRAVITY_MPS2 * np.sin(th0), 0.0, -GRAVITY_MPS2 * np.cos(th0)], atol=1e-9)


def test_rotation_is_proper(rng):
    ang = rng.uniform(-np.pi, np.pi, (50, 3))
    R = rotation_body_to_ned(ang[:, 0], ang[:, 1] / 2, ang[:, 2])
    np.testing.assert_allclose(
        R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_surfaces_saturate_at_the_paper_limits():
    dyn = make(0.0)
    applied = dyn.step(np.array([[1.0, 10.0, -2.0, 2.0]]))
    np.testing.assert_allclose(applied, [[0.35, 5.45, -0.79, 0.79]])
    applied = dyn.step(np.array([[-1.0, -10.0, 2.0, -2.0]]))
    np.testing.assert_allclose(applied, [[-0.35, -0.35, 0.79, -0.79]])


def test_large_heading_change_integrates_from_heading_not_small_angles():
    dyn = make(0.0)
    dyn.x[0, 8] = np.deg2rad(170.0)  # far from the linearisation's psi = 0
    dyn._refresh_truth()
    p0 = dyn.truth.pos_ned_m.copy()
    for _ in range(100):
        dyn.step(np.zeros((1, 4)))
    d = dyn.truth.pos_ned_m - p0
    assert np.rad2deg(np.arctan2(d[0, 1], d[0, 0])) == pytest.approx(170.0, abs=1e-6)
    assert np.linalg.norm(d[0, :2]) == pytest.approx(12.5 / np.cos(load_airframe().theta0_rad), rel=1e-9)
