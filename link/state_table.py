"""A state machine that is a table of data, in h11's style: the one class every layer uses.

The legal transitions are one dict ``(state, event) -> state``, given by the owner of the
machine; an event the table does not list for the current state raises the owner's error class
(a programming error in the caller: the callers decide which events to fire, and bad bytes are
counted before they become events). :class:`StateMachine` holds the current state, when it was
entered, and the latest transitions that changed it.

Three tables are written with it: the vehicle's flight modes and failsafe
(``firmware_model/firmware/mode.py``), the ground station's per-vehicle link state
(``gcs/link_state.py``) and the MU-2 radio's carrier-sense states (``link/radio/modem.py``).
It lives in ``link/``, the lowest layer, so that the station and the vehicle, which never import
each other, can both build on it. Sans-IO: the time of each event is passed in.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Hashable, Mapping
from typing import Generic, TypeVar

S = TypeVar("S", bound=Hashable)
E = TypeVar("E", bound=Hashable)

HISTORY_KEEP = 64  # transitions kept by default (all are counted)


class StateTableError(RuntimeError):
    """An event the table has no transition for in the current state."""


def _default_message(state, event) -> str:
    return f"event {event!r} is illegal in state {state!r}"


class StateMachine(Generic[S, E]):
    """The current state of one table, and its transitions.

    Parameters
    ----------
    transitions : mapping of (state, event) to state
        The whole machine; a pair missing here is illegal. Shared, not copied: the owner's
        module-level table is the machine.
    initial : state
    now_s : float
        Time of construction (the first ``since_s``).
    error : exception class
        Raised, with ``message(state, event)``, by :meth:`fire` on an illegal event; nothing
        changes then.
    message : callable (state, event) -> str
    history_keep : int
        How many of the latest state-changing transitions :attr:`history` keeps (0: none).

    Attributes
    ----------
    state : the current state
    since_s : float
        Time of the last transition into ``state`` (or of construction).
    history : deque of (now_s, from, event, to)
        The latest ``history_keep`` transitions that changed the state, for logs and tests:
        bounded, since the wire drives them (a flood of mode changes or heartbeats).
    transitions : int
        How many transitions changed the state in all.
    """

    __slots__ = ("table", "state", "since_s", "history", "transitions", "_error", "_message")

    def __init__(
        self,
        transitions: Mapping[tuple[S, E], S],
        initial: S,
        now_s: float = 0.0,
        *,
        error: type[Exception] = StateTableError,
        message: Callable[[S, E], str] = _default_message,
        history_keep: int = HISTORY_KEEP,
    ) -> None:
        self.table = transitions
        self.state = initial
        self.since_s = float(now_s)
        self.history: deque[tuple[float, S, E, S]] = deque(maxlen=history_keep)
        self.transitions = 0
        self._error = error
        self._message = message

    def can(self, event: E) -> bool:
        """Whether ``event`` is legal in the current state."""
        return (self.state, event) in self.table

    def fire(self, event: E, now_s: float) -> S:
        """Apply ``event`` at ``now_s``; return the new state. Raises the owner's error if the
        table has no transition for it here (and changes nothing)."""
        new = self.table.get((self.state, event))
        if new is None:
            raise self._error(self._message(self.state, event))
        if new is not self.state:
            if self.history.maxlen:
                self.history.append((float(now_s), self.state, event, new))
            self.transitions += 1
            self.since_s = float(now_s)
            self.state = new
        return new
