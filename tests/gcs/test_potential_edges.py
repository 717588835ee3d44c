"""Edges of the potential module the mutation run found unguarded (docs/mutation.md): the line
formation's rho (Eq. 7 with T1 != 0), the fold's exact conditions, the cutoff bound's counts,
the cutoff repulsion on coincident and close pairs, and the messages and names of the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.potential import (
    Pattern,
    PatternError,
    bifurcation_mu,
    cutoff_error_bound,
    fold_mu,
    pattern_rho,
    repulsive_gradient,
    repulsive_potential,
    stationary_points,
)

PAPER = dict(C_h=2.0, C_e=1.0, L_e=1.0, C_r=2.0, L_r=2.0, mu=0.0, rho_d=5.0, T=(1.0, 0.0),
             euler_deg=(0.0, 0.0, 0.0), speed_mps=12.5)  # fmt: skip


def test_rho_of_a_line_and_of_a_mixed_pattern_is_t_dot_l_x():
    pos = np.array([[3.0, 4.0, 0.0], [-2.0, 1.0, 0.0], [0.5, -7.0, 0.0]])
    l = np.hypot(pos[:, 0], pos[:, 1])
    line = Pattern(**{**PAPER, "T": (0.0, 1.0)})
    assert np.allclose(pattern_rho(pos, line), pos[:, 0])  # rho = x' (north, no rotation)
    mixed = Pattern(**{**PAPER, "T": (0.5, 2.0)})
    assert np.allclose(pattern_rho(pos, mixed), 0.5 * l + 2.0 * pos[:, 0])


@pytest.mark.parametrize(
    "C_h,C_e,L_e,expected",
    [
        (3.0, 3.0, 2.0, None),  # L_e = 2: the pitchfork is supercritical, no fold
        (3.0, 3.0, 1.5, None),
        (3.0, 0.0, 3.0, None),  # C_e = 0: no bifurcation at all
        (0.0, 3.0, 3.0, None),  # C_h = 0
        (3.0, 1.0, 3.0, 4.5 * math.sqrt(2 / 3) * math.exp(0.5 - 1 / 3)),  # C_e = 1 is an ordinary value
        (1.0, 3.0, 3.0, 0.5 * math.sqrt(2 / 3) * math.exp(0.5 - 1 / 3)),  # C_h = 1 too
    ],
)
def test_the_fold_exists_exactly_when_l_e_exceeds_2_and_both_gains_are_nonzero(C_h, C_e, L_e, expected):
    got = fold_mu(C_h, C_e, L_e)
    assert got == pytest.approx(expected) if expected is not None else got is None


def test_bifurcation_mu_names_the_zero_gain():
    with pytest.raises(
        ValueError, match=r"^C_e must be non-zero for a bifurcation \(mu\* = C_h L_e / \(2 C_e\)\)$"
    ):
        bifurcation_mu(1.0, 0.0, 1.0)


def test_no_steering_gain_means_no_outer_stationary_points():
    # C_h = 0 with mu > 0: h(s) = -k exp(-s/L_e) < 0 for every s, so rho_d alone (a maximum)
    pts = stationary_points(5.0, 2.0, 0.0, 1.0, 3.0)
    assert [(p.rho, p.kind) for p in pts] == [(5.0, "max")]


def test_the_cutoff_bound_counts_the_vehicles_beyond_the_cutoff_exactly():
    # a pair 1 m apart, a third 10 m away, a fourth 30 m away; cutoff 5 m
    pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [10.0, 0.0, 0.0], [30.0, 0.0, 0.0]])
    b = cutoff_error_bound(pos, 2.0, 2.0, 5.0)
    assert b.outside.tolist() == [2, 2, 3, 3] and b.cutoff_m == 5.0
    per_pair = 2.0 * math.exp(-5.0 / 2.0)
    assert np.allclose(b.potential, b.outside * per_pair)
    assert np.allclose(b.grad_mps, b.outside * per_pair / 2.0)
    # and the bound holds: the cutoff sum is within it of the exact one
    exact = repulsive_potential(pos, 2.0, 2.0)
    cut = repulsive_potential(pos, 2.0, 2.0, cutoff_m=5.0)
    assert np.all(np.abs(exact - cut) <= b.potential + 1e-12)


def test_the_exact_sum_has_a_zero_bound_of_integer_counts():
    b = cutoff_error_bound(np.zeros((3, 3)) + np.arange(3)[:, None], 2.0, 2.0, None)
    assert b.cutoff_m is None and b.outside.dtype == np.int64 and b.outside.tolist() == [0, 0, 0]
    assert b.potential.tolist() == b.grad_mps.tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(
        TypeError, match=r"^cutoff_error_bound\(positions, C_r, L_r, cutoff_m\): L_r is required$"
    ):
        cutoff_error_bound(np.zeros((2, 3)), 2.0)


def test_the_cutoff_repulsion_matches_the_exact_one_on_coincident_and_close_pairs():
    # coincident vehicles contribute 0 (the documented convention) and a pair 0.5 m apart the
    # full exp(-r/L_r) r/|r| term, in the KD-tree path exactly as in the all-pairs one
    pos = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.3, 0.2], [40.0, 0.0, 0.0]])
    exact = repulsive_gradient(pos, 2.0, 2.0)
    cut = repulsive_gradient(pos, 2.0, 2.0, cutoff_m=20.0)
    assert np.all(np.isfinite(cut))
    far = 4 * 2.0 / 2.0 * math.exp(-20.0 / 2.0)  # the bound: what the far vehicle can add
    assert np.allclose(cut, exact, atol=far)
    assert np.allclose(
        repulsive_potential(pos, 2.0, 2.0, cutoff_m=20.0), repulsive_potential(pos, 2.0, 2.0), atol=far * 2
    )


@pytest.mark.parametrize(
    "table,param",
    [
        ({**PAPER, "rho": 5.0}, "rho"),  # unknown
        ({k: v for k, v in PAPER.items() if k != "mu"}, "mu"),  # missing
        ({**PAPER, "L_e": -1.0}, "L_e"),  # invalid, named by the core
    ],
)
def test_a_bad_table_names_its_key(table, param):
    with pytest.raises(PatternError) as info:
        Pattern.from_table(table, where="f.toml [formation]")
    assert info.value.param == param and str(info.value).startswith("f.toml [formation]: ")


# -- Pattern's validation: every parameter's refusal, to the letter ---------------------------------
WHY = {
    "C_h": " (amplitude of the hyperbolic term, Eq. 6)",
    "C_e": " (amplitude of the exponential term, Eq. 6)",
    "L_e": " (length scale of the exponential term, Eq. 6)",
    "C_r": " (amplitude of the repulsive potential, Eq. 8)",
    "L_r": " (length scale of the repulsive potential, Eq. 8)",
    "mu": " (bifurcation parameter, Eq. 6)",
    "rho_d": " (desired pattern coordinate, Eq. 6)",
    "speed_mps": " (formation speed u_c, Eq. 2)",
    "course_deg": " (course of the formation centre)",
    "cutoff_tol_mps": " (per-pair tolerance of the repulsion cutoff)",
    "C_p": " (amplitude of the plane-hold term)",
    "repulsion_cutoff_m": " (repulsion cutoff radius)",
}
WHAT = {
    "T": (2, "pattern selector of Eq. 7, rho = T . [l, x']"),
    "euler_deg": (3, "Phi, Theta, Psi of the formation plane, Eq. 7, in degrees"),
}


def _refusal(**changes) -> PatternError:
    with pytest.raises(PatternError) as info:
        Pattern(**{**PAPER, **changes})
    return info.value


@pytest.mark.parametrize("name", sorted(WHY))
def test_a_number_that_is_not_one_names_itself_and_its_meaning(name):
    err = _refusal(**{name: "x"})
    assert (str(err), err.param) == (f"{name} must be a number{WHY[name]}; got 'x'", name)
    err = _refusal(**{name: True})
    assert (str(err), err.param) == (f"{name} must be a number{WHY[name]}; got True", name)
    err = _refusal(**{name: float("inf")})
    assert (str(err), err.param) == (f"{name} must be finite{WHY[name]}; got inf", name)


@pytest.mark.parametrize("name", sorted(WHAT))
def test_a_vector_names_itself_its_length_and_its_meaning(name):
    n, what = WHAT[name]
    err = _refusal(**{name: 3.0})
    assert (str(err), err.param) == (f"{name} must be a sequence of {n} numbers ({what}); got 3.0", name)
    err = _refusal(**{name: [1.0] * (n + 1)})
    assert (str(err), err.param) == (
        f"{name} must have length {n} ({what}); got {n + 1} values {[1.0] * (n + 1)!r}",
        name,
    )
    err = _refusal(**{name: ["a"] + [1.0] * (n - 1)})
    assert (str(err), err.param) == (f"{name} must hold numbers ({what}); got 'a'", name)
    bad = [float("nan")] + [1.0] * (n - 1)
    err = _refusal(**{name: bad})
    assert err.param == name and str(err).startswith(f"{name} must hold finite numbers ({what}); got [nan")


@pytest.mark.parametrize(
    "changes,message,param",
    [
        ({"L_e": 0.0}, "L_e must be > 0 (length scale of the exponential term, Eq. 6); got 0.0", "L_e"),
        ({"L_r": 0.0}, "L_r must be > 0 (length scale of the repulsive potential, Eq. 8); got 0.0", "L_r"),
        (
            {"C_h": -0.5},
            "C_h must be >= 0 (amplitude of the hyperbolic term, Eq. 6; negative repels from the "
            "pattern); got -0.5",
            "C_h",
        ),
        (
            {"C_r": -0.5},
            "C_r must be >= 0 (amplitude of the repulsive potential, Eq. 8; negative attracts "
            "vehicles into collision); got -0.5",
            "C_r",
        ),
        (
            {"T": (0.0, 0.0)},
            "T must not be all zero (pattern selector of Eq. 7: rho = T . [l, x']); got [0, 0]",
            "T",
        ),
        (
            {"speed_mps": -1.0},
            "speed_mps must be >= 0 (formation speed u_c, Eq. 2; set course_deg for the direction); got -1.0",
            "speed_mps",
        ),
        (
            {"cutoff_tol_mps": 0.0},
            "cutoff_tol_mps must be > 0 (per-pair tolerance of the repulsion cutoff); got 0.0",
            "cutoff_tol_mps",
        ),
        ({"plane_hold": 1}, "plane_hold must be true or false (plane-hold term on z'); got 1", "plane_hold"),
        (
            {"C_p": -1.0},
            "C_p must be >= 0 (amplitude of the plane-hold term; negative pushes out of the plane) or unset; got -1.0",
            "C_p",
        ),
        (
            {"repulsion_cutoff_m": 0.0},
            "repulsion_cutoff_m must be > 0 (repulsion cutoff radius) or unset; got 0.0",
            "repulsion_cutoff_m",
        ),
        (
            {"all_pairs_max_n": -1},
            "all_pairs_max_n must be an integer >= 0 (largest n using the exact repulsion sum); got -1",
            "all_pairs_max_n",
        ),
        (
            {"all_pairs_max_n": True},
            "all_pairs_max_n must be an integer >= 0 (largest n using the exact repulsion sum); got True",
            "all_pairs_max_n",
        ),
        (
            {"all_pairs_max_n": 2.0},
            "all_pairs_max_n must be an integer >= 0 (largest n using the exact repulsion sum); got 2.0",
            "all_pairs_max_n",
        ),
    ],
)
def test_each_range_rule_is_stated_to_the_letter(changes, message, param):
    err = _refusal(**changes)
    assert (str(err), err.param) == (message, param)


def test_the_edges_of_the_ranges_are_accepted_and_stored_as_given():
    p = Pattern(
        **{
            **PAPER,
            "C_h": 0.0,
            "C_r": 0.0,
            "speed_mps": 0.0,
            "all_pairs_max_n": np.int64(0),
            "plane_hold": np.bool_(True),
            "C_p": 0.0,
            "repulsion_cutoff_m": 1e-9,
            "mu": 1,
        }
    )
    assert (p.C_h, p.C_r, p.speed_mps, p.all_pairs_max_n, p.C_p) == (0.0, 0.0, 0.0, 0, 0.0)
    assert p.plane_hold is True and type(p.all_pairs_max_n) is int and type(p.mu) is float
    assert p.cutoff_for(1) == 1e-9  # above all_pairs_max_n = 0: the cutoff given


def test_the_derived_plane_and_drift_are_the_patterns_and_read_only():
    from gcs.dcm import dcm

    p = Pattern(**{**PAPER, "euler_deg": (30.0, 20.0, 10.0), "course_deg": 90.0, "speed_mps": 10.0})
    assert np.allclose(p.dcm, dcm((30.0, 20.0, 10.0), degrees=True))
    assert np.allclose(p.centre_velocity_ned_mps, (0.0, 10.0, 0.0), atol=1e-12)
    assert not p.centre_velocity_ned_mps.flags.writeable and not p._derived.R.flags.writeable
    p.dcm[0, 0] = 99.0  # a copy
    assert p.dcm[0, 0] != 99.0


# -- the centre's kind at mu = mu* exactly (curvature 0: the quartic, then the sextic, decide) ------
@pytest.mark.parametrize("L_e", [0.5, 1.0, 1.5, 1.9, 2.0, 2.5, 4.0])
def test_at_mu_star_the_centres_kind_is_what_the_potential_shows(L_e):
    from gcs.potential import steering_potential

    C_h, C_e = 2.0, 1.0
    mu = L_e  # mu* = C_h L_e / (2 C_e) = L_e here, so the curvature C_h - 2 mu C_e / L_e is exactly 0
    pts = stationary_points(5.0, mu, C_h, C_e, L_e)
    centre = [p.kind for p in pts if p.rho == 5.0]
    h = 0.05
    f0 = float(steering_potential(5.0, 5.0, mu, C_h, C_e, L_e))
    side = float(steering_potential(5.0 + h, 5.0, mu, C_h, C_e, L_e))
    expected = (
        "min" if side > f0 else "max"
    )  # quartic sign C_h (2 - L_e) / (8 L_e); L_e = 2: sextic C_h / 24 > 0
    assert centre == [expected] and expected == ("min" if L_e <= 2.0 else "max")


def test_a_ring_below_zero_keeps_only_rho_ge_0_and_marks_the_boundary():
    # rho_d = 1 well past the bifurcation: the outer minima at 1 -+ delta, delta > 1, so the inner
    # one falls below rho = 0 and is dropped; rho = 0 itself is then a boundary extremum
    from gcs.potential import steering_potential

    pts = stationary_points(1.0, 20.0, 2.0, 1.0, 3.0, rho_min=0.0)
    assert all(p.rho >= 0.0 for p in pts) and pts[0].rho == 0.0
    f = [float(steering_potential(r, 1.0, 20.0, 2.0, 1.0, 3.0)) for r in (0.0, 0.01)]
    assert pts[0].kind == ("min" if f[1] > f[0] else "max")
    assert [p.rho for p in pts] == sorted(p.rho for p in pts)


# -- the vectorised field (n > 10) at its exact / cutoff boundary and across row blocks ----------
def _brute_repulsion_gradient(pos, C_r, L_r):
    diff = pos[:, None, :] - pos[None, :, :]
    r = np.linalg.norm(diff, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(r > 0, np.exp(-r / L_r) / r, 0.0)
    return -(C_r / L_r) * np.einsum("ij,ijk->ik", w, diff)


def _repulsion_only(**changes) -> Pattern:
    # no attraction (C_h = 0, mu = 0: F^S = 0; C_p defaults to C_h: no plane hold): v = -grad F^R + u_c
    return Pattern(**{**PAPER, "C_h": 0.0, "mu": 0.0, **changes})


def test_at_all_pairs_max_n_the_field_uses_the_exact_sum():
    from gcs.potential import velocity_field

    n = 12
    pos = np.column_stack([3.0 * np.arange(n), np.zeros(n), np.zeros(n)])  # 3 m apart: beyond the 2 m cutoff
    p = _repulsion_only(all_pairs_max_n=n, repulsion_cutoff_m=2.0)
    v = velocity_field(pos, p)
    assert np.allclose(v, -_brute_repulsion_gradient(pos, 2.0, 2.0) + p.centre_velocity_ned_mps, atol=1e-12)
    q = _repulsion_only(
        all_pairs_max_n=n - 1, repulsion_cutoff_m=2.0
    )  # one fewer: the cutoff, no pair inside
    assert np.allclose(velocity_field(pos, q), q.centre_velocity_ned_mps)


def test_the_exact_sum_is_exact_across_its_row_blocks():
    from gcs.potential import velocity_field

    rng = np.random.default_rng(5)
    n = 1100  # more than one block of 1000 rows
    pos = rng.uniform(-60.0, 60.0, (n, 3))
    p = _repulsion_only(all_pairs_max_n=5000)
    v = velocity_field(pos, p)
    assert np.allclose(v, -_brute_repulsion_gradient(pos, 2.0, 2.0) + p.centre_velocity_ned_mps, atol=1e-10)
    assert np.allclose(
        repulsive_potential(pos, 2.0, 2.0)[-3:],
        [
            2.0 * np.exp(-np.linalg.norm(pos[k] - np.delete(pos, k, 0), axis=1) / 2.0).sum()
            for k in range(n - 3, n)
        ],
    )


def test_stationary_points_refuses_a_zero_length_scale():
    with pytest.raises(ValueError, match=r"^L_e must be > 0 \(length scale of Eq\. 6\); got 0\.0$"):
        stationary_points(5.0, 0.0, 1.0, 1.0, 0.0)


def test_the_total_potential_and_gradient_use_the_cutoff_above_all_pairs_max_n():
    from gcs.potential import total_gradient, total_potential

    n = 12
    pos = np.column_stack([3.0 * np.arange(n), np.zeros(n), np.zeros(n)])  # 3 m apart: beyond the 2 m cutoff
    cut = _repulsion_only(all_pairs_max_n=n - 1, repulsion_cutoff_m=2.0)
    assert np.allclose(total_gradient(pos, cut), 0.0) and np.allclose(total_potential(pos, cut), 0.0)
    exact = _repulsion_only(all_pairs_max_n=n, repulsion_cutoff_m=2.0)
    assert np.allclose(total_gradient(pos, exact), _brute_repulsion_gradient(pos, 2.0, 2.0))
    assert total_potential(pos, exact)[0] == pytest.approx(2.0 * np.exp(-3.0 * np.arange(1, n) / 2.0).sum())
