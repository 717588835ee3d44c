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


@pytest.mark.parametrize("C_h,C_e,L_e,expected", [
    (3.0, 3.0, 2.0, None),        # L_e = 2: the pitchfork is supercritical, no fold
    (3.0, 3.0, 1.5, None),
    (3.0, 0.0, 3.0, None),        # C_e = 0: no bifurcation at all
    (0.0, 3.0, 3.0, None),        # C_h = 0
    (3.0, 1.0, 3.0, 4.5 * math.sqrt(2 / 3) * math.exp(0.5 - 1 / 3)),  # C_e = 1 is an ordinary value
    (1.0, 3.0, 3.0, 0.5 * math.sqrt(2 / 3) * math.exp(0.5 - 1 / 3)),  # C_h = 1 too
])
def test_the_fold_exists_exactly_when_l_e_exceeds_2_and_both_gains_are_nonzero(C_h, C_e, L_e, expected):
    got = fold_mu(C_h, C_e, L_e)
    assert got == pytest.approx(expected) if expected is not None else got is None


def test_bifurcation_mu_names_the_zero_gain():
    with pytest.raises(ValueError, match=r"^C_e must be non-zero for a bifurcation \(mu\* = C_h L_e / \(2 C_e\)\)$"):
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
    with pytest.raises(TypeError, match=r"^cutoff_error_bound\(positions, C_r, L_r, cutoff_m\): L_r is required$"):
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
    assert np.allclose(repulsive_potential(pos, 2.0, 2.0, cutoff_m=20.0), repulsive_potential(pos, 2.0, 2.0), atol=far * 2)


@pytest.mark.parametrize("table,param", [
    ({**PAPER, "rho": 5.0}, "rho"),                           # unknown
    ({k: v for k, v in PAPER.items() if k != "mu"}, "mu"),   # missing
    ({**PAPER, "L_e": -1.0}, "L_e"),                          # invalid, named by the core
])
def test_a_bad_table_names_its_key(table, param):
    with pytest.raises(PatternError) as info:
        Pattern.from_table(table, where="f.toml [formation]")
    assert info.value.param == param and str(info.value).startswith("f.toml [formation]: ")
