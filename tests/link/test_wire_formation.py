"""The formation change of onboard guidance (link/wire/formation.py): three COMMAND_LONGs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from link import wire
from link.wire import mavlink


def a_change(**kw) -> wire.FormationChange:
    base = dict(
        index=2,
        at_s=60.0,
        mu=0.3,
        rho_d=20.0,
        T=(1.0, 0.0),
        euler_deg=(30.0, -20.0, 10.0),
        centre_ned_m=(750.123, -3.5, -100.0),
        centre_vel_ned_mps=(12.5, 0.25, 0.0),
        epoch_s=60.0,
    )
    return wire.FormationChange(**{**base, **kw})


def test_three_user_commands_carry_a_change_through_pymavlink_bytes():
    c = a_change()
    ground = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID, 2)
    vehicle = wire.WireCodec(1, wire.VEHICLE_COMPID, 2)
    parts = wire.FormationParts()
    assert [cmd for cmd, _ in c.command_params()] == [31010, 31011, 31012]
    for cmd, params in c.command_params():
        (msg,) = vehicle.parse(ground.pack(ground.mav.command_long_encode(1, 1, cmd, 0, *params)))
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        assert parts.take(msg.command, p) == 2
    got = parts.complete(2)
    assert got == c.on_wire()
    # float32 on the wire: within its resolution of every value
    for a, b in zip(
        (got.at_s, got.mu, got.rho_d, *got.T, *got.euler_deg, *got.centre_ned_m, *got.centre_vel_ned_mps),
        (c.at_s, c.mu, c.rho_d, *c.T, *c.euler_deg, *c.centre_ned_m, *c.centre_vel_ned_mps),
    ):
        assert a == pytest.approx(b, abs=1e-4)
    assert got.centre_at(70.0) == pytest.approx(np.array([875.123, -1.0, -100.0]), abs=1e-3)


def test_incomplete_or_malformed_parts_hold_nothing():
    parts = wire.FormationParts()
    (_, p1), (_, p2), _ = a_change().command_params()
    assert parts.take(mavlink.MAV_CMD_USER_1, p1) == 2
    assert parts.take(mavlink.MAV_CMD_USER_2, p2) == 2
    assert parts.complete(2) is None  # USER_3 missing
    assert parts.take(mavlink.MAV_CMD_USER_3, (2.5, 0, 0, 0, 0, 0, 0)) is None  # not an index
    assert parts.take(mavlink.MAV_CMD_USER_3, (2.0, math.nan, 0, 0, 0, 0, 0)) is None
    assert parts.take(mavlink.MAV_CMD_DO_SET_MODE, p1) is None
    assert parts.complete(2) is None


def test_a_change_refuses_what_it_cannot_carry():
    with pytest.raises(ValueError):
        a_change(index=256)
    with pytest.raises(ValueError):
        a_change(mu=math.inf)
