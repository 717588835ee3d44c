"""The fleet file: one TOML document that says what to fly and how; its one typed schema.

Every program reads a fleet file through :func:`load_fleet` (``gcs``, ``firmware-model --fleet``,
``link-emu --fleet``, ``link-emu budget --fleet``), so every program accepts and refuses the same
files with the same one-line message. Unknown keys are errors everywhere, to catch typos.
Defaults not listed here are the cores' own (the dataclass named beside each table).

Tables and keys::

    [fleet]        name (default: the file's stem), description, duration_s (required, > 0,
                   simulated seconds), seed (integer >= 0, default 0),
                   origin = {lat_deg, lon_deg, alt_m} (WGS-84, default 35, 139, 0)
    [formation]    the pattern at t = 0: every gcs.potential.Pattern keyword (C_h, C_e, L_e, C_r,
                   L_r, mu, rho_d, T, euler_deg, speed_mps are required; course_deg, plane_hold,
                   C_p, repulsion_cutoff_m, cutoff_tol_mps, all_pairs_max_n are optional), plus
                   centre_m = [n, e, d], the formation centre's NED position at t = 0
                   (default [0, 0, -100])
    [[schedule]]   at_s (required; strictly increasing, before duration_s) and any Pattern
                   keyword: the pattern changes to the previous one with these keys at at_s
    [guidance]     rate_hz (0 < rate <= 1000, default 50), position_source ("truth" | "gps",
                   default "truth"), and every gcs.guidance.GuidanceParams field (U_min_mps,
                   U_max_mps, pitch_max_deg, phi_max_deg, k_psi_per_s, trim_pitch_deg, lead_s)
    [vehicles]     defaults for every [[vehicle]]: loop_rate_hz (5..2000 Hz, default 100) and
                   avionics ("ideal" | "fixed-servo" | "emulated", default "ideal": truth + float
                   servo, truth + fixed-point servo, or the SH7145F avionics), and
                   command_profile ("paper" | "ardupilot", default "paper": what the vehicle
                   makes of SET_ATTITUDE_TARGET; link.wire, "Command profiles")
    [[vehicle]]    one per vehicle, at least one: name (required; no spaces; unique),
                   sysid (1..250, link.wire.SYSID_MIN..SYSID_MAX; unique; default its index + 1),
                   position_m = [n, e, d] (offset from centre_m at t = 0, default [0, 0, 0]),
                   heading_deg (default [formation] course_deg), loop_rate_hz, avionics (all
                   vehicles share them), command_profile (per vehicle: a fleet may mix a real
                   ArduPlane, "ardupilot", with emulated SH7145Fs, "paper"; default [vehicles]
                   command_profile), and two transport URLs (link.transports.URL_GRAMMAR):
                   gcs_url       the URL the ground station opens to reach this vehicle; a vehicle
                                 with one is external (real): a bench does not spawn it
                   firmware_url  the URL an emulated firmware-model opens for this vehicle
                   (the old ``connect`` key, which meant either, is refused); and
                   signing_key_file: the vehicle's own signing key (as [signing] key_file)
    [wind]         optional, every firmware_model.world.wind.WindParams field: steady_ned_mps =
                   [n, e, d], intensity ("none" | "light" | "moderate" | "severe", Dryden),
                   altitude_m, w20_mps, recompute_tol, min_airspeed_mps; no table is still air
                   (the paper)
    [gps]          optional, the EB-85A error model's firmware_model.sensors.gps.GpsParams fields
                   (GPS_KEYS): accuracy_m, accuracy_is_cep, vertical_factor, common_fraction
                   (0..1: the variance fraction of the error every receiver of the fleet shares;
                   0 = fully independent errors), own_correlation_time_s,
                   common_correlation_time_s; defaults are GpsParams'. The common part is seeded
                   by [fleet] seed (hil.compose). The module's rate, latency and NMEA formats
                   are hardware facts, not keys
    [link]         mode ("direct" | "mavlink" | "radio", default "direct": how gcs --lockstep
                   links station and vehicles), preset (a link.radio.params.PRESETS name: "mu2",
                   "sik", "9600"; the radio to start from, default RadioParams()), topology
                   ("star" | "mesh", default "star"), every link.radio.params.RadioParams field
                   (air_bps, uart_baud, ber, fec, channel, ...), and the budget keys of
                   link.budget.BudgetConfig: mavlink_version, signing, mavlink_extensions,
                   guidance_rate_hz (must equal [guidance] rate_hz when given), max_utilisation,
                   uplink, downlink, ground (tables of MESSAGE = rate_hz or "guidance";
                   uplink SET_ATTITUDE_TARGET must be "guidance": one per guidance update)
    [signing]      key_file: a file holding the 32-byte MAVLink 2 signing key as 64 hex digits on
                   one line; a relative path is relative to the fleet file; refused if missing,
                   malformed or accessible by group or others (chmod 600). Keys are never inline.
                   One key for the whole fleet (station and every vehicle); it turns signing on
                   everywhere (link/signing.py), needs [link] mavlink_version 2 and sets the
                   budget's signing (+13 B per frame; [link] signing = false is refused).
                   Per-vehicle keys ([[vehicle]] signing_key_file): each vehicle's stream is
                   signed with its own key (a vehicle without one: the fleet key, which is
                   then required), so one lost key commands one vehicle only; the station's
                   HEARTBEAT goes to one vehicle per beat, in turn (gcs/ground_endpoint.py)

    [[fault]]      scripted faults (issue 9, item 7), in fleet time: kind "radio_outage" (every
                   frame on the air lost, both ways, from at_s for duration_s: ``link/outage.py``,
                   in lockstep and in link-emu) or "gps_dropout" (vehicle: a [[vehicle]] name;
                   its GPS gives no new fix from at_s for duration_s: ``firmware_model/vehicle.py``);
                   at_s >= 0 and before duration_s, duration_s > 0; windows of one kind (and
                   vehicle) must not overlap

Derived: the vehicles' GLOBAL_POSITION_INT rate (``LinkSettings.position_rate_hz``) is [link]
downlink GLOBAL_POSITION_INT when given, in "radio" mode the budget's default (the guidance
rate), else None (one per GPS fix); the heartbeat rates are downlink / ground HEARTBEAT.

Errors: :class:`FleetError` (a ValueError) carries ``source`` (the file), ``key``
(``[[vehicle]] #2 sysid``, ``[link] ber``), ``line`` (an int, or None when unknown) and
``problem``; ``str()`` is ``FILE:LINE: KEY: PROBLEM``, the one line every CLI prints before
exiting with code 2. Only the first error is reported. Lines come from tomllib for syntax
errors, and from a scan of the document text for the rest (best effort).

API: :func:`load_fleet` (a file, or the embedded default ``hil/fleets/paper-ideal.toml``;
``seed`` and dotted ``overrides`` applied before validation), :func:`parse_fleet` (a parsed
document) and :func:`apply_overrides`. Validation is in two passes: pydantic checks the shape
and the type of every key (``_Document``), then the cores' own dataclasses check the values
and the cross-table rules run (``_build``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
import stat
import tomllib
import types
import typing
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, ValidationError, create_model
from pydantic.types import AllowInfNan

from firmware_model import AVIONICS_KINDS
from firmware_model.sensors.gps import GpsParams
from firmware_model.vehicle_params import LOOP_RATE_RANGE_HZ, VehicleParams
from firmware_model.world.wind import WindParams
from gcs.config import Phase, phase_index_at
from gcs.guidance import GuidanceParams
from gcs.potential import Pattern, PatternError
from link import wire
from link.budget import GUIDANCE, BudgetConfig
from link.radio.params import PRESETS, RadioParams
from link.transports import SCHEMES, URL_GRAMMAR, TransportError, check_options, parse_url
from link.transports.udp import parse_host_port

__all__ = [
    "FleetError",
    "FleetConfig",
    "VehicleSpec",
    "LinkSettings",
    "Phase",
    "load_fleet",
    "parse_fleet",
    "apply_overrides",
    "check_transport_url",
    "DEFAULT_FLEET",
]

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
SIGNING_KEY_BYTES = 32


# -- the error --------------------------------------------------------------------------------------
class FleetError(ValueError):
    """A bad fleet file: ``FILE:LINE: KEY: PROBLEM`` (``:LINE`` and ``KEY:`` omitted when unknown)."""

    def __init__(self, source: str, key: str, problem: str, line: int | None = None) -> None:
        self.source, self.key, self.problem, self.line = source, key, problem, line
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {key}: {problem}" if key else f"{where}: {problem}")


# -- the result -------------------------------------------------------------------------------------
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


@dataclass(frozen=True)
class FaultSpec:
    """One ``[[fault]]``: ``kind`` (``FAULT_KINDS``) from ``at_s`` for ``duration_s`` (fleet time)."""

    kind: str
    at_s: float
    duration_s: float
    vehicle: str | None = None  # gps_dropout: the vehicle's name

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
    position_rate_hz: float | None  # vehicles' GLOBAL_POSITION_INT rate; None: one per GPS fix
    vehicle_heartbeat_rate_hz: float
    ground_heartbeat_rate_hz: float
    budget: dict  # the budget keys of [link] as given (link.budget.BudgetConfig.from_table)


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


# -- pass 1: shapes and types (pydantic) ------------------------------------------------------------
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
BUDGET_KEYS = _core_keys(BudgetConfig, skip=("n_vehicles", "radio"))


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


class _Origin(_Table):
    lat_deg: Annotated[Num, Field(ge=-90, le=90)] | None = None
    lon_deg: Annotated[Num, Field(ge=-180, le=180)] | None = None
    alt_m: Num | None = None


class _Fleet(_Table):
    name: Str | None = None
    description: Str | None = None
    duration_s: Annotated[Num, Field(gt=0)]
    seed: Annotated[Int, Field(ge=0)] | None = None
    origin: _Origin | None = None


_Formation = create_model(
    "_Formation", __base__=_Table, **_core_fields(Pattern), centre_m=(Optional[_vector(3)], None)
)
_Schedule = create_model(
    "_Schedule", __base__=_Table, at_s=(Annotated[Num, Field(gt=0)], ...), **_core_fields(Pattern)
)
_Guidance = create_model(
    "_Guidance",
    __base__=_Table,
    rate_hz=(Optional[Annotated[Num, Field(gt=0, le=1000)]], None),
    position_source=(Optional[Literal[POSITION_SOURCES]], None),
    **_core_fields(GuidanceParams),
)


class _VehicleDefaults(_Table):
    loop_rate_hz: LoopRate | None = None
    avionics: Avionics | None = None
    command_profile: CommandProfile | None = None


class _Vehicle(_Table):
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


_Wind = create_model("_Wind", __base__=_Table, **_core_fields(WindParams))
_Gps = create_model(
    "_Gps",
    __base__=_Table,
    **_core_fields(GpsParams, skip=tuple(k for k in _core_keys(GpsParams) if k not in GPS_KEYS)),
)
_Link = create_model(
    "_Link",
    __base__=_Table,
    mode=(Optional[Literal[LINK_MODES]], None),
    preset=(Optional[Literal[tuple(PRESETS)]], None),
    topology=(Optional[Literal[TOPOLOGIES]], None),
    **_core_fields(RadioParams),
    **_core_fields(BudgetConfig, skip=("n_vehicles", "radio")),
)


class _Signing(_Table):
    key_file: Str


class _Fault(_Table):
    kind: Literal[FAULT_KINDS]
    at_s: Annotated[Num, Field(ge=0)]
    duration_s: Annotated[Num, Field(gt=0)]
    vehicle: Name | None = None


class _Document(_Table):
    fleet: _Fleet
    formation: _Formation | None = None
    schedule: list[_Schedule] = []
    guidance: _Guidance | None = None
    vehicles: _VehicleDefaults | None = None
    vehicle: Annotated[list[_Vehicle], Field(min_length=1)]
    wind: _Wind | None = None
    gps: _Gps | None = None
    link: _Link | None = None
    signing: _Signing | None = None
    fault: list[_Fault] = []


TOP_LEVEL = tuple(_Document.model_fields)
# every table's known keys, by its path without array indices (for messages and overrides)
KNOWN: dict[tuple[str, ...], tuple[str, ...]] = {
    (): TOP_LEVEL,
    ("fleet",): tuple(_Fleet.model_fields),
    ("fleet", "origin"): tuple(_Origin.model_fields),
    ("formation",): tuple(_Formation.model_fields),
    ("schedule",): tuple(_Schedule.model_fields),
    ("guidance",): tuple(_Guidance.model_fields),
    ("vehicles",): tuple(_VehicleDefaults.model_fields),
    ("vehicle",): tuple(_Vehicle.model_fields),
    ("wind",): tuple(_Wind.model_fields),
    ("gps",): tuple(_Gps.model_fields),
    ("link",): tuple(_Link.model_fields),
    ("signing",): tuple(_Signing.model_fields),
    ("fault",): tuple(_Fault.model_fields),
}
FREE_TABLES = {("link", "uplink"), ("link", "downlink"), ("link", "ground")}  # MESSAGE = rate
SPECIAL_UNKNOWN = {
    ("vehicle", "connect"): "no longer accepted: it meant the ground's URL to gcs and the vehicle's "
    "to firmware-model; use gcs_url (the URL the ground station opens to reach "
    "this vehicle) and/or firmware_url (the URL an emulated firmware-model opens for it)",
}
SIGNING_HINT = "inline keys are refused: put the 64 hex digits in a file (chmod 600) and give key_file"


# -- keys, lines --------------------------------------------------------------------------------------
KeyPath = tuple  # a key path: ("vehicle", 1, "sysid"), ("fleet", "origin", "lat_deg"), ("formation",)


def _key(path: KeyPath) -> str:
    """``("vehicle", 1, "sysid")`` -> ``[[vehicle]] #2 sysid``; ``("link", "ber")`` -> ``[link] ber``."""
    if not path:
        return ""
    table, rest = path[0], list(path[1:])
    if table in ARRAY_TABLES:
        head = f"[[{table}]]"
        if rest and isinstance(rest[0], int):
            head += f" #{rest.pop(0) + 1}"
    else:
        head = f"[{table}]"
    names = [str(p) for p in rest if not isinstance(p, int)]
    return f"{head} {'.'.join(names)}" if names else head


_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_\-.\"' ]+?)\s*\]\]?\s*(#.*)?$")
_KEY_LINE = re.compile(r"^\s*[\"']?([A-Za-z0-9_\-]+)[\"']?\s*[=.]")


@dataclass
class _Section:
    name: str | None  # None: the root, before any header
    array: bool
    line: int | None  # 1-based header line
    keys: dict[str, int]  # first-level key -> its first line


def _sections(text: str | None) -> list[_Section]:
    if text is None:
        return []
    out = [_Section(None, False, None, {})]
    for n, raw in enumerate(text.splitlines(), start=1):
        m = _HEADER.match(raw)
        if m:
            name = ".".join(p.strip().strip("\"'") for p in m.group(2).split("."))
            out.append(_Section(name, m.group(1) == "[[", n, {}))
            continue
        k = _KEY_LINE.match(raw)
        if k:
            out[-1].keys.setdefault(k.group(1), n)
    return out


def _line_of(sections: list[_Section], path: KeyPath) -> int | None:
    """Best-effort line of ``path``'s key in the document: the key's line, else its table's header."""
    if not sections or not path:
        return None
    table, rest = path[0], list(path[1:])
    index = rest.pop(0) if rest and isinstance(rest[0], int) else None
    names = [p for p in rest if not isinstance(p, int)]
    if index is not None:
        found = [s for s in sections if s.name == table and s.array]
        section = found[index] if index < len(found) else None
    else:
        section = next((s for s in sections if s.name == table and not s.array), None)
        if names:  # a sub-table header, e.g. [fleet.origin]
            sub = next((s for s in sections if s.name == f"{table}.{names[0]}" and not s.array), None)
            if sub is not None:
                return sub.keys.get(names[1], sub.line) if len(names) > 1 else sub.line
    if section is None:
        return sections[0].keys.get(table)  # an inline table or dotted key at the root
    if names and names[0] in section.keys:
        return section.keys[names[0]]
    return section.line


# -- pass 1 errors ----------------------------------------------------------------------------------
def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _value_at(data: Any, loc: tuple) -> Any:
    for part in loc:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data


def _unknown(loc: tuple) -> str:
    where = tuple(p for p in loc[:-1] if not isinstance(p, int))
    key = loc[-1]
    special = SPECIAL_UNKNOWN.get((*where, key))
    if special:
        return special
    known = KNOWN.get(where)
    if where == ():
        return f"unknown table (known: {', '.join(known)})"
    if where == ("signing",):
        return f"unknown key (known: {', '.join(known)}); {SIGNING_HINT}"
    return f"unknown key (known: {', '.join(known)})" if known else "unknown key"


_TYPE_WORDS = {
    "float_type": "a number",
    "int_type": "an integer",
    "bool_type": "true or false",
    "string_type": "a string",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
    "list_type": "a list",
    "tuple_type": "a list",
}


def _problem(err: dict, data: dict) -> tuple[tuple, str]:
    """One pydantic error -> (key path, problem in the house style)."""
    loc, kind, ctx, got = tuple(err["loc"]), err["type"], err.get("ctx") or {}, err.get("input")
    if kind == "extra_forbidden":
        return loc, _unknown(loc)
    if kind == "missing":
        if loc == ("vehicle",):
            return loc, "at least one [[vehicle]] table is required"
        return loc, "is required"
    if len(loc) >= 2 and isinstance(loc[-1], int) and not (len(loc) == 2 and loc[0] in ARRAY_TABLES):
        # an element of a vector: name the vector and show it whole
        return loc[:-1], f"must hold finite numbers; got {_short(_value_at(data, loc[:-1]))}"
    if kind in ("too_long", "too_short"):
        n = ctx.get("max_length") if kind == "too_long" else ctx.get("min_length")
        if loc == ("vehicle",):
            return loc, "at least one [[vehicle]] table is required"
        return loc, f"must be a list of {n} numbers; got {_short(got)}"
    if kind == "finite_number":
        return loc, f"must be finite; got {_short(got)}"
    if kind in _TYPE_WORDS:
        if loc in (("schedule",), ("vehicle",)) and kind == "list_type":
            return loc, f"must be an array of tables ([[{loc[0]}]])"
        return loc, f"must be {_TYPE_WORDS[kind]}; got {_short(got)}"
    bounds = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}
    if kind in bounds:
        limit = next(iter(v for k, v in ctx.items() if k in ("gt", "ge", "lt", "le")), "?")
        return loc, f"must be {bounds[kind]} {limit:g}; got {_short(got)}"
    if kind == "literal_error":
        return loc, f"must be one of {ctx.get('expected', '?')}; got {_short(got)}"
    if kind == "value_error":
        return loc, str(ctx.get("error", err["msg"]))
    return loc, f"{err['msg']}; got {_short(got)}"


# -- pass 2: the cores' values and the cross-table rules ------------------------------------------
class _Fail(Exception):
    """Internal: a pass-2 error at a key path (turned into a FleetError with file and line)."""

    def __init__(self, path: KeyPath, problem: str) -> None:
        super().__init__(problem)
        self.path, self.problem = path, problem


def _given(model: BaseModel | None, keys: tuple[str, ...]) -> dict:
    """The keys of ``keys`` the document gives in ``model`` (pass-1 types), in ``keys`` order."""
    if model is None:
        return {}
    return {k: getattr(model, k) for k in keys if k in model.model_fields_set}


def _tuples(values: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}


def _core(make, given: dict, where: KeyPath):
    """Build a core object from the given keys; a refusal names the key it is due to.

    The core (``make(**keys)``) checks the values and raises ValueError. The key is found without
    reading the message: the first key whose removal makes the build pass, else the first key
    refused on its own, else the table.
    """

    def fail(key: str, problem: str) -> _Fail:
        return _Fail((*where, key), problem.removeprefix(f"{key}: "))  # no "KEY: KEY: ..."

    try:
        return make(**given)
    except ValueError as exc:
        whole = str(exc)
    for key in given:
        try:
            make(**{k: v for k, v in given.items() if k != key})
        except ValueError:
            continue
        raise fail(key, whole)
    for key, value in given.items():
        try:
            make(**{key: value})
        except ValueError as exc:
            raise fail(key, str(exc)) from None
    raise _Fail(where, whole)


def _pattern(values: dict, where: KeyPath) -> Pattern:
    missing = [k for k in REQUIRED_PATTERN_KEYS if k not in values]
    if missing:
        raise _Fail(where, f"missing required keys: {', '.join(missing)}")
    try:
        return Pattern(**_tuples(values))
    except PatternError as exc:
        raise _Fail((*where, exc.param) if exc.param else where, str(exc)) from None


def _signing_key_path(key_file: str, base_dir: Path) -> Path:
    path = Path(key_file).expanduser()
    return path if path.is_absolute() else base_dir / path


def _signing_key(key_file: str, base_dir: Path, where: KeyPath = ("signing", "key_file")) -> bytes:
    path = _signing_key_path(key_file, base_dir)
    try:
        st = path.stat()
    except OSError as exc:
        raise _Fail(where, f"cannot read {str(path)!r}: {exc.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise _Fail(where, f"{str(path)!r} is not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise _Fail(
            where,
            f"{str(path)!r} is accessible by group or others (mode {mode:04o}); "
            f"a signing key must be private: chmod 600 it",
        )
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise _Fail(
            where, f"cannot read {str(path)!r}: {getattr(exc, 'strerror', None) or 'not ASCII text'}"
        ) from None
    lines = text.splitlines()
    digits = lines[0].strip() if len(lines) == 1 else ""
    if len(digits) != 2 * SIGNING_KEY_BYTES or not all(c in "0123456789abcdefABCDEF" for c in digits):
        raise _Fail(
            where,
            f"{str(path)!r} must hold the {SIGNING_KEY_BYTES}-byte key as "
            f"{2 * SIGNING_KEY_BYTES} hex digits on one line",
        )
    return bytes.fromhex(digits)


def _link(doc_link, guidance_rate_hz: float, n_vehicles: int) -> LinkSettings:
    """``[link]`` -> LinkSettings: the radio, the budget keys, and the station's rates."""
    where = ("link",)
    link = doc_link
    mode = (link.mode if link is not None else None) or LINK_MODES[0]
    preset = link.preset if link is not None else None
    topology = (link.topology if link is not None else None) or TOPOLOGIES[0]
    base = RadioParams() if preset is None else dataclasses.replace(RadioParams(), **PRESETS[preset])
    radio = _core(lambda **kw: dataclasses.replace(base, **kw), _given(link, RADIO_KEYS), where)
    budget = _given(link, BUDGET_KEYS)
    bcfg = _core(
        lambda **kw: BudgetConfig(n_vehicles=n_vehicles, radio=radio, **kw), budget, where
    )  # BudgetError is a ValueError
    link_rate = budget.get("guidance_rate_hz")
    if link_rate is not None and not math.isclose(float(link_rate), guidance_rate_hz, rel_tol=1e-9):
        raise _Fail(
            (*where, "guidance_rate_hz"),
            f"{link_rate:g} Hz differs from [guidance] rate_hz {guidance_rate_hz:g} Hz; "
            "the budget (link-emu budget) would describe other traffic than the station sends",
        )
    up = bcfg.uplink.get("SET_ATTITUDE_TARGET", GUIDANCE)
    if up != GUIDANCE and not math.isclose(float(up), guidance_rate_hz, rel_tol=1e-9):
        raise _Fail(
            (*where, "uplink", "SET_ATTITUDE_TARGET"),
            f'must be "guidance" (the station sends one per guidance update at '
            f"{guidance_rate_hz:g} Hz); got {up!r}",
        )

    def rate(value) -> float:
        return guidance_rate_hz if value == GUIDANCE else float(value)

    downlink = budget.get("downlink")
    if downlink is not None and "GLOBAL_POSITION_INT" in downlink:
        position_rate = rate(downlink["GLOBAL_POSITION_INT"])
    elif mode == "radio":
        position_rate = rate(bcfg.downlink.get("GLOBAL_POSITION_INT", GUIDANCE))  # the budget's default
    else:
        position_rate = None
    return LinkSettings(
        mode=mode,
        mavlink_version=int(bcfg.mavlink_version),
        radio=radio,
        topology=topology,
        position_rate_hz=position_rate,
        vehicle_heartbeat_rate_hz=rate(bcfg.downlink.get("HEARTBEAT", 1.0)),
        ground_heartbeat_rate_hz=rate(bcfg.ground.get("HEARTBEAT", 1.0)),
        budget=budget,
    )


def _build(doc: _Document, data: dict, source: str, base_dir: Path) -> FleetConfig:
    fleet = doc.fleet
    duration = fleet.duration_s
    origin = fleet.origin or _Origin()
    origin_lla = tuple(
        v if v is not None else d
        for v, d in zip((origin.lat_deg, origin.lon_deg, origin.alt_m), DEFAULT_ORIGIN_LLA)
    )

    form = doc.formation
    centre0 = tuple(form.centre_m) if form is not None and form.centre_m is not None else DEFAULT_CENTRE_M
    base = _given(form, PATTERN_KEYS)
    phases = [Phase(0.0, _pattern(base, ("formation",)))]
    last_t, current = 0.0, dict(base)
    for k, item in enumerate(doc.schedule):
        where = ("schedule", k)
        t = item.at_s
        if t <= last_t:
            raise _Fail((*where, "at_s"), f"must be later than the previous change ({last_t:g} s); got {t:g}")
        if t >= duration:
            raise _Fail((*where, "at_s"), f"must be before the end of the run ({duration:g} s); got {t:g}")
        last_t = t
        current.update(_given(item, PATTERN_KEYS))
        phases.append(Phase(t, _pattern(current, where)))

    g = doc.guidance
    rate = g.rate_hz if g is not None and g.rate_hz is not None else DEFAULT_GUIDANCE_RATE_HZ
    position_source = (g.position_source if g is not None else None) or POSITION_SOURCES[0]
    guidance = _core(GuidanceParams, _given(g, GUIDANCE_KEYS), ("guidance",))

    vdef = doc.vehicles or _VehicleDefaults()
    loop_rate = vdef.loop_rate_hz if vdef.loop_rate_hz is not None else DEFAULT_LOOP_RATE_HZ
    avionics = vdef.avionics or DEFAULT_AVIONICS
    profile = vdef.command_profile or wire.COMMAND_PROFILES[0]
    vehicles: list[VehicleSpec] = []
    names: set[str] = set()
    sysids: set[int] = set()
    for k, v in enumerate(doc.vehicle):
        where = ("vehicle", k)
        if v.name in names:
            raise _Fail((*where, "name"), f"duplicate vehicle name {v.name!r}")
        names.add(v.name)
        sysid = v.sysid if v.sysid is not None else k + 1
        if sysid in sysids:
            raise _Fail((*where, "sysid"), f"duplicate sysid {sysid}")
        sysids.add(sysid)
        if sysid > wire.SYSID_MAX:  # a default past the range: too many vehicles without sysids
            raise _Fail((*where, "sysid"), f"the default (its index + 1) is past {wire.SYSID_MAX}; give one")
        spec = VehicleSpec(
            name=v.name,
            sysid=sysid,
            offset_m=tuple(v.position_m) if v.position_m is not None else (0.0, 0.0, 0.0),
            heading_deg=v.heading_deg if v.heading_deg is not None else phases[0].pattern.course_deg,
            gcs_url=v.gcs_url,
            firmware_url=v.firmware_url,
            loop_rate_hz=v.loop_rate_hz if v.loop_rate_hz is not None else loop_rate,
            avionics=v.avionics or avionics,
            command_profile=v.command_profile or profile,
            signing_key=None
            if v.signing_key_file is None
            else _signing_key(v.signing_key_file, base_dir, (*where, "signing_key_file")),
            signing_key_file=None
            if v.signing_key_file is None
            else _signing_key_path(v.signing_key_file, base_dir),
        )
        if vehicles and (spec.loop_rate_hz, spec.avionics) != (
            vehicles[0].loop_rate_hz,
            vehicles[0].avionics,
        ):
            key = "loop_rate_hz" if spec.loop_rate_hz != vehicles[0].loop_rate_hz else "avionics"
            raise _Fail(
                (*where, key),
                "all vehicles of one fleet must share loop_rate_hz and avionics "
                f"(#1 has {vehicles[0].loop_rate_hz:g} Hz, {vehicles[0].avionics!r})",
            )
        vehicles.append(spec)

    wind = None if doc.wind is None else _core(WindParams, _tuples(_given(doc.wind, WIND_KEYS)), ("wind",))
    gps = _core(GpsParams, _given(doc.gps, GPS_KEYS), ("gps",))
    link = _link(doc.link, rate, len(vehicles))
    key = None if doc.signing is None else _signing_key(doc.signing.key_file, base_dir)
    own = [k for k, v in enumerate(vehicles) if v.signing_key is not None]
    if key is not None or own:  # signed traffic: the budget and the slots count the 13-byte signature
        where = ("signing", "key_file") if key is not None else ("vehicle", own[0], "signing_key_file")
        if link.mavlink_version != 2:
            raise _Fail(
                where, "signing needs MAVLink 2 ([link] mavlink_version = 1 frames cannot carry a signature)"
            )
        if link.budget.get("signing") is False:
            raise _Fail(("link", "signing"), "false contradicts the signing keys (every frame is signed)")
        if own and key is None and len(own) < len(vehicles):
            k = next(k for k in range(len(vehicles)) if k not in own)
            raise _Fail(
                ("vehicle", k, "signing_key_file"),
                "missing: with per-vehicle keys every vehicle "
                "needs one (or give a fleet key, [signing] key_file)",
            )
        link = dataclasses.replace(link, budget={**link.budget, "signing": True})
    faults = _faults(doc.fault, duration, names)
    for k, f in enumerate(faults):
        if f.kind == "radio_outage" and link.mode != "radio":
            raise _Fail(
                ("fault", k, "kind"),
                f'a radio_outage needs the radio ([link] mode = "radio"; this fleet\'s is {link.mode!r})',
            )
    return FleetConfig(
        source=source,
        name=fleet.name if fleet.name is not None else Path(source).stem,
        description=fleet.description or "",
        duration_s=duration,
        seed=fleet.seed if fleet.seed is not None else 0,
        origin_lla=origin_lla,
        centre0_m=centre0,
        phases=tuple(phases),
        guidance_rate_hz=rate,
        position_source=position_source,
        guidance=guidance,
        vehicles=tuple(vehicles),
        wind=wind,
        gps=gps,
        link=link,
        signing_key=key,
        raw=data,
        signing_key_file=None if doc.signing is None else _signing_key_path(doc.signing.key_file, base_dir),
        faults=faults,
    )


def _faults(items, duration_s: float, names: set[str]) -> tuple[FaultSpec, ...]:
    faults: list[FaultSpec] = []
    for k, f in enumerate(items):
        where = ("fault", k)
        if f.kind == "gps_dropout" and f.vehicle is None:
            raise _Fail((*where, "vehicle"), "a gps_dropout needs the vehicle it happens to")
        if f.kind != "gps_dropout" and f.vehicle is not None:
            raise _Fail((*where, "vehicle"), f"a {f.kind} is not any one vehicle's; remove vehicle")
        if f.vehicle is not None and f.vehicle not in names:
            raise _Fail((*where, "vehicle"), f"no [[vehicle]] named {f.vehicle!r}")
        if f.at_s >= duration_s:
            raise _Fail(
                (*where, "at_s"), f"must be before the end of the run ({duration_s:g} s); got {f.at_s:g}"
            )
        spec = FaultSpec(f.kind, f.at_s, f.duration_s, f.vehicle)
        for other in faults:
            if (
                (other.kind, other.vehicle) == (spec.kind, spec.vehicle)
                and other.at_s < spec.end_s
                and spec.at_s < other.end_s
            ):
                raise _Fail(
                    (*where, "at_s"), f"overlaps the {other.kind} from {other.at_s:g} s to {other.end_s:g} s"
                )
        faults.append(spec)
    return tuple(faults)


def _parse(
    data: dict, source: str, text: str | None, overridden: set[KeyPath], base_dir: Path
) -> FleetConfig:
    sections = _sections(text)

    def error(path: KeyPath, problem: str) -> FleetError:
        hidden = any(path[: len(o)] == o for o in overridden)  # the value came from an override
        return FleetError(source, _key(path), problem, None if hidden else _line_of(sections, path))

    try:
        doc = _Document.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        first = errors[0]
        if first["type"] == "missing":  # an unknown key beside it is likely its misspelling: say that
            first = next(
                (
                    e
                    for e in errors
                    if e["type"] == "extra_forbidden" and tuple(e["loc"][:-1]) == tuple(first["loc"][:-1])
                ),
                first,
            )
        path, problem = _problem(first, data)
        raise error(path, problem) from None
    try:
        return _build(doc, data, source, base_dir)
    except _Fail as fail:
        raise error(fail.path, fail.problem) from None


# -- the API --------------------------------------------------------------------------------------
def parse_fleet(data: dict, source: str = "<fleet>") -> FleetConfig:
    """Validate a parsed fleet document (see the module docstring for its tables)."""
    return _parse(data, source, None, set(), Path(source).parent)


def _override_path(data: dict, dotted: str, source: str) -> KeyPath:
    """``"vehicle.0.sysid"`` -> ``("vehicle", 0, "sysid")``, checked against the schema."""

    def bad(problem: str) -> FleetError:
        return FleetError(source, f"override {dotted}", problem)

    parts = dotted.split(".")
    table = parts[0]
    if table not in TOP_LEVEL:
        raise bad(f"unknown table {table!r} (known: {', '.join(TOP_LEVEL)})")
    rest: list = parts[1:]
    path: list = [table]
    if table in ARRAY_TABLES:
        items = data.get(table)
        n = len(items) if isinstance(items, list) else 0
        if not rest or not rest[0].isdigit() or int(rest[0]) >= n:
            raise bad(
                f"needs an index 0..{n - 1} of the file's [[{table}]] tables, then a key"
                if n
                else f"the file has no [[{table}]] table"
            )
        path.append(int(rest.pop(0)))
    known = KNOWN[(table,)]
    if not rest or rest[0] not in known:
        raise bad(f"unknown key {rest[0] if rest else ''!r} (known: {', '.join(known)})")
    path.append(rest.pop(0))
    sub = (table, path[-1])
    if sub in KNOWN and rest:
        if rest[0] not in KNOWN[sub]:
            raise bad(f"unknown key {rest[0]!r} (known: {', '.join(KNOWN[sub])})")
        path.append(rest.pop(0))
    elif sub in FREE_TABLES and rest:
        path.append(rest.pop(0))
    if rest:
        raise bad(f"{'.'.join(map(str, path))} has no sub-key {rest[0]!r}")
    return tuple(path)


def apply_overrides(data: dict, overrides: dict[str, Any] | None, *, source: str = "<overrides>") -> dict:
    """A copy of ``data`` with dotted-key ``overrides`` applied, e.g. ``{"guidance.rate_hz": 2.0,
    "link.ber": 1e-3, "vehicle.0.sysid": 5}`` (array tables take a 0-based index). A path the
    schema does not know is a FleetError naming it; missing tables are created."""
    out = copy.deepcopy(data)
    for dotted, value in (overrides or {}).items():
        path = _override_path(out, dotted, source)
        node: Any = out
        for depth, part in enumerate(path[:-1], start=1):
            child = node[part] if isinstance(part, int) else node.setdefault(part, {})
            if not isinstance(child, list if isinstance(path[depth], int) else dict):
                raise FleetError(source, f"override {dotted}", f"{_key(path[:depth])} is not a table")
            node = child
        node[path[-1]] = value
    return out


def load_fleet(
    path: str | Path | None = None, *, seed: int | None = None, overrides: dict[str, Any] | None = None
) -> FleetConfig:
    """Read and validate a fleet file; ``None`` loads the embedded default (the paper scenario).

    ``seed`` replaces ``[fleet] seed``; ``overrides`` are dotted keys (:func:`apply_overrides`).
    Raises :class:`FleetError`.
    """
    if path is None:
        ref = resources.files("hil") / "fleets" / DEFAULT_FLEET
        with ref.open("rb") as fh:
            blob = fh.read()
        source, base_dir = f"<embedded {DEFAULT_FLEET}>", Path.cwd()
    else:
        source, base_dir = str(path), Path(path).parent
        try:
            blob = Path(path).read_bytes()
        except OSError as exc:
            raise FleetError(source, "", f"cannot read: {exc.strerror}") from None
    try:
        text = blob.decode("utf-8")
        data = tomllib.loads(text)
    except UnicodeDecodeError:
        raise FleetError(source, "", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        m = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
        line = int(m.group(1)) if m else None
        if m:
            message = f"{message[: m.start()]} (column {m.group(2)})"
        raise FleetError(source, "", f"TOML syntax error: {message}", line) from None
    changes = dict(overrides or {})
    if seed is not None:
        changes["fleet.seed"] = seed
    overridden = {_override_path(data, k, source) for k in changes}
    data = apply_overrides(data, changes, source=source)
    return _parse(data, source, text, overridden, base_dir)
