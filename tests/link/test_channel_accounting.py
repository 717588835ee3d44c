"""The shared medium's bookkeeping and edges (link/radio/channel.py): the busy time is the union
of carrier-on intervals, the overlap rules hold at their exact boundaries, a moved radio's
links are recomputed, and bit errors lose packets at the rate ``analytic.packet_success_prob``
gives, with and without FEC (written for the mutation run, docs/mutation.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from link.radio import RadioParams, analytic
from link.radio.channel import OK, Channel, Transmission

P = RadioParams(radio_status=False)


def tx(src, start_s, end_s, params=P, payload=b"x" * 40, channel=None):
    return Transmission(
        src,
        params.channel if channel is None else channel,
        start_s,
        end_s,
        end_s + params.turnaround_s,
        payload,
    )


def fates(ch, t):
    return {dst: outcome for dst, outcome, *_ in ch.finish(t)}


def test_busy_time_is_the_union_of_carriers_and_every_start_is_counted():
    ch = Channel([P] * 3, np.random.default_rng(0), hub=None)
    a = tx(0, 0.0, 0.25)
    b = tx(1, 0.125, 0.375)  # overlaps a: only its last 0.125 s is new busy time
    c = tx(2, 0.1875, 0.3125)  # inside a and b: adds nothing
    for t in (a, b, c):
        ch.start(t)
    assert ch.collided == 0  # counted at finish
    for t in (a, c, b):
        ch.finish(t)
    assert ch.collided == 3
    d = tx(0, 10.0, 10.5)  # alone
    ch.start(d)
    ch.finish(d)
    assert ch.transmissions == 4 and ch.collided == 3
    assert ch.busy_time_s == 0.375 + 0.5  # exact in binary


def test_carrier_sense_edges():
    """Busy over [t0, t1] if an audible carrier was on in that window and had started at least
    sense_delay_s before t1: a carrier that ended at t0 is not heard, one exactly sense_delay_s
    old at t1 is."""
    ch = Channel([P] * 2, np.random.default_rng(0), hub=None)
    ch.start(tx(0, 0.0, 0.5))
    assert not ch.busy(1, 0.5, 0.6)  # ended as the window opened
    assert ch.busy(1, 0.25, 0.3)
    assert ch.busy(1, 0.0, P.sense_delay_s)  # exactly old enough
    assert not ch.busy(1, 0.0, P.sense_delay_s / 2)  # too young to be seen
    assert not ch.busy(0, 0.0, 0.3)  # a radio does not sense its own carrier


def test_packets_that_only_touch_do_not_interfere():
    """A packet that starts exactly when another's sender finished turning around, or whose
    carrier ends exactly when another radio keys up, neither collides nor costs a half-duplex
    loss."""
    ch = Channel([P] * 3, np.random.default_rng(0), hub=None)
    first = tx(2, 0.0, 0.25)  # radio 2: carrier off at 0.25, deaf until 0.252
    ch.start(first)
    assert fates(ch, first) == {0: OK, 1: OK}
    second = tx(0, first.deaf_end_s, first.deaf_end_s + 0.25)  # radio 0 starts as 2 can listen again
    ch.start(second)
    third = tx(2, second.end_s, second.end_s + 0.25)  # radio 2 keys up as second's carrier ends
    ch.start(third)
    assert fates(ch, second) == {1: OK, 2: OK}
    assert ch.collided == 0


def test_a_carrier_that_ended_before_the_packet_does_not_collide_during_its_turnaround():
    """Radio 1 stops transmitting exactly as radio 0 starts, and is deaf for the turnaround:
    radio 1 misses 0's packet (half duplex), radio 2 hears it, and nothing collided."""
    ch = Channel([P] * 3, np.random.default_rng(0), hub=None)
    earlier = tx(1, 0.0, 0.25)
    packet = tx(0, 0.25, 0.5)
    ch.start(earlier)
    ch.start(packet)
    assert fates(ch, packet) == {1: "half_duplex", 2: OK}
    assert ch.collided == 0


def test_other_channel_indices_neither_collide_nor_count():
    p1 = RadioParams(radio_status=False, channel=1)
    ch = Channel([P, P, p1], np.random.default_rng(0), hub=None)
    a, b = tx(0, 0.0, 0.25), tx(2, 0.0, 0.25, params=p1)
    ch.start(a)
    ch.start(b)
    assert fates(ch, a) == {1: OK}  # radio 2 is on another channel: not listed
    assert fates(ch, b) == {}
    assert ch.collided == 0


def test_an_out_of_range_radio_is_reported_and_the_others_still_get_their_fate():
    p = RadioParams(radio_status=False, link_budget=True)
    ch = Channel([p] * 3, np.random.default_rng(0), hub=None)
    for i, pos in enumerate([(0.0, 0.0, 0.0), (2.0e6, 0.0, 0.0), (0.0, 100.0, 0.0)]):
        ch.set_position(i, pos)
    t = tx(0, 0.0, 0.25, params=p)
    ch.start(t)
    assert fates(ch, t) == {1: "out_of_range", 2: OK}


def test_a_moved_radio_is_heard_as_it_now_stands():
    p = RadioParams(radio_status=False, link_budget=True)
    ch = Channel([p] * 3, np.random.default_rng(0), hub=None)
    for i in range(3):
        ch.set_position(i, (0.0, 100.0 * i, 0.0))
    assert ch.link(0, 1).audible and ch.link(1, 2).audible and ch.link(0, 2).audible
    ch.set_position(1, [2.0e6, 0.0, 0.0])
    assert not ch.link(0, 1).audible and not ch.link(1, 0).audible and not ch.link(2, 1).audible
    assert ch.link(0, 2).audible  # the others' links are untouched
    assert ch.distance_m(0, 1) == pytest.approx(math.hypot(2.0e6, 0.0))


def test_an_unplaced_radio_is_at_the_nominal_range():
    p = RadioParams(radio_status=False, nominal_range_m=321.0)
    ch = Channel([p] * 2, np.random.default_rng(0), hub=None)
    assert ch.distance_m(0, 1) == 321.0
    ch.set_position(0, (0.0, 0.0, 0.0))  # one placed, the other not
    assert ch.distance_m(0, 1) == 321.0 and ch.distance_m(1, 0) == 321.0
    ch.set_position(1, (0.0, 30.0, 40.0))
    assert ch.distance_m(0, 1) == 50.0
    ch.set_position(1, None)  # forgotten again
    assert ch.positions[1] is None and ch.distance_m(0, 1) == 321.0


N_DRAWS = 20000


def loss_fractions(p: RadioParams, payload_bytes: int, seed: int) -> dict[str, float]:
    ch = Channel([p] * 2, np.random.default_rng(seed), hub=None)
    air = p.air_time_s(payload_bytes)
    counts: dict[str, int] = {}
    for k in range(N_DRAWS):
        t = tx(0, 10.0 * k, 10.0 * k + air, params=p, payload=b"\x00" * payload_bytes)
        ch.start(t)
        outcome = fates(ch, t)[1]
        counts[outcome] = counts.get(outcome, 0) + 1
    return {k: v / N_DRAWS for k, v in counts.items()}


def within(fraction, prob):
    return abs(fraction - prob) <= 4.0 * math.sqrt(prob * (1.0 - prob) / N_DRAWS)


@pytest.mark.parametrize("payload_bytes", [40, 120])
def test_bit_errors_lose_packets_at_the_analytic_rate_without_fec(payload_bytes):
    bits = 8 * (P.sync_bytes + P.header_bytes + payload_bytes + P.crc_bytes)
    ber = 1.0 - 0.5 ** (1.0 / bits)  # half the packets survive
    p = RadioParams(radio_status=False, ber=ber)
    f = loss_fractions(p, payload_bytes, seed=7)
    ok = analytic.packet_success_prob(payload_bytes, ber, p)
    assert ok == pytest.approx(0.5)
    assert set(f) == {OK, "bit_errors"}
    assert within(f[OK], ok), (f, ok)


@pytest.mark.parametrize("sync_bytes,payload_bytes,ber", [(2, 40, 0.011), (20, 10, 0.004)])
def test_fec_corrects_up_to_t_bytes_per_block_at_the_analytic_rate(sync_bytes, payload_bytes, ber):
    """With RS(255,247) a block survives up to (n - k) / 2 = 4 byte errors ("fixed" when it
    needed any), the sync word none; the fractions match ``analytic.packet_success_prob`` and
    the exact probability of no error at all."""
    p = RadioParams(radio_status=False, ber=ber, fec=True, sync_bytes=sync_bytes)
    f = loss_fractions(p, payload_bytes, seed=11)
    delivered = analytic.packet_success_prob(payload_bytes, ber, p)
    clean = (1.0 - ber) ** (8 * sync_bytes) * math.prod(
        (1.0 - (1.0 - (1.0 - ber) ** 8)) ** n for n in analytic.fec_blocks(payload_bytes, p)
    )
    assert 0.05 < delivered - clean and 0.05 < 1.0 - delivered  # all three outcomes are common
    assert set(f) == {OK, "fixed", "bit_errors"}
    assert within(f.get(OK, 0.0) + f.get("fixed", 0.0), delivered), (f, delivered)
    assert within(f.get(OK, 0.0), clean), (f, clean)


def test_the_latency_table_is_bounded_against_invented_message_ids():
    """Frames with invented message ids must not grow a radio's latency table without bound
    (found by the fuzz soak: ~11 000 entries after 1M inputs)."""
    from link.radio.metrics import LATENCY_NAMES_KEPT, RadioMetrics

    m = RadioMetrics()
    for k in range(10 * LATENCY_NAMES_KEPT):
        m.add_latency(f"MSG_{k}", 0.1)
    assert len(m.latency) == LATENCY_NAMES_KEPT + 1
    assert m.latency["OTHER"].summary()["count"] == 9 * LATENCY_NAMES_KEPT
