"""The ground as the formation's commander (gcs/formation_commander.py), with MAVLink bytes.

A ``GroundEndpoint`` commanding three vehicles' formation; each vehicle is a codec that answers
the parts it chooses to, as the onboard firmware does (COMMAND_ACK, the change in result_param2).
"""

from __future__ import annotations

import pytest

from gcs.config import Phase
from gcs.formation_commander import formation_changes
from gcs.ground_endpoint import GroundEndpoint, GroundParams
from gcs.potential import Pattern
from link import wire
from link.wire import mavlink

NAMES = (("A", 1), ("B", 2), ("C", 3))


def changes(n: int = 2):
    return tuple(
        wire.FormationChange(
            index=k,
            at_s=30.0 * k,
            mu=0.0,
            rho_d=5.0 if k == 0 else 0.0,
            T=(1.0, 0.0),
            euler_deg=(0.0, 0.0, 0.0),
            centre_ned_m=(375.0 * k, 0.0, -100.0),
            centre_vel_ned_mps=(12.5, 0.0, 0.0),
            epoch_s=30.0 * k,
        )
        for k in range(n)
    )


def ground(n_changes: int = 2) -> GroundEndpoint:
    g = GroundEndpoint(NAMES, (35.0, 139.0, 0.0), GroundParams(clock_offset_s=0.0))
    g.setpoint_period_s = 1.0
    g.command_formation(changes(n_changes), safety_m=1.5)
    return g


def heard(g: GroundEndpoint, now_s: float) -> None:
    for _name, sysid in NAMES:
        v = wire.WireCodec(sysid, wire.VEHICLE_COMPID, 2)
        hb = v.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False), mavlink_version=3)
        g.receive(v.pack(hb), now_s)


def parts_sent(out: dict, codec) -> list[tuple[int, int, int]]:
    """(sysid, command, change index) of every formation part in ``out``."""
    got = []
    for data in out.values():
        for m in codec.parse(data):
            if m.get_type() == "COMMAND_LONG" and m.command in wire.FORMATION_COMMANDS:
                got.append((m.target_system, m.command, int(m.param1)))
    return got


def ack(g: GroundEndpoint, sysid: int, command: int, index: int, now_s: float, result=None) -> None:
    v = wire.WireCodec(sysid, wire.VEHICLE_COMPID, 2)
    r = mavlink.MAV_RESULT_ACCEPTED if result is None else result
    g.receive(v.pack(v.mav.command_ack_encode(command, r, 0, index, wire.GCS_SYSID, wire.GCS_COMPID)), now_s)


def test_one_part_per_period_retried_until_acknowledged_then_the_next_change():
    g = ground()
    listen = wire.WireCodec(9, wire.VEHICLE_COMPID, 2)
    heard(g, 0.0)
    sent = []
    for k in range(11):
        sent += [(k, *p) for p in parts_sent(g.poll(float(k)), listen)]
        g.poll(k + 0.5)  # nothing between periods
    # one part a second, change 0 first: every vehicle's three parts once, then (nothing was
    # acknowledged) the retransmissions, A's first part first
    assert [s[0] for s in sent] == list(range(11))
    assert {s[3] for s in sent} == {0}
    assert len({s[1:] for s in sent[:9]}) == 9
    assert sent[9][1:] == (1, wire.FORMATION_COMMANDS[0], 0)
    assert not g.commander.ready(g.vehicles[0])


def test_a_change_is_held_when_its_three_parts_are_acknowledged_and_gates_guided():
    g = ground()
    heard(g, 0.0)
    a = g.vehicles[0]
    for c in wire.FORMATION_COMMANDS[:2]:
        ack(g, 1, c, 0, 1.0)
    ack(g, 1, wire.FORMATION_COMMANDS[2], 1, 1.0)  # an answer for change 1: not change 0's
    assert not g.commander.ready(a)
    assert not g.mode_rule.wants_guided(a, True)  # no GUIDED before it holds the formation
    ack(g, 1, wire.FORMATION_COMMANDS[2], 0, 1.5)
    assert g.commander.ready(a)
    assert g.mode_rule.wants_guided(a, True)
    s = g.summary(2.0)["formation"]
    assert s["vehicles"]["A"]["held_at_s"] == {"0": 1.5}
    assert ["A", 1] in s["unacknowledged"] and ["B", 0] in s["unacknowledged"]


def test_a_refused_part_is_counted_and_sent_again():
    g = ground(1)
    listen = wire.WireCodec(9, wire.VEHICLE_COMPID, 2)
    heard(g, 0.0)
    first = parts_sent(g.poll(0.0), listen)
    assert first == [(1, wire.FORMATION_COMMANDS[0], 0)]
    ack(g, 1, wire.FORMATION_COMMANDS[0], 0, 0.5, result=mavlink.MAV_RESULT_DENIED)
    assert g.summary(0.5)["formation"]["vehicles"]["A"]["refusals"] == 1
    again = [p for k in range(1, 12) for p in parts_sent(g.poll(float(k)), listen) if p[0] == 1]
    assert (1, wire.FORMATION_COMMANDS[0], 0) in again


def test_no_setpoints_and_the_separation_alarm_from_the_reports():
    g = ground(1)
    heard(g, 0.0)
    for (_name, sysid), north in zip(NAMES, (0.0, 1.0, 10.0)):
        v = wire.WireCodec(sysid, wire.VEHICLE_COMPID, 2)
        lat, lon, alt = wire.ned_to_geodetic((north, 0.0, -100.0), g.origin_lla)
        gp = wire.GlobalPosition(1.0, lat, lon, alt, alt, (12.5, 0.0, 0.0), 0.0)
        g.receive(v.pack(gp.encode(v.mav)), 1.05)
    assert g.commands(None, 1.1) == {}
    f = g.summary(1.1)["formation"]
    assert f["separation_alarms"] == 1 and f["min_reported_separation_m"] == pytest.approx(1.0, abs=0.01)
    assert g.alarm_counts["separation"] == 1


def test_changes_from_the_schedule_move_the_centre_between_phases():
    p0 = Pattern(
        C_h=2, C_e=1, L_e=1, C_r=16, L_r=3, mu=0, rho_d=5, T=(1, 0), euler_deg=(0, 0, 0), speed_mps=12.5
    )
    p1 = Pattern(
        C_h=2,
        C_e=1,
        L_e=1,
        C_r=16,
        L_r=3,
        mu=0,
        rho_d=0,
        T=(1, 0),
        euler_deg=(0, 0, 0),
        speed_mps=10.0,
        course_deg=90.0,
    )
    cs = formation_changes((Phase(0.0, p0), Phase(30.0, p1)), lambda t: (12.5 * t, 0.0, -100.0))
    assert [c.at_s for c in cs] == [0.0, 30.0]
    assert cs[1].centre_ned_m == (375.0, 0.0, -100.0) and cs[1].epoch_s == 30.0
    assert cs[1].centre_vel_ned_mps == pytest.approx((0.0, 10.0, 0.0), abs=1e-9)
