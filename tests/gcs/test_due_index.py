"""gcs/due_index.py: the heap's earliest time and due set equal a scan over every index, through
touches that move times earlier, later and to inf; outdated entries are dropped, not served."""

from __future__ import annotations

import math

import numpy as np

from gcs.due_index import DueIndex


def test_heap_matches_a_scan_through_random_touches():
    rng = np.random.default_rng(11)
    n = 50
    due = [math.inf] * n
    calls = []

    def due_of(i):
        calls.append(i)
        return due[i]

    idx = DueIndex(n, due_of)
    now = 0.0
    for _ in range(400):
        for i in rng.choice(n, size=3, replace=False):
            due[i] = math.inf if rng.random() < 0.2 else now + float(rng.exponential(1.0))
            idx.touch(int(i))
        assert idx.first_s() == min(due)
        now += 0.3
        taken = idx.take_due(now)
        assert taken == sorted(i for i in range(n) if due[i] <= now)
        for i in taken:  # the caller acts on them: their next time is later
            due[i] = now + float(rng.exponential(2.0))
    assert len(idx) < 5 * n  # outdated entries do not pile up


def test_only_touched_vehicles_are_computed_again():
    due = [1.0, 2.0, 3.0, 4.0]
    calls = []
    idx = DueIndex(4, lambda i: calls.append(i) or due[i])
    assert idx.first_s() == 1.0 and sorted(calls) == [0, 1, 2, 3]
    calls.clear()
    assert idx.first_s() == 1.0 and calls == []
    due[2] = 0.5
    idx.touch(2)
    assert idx.first_s() == 0.5 and calls == [2]
    calls.clear()
    assert idx.take_due(1.0) == [0, 2] and calls == []
    due[0] = due[2] = math.inf
    assert idx.first_s() == 2.0 and sorted(calls) == [0, 2]
    idx.touch_all()
    due[:] = [math.inf] * 4
    assert idx.first_s() == math.inf and idx.take_due(10.0) == []
