"""One COMMAND_LONG to one vehicle, retried until it is answered: :class:`CommandRetry`, sans-IO.

Every command the ground retries goes through this one class, as every COMMAND_LONG of MAVSDK
goes through its ``MavlinkCommandSender`` (command, target, retries, timeout, a result matched
to the command by its id):

==========================  ==========================================  ======================
command                     sent by                                     retried
==========================  ==========================================  ======================
MAV_CMD_DO_SET_MODE         ``gcs/ground_handshake.py`` (GUIDED)        every ``mode_retry_s``
MAV_CMD_SET_MESSAGE_INTERVAL  ``gcs/ground_handshake.py`` (position     at whole position
                            stream rate)                                periods (its phase)
MAV_CMD_REQUEST_MESSAGE     ``gcs/ground_handshake.py`` (ATTITUDE       every ``mode_retry_s``
                            clock probes)
MAV_CMD_DO_CHANGE_SPEED     ``gcs/speed_command.py`` (profile           after ``interval_s``
                            "ardupilot")                                while unacknowledged
==========================  ==========================================  ======================

What is MAVSDK's and what is not:

- the target (sysid, compid) and the command id are fixed per instance; a COMMAND_ACK is this
  command's answer when its ``command`` field is this command id (:meth:`CommandRetry.answer`);
- ``confirmation`` counts the retransmissions (0 the first time, at most 255), as the MAVLink
  command protocol asks, except for a request whose every transmission asks anew (the clock
  probes: each answer is another sample, so each request is a first one, confirmation 0);
- the timeout is the retry period; there is no retry limit: a service retries until it has
  what it asked for or stops the retry itself (``stop``), because a vehicle out of range for a
  minute must still be asked for GUIDED when it comes back, where MAVSDK gives up after 3;
- the result is kept (``result``, the latest MAV_RESULT, and ``results``, every one counted);
  ``pending`` is True from a transmission until an ACCEPTED answer (or the service's
  ``close``): a refusal leaves it pending, so it is retried.

Nothing here reads a clock: ``now_s`` is given.
"""

from __future__ import annotations

import math
from collections import Counter

from link import wire

_EPS_S = 1e-9  # a retry due "at" now_s is due (times are sums of float periods)
_PARAMS = 7  # COMMAND_LONG param1..param7
_CONFIRMATION_MAX = 255  # uint8


class CommandRetry:
    """A COMMAND_LONG ``command`` to ``target_system``, retried every ``timeout_s``.

    Parameters
    ----------
    command : int
        MAV_CMD id: the COMMAND_ACKs it matches.
    target_system, target_component : int
    timeout_s : float or None
        The retry period; None: the service decides when (it reads ``sent_s``).
    first_s : float
        When the first transmission is due (``math.inf``: not scheduled).
    count_confirmation : bool
        ``confirmation`` = transmissions so far (True), or always 0 (every request a new one).
    keep_phase : bool
        The next transmission is due a whole number of ``timeout_s`` after the first (True:
        a vehicle that applies a stream request on receipt keeps its slot), or ``timeout_s``
        after this one (False).
    """

    def __init__(
        self,
        command: int,
        target_system: int,
        timeout_s: float | None,
        *,
        first_s: float = 0.0,
        target_component: int = wire.VEHICLE_COMPID,
        count_confirmation: bool = True,
        keep_phase: bool = False,
    ) -> None:
        if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"timeout_s must be a finite number > 0 or None; got {timeout_s!r}")
        self.command = int(command)
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.timeout_s = timeout_s
        self.count_confirmation = count_confirmation
        self.keep_phase = keep_phase
        self.next_s = float(first_s)  # when the next transmission is due; inf: none
        self.sent = 0  # transmissions
        self.sent_s = -math.inf  # the latest one's time
        self.pending = False  # a transmission awaits its ACCEPTED
        self.result: int | None = None  # the latest answer's MAV_RESULT
        self.results: Counter = Counter()  # MAV_RESULT -> answers

    @property
    def stopped(self) -> bool:
        """No transmission is scheduled."""
        return self.next_s == math.inf

    def due(self, now_s: float) -> bool:
        """Is a transmission due at ``now_s``?"""
        return now_s + _EPS_S >= self.next_s

    def send(self, mav, now_s: float, *params: float):
        """The COMMAND_LONG to transmit now (a pymavlink message); counts it and schedules the next.

        ``params``: param1, param2, ... (the rest are 0).
        """
        if len(params) > _PARAMS:
            raise ValueError(f"COMMAND_LONG has {_PARAMS} params; got {len(params)}")
        confirmation = min(self.sent, _CONFIRMATION_MAX) if self.count_confirmation else 0
        msg = mav.command_long_encode(
            self.target_system,
            self.target_component,
            self.command,
            confirmation,
            *params,
            *(0.0,) * (_PARAMS - len(params)),
        )
        self.sent += 1
        self.sent_s = now_s
        self.pending = True
        if self.timeout_s is not None:
            if self.keep_phase:
                while self.next_s <= now_s + _EPS_S:
                    self.next_s += self.timeout_s
            else:
                self.next_s = now_s + self.timeout_s
        return msg

    def answer(self, msg) -> int | None:
        """A COMMAND_ACK: its MAV_RESULT if it answers this command (by command id), else None."""
        if msg.command != self.command:
            return None
        result = int(msg.result)
        self.result = result
        self.results[result] += 1
        if result == wire.mavlink.MAV_RESULT_ACCEPTED:
            self.pending = False
        return result

    def close(self) -> None:
        """What was asked for has happened another way (e.g. a HEARTBEAT shows the mode)."""
        self.pending = False

    def stop(self) -> None:
        """Nothing more to send."""
        self.next_s = math.inf

    def expedite(self, now_s: float) -> None:
        """The next transmission is due no later than ``now_s``."""
        self.next_s = min(self.next_s, now_s)
