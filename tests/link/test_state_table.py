"""The one table-driven state machine (link/state_table.py) and the three tables written with it."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.firmware.mode import Event, Mode, ModeMachine
from gcs.link_state import LinkEvent, LinkStateMachine
from link.radio import RadioNetwork, RadioState
from link.state_table import StateMachine, StateTableError

TABLE = {("off", "press"): "on", ("on", "press"): "off", ("on", "tick"): "on"}


def test_a_transition_moves_the_state_and_is_kept():
    m = StateMachine(TABLE, "off", now_s=1.0)
    assert m.state == "off" and m.since_s == 1.0 and m.can("press") and not m.can("tick")
    assert m.fire("press", 2.0) == "on"
    assert m.state == "on" and m.since_s == 2.0 and m.transitions == 1
    assert list(m.history) == [(2.0, "off", "press", "on")]


def test_a_self_transition_changes_nothing_but_is_legal():
    m = StateMachine(TABLE, "on", now_s=1.0)
    assert m.fire("tick", 5.0) == "on"
    assert m.since_s == 1.0 and m.transitions == 0 and not m.history


def test_an_illegal_event_raises_the_owners_error_and_changes_nothing():
    class OwnError(RuntimeError):
        pass

    m = StateMachine(TABLE, "off", error=OwnError, message=lambda s, e: f"{e} in {s}")
    with pytest.raises(OwnError, match="^tick in off$"):
        m.fire("tick", 3.0)
    assert m.state == "off" and m.since_s == 0.0 and m.transitions == 0 and not m.history
    with pytest.raises(StateTableError, match="'tick' is illegal in state 'off'"):
        StateMachine(TABLE, "off").fire("tick", 0.0)


def test_history_is_bounded_and_every_transition_counted():
    m = StateMachine(TABLE, "off", history_keep=3)
    for k in range(10):
        m.fire("press", float(k))
    assert m.transitions == 10 and [h[0] for h in m.history] == [7.0, 8.0, 9.0]
    none = StateMachine(TABLE, "off", history_keep=0)
    none.fire("press", 1.0)
    assert none.transitions == 1 and not none.history and none.since_s == 1.0


def test_the_table_is_the_owners_not_a_copy():
    table = dict(TABLE)
    m = StateMachine(table, "off")
    assert m.table is table


def test_the_three_machines_of_the_product_are_this_one():
    """The vehicle's modes, the station's link state and the radio's carrier sense."""
    mode = ModeMachine(Mode.CRUISE)
    link = LinkStateMachine()
    radio = RadioNetwork(["gcs", "A"], rng=np.random.default_rng(0)).modem("A")._radio
    assert all(isinstance(m, StateMachine) for m in (mode, link, radio))
    assert mode.fire(Event.SET_GUIDED, 1.0) is Mode.GUIDED and mode.history[0][0] == 1.0
    link.fire(LinkEvent.POSITION, 2.0)
    assert link.durations(3.0) == {"UNKNOWN": 2.0, "LIVE": 1.0, "STALE": 0.0, "FAILSAFE": 0.0}
    assert radio.state is RadioState.IDLE and radio.history.maxlen == 0
