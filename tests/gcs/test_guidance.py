"""Eqs. 4-5 and the attitude rules: quadrants, clamps, coordinated bank."""

import math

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


@pytest.mark.parametrize(
    "name,value",
    [("U_min_mps", -1.0), ("phi_max_deg", 89.0), ("lead_s", -0.1), ("k_psi_per_s", float("nan"))],
)
def test_bad_guidance_parameters(name, value):
    with pytest.raises(ValueError, match=name):
        GuidanceParams(**{name: value})


# -- the roll and pitch a vehicle of command profile "ardupilot" flies (link/wire/) -------------
G = 9.80665  # standard gravity, written here so the reference below is independent of the code


def coordinated_bank_deg(course_deg, desired_deg, V, p):
    """Independent reference: the heading error the short way round, the turn rate the roll rule
    asks for (linear, bank-limited, braking curve) and phi = atan(V r / g)."""
    d = math.radians(desired_deg - course_deg)
    e = math.atan2(math.sin(d), math.cos(d))  # (-pi, pi]
    r_max = G * math.tan(math.radians(p.phi_max_deg)) / V
    rdot_max = G * math.radians(p.roll_rate_dps) / V
    r = min(r_max, p.k_psi_per_s * abs(e), math.sqrt(2.0 * rdot_max * abs(e)))
    return math.degrees(math.atan(V * math.copysign(r, e) / G))


@pytest.mark.parametrize(
    "course_deg,desired_deg,sign",
    [
        (170.0, -170.0, +1),  # across +-180: 20 deg to the right, not 340 to the left
        (-170.0, 170.0, -1),
        (179.0, -179.0, +1),
        (350.0, 10.0, +1),  # course reported 0..360 (GLOBAL_POSITION_INT hdg), heading -180..180
        (10.0, -10.0, -1),
        (0.0, 1.0, +1),  # small: the linear part of the rule
        (90.0, -60.0, -1),  # 150 deg to the left: bank-limited
    ],
)
def test_bank_sign_and_size_across_pi_match_the_coordinated_turn(course_deg, desired_deg, sign):
    p = GuidanceParams()
    V = 12.5
    psi = math.radians(desired_deg)
    v = np.array([[V * math.cos(psi), V * math.sin(psi), 0.0]])
    c = attitude_commands(v, np.array([math.radians(course_deg)]), p)
    phi = math.degrees(c.phi_rad[0])
    assert math.copysign(1.0, phi) == sign
    assert phi == pytest.approx(coordinated_bank_deg(course_deg, desired_deg, V, p), abs=1e-9)
    assert abs(phi) <= p.phi_max_deg + 1e-9


def test_bank_from_170_to_minus_170_is_plus_not_minus_30():
    c = attitude_commands(
        np.array([[-12.5 * math.cos(math.radians(10)), -12.5 * math.sin(math.radians(10)), 0.0]]),
        np.array([math.radians(170.0)]),
        GuidanceParams(),
    )
    phi = math.degrees(c.phi_rad[0])
    assert phi > 0 and phi != pytest.approx(-30.0)
    # 20 deg of error at 12.5 m/s: the braking curve, sqrt(2 rdot_max e), below the bank limit
    assert phi == pytest.approx(
        math.degrees(math.atan(math.sqrt(2 * G * math.radians(15.0) / 12.5 * math.radians(20.0)) * 12.5 / G)),
        abs=1e-9,
    )


def test_ground_pitch_clamps_at_its_own_limit_both_ways():
    p = GuidanceParams(pitch_max_deg=15.0)
    v = np.array([[5.0, 0.0, -10.0], [5.0, 0.0, 10.0], [12.5, 0.0, -1.0]])  # steep climb, steep dive, gentle
    c = attitude_commands(v, np.zeros(3), p)
    np.testing.assert_allclose(np.rad2deg(c.theta_rad[:2]), [15.0, -15.0])
    assert math.degrees(c.theta_rad[2]) == pytest.approx(
        p.trim_pitch_deg + math.degrees(math.atan2(1.0, 12.5))
    )
    tight = attitude_commands(v[:1], np.zeros(1), GuidanceParams(pitch_max_deg=5.0))
    assert math.degrees(tight.theta_rad[0]) == pytest.approx(5.0)


@pytest.mark.parametrize(
    "name,value", [("roll_rate_dps", 0.0), ("speed_deadband_mps", -0.1), ("speed_interval_s", 61.0)]
)
def test_bad_profile_parameters(name, value):
    with pytest.raises(ValueError, match=name):
        GuidanceParams(**{name: value})


# -- the parameter limits, at their edges (mutation testing, docs/mutation.md) --------------------
@pytest.mark.parametrize(
    "name,value",
    [
        ("command_latency_s", 0.0),
        ("command_latency_s", 5.0),
        ("lead_s", 0.0),
        ("lead_s", 5.0),
        ("speed_deadband_mps", 0.0),
        ("speed_deadband_mps", 5.0),
        ("speed_interval_s", 0.0),
        ("speed_interval_s", 60.0),
        ("U_min_mps", 0.5),
        ("pitch_max_deg", 0.5),
        ("phi_max_deg", 0.5),
        ("k_psi_per_s", 0.5),
        ("roll_rate_dps", 0.5),
        ("phi_max_deg", 79.9),
    ],
)
def test_guidance_parameters_on_their_limits_are_accepted(name, value):
    assert getattr(GuidanceParams(**{name: value}), name) == value


@pytest.mark.parametrize(
    "name,value",
    [
        ("law", "fast"),
        ("command_latency_s", 5.5),
        ("command_latency_s", -0.1),
        ("command_latency_s", True),
        ("command_latency_s", "1"),
        ("command_latency_s", float("inf")),
        ("lead_s", 5.5),
        ("speed_deadband_mps", 5.5),
        ("speed_deadband_mps", True),
        ("speed_interval_s", 60.5),
        ("U_min_mps", True),
        ("pitch_max_deg", True),
        ("trim_pitch_deg", "0"),
        ("phi_max_deg", 80.0),
    ],
)
def test_guidance_parameters_past_their_limits_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=name):
        GuidanceParams(**{name: value})


def test_a_speed_envelope_of_zero_width_is_refused():
    with pytest.raises(ValueError, match="U_max_mps must exceed U_min_mps"):
        GuidanceParams(U_min_mps=12.0, U_max_mps=12.0)
