"""Due-time arithmetic shared by the vehicle's schedules (streams, the parameter list, the slot)."""

from __future__ import annotations

EPS_S = 1e-6  # due-time tolerance: loop times are sums of float periods


def next_due(due_s: float, interval_s: float, now_s: float) -> float:
    """The due time after ``due_s``; one interval from now if that is already past (no burst)."""
    due_s += interval_s
    return due_s if due_s > now_s else now_s + interval_s
