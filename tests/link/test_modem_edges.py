"""Edges of one modem (link/radio/modem.py): exact byte accounting, UART byte timing, CTS
thresholds, flush-gap / partial-flush timing, packet splitting, backoff, turnaround and the
ARIB transmit-time limit, RADIO_STATUS fields. Written for the mutation run (docs/mutation.md).

Expected values are derived from the rules in the modem's docstring and the parameters, not
read back from the model. Most tests use "dyadic" parameters (``DY``): a UART byte time of
exactly 2**-10 s and air times, carrier sense, turnaround and gaps that are whole multiples of
it, so every model time is exact in binary floating point and boundaries (``>=`` against
``>``) are hit exactly rather than to within rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from link.radio import RadioNetwork, RadioParams, RadioState, analytic
from link.radio.channel import Channel, Transmission
from link.radio.modem import Modem
from tests.link.radio_taps import tap_air

BT = 2.0**-10  # UART byte time of DY: 10 bits at 10240 baud
DY = dict(
    air_bps=4096.0,
    uart_baud=10240,
    carrier_sense_s=8 * BT,
    sense_delay_s=2 * BT,
    turnaround_s=4 * BT,
    flush_gap_s=8 * BT,
    partial_flush_s=64 * BT,
    backoff_slot_s=8 * BT,
    radio_status=False,
)
EXACT = 1e-12


def dy(**changes) -> RadioParams:
    return RadioParams(**{**DY, **changes})


def air_s(p: RadioParams, n: int) -> float:
    """Carrier time of an n-byte packet without FEC, from the docstring's formula."""
    return 8.0 * (p.preamble_bytes + p.sync_bytes + p.header_bytes + n + p.crc_bytes) / p.air_bps


def net_of(params, names=("gcs", "A"), seed=0, hub="gcs", **kw) -> RadioNetwork:
    return RadioNetwork(list(names), params, rng=np.random.default_rng(seed), hub=hub, **kw)


def tap_listening(net):
    """Record every carrier-sense window: (radio index, start, end, found busy)."""
    seen = []
    busy = net.channel.busy

    def spy(dst, t0, t1):
        verdict = busy(dst, t0, t1)
        seen.append((dst, t0, t1, verdict))
        return verdict

    net.channel.busy = spy
    return seen


def run_until(net, t_end: float, writes=(), got=None) -> dict:
    """Drive ``net`` event by event up to ``t_end``; returns {radio: bytes its host got}
    (added to ``got`` when given)."""
    got = {n: bytearray() for n in net.names} if got is None else got
    writes = sorted(writes, key=lambda w: w[0])
    i = 0
    while True:
        t_w = writes[i][0] if i < len(writes) else math.inf
        t = min(t_w, net.next_event_s(), t_end)
        while i < len(writes) and writes[i][0] <= t:
            net.receive(writes[i][1], writes[i][2], writes[i][0])
            i += 1
        for name, data in net.poll(t):
            got[name] += data
        if t >= t_end:
            return got


def lone_modem(p: RadioParams | None = None) -> Modem:
    """A modem built by hand, as a user of the sans-IO class would: no network, no callback."""
    p = p or RadioParams(radio_status=False)
    rng = np.random.default_rng(0)
    return Modem(0, "rx", p, rng, Channel([p, p], rng, hub=None))


def _latency(net, radio, name):
    return net.stats()["radios"][radio]["latency"].get(name, {"count": 0})


# ------------------------------------------------------------------ construction, lone use
def test_a_new_modem_is_idle_empty_and_a_spurious_wake_up_changes_nothing():
    m = net_of(RadioParams()).modem("A")
    assert m.state is RadioState.IDLE and m.timer_s == math.inf and m.next_s == math.inf
    assert m.cts is True and m.queue_bytes() == 0 and m.host_room() == m.p.host_queue_bytes
    assert m.out_next_s() == math.inf and m.out_backlog(0.0) == 0
    assert m.poll_out(1.0) == b""
    m.fire(1.0)
    assert m.state is RadioState.IDLE and m.next_s == math.inf and m.spin_guards == 0
    assert m.poll_out(2.0) == b"" and m.metrics.packets_sent == 0


def test_a_modem_used_alone_delivers_received_bytes_at_the_uart_rate():
    """No network, no on_output callback: received packets still leave one byte time each,
    and one poll late enough returns both packets back to back."""
    rx = lone_modem()
    bt = rx.p.uart_byte_s
    rx.on_air_packet(Transmission(1, 0, 0.0, 0.1, 0.102, b"abcd"), "ok", -80.0, 0.1)
    rx.on_air_packet(Transmission(1, 0, 0.1, 0.2, 0.202, b"efg"), "ok", -80.0, 0.1)
    assert rx.out_backlog(0.1) == 7
    assert rx.poll_out(0.1 + 2.5 * bt) == b"ab"
    assert rx.poll_out(0.1 + 7.5 * bt) == b"cdefg"
    assert rx.metrics.bytes_delivered == 7 and rx.metrics.packets_received == 2
    rx.on_air_packet(Transmission(1, 0, 0.3, 0.4, 0.402, b"hi"), "ok", -80.0, 0.4)
    rx.on_air_packet(Transmission(1, 0, 0.4, 0.5, 0.502, b"jk"), "ok", -80.0, 0.4)
    assert rx.poll_out(1.0) == b"hijk"  # two chunks in one poll, nothing between them
    assert rx.out_backlog(1.0) == 0 and rx.poll_out(2.0) == b""


def test_rssi_is_a_running_eighth_average_from_zero_and_receive_outcomes_are_counted():
    rx = lone_modem()
    levels = (-80.0, -60.0, -100.0, -70.0)
    units = [analytic.rssi_sik_units(d) for d in levels]
    expect = 0
    for k, dbm in enumerate(levels):
        outcome = ("ok", "ok", "fixed", "fixed")[k]
        rx.on_air_packet(Transmission(1, 0, k, k + 0.1, k + 0.102, b"x"), outcome, dbm, k + 0.1)
        expect = (units[k] + 7 * expect) // 8
        assert rx.avg_rssi == expect
    rx.on_air_packet(Transmission(1, 0, 5, 5.1, 5.102, b"yz"), "corrupted", -80.0, 5.1, b"yZ")
    m = rx.metrics
    assert (m.fec_fixed, m.corrupted_packets, m.packets_received) == (2, 1, 5)
    assert rx.poll_out(10.0) == b"xxxxyZ"  # the corrupted payload is what reaches the host


def test_first_rssi_sample_is_averaged_against_zero():
    rx = lone_modem()
    rx.on_air_packet(Transmission(1, 0, 0.0, 0.1, 0.102, b"x"), "ok", -80.0, 0.1)
    assert rx.avg_rssi == analytic.rssi_sik_units(-80.0) // 8 == 11


# ------------------------------------------------------------------ host UART
def test_host_bytes_cross_the_uart_one_byte_time_each():
    p = dy()
    m = net_of(p).modem("gcs")
    m.host_write(bytes(100), 0.0)
    for t_bytes, crossed in ((0, 0), (1, 1), (2, 2), (2.5, 2), (10.5, 10)):
        m.advance_uart(t_bytes * BT)  # byte n completes exactly n byte times after the write
        assert m.metrics.bytes_accepted == crossed
        assert m.host_room() == p.host_queue_bytes - (100 - crossed)
    m.host_write(bytes(5), 10.5 * BT)  # more bytes mid-stream do not restart the byte clock
    m.advance_uart(11.25 * BT)
    assert m.metrics.bytes_accepted == 11
    m.advance_uart(57 * BT)
    assert m.metrics.bytes_accepted == 57 and m.queue_bytes() == 105
    m.advance_uart(1.0)
    assert m.metrics.bytes_accepted == 105 and m.host_room() == p.host_queue_bytes


def test_an_idle_uart_starts_its_byte_clock_at_the_write():
    m = net_of(dy()).modem("gcs")
    m.host_write(bytes(3), 0.0)
    m.advance_uart(1.0)
    m.host_write(bytes(4), 2.0)  # long after the last byte: first byte at write + 1 byte time
    m.advance_uart(2.0 + 0.75 * BT)
    assert m.metrics.bytes_accepted == 3
    m.advance_uart(2.0 + 3 * BT)
    assert m.metrics.bytes_accepted == 6


def test_the_uart_byte_clock_survives_a_key_up_between_bytes():
    """A packet cut while a byte is half way across the UART does not delay that byte."""
    p = dy(frame_aware=False, carrier_sense_s=8.5 * BT)
    net = net_of(p)
    air = tap_air(net)
    m = net.modem("gcs")
    run_until(net, 264.25 * BT, [(0.0, "gcs", bytes(300))])
    assert len(air) == 1 and air[0].start_s == 263.5 * BT and len(air[0].payload) == 255
    m.advance_uart(264.25 * BT)
    assert m.metrics.bytes_accepted == 264  # byte 264 completed at 264 byte times, as due


def test_rtscts_thresholds_and_the_byte_clock_after_cts_returns():
    """Buffer 100 B, CTS off at a fill of 100 - 4 = 96 B, on again at 100 - 52 = 48 B;
    48 B packets of 120 byte times on air. Host writes 300 B at t = 0. Worked by hand in
    byte times: key-ups at 56, 188, 320, 452, 584, 716 (48 B each) and 848 (12 B); CTS
    drops at 144, 236, 368, 500 and returns at each key-up from 188 to 584."""
    p = dy(
        frame_aware=False,
        post_tx_backoff=False,
        modem_buffer_bytes=100,
        cts_off_free_bytes=4,
        cts_on_free_bytes=52,
        packet_max_bytes=48,
    )
    assert air_s(p, 48) == 120 * BT
    net = net_of(p)
    air = tap_air(net)
    m = net.modem("gcs")
    data = bytes(range(256)) + bytes(44)
    got = run_until(net, 150 * BT, [(0.0, "gcs", data)])
    m.advance_uart(150 * BT)
    assert m.cts is False and m.metrics.bytes_accepted == 144  # 96 B buffered, 48 on air
    assert m.queue_bytes() == 300 - 48
    run_until(net, 188.5 * BT, got=got)
    m.advance_uart(188.5 * BT)
    assert m.cts is True and m.metrics.bytes_accepted == 144  # 48 B left: exactly cts_on_level
    m.advance_uart(190.5 * BT)
    assert m.metrics.bytes_accepted == 146  # the UART restarted one byte time after the key-up
    run_until(net, 5.0, got=got)
    assert [tx.start_s / BT for tx in air] == [56, 188, 320, 452, 584, 716, 848]
    assert [len(tx.payload) for tx in air] == [48] * 6 + [12]
    assert bytes(got["A"]) == data
    st = net.stats()["radios"]["gcs"]
    assert st["cts_deasserts"] == 4 and st["drops"]["overflow"] == 0


def test_a_full_buffer_of_an_incomplete_frame_keys_up_when_cts_drops(frames):
    """Buffer 300 B (CTS off at 283 B): 240 B of whole frames then a 279 B frame. The buffer
    fills mid-frame; "a full buffer holding CTS off: send now" -- at the byte that drops CTS."""
    p = RadioParams(modem_buffer_bytes=300, cts_off_free_bytes=17, cts_on_free_bytes=34, radio_status=False)
    small = b"".join(frames.global_position_int(i=k) for k in range(6))
    data = small + frames.big_signed()
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 5.0, [(0.0, "gcs", data)])
    bt = p.uart_byte_s
    assert air[0].start_s == pytest.approx(283 * bt + p.carrier_sense_s, abs=1e-9)
    assert air[0].payload == data[:255]  # the frames, then the incomplete frame's head raw
    assert bytes(got["A"]) == data
    assert net.modem("gcs").spin_guards == 0


def test_a_frame_longer_than_the_cts_off_level_gets_through(frames):
    """No whole frame can ever form: the buffer full of it goes raw (no deadlock)."""
    p = RadioParams(modem_buffer_bytes=289, cts_off_free_bytes=17, cts_on_free_bytes=34, radio_status=False)
    big = frames.big_signed()
    assert len(big) > p.cts_off_level
    net = net_of(p)
    got = run_until(net, 5.0, [(0.0, "gcs", big * 2)])
    assert bytes(got["A"]) == big * 2


# ------------------------------------------------------------------ packetiser timing
def test_frames_written_at_different_times_keep_their_own_write_times(frames):
    """Latency runs from each frame's own write, also when the writes queue up behind each
    other in the host UART and arrive in one packet."""
    p = RadioParams(radio_status=False)
    f1, f2, f3 = frames.set_attitude_target(), frames.global_position_int(), frames.heartbeat()
    net = net_of(p)
    got = run_until(net, 3.0, [(0.0, "gcs", f1), (0.001, "gcs", f2), (0.002, "gcs", f3)])
    assert bytes(got["A"]) == f1 + f2 + f3
    bt = p.uart_byte_s
    n = len(f1 + f2 + f3)  # the UART never idles: the last byte is in at n byte times
    end = n * bt + p.flush_gap_s + p.carrier_sense_s + air_s(p, n)
    for name, out_bytes, t_write in (
        ("SET_ATTITUDE_TARGET", len(f1), 0.0),
        ("GLOBAL_POSITION_INT", len(f1 + f2), 0.001),
        ("HEARTBEAT", n, 0.002),
    ):
        lat = _latency(net, "A", name)
        assert lat["count"] == 1
        assert lat["max_s"] == pytest.approx(end + out_bytes * bt - t_write, abs=1e-9)


@pytest.mark.parametrize("split", [2, 39])
def test_a_frame_written_in_two_pieces_waits_the_flush_gap_after_its_last_byte(frames, split):
    p = RadioParams(radio_status=False)
    g = frames.global_position_int()
    bt = p.uart_byte_s
    w = 0.04  # the head is in and its flush gap has passed, the partial flush has not
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 2.0, [(0.0, "gcs", g[:split]), (w, "gcs", g[split:])])
    assert [tx.payload for tx in air] == [g]
    t_last = w + (len(g) - split) * bt
    assert air[0].start_s == pytest.approx(t_last + p.flush_gap_s + p.carrier_sense_s, abs=1e-9)
    assert bytes(got["A"]) == g and net.modem("gcs").spin_guards == 0


def test_an_incomplete_frame_does_not_make_the_radio_listen_before_the_partial_flush(frames):
    p = RadioParams(radio_status=False)
    hb = frames.heartbeat()
    bt = p.uart_byte_s
    net = net_of(p)
    m = net.modem("gcs")
    listening = tap_listening(net)
    run_until(net, 10 * bt + p.flush_gap_s + p.carrier_sense_s / 2, [(0.0, "gcs", hb[:10])])
    assert m.state is RadioState.IDLE and not listening
    run_until(net, 10 * bt + p.partial_flush_s + p.carrier_sense_s / 2)
    assert m.state is RadioState.CS and len(listening) == 0
    run_until(net, 1.0)
    assert [(w[1], w[2]) for w in listening] == [
        pytest.approx(
            (10 * bt + p.partial_flush_s, 10 * bt + p.partial_flush_s + p.carrier_sense_s), abs=1e-9
        )
    ]
    assert m.spin_guards == 0


def test_a_whole_frame_goes_after_the_flush_gap_and_the_incomplete_one_after_it_later(frames):
    p = RadioParams(radio_status=False, post_tx_backoff=False)
    g, hb = frames.global_position_int(), frames.heartbeat()
    bt = p.uart_byte_s
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 2.0, [(0.0, "gcs", g + hb[:10])])
    assert [tx.payload for tx in air] == [g, hb[:10]]
    first = 50 * bt + p.flush_gap_s + p.carrier_sense_s
    assert air[0].start_s == pytest.approx(first, abs=1e-9)
    # the partial flush (50 byte times + 50 ms) is long past when the turnaround ends
    second = first + air_s(p, len(g)) + p.turnaround_s + p.carrier_sense_s
    assert 50 * bt + p.partial_flush_s < second
    assert air[1].start_s == pytest.approx(second, abs=1e-9)
    assert bytes(got["A"]) == g + hb[:10]


def test_bytes_arriving_while_listening_to_flush_a_partial_cancel_that_packet(frames):
    """The partial flush starts carrier sense; two more bytes of the frame arrive during it,
    so at the end of the window nothing may go (CS --empty--> IDLE), and the incomplete frame
    goes a full partial_flush_s after its new last byte."""
    p = RadioParams(radio_status=False)
    hb = frames.heartbeat()
    bt = p.uart_byte_s
    t_ready = 10 * bt + p.partial_flush_s
    w = t_ready + 0.001
    net = net_of(p)
    m = net.modem("gcs")
    air = tap_air(net)
    run_until(net, t_ready + p.carrier_sense_s + 1e-6, [(0.0, "gcs", hb[:10]), (w, "gcs", hb[10:12])])
    assert m.state is RadioState.IDLE and not air
    run_until(net, 2.0)
    assert [tx.payload for tx in air] == [hb[:12]]
    expect = w + 2 * bt + p.partial_flush_s + p.carrier_sense_s
    assert air[0].start_s == pytest.approx(expect, abs=1e-9)
    assert m.metrics.packets_sent == 1 and m.spin_guards == 0


@pytest.mark.parametrize("zero", ["carrier_sense_s", "flush_gap_s"])
def test_zero_timers_send_at_the_exact_instant(frames, zero):
    """carrier_sense_s = 0: an incomplete frame keys up exactly partial_flush_s after its last
    byte; flush_gap_s = 0: a whole frame listens from the instant its last byte is in."""
    changes = {zero: 0.0}
    if zero == "carrier_sense_s":
        changes["sense_delay_s"] = 0.0
    p = dy(**changes)
    hb, g = frames.heartbeat(), frames.global_position_int()
    data = hb[:10] if zero == "carrier_sense_s" else g
    net = net_of(p)
    air = tap_air(net)
    run_until(net, 2.0, [(0.0, "gcs", data)])
    wait = p.partial_flush_s if zero == "carrier_sense_s" else p.flush_gap_s
    assert [tx.payload for tx in air] == [data]
    assert air[0].start_s == len(data) * BT + wait + p.carrier_sense_s
    assert net.modem("gcs").spin_guards == 0


def test_a_partial_flush_shorter_than_the_flush_gap_does_not_hurry_whole_frames(frames):
    p = RadioParams(radio_status=False, partial_flush_s=0.002)
    g = frames.global_position_int()
    net = net_of(p)
    air = tap_air(net)
    run_until(net, 2.0, [(0.0, "gcs", g)])
    assert air[0].start_s == pytest.approx(
        len(g) * p.uart_byte_s + p.flush_gap_s + p.carrier_sense_s, abs=1e-9
    )
    assert net.modem("gcs").spin_guards == 0


def test_raw_mode_flushes_after_the_gap_without_spinning():
    p = dy(frame_aware=False)
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 2.0, [(0.0, "gcs", bytes(range(100)))])
    assert [len(tx.payload) for tx in air] == [100]
    assert air[0].start_s == 100 * BT + p.flush_gap_s + p.carrier_sense_s
    assert bytes(got["A"]) == bytes(range(100)) and net.modem("gcs").spin_guards == 0


def test_a_packets_worth_over_two_writes_keys_up_at_its_last_byte():
    """100 B, then 155 B written just before the flush gap would expire: the 255th byte makes
    a packet's worth, and the radio listens from that very byte."""
    p = dy(frame_aware=False)
    net = net_of(p)
    air = tap_air(net)
    w = 104 * BT
    got = run_until(net, 3.0, [(0.0, "gcs", bytes(100)), (w, "gcs", bytes(range(155)))])
    assert [len(tx.payload) for tx in air] == [255]
    assert air[0].start_s == w + 155 * BT + p.carrier_sense_s
    assert len(got["A"]) == 255 and net.modem("gcs").spin_guards == 0


def test_a_packets_worth_completed_mid_frame_keys_up_when_that_frame_ends(frames):
    """Seven 40 B frames: the 255th byte falls inside the seventh, so the packet's worth of
    whole frames exists when that frame ends (280 byte times); six frames fit in it."""
    p = RadioParams(radio_status=False)
    fs = [frames.global_position_int(i=k) for k in range(7)]
    net = net_of(p)
    air = tap_air(net)
    run_until(net, 3.0, [(0.0, "gcs", b"".join(fs))])
    assert air[0].start_s == pytest.approx(280 * p.uart_byte_s + p.carrier_sense_s, abs=1e-9)
    assert [tx.payload for tx in air] == [b"".join(fs[:6]), fs[6]]
    assert net.modem("gcs").spin_guards == 0


def test_junk_after_a_frame_fills_the_packet_to_its_last_byte(frames):
    p = RadioParams(radio_status=False, packet_max_bytes=41)
    g = frames.global_position_int()
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 2.0, [(0.0, "gcs", g + bytes(5))])
    assert [tx.payload for tx in air] == [g + bytes(1), bytes(4)]
    assert bytes(got["A"]) == g + bytes(5)


# ------------------------------------------------------------------ frames split over packets
def _fragment_times(p: RadioParams, frame_len: int, n: int):
    """Start times of the n fragments of one frame: it is a packet's worth as soon as it is
    in; back to back after that (no post-TX backoff)."""
    k0 = frame_len * p.uart_byte_s + p.carrier_sense_s
    cycle = p.carrier_sense_s + air_s(p, p.packet_max_bytes) + p.turnaround_s
    return [k0 + i * cycle for i in range(n)]


def test_a_frame_split_into_four_packets_is_reassembled_once(frames):
    p = RadioParams(radio_status=False, post_tx_backoff=False, packet_max_bytes=10)
    g = frames.global_position_int()
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 3.0, [(0.0, "gcs", g)])
    assert [tx.payload for tx in air] == [g[0:10], g[10:20], g[20:30], g[30:40]]
    starts = _fragment_times(p, len(g), 4)
    assert [tx.start_s for tx in air] == pytest.approx(starts, abs=1e-9)
    assert bytes(got["A"]) == g
    lat = _latency(net, "A", "GLOBAL_POSITION_INT")
    last_out = starts[3] + air_s(p, 10) + 10 * p.uart_byte_s  # last byte of the last fragment out
    assert lat["count"] == 1 and lat["max_s"] == pytest.approx(last_out, abs=1e-9)


@pytest.mark.parametrize("size, lost", [(10, (0,)), (10, (1,)), (10, (3,)), (10, (0, 3)), (20, (0,))])
def test_a_frame_with_a_lost_fragment_is_never_counted_and_leaves_no_state(frames, size, lost):
    p = RadioParams(radio_status=False, post_tx_backoff=False, packet_max_bytes=size)
    g = frames.global_position_int()
    n = len(g) // size
    starts = _fragment_times(p, len(g), n)
    outages = tuple((starts[i] + 1e-4, starts[i] + 2e-4) for i in lost)
    net = net_of(p, outages=outages)
    got = run_until(net, 3.0, [(0.0, "gcs", g)])
    kept = b"".join(g[size * i : size * i + size] for i in range(n) if i not in lost)
    assert bytes(got["A"]) == kept  # what arrived passes through, nothing is rebuilt
    st = net.stats()["radios"]["A"]
    assert st["drops"]["outage"] == len(lost) and st["packets_received"] == n - len(lost)
    assert _latency(net, "A", "GLOBAL_POSITION_INT")["count"] == 0
    assert not net.modem("A").host_out.frags  # the reassembly table is empty again: bounded memory


# ------------------------------------------------------------------ air -> host
def test_a_packet_of_three_frames_leaves_the_uart_frame_by_frame(frames):
    """The receiver's next event is each frame's last byte out of its UART, one byte time per
    byte from the end of the carrier; a poll then returns exactly that frame."""
    p = RadioParams(radio_status=False)
    f1, f2, f3 = frames.set_attitude_target(), frames.global_position_int(), frames.heartbeat()
    net = net_of(p)
    air = tap_air(net)
    end = len(f1 + f2 + f3) * p.uart_byte_s + p.flush_gap_s + p.carrier_sense_s + air_s(p, 112)
    run_until(net, end, [(0.0, "gcs", f1 + f2 + f3)])
    assert air[0].end_s == pytest.approx(end, abs=1e-9)
    a = net.modem("A")
    for frame, out_bytes in ((f1, 51), (f2, 91), (f3, 112)):
        t = a.out_next_s()
        assert t == pytest.approx(end + out_bytes * p.uart_byte_s, abs=1e-9)
        assert dict(net.poll(t)).get("A") == frame
    assert a.out_next_s() == math.inf
    for name in ("SET_ATTITUDE_TARGET", "GLOBAL_POSITION_INT", "HEARTBEAT"):
        assert _latency(net, "A", name)["count"] == 1
    assert net.stats()["radios"]["A"]["bytes_delivered"] == len(f1 + f2 + f3)


@pytest.mark.parametrize("room, delivered", [(40, True), (39, False)])
def test_a_packet_that_exactly_fills_the_host_side_buffer_is_delivered(frames, room, delivered):
    g = frames.global_position_int()
    params = {
        "gcs": RadioParams(radio_status=False),
        "A": RadioParams(radio_status=False, uart_out_buffer_bytes=room),
    }
    net = net_of(params)
    got = run_until(net, 2.0, [(0.0, "gcs", g)])
    st = net.stats()["radios"]["A"]
    assert bytes(got["A"]) == (g if delivered else b"")
    assert st["drops"]["rx_overflow"] == (0 if delivered else 1)
    assert st["packets_received"] == (1 if delivered else 0)


@pytest.mark.parametrize("room, delivered", [(51, True), (50, False)])
def test_the_host_side_backlog_is_counted_in_whole_bytes_still_to_go(room, delivered):
    """Two 40 B packets 116 sender byte times apart into a receiver whose UART is 4x slower:
    when the second arrives the first still has (160 - 116) / 4 = 11 bytes to go."""
    sender = dy(frame_aware=False, post_tx_backoff=False, packet_max_bytes=40)
    receiver = dy(uart_baud=2560, uart_out_buffer_bytes=room)
    assert receiver.uart_byte_s == 4 * BT and air_s(sender, 40) == 104 * BT
    net = net_of({"gcs": sender, "A": receiver})
    air = tap_air(net)
    data = bytes(range(80))
    got = run_until(net, 2.0, [(0.0, "gcs", data)])
    assert [tx.end_s / BT for tx in air] == [152, 268]
    assert bytes(got["A"]) == (data if delivered else data[:40])
    assert net.stats()["radios"]["A"]["drops"]["rx_overflow"] == (0 if delivered else 1)


# ------------------------------------------------------------------ channel access
def test_busy_senses_back_off_whole_slots_and_each_is_counted_once():
    p = dy(frame_aware=False)
    net = net_of(p, seed=3)
    air = tap_air(net)
    listening = tap_listening(net)
    got = run_until(net, 3.0, [(0.0, "A", bytes(255)), (300 * BT, "gcs", bytes(40))])
    mine = [w for w in listening if w[0] == 0]
    busy = [w for w in mine if w[3]]
    assert len(busy) >= 2 and not mine[-1][3] and all(w[3] for w in mine[:-1])
    for (_, _t0, t1, _), (_, n0, _, _) in zip(mine, mine[1:]):
        slots = (n0 - t1) / p.backoff_slot_s
        assert slots == int(slots) and 1 <= slots <= p.backoff_max_slots
    assert all(t1 - t0 == p.carrier_sense_s for _, t0, t1, _ in mine)
    assert mine[0][1] == 340 * BT + p.flush_gap_s
    st = net.stats()["radios"]["gcs"]
    assert st["busy_senses"] == st["backoffs"] == len(busy)
    a_tx = [tx for tx in air if tx.src == 1][0]
    g_tx = [tx for tx in air if tx.src == 0][0]
    assert g_tx.start_s == mine[-1][2] >= a_tx.end_s  # keyed up at the end of the clear window
    assert bytes(got["A"]) == bytes(40) and bytes(got["gcs"]) == bytes(255)


def test_post_tx_backoff_is_whole_slots_after_the_turnaround_and_only_when_more_is_queued():
    p = dy(frame_aware=False)
    net = net_of(p, seed=5)
    air = tap_air(net)
    listening = tap_listening(net)
    run_until(net, 5.0, [(0.0, "gcs", bytes(510))])
    assert [len(tx.payload) for tx in air] == [255, 255]
    deaf_end = 263 * BT + air_s(p, 255) + p.turnaround_s
    assert air[0].deaf_end_s == deaf_end
    windows = [(t0, t1) for dst, t0, t1, _ in listening if dst == 0]
    assert len(windows) == 2  # one listen per packet: none after the last one
    slots = (windows[1][0] - deaf_end) / p.backoff_slot_s
    assert slots == int(slots) and 1 <= slots <= p.backoff_max_slots
    assert air[1].start_s == windows[1][1]


def test_counters_of_packets_bytes_and_air_time_are_exact(frames):
    p = RadioParams(radio_status=False)
    net = net_of(p)
    air = tap_air(net)
    data = b"".join(frames.set_attitude_target(i=k) for k in range(12))  # 612 B: 3 packets
    run_until(net, 5.0, [(0.0, "gcs", data)])
    st = net.stats()["radios"]["gcs"]
    assert [len(tx.payload) for tx in air] == [255, 255, 102]
    assert st["packets_sent"] == 3 and st["bytes_sent"] == len(data)
    assert st["air_time_s"] == pytest.approx(sum(air_s(p, n) for n in (255, 255, 102)), abs=1e-12)
    for tx in air:
        assert tx.end_s - tx.start_s == pytest.approx(air_s(p, len(tx.payload)), abs=1e-12)
        assert tx.deaf_end_s - tx.end_s == pytest.approx(p.turnaround_s, abs=1e-12)


# ------------------------------------------------------------------ ARIB transmit-time limit
def test_arib_limit_bursts_of_whole_cycles_and_pauses_measured_from_the_carrier():
    """Back to back 255 B packets, cycle C = CS + air + turnaround = 546 byte times; limit
    3 C + max air: packet 3 of a burst ends exactly at the limit and still goes, packet 4 is
    held until tx_pause_s after packet 3's carrier, then listens and starts a new burst."""
    cycle = 8 + 534 + 4
    limit = (3 * cycle + 534) * BT
    p = dy(frame_aware=False, post_tx_backoff=False, tx_limit_s=limit, tx_pause_s=1.0)
    assert air_s(p, 255) == 534 * BT == p.max_air_time_s
    net = net_of(p)
    air = tap_air(net)
    data = bytes(range(255)) * 12
    first_pause_end = (263 + 3 * cycle + 534) * BT + 1.0
    # another radio talks during the pause (its carrier is long over when the pause ends)
    got = run_until(net, 12.0, [(0.0, "gcs", data), (first_pause_end - 0.6, "A", bytes(40))])
    mine = [tx.start_s for tx in air if tx.src == 0]
    expect, t = [], 263 * BT
    for _ in range(3):
        expect += [t + j * cycle * BT for j in range(4)]
        t = expect[-1] + 534 * BT + p.tx_pause_s + p.carrier_sense_s
    assert mine == pytest.approx(expect, abs=EXACT)
    st = net.stats()["radios"]["gcs"]
    assert st["holds"] == 2 and st["packets_sent"] == 12
    assert bytes(got["A"]) == data and bytes(got["gcs"]) == bytes(40)


@pytest.mark.parametrize("short_by", [0, 1])
def test_a_key_up_exactly_tx_pause_after_the_last_carrier_starts_a_new_burst(short_by):
    """limit = one packet: a second packet needs a fresh burst. Keyed up exactly tx_pause_s
    after the first carrier ended it goes at once; one byte time sooner it is held until
    tx_pause_s after that carrier, then listens."""
    p = dy(frame_aware=False, post_tx_backoff=False, tx_limit_s=534 * BT, tx_pause_s=1.0)
    end1 = (263 + 534) * BT
    w = end1 + p.tx_pause_s - 263 * BT - short_by * BT
    net = net_of(p)
    air = tap_air(net)
    run_until(net, 5.0, [(0.0, "gcs", bytes(255)), (w, "gcs", bytes(255))])
    assert air[0].end_s == end1
    if short_by:
        assert air[1].start_s == end1 + p.tx_pause_s + p.carrier_sense_s
        assert net.stats()["radios"]["gcs"]["holds"] == 1
    else:
        assert air[1].start_s == end1 + p.tx_pause_s
        assert net.stats()["radios"]["gcs"]["holds"] == 0


# ------------------------------------------------------------------ RADIO_STATUS
def _status_msgs(data: bytes):
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return [m for m in parser.parse_buffer(bytes(data)) or [] if m.get_type() == "RADIO_STATUS"]


def test_radio_status_txbuf_is_the_free_percentage_at_key_up(frames):
    """Heartbeat + six 40 B frames: the packet takes the heartbeat and five frames (221 B),
    the sixth (40 B) stays, so 984 of 1024 bytes are free: txbuf = int(96.09) = 96."""
    p = RadioParams()
    hb = frames.heartbeat()
    fs = [frames.global_position_int(i=k) for k in range(6)]
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 3.0, [(0.0, "gcs", hb + b"".join(fs))])
    assert air[0].payload == hb + b"".join(fs[:5])
    status = _status_msgs(got["gcs"])
    assert len(status) == 1
    s = status[0]
    assert s.txbuf == int(100 * (p.modem_buffer_bytes - 40) / p.modem_buffer_bytes) == 96
    assert (s.rssi, s.remrssi, s.remnoise, s.rxerrors, s.fixed) == (0, 0, 0, 0, 0)
    assert s.noise == analytic.rssi_sik_units(p.noise_floor_dbm)


@pytest.mark.parametrize("room", [17, 16])
def test_radio_status_is_written_only_if_it_fits_the_host_side_buffer(frames, room):
    """A MAVLink 1 RADIO_STATUS is 8 + 9 = 17 bytes."""
    params = {"gcs": RadioParams(uart_out_buffer_bytes=room), "A": RadioParams()}
    net = net_of(params)
    got = run_until(net, 3.0, [(0.0, "gcs", frames.heartbeat(1))])
    st = net.stats()["radios"]["gcs"]
    fits = room >= 17
    assert len(got["gcs"]) == (17 if fits else 0) and len(_status_msgs(got["gcs"])) == int(fits)
    assert st["bytes_injected"] == (17 if fits else 0)


def test_injected_status_bytes_are_not_counted_as_delivered_air_bytes(frames):
    p = RadioParams()
    hb = frames.heartbeat(1)
    g = frames.global_position_int()
    net = net_of(p)
    got = run_until(net, 3.0, [(0.0, "A", g), (1.0, "gcs", hb)])
    st = net.stats()["radios"]
    assert len(_status_msgs(got["gcs"])) == 1
    assert len(got["gcs"]) == len(g) + 17
    assert st["gcs"]["bytes_delivered"] == len(g) and st["gcs"]["bytes_injected"] == 17
    assert st["A"]["bytes_delivered"] == len(hb) and bytes(got["A"]) == hb


# ------------------------------------------------------------------ scheduling contract
def test_update_next_after_a_fire_never_schedules_the_same_instant():
    """A modem that is due now: update_next() (as after a host write) keeps it due now;
    update_next(after_fire=True) steps one byte time ahead and counts a spin guard."""
    p = RadioParams(radio_status=False)
    m = net_of(p).modem("gcs")
    m.host_write(bytes(10), 0.0)
    m.advance_uart(1.0)
    m.update_next(1.0)
    assert m.next_s == 1.0 and m.spin_guards == 0
    m.update_next(1.0, after_fire=True)
    assert m.next_s == 1.0 + p.uart_byte_s and m.spin_guards == 1
    m.update_next(2.0, after_fire=True)
    assert m.next_s == 2.0 + p.uart_byte_s and m.spin_guards == 2


def test_update_next_makes_an_idle_modem_that_must_send_due_now(frames):
    """Idle with a packet's worth buffered, or with a buffer full of an incomplete frame that
    holds CTS off: the modem is due at once."""
    m = net_of(RadioParams(radio_status=False)).modem("gcs")
    m.host_write(bytes(255), 0.0)
    m.advance_uart(0.2)
    m.update_next(0.2)
    assert m.next_s == 0.2
    small = net_of(RadioParams(modem_buffer_bytes=289, radio_status=False)).modem("gcs")
    small.host_write(frames.big_signed(), 0.0)
    small.advance_uart(1.0)
    assert small.cts is False and small.queue_bytes() == 279
    small.update_next(1.0)
    assert small.next_s == 1.0


# ------------------------------------------------------------------ more packetiser edges
def test_without_rtscts_the_bytes_that_meet_a_full_buffer_are_lost(frames):
    """Buffer 300 B, no flow control: 240 B of frames then a 279 B frame. 519 - 300 = 219
    bytes meet a full buffer; the frames go after the flush gap, the 60 B head of the long
    frame raw after the partial flush."""
    p = RadioParams(rtscts=False, modem_buffer_bytes=300, radio_status=False)
    data = b"".join(frames.global_position_int(i=k) for k in range(6)) + frames.big_signed()
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 5.0, [(0.0, "gcs", data)])
    st = net.stats()["radios"]["gcs"]
    assert st["drops"]["overflow"] == 219 and st["cts_deasserts"] == 0
    assert st["bytes_accepted"] == 300
    assert [tx.payload for tx in air] == [data[:240], data[240:300]]
    assert air[0].start_s == pytest.approx(519 * p.uart_byte_s + p.flush_gap_s + p.carrier_sense_s, abs=1e-9)
    assert bytes(got["A"]) == data[:300] and net.modem("gcs").spin_guards == 0


def test_a_uart_slower_than_the_flush_gap_does_not_split_a_host_write(frames):
    """1200 baud: a byte takes 8.3 ms, longer than the 5 ms flush gap. When the first packet's
    turnaround ends the second write is 22 bytes in (a whole heartbeat and a byte of a 40 B
    frame) and its last byte is 0.7 byte times old; the write is still arriving, so both of
    its frames go together, a flush gap after its last byte."""
    p = RadioParams(uart_baud=1200, air_bps=1200.0, radio_status=False)
    bt = p.uart_byte_s
    hb1, hb2, g = frames.heartbeat(1), frames.heartbeat(), frames.global_position_int()
    k1 = len(hb1) * bt + p.flush_gap_s + p.carrier_sense_s
    deaf1 = k1 + air_s(p, len(hb1)) + p.turnaround_s
    w = deaf1 - 22.7 * bt
    assert w > len(hb1) * bt and 0.7 * bt > p.flush_gap_s
    net = net_of(p)
    air = tap_air(net)
    got = run_until(net, 5.0, [(0.0, "gcs", hb1), (w, "gcs", hb2 + g)])
    assert [tx.payload for tx in air] == [hb1, hb2 + g]
    assert air[1].start_s == pytest.approx(
        w + len(hb2 + g) * bt + p.flush_gap_s + p.carrier_sense_s, abs=1e-9
    )
    assert bytes(got["A"]) == hb1 + hb2 + g


def test_fragments_of_two_senders_interleaved_on_air_are_both_reassembled(frames):
    p = RadioParams(radio_status=False, packet_max_bytes=10)
    net = net_of(p, names=("gcs", "A", "B"), seed=0)
    air = tap_air(net)
    ga, gb = frames.global_position_int(i=1), frames.global_position_int(i=2)
    got = run_until(net, 3.0, [(0.0, "A", ga), (0.03, "B", gb)])
    order = [tx.src for tx in air]
    assert sorted(order) == [1] * 4 + [2] * 4 and order != sorted(order)  # they did interleave
    st = net.stats()["radios"]["gcs"]
    assert st["drops"]["collision"] == 0 and len(got["gcs"]) == 80
    assert _latency(net, "gcs", "GLOBAL_POSITION_INT")["count"] == 2
