"""The "track" law (gcs/reference_tracker.py): a kinematic reference formation flown by the
paper's field, and each vehicle's tracking loop around it."""

from __future__ import annotations

import numpy as np

from gcs.potential import Pattern, pattern_rho, velocity_field
from gcs.reference_tracker import ReferenceTracker, TrackParams


def ring(**kw) -> Pattern:
    args = dict(C_h=2.0, C_e=1.0, L_e=1.0, C_r=2.0, L_r=10.0, mu=0.0, rho_d=40.0, T=(1.0, 0.0))
    args.update(euler_deg=(0.0, 0.0, 0.0), speed_mps=19.0, C_s=0.1)
    args.update(kw)
    return Pattern(**args)


START = np.array([[10.0, -160.0, 0.0], [-5.0, 3.0, 0.0], [-5.0, 157.0, 0.0]])


def test_a_vehicle_on_its_reference_is_flown_the_papers_field():
    p = ring()
    tr = ReferenceTracker(3)
    dt = 0.1
    rel = START.copy()
    for k in range(50):
        v = tr.desired_velocity(k * dt, rel, p)
        # on its reference (Euler steps of the same size): the desired velocity is Eq. 1-3's
        np.testing.assert_allclose(v, velocity_field(rel, p), atol=1e-9)
        rel = rel + (v - p.centre_velocity_ned_mps) * dt


def test_the_reference_reaches_the_ring_at_most_at_C_h_and_spaces_it():
    p = ring()
    tr = ReferenceTracker(3)
    rel = START.copy()
    tr.desired_velocity(0.0, rel, p)
    prev = tr.ref_rel_m.copy()
    for k in range(1, 1201):  # 120 s; the vehicles stay where they were: the leash holds it
        tr.desired_velocity(k * 0.1, tr.ref_rel_m.copy(), p)  # a vehicle always on its point
        step = np.linalg.norm(tr.ref_rel_m - prev, axis=1) / 0.1
        assert np.all(step <= 2.0 * p.C_h + 1e-9)  # steering (C_h) plus spacing (<= C_h)
        prev = tr.ref_rel_m.copy()
    rho = pattern_rho(tr.ref_rel_m, p)
    np.testing.assert_allclose(rho, 40.0, atol=0.05)
    ang = np.sort(np.degrees(np.arctan2(tr.ref_rel_m[:, 1], tr.ref_rel_m[:, 0])) % 360.0)
    gaps = np.diff(np.r_[ang, ang[0] + 360.0])
    np.testing.assert_allclose(gaps, 120.0, atol=1.0)


def test_the_leash_keeps_the_reference_near_a_vehicle_that_cannot_follow():
    p = ring()
    tr = ReferenceTracker(3, TrackParams(leash_m=10.0))
    rel = START.copy()
    for k in range(300):  # the vehicles never move relative to the centre
        tr.desired_velocity(k * 0.1, rel, p)
        assert np.all(np.linalg.norm(tr.ref_rel_m - rel, axis=1) <= 10.0 + 1e-9)


def test_the_along_track_integral_takes_out_an_unseen_speed_bias():
    """A vehicle whose ground speed is 1.068 times the speed it is given (ArduPlane's airspeed
    is equivalent, not true), with a first-order speed lag of 5 s (TECS), ends on its point."""
    p = ring(rho_d=0.0, C_s=0.0)  # a one-vehicle cluster: its point is the centre
    tr = ReferenceTracker(1)
    pos = np.zeros((1, 3))  # over ground
    speed = 19.0
    dt = 0.1
    for k in range(3000):  # 300 s
        t = k * dt
        centre = np.array([19.0 * t, 0.0, 0.0])
        v = tr.desired_velocity(t, pos - centre, p)
        U = float(np.hypot(v[0, 0], v[0, 1]))
        speed += (1.068 * U - speed) * dt / 5.0
        pos = pos + np.array([[speed, 0.0, 0.0]]) * dt
    err = (pos - np.array([19.0 * 3000 * dt, 0.0, 0.0]))[0]
    assert abs(err[0]) < 0.2
    # without the integral the same vehicle stands off by the bias over the gain
    tr = ReferenceTracker(1, TrackParams(ki_along_per_s2=0.0))
    pos = np.zeros((1, 3))
    speed = 19.0
    for k in range(3000):
        t = k * dt
        centre = np.array([19.0 * t, 0.0, 0.0])
        v = tr.desired_velocity(t, pos - centre, p)
        speed += (1.068 * float(np.hypot(v[0, 0], v[0, 1])) - speed) * dt / 5.0
        pos = pos + np.array([[speed, 0.0, 0.0]]) * dt
    assert (pos[0, 0] - 19.0 * 3000 * dt) > 5.0


def test_a_gap_in_the_updates_restarts_the_reference_where_the_vehicles_are():
    p = ring()
    tr = ReferenceTracker(3)
    tr.desired_velocity(0.0, START, p)
    tr.desired_velocity(0.1, START, p)
    later = START + 30.0
    tr.desired_velocity(10.0, later, p)  # the station was stopped for 9.9 s
    np.testing.assert_array_equal(tr.ref_rel_m, later)
