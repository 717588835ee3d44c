"""When the ground sends a vehicle its airspeed apart from its attitude: MAV_CMD_DO_CHANGE_SPEED.

Under command profile "ardupilot" (``link/wire/``, "Command profiles") SET_ATTITUDE_TARGET
carries roll and pitch, with THROTTLE_IGNORE set, and the airspeed U of Eq. 4 travels as a
MAV_CMD_DO_CHANGE_SPEED (``GCS_MAVLINK_Plane::handle_command_DO_CHANGE_SPEED`` in ArduPlane).
Why DO_CHANGE_SPEED and not a throttle in ``thrust``:

- ArduPlane's TECS then closes the speed loop on board, at its loop rate, on its airspeed
  sensor; a throttle from the ground would bypass TECS (``ModeGuided::update`` outputs a forced
  throttle directly) and close the speed loop through the link, at the guidance rate and its
  delay (1 Hz and 0.5 s over the MU-2), around an airframe whose throttle-to-speed gain the
  station does not know (the vehicle publishes its speed envelope, not its thrust curve);
- the airspeed changes slowly compared with the attitude, so a command only when it moved by
  more than a deadband costs little of the link.

The cost per command: an uplink COMMAND_LONG, a COMMAND_ACK and ArduPlane's "Set airspeed"
STATUSTEXT on the downlink. So a vehicle gets one when its commanded airspeed moved by more than
``deadband_mps`` from the last one sent (ArduPlane keeps the target in cm/s), or when the last
one is still unacknowledged, and at most once per ``interval_s``. The command and its answers are a
``gcs.command_retry.CommandRetry``, as every retried command of the ground. Sans-IO: times are given.
"""

from __future__ import annotations

import math

from gcs.command_retry import CommandRetry
from link import wire
from link.wire import mavlink

RATIO_MIN, RATIO_MAX = 0.8, 1.25  # assumed: a ground/air ratio outside is wind or a bad report
RATIO_SETTLE_S = 3.0  # assumed: TECS reaches a new airspeed target within this


class SpeedCommandState:
    """What the ground last told one vehicle of its airspeed: a DO_CHANGE_SPEED ``CommandRetry``."""

    def __init__(self, sysid: int) -> None:
        # no retry period of its own: the deadband and interval rule says when (SpeedCommands.due)
        self.retry = CommandRetry(mavlink.MAV_CMD_DO_CHANGE_SPEED, sysid, None)
        self.sent_mps: float | None = None  # the last airspeed sent

    @property
    def sent_s(self) -> float:  # when (-inf: never)
        return self.retry.sent_s

    @property
    def acked(self) -> bool:  # its COMMAND_ACK said ACCEPTED
        return self.retry.sent > 0 and not self.retry.pending

    @property
    def commands(self) -> int:  # DO_CHANGE_SPEED sent
        return self.retry.sent

    @property
    def accepted(self) -> int:
        return self.retry.results[mavlink.MAV_RESULT_ACCEPTED]

    @property
    def refused(self) -> int:  # COMMAND_ACK other than ACCEPTED
        return sum(self.retry.results.values()) - self.accepted


class SpeedCommands:
    """The deadband and interval rule of the module docstring, for the vehicles ``sysids``.

    Each vehicle's COMMAND_ACKs reach its ``retry`` by command id (``gcs/ground_handshake.py``):
    a refusal leaves it pending, so it is sent again after the interval.
    """

    def __init__(self, sysids, deadband_mps: float, interval_s: float, ratio_tau_s: float = 0.0) -> None:
        if not (math.isfinite(deadband_mps) and deadband_mps >= 0):
            raise ValueError(f"deadband_mps must be >= 0; got {deadband_mps!r}")
        if not (math.isfinite(interval_s) and interval_s >= 0):
            raise ValueError(f"interval_s must be >= 0; got {interval_s!r}")
        self.deadband_mps = float(deadband_mps)
        self.interval_s = float(interval_s)
        self.vehicles = [SpeedCommandState(s) for s in sysids]
        if not (math.isfinite(ratio_tau_s) and ratio_tau_s >= 0):
            raise ValueError(f"ratio_tau_s must be >= 0; got {ratio_tau_s!r}")
        self.ratio_tau_s = float(ratio_tau_s)
        n = len(self.vehicles)
        self.ratio = [1.0] * n  # each vehicle's ground speed / airspeed commanded, estimated
        self._ratio_t = [None] * n  # the time of validity of the report last used

    def airspeed_for(self, i: int, ground_mps: float, report, now_s: float) -> float:
        """The airspeed to send vehicle i for the ground speed ``ground_mps`` of Eq. 4: divided
        by its estimated ground/air ratio (``ratio_tau_s`` > 0; else unchanged).

        The ratio is filtered (first order, ``ratio_tau_s``) from each new ``report``
        (``gcs.ground_vehicle.PositionReport``) while an accepted airspeed is in force: the
        report's horizontal ground speed over that airspeed, within [RATIO_MIN, RATIO_MAX]."""
        if self.ratio_tau_s <= 0.0:
            return ground_mps
        s = self.vehicles[i]
        if report is not None and s.acked and s.sent_mps and now_s - s.sent_s > RATIO_SETTLE_S:
            t = report.time_station_s
            last = self._ratio_t[i]
            if last is None or t > last:
                vel = report.vel_ned_mps
                measured = min(max(math.hypot(vel[0], vel[1]) / s.sent_mps, RATIO_MIN), RATIO_MAX)
                # the first sample moves the prior (1) a tenth of the way
                alpha = 0.1 if last is None else min(1.0, (t - last) / self.ratio_tau_s)
                self.ratio[i] += alpha * (measured - self.ratio[i])
                self._ratio_t[i] = t
        return ground_mps / self.ratio[i]

    def due(self, i: int, airspeed_mps: float, now_s: float) -> bool:
        """True when vehicle i should be sent ``airspeed_mps`` now."""
        s = self.vehicles[i]
        if now_s - s.sent_s < self.interval_s - 1e-9:
            return False
        if s.sent_mps is None or not s.acked:
            return True
        return abs(airspeed_mps - s.sent_mps) > self.deadband_mps

    def send(self, i: int, mav, airspeed_mps: float, now_s: float):
        """The DO_CHANGE_SPEED for vehicle i (a pymavlink message), counted as sent."""
        s = self.vehicles[i]
        msg = s.retry.send(mav, now_s, *wire.change_speed_params(airspeed_mps))
        s.sent_mps = float(airspeed_mps)
        return msg

    def summary(self, i: int) -> dict:
        s = self.vehicles[i]
        out = {
            "speed_commands": s.commands,
            "speed_accepted": s.accepted,
            "speed_refused": s.refused,
            "speed_last_mps": s.sent_mps,
        }
        if self.ratio_tau_s > 0.0:  # the ground/air ratio estimate is in use
            out["speed_ratio"] = self.ratio[i]
        return out
