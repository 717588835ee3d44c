"""The 3-D field's stationary sets and mu* (gcs/field_analysis.py) against a brute-force check.

The independent check samples ``gcs.potential.total_potential`` (one vehicle per point: the
patterns here have C_r = 0, so no point repels another) densely along rays through the 3-D
field, rotated by the pattern's Euler angles, and counts its local extrema by the sign changes
of the differences; ``velocity_field`` must vanish (relative to the centre) on every sampled
point of every set the analysis lists.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.field_analysis import analyse_pattern, rho_range
from gcs.potential import Pattern, bifurcation_mu, fold_mu, total_potential, velocity_field

BASE = dict(
    C_h=2.0,
    C_e=1.0,
    L_e=1.0,
    C_r=0.0,
    L_r=2.0,
    mu=0.0,
    rho_d=5.0,
    T=(1.0, 0.0),
    euler_deg=(0.0, 0.0, 0.0),
    speed_mps=12.5,
)
TILTED = (20.0, -35.0, 60.0)
FIG2 = dict(C_h=3.0, C_e=3.0, L_e=3.0, rho_d=0.0, T=(0.0, 1.0))  # paper Fig. 2
FIG3 = dict(C_h=0.2, C_e=1.5, L_e=5.0, rho_d=10.0, T=(1.0, 0.0))  # paper Fig. 3


def pattern(**changes) -> Pattern:
    return Pattern(**{**BASE, **changes})


def brute_extrema(p: Pattern, direction_rot, t_lo: float, t_hi: float, n: int = 200_001):
    """Local extrema of F along r' = t * direction (rotated frame), t in (t_lo, t_hi): [(t, kind)]."""
    d = np.asarray(direction_rot, dtype=float)
    d = d / np.linalg.norm(d)
    t = np.linspace(t_lo, t_hi, n)
    pos = (t[:, None] * d[None, :]) @ p.dcm  # r = R^T r'
    F = total_potential(pos, p)
    s = np.sign(np.diff(F))
    out = []
    for i in np.flatnonzero(s[:-1] * s[1:] < 0):
        out.append((float(t[i + 1]), "min" if s[i] < 0 else "max"))
    return out


def stationary_on_set(p: Pattern, s) -> float:
    """Largest |v - u_c| on the set's sample points, each point evaluated alone."""
    pts = s.points(16)
    v = np.array([velocity_field(q[None, :], p)[0] for q in pts]) - p.centre_velocity_ned_mps
    return float(np.max(np.abs(v)))


@pytest.mark.parametrize(
    "changes",
    [
        dict(),  # the paper's 5 m ring
        dict(rho_d=0.0),  # the paper's cluster
        dict(rho_d=20.0, euler_deg=TILTED),  # a tilted ring
        dict(T=(0.0, 1.0), euler_deg=TILTED),  # a tilted line
        dict(T=(1.0, 0.5), euler_deg=TILTED),  # ellipse
        dict(T=(1.0, 1.0)),  # parabola (+ the half-line where grad rho = 0)
        dict(T=(0.5, 1.0), euler_deg=TILTED),  # hyperbola
        dict(mu=1.6, euler_deg=TILTED),  # split ring
        dict(mu=1.6, rho_d=0.0),  # split cluster: a ring
        dict(plane_hold=False, euler_deg=TILTED),  # a cylinder
    ],
)
def test_every_listed_set_is_stationary(changes):
    p = pattern(**changes)
    a = analyse_pattern(p)
    assert a.sets
    for s in a.sets:
        assert stationary_on_set(p, s) < 1e-9, s.describe()


@pytest.mark.parametrize(
    "changes",
    [
        dict(),
        dict(rho_d=20.0, euler_deg=TILTED),
        dict(mu=1.6, euler_deg=TILTED),
        dict(mu=1.6, rho_d=0.0),
        dict(T=(1.0, 0.5), euler_deg=TILTED, mu=1.3),
        dict(
            C_h=3.0, C_e=3.0, L_e=3.0, mu=1.47, euler_deg=TILTED
        ),  # Fig. 2's constants as a ring: subcritical
    ],
)
def test_rings_and_ellipses_match_the_brute_force_extrema_along_a_ray(changes):
    p = pattern(**changes)
    a = analyse_pattern(p)
    brute = brute_extrema(p, (1.0, 0.0, 0.0), 1e-3, 2.0 * (p.rho_d + 5.0))
    crossing = [s for s in a.sets if s.rho > 0]  # each level set rho = c > 0 crosses the +x' ray once
    T0, T1 = p.T
    assert [k for _, k in brute] == [s.kind for s in crossing]
    for (t, _), s in zip(brute, crossing):
        assert t * (T0 + T1) == pytest.approx(s.rho, abs=1e-3)  # on the ray rho = (T0 + T1) t


def test_lines_match_the_brute_force_extrema_across_them():
    p = pattern(**FIG2, mu=1.6, euler_deg=TILTED)
    a = analyse_pattern(p)
    brute = brute_extrema(p, (1.0, 0.0, 0.0), -6.0, 6.0)  # x' from -6 to 6 crosses every line x' = c
    assert [k for _, k in brute] == [s.kind for s in a.sets] == ["min", "max", "min"]
    assert [t for t, _ in brute] == pytest.approx([s.rho for s in a.sets], abs=1e-3)


def test_the_axis_of_a_ring_is_an_unstable_equilibrium():
    p = pattern(euler_deg=TILTED)
    axis = [s for s in analyse_pattern(p).sets if s.shape == "axis"]
    assert len(axis) == 1 and axis[0].kind == "max"
    v = velocity_field(np.zeros((1, 3)), p)[0] - p.centre_velocity_ned_mps
    assert np.max(np.abs(v)) == 0.0
    F = total_potential(np.array([[0.0, 0.0, 0.0], *((0.01 * np.eye(3)[:2]) @ p.dcm)]), p)
    assert F[0] > F[1] and F[0] > F[2]  # F falls away from the axis in the plane


@pytest.mark.parametrize("plane_hold", [True, False])
def test_out_of_the_plane_the_plane_hold_makes_the_minimum(plane_hold):
    p = pattern(euler_deg=TILTED, plane_hold=plane_hold)
    ring = next(s for s in analyse_pattern(p).sets if s.shape == "ring")
    assert ring.extruded is (not plane_hold)
    on = ring.points(4)[0] @ p.dcm.T  # rotated coordinates of a point of the ring
    z = np.linspace(-3.0, 3.0, 601)
    F = total_potential((on[None, :] + z[:, None] * np.array([0.0, 0.0, 1.0])) @ p.dcm, p)
    if plane_hold:
        assert np.argmin(F) == 300  # z' = 0
    else:
        assert np.ptp(F) == pytest.approx(0.0, abs=1e-12)


def brute_count(p: Pattern) -> int:
    """Interior extrema along the ray that crosses every set once (rings: +x' from the axis;
    lines: x' across them)."""
    if p.T[0] == 0.0:
        return len(brute_extrema(p, (1.0, 0.0, 0.0), -8.0, 8.0))
    return len(brute_extrema(p, (1.0, 0.0, 0.0), 1e-3, 2.0 * (p.rho_d + 6.0)))


@pytest.mark.parametrize(
    "changes",
    [
        dict(),  # the paper's ring, L_e = 1: supercritical
        dict(euler_deg=TILTED, T=(1.0, 0.5)),  # a tilted ellipse: mu* does not depend on T or the angles
        dict(
            rho_d=0.0, T=(0.0, 1.0), C_e=0.5, L_e=2.0, euler_deg=TILTED
        ),  # a line, L_e = 2: still supercritical
    ],
)
def test_the_number_of_stationary_sets_changes_across_mu_star(changes):
    p0 = pattern(**changes)
    mu_star = bifurcation_mu(p0.C_h, p0.C_e, p0.L_e)
    assert analyse_pattern(p0).mu_star == pytest.approx(mu_star)
    assert mu_star == pytest.approx(p0.C_h * p0.L_e / (2.0 * p0.C_e))
    below, above = p0.replace(mu=0.9 * mu_star), p0.replace(mu=1.3 * mu_star)
    a_below, a_above = analyse_pattern(below), analyse_pattern(above)
    assert a_below.regime == "single" and a_above.regime == "split"
    assert brute_count(below) == 1 and brute_count(above) == 3  # the single set splits in two
    interior = lambda a: sum(1 for s in a.sets if s.shape not in ("axis", "half-line"))  # noqa: E731
    assert interior(a_below) == 1 and interior(a_above) == 3


@pytest.mark.parametrize("fig", [FIG2, FIG3])
def test_subcritical_figures_change_at_the_fold_and_at_mu_star(fig):
    p0 = pattern(**fig)
    mu_star, mu_f = bifurcation_mu(p0.C_h, p0.C_e, p0.L_e), fold_mu(p0.C_h, p0.C_e, p0.L_e)
    a0 = analyse_pattern(p0)
    assert (a0.mu_star, a0.mu_fold) == (pytest.approx(mu_star), pytest.approx(mu_f))
    counts = {}
    for label, mu in (
        ("below fold", mu_f * 0.98),
        ("between", 0.5 * (mu_f + mu_star)),
        ("above", mu_star * 1.05),
    ):
        p = p0.replace(mu=mu)
        a = analyse_pattern(p)
        counts[label] = (
            brute_count(p),
            sum(1 for s in a.sets if s.shape not in ("axis", "half-line")),
            a.regime,
        )
    assert counts == {
        "below fold": (1, 1, "single"),
        "between": (5, 5, "subcritical"),
        "above": (3, 3, "split"),
    }


def test_a_cluster_splits_into_a_ring_and_drops_the_unreachable_inner_set():
    p = pattern(rho_d=0.0, mu=1.6)
    a = analyse_pattern(p)
    assert [(s.shape, s.kind) for s in a.sets] == [("point", "max"), ("ring", "min")]
    assert rho_range(p.T) == (0.0, math.inf)
    ((t, kind),) = brute_extrema(p, (0.0, 1.0, 0.0), 1e-3, 5.0)
    assert kind == "min" and t == pytest.approx(a.sets[1].rho, abs=1e-3)


def test_stiffness_is_the_curvature_at_the_minimum_scaled_by_grad_rho():
    assert analyse_pattern(pattern()).stiffness_per_s == pytest.approx(2.0)  # C_h at mu = 0
    assert analyse_pattern(pattern(T=(0.0, 1.0))).stiffness_per_s == pytest.approx(2.0)
    assert analyse_pattern(pattern(T=(1.0, 0.5))).stiffness_per_s == pytest.approx(2.0 * 1.5**2)
    a = analyse_pattern(pattern(mu=0.5))
    assert a.curvature_at_rho_d == pytest.approx(2.0 - 2 * 0.5 * 1.0 / 1.0)
    assert a.mu_margin == pytest.approx(0.5)


def test_a_flat_field_and_no_bifurcation_are_said_so():
    flat = analyse_pattern(pattern(C_h=0.0))
    assert flat.flat and flat.regime == "flat" and flat.sets == ()
    none = analyse_pattern(pattern(C_e=0.0))
    assert none.mu_star is None and none.mu_margin is None and none.regime == "single"
