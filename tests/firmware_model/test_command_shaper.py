"""Command shaping: rate limits, coordinated bank, no heading overshoot."""

import numpy as np
import pytest

from firmware_model.command_shaper import CommandShaper, ShaperParams
from link.units import GRAVITY_MPS2


def run(shaper, U, theta, psi, seconds):
    out = []
    for _ in range(int(seconds / shaper.dt_s)):
        shaper.update(U, theta, psi)
        out.append((shaper.U_ref.copy(), shaper.theta_ref.copy(), shaper.psi_ref.copy(), shaper.r_ref.copy(), shaper.phi_ref.copy()))
    return [np.array(x) for x in zip(*out)]


def test_heading_step_respects_bank_and_roll_rate_without_overshoot():
    p = ShaperParams()
    s = CommandShaper(1, 0.01, p)
    s.reset(12.5, 0.0, 0.0)
    U, th, psi, r, phi = run(s, np.array([12.5]), np.array([0.0]), np.array([np.pi / 2]), 20.0)
    assert np.max(np.abs(phi)) <= np.deg2rad(p.phi_max_deg) + 1e-9
    roll_rate = np.diff(phi[:, 0]) / 0.01
    assert np.max(np.abs(roll_rate)) <= np.deg2rad(p.roll_rate_dps) * 1.05  # small-angle bound of rdot
    # the braking curve stops the turn on the target; discretisation leaves < 0.25 deg overshoot
    assert np.rad2deg(np.max(psi) - np.pi / 2) < 0.25
    assert psi[-1, 0] == pytest.approx(np.pi / 2, abs=1e-3)
    # coordinated: phi = atan(U r / g) at every tick
    np.testing.assert_allclose(np.tan(phi[:, 0]), U[:, 0] * r[:, 0] / GRAVITY_MPS2, atol=1e-12)


def test_heading_takes_the_short_way_across_pi():
    s = CommandShaper(1, 0.01)
    s.reset(12.5, 0.0, np.deg2rad(170.0))
    _, _, psi, r, _ = run(s, np.array([12.5]), np.array([0.0]), np.array([np.deg2rad(-170.0)]), 5.0)
    assert np.max(r) > 0.1  # turning right, through 180 ...
    off_south = np.rad2deg(np.abs(np.pi - np.abs(psi[:, 0])))
    assert np.max(off_south) <= 10.25  # ... never the long way round through north
    assert np.rad2deg(psi[-1, 0]) == pytest.approx(-170.0, abs=0.1)


def test_speed_slews_asymmetrically_and_clamps():
    p = ShaperParams()
    s = CommandShaper(2, 0.01, p)
    s.reset(12.5, 0.0, 0.0)
    U, *_ = run(s, np.array([30.0, 5.0]), np.zeros(2), np.zeros(2), 1.0)
    assert U[-1, 0] == pytest.approx(12.5 + p.accel_mps2 * 1.0)
    assert U[-1, 1] == pytest.approx(12.5 - p.decel_mps2 * 1.0)
    U, *_ = run(s, np.array([30.0, 5.0]), np.zeros(2), np.zeros(2), 60.0)
    np.testing.assert_allclose(U[-1], [p.U_max_mps, p.U_min_mps])


@pytest.mark.parametrize("field,value", [("roll_rate_dps", 0.0), ("U_min_mps", float("nan")), ("phi_max_deg", 85.0)])
def test_bad_parameters_name_themselves(field, value):
    with pytest.raises(ValueError, match=field):
        ShaperParams(**{field: value})
