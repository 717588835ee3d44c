"""CommandRetry (gcs/command_retry.py), alone on real frames, and as the ground's COMMAND_ACK
dispatch uses it: every retried command finds its answers by command id."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.command_retry import CommandRetry
from gcs.ground_endpoint import GroundEndpoint, GroundParams
from link import wire
from link.wire import mavlink

ORIGIN = (35.0, 139.0, 0.0)
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE


def _sent(msg):
    """``msg`` through the wire: packed by the ground's codec, parsed back."""
    ground = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    (back,) = wire.WireCodec(7, wire.VEHICLE_COMPID).parse(ground.pack(msg))
    return back


def _ack(command, result, target=wire.GCS_SYSID):
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target, 0)


def _vehicle_ack(sysid, command, result):
    c = wire.WireCodec(sysid, wire.VEHICLE_COMPID)
    return c.pack(c.mav.command_ack_encode(command, result, 0, 0, wire.GCS_SYSID, 0))


def test_confirmation_counts_retransmissions_and_the_frame_carries_target_and_params():
    mav = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID).mav
    r = CommandRetry(SET_MODE, 7, 1.0)
    frames = [_sent(r.send(mav, t, 1.0, 15.0)) for t in (0.0, 1.0, 2.0)]
    assert [m.confirmation for m in frames] == [0, 1, 2]
    m = frames[0]
    assert (m.target_system, m.target_component, m.command) == (7, wire.VEHICLE_COMPID, SET_MODE)
    assert (m.param1, m.param2) == (1.0, 15.0) and (m.param3, m.param4, m.param5, m.param6, m.param7) == (
        0,
    ) * 5
    assert r.sent == 3 and r.sent_s == 2.0 and r.pending


def test_confirmation_saturates_at_255_and_stays_0_for_fresh_requests():
    mav = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID).mav
    r = CommandRetry(SET_MODE, 7, 1.0)
    probe = CommandRetry(mavlink.MAV_CMD_REQUEST_MESSAGE, 7, 1.0, count_confirmation=False)
    for k in range(300):
        last = r.send(mav, float(k))
        fresh = probe.send(mav, float(k), float(mavlink.MAVLINK_MSG_ID_ATTITUDE))
    assert last.confirmation == 255 and fresh.confirmation == 0 and probe.sent == 300


def test_the_retry_is_due_a_timeout_after_the_last_or_on_its_first_transmissions_phase():
    mav = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID).mav
    after = CommandRetry(SET_MODE, 7, 1.0, first_s=0.25)
    phase = CommandRetry(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 7, 1.0, first_s=0.25, keep_phase=True)
    assert not after.due(0.2) and after.due(0.25 - 1e-10)
    for r in (after, phase):
        r.send(mav, 0.25)
        r.send(mav, 1.7)  # late: the first retry went out 0.45 s after it was due
    assert after.next_s == pytest.approx(2.7)  # a timeout after the last transmission
    assert phase.next_s == pytest.approx(2.25)  # its slot: whole timeouts after the first


def test_answers_match_by_command_id_and_only_accepted_ends_the_wait():
    mav = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID).mav
    r = CommandRetry(SET_MODE, 7, 1.0)
    r.send(mav, 0.0)
    assert r.answer(_ack(mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_RESULT_ACCEPTED)) is None
    assert r.pending and r.result is None and not r.results
    assert r.answer(_ack(SET_MODE, mavlink.MAV_RESULT_DENIED)) == mavlink.MAV_RESULT_DENIED
    assert r.pending  # refused: still to be retried
    assert r.answer(_ack(SET_MODE, mavlink.MAV_RESULT_ACCEPTED)) == mavlink.MAV_RESULT_ACCEPTED
    assert not r.pending and r.result == mavlink.MAV_RESULT_ACCEPTED
    assert r.results == {mavlink.MAV_RESULT_DENIED: 1, mavlink.MAV_RESULT_ACCEPTED: 1}


def test_stop_close_and_expedite():
    mav = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID).mav
    r = CommandRetry(SET_MODE, 7, 1.0)
    r.send(mav, 0.0)
    r.close()
    assert not r.pending and r.next_s == 1.0
    r.expedite(0.4)
    assert r.next_s == 0.4 and r.due(0.4)
    r.expedite(0.9)  # never later than it was
    assert r.next_s == 0.4
    r.stop()
    assert r.stopped and not r.due(1e12)
    assert CommandRetry(SET_MODE, 7, None, first_s=math.inf).stopped


def test_bad_timeouts_and_too_many_params_are_refused():
    mav = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID).mav
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="timeout_s"):
            CommandRetry(SET_MODE, 7, bad)
    with pytest.raises(ValueError, match="7 params"):
        CommandRetry(SET_MODE, 7, 1.0).send(mav, 0.0, *([0.0] * 8))


# -- the ground's COMMAND_ACK dispatch ----------------------------------------------------------------
def test_every_retried_command_of_the_ground_is_one_command_retry_keyed_by_its_id():
    g = GroundEndpoint([("A", 3), ("B", 4)], ORIGIN, GroundParams(request_position_rate_hz=2.0))
    for v in g.vehicles:
        assert set(v.commands) == {
            mavlink.MAV_CMD_DO_SET_MODE,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
            mavlink.MAV_CMD_DO_CHANGE_SPEED,
        }
        assert all(isinstance(r, CommandRetry) and r.target_system == v.sysid for r in v.commands.values())
        assert all(cmd == r.command for cmd, r in v.commands.items())
    assert g.vehicles[1].commands[mavlink.MAV_CMD_DO_CHANGE_SPEED] is g.speed.vehicles[1].retry


def test_an_ack_to_a_command_the_ground_never_retries_is_ignored():
    g = GroundEndpoint([("A", 3)], ORIGIN)
    g.receive(_vehicle_ack(3, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_RESULT_ACCEPTED), 0.1)
    assert g.counters["ignored_messages"] == 1
    assert all(not r.results for r in g.vehicles[0].commands.values())


def test_a_refused_speed_command_is_sent_again_after_the_interval_with_its_confirmation_counted():
    g = GroundEndpoint(
        [("A", 3)], ORIGIN, profiles=["ardupilot"], speed_deadband_mps=0.25, speed_interval_s=1.0
    )

    class Step:
        commands = type(
            "C",
            (),
            {
                k: np.array([v])
                for k, v in (("U_mps", 14.0), ("phi_rad", 0.0), ("theta_rad", 0.0), ("psi_rad", 0.0))
            },
        )

    vehicle = wire.WireCodec(3, wire.VEHICLE_COMPID)

    def speed_commands(now_s):
        return [m for m in vehicle.parse(g.commands(Step, now_s)[3]) if m.get_type() == "COMMAND_LONG"]

    (first,) = speed_commands(0.0)
    g.receive(_vehicle_ack(3, mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_RESULT_DENIED), 0.1)
    assert speed_commands(0.5) == []  # within the interval
    (again,) = speed_commands(1.0)  # the same airspeed, refused: sent again
    assert (first.confirmation, again.confirmation) == (0, 1) and again.param2 == first.param2 == 14.0
    g.receive(_vehicle_ack(3, mavlink.MAV_CMD_DO_CHANGE_SPEED, mavlink.MAV_RESULT_ACCEPTED), 1.1)
    assert speed_commands(2.0) == []  # accepted, and within the deadband
    s = g.summary(2.0)["vehicles"]["A"]
    assert (s["speed_commands"], s["speed_accepted"], s["speed_refused"]) == (2, 1, 1)
