"""The air log (link/radio/air_log.py): a line per packet on air, which collided and with what;
from a real RadioNetwork and from link-emu over UDP."""

from __future__ import annotations

import csv
import io
import json
import socket
import subprocess
import sys

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from link.radio import RadioNetwork, RadioParams
from link.radio.air_log import COLUMNS, AirLog, summarise


def _frame(msg, sysid: int) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return msg.pack(mav)


def _heartbeat(sysid: int) -> bytes:
    return _frame(mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3), sysid)


def _run(net: RadioNetwork, until_s: float) -> None:
    while (t := net.next_event_s()) <= until_s:
        net.poll(t)


def _log(writes, until_s: float = 2.0) -> list[dict]:
    net = RadioNetwork(["gcs", "A", "B"], RadioParams(radio_status=False), rng=np.random.default_rng(1))
    buf = io.StringIO()
    net.channel.on_finish = AirLog(net.names, buf)
    for name, data, t in writes:
        _run(net, t)
        net.receive(name, data, t)
    _run(net, until_s)
    return list(csv.DictReader(io.StringIO(buf.getvalue())))


def test_two_radios_keyed_up_together_are_both_logged_as_collided():
    rows = _log([("A", _heartbeat(1), 0.0), ("B", _heartbeat(2), 0.0)])
    assert [r["radio"] for r in rows] == ["A", "B"] or [r["radio"] for r in rows] == ["B", "A"]
    assert [r["collided"] for r in rows] == ["1", "1"]
    assert {r["frames"] for r in rows} == {"HEARTBEAT"}
    assert all(float(r["end_s"]) > float(r["start_s"]) and int(r["bytes"]) == 21 for r in rows)
    s = summarise(rows)
    assert s["transmissions"] == 2 and s["collided"] == 2
    assert s["collided_by_frame"] == {"HEARTBEAT": 2}
    assert sum(s["overlapping_pairs"].values()) == 1  # one overlap, counted from the earlier


def test_a_radio_that_hears_the_other_waits_and_nothing_collides():
    """Carrier sense: B writes 50 ms after A keyed up, hears it and backs off."""
    pos = _frame(mavlink.MAVLink_global_position_int_message(0, 1, 2, 3, 4, 0, 0, 0, 0), 1)
    rows = _log([("A", pos + _heartbeat(1), 0.0), ("B", _heartbeat(2), 0.05)])
    assert [r["collided"] for r in rows] == ["0", "0"]
    assert rows[0]["frames"] == "GLOBAL_POSITION_INT+HEARTBEAT" and rows[1]["radio"] == "B"
    assert float(rows[1]["start_s"]) >= float(rows[0]["end_s"])
    assert summarise(rows)["collided"] == 0


def test_the_header_names_every_column():
    buf = io.StringIO()
    AirLog(["gcs"], buf)
    assert buf.getvalue().strip().split(",") == list(COLUMNS)


def test_link_emu_writes_the_air_log_of_what_it_relayed(tmp_path):
    """link-emu --air-log over UDP: two heartbeats sent to the vehicles' endpoints at once,
    logged with their sender and collision."""
    air = tmp_path / "air.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli.link_emu", "--port-base", "0", "--json", "--duration", "2"]
        + ["--names", "A,B", "--air-log", str(air)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        eps = json.loads(proc.stdout.readline())["endpoints"]
        socks = []
        for name, sysid in (("A", 1), ("B", 2)):
            host, port = eps[name].rsplit(":", 2)[-2:]
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append((s, (host, int(port)), sysid))
        for s, addr, sysid in socks:
            s.sendto(_heartbeat(sysid), addr)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
        for s, _, _ in socks:
            s.close()
    assert proc.returncode == 0, err
    with air.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert sorted(r["radio"] for r in rows) == ["A", "B"] and {r["frames"] for r in rows} == {"HEARTBEAT"}
    final = json.loads(out.splitlines()[-1])["final"]
    assert sum(r["collided"] == "1" for r in rows) == final["channel"]["collided_transmissions"]
