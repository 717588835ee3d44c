"""The ground's per-vehicle link state table (gcs/link_state.py): legal moves follow the table,
everything else raises, and the bookkeeping (history, time in state) is right."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.link_state import (
    HAS_POSITION,
    TIMER_RUNNING,
    TRANSITIONS,
    LinkEvent,
    LinkState,
    LinkStateError,
    LinkStateMachine,
)

S, E = LinkState, LinkEvent


def test_the_documented_transitions():
    m = LinkStateMachine(0.0)
    assert m.state is S.UNKNOWN
    assert m.fire(E.HEARTBEAT_UNREPORTED, 0.5) is S.UNKNOWN  # heard, no position yet
    assert m.fire(E.POSITION, 1.0) is S.LIVE
    assert m.fire(E.TIMEOUT, 3.0) is S.STALE
    assert m.fire(E.HEARTBEAT, 3.5) is S.STALE  # heartbeats alone do not make it live
    assert m.fire(E.POSITION, 4.0) is S.LIVE
    assert m.fire(E.HEARTBEAT_FAILSAFE, 5.0) is S.FAILSAFE
    assert m.fire(E.POSITION, 5.2) is S.FAILSAFE  # the vehicle's word outranks its reports
    assert m.fire(E.HEARTBEAT, 6.0) is S.LIVE
    assert [(t, a, b) for t, a, _, b in m.history] == [
        (1.0, S.UNKNOWN, S.LIVE),
        (3.0, S.LIVE, S.STALE),
        (4.0, S.STALE, S.LIVE),
        (5.0, S.LIVE, S.FAILSAFE),
        (6.0, S.FAILSAFE, S.LIVE),
    ]


@pytest.mark.parametrize(
    "state,event", [(s, e) for s, e in itertools.product(S, E) if (s, e) not in TRANSITIONS]
)
def test_every_pair_missing_from_the_table_raises(state, event):
    m = LinkStateMachine(0.0, initial=state)
    assert not m.can(event)
    with pytest.raises(LinkStateError, match=f"{event.name} is illegal in state {state.name}"):
        m.fire(event, 1.0)
    assert m.state is state and list(m.history) == []  # an illegal event changes nothing


def test_the_timer_runs_only_where_timeout_is_legal():
    assert TIMER_RUNNING == {s for s in S if (s, E.TIMEOUT) in TRANSITIONS}
    assert S.UNKNOWN not in HAS_POSITION and S.LIVE in HAS_POSITION


def test_time_in_state_adds_up():
    m = LinkStateMachine(10.0)
    m.fire(E.POSITION, 12.0)
    m.fire(E.TIMEOUT, 15.5)
    d = m.durations(20.0)
    assert d == {"UNKNOWN": 2.0, "LIVE": 3.5, "STALE": 4.5, "FAILSAFE": 0.0}


def test_bad_initial_state_is_refused():
    with pytest.raises(TypeError, match="LinkState"):
        LinkStateMachine(0.0, initial="LIVE")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(list(E)), max_size=40))
def test_any_event_sequence_follows_the_table_or_raises(events):
    m = LinkStateMachine(0.0)
    for k, e in enumerate(events):
        before = m.state
        if (before, e) in TRANSITIONS:
            assert m.fire(e, float(k)) is TRANSITIONS[(before, e)]
        else:
            with pytest.raises(LinkStateError):
                m.fire(e, float(k))
            assert m.state is before
    # the history is a chain of real changes
    for (_, a, _, b), (_, c, _, _) in zip(list(m.history), list(m.history)[1:]):
        assert a is not b and b is c


def test_leaving_failsafe_without_ever_a_position_goes_back_to_unknown():
    """Regression: failsafe -> clean heartbeat before any position report
    used to make the vehicle LIVE and crash the stale check (``None`` position time)."""
    m = LinkStateMachine(0.0)
    assert m.fire(E.HEARTBEAT_FAILSAFE, 0.1) is S.FAILSAFE
    assert m.fire(E.HEARTBEAT_UNREPORTED, 0.2) is S.UNKNOWN
    assert m.fire(E.POSITION, 0.3) is S.LIVE


def test_two_forged_heartbeats_do_not_crash_the_ground_endpoint():
    """Regression: two heartbeats, failsafe then clean, from a listed sysid
    before any GLOBAL_POSITION_INT (a forger, or a station restarted while the vehicles are in
    failsafe and report slowly) raised TypeError in the stale check."""
    from gcs.ground_endpoint import GroundEndpoint
    from link import wire

    ground = GroundEndpoint([("A", 1)], (35.0, 139.0, 0.0))
    forger = wire.WireCodec(1, wire.VEHICLE_COMPID)
    for t, failsafe in ((0.5, True), (1.0, False)):
        frame = forger.pack(forger.mav.heartbeat_encode(**wire.heartbeat_fields(True, True, failsafe)))
        ground.receive(frame, t)
        ground.poll(t)
    assert ground.vehicles[0].state is S.UNKNOWN
    fix = wire.GlobalPosition(1.1, 35.0, 139.0, 100.0, 100.0, (12.5, 0.0, 0.0), 0.0)
    ground.receive(forger.pack(fix.encode(forger.mav)), 1.2)
    assert ground.vehicles[0].state is S.LIVE


def test_the_history_is_bounded_whatever_the_wire_sends():
    """Regression: alternating heartbeats grew the history without bound
    (+504 MiB in 60 s); now the latest HISTORY_KEEP are kept and all are counted."""
    from gcs.link_state import HISTORY_KEEP

    m = LinkStateMachine(0.0)
    for k in range(10_000):
        m.fire(E.HEARTBEAT_FAILSAFE if k % 2 == 0 else E.HEARTBEAT_UNREPORTED, k * 1e-3)
    assert len(m.history) == HISTORY_KEEP and m.transitions == 10_000
    assert m.history[-1][3] is S.UNKNOWN
