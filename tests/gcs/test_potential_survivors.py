"""Tests written for survivors of the mutation run of gcs/potential.py (docs/mutation.md).

Each test asserts a behaviour the earlier tests left open: integer positions, the default
cutoff tolerance, a plane tilted by exactly 1 deg, the default ``where`` of ``from_table``,
repulsion between exactly two vehicles, the accuracy of the outer stationary points, the
exact fold point, the degenerate kinds at mu = mu*, and the ring boundary ``rho_min``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.dcm import dcm
from gcs.potential import (
    Pattern,
    PatternError,
    StationaryPoint,
    bifurcation_mu,
    default_cutoff_m,
    fold_mu,
    pattern_rho,
    stationary_points,
    steering_curvature,
    steering_potential,
    steering_slope,
    total_gradient,
    velocity_field,
)

PAPER = dict(
    C_h=2.0,
    C_e=1.0,
    L_e=3.0,
    C_r=2.0,
    L_r=2.0,
    mu=0.0,
    rho_d=5.0,
    T=(1.0, 0.0),
    euler_deg=(0.0, 0.0, 0.0),
    speed_mps=12.5,
)
EPS = np.finfo(float).eps


# -- inputs and parameters ----------------------------------------------------------------------
def test_integer_positions_give_the_same_gradient_as_float_ones():
    # an int array kept as int would make the gradient's buffer integer and truncate it
    p = Pattern(**PAPER)
    ints = [[3, 4, 1], [7, -2, 0], [0, 0, 2]]
    g_int = total_gradient(ints, p)
    g_float = total_gradient(np.array(ints, dtype=float), p)
    assert g_int.dtype == np.float64
    assert np.array_equal(g_int, g_float)
    assert np.any(g_float != np.trunc(g_float))  # the field really has fractional parts here


@pytest.mark.parametrize("fn", [steering_potential, steering_slope, steering_curvature])
def test_integer_rho_is_taken_as_float_even_where_its_square_overflows_int64(fn):
    # e = 4e9 m: e^2 = 1.6e19 is beyond int64; the documented float64 conversion must come first
    rho = np.array([3, 4_000_000_000], dtype=np.int64)
    got = fn(rho, 0, 0.5, 2, 1, 3)
    want = fn(rho.astype(np.float64), 0.0, 0.5, 2.0, 1.0, 3.0)
    assert got.dtype == np.float64 and np.array_equal(got, want)
    assert np.all(np.isfinite(want))


def test_the_default_cutoff_tolerance_is_1e_minus_6_mps():
    # documented: r_c = L_r ln(C_r / (L_r tol)), tol = 1e-6 m/s by default
    assert default_cutoff_m(2.0, 2.0) == pytest.approx(2.0 * math.log(1e6), rel=1e-15)
    # C_r = 1 (and below 1) is still a positive amplitude: the rule applies, no clamp to L_r
    assert default_cutoff_m(1.0, 2.0) == pytest.approx(2.0 * math.log(1.0 / 2e-6), rel=1e-15)
    assert default_cutoff_m(0.5, 0.1) == pytest.approx(0.1 * math.log(0.5 / 1e-7), rel=1e-15)


def test_a_pattern_uses_its_own_cutoff_tolerance():
    p = Pattern(**PAPER, cutoff_tol_mps=1e-3)
    rc = p.cutoff_for(p.all_pairs_max_n + 1)
    assert rc == pytest.approx(2.0 * math.log(2.0 / (2.0 * 1e-3)), rel=1e-15)
    assert (p.C_r / p.L_r) * math.exp(-rc / p.L_r) == pytest.approx(1e-3, rel=1e-12)


def test_a_plane_tilted_by_exactly_one_degree_is_rotated():
    euler = (1.0, 1.0, 1.0)
    p = Pattern(**{**PAPER, "euler_deg": euler, "speed_mps": 0.0})
    R = dcm(euler, degrees=True)
    r = np.array([[3.0, 4.0, 1.0], [-2.0, 6.0, -3.0]])
    rp = r @ R.T
    assert np.allclose(pattern_rho(r, p), np.hypot(rp[:, 0], rp[:, 1]), rtol=0, atol=1e-12)
    # a vehicle on the tilted ring (x' = rho_d, y' = z' = 0) feels no pull: v = 0 (u_c = 0)
    on_ring = (R.T @ np.array([5.0, 0.0, 0.0]))[None, :]
    assert np.allclose(velocity_field(on_ring, p), 0.0, atol=1e-12)
    # and the same point in the unrotated frame is off the ring, so it is not a coincidence
    assert np.abs(velocity_field(on_ring, Pattern(**{**PAPER, "speed_mps": 0.0}))).max() > 1e-3


def test_from_table_prefixes_its_messages_with_formation_by_default():
    with pytest.raises(PatternError) as exc:
        Pattern.from_table({**PAPER, "rho": 5.0})
    assert str(exc.value).startswith("[formation]: unknown key(s) ['rho']")


# -- the field --------------------------------------------------------------------------------------
def test_two_vehicles_repel_each_other_in_the_field():
    # n = 2: the repulsion of the pair alone, derived by hand: -grad_i F^R_i = (C_r/L_r) e^{-d/L_r} u_ij
    d = 3.0
    pos = np.array([[0.0, 0.0, 0.0], [d, 0.0, 0.0]])
    with_rep = velocity_field(pos, Pattern(**PAPER))
    without = velocity_field(pos, Pattern(**{**PAPER, "C_r": 0.0}))
    push = (2.0 / 2.0) * math.exp(-d / 2.0)
    expected = np.array([[-push, 0.0, 0.0], [push, 0.0, 0.0]])
    assert np.allclose(with_rep - without, expected, rtol=1e-13, atol=1e-15)


# -- stationary points: accuracy of the outer roots -------------------------------------------------
def _bisect(phi, lo, hi):
    """Root of phi in [lo, hi] by plain bisection down to adjacent floats."""
    f_lo = phi(lo)
    assert (f_lo < 0) != (phi(hi) < 0)
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return mid
        f_mid = phi(mid)
        if (f_mid < 0) == (f_lo < 0):
            lo, f_lo = mid, f_mid
        else:
            hi = mid


def _outer_s(points, rho_d):
    return sorted({round((pt.rho - rho_d) ** 2, 300) for pt in points if pt.rho > rho_d})


@pytest.mark.parametrize(
    "L_e, frac, which",
    [
        (1.0, 1.000001, "min"),  # supercritical, just past mu*: a tiny delta (s = 2e-6)
        (2.5, 0.99, "max"),  # subcritical band: the inner maximum
        (2.3, None, "min"),  # subcritical band near the fold: the outer minimum
    ],
)
def test_outer_stationary_points_are_within_the_requested_root_tolerance(L_e, frac, which):
    C_h, C_e, rho_d = 2.0, 1.0, 0.0
    mu_star = bifurcation_mu(C_h, C_e, L_e)
    if frac is None:
        mf = fold_mu(C_h, C_e, L_e)
        mu = mf + (mu_star - mf) * 0.9
    else:
        mu = mu_star * frac
    pts = stationary_points(rho_d, mu, C_h, C_e, L_e)
    k = 2.0 * mu * C_e / L_e
    c = math.log(k / C_h)

    def phi(s):  # the sign of h(s) = C_h / sqrt(1 + s) - k exp(-s / L_e), as a difference of logs
        return s / L_e - 0.5 * math.log1p(s) - c

    s_star = L_e / 2.0 - 1.0
    if which == "max":
        s_ref = _bisect(phi, 0.0, s_star)
    else:
        s_ref = _bisect(phi, max(s_star, 0.0), 100.0)
    got = [pt.rho for pt in pts if pt.kind == which and pt.rho > rho_d]
    assert len(got) == 1
    delta = got[0] - rho_d
    s = delta * delta
    # brentq is asked for xtol = 1e-15, rtol = 4 eps; allow twice that plus the squaring
    assert abs(s - s_ref) <= 2.0 * (1e-15 + 4.0 * EPS * s_ref) + 4.0 * EPS * s_ref
    assert float(steering_slope(got[0], rho_d, mu, C_h, C_e, L_e)) == pytest.approx(0.0, abs=1e-12)


def test_at_the_fold_itself_the_outer_pair_is_one_inflection_on_each_side():
    # C_h = C_e = 1, L_e = 4: s* = 1, so the fold sits at rho_d +- 1. This mu (a float within a
    # few ulp of fold_mu) makes phi(s*) exactly 0.0 in floating point.
    C_h, C_e, L_e, rho_d = 1.0, 1.0, 4.0, 3.0
    mu = 1.8158861587115687
    assert mu == pytest.approx(fold_mu(C_h, C_e, L_e), rel=1e-14)
    pts = stationary_points(rho_d, mu, C_h, C_e, L_e)
    assert pts == [
        StationaryPoint(2.0, "inflection"),
        StationaryPoint(3.0, "min"),
        StationaryPoint(4.0, "inflection"),
    ]
    for rho in (2.0, 4.0):  # a fold: slope and curvature both vanish there
        assert float(steering_slope(rho, rho_d, mu, C_h, C_e, L_e)) == pytest.approx(0.0, abs=1e-14)
        assert float(steering_curvature(rho, rho_d, mu, C_h, C_e, L_e)) == pytest.approx(0.0, abs=1e-14)


# -- stationary points: the centre's kind at mu = mu* ------------------------------------------------
def _kind_from_the_potential(rho_d, mu, C_h, C_e, L_e, h=0.05):
    f0 = float(steering_potential(rho_d, rho_d, mu, C_h, C_e, L_e))
    side = float(steering_potential(rho_d + h, rho_d, mu, C_h, C_e, L_e))
    return "min" if side > f0 else "max"


@pytest.mark.parametrize(
    "C_h, C_e, L_e, mu",
    [
        (1.0, 1.0625, 2.125, 1.0),  # L_e just above 2: quartic C_h (2 - L_e) / (8 L_e) < 0, max
        (1.0, 0.5, 3.0, 3.0),  # C_e != 1: the quartic's mu C_e term
        (1.0, 0.5, 2.0, 2.0),  # L_e = 2: the sextic decides, C_h / 24 > 0 for any C_e
    ],
)
def test_at_mu_star_the_centres_kind_matches_the_potential_for_other_gains(C_h, C_e, L_e, mu):
    assert C_h - 2.0 * mu * C_e / L_e == 0.0  # exactly mu*
    centre = [pt.kind for pt in stationary_points(4.0, mu, C_h, C_e, L_e) if pt.rho == 4.0]
    assert centre == [_kind_from_the_potential(4.0, mu, C_h, C_e, L_e)]


def test_a_flat_steering_potential_has_an_inflection_at_rho_d_and_no_boundary_point():
    # C_h = 0 and mu = 0: F^S is constant; curvature, quartic and sextic are all 0
    assert stationary_points(4.0, 0.0, 0.0, 1.0, 3.0) == [StationaryPoint(4.0, "inflection")]
    # on a ring with rho_d < 0 the slope at rho = 0 is 0: no boundary extremum is added
    assert stationary_points(-1.0, 0.0, 0.0, 1.0, 3.0, rho_min=0.0) == []


# -- stationary points: the ring boundary rho_min ---------------------------------------------------
def test_a_cluster_keeps_its_minimum_on_the_boundary():
    assert stationary_points(0.0, 0.0, 2.0, 1.0, 3.0, rho_min=0.0) == [StationaryPoint(0.0, "min")]


def test_when_nothing_is_left_above_rho_min_the_boundary_is_the_minimum():
    # rho_d = -5 < 0, one minimum (mu = 0): F^S rises from rho = 0 on, so 0 is the boundary minimum
    assert float(steering_slope(0.0, -5.0, 0.0, 2.0, 1.0, 3.0)) > 0.0
    assert stationary_points(-5.0, 0.0, 2.0, 1.0, 3.0, rho_min=0.0) == [StationaryPoint(0.0, "min")]


@pytest.mark.parametrize("C_h", [1.0, math.sqrt(2.0)])  # boundary slope 1/sqrt(2), and exactly 1.0
def test_a_gently_rising_boundary_is_a_minimum(C_h):
    slope = float(steering_slope(0.0, -1.0, 0.0, C_h, 1.0, 3.0))  # = C_h / sqrt(2)
    assert slope == pytest.approx(C_h / math.sqrt(2.0), rel=1e-15) and 0.0 < slope <= 1.0
    assert stationary_points(-1.0, 0.0, C_h, 1.0, 3.0, rho_min=0.0) == [StationaryPoint(0.0, "min")]


def test_an_outer_point_exactly_on_rho_min_is_listed_once():
    # past the bifurcation, choose rho_d = delta so the inner outer minimum is exactly at rho = 0
    mu, C_h, C_e, L_e = 20.0, 2.0, 1.0, 3.0
    delta = next(pt.rho for pt in stationary_points(0.0, mu, C_h, C_e, L_e) if pt.rho > 0.0)
    pts = stationary_points(delta, mu, C_h, C_e, L_e, rho_min=0.0)
    assert [pt.kind for pt in pts] == ["min", "max", "min"]
    assert pts[0].rho == 0.0 and pts[1].rho == delta
