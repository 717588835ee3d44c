"""Radio outages and a modem without a CRC (link/radio/channel.py, as a fleet's ``[[fault]]`` scripts them): an outage
loses every packet that touches its window at every receiver; without a radio CRC a packet with
bit errors is delivered with exactly the drawn bits flipped; with one it is dropped."""

from __future__ import annotations

import numpy as np
import pytest

from link.radio import RadioParams
from link.radio.channel import OK, Channel, Transmission
from link.radio.network import RadioNetwork

P = RadioParams(radio_status=False)


def tx(src, start_s, end_s, payload=b"\x55" * 40, params=P):
    return Transmission(src, params.channel, start_s, end_s, end_s + params.turnaround_s, payload)


@pytest.mark.parametrize(
    "start,end,lost",
    [
        (9.5, 9.9, False),  # ends before the window
        (9.5, 10.0, False),  # ends as it starts
        (9.5, 10.01, True),  # its tail is in it
        (12.0, 12.2, True),  # inside
        (14.99, 15.3, True),  # its head is in it
        (15.0, 15.2, False),  # starts as it ends
    ],
)
def test_an_outage_loses_what_touches_its_window_at_every_receiver(start, end, lost):
    ch = Channel([P] * 3, np.random.default_rng(0), hub=None, outages=((10.0, 15.0),))
    t = tx(0, start, end)
    ch.start(t)
    fates = {dst: outcome for dst, outcome, *_ in ch.finish(t)}
    assert fates == ({1: "outage", 2: "outage"} if lost else {1: OK, 2: OK})


def test_the_network_counts_outage_drops_and_still_hands_the_host_its_radio_status():
    net = RadioNetwork(["gcs", "A"], RadioParams(), rng=np.random.default_rng(1), outages=((0.0, 100.0),))
    from link import wire

    c = wire.WireCodec(255, 190)
    hb = c.pack(c.mav.heartbeat_encode(6, 8, 0, 0, 4))
    net.receive("gcs", hb, 0.0)
    out = []
    t = 0.0
    while (t := net.next_event_s()) < 5.0:
        out += net.poll(t)
    st = net.stats()["radios"]
    assert st["A"]["drops"]["outage"] == 1 and st["A"]["packets_received"] == 0
    # the ground modem's RADIO_STATUS never goes on air: its host gets it in an outage too
    assert [name for name, _data in out] == ["gcs"]
    msgs = wire.WireCodec(0, 0).parse(out[0][1])
    assert [m.get_type() for m in msgs] == ["RADIO_STATUS"]


def test_without_a_radio_crc_bit_errors_are_delivered_flipped():
    p = RadioParams(radio_status=False, ber=2e-3, crc_bytes=0)
    ch = Channel([p] * 2, np.random.default_rng(7), hub=None)
    payload = bytes(range(256)) * 2
    flips = []
    for k in range(200):
        t = tx(0, k, k + 0.5, payload, p)
        ch.start(t)
        ((_dst, outcome, _info, data),) = ch.finish(t)
        if outcome == "corrupted":
            assert data != payload and len(data) == len(payload)
            flips.append(sum(bin(a ^ b).count("1") for a, b in zip(data, payload)))
        else:
            assert outcome in (OK, "bit_errors") and data is None  # sync/header errors: not found
    bits = 8 * len(payload)
    assert len(flips) > 150
    assert abs(np.mean(flips) / bits - 2e-3) < 0.5e-3  # the drawn rate


def test_with_a_radio_crc_bit_errors_lose_the_packet():
    p = RadioParams(radio_status=False, ber=2e-3)
    ch = Channel([p] * 2, np.random.default_rng(7), hub=None)
    outcomes = set()
    for k in range(50):
        t = tx(0, k, k + 0.5, bytes(512), p)
        ch.start(t)
        ((_dst, outcome, _info, data),) = ch.finish(t)
        outcomes.add(outcome)
        assert data is None
    assert outcomes <= {OK, "bit_errors"} and "bit_errors" in outcomes


def _flip_rate(params, payload, ber, packets, seed=11):
    ch = Channel([params] * 2, np.random.default_rng(seed), hub=None)
    flipped = lost = 0
    for k in range(packets):
        t = tx(0, k, k + 0.5, payload, params)
        ch.start(t)
        ((_dst, outcome, _info, data),) = ch.finish(t)
        if outcome == "bit_errors":
            lost += 1
        elif outcome == "corrupted":
            flipped += sum(bin(a ^ b).count("1") for a, b in zip(data, payload))
        else:
            assert outcome == OK and data is None  # delivered intact: tx.payload itself
    return flipped / (8 * len(payload) * packets), lost / packets


def test_each_payload_bit_is_flipped_once_at_the_bit_error_rate():
    # no sync word or header to lose: every packet arrives; 64 bits at 0.2: distinct bits drawn,
    # so the flipped fraction is the rate (a bit drawn twice would flip back)
    p = RadioParams(radio_status=False, ber=0.2, crc_bytes=0, sync_bytes=0, header_bytes=0)
    rate, lost = _flip_rate(p, bytes(8), 0.2, 3000)
    assert lost == 0 and abs(rate - 0.2) < 0.006


def test_a_sync_or_header_bit_error_loses_the_packet_at_its_rate():
    p = RadioParams(radio_status=False, ber=0.01, crc_bytes=0)
    _rate, lost = _flip_rate(p, bytes(16), 0.01, 6000)
    expected = 1.0 - (1.0 - 0.01) ** (8 * (p.sync_bytes + p.header_bytes))
    assert abs(lost - expected) < 0.02


def test_without_a_crc_an_unflipped_packet_is_delivered_as_sent():
    p = RadioParams(radio_status=False, ber=1e-12, crc_bytes=0)
    ch = Channel([p] * 2, np.random.default_rng(1), hub=None)
    t = tx(0, 0.0, 0.5, b"abc", p)
    ch.start(t)
    assert ch.finish(t)[0][1:] == (OK, ch.link(0, 1), None)
