"""What a validated fleet file is: :class:`FleetConfig` and its parts.

Built by ``hil.fleet.build`` from a document the schema (``hil.fleet.schema``) accepted; every
program composes from it (``hil.compose``). Frozen: a variation is a new FleetConfig.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from firmware_model.sensors.gps import GpsParams
from firmware_model.world.wind import WindParams
from gcs.config import Phase, phase_index_at
from gcs.guidance import GuidanceParams
from gcs.potential import Pattern
from link.budget import BudgetConfig
from link.radio.params import RadioParams


@dataclass(frozen=True)
class VehicleSpec:
    name: str
    sysid: int
    offset_m: tuple[float, float, float]  # NED offset from the formation centre at t = 0
    heading_deg: float
    gcs_url: str | None  # the ground station's URL for this vehicle; set: an external vehicle
    firmware_url: str | None  # the URL an emulated firmware-model opens for it
    loop_rate_hz: float
    avionics: str
    command_profile: str = "paper"  # link.wire.COMMAND_PROFILES: what its SET_ATTITUDE_TARGET means
    # its own MAVLink 2 signing key ([[vehicle]] signing_key_file), or None: the fleet's, if any
    signing_key: bytes | None = field(default=None, repr=False)
    signing_key_file: Path | None = None
    autopilot: str = "emulated"  # hil.fleet.schema.AUTOPILOTS
    # the [[vehicle]] airframe facts given (over [vehicles] airframe), key -> value; the rest are
    # the emulated Savanna's (hil.compose.vehicle_facts)
    airframe: tuple[tuple[str, object], ...] = ()
    # its MAVLink network: an index into FleetConfig.networks (0 when the fleet names none); the
    # station keys it by (network, sysid)
    network: int = 0

    @property
    def airframe_facts(self) -> dict:
        return dict(self.airframe)


@dataclass(frozen=True)
class NetworkSpec:
    """One ``[[network]]``: a MAVLink network of its own (sysids 1..250) behind one endpoint."""

    name: str
    listen: str | None = None  # the station's udpin: socket for its vehicles without a gcs_url


@dataclass(frozen=True)
class FaultSpec:
    """One ``[[fault]]``: ``kind`` (``FAULT_KINDS``) from ``at_s`` for ``duration_s`` (fleet time)."""

    kind: str
    at_s: float
    duration_s: float
    vehicle: str | None = None  # gps_dropout, radio_silence: the vehicle's name

    @property
    def end_s(self) -> float:
        return self.at_s + self.duration_s


@dataclass(frozen=True)
class LinkSettings:
    """The ``[link]`` table, checked.

    ``mode``: "direct" is the paper's simulation link (no bytes); "mavlink" runs the lockstep
    through real MAVLink frames over a perfect pipe; "radio" through the MU-2-429 radio model
    (``link/radio``). The real-time ``gcs`` always speaks MAVLink; the radio, if any, is
    ``link-emu`` between the processes.
    """

    mode: str
    mavlink_version: int
    radio: RadioParams
    topology: str
    # "stream": each vehicle streams its reports; "polled": the ground asks for each in its slot
    # (gcs/report_polls.py), for autopilots whose streams cannot be phased (ArduPlane)
    reports: str
    position_rate_hz: float | None  # vehicles' GLOBAL_POSITION_INT rate; None: one per GPS fix
    vehicle_heartbeat_rate_hz: float
    ground_heartbeat_rate_hz: float
    # the budget of [link]'s keys for the fleet's vehicles, radio and [guidance] rate_hz
    # (signing set when the fleet has keys): what link-emu budget and the preflight compute
    budget: BudgetConfig


@dataclass(frozen=True)
class FleetConfig:
    source: str
    name: str
    description: str
    duration_s: float
    seed: int
    origin_lla: tuple[float, float, float]
    centre0_m: tuple[float, float, float]
    phases: tuple[Phase, ...]
    guidance_rate_hz: float
    position_source: str
    guidance: GuidanceParams
    vehicles: tuple[VehicleSpec, ...]
    wind: WindParams | None  # None: still air
    gps: GpsParams  # the [gps] table (its common_seed is the core's: hil.compose sets the fleet seed)
    link: LinkSettings
    signing_key: bytes | None  # the 32-byte MAVLink 2 signing key from [signing] key_file
    raw: dict  # the parsed document (with the overrides applied)
    signing_key_file: Path | None = (
        None  # where signing_key came from (the station keeps its timestamp beside it)
    )
    faults: tuple[FaultSpec, ...] = ()  # the [[fault]] script, in the file's order
    # [guidance] where: "ground" (the station flies the field) or "onboard" (every vehicle does,
    # firmware_model/firmware/onboard.py), with the vehicles' rate, neighbour timeout and
    # neighbour-loss failsafe ("loiter" | "rtl": FS_LONG_ACTN 2 | 1)
    guidance_where: str = "ground"
    onboard_rate_hz: float = 10.0
    neighbour_timeout_s: float = 3.0
    neighbour_hold_s: float | None = None  # in the repulsion sum while unheard (None: the timeout)
    onboard_failsafe: str = "loiter"
    onboard_relative_speed_mps: float | None = (
        None  # the onboard field's far-field bound (hil/onboard_law.py)
    )
    # the [[network]] tables in the file's order; () when it names none (one network, as before)
    networks: tuple[NetworkSpec, ...] = ()

    def network_name(self, index: int) -> str | None:
        """The name of network ``index`` (None: the fleet names no networks)."""
        return self.networks[index].name if self.networks else None

    def fault_windows(self, kind: str, vehicle: str | None = None) -> tuple[tuple[float, float], ...]:
        """(start, end) of every fault of ``kind`` (and ``vehicle``), fleet time, sorted."""
        return tuple(
            sorted((f.at_s, f.end_s) for f in self.faults if f.kind == kind and f.vehicle == vehicle)
        )

    @property
    def per_vehicle_keys(self) -> bool:
        """Some vehicle has a signing key of its own: each vehicle's stream is then signed with
        its key (its own, else the fleet's), and nothing with a common one (link/signing.py)."""
        return any(v.signing_key is not None for v in self.vehicles)

    def vehicle_key(self, index: int) -> bytes | None:
        """Vehicle ``index``'s signing key: its own, else the fleet's, else None (unsigned)."""
        own = self.vehicles[index].signing_key
        return own if own is not None else self.signing_key

    @property
    def loop_rate_hz(self) -> float:
        """The vehicles' autopilot loop rate (every vehicle of a fleet shares it)."""
        return self.vehicles[0].loop_rate_hz

    @property
    def avionics(self) -> str:
        """The vehicles' avionics kind (every vehicle of a fleet shares it)."""
        return self.vehicles[0].avionics

    def phase_index_at(self, t_s: float) -> int:
        return phase_index_at(self.phases, t_s)

    def pattern_at(self, t_s: float) -> Pattern:
        return self.phases[self.phase_index_at(t_s)].pattern
