"""Parameters, SYS_STATUS and LOITER over real UDP against a ``firmware-model`` subprocess (pymavlink)."""

from __future__ import annotations

import signal
import time

import pytest

from firmware_model.firmware.params import BY_NAME, PARAMS
from link import wire
from link.transports import open_transport
from link.wire import mavlink
from tests.e2e.procs import read_lines
from tests.e2e.test_firmware_cli import spawn

pytestmark = pytest.mark.e2e

SYSID = 9


class Ground:
    """A pymavlink codec on a UDP socket that the firmware-model sends to."""

    def __init__(self) -> None:
        self.link = open_transport("udpin:127.0.0.1:0")
        self.codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
        self.mav = self.codec.mav
        self.got: list = []

    @property
    def url(self) -> str:
        return "udpout:" + self.link.endpoint.removeprefix("udp:")

    def send(self, msg) -> None:
        self.link.write(self.codec.pack(msg))

    def wait(self, pred, timeout_s: float = 10.0) -> list:
        """Messages received until ``pred(all messages so far)`` is true (or the timeout)."""
        end = time.monotonic() + timeout_s
        start = len(self.got)
        while time.monotonic() < end:
            self.got += self.codec.parse(self.link.read(0.05))
            if pred(self.got[start:]):
                break
        return self.got[start:]


def of(kind: str, msgs: list) -> list:
    return [m for m in msgs if m.get_type() == kind]


@pytest.fixture
def vehicle():
    g = Ground()
    proc = spawn("--connect", g.url, "--sysid", str(SYSID), "--speedup", "2")
    try:
        read_lines(proc, 1)
        g.wait(lambda ms: of("HEARTBEAT", ms))  # the vehicle knows our address once we hear it
        yield g
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=15)
        g.link.close()


def test_param_list_read_and_set_over_udp(vehicle):
    g = vehicle
    g.send(g.mav.param_request_list_encode(SYSID, 1))
    got = of("PARAM_VALUE", g.wait(lambda ms: len(of("PARAM_VALUE", ms)) >= len(PARAMS)))
    assert sorted(m.param_index for m in got) == list(range(len(PARAMS)))
    values = {m.param_id: m.param_value for m in got}
    assert (
        values["FS_LONG_TIMEOUT"] == 2.0 and values["WP_LOITER_RAD"] == 60.0 and values["ARMING_CHECK"] == 1
    )
    g.send(g.mav.param_request_read_encode(SYSID, 1, b"", BY_NAME["ROLL_LIMIT_DEG"]))
    (m,) = of("PARAM_VALUE", g.wait(lambda ms: of("PARAM_VALUE", ms)))
    assert m.param_id == "ROLL_LIMIT_DEG" and abs(m.param_value - 30.0) < 1e-4
    g.send(g.mav.param_set_encode(SYSID, 1, b"FS_LONG_TIMEOUT", 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
    (m,) = of("PARAM_VALUE", g.wait(lambda ms: of("PARAM_VALUE", ms)))
    assert m.param_id == "FS_LONG_TIMEOUT" and m.param_value == 1.0
    g.send(g.mav.param_set_encode(SYSID, 1, b"SCHED_LOOP_RATE", 50.0, mavlink.MAV_PARAM_TYPE_INT16))
    got = g.wait(lambda ms: of("PARAM_VALUE", ms) and of("STATUSTEXT", ms))
    assert of("PARAM_VALUE", got)[0].param_value == 100.0  # refused: the current value echoed
    assert "read-only" in of("STATUSTEXT", got)[0].text
    # the new timeout is in force: GUIDED, one setpoint, then silence -> failsafe after 1 s
    g.send(
        g.mav.command_long_encode(
            SYSID,
            1,
            mavlink.MAV_CMD_DO_SET_MODE,
            0,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            wire.CUSTOM_MODE_GUIDED,
            0,
            0,
            0,
            0,
            0,
        )
    )
    g.wait(lambda ms: any(a.command == mavlink.MAV_CMD_DO_SET_MODE for a in of("COMMAND_ACK", ms)))
    got = g.wait(lambda ms: any("Failsafe" in t.text for t in of("STATUSTEXT", ms)), timeout_s=10.0)
    assert any("no setpoint 1s" in t.text for t in of("STATUSTEXT", got))


def test_sys_status_and_loiter_over_udp(vehicle):
    g = vehicle
    (st,) = of("SYS_STATUS", g.wait(lambda ms: of("SYS_STATUS", ms)))[:1]
    assert st.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    g.send(g.mav.set_mode_encode(SYSID, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, wire.CUSTOM_MODE_LOITER))
    got = g.wait(lambda ms: any(h.custom_mode == wire.CUSTOM_MODE_LOITER for h in of("HEARTBEAT", ms)))
    ack = [a for a in of("COMMAND_ACK", got) if a.command == mavlink.MAVLINK_MSG_ID_SET_MODE]
    assert ack and ack[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert wire.decode_heartbeat(of("HEARTBEAT", got)[-1]).mode_name == "LOITER"
