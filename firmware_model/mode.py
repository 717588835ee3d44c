"""The vehicle's flight-mode and command-loss failsafe state machine, as a table of data.

Written in h11's style: the legal transitions are one dict ``(state, event) -> state``, and an
event the table does not list for the current state raises :class:`ModeError` (a programming
error in the caller, never a consequence of bytes on the wire: the endpoint decides which events
to fire, and bad wire input is counted there before it gets here).

States (what the HEARTBEAT says about each is the wire contract's, ``link/wire.py``):

- ``CRUISE``: not under guidance. The vehicle holds its current setpoint (at start: trim speed,
  wings level, initial heading). Setpoints are refused, as ArduPlane accepts
  SET_ATTITUDE_TARGET only in GUIDED.
- ``GUIDED``: flying the ground station's SET_ATTITUDE_TARGET setpoints.
- ``FAILSAFE``: GUIDED, but no valid setpoint for the failsafe timeout: wings level, the last
  commanded heading, trim speed. A new valid setpoint resumes GUIDED.

Events:

- ``SET_GUIDED`` / ``SET_CRUISE``: a mode change (DO_SET_MODE, SET_MODE) that was accepted.
- ``SETPOINT``: a valid setpoint addressed to this vehicle arrived.
- ``SETPOINT_TIMEOUT``: GUIDED and the last valid setpoint (or the switch to GUIDED) is older than
  the timeout. Only legal in GUIDED: there is no timer in the other states.
"""

from __future__ import annotations

import enum


class ModeError(RuntimeError):
    """An event that is not legal in the current state."""


class Mode(enum.Enum):
    CRUISE = "CRUISE"
    GUIDED = "GUIDED"
    FAILSAFE = "FAILSAFE"


class Event(enum.Enum):
    SET_GUIDED = "SET_GUIDED"
    SET_CRUISE = "SET_CRUISE"
    SETPOINT = "SETPOINT"
    SETPOINT_TIMEOUT = "SETPOINT_TIMEOUT"


#: The whole machine. A (state, event) pair missing here is illegal.
TRANSITIONS: dict[tuple[Mode, Event], Mode] = {
    (Mode.CRUISE, Event.SET_GUIDED): Mode.GUIDED,
    (Mode.CRUISE, Event.SET_CRUISE): Mode.CRUISE,
    (Mode.CRUISE, Event.SETPOINT): Mode.CRUISE,  # refused (not guided); the endpoint counts it
    (Mode.GUIDED, Event.SET_GUIDED): Mode.GUIDED,  # restarts the setpoint timer
    (Mode.GUIDED, Event.SET_CRUISE): Mode.CRUISE,
    (Mode.GUIDED, Event.SETPOINT): Mode.GUIDED,
    (Mode.GUIDED, Event.SETPOINT_TIMEOUT): Mode.FAILSAFE,
    (Mode.FAILSAFE, Event.SETPOINT): Mode.GUIDED,  # resume on new setpoints
    (Mode.FAILSAFE, Event.SET_GUIDED): Mode.GUIDED,  # operator re-selects GUIDED: timer restarts
    (Mode.FAILSAFE, Event.SET_CRUISE): Mode.CRUISE,  # operator takes the vehicle out of guidance
}

#: States in which SET_ATTITUDE_TARGET is applied to the vehicle.
ACCEPTS_SETPOINTS = frozenset({Mode.GUIDED, Mode.FAILSAFE})
#: States with a running command-loss timer.
TIMER_RUNNING = frozenset({Mode.GUIDED})


class ModeMachine:
    """The current mode and its transitions; sans-IO (the endpoint passes ``now_s``).

    Attributes
    ----------
    state : Mode
    since_s : float
        Time of the last transition into ``state`` (or of construction).
    history : list of (now_s, from, event, to)
        Every transition that changed the state, for logs and tests.
    """

    def __init__(self, initial: Mode = Mode.CRUISE, now_s: float = 0.0) -> None:
        if not isinstance(initial, Mode):
            raise ValueError(f"initial mode must be a Mode; got {initial!r}")
        self.state = initial
        self.since_s = float(now_s)
        self.history: list[tuple[float, Mode, Event, Mode]] = []

    def can(self, event: Event) -> bool:
        return (self.state, event) in TRANSITIONS

    def fire(self, event: Event, now_s: float) -> Mode:
        """Apply ``event``; return the new state. Raises ModeError if it is illegal here."""
        try:
            new = TRANSITIONS[(self.state, event)]
        except KeyError:
            raise ModeError(f"event {event.name} is illegal in mode {self.state.name}") from None
        if new is not self.state:
            self.history.append((float(now_s), self.state, event, new))
            self.since_s = float(now_s)
        self.state = new
        return new

    @property
    def guided(self) -> bool:
        """Under ground-station guidance (GUIDED or its failsafe)."""
        return self.state in ACCEPTS_SETPOINTS

    @property
    def failsafe(self) -> bool:
        return self.state is Mode.FAILSAFE
