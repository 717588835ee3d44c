"""The real-time loop utility (link/loop.py) on a fake clock: speed-up, re-anchoring, slips,
bounded statistics, the selector choice, and the SCHED_FIFO block."""

from __future__ import annotations

import math
import os
import selectors
import socket

import numpy as np
import pytest

from link.loop import (
    FD_SETSIZE,
    MAX_WAIT_S,
    Samples,
    SpeedupClock,
    TickStats,
    fifo_priority,
    open_selector,
    wait,
)


class FakeClock:
    """A wall clock that moves only when told."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_model_time_runs_speedup_times_the_wall_clock():
    wall = FakeClock()
    c = SpeedupClock(4.0, wall)
    assert c.now_s() == 0.0
    wall.t += 0.5
    assert c.now_s() == pytest.approx(2.0)
    assert c.wall_at(10.0) == pytest.approx(wall.t - 0.5 + 10.0 / 4.0)


def test_wait_is_the_wall_time_to_the_model_time_within_zero_and_the_cap():
    wall = FakeClock()
    c = SpeedupClock(2.0, wall)
    assert c.wait_s(0.05, max_wait_s=1.0) == pytest.approx(0.025)
    assert c.wait_s(-3.0) == 0.0  # already due
    assert c.wait_s(1e6) == MAX_WAIT_S
    assert c.wait_s(math.inf) == MAX_WAIT_S and c.wait_s(None) == MAX_WAIT_S  # idle


def test_anchor_sets_the_model_time_at_a_wall_time():
    wall = FakeClock()
    c = SpeedupClock(10.0, wall)
    c.anchor(5.0, wall_s=wall.t + 1.0)
    wall.t += 1.0
    assert c.now_s() == pytest.approx(5.0)


def test_lateness_within_the_limit_is_measured_not_corrected():
    wall = FakeClock()
    c = SpeedupClock(1.0, wall, max_lag_s=0.25)
    due = 1.0
    late = c.keep_pace(due, c.wall_at(due) + 0.1)
    assert late == pytest.approx(0.1)
    assert c.slips == 0
    assert c.wall_at(2.0) - c.wall_at(1.0) == pytest.approx(1.0)


def test_falling_behind_re_anchors_and_counts_a_slip_instead_of_bursting():
    wall = FakeClock()
    period = 0.01
    c = SpeedupClock(5.0, wall, max_lag_s=0.25)
    k = 20
    due = k * period
    wall.t = c.wall_at(due) + 1.0  # the process was stopped for a second
    assert c.keep_pace(due, wall.t) == 0.0  # the jump is a slip, not lateness
    assert c.slips == 1
    assert c.now_s() == pytest.approx(due)  # re-anchored: this event is on time
    # The next event is one period (in wall time) away, not already overdue: no catch-up burst.
    assert c.wait_s((k + 1) * period, max_wait_s=1.0) == pytest.approx(period / 5.0)
    assert c.keep_pace((k + 1) * period, c.wall_at((k + 1) * period)) == pytest.approx(0.0, abs=1e-12)
    assert c.slips == 1


def test_without_a_limit_the_clock_never_re_anchors():
    wall = FakeClock()
    c = SpeedupClock(1.0, wall)
    assert c.keep_pace(0.0, wall.t + 1e6) == pytest.approx(1e6)
    assert c.slips == 0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"speedup": 0.0}, "speedup"),
        ({"speedup": math.inf}, "speedup"),
        ({"speedup": True}, "speedup"),
        ({"max_lag_s": 0.0}, "max_lag_s"),
    ],
)
def test_bad_clock_parameters_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SpeedupClock(clock=FakeClock(), **kwargs)


def test_quantiles_are_those_of_the_samples():
    rng = np.random.default_rng(4)
    x = rng.exponential(0.002, 5000)
    s = Samples(size=8192)
    for v in x:
        s.add(float(v))
    q = s.quantiles(scale=1e3)
    p50, p95, p99 = np.percentile(x, [50, 95, 99]) * 1e3
    assert q["count"] == x.size
    assert (
        q["p50"] == pytest.approx(p50) and q["p95"] == pytest.approx(p95) and q["p99"] == pytest.approx(p99)
    )
    assert q["max"] == pytest.approx(x.max() * 1e3) and q["mean"] == pytest.approx(x.mean() * 1e3)
    assert set(s.quantiles(suffix="_s")) == {"count", "p50_s", "p95_s", "p99_s", "max_s", "mean_s"}


def test_memory_is_bounded_and_the_ring_keeps_the_most_recent_samples_in_order():
    size = 64
    s = Samples(size=size, threshold=500.0)
    n = 10 * size + 7
    for v in range(n):
        s.add(float(v))
    kept = s.values()
    assert kept.size == size and s._ring.size == size  # never a growing list
    assert kept.tolist() == [float(v) for v in range(n - size, n)]
    assert s.count == n and s.max == n - 1  # counted over every sample
    assert s.above == n - 501  # 501 .. n - 1
    assert s.total == pytest.approx(n * (n - 1) / 2)
    q = s.quantiles()
    assert q["p50"] == pytest.approx(np.percentile(kept, 50))  # the quantiles are of the kept ones


def test_the_all_time_maximum_survives_the_ring():
    s = Samples(size=8)
    s.add(5.0)
    for _ in range(100):
        s.add(1.0)
    assert s.quantiles()["max"] == 5.0 and s.quantiles()["p99"] == 1.0


def test_no_samples_give_a_count_of_zero_and_no_values():
    q = Samples(size=4).quantiles(suffix="_s")
    assert q == {"count": 0, "p50_s": None, "p95_s": None, "p99_s": None, "max_s": None, "mean_s": None}
    with pytest.raises(ValueError, match="size"):
        Samples(size=0)


def test_tick_stats_measure_lateness_period_jitter_and_work():
    t = TickStats(period_s=0.01, size=16)
    starts = [0.0, 0.0101, 0.0199, 0.0300]
    for k, start in enumerate(starts):
        t.started(start, late=start - k * 0.01)
        t.finished(0.002)
    intervals = np.diff(starts)
    assert t.jitter.values() == pytest.approx(np.abs(intervals - 0.01))
    assert t.lateness.values() == pytest.approx([s - k * 0.01 for k, s in enumerate(starts)])
    assert t.work.count == 4 and t.work.total == pytest.approx(0.008)
    t.pause()  # between runs: the gap is not jitter
    t.started(5.0, late=0.0)
    assert t.jitter.count == len(intervals)


def test_select_while_every_descriptor_fits_an_fd_set():
    sel = open_selector([0, 5, FD_SETSIZE - 1])
    assert isinstance(sel, selectors.SelectSelector)
    sel.close()
    big = open_selector([3, FD_SETSIZE])
    assert not isinstance(big, selectors.SelectSelector)
    big.close()


def test_wait_returns_the_ready_descriptors():
    a, b = socket.socketpair()
    sel = open_selector([a.fileno()])
    try:
        sel.register(a, selectors.EVENT_READ, "a")
        assert wait(sel, -1.0) == []  # a past deadline does not wait, and nothing is ready
        b.send(b"x")
        ready = wait(sel, 5.0)
        assert [key.data for key, _ in ready] == ["a"]
    finally:
        sel.close()
        a.close()
        b.close()


def _fifo_allowed() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except (OSError, AttributeError):
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.skipif(
    not hasattr(os, "SCHED_FIFO") or not _fifo_allowed(), reason="SCHED_FIFO needs root or CAP_SYS_NICE"
)
def test_fifo_priority_holds_for_the_block_and_children_start_with_the_default(tmp_path):
    """The station's --rt-priority: its thread under SCHED_FIFO within the block, a child forked
    meanwhile (a vehicle the bench starts) under the default policy, the old policy after."""
    import subprocess
    import sys

    before = os.sched_getscheduler(0)
    with fifo_priority(7):
        assert os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO
        assert os.sched_getparam(0).sched_priority == 7
        child = subprocess.run(
            [
                sys.executable,
                "-c",
                "import os; print(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)",
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        assert child.stdout.split() == [str(os.SCHED_OTHER), "0"]
    assert os.sched_getscheduler(0) == before and os.sched_getparam(0).sched_priority == 0
    with fifo_priority(None):
        assert os.sched_getscheduler(0) == before


def test_fifo_priority_refused_is_an_os_error(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.raises(OSError), fifo_priority(5):
        pass
