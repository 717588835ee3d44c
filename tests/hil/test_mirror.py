"""``--mirror URL``: a read-only copy of the fleet's traffic (``gcs/mirror.py``), over real UDP
sockets on loopback, in-process. A vehicle's frames reach the mirror byte for byte; a frame
claiming a vehicle's sysid from another address (refused by the route binding) does not; what
the mirror sends is refused and counted, and reaches no vehicle, unless commands are allowed,
and then it reaches the vehicle it targets unchanged."""

from __future__ import annotations

import io
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs import realtime_station as rs
from gcs.mirror import open_mirrors
from hil.compose import station_config
from hil.fleet import load_fleet

RTL = 11  # a custom mode the station itself never asks for (it asks for GUIDED, 15)
FOREIGN_MODE = 99  # the custom_mode of the impostor's heartbeat


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _frame(msg, sysid: int, compid: int = 1) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)))


def _heartbeat(sysid: int, custom_mode: int = 15, gcs: bool = False) -> bytes:
    kind = mavlink.MAV_TYPE_GCS if gcs else mavlink.MAV_TYPE_FIXED_WING
    autopilot = mavlink.MAV_AUTOPILOT_INVALID if gcs else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    msg = mavlink.MAVLink_heartbeat_message(kind, autopilot, 0x99, custom_mode, mavlink.MAV_STATE_ACTIVE, 3)
    return _frame(msg, sysid, 190 if gcs else 1)


def _rtl_command(target: int) -> bytes:
    msg = mavlink.MAVLink_command_long_message(
        target, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, RTL, 0, 0, 0, 0, 0
    )
    return _frame(msg, 255, 190)


def _drain(sock) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(65535))
        except BlockingIOError:
            return out


def _messages(datagrams) -> list:
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    out = []
    for d in datagrams:
        out += mav.parse_buffer(d) or []
    return out


def _turns(st, seconds: float = 0.3) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        st.turn()


def _station(tmp_path, repo_root, mirror_url: str, allow: bool):
    cfg = station_config(load_fleet(repo_root / "examples" / "paper-ideal.toml"))
    ports = rs.open_ports(cfg, rs.resolve_urls(cfg, {}, "udpin:127.0.0.1:0"))
    mirrors = open_mirrors([mirror_url], allow_commands=allow)
    out = io.StringIO()
    st = rs.RealtimeStation(
        cfg, ports, rs.RealtimeParams(status_every_s=0.0), tmp_path, stream=out, mirrors=mirrors
    )
    host, port = ports[0].transport.endpoint.removeprefix("udp:").rsplit(":", 1)
    return st, (host, int(port)), mirrors[0], out


@pytest.mark.parametrize("allow", [False, True], ids=["read-only", "allow-commands"])
def test_a_mirror_sees_the_vehicles_and_its_commands_are_refused_unless_allowed(tmp_path, repo_root, allow):
    ground_software = _udp()  # where the mirror sends: QGroundControl or MAVProxy listening
    vehicle, impostor = _udp(), _udp()
    url = f"udpout:127.0.0.1:{ground_software.getsockname()[1]}"
    st, station_addr, mirror, out = _station(tmp_path, repo_root, url, allow)
    try:
        beat = _heartbeat(1)
        vehicle.sendto(beat, station_addr)  # binds sysid 1 to this address
        _turns(st)
        impostor.sendto(_heartbeat(1, FOREIGN_MODE), station_addr)  # sysid 1 from elsewhere
        _turns(st)
        seen = _drain(ground_software)
        assert beat in seen  # the vehicle's frame, byte for byte
        got = _messages(seen)
        assert [m.custom_mode for m in got if m.get_type() == "HEARTBEAT"] == [15]  # not the impostor's
        assert all(m.get_srcSystem() == 1 for m in got)  # the station's own frames are not copied

        # ground software on the mirror: its heartbeat, and a mode change typed there
        _drain(vehicle)
        mirror_addr = ("127.0.0.1", int(mirror.transport.endpoint.rsplit(":", 1)[1]))
        command = _rtl_command(1)
        ground_software.sendto(_heartbeat(255, gcs=True) + command, mirror_addr)
        _turns(st)
        to_vehicle = b"".join(_drain(vehicle))
        rtl = [
            m
            for m in _messages([to_vehicle])
            if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE and m.param2 == RTL
        ]
        assert mirror.heartbeats == 1 and mirror.received_frames == 2
        if allow:
            assert command in to_vehicle and len(rtl) == 1  # forwarded unchanged, to the bound vehicle
            assert mirror.forwarded == {"COMMAND_LONG": 1} and not mirror.refused
        else:
            assert rtl == [] and command not in to_vehicle  # it reached no vehicle
            assert mirror.refused == {"COMMAND_LONG": 1} and not mirror.forwarded
            assert "ALARM mirror " + url + " command_refused: COMMAND_LONG refused" in out.getvalue()
        summary = st.record().link["mirrors"][0]
        assert summary["refused_total"] == (0 if allow else 1)
        assert summary["copied_frames"] == mirror.copied_frames >= 1
    finally:
        st.tlog.close()
        st.close()
        for s in (ground_software, vehicle, impostor):
            s.close()
