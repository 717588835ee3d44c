"""The vehicles' onboard law (hil/onboard_law.py): the station's field code behind the vehicle's seam."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.firmware.onboard import OnboardLaw
from gcs.guidance import GuidanceParams, attitude_commands
from gcs.potential import Pattern, velocity_field
from hil.compose import vehicle_facts
from hil.fleet import load_fleet
from hil.onboard_law import FieldLaw
from link import wire

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
GAINS = Pattern(
    C_h=2.0,
    C_e=1.0,
    L_e=1.0,
    C_r=16.0,
    L_r=3.0,
    mu=0.0,
    rho_d=5.0,
    T=(1, 0),
    euler_deg=(0, 0, 0),
    speed_mps=12.5,
)
CLUSTER = wire.FormationChange(
    0, 0.0, 0.0, 0.0, (1.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -100.0), (12.5, 0.0, 0.0), 0.0
)
NONE = np.zeros((0, 3))


def law(bound=None) -> FieldLaw:
    facts = vehicle_facts(load_fleet(ROOT / "examples" / "paper-radio-onboard.toml"))
    return FieldLaw(GAINS, GuidanceParams(lead_s=0.0), facts, 0.1, bound)


def test_it_is_the_seam_and_flies_the_stations_field():
    f = law()
    assert isinstance(f, OnboardLaw)
    own, nb = np.array([1.0, 2.0, -100.0]), np.array([[3.0, -2.0, -100.0]])
    pattern = f.pattern(CLUSTER)
    assert pattern.rho_d == 0.0 and pattern.C_r == 16.0 and pattern.speed_mps == pytest.approx(12.5)
    v_des = velocity_field(np.vstack([own, nb]) - np.array([0.0, 0.0, -100.0]), pattern)[:1]
    v = v_des[0]  # flying the field's velocity already: nothing to wait for along track
    got = f.setpoint(0.0, CLUSTER, own, v, nb, np.zeros((1, 3)))
    want = attitude_commands(v_des, np.array([math.atan2(v[1], v[0])]), f.guidance)
    assert got[3] == pytest.approx(float(want.psi_rad[0]), abs=1e-9)
    assert got[0] == pytest.approx(min(max(float(want.U_mps[0]), 9.0), 16.0))


def test_the_bound_keeps_the_direction_far_from_the_pattern():
    v = np.array([12.5, 0.0, 0.0])
    north = np.array([10.0, 0.0, -100.0])  # 10 m ahead of the cluster's centre: slow down
    U_free = law().setpoint(0.0, CLUSTER, north, v, NONE, NONE)[0]
    U_bound = law(0.75).setpoint(0.0, CLUSTER, north, v, NONE, NONE)[0]
    assert U_free == pytest.approx(12.5 - 2.0 * 10 / math.hypot(10, 1), abs=1e-6)
    assert U_bound == pytest.approx(12.5 - 0.75, abs=1e-6)
    east = np.array([0.0, 10.0, -100.0])  # abeam: steer back west at the bound
    psi = law(0.75).setpoint(0.0, CLUSTER, east, v, NONE, NONE)[3]
    assert psi == pytest.approx(math.atan2(-0.75, 12.5), abs=1e-6)
    near = np.array([0.1, 0.0, -100.0])  # within bound / C_h of the pattern: the field untouched
    assert law(0.75).setpoint(0.0, CLUSTER, near, v, NONE, NONE)[0] == pytest.approx(
        law().setpoint(0.0, CLUSTER, near, v, NONE, NONE)[0]
    )


def test_the_heading_waits_for_the_speed_along_track():
    v = np.array([12.5, 0.0, 0.0])
    ne = np.array([-6.0, -6.0, -100.0])  # behind and left: the field asks forward and right
    f = law()
    _U, _phi, _theta, psi_slow = f.setpoint(0.0, CLUSTER, ne, v, NONE, NONE)
    assert psi_slow == pytest.approx(0.0, abs=1e-9)  # no along-track speed gained yet: no turn
    ahead = np.array([13.9, 0.0, 0.0])  # its speed has reached the field's along-track demand
    _U, _phi, _theta, psi_fast = law().setpoint(0.0, CLUSTER, ne, ahead, NONE, NONE)
    assert psi_fast > 0.05
