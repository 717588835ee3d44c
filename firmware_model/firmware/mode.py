"""The vehicle's flight-mode and command-loss failsafe state machine, as a table of data.

Written in h11's style on the one table-driven machine, ``link.state_table.StateMachine``: the
legal transitions are one dict ``(state, event) -> state``, and an event the table does not
list for the current state raises :class:`ModeError` (a programming
error in the caller, never a consequence of bytes on the wire: the endpoint decides which events
to fire, and bad wire input is counted there before it gets here).

States (what the HEARTBEAT says about each is the wire contract's, ``link/wire/``):

- ``CRUISE``: not under guidance. The vehicle holds its current setpoint (at start: trim speed,
  wings level, initial heading). Setpoints are refused, as ArduPlane accepts
  SET_ATTITUDE_TARGET only in GUIDED.
- ``GUIDED``: flying the ground station's SET_ATTITUDE_TARGET setpoints.
- ``FAILSAFE``: GUIDED, but no valid setpoint for the failsafe timeout, with the failsafe action
  "continue" (``FS_LONG_ACTN`` 0, ``params.py``): wings level, the last commanded heading,
  AIRSPEED_CRUISE. A new valid setpoint resumes GUIDED.
- ``LOITER``: circle the point where the mode was entered at WP_LOITER_RAD (``loiter.py``).
- ``RTL``: fly to home (the fleet origin, HOME_POSITION) and circle it at WP_LOITER_RAD.

LOITER and RTL are flown by the firmware's own navigation and refuse setpoints, as ArduPlane
does; they are entered by a mode change or by the command-loss failsafe (``FS_LONG_ACTN`` 2 /
1). Entered by the failsafe, they stay until the next mode change, as ArduPlane's long failsafe
does: only FAILSAFE resumes on the next setpoint. :attr:`ModeMachine.failsafe` is true from a
failsafe event until the next mode change (or, in FAILSAFE, the next setpoint).

Events:

- ``SET_GUIDED`` / ``SET_CRUISE`` / ``SET_LOITER`` / ``SET_RTL``: a mode change (DO_SET_MODE,
  SET_MODE) that was accepted. Legal in every state.
- ``SETPOINT``: a valid setpoint addressed to this vehicle arrived.
- ``SETPOINT_TIMEOUT`` / ``SETPOINT_TIMEOUT_LOITER`` / ``SETPOINT_TIMEOUT_RTL``: GUIDED and the last
  valid setpoint (or the switch to GUIDED) is older than the timeout; which one the endpoint fires
  is the failsafe action (``FS_LONG_ACTN`` 0, 2, 1). Only legal in GUIDED: there is no timer in the
  other states.
"""

from __future__ import annotations

import enum

from link.state_table import StateMachine


class ModeError(RuntimeError):
    """An event that is not legal in the current state."""


class Mode(enum.Enum):
    CRUISE = "CRUISE"
    GUIDED = "GUIDED"
    FAILSAFE = "FAILSAFE"
    LOITER = "LOITER"
    RTL = "RTL"


class Event(enum.Enum):
    SET_GUIDED = "SET_GUIDED"
    SET_CRUISE = "SET_CRUISE"
    SET_LOITER = "SET_LOITER"
    SET_RTL = "SET_RTL"
    SETPOINT = "SETPOINT"
    SETPOINT_TIMEOUT = "SETPOINT_TIMEOUT"
    SETPOINT_TIMEOUT_LOITER = "SETPOINT_TIMEOUT_LOITER"
    SETPOINT_TIMEOUT_RTL = "SETPOINT_TIMEOUT_RTL"


HISTORY_KEEP = 64  # mode transitions kept (all are counted)

#: The whole machine. A (state, event) pair missing here is illegal.
TRANSITIONS: dict[tuple[Mode, Event], Mode] = {
    (Mode.CRUISE, Event.SET_GUIDED): Mode.GUIDED,
    (Mode.CRUISE, Event.SET_CRUISE): Mode.CRUISE,
    (Mode.CRUISE, Event.SET_LOITER): Mode.LOITER,
    (Mode.CRUISE, Event.SET_RTL): Mode.RTL,
    (Mode.CRUISE, Event.SETPOINT): Mode.CRUISE,  # refused (not guided); the endpoint counts it
    (Mode.GUIDED, Event.SET_GUIDED): Mode.GUIDED,  # restarts the setpoint timer
    (Mode.GUIDED, Event.SET_CRUISE): Mode.CRUISE,
    (Mode.GUIDED, Event.SET_LOITER): Mode.LOITER,
    (Mode.GUIDED, Event.SET_RTL): Mode.RTL,
    (Mode.GUIDED, Event.SETPOINT): Mode.GUIDED,
    (Mode.GUIDED, Event.SETPOINT_TIMEOUT): Mode.FAILSAFE,
    (Mode.GUIDED, Event.SETPOINT_TIMEOUT_LOITER): Mode.LOITER,
    (Mode.GUIDED, Event.SETPOINT_TIMEOUT_RTL): Mode.RTL,
    (Mode.FAILSAFE, Event.SETPOINT): Mode.GUIDED,  # resume on new setpoints
    (Mode.FAILSAFE, Event.SET_GUIDED): Mode.GUIDED,  # operator re-selects GUIDED: timer restarts
    (Mode.FAILSAFE, Event.SET_CRUISE): Mode.CRUISE,  # operator takes the vehicle out of guidance
    (Mode.FAILSAFE, Event.SET_LOITER): Mode.LOITER,
    (Mode.FAILSAFE, Event.SET_RTL): Mode.RTL,
    (Mode.LOITER, Event.SET_GUIDED): Mode.GUIDED,
    (Mode.LOITER, Event.SET_CRUISE): Mode.CRUISE,
    (Mode.LOITER, Event.SET_LOITER): Mode.LOITER,  # re-selected: a new centre where it is now
    (Mode.LOITER, Event.SET_RTL): Mode.RTL,
    (Mode.LOITER, Event.SETPOINT): Mode.LOITER,  # refused, as in CRUISE
    (Mode.RTL, Event.SET_GUIDED): Mode.GUIDED,
    (Mode.RTL, Event.SET_CRUISE): Mode.CRUISE,
    (Mode.RTL, Event.SET_LOITER): Mode.LOITER,
    (Mode.RTL, Event.SET_RTL): Mode.RTL,
    (Mode.RTL, Event.SETPOINT): Mode.RTL,  # refused, as in CRUISE
}

#: States in which SET_ATTITUDE_TARGET is applied to the vehicle.
ACCEPTS_SETPOINTS = frozenset({Mode.GUIDED, Mode.FAILSAFE})
#: States with a running command-loss timer.
TIMER_RUNNING = frozenset({Mode.GUIDED})
#: States flown by the firmware's own navigation (``loiter.py``), not by setpoints.
NAVIGATES = frozenset({Mode.LOITER, Mode.RTL})
#: Accepted mode changes (the operator's, or a ground station's).
MODE_EVENTS = frozenset({Event.SET_GUIDED, Event.SET_CRUISE, Event.SET_LOITER, Event.SET_RTL})
#: The command-loss failsafe's events, one per action.
FAILSAFE_EVENTS = frozenset(
    {Event.SETPOINT_TIMEOUT, Event.SETPOINT_TIMEOUT_LOITER, Event.SETPOINT_TIMEOUT_RTL}
)


def _illegal(state: Mode, event: Event) -> str:
    return f"event {event.name} is illegal in mode {state.name}"


class ModeMachine(StateMachine[Mode, Event]):
    """The current mode and its transitions; sans-IO (the endpoint passes ``now_s``).

    Attributes
    ----------
    state : Mode
    since_s : float
        Time of the last transition into ``state`` (or of construction).
    history : deque of (now_s, from, event, to)
        The latest ``HISTORY_KEEP`` transitions that changed the state, for logs and tests:
        bounded, since the wire (a flood of mode changes) drives them; ``transitions`` counts all.
    """

    def __init__(self, initial: Mode = Mode.CRUISE, now_s: float = 0.0) -> None:
        if not isinstance(initial, Mode):
            raise ValueError(f"initial mode must be a Mode; got {initial!r}")
        super().__init__(
            TRANSITIONS, initial, now_s, error=ModeError, message=_illegal, history_keep=HISTORY_KEEP
        )
        self._failsafe_entry = False  # the state was entered by a failsafe event

    def fire(self, event: Event, now_s: float) -> Mode:
        """Apply ``event``; return the new state. Raises ModeError if it is illegal here."""
        old = self.state
        new = super().fire(event, now_s)
        if event in FAILSAFE_EVENTS:
            self._failsafe_entry = True
        elif event in MODE_EVENTS or new is not old:
            self._failsafe_entry = False  # a mode change, or FAILSAFE resumed by a setpoint
        return new

    @property
    def guided(self) -> bool:
        """Under ground-station guidance (GUIDED or its failsafe)."""
        return self.state in ACCEPTS_SETPOINTS

    @property
    def failsafe(self) -> bool:
        """In the command-loss failsafe: FAILSAFE, or a LOITER / RTL the failsafe chose (until
        the next mode change)."""
        return self.state is Mode.FAILSAFE or self._failsafe_entry

    @property
    def navigating(self) -> bool:
        """Flown by the firmware's own navigation (LOITER, RTL)."""
        return self.state in NAVIGATES
