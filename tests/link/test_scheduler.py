"""The discrete-event scheduler: ordering, exact periodic times, components."""

import pytest

from link.scheduler import Scheduler


def test_events_run_in_time_then_priority_then_insertion_order():
    s = Scheduler()
    log = []
    s.at(1.0, lambda t: log.append(("b", t)), priority=5)
    s.at(1.0, lambda t: log.append(("a", t)), priority=1)
    s.at(0.5, lambda t: log.append(("c", t)), priority=9)
    s.at(1.0, lambda t: log.append(("d", t)), priority=5)
    s.run_until(2.0)
    assert log == [("c", 0.5), ("a", 1.0), ("b", 1.0), ("d", 1.0)]
    assert s.now_s == 2.0


def test_periodic_times_are_exact_multiples():
    s = Scheduler()
    times = []
    s.every(0.01, times.append, until_s=30.0)
    s.run_until(30.0)
    assert len(times) == 3001
    assert all(t == k * 0.01 for k, t in enumerate(times))


def test_cannot_schedule_in_the_past_or_at_nan():
    s = Scheduler()
    s.run_until(1.0)
    with pytest.raises(ValueError, match="past"):
        s.at(0.5, lambda t: None)
    with pytest.raises(ValueError, match="finite"):
        s.at(float("nan"), lambda t: None)


class Countdown:
    """A sans-IO component: fires at the times in its queue."""

    def __init__(self, times):
        self.times = list(times)
        self.polled = []

    def next_event_s(self):
        return self.times[0] if self.times else None

    def poll(self, now):
        self.polled.append(now)
        while self.times and self.times[0] <= now:
            self.times.pop(0)
        return now


def test_attached_component_is_polled_at_its_own_times_and_on_wake():
    s = Scheduler()
    c = Countdown([0.3, 0.7])
    outputs = []
    wake = s.attach(c, lambda now, out: outputs.append(out))
    wake()
    s.run_until(0.5)
    c.times.insert(0, 0.6)  # new input makes it want the clock sooner
    wake()
    s.run_until(1.0)
    assert c.polled == [0.3, 0.6, 0.7]
    assert outputs == [0.3, 0.6, 0.7]


def test_jittered_periodic_events_keep_the_grid_and_draw_after_each_occurrence():
    s = Scheduler()
    draws = iter([0.003, 0.001, 0.004, 0.002])
    log = []

    def jitter():
        log.append(("draw", s.now_s))
        return next(draws)

    s.every(0.5, lambda t: log.append(("run", t)), start_s=0.25, jitter=jitter, until_s=1.5)
    s.run_until(2.0)
    runs = [t for what, t in log if what == "run"]
    assert runs == [0.25 + 0.003, 0.75 + 0.001, 1.25 + 0.004]  # start + k * period, then the jitter
    # the first draw when scheduled; each next one right after the occurrence before it ran
    assert [what for what, _ in log] == ["draw", "run", "draw", "run", "draw", "run"]
    assert [t for what, t in log if what == "draw"][1:] == runs[:-1]


def test_a_jitter_longer_than_the_period_never_runs_occurrences_out_of_order():
    s = Scheduler()
    draws = iter([0.9, 0.0, 0.0])
    times = []
    s.every(0.5, times.append, jitter=lambda: next(draws), until_s=1.0)
    s.run_until(2.0)
    assert times == [0.9, 0.9, 1.0]  # the second was due at 0.5: run at once, after the first
