"""The ground station's per-vehicle link state, as a table of data (h11 style, on the one
table-driven machine, ``link.state_table.StateMachine``).

What the ground knows about each vehicle's link, decided only from what arrives on the wire
(``gcs/ground_intake.py`` fires the events; nothing here reads a clock or a socket):

- ``UNKNOWN``: no GLOBAL_POSITION_INT from the vehicle yet (a HEARTBEAT may have been heard).
  The formation cannot use it.
- ``LIVE``: position reports arrive; the latest is younger than the stale timeout
  (``GroundParams.stale_after_s``).
- ``STALE``: reports arrived once but none for the stale timeout. The station keeps
  dead-reckoning the last report (``gcs/formation.py``), so its error grows with the silence.
- ``FAILSAFE``: the vehicle's own HEARTBEAT says its command-loss failsafe is engaged
  (``system_status`` CRITICAL, ``link/wire/``): it flies wings level on its last heading at
  trim speed, whatever the ground sends, until a setpoint gets through.

Events:

- ``POSITION``: a GLOBAL_POSITION_INT from the vehicle was decoded.
- ``HEARTBEAT``: a HEARTBEAT that does not report the failsafe, from a vehicle that has
  reported a position at least once.
- ``HEARTBEAT_UNREPORTED``: the same from a vehicle that never has (heard first in its
  failsafe, e.g. after the station restarted, or a forged heartbeat): it goes back to
  ``UNKNOWN``, since there is no position to fly it with, nor any report to age.
- ``HEARTBEAT_FAILSAFE``: a HEARTBEAT that reports the failsafe.
- ``TIMEOUT``: the latest report is older than the stale timeout. Only legal in ``LIVE``: the
  timer runs there alone (an unknown vehicle has no report to age, a stale one has already
  timed out, a failsafe is the vehicle's word and outranks the link's silence).

Leaving ``FAILSAFE`` on a clean HEARTBEAT goes to ``LIVE``; the endpoint runs the stale check in
the same call, so a vehicle whose reports are old lands in ``STALE`` at once.

An event the table does not list for the current state raises :class:`LinkStateError`: that is
a bug in the caller, never a consequence of bytes (bad bytes are counted by the parser and
never become events).
"""

from __future__ import annotations

import enum

from link.state_table import StateMachine

HISTORY_KEEP = 64  # transitions kept per vehicle (the count of all of them is kept too)


class LinkStateError(RuntimeError):
    """An event that is not legal in the current link state."""


class LinkState(enum.Enum):
    UNKNOWN = "UNKNOWN"
    LIVE = "LIVE"
    STALE = "STALE"
    FAILSAFE = "FAILSAFE"


class LinkEvent(enum.Enum):
    POSITION = "POSITION"
    HEARTBEAT = "HEARTBEAT"
    HEARTBEAT_UNREPORTED = "HEARTBEAT_UNREPORTED"
    HEARTBEAT_FAILSAFE = "HEARTBEAT_FAILSAFE"
    TIMEOUT = "TIMEOUT"


S, E = LinkState, LinkEvent

#: The whole machine. A (state, event) pair missing here is illegal.
TRANSITIONS: dict[tuple[LinkState, LinkEvent], LinkState] = {
    (S.UNKNOWN, E.POSITION): S.LIVE,
    (S.UNKNOWN, E.HEARTBEAT_UNREPORTED): S.UNKNOWN,  # heard, but no position to fly it with yet
    (S.UNKNOWN, E.HEARTBEAT_FAILSAFE): S.FAILSAFE,
    (S.LIVE, E.POSITION): S.LIVE,
    (S.LIVE, E.HEARTBEAT): S.LIVE,
    (S.LIVE, E.HEARTBEAT_FAILSAFE): S.FAILSAFE,
    (S.LIVE, E.TIMEOUT): S.STALE,
    (S.STALE, E.POSITION): S.LIVE,
    (S.STALE, E.HEARTBEAT): S.STALE,  # the heartbeat gets through, the positions do not
    (S.STALE, E.HEARTBEAT_FAILSAFE): S.FAILSAFE,
    (S.FAILSAFE, E.POSITION): S.FAILSAFE,  # still its word until a heartbeat says otherwise
    (S.FAILSAFE, E.HEARTBEAT_FAILSAFE): S.FAILSAFE,
    (S.FAILSAFE, E.HEARTBEAT): S.LIVE,  # then the stale check runs (see module docstring)
    (S.FAILSAFE, E.HEARTBEAT_UNREPORTED): S.UNKNOWN,  # out of failsafe, but never a position
}

#: States whose report timer runs.
TIMER_RUNNING = frozenset({S.LIVE})
#: States in which the vehicle has a position the station can fly it with.
HAS_POSITION = frozenset({S.LIVE, S.STALE, S.FAILSAFE})

del S, E


def _illegal(state: LinkState, event: LinkEvent) -> str:
    return f"link event {event.name} is illegal in state {state.name}"


class LinkStateMachine(StateMachine[LinkState, LinkEvent]):
    """One vehicle's link state, its history, and the time spent in each state.

    Attributes
    ----------
    state : LinkState
    since_s : float
        Time of the last change of state (or of construction).
    history : deque of (now_s, from, event, to)
        The latest ``HISTORY_KEEP`` transitions that changed the state, for the summary and
        tests: bounded, since the wire (a flood of alternating heartbeats) drives them.
    transitions : int
        How many transitions changed the state in all.
    time_in_s : dict of LinkState to float
        Seconds spent in each state up to the latest event (:meth:`durations`).
    """

    def __init__(self, now_s: float = 0.0, initial: LinkState = LinkState.UNKNOWN) -> None:
        if not isinstance(initial, LinkState):
            raise TypeError(f"initial link state must be a LinkState; got {initial!r}")
        super().__init__(
            TRANSITIONS, initial, now_s, error=LinkStateError, message=_illegal, history_keep=HISTORY_KEEP
        )
        self.time_in_s = {s: 0.0 for s in LinkState}
        self._t_last = float(now_s)

    def fire(self, event: LinkEvent, now_s: float) -> LinkState:
        """Apply ``event``; return the new state. Raises LinkStateError if it is illegal here."""
        old = self.state
        new = super().fire(event, now_s)
        self._account(now_s, old)
        return new

    def _account(self, now_s: float, state: LinkState) -> None:
        """Add the time since the last event to ``state``'s (the state held until ``now_s``)."""
        now_s = float(now_s)
        if now_s > self._t_last:
            self.time_in_s[state] += now_s - self._t_last
            self._t_last = now_s

    def durations(self, now_s: float) -> dict[str, float]:
        """Seconds spent in each state up to ``now_s``."""
        self._account(now_s, self.state)
        return {s.name: t for s, t in self.time_in_s.items()}
