"""A byte flood into the real-time station's listen port (real UDP on loopback, in-process):
the reading is budgeted per turn in bytes parsed, and datagrams larger than any vehicle sends
are dropped before parsing and counted (``gcs/realtime_station.py``). Counts, not wall-clock
rates: what one turn may parse is bounded whatever arrives."""

from __future__ import annotations

import io
import os
import socket

import pytest

from gcs import realtime_station as rs
from hil.compose import station_config
from hil.fleet import load_fleet

OVERSIZE = 65_000  # the probe's datagrams
SMALL = 1_500  # under MAX_DATAGRAM_BYTES: parsed (random bytes, no frame in them)


@pytest.fixture
def station(tmp_path, repo_root):
    cfg = station_config(load_fleet(repo_root / "examples" / "paper-ideal.toml"))
    ports = rs.open_ports(cfg, rs.resolve_urls(cfg, {}, "udpin:127.0.0.1:0"))
    st = rs.RealtimeStation(cfg, ports, rs.RealtimeParams(status_every_s=0.0), tmp_path, stream=io.StringIO())
    try:
        yield st
    finally:
        st.close()
        st.tlog.close()


def _flood(sock, address, n_big: int, n_small: int) -> None:
    for _ in range(n_big):
        sock.sendto(os.urandom(OVERSIZE), address)
    for _ in range(n_small):
        sock.sendto(os.urandom(SMALL), address)


def test_a_flood_is_parsed_within_the_byte_budget_and_oversize_datagrams_are_dropped(station):
    port = station.ports[0]
    host, number = port.transport.endpoint.removeprefix("udp:").rsplit(":", 1)
    address = (host, int(number))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    before = station.ground.vehicles[0].last_position_rx_s
    try:
        per_turn, big_sent = [], 0
        for _ in range(10):
            # two oversize datagrams (the default socket buffer holds them), then 30 small ones:
            # 45 KB, more than one turn's byte budget
            _flood(sock, address, 2, 0)
            big_sent += 2
            station._read([(_Key(0), None)], station.station_now())
            per_turn.append(port.last_turn_bytes)
            _flood(sock, address, 0, 30)
            for _ in range(4):
                station._read([(_Key(0), None)], station.station_now())
                per_turn.append(port.last_turn_bytes)
    finally:
        sock.close()
    assert port.oversize_datagrams == big_sent and port.oversize_bytes == big_sent * OVERSIZE
    assert max(per_turn) <= rs.READ_BYTES_PER_TURN + rs.MAX_DATAGRAM_BYTES  # one datagram may cross it
    assert port.max_turn_bytes == max(per_turn) > 0
    assert port.budget_stops >= 10  # the budget, not the read count, ended those turns
    assert port.parsed_bytes == sum(per_turn) <= 10 * 30 * SMALL
    assert station.ground.vehicles[0].last_position_rx_s == before  # random bytes are no report
    record = station.record().link["ports"][0]
    assert record["oversize_datagrams"] == big_sent and record["max_turn_bytes"] == port.max_turn_bytes


class _Key:
    """What the selector gives the reader: ``key.data`` is the port's index."""

    def __init__(self, data) -> None:
        self.data = data
