"""The vehicle's mission protocol and the rest of QGroundControl's connect sequence
(``firmware/mavlink/mission.py``, ``commands.py``, ``telemetry.py``) with in-memory bytes: the
mission, fence and rally lists are served empty (MISSION_COUNT 0 per mission_type, where before
nothing answered), an upload is answered as ArduPlane answers one longer than its storage,
PROTOCOL_VERSION is refused as ArduPilot refuses it, and AUTOPILOT_VERSION's capability bits say
what is served."""

from __future__ import annotations

import pytest

from link import wire
from link.wire import mavlink
from tests.firmware_model.test_endpoint import SYSID, design, make  # noqa: F401 - the fixture

TYPES = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)


def _answers(gcs, msg):
    gcs.send(msg)
    return [m for _, m in gcs.run(0.0) if m.get_type() in ("MISSION_COUNT", "MISSION_ACK", "STATUSTEXT")]


@pytest.mark.parametrize("kind", TYPES, ids=["mission", "fence", "rally"])
def test_each_list_is_served_empty_to_its_sender(design, kind):  # noqa: F811
    _fleet, ep, gcs = make(design)
    (count,) = _answers(gcs, gcs.mav.mission_request_list_encode(SYSID, 1, kind))
    assert count.get_type() == "MISSION_COUNT" and count.count == 0 and count.mission_type == kind
    assert (count.target_system, count.target_component) == (wire.GCS_SYSID, wire.GCS_COMPID)
    # an item of the empty list: the count again, and INVALID_SEQUENCE (ArduPilot)
    got = _answers(gcs, gcs.mav.mission_request_int_encode(SYSID, 1, 0, kind))
    assert [m.get_type() for m in got] == ["MISSION_COUNT", "MISSION_ACK"]
    assert got[1].type == mavlink.MAV_MISSION_INVALID_SEQUENCE and got[1].mission_type == kind
    # the ground's ACK ends the download: no answer
    assert _answers(gcs, gcs.mav.mission_ack_encode(SYSID, 1, mavlink.MAV_MISSION_ACCEPTED, kind)) == []
    (ack,) = _answers(gcs, gcs.mav.mission_clear_all_encode(SYSID, 1, kind))
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and ack.mission_type == kind
    assert ep.counters["mission_requests"] == 3


def test_an_upload_is_answered_as_ardupilot_answers_one_beyond_its_storage(design):  # noqa: F811
    _fleet, ep, gcs = make(design)
    got = _answers(gcs, gcs.mav.mission_count_encode(SYSID, 1, 3, mavlink.MAV_MISSION_TYPE_MISSION))
    ack = [m for m in got if m.get_type() == "MISSION_ACK"]
    assert len(ack) == 1 and ack[0].type == mavlink.MAV_MISSION_NO_SPACE
    assert any(m.get_type() == "STATUSTEXT" and "Only 0 items are supported" in m.text for m in got)
    (ack,) = _answers(gcs, gcs.mav.mission_count_encode(SYSID, 1, 0, mavlink.MAV_MISSION_TYPE_MISSION))
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED  # an empty list: stored, the transfer complete
    item = gcs.mav.mission_item_int_encode(SYSID, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
    (ack,) = _answers(gcs, item)
    assert ack.type == mavlink.MAV_MISSION_DENIED  # no upload in progress
    assert ep.counters["mission_refused"] == 2


def test_other_types_and_mavlink1_fence_are_refused(design):  # noqa: F811
    _fleet, _ep, gcs = make(design)
    (ack,) = _answers(gcs, gcs.mav.mission_request_list_encode(SYSID, 1, mavlink.MAV_MISSION_TYPE_ALL))
    assert ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_UNSUPPORTED
    _fleet, _ep, gcs1 = make(design, version=1)
    (count,) = _answers(
        gcs1, gcs1.mav.mission_request_list_encode(SYSID, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    )
    assert count.get_type() == "MISSION_COUNT" and count.count == 0
    got = _answers(gcs1, gcs1.mav.mission_request_list_encode(SYSID, 1, mavlink.MAV_MISSION_TYPE_FENCE))
    assert [m.get_type() for m in got] == ["STATUSTEXT", "MISSION_ACK"]
    assert got[1].type == mavlink.MAV_MISSION_UNSUPPORTED


def test_a_request_for_another_vehicle_is_not_answered(design):  # noqa: F811
    _fleet, ep, gcs = make(design)
    assert _answers(gcs, gcs.mav.mission_request_list_encode(SYSID + 1, 1, 0)) == []
    assert ep.counters["other_sysid"] == 1


def test_protocol_version_refused_as_ardupilot_and_capabilities_true(design):  # noqa: F811
    _fleet, _ep, gcs = make(design)
    ack, got = gcs.command(mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED and not gcs.of("PROTOCOL_VERSION", got)
    # PROTOCOL_VERSION, COMPONENT_INFORMATION, COMPONENT_METADATA, AVAILABLE_MODES: what
    # QGroundControl's connect asks for (ids of the standard and development dialects)
    for msg_id in (300, 395, 397, 435):
        ack, _ = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
        assert ack.result == mavlink.MAV_RESULT_FAILED, msg_id  # ArduPilot: no such message id
    ack, got = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    (av,) = gcs.of("AUTOPILOT_VERSION", got)
    caps = av.capabilities
    assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT  # served: mission.py
    for absent in (
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,  # no fence is kept
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
        mavlink.MAV_PROTOCOL_CAPABILITY_FTP,
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT,
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_TERRAIN,
    ):
        assert not caps & absent, absent
