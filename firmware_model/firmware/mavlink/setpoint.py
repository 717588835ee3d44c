"""SET_ATTITUDE_TARGET intake: the station's guidance setpoints, read as the vehicle's command
profile reads them (``link/wire/``, "Command profiles"), decoded by ``link.wire.Setpoint``.

Accepted only in GUIDED or its failsafe hold (``mode.ACCEPTS_SETPOINTS``; the endpoint has
checked the addressing). Profile "paper": the quaternion becomes (phi, theta, psi) and the thrust
(``thrust_body[0]`` with THRUST_BODY_SET) the commanded airspeed (``wire.thrust_to_airspeed``),
each kept as it was when the type_mask ignores it; handed to ``VehicleBatch.set_setpoint``, whose
command shaper turns them into servo references. Profile "ardupilot": each angle as
``wire.ardupilot_axes`` selects it, ``thrust`` a throttle forced for GUIDED_TIMEOUT, the airspeed
untouched (it is MAV_CMD_DO_CHANGE_SPEED's, ``commands.py``).
"""

from __future__ import annotations

import math

from firmware_model.firmware.mavlink.navigation import Navigation
from firmware_model.firmware.mode import ACCEPTS_SETPOINTS, Event, ModeMachine
from link import wire


def command_profile(batch, index: int) -> str:
    """Vehicle ``index``'s command profile (``VehicleBatch.command_profiles``; "paper" for a
    batch that has none)."""
    profiles = getattr(batch, "command_profiles", None)
    return profiles[index] if profiles else "paper"


class SetpointIntake:
    """Takes SET_ATTITUDE_TARGET for vehicle ``index`` of ``batch``.

    ``last_latency_s``: from the latest applied setpoint's ``time_boot_ms`` to the tick that
    uses it (its latency when the two clocks agree, as on the bench); None before the first.

    Parameters
    ----------
    batch, index : the vehicle (``setpoint``, ``set_setpoint``, ``set_forced_throttle``, ``dt_s``,
        ``command_profiles``)
    mode : ModeMachine
        Refused setpoints are fired at it too (a legal no-op).
    navigation : Navigation
        Told of every applied setpoint (the failsafe timer and its resumption).
    counters : dict
        The endpoint's (``setpoints_applied``, ``setpoint_not_guided``, ``bad_setpoints``,
        ``empty_setpoints``, ``thrust_clamped``).
    now_s : float
        Start time.
    """

    def __init__(
        self,
        batch,
        index: int,
        mode: ModeMachine,
        navigation: Navigation,
        counters: dict[str, int],
        now_s: float,
    ) -> None:
        self.batch = batch
        self.index = index
        self.mode = mode
        self.navigation = navigation
        self.counters = counters
        self._sent_s = now_s  # the latest setpoint's time_boot_ms, on the sender's clock
        self.last_latency_s: float | None = None

    def on_set_attitude_target(self, msg, now_s: float) -> None:
        if self.mode.state not in ACCEPTS_SETPOINTS:
            self.counters["setpoint_not_guided"] += 1
            self.mode.fire(Event.SETPOINT, now_s)  # legal and changes nothing: refused
            return
        sp = wire.Setpoint.from_msg(msg)
        self._sent_s = sp.time_s  # the sender's clock (the bench shares it)
        if command_profile(self.batch, self.index) == "ardupilot":
            self._take_ardupilot(sp, now_s)
        else:
            self._take_paper(sp, now_s)

    def _take_paper(self, sp: wire.Setpoint, now_s: float) -> None:
        """Command profile "paper": attitude and airspeed, each unless the type_mask ignores it."""
        if not (sp.uses_attitude or sp.uses_thrust):
            self.counters["empty_setpoints"] += 1
            return
        U, phi, theta, psi = self.batch.setpoint(self.index)
        try:
            if sp.uses_attitude:
                phi, theta, psi = sp.euler_rad()
            if sp.uses_thrust:
                thrust = sp.commanded_thrust()
                if not math.isfinite(thrust):
                    raise ValueError("thrust is not finite")
                if not 0.0 <= thrust <= 1.0:
                    self.counters["thrust_clamped"] += 1
                U = wire.thrust_to_airspeed(thrust)
        except ValueError:
            self.counters["bad_setpoints"] += 1
            return
        self.batch.set_setpoint(self.index, U, phi, theta, psi)
        self._taken(psi, now_s)

    def _take_ardupilot(self, sp: wire.Setpoint, now_s: float) -> None:
        """Command profile "ardupilot": SET_ATTITUDE_TARGET as ArduPlane reads it
        (``GCS_MAVLINK_Plane::handle_set_attitude_target``): each angle as
        ``wire.ardupilot_axes`` selects it, ``thrust`` a throttle fraction forced for
        GUIDED_TIMEOUT (``VehicleBatch.set_forced_throttle``), body rates and thrust_body never
        read; the airspeed target is DO_CHANGE_SPEED's, untouched here."""
        axes = wire.ardupilot_axes(sp.type_mask)
        if not (axes.roll or axes.pitch or axes.yaw or axes.throttle):
            self.counters["empty_setpoints"] += 1
            return
        U, phi, theta, psi = self.batch.setpoint(self.index)
        try:
            if axes.roll or axes.pitch or axes.yaw:
                q_phi, q_theta, q_psi = sp.euler_rad()
                phi = q_phi if axes.roll else phi
                theta = q_theta if axes.pitch else theta
                psi = q_psi if axes.yaw else psi
            if axes.throttle:
                throttle = wire.thrust_to_throttle(sp.thrust)
                if throttle != sp.thrust:
                    self.counters["thrust_clamped"] += 1
        except ValueError:
            self.counters["bad_setpoints"] += 1
            return
        self.batch.set_setpoint(self.index, U, phi, theta, psi)
        if axes.throttle:
            self.batch.set_forced_throttle(self.index, throttle, now_s)
        self._taken(psi, now_s)

    def _taken(self, psi: float, now_s: float) -> None:
        """A valid setpoint was applied (either profile)."""
        self.counters["setpoints_applied"] += 1
        # from the setpoint's time_boot_ms to its use: its latency when the two clocks agree
        self.last_latency_s = now_s + self.batch.dt_s - self._sent_s  # used by the next tick
        self.navigation.setpoint_taken(psi, now_s)
