"""The mode / failsafe state machine (firmware_model/firmware/mode.py): a table, illegal events raise."""

from __future__ import annotations

import itertools

import pytest

from firmware_model.firmware.mode import (
    ACCEPTS_SETPOINTS,
    FAILSAFE_EVENTS,
    MODE_EVENTS,
    NAVIGATES,
    TIMER_RUNNING,
    TRANSITIONS,
    Event,
    Mode,
    ModeError,
    ModeMachine,
)


def test_every_state_is_reachable_and_every_target_is_a_state():
    reachable = {Mode.CRUISE}
    frontier = [Mode.CRUISE]
    while frontier:
        s = frontier.pop()
        for (src, _ev), dst in TRANSITIONS.items():
            if src is s and dst not in reachable:
                reachable.add(dst)
                frontier.append(dst)
    assert reachable == set(Mode)


def test_timeout_only_where_a_timer_runs():
    for state, event in itertools.product(Mode, FAILSAFE_EVENTS):
        assert ((state, event) in TRANSITIONS) == (state in TIMER_RUNNING)


def test_mode_changes_are_legal_everywhere():
    for state, ev in itertools.product(Mode, MODE_EVENTS):
        assert (state, ev) in TRANSITIONS
    assert {TRANSITIONS[(Mode.GUIDED, e)] for e in MODE_EVENTS} == {
        Mode.GUIDED,
        Mode.CRUISE,
        Mode.LOITER,
        Mode.RTL,
    }


def test_navigating_modes_refuse_setpoints():
    for state in NAVIGATES:
        assert TRANSITIONS[(state, Event.SETPOINT)] is state and state not in ACCEPTS_SETPOINTS


@pytest.mark.parametrize(
    "event,target", [(Event.SETPOINT_TIMEOUT_LOITER, Mode.LOITER), (Event.SETPOINT_TIMEOUT_RTL, Mode.RTL)]
)
def test_failsafe_loiter_and_rtl_stay_until_a_mode_change(event, target):
    m = ModeMachine(Mode.GUIDED)
    assert m.fire(event, 1.0) is target and m.failsafe and not m.guided and m.navigating
    assert m.fire(Event.SETPOINT, 2.0) is target and m.failsafe  # refused: still in failsafe
    assert m.fire(Event.SET_LOITER, 3.0) is Mode.LOITER and not m.failsafe  # the operator took over
    m = ModeMachine(Mode.GUIDED)
    m.fire(event, 1.0)
    assert m.fire(Event.SET_GUIDED, 2.0) is Mode.GUIDED and not m.failsafe


@pytest.mark.parametrize(
    "state,event", [(s, e) for s, e in itertools.product(Mode, Event) if (s, e) not in TRANSITIONS]
)
def test_illegal_transitions_raise_and_leave_the_state(state, event):
    m = ModeMachine(state)
    with pytest.raises(ModeError, match=f"{event.name}.*{state.name}"):
        m.fire(event, 1.0)
    assert m.state is state and list(m.history) == []


def test_failsafe_cycle():
    m = ModeMachine(Mode.CRUISE, now_s=0.0)
    assert not m.guided
    assert m.fire(Event.SETPOINT, 0.5) is Mode.CRUISE  # refused, no change
    assert m.fire(Event.SET_GUIDED, 1.0) is Mode.GUIDED and m.guided and not m.failsafe
    assert m.fire(Event.SETPOINT_TIMEOUT, 3.0) is Mode.FAILSAFE and m.failsafe and m.guided
    assert m.since_s == 3.0
    assert m.fire(Event.SETPOINT, 4.0) is Mode.GUIDED and not m.failsafe
    assert [h[1:] for h in m.history] == [
        (Mode.CRUISE, Event.SET_GUIDED, Mode.GUIDED),
        (Mode.GUIDED, Event.SETPOINT_TIMEOUT, Mode.FAILSAFE),
        (Mode.FAILSAFE, Event.SETPOINT, Mode.GUIDED),
    ]


def test_setpoints_are_applied_in_guided_and_failsafe_only():
    assert ACCEPTS_SETPOINTS == {Mode.GUIDED, Mode.FAILSAFE}


def test_bad_initial_state_is_a_named_error():
    with pytest.raises(ValueError, match="initial mode"):
        ModeMachine("GUIDED")  # type: ignore[arg-type]


def test_can_says_exactly_which_events_fire():
    """``can`` is the table: True where ``fire`` succeeds, False where it raises."""
    for state, event in itertools.product(Mode, Event):
        m = ModeMachine(state)
        if m.can(event):
            assert m.fire(event, 1.0) is TRANSITIONS[(state, event)]
        else:
            with pytest.raises(ModeError):
                m.fire(event, 1.0)


def test_a_new_machine_starts_at_its_time_and_not_in_failsafe():
    assert ModeMachine().since_s == 0.0 and ModeMachine(Mode.GUIDED, 12.5).since_s == 12.5
    m = ModeMachine(Mode.GUIDED, 3.0)
    assert m.failsafe is False  # a bool, as summaries and the heartbeat's state read it
    m.fire(Event.SETPOINT_TIMEOUT_LOITER, 4.0)
    assert m.failsafe is True
    m.fire(Event.SET_GUIDED, 5.0)  # a mode change clears the failsafe's own LOITER
    assert m.failsafe is False
    m.fire(Event.SETPOINT_TIMEOUT, 6.0)
    m.fire(Event.SETPOINT, 6.5)  # FAILSAFE resumed by a setpoint
    assert m.state is Mode.GUIDED and m.failsafe is False


def test_the_history_keeps_the_latest_transitions_and_all_are_counted():
    from firmware_model.firmware.mode import HISTORY_KEEP

    m = ModeMachine(Mode.CRUISE, 0.0)
    assert m.transitions == 0 and len(m.history) == 0
    n = HISTORY_KEEP + 6
    for k in range(n):  # CRUISE <-> LOITER, a real change each time
        m.fire(Event.SET_LOITER if k % 2 == 0 else Event.SET_CRUISE, float(k))
    m.fire(Event.SET_CRUISE, float(n))  # no change: neither kept nor counted
    assert m.transitions == n
    assert len(m.history) == HISTORY_KEEP and m.history[0][0] == float(n - HISTORY_KEEP)
    assert m.history[-1] == (float(n - 1), Mode.LOITER, Event.SET_CRUISE, Mode.CRUISE)
