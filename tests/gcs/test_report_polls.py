"""Polled position reports (gcs/report_polls.py): each vehicle asked in its own slot of the
guidance period, on the updates' grid once guidance runs; through the ground endpoint's poll()."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs.ground_endpoint import GroundEndpoint
from gcs.ground_params import GroundParams
from gcs.report_polls import ReportPolls


def test_each_vehicle_is_polled_once_a_period_in_its_slot():
    polls = ReportPolls([1, 2, 3], period_s=2.0, start_s=10.0)
    assert polls.offsets_s == [0.5, 1.0, 1.5]  # (k + 1) / (n + 1) of the period
    seen = []
    t = 10.0
    while t < 16.0:
        t = polls.next_s()
        for s in polls.take_due(t):
            seen.append((round(t, 6), s))
            polls.report_heard(s, t)  # answered at once: the next poll keeps its slot
    assert seen[:6] == [(10.5, 1), (11.0, 2), (11.5, 3), (12.5, 1), (13.0, 2), (13.5, 3)]
    assert max(polls.sent.values()) - min(polls.sent.values()) <= 1 and min(polls.sent.values()) >= 3


def test_the_first_guidance_update_moves_the_polls_onto_its_grid():
    polls = ReportPolls([7, 8], period_s=1.0, start_s=0.0)
    polls.anchor(3.3)
    assert math.isclose(polls.next_s(), 3.3 + 1.0 / 3.0)
    polls.anchor(9.0)  # only the first update anchors
    assert math.isclose(polls.next_s(), 3.3 + 1.0 / 3.0)


def test_a_late_turn_sends_a_poll_once_and_skips_the_missed_periods():
    polls = ReportPolls([1], period_s=1.0, start_s=0.0)
    assert polls.take_due(5.2) == [1]  # due at 0.5, 1.5, ..., 4.5: one poll, not five
    assert math.isclose(polls.next_s(), 5.5)


def test_the_period_must_be_positive():
    with pytest.raises(ValueError, match="period_s"):
        ReportPolls([1], period_s=0.0, start_s=0.0)


def _parse(data: bytes):
    mav = mavlink.MAVLink(None)
    return [m for m in mav.parse_buffer(data) or []]


def test_the_ground_endpoint_sends_request_message_in_each_slot():
    ground = GroundEndpoint([("A", 1), ("B", 2)], (35.0, 139.0, 0.0), GroundParams(poll_reports=True))
    ground.setpoint_period_s = 1.0
    ground.poll_reports_with(ReportPolls([1, 2], 1.0, 0.0))
    assert math.isclose(ground.next_event_s(), 1.0 / 3.0)  # the first poll: nothing before it
    assert ground.poll(0.0) == {}  # not even the heartbeat: it waits for a poll's burst
    out = ground.poll(1.0 / 3.0)
    assert [m.get_type() for m in _parse(out[0])] == ["HEARTBEAT"]  # with vehicle 1's poll
    (msg,) = [m for m in _parse(out[1]) if m.get_type() == "COMMAND_LONG"]
    assert msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
    assert msg.param1 == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert (msg.target_system, msg.target_component) == (1, 1)
    assert 2 not in out
    ground.polls.report_heard(1, 0.5)  # A answered: B's poll keeps its slot
    out = ground.poll(2.0 / 3.0)
    assert [m.target_system for m in _parse(out[2]) if m.get_type() == "COMMAND_LONG"] == [2]
    assert ground.summary(1.0)["report_polls"] == {"A": 1, "B": 1}


def test_guidance_frames_wait_for_their_vehicles_slot():
    """Under polling an update's frames go out with each vehicle's poll, not in one burst that
    every vehicle would answer at the same instant."""
    polls = ReportPolls([1, 2], period_s=1.0, start_s=0.0)
    polls.anchor(0.0)
    polls.hold({1: b"one", 2: b"two"})
    polls.hold({2: b"TWO", 1: b""})  # a newer update replaces what is not sent yet; empty keeps
    assert polls.held == {1: b"one", 2: b"TWO"}


def test_the_ground_endpoint_sends_each_vehicles_setpoint_with_its_poll():
    import numpy as np

    from gcs.formation import GuidanceStep
    from gcs.guidance import AttitudeCommands

    ground = GroundEndpoint(
        [("A", 1), ("B", 2)], (35.0, 139.0, 0.0), GroundParams(poll_reports=True), profiles=["paper", "paper"]
    )
    ground.setpoint_period_s = 1.0
    ground.poll_reports_with(ReportPolls([1, 2], 1.0, 0.0))
    cmds = AttitudeCommands(np.full(2, 12.5), np.zeros(2), np.zeros(2), np.zeros(2))
    step = GuidanceStep(0.0, 0, None, np.zeros(3), np.zeros((2, 3)), np.zeros((2, 3)), cmds)
    assert ground.commands(step, 0.0) == {}  # held, not sent in a burst
    out = ground.poll(1.0 / 3.0)
    assert [m.get_type() for m in _parse(out[1])] == ["SET_ATTITUDE_TARGET", "COMMAND_LONG"]
    assert 2 not in out
    assert ground.poll(2.0 / 3.0) == {}  # A has not answered: B's poll waits, at most half a slot
    out = ground.poll(2.0 / 3.0 + 1.0 / 6.0)
    assert [m.get_type() for m in _parse(out[2])] == ["SET_ATTITUDE_TARGET", "COMMAND_LONG"]


def _heartbeat_phases(out: dict) -> list:
    return [
        (m.target_system, m.param1, m.param2)
        for b in out.values()
        for m in _parse(b)
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    ]


def test_the_station_heartbeat_goes_only_with_a_poll_at_its_rate():
    """Polled reports: the station's HEARTBEAT never keys the ground radio up between the slots;
    at 0.5 Hz with polls at 1/3 and 2/3 of a 2 s period it rides one poll's burst a period."""
    ground = GroundEndpoint(
        [("A", 1), ("B", 2)], (35.0, 139.0, 0.0), GroundParams(poll_reports=True, heartbeat_rate_hz=0.5)
    )
    ground.setpoint_period_s = 2.0
    ground.poll_reports_with(ReportPolls([1, 2], 2.0, 0.0))
    beats = []
    while (t := ground.next_event_s()) < 20.0:
        out = ground.poll(t)
        polled = [s for s in (1, 2) if any(m.get_type() == "COMMAND_LONG" for m in _parse(out.get(s, b"")))]
        if any(m.get_type() == "HEARTBEAT" for m in _parse(out.get(0, b""))):
            assert polled, f"a heartbeat at {t:.3f} s without a poll"
            beats.append(round(t, 6))
    assert len(beats) == 10 and all(math.isclose(b % 2.0, 2.0 / 3.0, abs_tol=1e-5) for b in beats)  # A's slot


def _heard_polled_ground() -> GroundEndpoint:
    """A ground endpoint polling A (1) and B (2) every 2 s, asking their heartbeats every 2 s,
    both vehicles heard."""
    ground = GroundEndpoint(
        [("A", 1), ("B", 2)],
        (35.0, 139.0, 0.0),
        GroundParams(poll_reports=True, vehicle_heartbeat_interval_s=2.0),
    )
    for v in ground.vehicles:
        v.heard_s = 0.0
    ground.setpoint_period_s = 2.0
    ground.poll_reports_with(ReportPolls([1, 2], 2.0, 0.0))
    return ground


def test_each_vehicle_is_asked_for_its_heartbeat_in_its_slot_until_it_answers():
    """From the first poll, SET_MESSAGE_INTERVAL(HEARTBEAT, 2 s) goes with each vehicle's poll,
    until that vehicle's COMMAND_ACK."""
    ground = _heard_polled_ground()
    assert _heartbeat_phases(ground.poll(2.0 / 3.0)) == [(1, 0.0, 2e6)]  # on the start's grid
    ground.polls.anchor(1.0)
    out = ground.poll(1.0 + 2.0 / 3.0)
    assert _heartbeat_phases(out) == [(1, float(mavlink.MAVLINK_MSG_ID_HEARTBEAT), 2e6)]
    ground.polls.report_heard(1, 1.9)  # each answers at once: the polls keep their slots
    assert _heartbeat_phases(ground.poll(1.0 + 4.0 / 3.0)) == [(2, 0.0, 2e6)]
    ack = mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0)
    ack.target_system = 255
    ground.handshake.on_command_ack(ground.by_key[1], ack, 2.5)  # A answered, B did not
    assert _heartbeat_phases(ground.poll(3.0 + 2.0 / 3.0)) == []
    ground.polls.report_heard(1, 3.9)
    assert _heartbeat_phases(ground.poll(3.0 + 4.0 / 3.0)) == [(2, 0.0, 2e6)]


def test_a_heartbeat_out_of_phase_with_its_report_is_asked_for_again():
    """ArduPilot phases the heartbeat from the command's receipt, which may not be in the slot
    (the first polls queued and went out together): a heartbeat more than half a slot from the
    vehicle's report, modulo the period, has SET_MESSAGE_INTERVAL sent again with the next poll."""
    ground = _heard_polled_ground()
    polls = ground.polls
    polls.anchor(0.0)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def hear(msg, t):
        ground.receive(msg.pack(mav), t)

    ack = mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 0, 0, 255, 190)
    assert _heartbeat_phases(ground.poll(2.0 / 3.0))  # asked
    hear(ack, 0.9)
    position = mavlink.MAVLink_global_position_int_message(
        900, 350000000, 1390000000, 100000, 100000, 0, 0, 0, 0
    )
    heartbeat = mavlink.MAVLink_heartbeat_message(1, 3, 217, 15, 4, 3)
    hear(position, 0.95)
    hear(heartbeat, 1.05)  # with its report: in phase
    a_only = lambda out: [p for p in _heartbeat_phases(out) if p[0] == 1]  # noqa: E731 (B never answers)
    assert polls.rephased[1] == 0 and a_only(ground.poll(2.0 + 2.0 / 3.0)) == []
    hear(position, 2.95)
    hear(heartbeat, 4.10)  # 1.15 s after it, modulo 2 s: out (tolerance 0.33 s)
    assert polls.rephased[1] == 1
    assert a_only(ground.poll(4.0 + 2.0 / 3.0)) == [(1, 0.0, 2e6)]
    assert ground.summary(5.0)["heartbeats_rephased"] == {"A": 1, "B": 0}


def test_each_poll_waits_for_the_previous_vehicles_report_and_a_guard_after_it():
    """Hub polling: vehicle 2's poll (slot 1.0 s) goes when vehicle 1's report of this round is
    in plus CHAIN_GUARD_S, not before its slot, and at most half a slot late when the report
    never comes; the first vehicle of a period waits for nothing."""
    from gcs.report_polls import CHAIN_GUARD_S

    polls = ReportPolls([1, 2, 3], period_s=2.0, start_s=0.0)
    assert polls.take_due(0.5) == [1]
    assert math.isclose(polls.next_s(), 1.25)  # 1 not answered yet: at most half a slot late
    polls.report_heard(1, 0.8)
    assert math.isclose(polls.next_s(), 1.0)  # answered early: at the slot
    assert polls.take_due(1.0) == [2]
    polls.report_heard(2, 1.45)  # a late answer: 3 waits for it and the guard
    assert math.isclose(polls.next_s(), 1.45 + CHAIN_GUARD_S)
    assert polls.take_due(1.5) == [] and polls.take_due(1.55) == [3]
    assert math.isclose(polls.next_s(), 2.5)  # the next period's first: no wait
    assert polls.take_due(2.5) == [1]
    assert polls.take_due(3.0) == []  # 1's report of this round is not in (0.8 is the last round's)
    assert polls.take_due(3.25) == [2]
    assert polls.waited == {1: 0, 2: 1, 3: 1}
