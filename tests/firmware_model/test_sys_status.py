"""SYS_STATUS (firmware_model/firmware/sys_status.py): what each avionics kind has, and its health."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model import AVIONICS_KINDS
from firmware_model.firmware.endpoint import VehicleEndpoint
from firmware_model.firmware.sys_status import (
    AVIONICS_SENSORS,
    GPS,
    NAVIGATION,
    PREARM,
    comm_figures,
    sensor_bits,
)
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire
from link.wire import mavlink
from tests.firmware_model.test_endpoint import SYSID, Gcs


def test_every_avionics_kind_says_what_it_has():
    assert set(AVIONICS_SENSORS) == set(AVIONICS_KINDS)
    for bits in AVIONICS_SENSORS.values():
        assert bits & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO and bits & GPS
        assert not bits & (
            mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
        )  # none on the airframe


def test_gps_without_fix_is_unhealthy_and_so_are_position_control_and_prearm():
    present, enabled, health = sensor_bits("emulated", gps_healthy=False, navigating=True, arming_check=True)
    assert present & GPS and enabled & GPS and not health & GPS
    assert enabled & NAVIGATION and not health & NAVIGATION and not health & PREARM
    present, enabled, health = sensor_bits("emulated", gps_healthy=True, navigating=False, arming_check=True)
    assert health & GPS and health & PREARM and not enabled & NAVIGATION


def test_comm_figures_count_rejected_frames():
    assert comm_figures({"frames_ok": 90, "crc_errors": 6, "truncated_frames": 4}) == (1000, 10)
    assert comm_figures({}) == (0, 0)


@pytest.mark.parametrize("avionics", ["ideal", "emulated"])
def test_sys_status_at_1_hz_from_the_vehicle_and_on_request(avionics):
    fleet = VehicleBatch([InitialCondition()], VehicleParams(avionics=avionics), rng=np.random.default_rng(0))
    ep = VehicleEndpoint(fleet, 0, SYSID)
    gcs = Gcs(fleet, ep)
    first = gcs.of("SYS_STATUS", gcs.run(0.0))
    assert len(first) == 1
    # the emulated EB-85A has no fix at the start; the ideal kind's exact fix exists at once
    assert bool(first[0].onboard_control_sensors_health & GPS) == (avionics == "ideal")
    got = gcs.run(3.0)
    sts = gcs.of("SYS_STATUS", got)
    assert len(sts) == 3 and all(s.onboard_control_sensors_health & GPS for s in sts)
    assert (
        sts[-1].onboard_control_sensors_present
        == sts[-1].onboard_control_sensors_present | AVIONICS_SENSORS[avionics]
    )
    assert sts[-1].battery_remaining == -1 and sts[-1].voltage_battery == 0xFFFF
    ack, got = gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and len(gcs.of("SYS_STATUS", got)) == 1
    ack, _ = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SYS_STATUS, 250_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and len(gcs.of("SYS_STATUS", gcs.run(2.0))) in (8, 9)
    gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, wire.CUSTOM_MODE_LOITER)
    st = gcs.of("SYS_STATUS", gcs.run(1.0))[-1]
    assert st.onboard_control_sensors_enabled & NAVIGATION == NAVIGATION
