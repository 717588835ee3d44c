"""Eqs. 4-5 and the attitude rules: quadrants, clamps, coordinated bank."""

import numpy as np
import pytest

from gcs.guidance import GuidanceParams, attitude_commands


def test_heading_is_atan2_in_every_quadrant():
    v = np.array([[10.0, 0, 0], [0, 10.0, 0], [-10.0, 0, 0], [0, -10.0, 0], [-10.0, -10.0, 0]])
    c = attitude_commands(v, np.arctan2(v[:, 1], v[:, 0]), GuidanceParams())
    np.testing.assert_allclose(np.rad2deg(c.psi_rad), [0, 90, 180, -90, -135])
    np.testing.assert_allclose(c.phi_rad, 0.0, atol=1e-12)  # already on course: no bank


def test_speed_is_eq4_clamped_and_pitch_follows_flight_path():
    p = GuidanceParams()
    v = np.array([[12.0, 5.0, 0.0], [30.0, 0, 0], [1.0, 0, 0], [12.5, 0.0, -1.0]])
    c = attitude_commands(v, np.zeros(4), p)
    assert c.U_mps[0] == pytest.approx(13.0)
    assert c.U_mps[1] == p.U_max_mps and c.U_mps[2] == p.U_min_mps
    # climbing at 1 m/s (NED: v_z = -1): pitch = trim + atan(1 / 12.5)
    assert c.theta_rad[3] == pytest.approx(np.deg2rad(p.trim_pitch_deg) + np.arctan2(1.0, 12.5))


def test_roll_is_the_coordinated_bank_of_the_turn_asked_for():
    p = GuidanceParams()
    c = attitude_commands(np.array([[0.0, 12.5, 0], [0.0, -12.5, 0]]), np.zeros(2), p)
    # 90 deg heading error: the turn rate saturates at the bank limit
    np.testing.assert_allclose(np.rad2deg(c.phi_rad), [p.phi_max_deg, -p.phi_max_deg])


@pytest.mark.parametrize("name,value", [("U_min_mps", -1.0), ("phi_max_deg", 89.0), ("lead_s", -0.1), ("k_psi_per_s", float("nan"))])
def test_bad_guidance_parameters(name, value):
    with pytest.raises(ValueError, match=name):
        GuidanceParams(**{name: value})
