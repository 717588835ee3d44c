"""From one validated fleet file to each side's own configuration.

The composition layer is the only place that knows both sides. It turns a
:class:`hil.fleet.FleetConfig` into:

- the station's :class:`gcs.config.StationConfig`, with each vehicle's published description
  (:class:`gcs.config.VehicleFacts`, from ``firmware_model.description.describe_vehicle``) so
  that the station's preflight never holds an airframe or sensor constant of its own;
- the vehicles' :class:`firmware_model.vehicle.VehicleParams` and start conditions;
- the vehicles' MAVLink endpoints' parameters and report schedule (:func:`report_schedule`,
  :func:`endpoint_params`), the same in lockstep and in the real-time ``firmware-model``;
- under onboard guidance (``[guidance] where = "onboard"``) each vehicle's own guidance: the
  field law (``hil/onboard_law.py``, the station's field code), its rate and neighbour timeout,
  and its neighbour-loss failsafe (:func:`onboard_guidance`);
- each endpoint's MAVLink 2 signing from the fleet's key or the vehicles' own
  (:func:`link_signing`, :func:`vehicle_signing`), and a key given on a command line instead
  (:func:`with_signing_key_file`).

Nothing here has physics or protocol logic: it moves values from one typed record to another.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from firmware_model.description import describe_vehicle
from firmware_model.firmware.endpoint import EndpointParams
from firmware_model.firmware.onboard import OnboardParams
from firmware_model.vehicle_params import InitialCondition, VehicleParams
from gcs.config import StationConfig, StationLink, StationVehicle, VehicleFacts
from hil.fleet.schema import GPS_CLASSES
from hil.onboard_law import FieldLaw
from link.budget import slot_times
from link.signing import (
    LinkSigning,
    SigningKeyError,
    TimestampStore,
    TimestampStoreError,
    load_key_file,
    timestamp_file_for,
)
from link.stream_phases import ALIGNED_JITTER_S, slotted_fits, stream_phases_s

if TYPE_CHECKING:  # hil.fleet's loader composes a fleet's parts with this module's helpers
    from hil.fleet import FleetConfig


@dataclasses.dataclass(frozen=True)
class ReportSchedule:
    """When each vehicle's rate-driven report stream starts (``link/stream_phases.py``)."""

    phases_s: tuple[float, ...]  # per vehicle, within the first period; all 0 without a rate
    kind: str  # the rule asked for: "slotted" | "staggered" | "aligned" | "random"
    slotted: bool  # the slotted layout is in force (not its "staggered" fallback)


def report_schedule(
    fleet: FleetConfig, radio: bool, kind: str = "slotted", rng: np.random.Generator | None = None
) -> ReportSchedule:
    """The vehicles' report phases for the fleet's ``[link]`` rates.

    "slotted" needs the radio (its channel times come from the link budget at the guidance
    rate, ``link.budget.slot_times``) and a position rate equal to the guidance rate; otherwise,
    and when the traffic does not fit the period, it is "staggered".
    """
    n = len(fleet.vehicles)
    rate = fleet.link.position_rate_hz
    if rate is None:
        return ReportSchedule((0.0,) * n, kind, False)
    slots = None
    if kind == "slotted" and radio and math.isclose(rate, fleet.guidance_rate_hz):
        slots = slot_times(fleet.link.budget, loop_tick_s=1.0 / fleet.loop_rate_hz)
    phases = stream_phases_s(kind, n, 1.0 / rate, rng, slots, scatter_s=ALIGNED_JITTER_S)
    return ReportSchedule(tuple(phases), kind, kind == "slotted" and slotted_fits(n, 1.0 / rate, slots))


def endpoint_params(fleet: FleetConfig, schedule: ReportSchedule, **changes: Any) -> EndpointParams:
    """The vehicles' MAVLink endpoint for the fleet's ``[link]``: the position rate, the
    heartbeat rate, the origin; in the slotted schedule a vehicle's heartbeat goes in its
    report's slot and packet, and it transmits only in its slot (``tx_slot_period_s``).
    ``changes`` set the runner's own fields (the failsafe timeout)."""
    s = fleet.link
    # a slotted schedule has a position rate (report_schedule)
    slot = 1.0 / s.position_rate_hz if schedule.slotted and s.position_rate_hz is not None else 0.0
    # SYS_STATUS (1 Hz by default) is not in the radio's budget (link/budget.py): through the
    # MU-2 it stays off unless a ground station asks (SET_MESSAGE_INTERVAL, SR0_EXT_STAT)
    changes.setdefault("sys_status_rate_hz", 0.0 if s.mode == "radio" else EndpointParams.sys_status_rate_hz)
    kwargs: dict[str, Any] = dict(
        position_rate_hz=s.position_rate_hz or 0.0,
        heartbeat_rate_hz=s.vehicle_heartbeat_rate_hz,
        origin_lla=fleet.origin_lla,
        heartbeat_stagger=not schedule.slotted,
        tx_slot_period_s=slot,
    )
    if fleet.guidance_where == "onboard":  # a vehicle that lost its neighbours circles
        kwargs.update(failsafe_action=ONBOARD_FAILSAFE_ACTIONS[fleet.onboard_failsafe])
    if fleet.avionics == "ideal" and fleet.position_source == "truth" and not s.position_rate_hz:
        # no GPS: the vehicle reports its true state at the guidance rate, as the paper's
        # simulation hands the station the truth at every update (the ideal lockstep run)
        kwargs.update(position_source="truth", position_rate_hz=fleet.guidance_rate_hz)
    kwargs.update(changes)
    return EndpointParams(**kwargs)


#: ``[guidance] onboard_failsafe`` -> FS_LONG_ACTN (firmware/mavlink/navigation.py)
ONBOARD_FAILSAFE_ACTIONS = {"loiter": 2, "rtl": 1}


@dataclasses.dataclass(frozen=True)
class OnboardSetup:
    """What a vehicle endpoint needs to fly the field itself (``VehicleEndpoint`` keywords)."""

    fleet: FleetConfig
    onboard_params: OnboardParams
    fleet_sysids: tuple[int, ...]

    def kwargs(self) -> dict[str, Any]:
        """One vehicle's keywords: its own law (each remembers its last speed command)."""
        f = self.fleet
        law = FieldLaw(
            f.phases[0].pattern,
            f.guidance,
            vehicle_facts(f),
            1.0 / self.onboard_params.rate_hz,
            f.onboard_relative_speed_mps,
        )
        return {"onboard_law": law, "onboard_params": self.onboard_params, "fleet_sysids": self.fleet_sysids}


def onboard_guidance(fleet: FleetConfig) -> OnboardSetup | None:
    """The vehicles' own guidance under ``[guidance] where = "onboard"`` (None: the ground's)."""
    if fleet.guidance_where != "onboard":
        return None
    return OnboardSetup(
        fleet,
        OnboardParams(
            rate_hz=fleet.onboard_rate_hz,
            neighbour_timeout_s=fleet.neighbour_timeout_s,
            neighbour_hold_s=fleet.neighbour_hold_s,
        ),
        tuple(v.sysid for v in fleet.vehicles),
    )


def vehicle_params(fleet: FleetConfig) -> VehicleParams:
    """How the fleet's emulated vehicles are built (loop rate, avionics, origin, wind, GPS).

    The GPS error's fleet-common part is seeded by the fleet's seed alone (``[fleet] seed``, or
    ``--seed``), so every vehicle of the fleet, in any process, draws the same one
    (``firmware_model/sensors/gps.py``).
    """
    return VehicleParams(
        loop_rate_hz=fleet.loop_rate_hz,
        avionics=fleet.avionics,
        origin_lla=fleet.origin_lla,
        wind=fleet.wind,
        gps=dataclasses.replace(fleet.gps, common_seed=fleet.seed),
        command_profiles=tuple(v.command_profile for v in fleet.vehicles),
        gps_dropouts=gps_dropouts(fleet),
    )


def gps_dropouts(
    fleet: FleetConfig, names: Iterable[str] | None = None
) -> tuple[tuple[int, float, float], ...]:
    """The fleet's ``[[fault]] gps_dropout`` windows as (index, start, end) of the vehicles
    ``names`` (default: the fleet's, in order; a firmware-model may fly some of them only)."""
    known = [v.name for v in fleet.vehicles] if names is None else list(names)
    return tuple(
        sorted(
            (known.index(f.vehicle), f.at_s, f.end_s)
            for f in fleet.faults
            if f.kind == "gps_dropout" and f.vehicle in known
        )
    )


def initial_conditions(fleet: FleetConfig, at_s: float = 0.0) -> list[InitialCondition]:
    """Each vehicle's start: the fleet file's offset from the formation centre, and heading.

    ``at_s`` > 0: vehicles that join in flight at formation time ``at_s`` (``firmware-model
    --in-flight-at``: an autopilot process restarted while its airframe flies on): the same
    offsets from where the centre is then (``centre_at``), on that phase's course."""
    if at_s <= 0.0:
        centre = np.asarray(fleet.centre0_m)
        return [
            InitialCondition(
                pos_ned_m=_ned(centre + np.asarray(v.offset_m)), heading_rad=math.radians(v.heading_deg)
            )
            for v in fleet.vehicles
        ]
    centre = centre_at(fleet, at_s)
    course = math.radians(fleet.pattern_at(at_s).course_deg)
    return [
        InitialCondition(pos_ned_m=_ned(centre + np.asarray(v.offset_m)), heading_rad=course)
        for v in fleet.vehicles
    ]


def _ned(pos: npt.NDArray[np.float64]) -> tuple[float, float, float]:
    """A NED position array as the (north, east, down) tuple a start condition holds."""
    n, e, d = pos
    return float(n), float(e), float(d)


def centre_at(fleet: FleetConfig, t_s: float) -> npt.NDArray[np.float64]:
    """The formation centre (NED m) at formation time ``t_s``: from ``centre_m``, each phase's
    centre velocity (``Pattern.centre_velocity_ned_mps``) over its span, as the station moves it
    (``gcs.formation.FormationGuidance.centre_at``)."""
    pos = np.asarray(fleet.centre0_m, dtype=float)
    phases = fleet.phases
    for k, ph in enumerate(phases):
        end = phases[k + 1].start_s if k + 1 < len(phases) else math.inf
        span = min(t_s, end) - ph.start_s
        if span <= 0:
            break
        pos = pos + np.asarray(ph.pattern.centre_velocity_ned_mps) * span
    return pos


def vehicle_facts(fleet: FleetConfig) -> tuple[VehicleFacts, ...]:
    """What each vehicle publishes about itself: the emulated Savanna's (its airframe and
    sensor tables), over which each ``[[vehicle]] airframe`` table's facts are laid (span,
    airspeed range and cruise, bank limit, GPS class, whether speed is airspeed)."""
    base = describe_vehicle(vehicle_params(fleet))
    out = []
    for v in fleet.vehicles:
        facts = dict(base)
        af = v.airframe_facts
        for key, name in (
            ("wingspan_m", "wingspan_m"),
            ("airspeed_min_mps", "airspeed_min_mps"),
            ("airspeed_cruise_mps", "airspeed_trim_mps"),
            ("airspeed_max_mps", "airspeed_max_mps"),
            ("bank_max_deg", "bank_max_deg"),
            ("speed_is_airspeed", "speed_is_airspeed"),
        ):
            if key in af:
                facts[name] = af[key]
        gps = GPS_CLASSES.get(af.get("gps", "eb-85a"))
        if gps is not None:
            facts["gps_accuracy_m"], facts["gps_relative_m"] = gps
            facts.update(gps_class_model(*gps))
        out.append(VehicleFacts(**facts))
    return tuple(out)


# A circular Gaussian's CEP is sqrt(2 ln 2) = 1.1774 of its per-axis sigma; a receiver's
# vertical sigma is taken as 1.5 x its horizontal one, as for the EB-85A (firmware_model/sensors).
CEP_PER_SIGMA = math.sqrt(2.0 * math.log(2.0))
VERTICAL_PER_HORIZONTAL = 1.5


def gps_class_model(accuracy_cep_m: float, relative_cep_m: float) -> dict[str, Any]:
    """The GPS error model (``VehicleFacts.gps_*``) of a receiver class stated as two CEPs: one
    receiver's own accuracy, and that of the difference between two receivers of the class.
    The safety distance (``gcs/safety.py``) takes its 95 % bound from this model, so a class's
    stated figures, both medians, are never used as the bound themselves."""
    sigma_h = accuracy_cep_m / CEP_PER_SIGMA
    own_h = min(sigma_h, relative_cep_m / CEP_PER_SIGMA / math.sqrt(2.0))  # the difference adds two
    common = 1.0 - (own_h / sigma_h) ** 2 if sigma_h > 0 else 0.0
    return {
        "gps_sigma_ned_m": (sigma_h, sigma_h, VERTICAL_PER_HORIZONTAL * sigma_h),
        "gps_common_fraction": common,
        "gps_own_correlation": 0.0,
        "gps_resolution_ned_m": (0.0, 0.0, 0.0),
    }


def station_config(fleet: FleetConfig) -> StationConfig:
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
        vehicles=tuple(
            StationVehicle(
                v.name,
                v.sysid,
                v.offset_m,
                v.heading_deg,
                v.gcs_url,
                command_profile=v.command_profile,
                network=v.network,
            )
            for v in fleet.vehicles
        ),
        link=StationLink(
            mode=link.mode,
            mavlink_version=link.mavlink_version,
            position_rate_hz=link.position_rate_hz,
            vehicle_heartbeat_rate_hz=link.vehicle_heartbeat_rate_hz,
            ground_heartbeat_rate_hz=link.ground_heartbeat_rate_hz,
            reports=link.reports,
        ),
        facts=vehicle_facts(fleet),
        guidance_where=fleet.guidance_where,
        networks=tuple(n.name for n in fleet.networks),
    )


def with_signing_key_file(fleet: FleetConfig, key_file: str | os.PathLike[str]) -> FleetConfig:
    """``fleet`` with the key in ``key_file`` (``--signing-key FILE``; over the fleet's own).

    Raises ``link.signing.SigningKeyError`` (one line naming the file) for a file that is not a
    private 64-hex-digit key, or when the fleet speaks MAVLink 1. As a fleet file's
    ``[signing] key_file``, it sets the budget's signing (+13 B per frame)."""
    if len(fleet.networks) > 1:
        raise SigningKeyError(
            f"signing key file {key_file}: signing is for one network; the fleet names {len(fleet.networks)}"
        )
    key = load_key_file(key_file)
    if fleet.link.mavlink_version != 2:
        raise SigningKeyError(
            f"signing key file {key_file}: signing needs MAVLink 2; the fleet's [link] mavlink_version is 1"
        )
    link = dataclasses.replace(fleet.link, budget=dataclasses.replace(fleet.link.budget, signing=True))
    return dataclasses.replace(fleet, signing_key=key, signing_key_file=Path(key_file), link=link)


def link_signing(
    fleet: FleetConfig, timestamp_source: Callable[[], int], persist: bool = False
) -> LinkSigning | None:
    """The station's signing for the fleet, or None when the fleet has no key.

    ``timestamp_source``: the endpoint's clock in signing units (``link.signing``). ``persist``:
    keep the signer's timestamp in ``KEYFILE.gcs-timestamp`` beside the key file (the real-time
    station: monotonic across restarts; with per-vehicle keys and no fleet key, beside the first
    vehicle's key file). With per-vehicle keys the station signs and verifies each vehicle with
    its own (``LinkSigning.link_keys`` / ``sender_keys``)."""
    if fleet.signing_key is None and not fleet.per_vehicle_keys:
        return None
    key_file = fleet.signing_key_file or next(
        (v.signing_key_file for v in fleet.vehicles if v.signing_key_file), None
    )
    store = timestamp_file_for(key_file) if persist and key_file else None
    if store is not None:  # before anything flies: a corrupt or unwritable timestamp file is an error
        TimestampStore(store).resume_timestamp()
        if not os.access(store.parent, os.W_OK):
            raise TimestampStoreError(f"signing timestamp file {store}: its folder is not writable")
    if not fleet.per_vehicle_keys:
        return LinkSigning(fleet.signing_key, timestamp_source, store_path=store)
    keys = {v.sysid: fleet.vehicle_key(i) for i, v in enumerate(fleet.vehicles)}
    return LinkSigning(None, timestamp_source, store_path=store, link_keys=keys, sender_keys=keys)


def vehicle_signing(
    fleet: FleetConfig, index: int, timestamp_source: Callable[[], int]
) -> LinkSigning | None:
    """Vehicle ``index``'s signing: the fleet's key, or with per-vehicle keys its own (or the
    fleet's), taking only the frames signed for its link ID (``LinkSigning.link_filter``)."""
    key = fleet.vehicle_key(index)
    if key is None:
        return None
    link_filter = fleet.vehicles[index].sysid if fleet.per_vehicle_keys else None
    return LinkSigning(key, timestamp_source, link_filter=link_filter)
