"""Eqs. 1-8 potential field: validation, analytic gradients, singular points, stationary
points and bifurcation, the repulsion cutoff's error bound, and the field's equilibria."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from gcs.potential import (
    Pattern,
    PatternError,
    advance_centre,
    bifurcation_mu,
    cutoff_error_bound,
    default_cutoff_m,
    fold_mu,
    formation_centre,
    pattern_rho,
    repulsive_gradient,
    repulsive_potential,
    stationary_points,
    steering_curvature,
    steering_potential,
    steering_slope,
    total_gradient,
    total_potential,
    velocity_field,
)

PAPER = dict(C_h=2.0, C_e=1.0, L_e=1.0, C_r=2.0, L_r=2.0, mu=0.0, rho_d=5.0, T=(1.0, 0.0),
             euler_deg=(0.0, 0.0, 0.0), speed_mps=12.5)  # fmt: skip
FIG2 = dict(C_h=3.0, C_e=3.0, L_e=3.0)
FIG3 = dict(C_h=0.2, C_e=1.5, L_e=5.0)


def make(**changes) -> Pattern:
    return Pattern(**{**PAPER, **changes})


def fd_gradient(positions: np.ndarray, pattern: Pattern, h: float = 1e-5) -> np.ndarray:
    """Central differences of total_potential(...)[i] with respect to r_i (vehicle i only)."""
    pos = np.array(positions, dtype=float)
    grad = np.zeros_like(pos)
    for i in range(pos.shape[0]):
        for k in range(3):
            p_plus = pos.copy()
            p_minus = pos.copy()
            p_plus[i, k] += h
            p_minus[i, k] -= h
            grad[i, k] = (total_potential(p_plus, pattern)[i] - total_potential(p_minus, pattern)[i]) / (
                2 * h
            )
    return grad


# --------------------------------------------------------------------------------------------
# Pattern validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, value, why",
    [
        ("L_e", -1.0, "L_e must be > 0"),
        ("L_e", 0.0, "L_e must be > 0"),
        ("L_r", 0.0, "L_r must be > 0"),
        ("C_h", -0.1, "C_h must be >= 0"),
        ("C_r", -2.0, "C_r must be >= 0"),
        ("T", (1.0, 0.0, 0.0), "T must have length 2"),
        ("T", (0.0, 0.0), "T must not be all zero"),
        ("euler_deg", (0.0, 0.0), "euler_deg must have length 3"),
        ("euler_deg", (0.0, float("inf"), 0.0), "euler_deg must hold finite"),
        ("mu", float("nan"), "mu must be finite"),
        ("rho_d", float("inf"), "rho_d must be finite"),
        ("C_e", float("-inf"), "C_e must be finite"),
        ("speed_mps", -1.0, "speed_mps must be >= 0"),
        ("C_p", -1.0, "C_p must be >= 0"),
        ("repulsion_cutoff_m", 0.0, "repulsion_cutoff_m must be > 0"),
        ("all_pairs_max_n", -1, "all_pairs_max_n must be an integer >= 0"),
        ("C_h", "2", "C_h must be a number"),
    ],
)
def test_bad_parameter_raises_pattern_error_naming_it(name, value, why):
    with pytest.raises(PatternError) as info:
        make(**{name: value})
    message = str(info.value)
    assert message.startswith(why), message
    assert "got" in message
    assert isinstance(info.value, ValueError)


def test_error_message_says_why():
    with pytest.raises(
        PatternError, match=r"L_e must be > 0 \(length scale of the exponential term, Eq. 6\); got -1.0"
    ):
        make(L_e=-1.0)


def test_replace_makes_next_phase_and_revalidates():
    p = make(rho_d=5.0)
    q = p.replace(rho_d=0.0)
    assert (p.rho_d, q.rho_d) == (5.0, 0.0)
    assert q.replace(rho_d=5.0) == p
    with pytest.raises(PatternError, match="L_r"):
        p.replace(L_r=-2.0)


def test_lists_from_a_toml_table_become_tuples_and_pattern_is_hashable():
    p = Pattern.from_table({**PAPER, "T": [1, 0], "euler_deg": [0, 0, 0]})
    assert p.T == (1.0, 0.0) and p.euler_deg == (0.0, 0.0, 0.0)
    assert hash(p) == hash(make())
    with pytest.raises(PatternError, match="unknown key.*'C_x'"):
        Pattern.from_table({**PAPER, "C_x": 1.0}, where="fleet.toml [formation]")
    table = dict(PAPER)
    del table["mu"]
    with pytest.raises(PatternError, match=r"fleet.toml \[formation\]: missing key\(s\) \['mu'\]"):
        Pattern.from_table(table, where="fleet.toml [formation]")
    with pytest.raises(PatternError, match=r"^fleet.toml \[formation\]: L_e must be > 0"):
        Pattern.from_table({**PAPER, "L_e": -1}, where="fleet.toml [formation]")


def test_positions_must_be_n_by_3():
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        velocity_field(np.zeros((3, 2)), make())
    assert velocity_field(np.zeros((0, 3)), make()).shape == (0, 3)


# --------------------------------------------------------------------------------------------
# Eq. 6 and its derivatives
# --------------------------------------------------------------------------------------------


def test_steering_potential_is_eq6_elementwise():
    rho = np.array([[0.0, 5.0], [10.0, 12.5]])
    F = steering_potential(rho, 10.0, 1.5, **FIG3)
    e = rho - 10.0
    assert F.shape == rho.shape
    for val, ee in zip(F.ravel(), e.ravel()):
        assert val == pytest.approx(
            0.2 * math.sqrt(ee**2 + 1) + 1.5 * 1.5 * math.exp(-(ee**2) / 5.0), rel=1e-14
        )


@settings(max_examples=60, deadline=None)
@given(
    rho=st.floats(-20, 20),
    rho_d=st.floats(-10, 10),
    mu=st.floats(-3, 3),
    C_h=st.floats(0, 3),
    C_e=st.floats(0, 3),
    L_e=st.floats(0.5, 10),
)
def test_slope_and_curvature_match_finite_differences(rho, rho_d, mu, C_h, C_e, L_e):
    h = 1e-4
    args = (rho_d, mu, C_h, C_e, L_e)
    fd1 = (steering_potential(rho + h, *args) - steering_potential(rho - h, *args)) / (2 * h)
    fd2 = (steering_slope(rho + h, *args) - steering_slope(rho - h, *args)) / (2 * h)
    assert steering_slope(rho, *args) == pytest.approx(fd1, abs=1e-6)
    assert steering_curvature(rho, *args) == pytest.approx(fd2, abs=1e-6)


@pytest.mark.parametrize("params", [FIG2, FIG3])
@pytest.mark.parametrize("mu", [-1.0, 0.0, 0.7, 3.0])
def test_curvature_at_rho_d_is_errata_formula(params, mu):
    expected = params["C_h"] - 2 * mu * params["C_e"] / params["L_e"]
    assert steering_curvature(4.0, 4.0, mu, **params) == pytest.approx(expected, rel=1e-14)


# --------------------------------------------------------------------------------------------
# Analytic gradient against finite differences
# --------------------------------------------------------------------------------------------

angle = st.floats(-180.0, 180.0)
random_patterns = st.builds(
    lambda T, euler, mu, rho_d, C_h, C_e, L_e, C_r, L_r, plane_hold, C_p, speed, course: Pattern(
        C_h=C_h, C_e=C_e, L_e=L_e, C_r=C_r, L_r=L_r, mu=mu, rho_d=rho_d, T=T, euler_deg=euler,
        speed_mps=speed, course_deg=course, plane_hold=plane_hold, C_p=C_p),
    T=st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)).filter(lambda t: abs(t[0]) + abs(t[1]) > 0.05),
    euler=st.tuples(angle, angle, angle),
    mu=st.floats(-3, 3), rho_d=st.floats(-5, 15), C_h=st.floats(0.0, 3.0), C_e=st.floats(0.0, 3.0),
    L_e=st.floats(0.5, 10.0), C_r=st.floats(0.0, 3.0), L_r=st.floats(0.5, 5.0), plane_hold=st.booleans(),
    C_p=st.one_of(st.none(), st.floats(0.0, 3.0)), speed=st.floats(0.0, 20.0), course=angle,
)  # fmt: skip


def _far_from_singularities(pos: np.ndarray, pattern: Pattern, margin: float = 0.05) -> bool:
    rp = pos @ pattern.dcm.T
    if np.hypot(rp[:, 0], rp[:, 1]).min(initial=np.inf) < margin:
        return False
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1) + np.eye(len(pos)) * 1e9
    return d.min(initial=np.inf) >= margin


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pattern=random_patterns, n=st.integers(1, 14), seed=st.integers(0, 2**32 - 1))
def test_analytic_gradient_matches_finite_differences(pattern, n, seed):
    pos = np.random.default_rng(seed).normal(scale=8.0, size=(n, 3))
    assume(_far_from_singularities(pos, pattern))
    analytic = total_gradient(pos, pattern)
    np.testing.assert_allclose(analytic, fd_gradient(pos, pattern), atol=2e-6, rtol=1e-6)
    # velocity_field (plain-float kernel for n <= 10, numpy above) is -grad + centre velocity
    drift = formation_centre(1.0, pattern) - formation_centre(0.0, pattern)
    np.testing.assert_allclose(velocity_field(pos, pattern), drift - analytic, atol=1e-12, rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(pattern=random_patterns, n=st.integers(2, 12), seed=st.integers(0, 2**32 - 1))
def test_kd_tree_path_with_cutoff_beyond_every_pair_equals_exact_sum(pattern, n, seed):
    pos = np.random.default_rng(seed).normal(scale=8.0, size=(n, 3))
    kd = pattern.replace(all_pairs_max_n=0, repulsion_cutoff_m=1e4)
    assert kd.cutoff_for(n) == 1e4 and pattern.cutoff_for(n) is None
    np.testing.assert_allclose(velocity_field(pos, kd), velocity_field(pos, pattern), atol=1e-12)
    np.testing.assert_allclose(
        total_potential(pos, kd), total_potential(pos, pattern), rtol=1e-13, atol=1e-12
    )


@pytest.mark.parametrize("euler", [(0.0, 0.0, 0.0), (25.0, -40.0, 130.0)])
@pytest.mark.parametrize("T", [(1.0, 0.0), (0.7, -0.4), (0.0, 1.0)])
@pytest.mark.parametrize("kernel_n", [1, 12])  # plain-float kernel and numpy path
def test_gradient_on_the_formation_axis_is_the_symmetric_finite_difference(euler, T, kernel_n):
    # A vehicle exactly on the formation axis (l = 0): the centre itself, and for the flat
    # pattern a point above it. grad l is undefined there; the field uses 0, which is what a
    # central difference gives by symmetry.
    p = make(T=T, euler_deg=euler, mu=0.8, rho_d=3.0, C_r=0.0, speed_mps=0.0)
    on_axis = [[0.0, 0.0, 0.0]] + ([[0.0, 0.0, -7.5]] if euler == (0.0, 0.0, 0.0) else [])
    filler = np.random.default_rng(1).normal(scale=20.0, size=(kernel_n, 3)) + 100.0
    pos = np.vstack([on_axis, filler])
    rp = pos[: len(on_axis)] @ p.dcm.T
    assert np.all(np.hypot(rp[:, 0], rp[:, 1]) == 0.0)
    analytic = total_gradient(pos, p)[: len(on_axis)]
    # l is a cone at the axis, so with T[1] != 0 the central difference is only first-order
    # accurate there; a small step keeps that error far below the tolerance.
    np.testing.assert_allclose(analytic, fd_gradient(pos, p, h=1e-7)[: len(on_axis)], atol=1e-6)
    np.testing.assert_allclose(-velocity_field(pos, p)[: len(on_axis)], analytic, atol=1e-12)
    if T == (1.0, 0.0):  # pure ring: no in-plane pull at all on the axis
        g_plane = (analytic @ p.dcm.T)[:, :2]
        np.testing.assert_array_equal(g_plane, 0.0)


@pytest.mark.parametrize("n_extra", [0, 15])
def test_coincident_vehicles_get_zero_pair_gradient_like_the_finite_difference(n_extra):
    p = make(rho_d=4.0)
    pair = np.array([[3.0, 1.0, -0.5], [3.0, 1.0, -0.5]])
    extra = np.random.default_rng(2).normal(scale=30.0, size=(n_extra, 3)) + 200.0
    pos = np.vstack([pair, extra])
    analytic = total_gradient(pos, p)
    np.testing.assert_allclose(analytic[:2], fd_gradient(pos, p)[:2], atol=1e-8)
    # the pair's repulsion gradient is 0; its potential still counts C_r exp(0) = C_r
    rep_g = repulsive_gradient(pair, p.C_r, p.L_r)
    np.testing.assert_array_equal(rep_g, 0.0)
    np.testing.assert_allclose(repulsive_potential(pair, p.C_r, p.L_r), [p.C_r, p.C_r])
    np.testing.assert_allclose(velocity_field(pos, p)[0], velocity_field(pos, p)[1])


# --------------------------------------------------------------------------------------------
# Eq. 8 repulsion
# --------------------------------------------------------------------------------------------


def test_repulsion_matches_a_direct_double_loop_and_pushes_apart():
    rng = np.random.default_rng(3)
    pos = rng.normal(scale=3.0, size=(7, 3))
    C_r, L_r = 2.0, 2.0
    F = np.zeros(7)
    G = np.zeros((7, 3))
    for i in range(7):
        for j in range(7):
            if i != j:
                d = pos[i] - pos[j]
                r = float(np.linalg.norm(d))
                F[i] += C_r * math.exp(-r / L_r)
                G[i] += -(C_r / L_r) * math.exp(-r / L_r) * d / r
    np.testing.assert_allclose(repulsive_potential(pos, C_r, L_r), F, rtol=1e-13)
    np.testing.assert_allclose(repulsive_gradient(pos, C_r, L_r), G, rtol=1e-12, atol=1e-15)
    # two vehicles: -grad on each points away from the other, magnitude (C_r/L_r) exp(-d/L_r)
    two = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    v = -repulsive_gradient(two, C_r, L_r)
    away = np.array([-0.6, -0.8, 0.0])
    np.testing.assert_allclose(v[0], (C_r / L_r) * math.exp(-5.0 / L_r) * away, rtol=1e-13)
    np.testing.assert_allclose(v[1], -v[0], rtol=1e-13)


def test_default_cutoff_rule():
    assert default_cutoff_m(2.0, 2.0, 1e-6) == pytest.approx(2.0 * math.log(1e6))
    p = make()
    assert p.cutoff_for(p.all_pairs_max_n) is None
    rc = p.cutoff_for(p.all_pairs_max_n + 1)
    # at r_c one omitted pair contributes exactly tol to |grad|
    assert (p.C_r / p.L_r) * math.exp(-rc / p.L_r) == pytest.approx(p.cutoff_tol_mps, rel=1e-12)
    assert default_cutoff_m(1e-9, 2.0, 1e-6) == 2.0  # clamped below at L_r


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("cutoff_m", [6.0, None])  # explicit short cutoff, and the default rule
def test_cutoff_error_is_within_the_stated_bound_and_not_zero(seed, cutoff_m):
    rng = np.random.default_rng(seed)
    n = 300
    pos = rng.uniform(-120.0, 120.0, size=(n, 3))
    p = make(repulsion_cutoff_m=cutoff_m)
    assert n > p.all_pairs_max_n
    rc = p.cutoff_for(n)
    exact_g = repulsive_gradient(pos, p.C_r, p.L_r)
    cut_g = repulsive_gradient(pos, p.C_r, p.L_r, cutoff_m=rc)
    exact_F = repulsive_potential(pos, p.C_r, p.L_r)
    cut_F = repulsive_potential(pos, p.C_r, p.L_r, cutoff_m=rc)
    bound = cutoff_error_bound(pos, p)
    assert bound.cutoff_m == rc
    err_g = np.linalg.norm(exact_g - cut_g, axis=1)
    err_F = np.abs(exact_F - cut_F)
    assert np.all(bound.outside > 0)  # vehicles beyond r_c exist, so the test is honest
    assert err_g.max() > 0.0 and err_F.max() > 0.0
    assert np.all(err_g <= bound.grad_mps + 1e-15)
    assert np.all(err_F <= bound.potential + 1e-13)
    # the field itself uses the same cutoff
    v_exact = -total_gradient(pos, p.replace(all_pairs_max_n=10_000)) + formation_centre(1.0, p)
    err_v = np.linalg.norm(velocity_field(pos, p) - v_exact, axis=1)
    assert np.all(err_v <= bound.grad_mps + 1e-12)


def test_cutoff_bound_is_tight_for_one_pair_just_beyond_r_c():
    p = make(all_pairs_max_n=0)
    rc = p.cutoff_for(2)
    pos = np.array([[0.0, 0.0, 0.0], [rc * (1 + 1e-12) + 1e-9, 0.0, 0.0]])
    err = np.linalg.norm(
        repulsive_gradient(pos, p.C_r, p.L_r) - repulsive_gradient(pos, p.C_r, p.L_r, cutoff_m=rc), axis=1
    )
    bound = cutoff_error_bound(pos, p.C_r, p.L_r, rc)
    assert list(bound.outside) == [1, 1]
    assert np.all(err <= bound.grad_mps) and np.all(err >= 0.999999 * bound.grad_mps)
    assert np.all(bound.grad_mps > 0)


def test_bound_is_zero_when_the_exact_sum_is_used():
    pos = np.random.default_rng(4).uniform(-100, 100, size=(10, 3))
    b = cutoff_error_bound(pos, make())
    assert b.cutoff_m is None and not b.grad_mps.any() and not b.potential.any()


# --------------------------------------------------------------------------------------------
# Stationary points and bifurcation
# --------------------------------------------------------------------------------------------


def _brute_force_stationary(rho_d, mu, C_h, C_e, L_e, half_width=60.0, n=400_001):
    """Sign changes of dF/drho on a dense grid, classified by the sign pattern."""
    rho = np.linspace(rho_d - half_width, rho_d + half_width, n)
    s = np.sign(steering_slope(rho, rho_d, mu, C_h, C_e, L_e))
    out = []
    for k in np.nonzero(s[:-1] * s[1:] <= 0)[0]:
        if s[k] == 0 and k > 0 and s[k - 1] == 0:
            continue
        before, after = s[k], s[k + 1] if s[k + 1] != 0 else s[min(k + 2, n - 1)]
        if s[k] == 0:
            before = s[k - 1]
        if before == after:
            continue
        out.append((rho[k], "min" if before < 0 else "max"))
    merged = []
    for r, kind in out:
        if not merged or abs(r - merged[-1][0]) > 1e-3:
            merged.append((r, kind))
    return merged


def _check_points(pts, rho_d, mu, params):
    for p in pts:
        assert steering_slope(p.rho, rho_d, mu, **params) == pytest.approx(0.0, abs=1e-9)
        F0 = steering_potential(p.rho, rho_d, mu, **params)
        h = 1e-3
        side = [steering_potential(p.rho + d, rho_d, mu, **params) - F0 for d in (-h, h)]
        assert all(v > 0 for v in side) if p.kind == "min" else all(v < 0 for v in side)
    brute = _brute_force_stationary(rho_d, mu, **params)
    assert [k for _, k in brute] == [p.kind for p in pts]
    np.testing.assert_allclose([r for r, _ in brute], [p.rho for p in pts], atol=1e-3)


@pytest.mark.parametrize("params, rho_d", [(FIG2, 0.0), (FIG3, 10.0)])
def test_bifurcation_mu_is_where_curvature_at_rho_d_vanishes(params, rho_d):
    mu_star = bifurcation_mu(**params)
    assert mu_star == pytest.approx(params["C_h"] * params["L_e"] / (2 * params["C_e"]))
    assert steering_curvature(rho_d, rho_d, mu_star, **params) == pytest.approx(0.0, abs=1e-14)
    assert steering_curvature(rho_d, rho_d, 0.99 * mu_star, **params) > 0
    assert steering_curvature(rho_d, rho_d, 1.01 * mu_star, **params) < 0


def test_errata_values_of_mu_star():
    assert bifurcation_mu(**FIG2) == pytest.approx(1.5)
    assert bifurcation_mu(**FIG3) == pytest.approx(1.0 / 3.0)


@pytest.mark.parametrize("params, rho_d", [(FIG2, 0.0), (FIG3, 10.0)])
@pytest.mark.parametrize("frac", [-3.0, -0.5, 0.0, 0.3, 0.8])
def test_below_the_bifurcation_one_minimum_at_rho_d(params, rho_d, frac):
    mu = frac * bifurcation_mu(**params)
    assert fold_mu(**params) > mu  # below the fold as well (see the next test for the window)
    pts = stationary_points(rho_d, mu, **params)
    assert pts == [(rho_d, "min")]
    _check_points(pts, rho_d, mu, params)


@pytest.mark.parametrize("params, rho_d", [(FIG2, 0.0), (FIG3, 10.0)])
@pytest.mark.parametrize("frac", [1.0001, 1.05, 1.5, 3.0, 10.0])
def test_above_the_bifurcation_two_minima_either_side_and_rho_d_a_maximum(params, rho_d, frac):
    mu = frac * bifurcation_mu(**params)
    pts = stationary_points(rho_d, mu, **params)
    assert [p.kind for p in pts] == ["min", "max", "min"]
    lo, mid, hi = (p.rho for p in pts)
    assert mid == rho_d
    assert rho_d - lo == pytest.approx(hi - rho_d, rel=1e-12) and hi > rho_d
    _check_points(pts, rho_d, mu, params)


@pytest.mark.parametrize("params, rho_d", [(FIG2, 0.0), (FIG3, 10.0)])
def test_between_fold_and_mu_star_the_pitchfork_is_subcritical(params, rho_d):
    # Both paper figures have L_e > 2: an outer min/max pair appears at fold_mu < mu*, so just
    # below mu* there are three minima; at mu* the inner maxima merge into rho_d.
    mu_star, mu_fold = bifurcation_mu(**params), fold_mu(**params)
    assert mu_fold < mu_star
    mu = 0.5 * (mu_fold + mu_star)
    pts = stationary_points(rho_d, mu, **params)
    assert [p.kind for p in pts] == ["min", "max", "min", "max", "min"]
    assert pts[2].rho == rho_d
    _check_points(pts, rho_d, mu, params)
    # the fold is where the outer pair is born
    assert len(stationary_points(rho_d, mu_fold * (1 - 1e-6), **params)) == 1
    assert len(stationary_points(rho_d, mu_fold * (1 + 1e-6), **params)) == 5
    # the outer minima do not start at rho_d: the pattern jumps at mu*
    just_above = stationary_points(rho_d, mu_star * (1 + 1e-9), **params)
    assert just_above[2].rho - rho_d > 0.5


def test_supercritical_pitchfork_when_L_e_below_2():
    params = dict(C_h=1.0, C_e=1.0, L_e=1.0)
    assert fold_mu(**params) is None
    mu_star = bifurcation_mu(**params)
    deltas = [stationary_points(0.0, mu_star * (1 + eps), **params)[2].rho for eps in (1e-2, 1e-4, 1e-6)]
    assert deltas[0] > deltas[1] > deltas[2] > 0 and deltas[2] < 0.01
    assert len(stationary_points(0.0, mu_star * 0.999, **params)) == 1


@settings(max_examples=60, deadline=None)
@given(
    rho_d=st.floats(-10, 10),
    mu=st.floats(-3, 5),
    C_h=st.floats(0.05, 3),
    C_e=st.floats(0.05, 3),
    L_e=st.floats(0.3, 10),
)
def test_stationary_points_alternate_min_max_and_have_zero_slope(rho_d, mu, C_h, C_e, L_e):
    pts = stationary_points(rho_d, mu, C_h, C_e, L_e)
    assume(all(p.kind != "inflection" for p in pts))
    kinds = [p.kind for p in pts]
    assert kinds[0] == kinds[-1] == "min"  # F -> +inf on both sides
    assert all(a != b for a, b in zip(kinds, kinds[1:]))
    assert [p.rho for p in pts] == sorted(p.rho for p in pts)
    scale = max(1.0, C_h, abs(mu) * C_e)
    for p in pts:
        assert abs(steering_slope(p.rho, rho_d, mu, C_h, C_e, L_e)) < 1e-9 * scale


def test_ring_domain_adds_the_axis_as_a_boundary_point():
    # T = [1 0]: rho = l >= 0. With rho_d = 10 the axis l = 0 is a cone-point maximum.
    pts = stationary_points(10.0, -1.0, rho_min=0.0, **FIG3)
    assert pts == [(0.0, "max"), (10.0, "min")]
    # with rho_d = 1 and mu > mu*, the inner minimum 1 - delta < 0 is not reachable
    pts = stationary_points(1.0, 3.0, rho_min=0.0, **FIG2)
    assert [p.kind for p in pts] == ["min", "max", "min"] and pts[0].rho == 0.0


# --------------------------------------------------------------------------------------------
# The field's behaviour: equilibria it steers to
# --------------------------------------------------------------------------------------------


def _settle(pos, pattern, dt=0.02, steps=4000):
    """Integrate the motion relative to the moving centre, dr/dt = v - u_c (explicit Euler)."""
    drift = formation_centre(1.0, pattern) - formation_centre(0.0, pattern)
    pos = np.array(pos, dtype=float)
    for _ in range(steps):
        pos += dt * (velocity_field(pos, pattern) - drift)
    return pos


def test_paper_cluster_settles_on_the_predicted_triangle():
    # ERRATA: rho_d = 0, C_h = C_r = L_r = 2 gives a triangle with sides of about 1.0 m.
    p = make(rho_d=0.0)
    start = np.random.default_rng(5).normal(scale=4.0, size=(3, 3))
    pos = _settle(start, p)
    sides = [np.linalg.norm(pos[i] - pos[j]) for i, j in ((0, 1), (1, 2), (0, 2))]

    def balance(s):  # steering pull at l = s/sqrt(3) against the two neighbours' push
        a = s / math.sqrt(3.0)
        return p.C_h * a / math.sqrt(a * a + 1.0) - math.sqrt(3.0) * (p.C_r / p.L_r) * math.exp(-s / p.L_r)

    s_star = brentq(balance, 0.1, 5.0)
    np.testing.assert_allclose(sides, s_star, atol=1e-6)
    np.testing.assert_allclose(pos[:, 2], 0.0, atol=1e-9)  # altitude hold on the centre's altitude
    np.testing.assert_allclose(pos.mean(axis=0), 0.0, atol=1e-9)


def test_tilted_ring_with_plane_hold_lands_in_the_rotated_plane():
    p = make(rho_d=10.0, euler_deg=(30.0, 20.0, 45.0))
    start = np.random.default_rng(6).normal(scale=8.0, size=(6, 3))
    pos = _settle(start, p, dt=0.05, steps=4000)
    rp = pos @ p.dcm.T
    np.testing.assert_allclose(rp[:, 2], 0.0, atol=1e-6)
    np.testing.assert_allclose(pattern_rho(pos, p), 10.0, atol=0.05)


def test_without_plane_hold_nothing_acts_on_z_prime():
    # ERRATA "3-D": rho ignores z', so a tilted ring is only a cylinder without plane hold.
    p = make(rho_d=10.0, euler_deg=(30.0, 20.0, 45.0), plane_hold=False, speed_mps=0.0)
    pos = np.random.default_rng(7).normal(scale=8.0, size=(1, 3))
    v_prime = velocity_field(pos, p) @ p.dcm.T
    assert v_prime[0, 2] == pytest.approx(0.0, abs=1e-15)
    assert abs(velocity_field(pos, p.replace(plane_hold=True)) @ p.dcm.T)[0, 2] > 1e-3


def test_line_pattern_settles_on_x_prime_equals_rho_d():
    p = make(T=(0.0, 1.0), rho_d=-3.0, euler_deg=(0.0, 0.0, 60.0), C_r=0.0)
    pos = _settle(np.random.default_rng(8).normal(scale=5.0, size=(4, 3)), p)
    rp = pos @ p.dcm.T
    np.testing.assert_allclose(rp[:, 0], -3.0, atol=1e-6)
    np.testing.assert_allclose(rp[:, 2], 0.0, atol=1e-6)


def test_vehicle_on_its_ring_flies_with_the_centre():
    p = make(rho_d=5.0, course_deg=90.0)
    v = velocity_field([[3.0, 4.0, 0.0]], p)
    np.testing.assert_allclose(v, [[0.0, 12.5, 0.0]], atol=1e-12)


def test_formation_centre_moves_at_u_c_along_course():
    p = make(course_deg=90.0)
    np.testing.assert_allclose(formation_centre(2.0, p, (1.0, 2.0, -50.0)), [1.0, 27.0, -50.0], atol=1e-12)
    track = formation_centre(np.array([0.0, 1.0, 2.0]), make())
    np.testing.assert_allclose(track, [[0, 0, 0], [12.5, 0, 0], [25.0, 0, 0]], atol=1e-12)
    c = advance_centre([0.0, 0.0, 0.0], 4.0, make(course_deg=180.0, speed_mps=2.0))
    np.testing.assert_allclose(c, [-8.0, 0.0, 0.0], atol=1e-12)


def test_the_cutoff_bound_counts_each_vehicles_neighbours_beyond_r_c_exactly():
    """m_i = n - 1 minus the neighbours within r_c, and the bounds are m_i C_r exp(-r_c/L_r)
    (potential) and that over L_r (gradient): three vehicles together, one far away."""
    C_r, L_r, rc = 2.0, 3.0, 10.0
    pos = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 4.0, 0.0], [50.0, 0.0, 0.0]])
    b = cutoff_error_bound(pos, C_r, L_r, rc)
    assert b.outside.tolist() == [1, 1, 1, 3] and b.cutoff_m == rc
    per_pair = C_r * math.exp(-rc / L_r)
    np.testing.assert_allclose(b.potential, b.outside * per_pair, rtol=1e-15)
    np.testing.assert_allclose(b.grad_mps, b.outside * per_pair / L_r, rtol=1e-15)
    one = cutoff_error_bound(pos[:1], C_r, L_r, rc)  # no pair: nothing to bound
    assert one.outside.tolist() == [0] and one.outside.dtype == np.int64 and one.cutoff_m == rc
    with pytest.raises(
        TypeError, match=r"^cutoff_error_bound\(positions, C_r, L_r, cutoff_m\): L_r is required$"
    ):
        cutoff_error_bound(pos, C_r)
