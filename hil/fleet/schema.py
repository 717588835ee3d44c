"""The fleet file's shape: every table, key and type, as pydantic models (the first pass).

The keys of the cores' tables are read from the cores' dataclasses (``gcs.potential.Pattern``,
``gcs.guidance.GuidanceParams``, ``firmware_model.world.wind.WindParams``,
``firmware_model.sensors.gps.GpsParams``, ``link.radio.params.RadioParams``,
``link.budget.BudgetConfig``), so a new core field is a new key with no edit here. This pass
checks shapes and types only; the values are the cores' to check (``hil.fleet.build``).
``KNOWN`` lists every table's keys for messages and overrides.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import fields
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, create_model
from pydantic.types import AllowInfNan

from firmware_model import AVIONICS_KINDS
from firmware_model.sensors.gps import GpsParams
from firmware_model.vehicle_params import LOOP_RATE_RANGE_HZ, VehicleParams
from firmware_model.world.wind import WindParams
from gcs.guidance import GuidanceParams
from gcs.potential import Pattern
from link import wire
from link.budget import BudgetConfig
from link.radio.params import PRESETS, RadioParams
from link.transports import SCHEMES, URL_GRAMMAR, TransportError, check_options, parse_url
from link.transports.udp import parse_host_port

DEFAULT_FLEET = "paper-ideal.toml"
POSITION_SOURCES = ("truth", "gps")
LINK_MODES = ("direct", "mavlink", "radio")
TOPOLOGIES = ("star", "mesh")
ARRAY_TABLES = ("schedule", "vehicle", "fault")
FAULT_KINDS = ("radio_outage", "gps_dropout")
# The schema's own defaults (keys that belong to no core dataclass).
DEFAULT_CENTRE_M = (0.0, 0.0, -100.0)
DEFAULT_GUIDANCE_RATE_HZ = 50.0  # the paper's simulation has no link; 50 Hz (assumed)
# The vehicle builder's defaults and limits, read from their one home (the light parameter
# module, so reading a fleet file does not import the airframe and the servo design).
DEFAULT_LOOP_RATE_HZ = VehicleParams.loop_rate_hz
DEFAULT_AVIONICS = VehicleParams.avionics
DEFAULT_ORIGIN_LLA = VehicleParams.origin_lla

Num = Annotated[float, Strict(), AllowInfNan(False)]  # a finite number; an integer is accepted
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]


def _vector(n: int):
    return Annotated[list[Num], Field(min_length=n, max_length=n)]


def _schema_type(hint):
    """A core dataclass field's type hint -> the strict pydantic type of its fleet-file key."""
    if hint is float:
        return Num
    if hint is bool:
        return Bool
    if hint is int:
        return Int
    if hint is str:
        return Str
    if hint is dict or typing.get_origin(hint) is dict:
        return dict[Str, Any]
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple and args and Ellipsis not in args:
        return _vector(len(args))
    if origin in (Union, types.UnionType):
        (only,) = [a for a in args if a is not type(None)]  # TOML has no null: None is "not given"
        return _schema_type(only)
    raise TypeError(f"no fleet-file type for {hint!r}")


def _core_keys(cls, skip: tuple[str, ...] = ()) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.init and f.name not in skip)


def _core_fields(cls, skip: tuple[str, ...] = ()) -> dict:
    """Optional pydantic fields for a core dataclass's keywords; None means "the core's default"."""
    hints = typing.get_type_hints(cls)
    return {name: (Optional[_schema_type(hints[name])], None) for name in _core_keys(cls, skip)}


PATTERN_KEYS = _core_keys(Pattern)
REQUIRED_PATTERN_KEYS = tuple(
    f.name
    for f in fields(Pattern)
    if f.init and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
)
GUIDANCE_KEYS = _core_keys(GuidanceParams)
WIND_KEYS = _core_keys(WindParams)
# the GpsParams fields a fleet file may set: the error model (gps.py); not the module's rate,
# latency, epoch phase or NMEA resolutions, nor common_seed (it is [fleet] seed)
GPS_KEYS = (
    "accuracy_m",
    "accuracy_is_cep",
    "vertical_factor",
    "common_fraction",
    "own_correlation_time_s",
    "common_correlation_time_s",
)
RADIO_KEYS = _core_keys(RadioParams)
# the budget's vehicle count is the fleet's, its radio [link]'s, its guidance rate [guidance]'s
BUDGET_KEYS = _core_keys(BudgetConfig, skip=("n_vehicles", "radio", "guidance_rate_hz"))


def _check_name(name: str) -> str:
    if not name or any(c.isspace() for c in name):
        raise ValueError(f"must be a non-empty string without spaces; got {name!r}")
    return name


def _check_sysid(sysid: int) -> int:
    if not wire.SYSID_MIN <= sysid <= wire.SYSID_MAX:
        raise ValueError(
            f"must be within {wire.SYSID_MIN}..{wire.SYSID_MAX} "
            f"(0 is broadcast, 251..255 ground software); got {sysid}"
        )
    return sysid


def check_transport_url(url: str) -> str:
    """``url`` if it follows ``link.transports.URL_GRAMMAR`` (nothing is opened); else TransportError.

    The scheme, and for UDP the options and ``HOST:PORT``, are checked here; a device or a busy
    port can only be found out by opening it.
    """
    scheme, rest, options = parse_url(url)
    if scheme not in SCHEMES:
        raise TransportError(f"unknown transport scheme {scheme!r} in {url!r}; {URL_GRAMMAR}")
    if scheme in ("udpin", "udpout"):
        check_options(url, options, ())
        parse_host_port(url, rest)
    return url


def _check_url(url: str) -> str:
    try:
        return check_transport_url(url)
    except TransportError as exc:
        raise ValueError(str(exc)) from None


def _check_loop_rate(rate: float) -> float:
    lo, hi = LOOP_RATE_RANGE_HZ
    if not lo <= rate <= hi:
        raise ValueError(
            f"must be within {lo:g}..{hi:g} Hz (the vehicle model's range, not below "
            f"its {lo:g} Hz GPS); got {rate!r}"
        )
    return rate


Name = Annotated[Str, AfterValidator(_check_name)]
Url = Annotated[Str, AfterValidator(_check_url)]
LoopRate = Annotated[Num, AfterValidator(_check_loop_rate)]
Avionics = Literal[AVIONICS_KINDS]
CommandProfile = Literal[wire.COMMAND_PROFILES]


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(_Table):
    lat_deg: Annotated[Num, Field(ge=-90, le=90)] | None = None
    lon_deg: Annotated[Num, Field(ge=-180, le=180)] | None = None
    alt_m: Num | None = None


class FleetTable(_Table):
    name: Str | None = None
    description: Str | None = None
    duration_s: Annotated[Num, Field(gt=0)]
    seed: Annotated[Int, Field(ge=0)] | None = None
    origin: Origin | None = None


Formation = create_model(
    "Formation", __base__=_Table, **_core_fields(Pattern), centre_m=(Optional[_vector(3)], None)
)
Schedule = create_model(
    "Schedule", __base__=_Table, at_s=(Annotated[Num, Field(gt=0)], ...), **_core_fields(Pattern)
)
Guidance = create_model(
    "Guidance",
    __base__=_Table,
    rate_hz=(Optional[Annotated[Num, Field(gt=0, le=1000)]], None),
    position_source=(Optional[Literal[POSITION_SOURCES]], None),
    **_core_fields(GuidanceParams),
)


class VehicleDefaults(_Table):
    loop_rate_hz: LoopRate | None = None
    avionics: Avionics | None = None
    command_profile: CommandProfile | None = None


class Vehicle(_Table):
    name: Name
    sysid: Annotated[Int, AfterValidator(_check_sysid)] | None = None
    position_m: _vector(3) | None = None
    heading_deg: Num | None = None
    loop_rate_hz: LoopRate | None = None
    avionics: Avionics | None = None
    command_profile: CommandProfile | None = None
    gcs_url: Url | None = None
    firmware_url: Url | None = None
    signing_key_file: Str | None = None


Wind = create_model("Wind", __base__=_Table, **_core_fields(WindParams))
Gps = create_model(
    "Gps",
    __base__=_Table,
    **_core_fields(GpsParams, skip=tuple(k for k in _core_keys(GpsParams) if k not in GPS_KEYS)),
)
Link = create_model(
    "Link",
    __base__=_Table,
    mode=(Optional[Literal[LINK_MODES]], None),
    preset=(Optional[Literal[tuple(PRESETS)]], None),
    topology=(Optional[Literal[TOPOLOGIES]], None),
    **_core_fields(RadioParams),
    **_core_fields(BudgetConfig, skip=("n_vehicles", "radio", "guidance_rate_hz")),
)


class Signing(_Table):
    key_file: Str


class Fault(_Table):
    kind: Literal[FAULT_KINDS]
    at_s: Annotated[Num, Field(ge=0)]
    duration_s: Annotated[Num, Field(gt=0)]
    vehicle: Name | None = None


class Document(_Table):
    fleet: FleetTable
    formation: Formation | None = None
    schedule: list[Schedule] = []
    guidance: Guidance | None = None
    vehicles: VehicleDefaults | None = None
    vehicle: Annotated[list[Vehicle], Field(min_length=1)]
    wind: Wind | None = None
    gps: Gps | None = None
    link: Link | None = None
    signing: Signing | None = None
    fault: list[Fault] = []


TOP_LEVEL = tuple(Document.model_fields)
# every table's known keys, by its path without array indices (for messages and overrides)
KNOWN: dict[tuple[str, ...], tuple[str, ...]] = {
    (): TOP_LEVEL,
    ("fleet",): tuple(FleetTable.model_fields),
    ("fleet", "origin"): tuple(Origin.model_fields),
    ("formation",): tuple(Formation.model_fields),
    ("schedule",): tuple(Schedule.model_fields),
    ("guidance",): tuple(Guidance.model_fields),
    ("vehicles",): tuple(VehicleDefaults.model_fields),
    ("vehicle",): tuple(Vehicle.model_fields),
    ("wind",): tuple(Wind.model_fields),
    ("gps",): tuple(Gps.model_fields),
    ("link",): tuple(Link.model_fields),
    ("signing",): tuple(Signing.model_fields),
    ("fault",): tuple(Fault.model_fields),
}
FREE_TABLES = {("link", "uplink"), ("link", "downlink"), ("link", "ground")}  # MESSAGE = rate
# keys a fleet file once had: refused with what to write instead
RETIRED = {
    ("vehicle", "connect"): "no longer accepted: it meant the ground's URL to gcs and the vehicle's "
    "to firmware-model; use gcs_url (the URL the ground station opens to reach "
    "this vehicle) and/or firmware_url (the URL an emulated firmware-model opens for it)",
    ("link", "guidance_rate_hz"): "no longer accepted: the budget runs at the one guidance rate, "
    "[guidance] rate_hz; remove it (a sweep varies guidance.rate_hz alone)",
}
SIGNING_HINT = "inline keys are refused: put the 64 hex digits in a file (chmod 600) and give key_file"
