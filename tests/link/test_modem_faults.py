"""The modem's side of the faults (link/radio/modem.py): without a radio CRC the corrupted
bytes reach the receiving host and are counted; RADIO_STATUS reports the buffer and the last
peer heard. Written for the mutation run (docs/mutation.md)."""

from __future__ import annotations

import numpy as np

from link import wire
from link.radio import RadioParams
from link.radio.network import RadioNetwork


def _run(net, until_s):
    out = []
    while (t := net.next_event_s()) <= until_s:
        out += net.poll(t)
    return out


def _hb(sysid: int) -> bytes:
    c = wire.WireCodec(sysid, 1)
    return c.pack(c.mav.heartbeat_encode(1, 3, 0, 0, 4))


def test_without_a_crc_the_receiving_host_gets_the_flipped_bytes_and_they_are_counted():
    p = RadioParams(radio_status=False, ber=3e-3, crc_bytes=0)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(4))
    sent, out = [], []
    for k in range(60):
        frame = _hb(1)
        sent.append(frame)
        net.receive("A", frame, k * 1.0)
        out += _run(net, k * 1.0 + 0.9)
    got = b"".join(d for name, d in out + _run(net, 100.0) if name == "gcs")
    st = net.stats()["radios"]["gcs"]
    delivered = st["packets_received"]
    assert st["corrupted_packets"] > 5 and delivered > st["corrupted_packets"]
    frames = wire.WireCodec(0, 0)
    ok = frames.parse(got)
    # what arrived whole is what was sent; the rest was refused by the MAVLink checksum
    assert all(bytes(m.get_msgbuf()) in sent for m in ok)
    assert frames.parser.counters["crc_errors"] + frames.parser.counters["garbage_bytes"] > 0


def test_radio_status_reports_the_free_buffer_and_the_last_peer():
    p = RadioParams()  # RADIO_STATUS after each HEARTBEAT its host writes, as its packet keys up
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(2))
    gcs = wire.WireCodec(255, 190)

    def ground_heartbeat(t: float) -> list:
        net.receive("gcs", gcs.pack(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4)), t)
        out = _run(net, t + 0.5)
        return [
            m
            for name, d in out
            if name == "gcs"
            for m in wire.WireCodec(0, 0).parse(d)
            if m.get_type() == "RADIO_STATUS"
        ]

    first = ground_heartbeat(0.0)  # no peer heard yet: remote fields 0; A hears this one
    assert len(first) == 1 and (first[0].remrssi, first[0].remnoise) == (0, 0) and first[0].txbuf == 100
    net.receive("A", _hb(1), 1.0)  # the ground hears A: A is its last peer
    _run(net, 1.5)
    remote, local = net.modem("A").avg_rssi, net.modem("gcs").avg_rssi  # at the next key-up
    assert remote > 0 and local > 0
    second = ground_heartbeat(2.0)
    assert len(second) == 1
    s2 = second[0]
    assert (s2.remrssi, s2.rssi) == (remote, local) and s2.remnoise > 0
    sizes = [len(bytes(m.get_msgbuf())) for m in (first[0], s2)]  # MAVLink 2 trims trailing zeros
    assert net.stats()["radios"]["gcs"]["bytes_injected"] == sum(sizes)  # counted, both of them
