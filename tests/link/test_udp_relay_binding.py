"""The relay's UDP endpoints keep their one peer: a local process that sends them datagrams
(empty, or anything else) neither takes the return path nor reaches the link model; its
datagrams are counted and warned of. Real sockets on 127.0.0.1, real MAVLink frames."""

from __future__ import annotations

import socket
import time

from link import wire
from link.ideal import IdealLink
from link.relay import Relay
from link.transports import open_transport


def _heartbeat(sysid: int) -> bytes:
    c = wire.WireCodec(sysid, 1)
    return c.pack(c.mav.heartbeat_encode(1, 8, 0, 0, 4, 3))


def _addr(t) -> tuple[str, int]:
    host, port = t.endpoint.removeprefix("udp:").rsplit(":", 1)
    return host, int(port)


def _drain(sock: socket.socket) -> list[bytes]:
    got = []
    while True:
        try:
            got.append(sock.recv(65535))
        except BlockingIOError:
            return got


def test_empty_datagrams_from_a_third_process_do_not_take_the_return_path():
    ground, vehicle = open_transport("udpin:127.0.0.1:0"), open_transport("udpin:127.0.0.1:0")
    warnings: list[str] = []
    relay = Relay({"gcs": ground, "A": vehicle}, IdealLink(["gcs", "A"]), warn=warnings.append)
    station = open_transport("udpout:" + ground.endpoint.removeprefix("udp:"))
    plane = open_transport("udpout:" + vehicle.endpoint.removeprefix("udp:"))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    attacker.setblocking(False)
    try:
        station.write(_heartbeat(255))
        plane.write(_heartbeat(1))
        for _ in range(20):
            relay.turn(0.01)
        heard_by_station = []
        for k in range(40):  # 20 Hz of empty datagrams at both ports, the vehicle reporting meanwhile
            attacker.sendto(b"", _addr(ground))
            attacker.sendto(b"", _addr(vehicle))
            attacker.sendto(b"\x00garbage", _addr(ground))
            if k % 4 == 0:
                plane.write(_heartbeat(1))
                station.write(_heartbeat(255))
            for _ in range(5):
                relay.turn(0.002)
            heard_by_station.append(station.read(0.0))
            time.sleep(0.005)
        for _ in range(20):
            relay.turn(0.005)
            heard_by_station.append(station.read(0.0))
        stolen = _drain(attacker)
        assert stolen == []  # the attacker got none of the vehicle's telemetry
        assert sum(1 for d in heard_by_station if d) >= 5  # the station kept hearing the vehicle
        assert plane.read(0.2)  # and the vehicle the station
        stats = relay.stats()
        assert stats["foreign_datagrams"]["gcs"] == 80 and stats["foreign_datagrams"]["A"] == 40
        assert 1 <= len(warnings) <= 2  # rate-limited: not one line per datagram
        assert "foreign sender" in warnings[0]
    finally:
        attacker.close()
        station.close()
        plane.close()
        relay.close()


def test_junk_does_not_bind_the_port_a_frame_does():
    """An attacker that speaks first with junk does not win the binding: it must be a frame (or
    an empty announcement, see the next test)."""
    ground = open_transport("udpin:127.0.0.1:0")
    relay = Relay({"gcs": ground, "A": open_transport("udpin:127.0.0.1:0")}, IdealLink(["gcs", "A"]))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    station = open_transport("udpout:" + ground.endpoint.removeprefix("udp:"))
    try:
        attacker.sendto(b"\xfd\x09junk", _addr(ground))
        attacker.sendto(b"\x00" * 300, _addr(ground))
        station.write(_heartbeat(255))
        for _ in range(20):
            relay.turn(0.01)
        assert ground.peer == _addr(station)
        assert relay.stats()["unbound_datagrams"]["gcs"] == 2
    finally:
        attacker.close()
        station.close()
        relay.close()


def test_an_empty_datagram_announces_the_first_peer_and_nothing_after_moves_it():
    """A udpout peer with nothing to say yet announces itself with an empty datagram and is
    bound; a second sender's empty datagrams and frames are then foreign and dropped."""
    ground = open_transport("udpin:127.0.0.1:0")
    relay = Relay({"gcs": ground, "A": open_transport("udpin:127.0.0.1:0")}, IdealLink(["gcs", "A"]))
    station = open_transport("udpout:" + ground.endpoint.removeprefix("udp:"))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    try:
        station.sock.send(b"")
        for _ in range(10):
            relay.turn(0.01)
        assert ground.peer == _addr(station)
        attacker.sendto(b"", _addr(ground))
        attacker.sendto(_heartbeat(255), _addr(ground))
        for _ in range(10):
            relay.turn(0.01)
        assert ground.peer == _addr(station)
        assert relay.stats()["foreign_datagrams"]["gcs"] == 2
    finally:
        attacker.close()
        station.close()
        relay.close()


def test_what_a_peer_sent_before_the_start_is_dropped_not_relayed():
    """An ArduPlane SITL streams from its boot, minutes before the radio starts: the relay drops
    that backlog at the start (the radios were off), counts it, and relays from then on; the
    endpoint binds to that peer, its first valid sender, and a third process's empty datagram in
    the backlog does not stop the drain."""
    ground, vehicle = open_transport("udpin:127.0.0.1:0"), open_transport("udpin:127.0.0.1:0")
    relay = Relay({"gcs": ground, "A": vehicle}, IdealLink(["gcs", "A"]))
    station = open_transport("udpout:" + ground.endpoint.removeprefix("udp:"))
    plane = open_transport("udpout:" + vehicle.endpoint.removeprefix("udp:"))
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        frame = _heartbeat(1)
        for k in range(200):  # the backlog
            plane.write(frame)
            if k == 3:
                attacker.sendto(b"", _addr(vehicle))
        time.sleep(0.05)
        dropped = relay.drain_before_start()
        assert dropped == 200 * len(frame)
        assert relay.stats()["dropped_before_start_bytes"] == dropped
        station.write(_heartbeat(255))
        for _ in range(20):
            relay.turn(0.005)
        assert station.read(0.0) == b""  # nothing of the backlog reaches the station
        plane.write(frame)
        got = b""
        for _ in range(40):
            relay.turn(0.005)
            got += station.read(0.0)
        assert got == frame  # the first frame after the start does
    finally:
        attacker.close()
        for t in (ground, vehicle, station, plane):
            t.close()


def test_drain_until_drops_what_came_before_the_start_and_relays_what_comes_after():
    """link-emu drains until the start instant, not after it: a frame sent while it waits is
    dropped, the first frame at the start reaches the station (a drain after the sleep dropped
    it when the peer started on time)."""
    import threading

    ground, vehicle = open_transport("udpin:127.0.0.1:0"), open_transport("udpin:127.0.0.1:0")
    relay = Relay({"gcs": ground, "A": vehicle}, IdealLink(["gcs", "A"]))
    station = open_transport("udpout:" + ground.endpoint.removeprefix("udp:"))
    plane = open_transport("udpout:" + vehicle.endpoint.removeprefix("udp:"))
    try:
        frame = _heartbeat(1)
        plane.write(frame)  # before the call
        late = threading.Timer(0.1, plane.write, (frame,))  # while it waits
        late.start()
        start = time.monotonic() + 0.4
        dropped = relay.drain_until(start)
        late.join()
        assert time.monotonic() >= start
        assert dropped == 2 * len(frame) and relay.stats()["dropped_before_start_bytes"] == dropped
        assert relay.drain_until(time.monotonic() - 1.0) == 0  # a start already past drains nothing
        station.write(_heartbeat(255))
        plane.write(frame)  # at the start
        got = b""
        for _ in range(40):
            relay.turn(0.005)
            got += station.read(0.0)
        assert got == frame
    finally:
        for t in (ground, vehicle, station, plane):
            t.close()
