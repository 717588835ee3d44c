"""The ring spacing term (gcs.potential.ring_spacing_velocity, Pattern.C_s): even angular
spacing on a ring, nothing else; off (the paper's field) by default."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.potential import Pattern, ring_spacing_velocity, velocity_field
from gcs.preflight import equilibrium


def ring_pattern(**kw) -> Pattern:
    args = dict(C_h=0.5, C_e=1.0, L_e=1.0, C_r=4.0, L_r=3.0, mu=0.0, rho_d=20.0, T=(1.0, 0.0))
    args.update(euler_deg=(0.0, 0.0, 0.0), speed_mps=12.5)
    args.update(kw)
    return Pattern(**args)


def on_ring(deg, radius=20.0, pattern=None):
    a = np.radians(deg)
    q = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)], axis=1)
    return q if pattern is None else q @ pattern.dcm  # r = R^T q


def test_off_by_default_and_the_paper_field_is_unchanged():
    p = ring_pattern()
    pos = on_ring([0.0, 60.0, 200.0])
    assert p.C_s == 0.0
    np.testing.assert_array_equal(ring_spacing_velocity(pos, p), 0.0)
    np.testing.assert_array_equal(velocity_field(pos, p), velocity_field(pos, ring_pattern(C_s=0.0)))


def test_an_even_ring_has_no_spacing_velocity():
    p = ring_pattern(C_s=0.25)
    np.testing.assert_allclose(ring_spacing_velocity(on_ring([10.0, 130.0, 250.0]), p), 0.0, atol=1e-12)


def test_it_moves_along_the_ring_towards_the_larger_gap_and_bounded_at_C_h():
    p = ring_pattern(C_s=0.25)
    pos = on_ring([0.0, 60.0, 200.0])  # A: 60 deg ahead, 160 behind -> backwards (clockwise)
    v = ring_spacing_velocity(pos, p)
    np.testing.assert_allclose(np.einsum("ij,ij->i", v, pos), 0.0, atol=1e-9)  # no radial part
    np.testing.assert_allclose(v[:, 2], 0.0)
    tangent = np.stack([-pos[:, 1], pos[:, 0], np.zeros(3)], axis=1) / 20.0
    along = np.einsum("ij,ij->i", v, tangent)
    raw = 0.25 * 20.0 * np.radians([60 - 160, 140 - 60, 160 - 140]) / 2
    np.testing.assert_allclose(along, raw / np.sqrt(1 + (raw / 0.5) ** 2), atol=1e-12)
    assert np.all(np.abs(along) < 0.5)


def test_a_tilted_ring_is_spaced_in_its_own_plane():
    p = ring_pattern(C_s=0.25, euler_deg=(30.0, -20.0, 50.0))
    pos = on_ring([0.0, 60.0, 200.0], pattern=p)
    v = ring_spacing_velocity(pos, p)
    flat = ring_spacing_velocity(on_ring([0.0, 60.0, 200.0]), ring_pattern(C_s=0.25))
    np.testing.assert_allclose(v @ p.dcm.T, flat, atol=1e-12)  # the same, in the rotated frame


@pytest.mark.parametrize("kw", [dict(rho_d=0.0), dict(T=(0.0, 1.0)), dict(C_s=0.0)])
def test_nothing_for_a_cluster_a_line_or_when_off(kw):
    p = ring_pattern(**{"C_s": 0.25, **kw})
    np.testing.assert_array_equal(ring_spacing_velocity(on_ring([0.0, 60.0, 200.0], 3.0), p), 0.0)


def test_the_field_spaces_a_bunched_ring_evenly():
    # three vehicles bunched on the 20 m ring: the paper's field leaves them bunched within a
    # minute, the spacing term spreads them to 120 deg
    start = on_ring([0.0, 40.0, 90.0])
    gaps = {}
    for cs in (0.0, 0.25):
        rel = equilibrium(start, ring_pattern(C_s=cs), steps=1200)  # 60 s at 0.05 s
        a = np.sort(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) % 360)
        gaps[cs] = np.diff(np.r_[a, a[0] + 360])
    assert np.max(np.abs(gaps[0.0] - 120.0)) > 60.0, gaps
    assert np.max(np.abs(gaps[0.25] - 120.0)) < 1.0, gaps


def test_a_negative_gain_is_refused():
    with pytest.raises(ValueError, match="C_s"):
        ring_pattern(C_s=-0.1)


def test_the_vectorised_path_agrees_with_the_scalar_one():
    p = ring_pattern(C_s=0.25)
    rng = np.random.default_rng(2)
    pos = on_ring(rng.uniform(0, 360, 12)) + rng.normal(0, 0.5, (12, 3))  # n = 12: vectorised
    v12 = velocity_field(pos, p)
    np.testing.assert_allclose(
        v12 - velocity_field(pos, ring_pattern()), ring_spacing_velocity(pos, p), atol=1e-12
    )
    small = pos[:3]
    np.testing.assert_allclose(
        velocity_field(small, p) - velocity_field(small, ring_pattern()),
        ring_spacing_velocity(small, p),
        atol=1e-12,
    )
