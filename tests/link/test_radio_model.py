"""The MU-2-429 channel model on a virtual clock (lockstep): measured against the analytic model.

The radio model's contract in lockstep: per-frame latency matches the analytic model exactly (to the
clock resolution), saturation throughput within 1 %, overload fills the queue and is counted
with bounded memory, integrity at zero BER, losses at the configured BER within statistical
bounds; plus the CSMA, half-duplex, channel, FEC, link-budget and RADIO_STATUS behaviour.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from link.radio import TRANSITIONS, RadioNetwork, RadioParams, RadioState, RadioStateError, analytic, framing
from tests.link.radio_taps import tap_air

RES = 1e-9  # the model clock's resolution (modem.TIME_EPS_S)


def net_of(names=("gcs", "A"), seed=1, hub="gcs", **params):
    return RadioNetwork(list(names), RadioParams(**params), rng=np.random.default_rng(seed), hub=hub)


# ------------------------------------------------------------------ latency, exact
@pytest.mark.parametrize(
    "params",
    [
        {},
        {"uart_baud": 57600},
        {"fec": True},
        {"air_bps": 9600.0, "flush_gap_s": 0.02},
        {"preamble_bytes": 10, "turnaround_s": 0.01, "carrier_sense_s": 0.02},
    ],
)
@pytest.mark.parametrize("kind", ["hb1", "sat2", "gpi2", "gpi1"])
def test_isolated_frame_latency_matches_analytic_exactly(frames, params, kind, lockstep):
    frame = {
        "hb1": frames.heartbeat(1),
        "sat2": frames.set_attitude_target(2),
        "gpi2": frames.global_position_int(2),
        "gpi1": frames.global_position_int(1),
    }[kind]
    p = RadioParams(radio_status=False, **params)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    t0 = 3.25
    got, chunks = lockstep(net, [(t0, "gcs", frame)], until_s=10.0)
    assert bytes(got["A"]) == frame
    expected = analytic.isolated_frame_latency_s(len(frame), p)
    # the last byte appears exactly at t0 + expected, and the model's own measure agrees
    assert abs(chunks[-1][0] - (t0 + expected)) <= RES
    name = framing.message_name(framing.scan(frame)[0].msgid)
    lat = net.stats()["radios"]["A"]["latency"][name]
    assert lat["count"] == 1 and abs(lat["max_s"] - expected) <= RES


def test_polling_more_often_changes_nothing(frames, lockstep):
    """Results depend on event times only, not on when the runner polls."""
    writes = [(0.01 * k, "gcs" if k % 3 else "A", frames.set_attitude_target(i=k)) for k in range(60)]
    a = net_of(seed=5)
    b = net_of(seed=5)
    got_a, _ = lockstep(a, writes, until_s=8.0)
    got_b, _ = lockstep(b, writes, until_s=8.0, poll_every_s=0.0007)
    assert got_a == got_b
    assert a.stats()["radios"] == b.stats()["radios"]


def test_same_seed_same_run_other_seed_other_backoffs(frames, lockstep):
    writes = [(0.0, n, frames.global_position_int(i=k)) for k in range(10) for n in ("gcs", "A", "B")]
    runs = []
    for seed in (3, 3, 4):
        net = net_of(("gcs", "A", "B"), seed=seed, hub=None)
        lockstep(net, [(w[0] + 0.05 * i, w[1], w[2]) for i, w in enumerate(writes)], until_s=20.0)
        runs.append(net.stats())
    assert runs[0] == runs[1]
    assert runs[0]["radios"] != runs[2]["radios"]


# ------------------------------------------------------------------ throughput
@pytest.mark.parametrize("params", [{}, {"fec": True}, {"air_bps": 9600.0, "uart_baud": 38400}])
def test_saturation_throughput_within_one_percent(frames, params):
    """A sender that always has data: payload bytes/s at the receiver vs the analytic cycle."""
    p = RadioParams(radio_status=False, **params)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    frame = frames.set_attitude_target()  # 51 B: five fill a 255 B packet exactly
    t, delivered, warmup, until = 0.0, 0, 5.0, 305.0
    while t < until:
        while net.host_room("gcs") >= len(frame):
            net.receive("gcs", frame, t)
        t = min(net.next_event_s(), until)
        for _name, data in net.poll(t):
            if t > warmup:
                delivered += len(data)
    measured = delivered / (until - warmup)
    model = analytic.saturation_throughput_Bps(p, 5 * len(frame))
    assert measured == pytest.approx(model, rel=0.01)
    assert net.stats()["radios"]["gcs"]["cts_deasserts"] > 0


def test_packets_carry_whole_frames_up_to_255_bytes(frames, lockstep):
    net = net_of()
    air = tap_air(net)
    mixed = [
        frames.set_attitude_target(i=k) + frames.global_position_int(i=k) + frames.heartbeat(1)
        for k in range(36)
    ]  # 3888 B: fits the host queue
    lockstep(net, [(0.0, "gcs", b"".join(mixed))], until_s=60.0)
    assert air and all(len(tx.payload) <= 255 for tx in air)
    for tx in air:
        units = framing.scan(tx.payload)
        assert all(u.kind == "frame" for u in units)  # no frame cut at a packet edge
    assert b"".join(tx.payload for tx in air) == b"".join(mixed)
    assert net.stats()["radios"]["gcs"]["drops"]["host_overflow"] == 0


def test_frame_longer_than_a_packet_is_split_and_reassembled(frames, lockstep):
    big = frames.big_signed()
    assert len(big) > 255
    net = net_of()
    air = tap_air(net)
    got, _ = lockstep(net, [(0.0, "gcs", big)], until_s=10.0)
    assert bytes(got["A"]) == big
    assert [len(tx.payload) for tx in air] == [255, len(big) - 255]
    lat = net.stats()["radios"]["A"]["latency"]["FILE_TRANSFER_PROTOCOL"]
    assert lat["count"] == 1


def test_incomplete_frame_waits_for_partial_flush(frames, lockstep):
    hb = frames.heartbeat()
    p = RadioParams(radio_status=False)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    air = tap_air(net)
    lockstep(net, [(0.0, "gcs", hb[:10])], until_s=5.0)
    assert len(air) == 1 and air[0].payload == hb[:10]
    # sent raw only after the partial-flush silence, not the short flush gap
    assert air[0].start_s == pytest.approx(
        10 * p.uart_byte_s + p.partial_flush_s + p.carrier_sense_s, abs=RES
    )


# ------------------------------------------------------------------ overload
def test_overload_with_rtscts_holds_the_host_and_stays_bounded(frames):
    p = RadioParams()
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    frame = frames.global_position_int()
    t = 0.0
    depths = []
    for _step in range(2000):  # a writer that ignores host_room: offers ~20x the air rate
        net.receive("gcs", frame * 3, t)
        t += 0.01
        net.poll(t)
        depths.append(net.modem("gcs").queue_bytes())
    st = net.stats()["radios"]["gcs"]
    assert st["cts_deasserts"] > 0 and st["drops"]["host_overflow"] > 0
    assert st["drops"]["overflow"] == 0  # the modem itself never overflows under RTS/CTS
    assert max(depths) <= p.host_queue_bytes + p.modem_buffer_bytes
    m = net.modem("gcs")
    # every offered byte is accounted for: accepted by the modem, still queued in the host, or dropped
    assert st["bytes_offered"] == st["bytes_accepted"] + st["drops"]["host_overflow"] + len(m.host_in.backlog)
    assert len(net.modem("A").host_out.chunks) <= 4  # receiver side drains: no unbounded list


def test_overload_without_rtscts_drops_in_the_modem(frames):
    p = RadioParams(rtscts=False)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    frame = frames.global_position_int()
    t = 0.0
    for _ in range(1000):
        while net.host_room("gcs") >= len(frame):
            net.receive("gcs", frame, t)
        t += 0.01
        net.poll(t)
    st = net.stats()["radios"]["gcs"]
    m = net.modem("gcs")
    assert st["drops"]["overflow"] > 0 and st["cts_deasserts"] == 0
    assert len(m.host_in.buf) <= p.modem_buffer_bytes
    # every offered byte is accounted for: on air, queued, or dropped
    assert (
        st["bytes_offered"]
        == st["bytes_sent"] + m.queue_bytes() + st["drops"]["overflow"] + st["drops"]["host_overflow"]
    )


def test_receiver_output_buffer_overflow_is_counted(frames, lockstep):
    """A fast air rate into a slow host UART: the modem's air->host buffer overflows."""
    fast = RadioParams(air_bps=64000.0, uart_baud=115200, radio_status=False)
    params = {"gcs": fast, "A": fast.replace(uart_baud=9600)}  # per-radio parameters
    net = RadioNetwork(["gcs", "A"], params, rng=np.random.default_rng(0))
    lockstep(net, [(0.0, "gcs", frames.set_attitude_target() * 80)], until_s=20.0)
    assert net.stats()["radios"]["A"]["drops"]["rx_overflow"] > 0


def test_small_buffer_full_of_an_incomplete_frame_does_not_deadlock(frames):
    """Regression: a buffer that fills (CTS off) before a long frame completes must still send."""
    big = frames.big_signed()  # 279 B, longer than the CTS-off level below
    p = RadioParams(modem_buffer_bytes=300, cts_off_free_bytes=17, cts_on_free_bytes=34, radio_status=False)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    t = 0.0
    got = bytearray()
    data = big * 4
    i = 0
    while t < 30.0 and len(got) < len(data):
        room = net.host_room("gcs")
        if room and i < len(data):
            net.receive("gcs", data[i : i + room], t)
            i += room
        t = min(net.next_event_s(), t + 0.05)
        for _, chunk in net.poll(t):
            got += chunk
    assert bytes(got) == data


# ------------------------------------------------------------------ integrity
@pytest.mark.parametrize("frame_aware", [True, False])
def test_random_bytes_arrive_intact_and_in_order_at_zero_ber(frame_aware):
    data = np.random.default_rng(7).integers(0, 256, 60_000, dtype=np.uint8).tobytes()
    p = RadioParams(air_bps=64000.0, uart_baud=115200, frame_aware=frame_aware)
    net = RadioNetwork(["a", "b"], p, rng=np.random.default_rng(0), hub=None)
    t, i = 0.0, 0
    got = bytearray()
    while len(got) < len(data) and t < 60:
        room = net.host_room("a")
        if room and i < len(data):
            net.receive("a", data[i : i + room], t)
            i += room
        t = min(net.next_event_s(), t + 0.01)
        for name, chunk in net.poll(t):
            assert name == "b"
            got += chunk
    assert bytes(got) == data
    assert net.modem("a").spin_guards == 0 and net.modem("b").spin_guards == 0


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize("fec", [False, True])
def test_bit_error_losses_match_the_analytic_packet_error_rate(frames, fec, lockstep):
    ber = 2e-3
    p = RadioParams(ber=ber, fec=fec, radio_status=False)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(11))
    frame = frames.global_position_int()
    n = 600
    lockstep(net, [(0.2 * k, "A", frame) for k in range(n)], until_s=0.2 * n + 2)
    st = net.stats()["radios"]["gcs"]
    q = analytic.packet_success_prob(len(frame), ber, p)
    sigma = math.sqrt(n * q * (1 - q))
    assert abs(st["packets_received"] - n * q) <= 4 * sigma
    assert st["packets_received"] + st["drops"]["bit_errors"] == n
    if fec:
        assert st["fec_fixed"] > 0


def test_two_radios_keying_up_together_collide_and_both_packets_are_lost(frames, lockstep):
    net = net_of(("gcs", "A", "B"), hub=None)
    f = frames.global_position_int()
    got, _ = lockstep(net, [(0.0, "A", f), (0.0, "B", f)], until_s=0.5)
    st = net.stats()
    assert st["radios"]["gcs"]["drops"]["collision"] == 2
    assert st["channel"]["collided_transmissions"] == 2
    assert not got["gcs"]


def test_carrier_sense_defers_a_later_radio_instead_of_colliding(frames, lockstep):
    p = RadioParams(radio_status=False)
    net = RadioNetwork(["gcs", "A", "B"], p, rng=np.random.default_rng(2), hub=None)
    f = frames.global_position_int()
    lag = p.sense_delay_s + 0.001  # B becomes ready after A's carrier is detectable
    got, _ = lockstep(net, [(0.0, "A", f), (lag, "B", f)], until_s=3.0)
    st = net.stats()["radios"]
    assert st["B"]["busy_senses"] >= 1 and st["gcs"]["drops"]["collision"] == 0
    assert bytes(got["gcs"]) == f + f


def test_within_the_sensing_delay_radios_collide(frames, lockstep):
    p = RadioParams(radio_status=False)
    net = RadioNetwork(["gcs", "A", "B"], p, rng=np.random.default_rng(2), hub=None)
    f = frames.global_position_int()
    lag = p.sense_delay_s / 2
    lockstep(net, [(0.0, "A", f), (lag, "B", f)], until_s=3.0)
    assert net.stats()["radios"]["gcs"]["drops"]["collision"] == 2


def test_half_duplex_a_transmitting_radio_misses_what_it_is_sent(frames, lockstep):
    """A's carrier is undetectable for sense_delay_s; gcs keys up then and misses A's packet."""
    p = RadioParams(radio_status=False)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    f = frames.global_position_int()
    lockstep(net, [(0.0, "A", f), (0.001, "gcs", f)], until_s=3.0)
    st = net.stats()["radios"]
    assert st["gcs"]["drops"]["half_duplex"] == 1 and st["A"]["drops"]["half_duplex"] == 1


def test_radios_on_other_channels_neither_hear_nor_collide(frames, lockstep):
    params = {
        "gcs": RadioParams(channel=5),
        "A": RadioParams(channel=5),
        "B": RadioParams(channel=6),
        "C": RadioParams(channel=6),
    }
    net = RadioNetwork(["gcs", "A", "B", "C"], params, rng=np.random.default_rng(0), hub=None)
    f = frames.global_position_int()
    got, _ = lockstep(net, [(0.0, "A", f), (0.0, "C", f)], until_s=2.0)
    assert bytes(got["gcs"]) == f and bytes(got["B"]) == f  # same instant, different channels
    assert not got["C"] and not got["A"]
    assert RadioParams(channel=39).frequency_hz == pytest.approx(429.7375e6)


def test_star_topology_vehicles_hear_only_the_ground(frames, lockstep):
    f = frames.global_position_int()
    star = net_of(("gcs", "A", "B"))
    got, _ = lockstep(star, [(0.0, "A", f)], until_s=2.0)
    assert bytes(got["gcs"]) == f and not got["B"]
    mesh = net_of(("gcs", "A", "B"), hub=None)
    got, _ = lockstep(mesh, [(0.0, "A", f)], until_s=2.0)
    assert bytes(got["gcs"]) == f and bytes(got["B"]) == f


def test_link_budget_range_and_packet_error_rate(frames, lockstep):
    p = RadioParams(link_budget=True, radio_status=False)
    net = RadioNetwork(["gcs", "near", "far"], p, rng=np.random.default_rng(0), hub=None)
    net.set_position("gcs", [0, 0, 0])
    net.set_position("near", [500, 0, -100])
    net.set_position("far", [2.0e6, 0, 0])  # 2000 km: far below sensitivity
    f = frames.global_position_int()
    got, _ = lockstep(net, [(0.0, "gcs", f)], until_s=2.0)
    assert bytes(got["near"]) == f and not got["far"]
    assert net.stats()["radios"]["far"]["drops"]["out_of_range"] == 1
    # the waterfall: BER rises as the margin falls, 0.5 far below sensitivity
    d = [1e3, 3e4, 6e4, 1e5]
    bers = [analytic.ber_from_rx_power(analytic.rx_power_dbm(x, p), p) for x in d]
    assert bers == sorted(bers) and bers[0] < 1e-12
    at_sens = analytic.ber_from_rx_power(p.sensitivity_dbm, p)
    assert at_sens == pytest.approx(p.ber_at_sensitivity)


# ------------------------------------------------------------------ RADIO_STATUS
@pytest.mark.parametrize("version", [1, 2])
def test_radio_status_is_injected_after_a_host_heartbeat(frames, version, lockstep):
    net = net_of(("gcs", "A"))
    hb = frames.heartbeat(version)
    got, _ = lockstep(net, [(0.0, "A", frames.global_position_int()), (1.0, "gcs", hb)], until_s=3.0)
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    msgs = parser.parse_buffer(bytes(got["gcs"])) or []
    status = [m for m in msgs if m.get_type() == "RADIO_STATUS"]
    assert len(status) == 1
    s = status[0]
    assert (s.get_srcSystem(), s.get_srcComponent()) == (51, 68)
    assert s.get_msgbuf()[0] == (0xFE if version == 1 else 0xFD)
    assert 0 <= s.txbuf <= 100 and s.rssi > 0 and s.rxerrors == 0
    assert hb in bytes(got["A"])  # the heartbeat itself goes on
    on_air = [m.get_type() for m in mavlink2.MAVLink(None).parse_buffer(bytes(got["A"])) or []]
    assert "RADIO_STATUS" not in on_air  # the status frame never goes on air
    assert net.stats()["radios"]["gcs"]["bytes_injected"] == len(s.get_msgbuf())


def test_radio_status_txbuf_falls_as_the_buffer_fills(frames, lockstep):
    net = net_of(("gcs", "A"))
    writes = [(0.0, "gcs", frames.heartbeat() + frames.set_attitude_target() * 16 + frames.heartbeat())]
    got, _ = lockstep(net, writes, until_s=8.0)
    parser = mavlink2.MAVLink(None)
    msgs = [m for m in parser.parse_buffer(bytes(got["gcs"])) or [] if m.get_type() == "RADIO_STATUS"]
    assert len(msgs) == 2 and msgs[0].txbuf < 100


# ------------------------------------------------------------------ state machine
def test_state_machine_is_a_table_and_illegal_transitions_raise():
    assert TRANSITIONS[(RadioState.IDLE, "data_ready")] is RadioState.CS
    assert TRANSITIONS[(RadioState.CS, "busy")] is RadioState.BACKOFF
    assert TRANSITIONS[(RadioState.TX, "sent")] is RadioState.TURNAROUND
    m = net_of().modem("A")
    with pytest.raises(RadioStateError, match="no transition from IDLE on 'sent'"):
        m._go("sent", 0.0)


def test_arib_transmit_time_limit_pauses_the_sender(frames, lockstep):
    p = RadioParams(tx_limit_s=3.0, tx_pause_s=2.0, radio_status=False)
    net = RadioNetwork(["gcs", "A"], p, rng=np.random.default_rng(0))
    air = tap_air(net)
    lockstep(net, [(0.0, "gcs", frames.set_attitude_target() * 60)], until_s=20.0)
    assert net.stats()["radios"]["gcs"]["holds"] >= 1
    bursts, start, last_end = [], air[0].start_s, air[0].end_s
    for tx in air[1:]:
        if tx.start_s - last_end >= p.tx_pause_s - 1e-9:
            bursts.append(last_end - start)
            start = tx.start_s
        last_end = tx.end_s
    bursts.append(last_end - start)
    assert len(bursts) >= 2 and max(bursts) <= p.tx_limit_s + 1e-9


def test_idle_link_has_no_next_event_and_time_never_runs_back(frames):
    net = net_of()
    assert net.next_event_s() == math.inf
    net.receive("gcs", frames.heartbeat(), 1.0)
    assert 1.0 <= net.next_event_s() < math.inf
    net.poll(2.0)
    net.poll(1.5)
    assert net.clock_regressions == 1 and net.now_s == 2.0


def test_bad_configuration_names_the_parameter():
    with pytest.raises(ValueError, match="RadioParams.channel"):
        RadioParams(channel=40)
    with pytest.raises(ValueError, match="RadioParams.ber"):
        RadioParams(ber=0.7)
    with pytest.raises(ValueError, match="RadioParams.packet_max_bytes"):
        RadioParams(packet_max_bytes=300)
    with pytest.raises(ValueError, match="hub 'X'"):
        RadioNetwork(["gcs"], rng=np.random.default_rng(0), hub="X")
    with pytest.raises(KeyError, match="unknown radio 'Z'"):
        net_of().receive("Z", b"x", 0.0)
