"""From one validated fleet file to each side's own configuration.

The composition layer is the only place that knows both sides. It turns a
:class:`hil.fleet_file.FleetConfig` into:

- the station's :class:`gcs.config.StationConfig`, with each vehicle's published description
  (:class:`gcs.config.VehicleFacts`, from ``firmware_model.description.describe_vehicle``) so
  that the station's preflight never holds an airframe or sensor constant of its own;
- the vehicles' :class:`firmware_model.vehicle.VehicleParams` and start conditions.

Nothing here has physics or protocol logic: it moves values from one typed record to another.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from firmware_model.description import describe_vehicle
from firmware_model.vehicle import InitialCondition, VehicleParams
from gcs.config import StationConfig, StationLink, StationVehicle, VehicleFacts


def vehicle_params(fleet) -> VehicleParams:
    """How the fleet's emulated vehicles are built (loop rate, avionics, origin, wind, GPS).

    The GPS error's fleet-common part is seeded by the fleet's seed alone (``[fleet] seed``, or
    ``--seed``), so every vehicle of the fleet, in any process, draws the same one
    (``firmware_model/gps.py``).
    """
    return VehicleParams(loop_rate_hz=fleet.loop_rate_hz, avionics=fleet.avionics,
                         origin_lla=fleet.origin_lla, wind=fleet.wind,
                         gps=dataclasses.replace(fleet.gps, common_seed=fleet.seed))


def initial_conditions(fleet) -> list[InitialCondition]:
    """Each vehicle's start: the fleet file's offset from the formation centre, and heading."""
    centre = np.asarray(fleet.centre0_m)
    return [InitialCondition(pos_ned_m=tuple(centre + np.asarray(v.offset_m)),
                             heading_rad=math.radians(v.heading_deg))
            for v in fleet.vehicles]


def vehicle_facts(fleet) -> tuple[VehicleFacts, ...]:
    """What each vehicle publishes about itself (every vehicle of a fleet is the same airframe)."""
    facts = VehicleFacts(**describe_vehicle(vehicle_params(fleet)))
    return tuple(facts for _ in fleet.vehicles)


def station_config(fleet) -> StationConfig:
    """The ground station's view of the fleet file."""
    link = fleet.link
    return StationConfig(
        name=fleet.name,
        source=fleet.source,
        duration_s=fleet.duration_s,
        origin_lla=fleet.origin_lla,
        centre0_m=fleet.centre0_m,
        phases=fleet.phases,
        guidance_rate_hz=fleet.guidance_rate_hz,
        guidance=fleet.guidance,
        vehicles=tuple(StationVehicle(v.name, v.sysid, v.offset_m, v.heading_deg, v.gcs_url)
                       for v in fleet.vehicles),
        link=StationLink(mode=link.mode, mavlink_version=link.mavlink_version,
                         position_rate_hz=link.position_rate_hz,
                         vehicle_heartbeat_rate_hz=link.vehicle_heartbeat_rate_hz,
                         ground_heartbeat_rate_hz=link.ground_heartbeat_rate_hz),
        facts=vehicle_facts(fleet),
    )
