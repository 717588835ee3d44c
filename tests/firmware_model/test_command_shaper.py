"""Command shaping: rate limits, coordinated bank, no heading overshoot."""

import numpy as np
import pytest

from firmware_model.firmware.command_shaper import CommandShaper, ShaperParams
from link.units import GRAVITY_MPS2


def run(shaper, U, theta, psi, seconds):
    out = []
    for _ in range(int(seconds / shaper.dt_s)):
        shaper.update(U, theta, psi)
        out.append(
            (
                shaper.U_ref.copy(),
                shaper.theta_ref.copy(),
                shaper.psi_ref.copy(),
                shaper.r_ref.copy(),
                shaper.phi_ref.copy(),
            )
        )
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


@pytest.mark.parametrize(
    "field,value", [("roll_rate_dps", 0.0), ("U_min_mps", float("nan")), ("phi_max_deg", 85.0)]
)
def test_bad_parameters_name_themselves(field, value):
    with pytest.raises(ValueError, match=field):
        ShaperParams(**{field: value})


def test_firmware_pitch_clamps_at_its_own_limit_and_rate():
    p = ShaperParams(pitch_max_deg=8.0, pitch_rate_dps=10.0)
    s = CommandShaper(2, 0.01, p)
    s.reset(12.5, 0.0, 0.0)
    U, th, psi, r, phi = run(s, np.full(2, 12.5), np.deg2rad([25.0, -25.0]), np.zeros(2), 2.0)
    np.testing.assert_allclose(np.rad2deg(th[-1]), [8.0, -8.0])
    assert np.max(np.abs(np.diff(th, axis=0))) <= np.deg2rad(10.0) * 0.01 + 1e-12  # 10 deg/s


def run_attitude(shaper, U, theta, psi, phi, seconds):
    out = []
    for _ in range(int(round(seconds / shaper.dt_s))):
        shaper.update(U, theta, psi, phi)
        out.append((shaper.U_ref.copy(), shaper.psi_ref.copy(), shaper.r_ref.copy(), shaper.phi_ref.copy()))
    return [np.array(x) for x in zip(*out)]


def test_ardupilot_vehicles_bank_to_the_commanded_roll_and_turn_by_it():
    """Profile "ardupilot" (vehicle 1) banks to phi_cmd at the roll-rate limit, ignores psi_cmd,
    and its heading reference turns at the coordinated rate; vehicle 0 (paper) ignores phi_cmd."""
    p = ShaperParams()
    s = CommandShaper(2, 0.01, p, attitude=np.array([False, True]))
    s.reset(12.5, 0.0, 0.0)
    phi_cmd = np.deg2rad([20.0, 20.0])
    U, psi, r, phi = run_attitude(s, np.full(2, 12.5), np.zeros(2), np.zeros(2), phi_cmd, 4.0)
    assert np.max(np.abs(phi[:, 0])) < 1e-12  # paper: heading held, the roll command unread
    assert phi[-1, 1] == pytest.approx(np.deg2rad(20.0))
    assert np.max(np.diff(phi[:, 1])) <= np.deg2rad(p.roll_rate_dps) * 0.01 + 1e-12
    np.testing.assert_allclose(r[:, 1], GRAVITY_MPS2 * np.tan(phi[:, 1]) / 12.5, rtol=1e-12)
    assert psi[-1, 1] > np.deg2rad(30.0)  # turned right, though psi_cmd stayed 0
    # the bank limit clamps a larger command
    s2 = CommandShaper(1, 0.01, p, attitude=np.array([True]))
    s2.reset(12.5, 0.0, 0.0)
    _, _, _, phi2 = run_attitude(s2, np.array([12.5]), np.zeros(1), np.zeros(1), np.deg2rad([-50.0]), 4.0)
    assert phi2[-1, 0] == pytest.approx(-np.deg2rad(p.phi_max_deg))


def test_ardupilot_vehicles_need_a_roll_command():
    s = CommandShaper(1, 0.01, attitude=np.array([True]))
    s.reset(12.5, 0.0, 0.0)
    with pytest.raises(ValueError, match="phi_cmd"):
        s.update(np.array([12.5]), np.zeros(1), np.zeros(1))


# -- the first tick from rest, and the edges of the limits (mutation testing, docs/mutation.md) ---
def test_the_first_tick_from_rest_moves_each_reference_by_one_rate_step():
    """From rest, one 10 ms tick moves the pitch by pitch_rate dt, the turn rate by rdot_max dt
    (a heading step to the right) and an "ardupilot" vehicle's bank by roll_rate dt: the rate
    limits hold from the first tick, not only between later ones."""
    p = ShaperParams()
    dt, U = 0.01, 12.5
    s = CommandShaper(2, dt, p, attitude=np.array([False, True]))
    s.reset(U, 0.0, 0.0)
    s.update(np.full(2, U), np.deg2rad([10.0, 10.0]), np.deg2rad([90.0, 0.0]), np.deg2rad([0.0, 20.0]))
    np.testing.assert_allclose(s.theta_ref, np.deg2rad(p.pitch_rate_dps) * dt, rtol=1e-12)
    rdot_max = GRAVITY_MPS2 * np.deg2rad(p.roll_rate_dps) / U
    assert s.r_ref[0] == pytest.approx(rdot_max * dt, rel=1e-12)
    assert s.phi_ref[1] == pytest.approx(np.deg2rad(p.roll_rate_dps) * dt, rel=1e-12)


def test_an_ardupilot_heading_reference_wraps_through_pi():
    s = CommandShaper(1, 0.01, attitude=np.array([True]))
    s.reset(12.5, 0.0, np.pi - 1e-4)
    s.phi_ref[:] = np.deg2rad(30.0)  # banked right: the heading grows through +pi
    s.update(np.array([12.5]), np.zeros(1), np.zeros(1), np.deg2rad([30.0]))
    turned = np.pi - 1e-4 + GRAVITY_MPS2 * np.tan(np.deg2rad(30.0)) / 12.5 * 0.01
    assert s.psi_ref[0] == pytest.approx(turned - 2 * np.pi, abs=1e-12)  # in (-pi, pi]


def test_the_attitude_mask_is_kept_and_must_have_one_flag_per_vehicle():
    s = CommandShaper(2, 0.01, attitude=[0, 1])
    assert s.n == 2 and s.attitude.tolist() == [False, True]
    with pytest.raises(ValueError, match=r"attitude must have shape \(2,\); got \(3,\)"):
        CommandShaper(2, 0.01, attitude=np.array([True, False, True]))


def test_shaper_limits_at_their_edges():
    assert ShaperParams(phi_max_deg=79.9).phi_max_deg == 79.9
    with pytest.raises(ValueError, match="shaper.phi_max_deg must be < 80"):
        ShaperParams(phi_max_deg=80.0)
    with pytest.raises(ValueError, match="shaper.U_max_mps must exceed U_min_mps"):
        ShaperParams(U_min_mps=12.0, U_max_mps=12.0)
    s = CommandShaper(1, 0.01, attitude=np.array([True]))
    with pytest.raises(ValueError, match="^phi_cmd is needed for the vehicles that fly the commanded roll$"):
        s.update(np.array([12.5]), np.zeros(1), np.zeros(1))
