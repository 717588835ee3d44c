"""What the vehicle flies when the station is not steering it, and the mode changes that choose it.

- Mode requests (DO_SET_MODE, SET_MODE): ``custom_mode`` ArduPlane's number (GUIDED 15, CRUISE
  7, LOITER 12, RTL 11) with CUSTOM_MODE_ENABLED, or GUIDED_ENABLED alone; LOITER and RTL are
  refused without a GPS fix, as ArduPlane refuses position modes without one.
- The command-loss failsafe: in GUIDED with no valid setpoint for FS_LONG_TIMEOUT, the action
  FS_LONG_ACTN: 0 wings level, the last commanded heading, AIRSPEED_CRUISE and trim pitch
  (resumed by the next valid setpoint); 1 RTL, 2 LOITER (kept until the next mode change).
- LOITER and RTL: the firmware's own navigation (``loiter.py``) turns the circle into heading
  and pitch setpoints, at AIRSPEED_CRUISE and the height where the mode was entered; LOITER
  circles where it was entered, RTL circles home (the fleet origin), both at WP_LOITER_RAD.

The mode machine itself is ``firmware/mode.py``; this service fires its events.
"""

from __future__ import annotations

import math

from firmware_model.firmware.loiter import LoiterNavigator, LoiterTarget, height_hold_pitch
from firmware_model.firmware.mavlink.outbox import Outbox
from firmware_model.firmware.mode import Event, Mode, ModeMachine
from link import wire
from link.wire import mavlink

#: custom_mode number -> the mode-change event (DO_SET_MODE / SET_MODE with CUSTOM_MODE_ENABLED)
MODE_REQUESTS = {
    wire.CUSTOM_MODE_GUIDED: Event.SET_GUIDED,
    wire.CUSTOM_MODE_CRUISE: Event.SET_CRUISE,
    wire.CUSTOM_MODE_LOITER: Event.SET_LOITER,
    wire.CUSTOM_MODE_RTL: Event.SET_RTL,
}
#: FS_LONG_ACTN -> the failsafe event (params.py: 0 continue = wings level, 1 RTL, 2 LOITER)
FAILSAFE_ACTIONS = {
    0: Event.SETPOINT_TIMEOUT,
    1: Event.SETPOINT_TIMEOUT_RTL,
    2: Event.SETPOINT_TIMEOUT_LOITER,
}


class Navigation:
    """Mode changes, the failsafe timer and LOITER / RTL for vehicle ``index`` of ``batch``.

    Its tunables are parameters (``params.py``, through the endpoint): ``failsafe_timeout_s``
    (FS_LONG_TIMEOUT), ``failsafe_action`` (FS_LONG_ACTN), ``loiter_radius_m`` (WP_LOITER_RAD),
    ``cruise_speed_mps`` (AIRSPEED_CRUISE). ``nav`` is the LOITER / RTL navigator when flying one.

    Parameters
    ----------
    batch, index : the vehicle (``setpoint``, ``set_setpoint``, ``latest_fix``, ``trim_speed_mps``,
        ``shaper``)
    mode : ModeMachine
        The vehicle's mode, shared with the services that read it.
    outbox : Outbox
        For the STATUSTEXT announcements.
    counters : dict
        The endpoint's (``failsafe_engaged``, ``failsafe_cleared``).
    failsafe_timeout_s, failsafe_action, loiter_radius_m : the tunables' start values
        (``EndpointParams``).
    now_s : float
        Start time: the failsafe timer's reference when the vehicle starts in GUIDED.
    """

    def __init__(
        self,
        batch,
        index: int,
        mode: ModeMachine,
        outbox: Outbox,
        counters: dict[str, int],
        failsafe_timeout_s: float,
        failsafe_action: int,
        loiter_radius_m: float,
        now_s: float,
    ) -> None:
        self.batch = batch
        self.index = index
        self.mode = mode
        self.outbox = outbox
        self.counters = counters
        _U0, _phi0, theta0, psi0 = batch.setpoint(index)
        self.trim_theta_rad = theta0  # the batch starts trimmed: its first pitch setpoint is trim
        self.last_psi_rad = psi0  # the last commanded heading: the wings-level failsafe keeps it
        self.failsafe_timeout_s = failsafe_timeout_s  # FS_LONG_TIMEOUT
        self.failsafe_action = failsafe_action  # FS_LONG_ACTN
        self.loiter_radius_m = loiter_radius_m  # WP_LOITER_RAD
        self.cruise_speed_mps = batch.trim_speed_mps  # AIRSPEED_CRUISE
        self.nav: LoiterNavigator | None = None  # LOITER / RTL navigation, when flying one
        self._nav_height_m: float | None = None  # the height LOITER / RTL holds (where it was
        # entered; None: entered before any fix, the first fix's height is then held)
        self._timer_ref_s = now_s  # last valid setpoint, or the switch into GUIDED

    # -- events from the other services -------------------------------------------------------
    def request_mode(self, base_mode: float, custom_mode: float, now_s: float) -> int:
        """A mode change (DO_SET_MODE params 1-2, or SET_MODE's fields): its MAV_RESULT."""
        base = int(base_mode) if math.isfinite(base_mode) else 0
        if base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            custom = int(custom_mode) if math.isfinite(custom_mode) else -1
            event = MODE_REQUESTS.get(custom)
        elif base & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED:
            event = Event.SET_GUIDED  # base-mode-only request (pymavlink set_mode_flag)
        else:
            event = None
        if event is None:
            self.outbox.statustext(
                mavlink.MAV_SEVERITY_WARNING,
                f"Mode change refused: base {base} custom {custom_mode:g}",
                now_s,
            )
            return mavlink.MAV_RESULT_DENIED
        if event in (Event.SET_LOITER, Event.SET_RTL) and self.batch.latest_fix(self.index) is None:
            self.outbox.statustext(
                mavlink.MAV_SEVERITY_WARNING, f"Mode {event.name[4:]} refused: no GPS fix", now_s
            )
            return mavlink.MAV_RESULT_DENIED  # as ArduPlane refuses position modes without one
        was_failsafe = self.mode.failsafe
        new = self.mode.fire(event, now_s)
        if new is Mode.GUIDED:
            self._timer_ref_s = now_s  # the setpoint timer starts at the switch
        self._start_navigation(now_s)
        if was_failsafe and not self.mode.failsafe:
            self.counters["failsafe_cleared"] += 1
            self.outbox.statustext(mavlink.MAV_SEVERITY_NOTICE, f"Failsafe cleared: mode {new.name}", now_s)
        return mavlink.MAV_RESULT_ACCEPTED

    def setpoint_taken(self, psi_rad: float, now_s: float) -> None:
        """A valid setpoint was applied (either profile): the timer restarts, FAILSAFE resumes."""
        self.last_psi_rad = psi_rad
        self._timer_ref_s = now_s
        if self.mode.state is Mode.FAILSAFE:
            self.mode.fire(Event.SETPOINT, now_s)
            self.counters["failsafe_cleared"] += 1
            self.outbox.statustext(mavlink.MAV_SEVERITY_NOTICE, "Failsafe cleared: setpoints resumed", now_s)
        else:
            self.mode.fire(Event.SETPOINT, now_s)

    # -- the periodic part --------------------------------------------------------------------
    def poll(self, now_s: float) -> None:
        """The failsafe timer, then the LOITER / RTL setpoints."""
        if self.mode.state is Mode.GUIDED and now_s - self._timer_ref_s > self.failsafe_timeout_s:
            self._engage_failsafe(now_s)
        if self.nav is not None:
            self._poll_navigation(now_s)

    def _engage_failsafe(self, now_s: float) -> None:
        new = self.mode.fire(FAILSAFE_ACTIONS[self.failsafe_action], now_s)
        self.counters["failsafe_engaged"] += 1
        timeout = f"Failsafe: no setpoint {self.failsafe_timeout_s:g}s"
        if new is Mode.FAILSAFE:  # FS_LONG_ACTN 0: wings level, last heading
            speed = self.cruise_speed_mps
            self.batch.set_setpoint(self.index, speed, 0.0, self.trim_theta_rad, self.last_psi_rad)
            hdg = math.degrees(self.last_psi_rad) % 360.0
            self.outbox.statustext(
                mavlink.MAV_SEVERITY_CRITICAL, f"{timeout}, hdg {hdg:03.0f} {speed:g}m/s", now_s
            )
            return
        self._start_navigation(now_s)
        self.outbox.statustext(mavlink.MAV_SEVERITY_CRITICAL, f"{timeout}, {new.name}", now_s)

    # -- LOITER / RTL (loiter.py) ---------------------------------------------------------------
    def _position_now(self, now_s: float):
        """The firmware's position (NED m) and ground speed, its latest fix dead-reckoned to now."""
        fix = self.batch.latest_fix(self.index)
        if fix is None:
            return None
        return fix.pos_ned_m + fix.vel_ned_mps * max(0.0, now_s - fix.time_s), fix.ground_speed_mps

    def _start_navigation(self, now_s: float) -> None:
        """On entering LOITER (centre: here) or RTL (centre: home), or leaving them."""
        if not self.mode.navigating:
            self.nav = None
            return
        here = self._position_now(now_s)
        if here is None:  # no fix yet (a failsafe before the first): circle home until one comes,
            centre = (0.0, 0.0)  # at the height where that fix finds the vehicle (not at 0 m)
            self._nav_height_m = None
        else:
            pos = here[0]
            centre = (0.0, 0.0) if self.mode.state is Mode.RTL else (float(pos[0]), float(pos[1]))
            self._nav_height_m = -float(pos[2])
        self.nav = LoiterNavigator(
            LoiterTarget(centre, self.loiter_radius_m), self.batch.shaper.p.k_psi_per_s, now_s
        )

    def _poll_navigation(self, now_s: float) -> None:
        here = self._position_now(now_s)
        if here is None:
            return
        pos, speed = here
        if self._nav_height_m is None:  # entered before the first fix: hold the height it gives
            self._nav_height_m = -float(pos[2])
        if self.nav.target.radius_m != self.loiter_radius_m:  # WP_LOITER_RAD changed in flight
            self.nav.target = LoiterTarget(self.nav.target.centre_ne_m, self.loiter_radius_m)
        psi = self.nav.update(now_s, (float(pos[0]), float(pos[1])), max(float(speed), 1.0))
        if psi is None:
            return
        theta = height_hold_pitch(self._nav_height_m, -float(pos[2]), self.trim_theta_rad)
        self.batch.set_setpoint(self.index, self.cruise_speed_mps, 0.0, theta, psi)
