"""Onboard guidance: the vehicle evaluates the formation field itself, from its own fix and the
reports it overhears from its neighbours, sans-IO.

The paper calls its method decentralised but computes the field on the ground; with
``[guidance] where = "onboard"`` every emulated vehicle runs it::

    own fix (navigation solution, dead-reckoned to now)  ---\\
    neighbours' GLOBAL_POSITION_INT overheard on the radio -> NeighbourTable (predicted to now)
    formation changes from the ground (link.wire.FormationChange) -> the change in force
        -> OnboardLaw (the field, Eqs. 1-8, and Eqs. 4-5) -> VehicleBatch.set_setpoint
           -> the same command shaper and servo as a ground setpoint

The seam. ``firmware_model`` must not import ``gcs`` (the layers: tools -> hil -> {gcs,
firmware_model} -> link), yet the field is ``gcs.potential``'s, and a second copy of it would
drift. So this module declares what the vehicle needs of a guidance law, :class:`OnboardLaw`,
and the composition layer (``hil/onboard_law.py``) fills it with ``gcs.potential`` and
``gcs.guidance``: one field code for the ground and the vehicles, no import across the sides,
as the autopilot seam (``firmware_model/autopilots/seam.py``) is filled from a table. Moving the
field down into ``link`` would put the formation law in the wire layer, which owns the
contract, not a controller.

Navigation solution: the vehicle's latest GPS fix dead-reckoned to now along its velocity (what
its LOITER / RTL navigation uses, ``mavlink/navigation.py``); the SH7145F estimator holds
attitudes and body rates, not position.

Neighbours (:class:`NeighbourTable`). Every GLOBAL_POSITION_INT from another sysid of the fleet
that the vehicle's radio delivers is a neighbour's report: its ``time_boot_ms`` is the fix's time
of validity on the fleet clock (the vehicles keep fleet time from their GPS; the emulation's share
it), its position and velocity. At each evaluation a neighbour is predicted to now,
``p + v (now - t_fix)``; one whose latest report was received more than
``OnboardParams.neighbour_timeout_s`` ago is lost (counted; every neighbour lost stops the law,
below), and one unheard for more than ``OnboardParams.neighbour_hold_s`` (by default the same)
drops out of the repulsion sum (Eq. 8): a lost neighbour may stay in the sum, predicted, for
longer than it takes to call it lost, since a silent neighbour flies on with the formation (a
5 s silence in the cluster cost 0.9 m of separation when its neighbours dropped it after 3 s,
none when they held it: ``docs/results/paper-radio-onboard.md``). Its next report brings it
back. A report older than the one held is dropped (out of order).

Rate and failsafe. The law runs every ``1 / rate_hz`` in GUIDED (or the wings-level failsafe,
which its next output resumes), when the vehicle holds a formation change in force (its
``at_s`` reached: every vehicle switches at the same fleet time) and at least one neighbour is
live (a fleet of one needs none). Each output is a setpoint taken like a ground one
(``Navigation.setpoint_taken``: the command-loss timer restarts). With every neighbour lost the
law stops, and the command-loss failsafe FS_LONG_ACTN follows FS_LONG_TIMEOUT later (the
composition sets LOITER or RTL for onboard fleets, ``[guidance] failsafe``): a vehicle that
cannot see its formation does not fly the field alone into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from firmware_model.firmware.mode import ACCEPTS_SETPOINTS, ModeMachine
from link import wire
from link.validate import Check
from link.wire import mavlink

ONBOARD_COUNTERS = (
    "updates",  # law evaluations applied as setpoints
    "no_formation",  # evaluations skipped: no change in force yet
    "no_neighbours",  # evaluations skipped: every neighbour lost
    "neighbour_reports",  # GLOBAL_POSITION_INT taken from a neighbour
    "neighbour_stale_reports",  # older than the one held: dropped
    "neighbour_unknown",  # from a sysid that is not the fleet's
    "neighbour_dropouts",  # a neighbour timed out (lost; it leaves the sum after neighbour_hold_s)
    "neighbour_returns",  # ... and came back
    "changes_held",  # formation changes complete
    "change_parts_refused",  # malformed parts (DENIED)
)


@dataclass(frozen=True)
class OnboardParams:
    """How the vehicle runs its own guidance (defaults and their sources)."""

    rate_hz: float = 10.0  # assumed: the firmware's navigation rate (LOITER / RTL run at 10 Hz)
    # assumed: three reports at the MU-2's 1 Hz report rate: one lost report (a collision) keeps
    # the neighbour, a silent radio drops it after 3 s
    neighbour_timeout_s: float = 3.0
    # how long an unheard neighbour stays in the repulsion sum, predicted from its last report
    # (None: neighbour_timeout_s); never shorter than the timeout
    neighbour_hold_s: float | None = None

    def __post_init__(self) -> None:
        check = Check(self, "onboard.")
        check.positive("rate_hz", "neighbour_timeout_s")
        if self.neighbour_hold_s is not None:
            check.positive("neighbour_hold_s")
            if self.neighbour_hold_s < self.neighbour_timeout_s:
                raise ValueError(
                    f"onboard.neighbour_hold_s {self.neighbour_hold_s!r} is shorter than "
                    f"neighbour_timeout_s {self.neighbour_timeout_s!r}: a neighbour would leave the "
                    "sum while it still counts as heard"
                )

    @property
    def hold_s(self) -> float:
        return self.neighbour_timeout_s if self.neighbour_hold_s is None else self.neighbour_hold_s


@runtime_checkable
class OnboardLaw(Protocol):
    """The guidance law a vehicle evaluates (filled by the composition: ``hil/onboard_law.py``).

    ``setpoint(now_s, change, own_pos, own_vel, nb_pos, nb_vel)``: fleet time, the formation
    change in force (``link.wire.FormationChange``), the vehicle's own NED position (3,) and
    velocity (3,), its live neighbours' predicted positions and velocities (m, 3); returns the
    setpoint (U m/s, phi, theta total pitch, psi rad) the vehicle's shaper and servo fly.
    """

    def setpoint(
        self,
        now_s: float,
        change: wire.FormationChange,
        own_pos: np.ndarray,
        own_vel: np.ndarray,
        nb_pos: np.ndarray,
        nb_vel: np.ndarray,
    ) -> tuple[float, float, float, float]: ...


class NeighbourTable:
    """The latest report of every neighbour (module docstring, "Neighbours")."""

    def __init__(self, sysids, timeout_s: float, hold_s: float, counters: dict[str, int]) -> None:
        self.sysids = tuple(int(s) for s in sysids)
        self.timeout_s = float(timeout_s)
        self.hold_s = float(hold_s)  # OnboardParams.hold_s: never shorter than the timeout
        self.counters = counters
        n = len(self.sysids)
        self._index = {s: k for k, s in enumerate(self.sysids)}
        self.fix_time = np.full(n, np.nan)
        self.heard_s = np.full(n, -math.inf)
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self._live = np.zeros(n, dtype=bool)

    def take(self, sysid: int, fix_time_s: float, pos, vel, now_s: float) -> bool:
        """A neighbour's report; False if it is not a neighbour or is older than the one held."""
        k = self._index.get(int(sysid))
        if k is None:
            self.counters["neighbour_unknown"] += 1
            return False
        if fix_time_s < self.fix_time[k]:
            self.counters["neighbour_stale_reports"] += 1
            return False
        self.fix_time[k] = fix_time_s
        self.heard_s[k] = now_s
        self.pos[k] = pos
        self.vel[k] = vel
        self.counters["neighbour_reports"] += 1
        return True

    def live(self, now_s: float) -> np.ndarray:
        """(n,) bool: heard within the timeout (counts dropouts and returns)."""
        live = (now_s - self.heard_s) <= self.timeout_s
        self.counters["neighbour_dropouts"] += int(np.count_nonzero(self._live & ~live))
        self.counters["neighbour_returns"] += int(
            np.count_nonzero(~self._live & live & np.isfinite(self.fix_time))
        )
        self._live = live
        return live

    def held(self, now_s: float) -> np.ndarray:
        """(n,) bool: in the repulsion sum: heard within ``hold_s`` (a superset of :meth:`live`)."""
        return (now_s - self.heard_s) <= self.hold_s

    def predicted(self, now_s: float, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The positions of the neighbours in ``mask`` (:meth:`held`) predicted to ``now_s``
        and their velocities, (m, 3)."""
        age = np.maximum(now_s - self.fix_time[mask], 0.0)[:, None]
        return self.pos[mask] + self.vel[mask] * age, self.vel[mask].copy()


class OnboardGuidance:
    """Vehicle ``index`` of ``batch`` (sysid ``sysid``) flying the field itself.

    Parameters
    ----------
    batch, index : the vehicle (``latest_fix``, ``set_setpoint``)
    sysid : int
        Its own (its own reports, echoed on a shared channel, are not a neighbour's).
    fleet_sysids : sequence of int
        The fleet's vehicles; every other one is a neighbour.
    mode : ModeMachine
    navigation : firmware_model.firmware.mavlink.navigation.Navigation
        Told of every output (``setpoint_taken``), as of a ground setpoint.
    law : OnboardLaw
    params : OnboardParams
    origin_lla : the fleet origin (local NED of the neighbours' reports)
    now_s : start time
    """

    def __init__(
        self,
        batch,
        index: int,
        sysid: int,
        fleet_sysids,
        mode: ModeMachine,
        navigation,
        law: OnboardLaw,
        params: OnboardParams,
        origin_lla,
        now_s: float,
    ) -> None:
        self.batch = batch
        self.index = index
        self.sysid = int(sysid)
        self.mode = mode
        self.navigation = navigation
        self.law = law
        self.params = params
        self.origin_lla = tuple(float(x) for x in origin_lla)
        self.counters: dict[str, int] = {k: 0 for k in ONBOARD_COUNTERS}
        others = [s for s in fleet_sysids if int(s) != self.sysid]
        self.neighbours = NeighbourTable(others, params.neighbour_timeout_s, params.hold_s, self.counters)
        self.alone = not others
        self.parts = wire.FormationParts()
        self.changes: dict[int, wire.FormationChange] = {}  # held, by index
        self.change_held_s: dict[int, float] = {}
        self.period_s = 1.0 / params.rate_hz
        self.next_s = float(now_s)
        self.live_count = 0
        self.last_update_s: float | None = None

    # -- in ---------------------------------------------------------------------------------
    def on_global_position(self, msg, now_s: float) -> None:
        """A GLOBAL_POSITION_INT overheard (any addressing: it is a broadcast)."""
        src = msg.get_srcSystem()
        if src == self.sysid or msg.get_srcComponent() != wire.VEHICLE_COMPID:
            return  # our own echo, or not an autopilot
        pos = wire.GlobalPosition.from_msg(msg)
        ned = wire.geodetic_to_ned(pos.lat_deg, pos.lon_deg, pos.alt_m, self.origin_lla)
        self.neighbours.take(src, pos.time_s, ned, pos.vel_ned_mps, now_s)

    def on_change_part(self, command: int, params: tuple, now_s: float) -> int:
        """One part of a formation change (``link.wire.formation``): its MAV_RESULT."""
        k = self.parts.take(command, params)
        if k is None:
            self.counters["change_parts_refused"] += 1
            return mavlink.MAV_RESULT_DENIED
        change = self.parts.complete(k)
        if change is not None and self.changes.get(k) != change:
            self.changes[k] = change
            self.change_held_s[k] = now_s
            self.counters["changes_held"] += 1
        return mavlink.MAV_RESULT_ACCEPTED

    def in_force(self, now_s: float) -> wire.FormationChange | None:
        """The held change with the latest ``at_s`` reached by ``now_s`` (None: none yet)."""
        best = None
        for c in self.changes.values():
            if c.at_s <= now_s + 1e-9 and (best is None or (c.at_s, c.index) > (best.at_s, best.index)):
                best = c
        return best

    # -- the periodic part ---------------------------------------------------------------------
    def poll(self, now_s: float) -> None:
        """Evaluate the law if it is due (module docstring, "Rate and failsafe")."""
        if now_s + 1e-9 < self.next_s:
            return
        self.next_s += self.period_s
        if self.next_s <= now_s:  # fell behind: do not burst
            self.next_s = now_s + self.period_s
        live = self.neighbours.live(now_s)
        self.live_count = int(np.count_nonzero(live))
        if self.mode.state not in ACCEPTS_SETPOINTS:
            return
        change = self.in_force(now_s)
        if change is None:
            self.counters["no_formation"] += 1
            return
        if self.live_count == 0 and not self.alone:
            self.counters["no_neighbours"] += 1
            return
        fix = self.batch.latest_fix(self.index)
        if fix is None:
            return
        own_pos = fix.pos_ned_m + fix.vel_ned_mps * max(0.0, now_s - fix.time_s)
        nb_pos, nb_vel = self.neighbours.predicted(now_s, self.neighbours.held(now_s))
        U, phi, theta, psi = self.law.setpoint(now_s, change, own_pos, fix.vel_ned_mps, nb_pos, nb_vel)
        self.batch.set_setpoint(self.index, U, phi, theta, psi)
        self.navigation.setpoint_taken(psi, now_s)
        self.counters["updates"] += 1
        self.last_update_s = now_s

    def summary(self) -> dict:
        """Counters, the changes held (index -> when complete) and the neighbours live at the end."""
        return {
            **self.counters,
            "changes_held_at_s": {str(k): t for k, t in sorted(self.change_held_s.items())},
            "live_neighbours": self.live_count,
        }
