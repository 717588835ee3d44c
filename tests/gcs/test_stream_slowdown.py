"""ArduPilot's adaptive flow control on RADIO_STATUS txbuf (gcs/stream_slowdown.py), rule by rule
against GCS_MAVLINK::handle_radio_status, and the setpoint stream it holds back."""

from __future__ import annotations

import pytest

from gcs.stream_slowdown import SLOWDOWN_MAX_S, StreamSlowdown


@pytest.mark.parametrize(
    "start,txbuf,after",
    [
        (0.0, 10, 0.060),
        (0.0, 19, 0.060),
        (0.0, 20, 0.020),
        (0.0, 49, 0.020),
        (0.0, 50, 0.0),
        (1.0, 10, 1.060),
        (2.0, 10, 2.0),  # no more than 2 s (it stops growing at 2 s)
        (1.98, 10, 2.04),  # ArduPilot adds once more below 2 s: the cap is a guard
        (1.0, 96, 0.960),
        (0.2, 96, 0.180),  # "plenty": -40 ms above 200 ms, else the -20 ms rule
        (0.2, 91, 0.180),
        (0.01, 91, 0.0),  # "enough": -20 ms, never below 0
        (0.5, 70, 0.5),
        (0.5, 90, 0.5),
        (0.5, 95, 0.48),
    ],
)
def test_each_txbuf_band_moves_the_slowdown_as_ardupilot_does(start, txbuf, after):
    s = StreamSlowdown(slowdown_s=start)
    s.on_txbuf(txbuf)
    assert s.slowdown_s == pytest.approx(after, abs=1e-9)


def test_a_full_buffer_for_long_climbs_to_the_cap_and_stays():
    s = StreamSlowdown()
    for _ in range(100):
        s.on_txbuf(0)
    assert s.slowdown_s == pytest.approx(2.04, abs=1e-9)  # 34 steps of 60 ms: the last from 1.98 s
    assert s.slowdown_s < SLOWDOWN_MAX_S + 0.06
    assert s.low_reports == 100 and s.max_slowdown_s == s.slowdown_s


def test_bursts_are_held_back_by_the_slowdown_but_never_past_the_gap_limit():
    s = StreamSlowdown(slowdown_s=0.3)
    period = 0.25  # a 4 Hz stream
    sent = [t for t in [k * period for k in range(41)] if s.due(t, period, gap_max_s=1.5)]
    gaps = [b - a for a, b in zip(sent, sent[1:])]
    assert all(g >= period + 0.3 - 1e-9 for g in gaps)  # 0.55 s asked: every third 4 Hz update
    assert max(gaps) == pytest.approx(0.75)
    assert s.held_back == 41 - len(sent)
    big = StreamSlowdown(slowdown_s=2.0)
    sent = [t for t in [k * period for k in range(41)] if big.due(t, period, gap_max_s=1.5)]
    assert max(b - a for a, b in zip(sent, sent[1:])) <= 1.5 + 1e-9  # the command-loss timeout's margin


def test_without_a_slowdown_every_burst_goes():
    s = StreamSlowdown()
    assert all(s.due(k * 1.0, 1.0) for k in range(10)) and s.held_back == 0
