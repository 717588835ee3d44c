"""The seam between the station and the vehicles in a lockstep run, and its table of variants.

A link carries position reports from the vehicles to the station and guidance from the station
to the vehicles, on the lockstep clock. Variants, chosen by the fleet's ``[link] mode``
(:data:`LINKS`, a table, not a chain of if/elif):

- ``direct`` (:class:`DirectLink`, this module): the paper's simulation. Guidance arrives
  instantly; the station sees truth or the vehicles' GPS fixes (``[guidance] position_source``).
- ``mavlink`` and ``radio`` (``hil/lockstep/mavlink_link.py``): real MAVLink frames between the
  station's ``GroundEndpoint`` and each vehicle's ``VehicleEndpoint``, over a perfect pipe or
  the MU-2-429 radio model, with their own events on the clock.

The loop (``simulation.py``) calls, at each guidance update: ``deliver_reports`` before the
station computes, ``deliver_commands`` after; ``install`` once before the clock starts, and
``finish`` once at the end for the link's summary fields and files.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from firmware_model.vehicle import VehicleBatch
from gcs.formation import FormationGuidance, GuidanceStep
from hil.lockstep.mavlink_link import MavlinkLink

if TYPE_CHECKING:
    from hil.fleet import FleetConfig
from link.scheduler import Scheduler


@runtime_checkable
class StationLink(Protocol):
    """How reports and guidance cross between the station and the vehicles in lockstep."""

    def install(self, sched: Scheduler, vehicles: VehicleBatch, station: FormationGuidance) -> None: ...

    def deliver_reports(self, station: FormationGuidance, vehicles: VehicleBatch, now_s: float) -> None: ...

    def deliver_commands(self, vehicles: VehicleBatch, step: GuidanceStep, now_s: float) -> None: ...

    def finish(self) -> tuple[dict[str, Any], dict[str, bytes]]: ...


class DirectLink:
    """The paper's simulation link: instant guidance, reports from truth or the GPS fixes."""

    def __init__(self, fleet: FleetConfig) -> None:
        self.position_source = fleet.position_source

    def install(self, sched: Scheduler, vehicles: VehicleBatch, station: FormationGuidance) -> None:
        """Nothing to schedule: deliveries are instant."""

    def deliver_reports(self, station: FormationGuidance, vehicles: VehicleBatch, now_s: float) -> None:
        if self.position_source == "truth":
            t = vehicles.truth
            station.report_all(now_s, t.pos_ned_m, t.vel_ned_mps)
            return
        fix = vehicles.latest_fixes  # one fix record for all vehicles (they share the GPS epoch)
        if fix is not None:
            station.report_all(fix.time_s, fix.pos_ned_m, fix.vel_ned_mps)

    def deliver_commands(self, vehicles: VehicleBatch, step: GuidanceStep, now_s: float) -> None:
        c = step.commands
        vehicles.set_setpoints(c.U_mps, c.phi_rad, c.theta_rad, c.psi_rad)

    def finish(self) -> tuple[dict[str, Any], dict[str, bytes]]:
        return {}, {}


#: ``[link] mode`` -> a factory of the link for a fleet.
LINKS: dict[str, Callable[[FleetConfig], StationLink]] = {
    "direct": DirectLink,
    "mavlink": lambda fleet: MavlinkLink(fleet, radio=False),
    "radio": lambda fleet: MavlinkLink(fleet, radio=True),
}


def link_for(fleet: FleetConfig) -> StationLink:
    """The link a fleet file asks for (``[link] mode``, default "direct")."""
    return LINKS[fleet.link.mode](fleet)
