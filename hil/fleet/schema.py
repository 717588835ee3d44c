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
# [guidance] where: who evaluates the field. "ground": the station, which sends setpoints (the
# paper's experiment); "onboard": every vehicle, from its own fix and its neighbours' overheard
# reports, the station commanding the formation (firmware_model/firmware/onboard.py)
GUIDANCE_WHERE = ("ground", "onboard")
# [guidance] onboard_failsafe: FS_LONG_ACTN of an onboard vehicle that has lost every neighbour
ONBOARD_FAILSAFES = ("loiter", "rtl")
LINK_MODES = ("direct", "mavlink", "radio")
# [[vehicle]] autopilot: what flies the vehicle. "emulated": the bench's firmware-model (or, with
# gcs_url, whatever is at that URL); "arduplane-sitl": an ArduPlane SITL process the bench
# starts (hil/bench/sitl.py; the binary from --sitl PATH or ARDUPLANE_SITL).
AUTOPILOTS = ("emulated", "arduplane-sitl")
# [[vehicle]] airframe.gps: receiver classes as (stated accuracy m, the part two receivers of the
# class do not share m) for the safety distance and the plausibility gate.
GPS_CLASSES: dict[str, tuple[float, float] | None] = {
    "eb-85a": None,  # the emulated receiver: its numbers come from the [gps] model
    "ublox-m8": (2.5, 1.0),  # 2.5 m CEP (datasheet); 1.0 m between two (assumed)
    "sitl": (0.3, 0.05),  # ArduPilot SITL's simulated GPS: no noise by default (assumed margin)
}
TOPOLOGIES = ("star", "mesh")
# how the vehicles' reports go: their own stream, or each polled by the ground in its slot
# (gcs/report_polls.py)
REPORTS = ("stream", "polled")
ARRAY_TABLES = ("schedule", "network", "vehicle", "fault")
# [[network]]: at most this many MAVLink networks in one station (each its own sysid space; the
# bench's truth side channel tells them apart by the component id 1 + the network's index)
NETWORKS_MAX = 64
FAULT_KINDS = ("radio_outage", "gps_dropout", "radio_silence")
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


def _vector(n: int, *validators):
    return Annotated[list[Num], Field(min_length=n, max_length=n), *validators]


# The range of every numeric key (table, key) -> (low, high, unit, what), inclusive at both ends
# (a bound the core needs strictly, e.g. a positive duration, is the core's to refuse, with its
# reason). Ranges are what a user of a small fixed-wing fleet can mean, wide enough for any
# fleet file the project ships; a value outside is a typo or a unit mistake.
DAY_S = 86_400.0
RANGES: dict[tuple[str, str], tuple[float, float, str, str]] = {
    ("fleet", "duration_s"): (0.0, DAY_S, "s", "how long the fleet flies: up to a day"),
    ("fleet", "seed"): (0, 2**32 - 1, "", "the random seed: an unsigned 32-bit integer"),
    ("origin", "alt_m"): (-500.0, 10_000.0, "m", "the origin's altitude above MSL"),
    # the formation's pattern (gcs.potential.Pattern; the paper's Eqs. 1-8)
    ("pattern", "C_h"): (0.0, 1000.0, "", "the attraction gain"),
    ("pattern", "C_e"): (0.0, 1000.0, "", "the circulation gain"),
    ("pattern", "L_e"): (0.0, 10_000.0, "m", "the circulation length scale"),
    ("pattern", "C_r"): (0.0, 1000.0, "", "the repulsion gain"),
    ("pattern", "L_r"): (0.0, 10_000.0, "m", "the repulsion length scale"),
    ("pattern", "mu"): (0.0, 1000.0, "", "the bifurcation parameter"),
    ("pattern", "rho_d"): (0.0, 10_000.0, "m", "the ring's radius"),
    ("pattern", "T"): (-1000.0, 1000.0, "", "the pattern's shape vector, each element"),
    ("pattern", "euler_deg"): (-360.0, 360.0, "deg", "the pattern plane's Euler angles, each"),
    ("pattern", "speed_mps"): (0.0, 100.0, "m/s", "the formation's speed"),
    ("pattern", "course_deg"): (-360.0, 360.0, "deg", "the formation's course"),
    ("pattern", "C_p"): (0.0, 1000.0, "", "the plane-hold gain"),
    ("pattern", "repulsion_cutoff_m"): (0.0, 100_000.0, "m", "the distance beyond which repulsion is cut"),
    ("pattern", "cutoff_tol_mps"): (0.0, 10.0, "m/s", "the repulsion cut-off's tolerance"),
    ("pattern", "all_pairs_max_n"): (0, 100_000, "", "the fleet size up to which every pair is summed"),
    ("pattern", "C_s"): (0.0, 100.0, "1/s", "the ring's angular spacing gain"),
    ("formation", "centre_m"): (-100_000.0, 100_000.0, "m", "the centre's NED position, each element"),
    ("schedule", "at_s"): (0.0, DAY_S, "s", "when the phase starts"),
    # [guidance] (gcs.guidance.GuidanceParams)
    ("guidance", "rate_hz"): (0.0, 1000.0, "Hz", "the guidance rate"),
    ("guidance", "U_min_mps"): (0.0, 100.0, "m/s", "the lowest commanded airspeed"),
    ("guidance", "U_max_mps"): (0.0, 100.0, "m/s", "the highest commanded airspeed"),
    ("guidance", "pitch_max_deg"): (0.0, 90.0, "deg", "the pitch limit"),
    ("guidance", "phi_max_deg"): (0.0, 90.0, "deg", "the bank limit"),
    ("guidance", "k_psi_per_s"): (0.0, 100.0, "1/s", "the heading gain"),
    ("guidance", "roll_rate_dps"): (0.0, 720.0, "deg/s", "the roll-rate limit"),
    ("guidance", "trim_pitch_deg"): (-90.0, 90.0, "deg", "the trim pitch"),
    ("guidance", "lead_s"): (0.0, 10.0, "s", "the guidance lead"),
    ("guidance", "command_latency_s"): (0.0, 10.0, "s", "the command latency predicted"),
    ("guidance", "speed_deadband_mps"): (0.0, 100.0, "m/s", "the speed command's dead band"),
    ("guidance", "speed_interval_s"): (0.0, 3600.0, "s", "the speed command's interval"),
    ("guidance", "onboard_rate_hz"): (0.0, 1000.0, "Hz", "the rate of the vehicles' own field evaluation"),
    ("guidance", "neighbour_timeout_s"): (0.0, 3600.0, "s", "how long until an unheard neighbour is lost"),
    ("guidance", "neighbour_hold_s"): (0.0, 3600.0, "s", "how long an unheard neighbour stays in the sum"),
    ("guidance", "onboard_relative_speed_mps"): (
        0.0,
        100.0,
        "m/s",
        "the onboard field's bound on the relative speed",
    ),
    ("guidance", "speed_ratio_tau_s"): (0.0, 600.0, "s", "the ground/air speed ratio filter's time constant"),
    ("guidance", "course_deadband_deg"): (0.0, 90.0, "deg", "the course command's dead band"),
    ("guidance", "course_refresh_s"): (0.0, 600.0, "s", "the course command's refresh interval"),
    ("guidance", "track_k_along_per_s"): (0.0, 10.0, "1/s", "the track law's along-track gain"),
    ("guidance", "track_ki_along_per_s2"): (0.0, 10.0, "1/s^2", "the track law's along-track integral gain"),
    ("guidance", "track_k_cross_per_s"): (0.0, 10.0, "1/s", "the track law's cross-track gain"),
    ("guidance", "track_leash_m"): (0.1, 10_000.0, "m", "the track law's reference leash"),
    # [[vehicle]]
    ("vehicle", "position_m"): (-100_000.0, 100_000.0, "m", "the start offset, each element"),
    ("vehicle", "heading_deg"): (-360.0, 360.0, "deg", "the start heading"),
    # [[vehicle]] airframe = { ... } (gcs.config.VehicleFacts)
    ("airframe", "wingspan_m"): (0.05, 50.0, "m", "the wing span"),
    ("airframe", "airspeed_min_mps"): (0.0, 100.0, "m/s", "the lowest airspeed it flies"),
    ("airframe", "airspeed_cruise_mps"): (0.0, 100.0, "m/s", "its cruise airspeed"),
    ("airframe", "airspeed_max_mps"): (0.0, 100.0, "m/s", "the highest airspeed it flies"),
    ("airframe", "bank_max_deg"): (1.0, 89.0, "deg", "its bank limit"),
    # [wind] (firmware_model.world.wind.WindParams)
    ("wind", "steady_ned_mps"): (-50.0, 50.0, "m/s", "the steady wind, each element"),
    ("wind", "altitude_m"): (0.0, 20_000.0, "m", "the altitude of the gust model"),
    ("wind", "w20_mps"): (0.0, 50.0, "m/s", "the wind at 20 ft"),
    ("wind", "recompute_tol"): (0.0, 1.0, "", "the gust filter's recompute tolerance"),
    ("wind", "min_airspeed_mps"): (0.0, 100.0, "m/s", "the gust model's lowest airspeed"),
    # [gps] (firmware_model.sensors.gps.GpsParams)
    ("gps", "accuracy_m"): (0.0, 1000.0, "m", "the stated position accuracy"),
    ("gps", "vertical_factor"): (0.0, 100.0, "", "vertical error / horizontal error"),
    ("gps", "common_fraction"): (0.0, 1.0, "", "the part of the error common to the fleet"),
    ("gps", "own_correlation_time_s"): (0.0, 1e6, "s", "the own error's correlation time"),
    ("gps", "common_correlation_time_s"): (0.0, 1e6, "s", "the common error's correlation time"),
    # [link] (link.radio.params.RadioParams, link.budget.BudgetConfig)
    ("link", "air_bps"): (0.0, 1e8, "bit/s", "the air rate"),
    ("link", "channel"): (0, 255, "", "the radio channel"),
    ("link", "packet_max_bytes"): (0, 65_535, "bytes", "the largest air packet"),
    ("link", "preamble_bytes"): (0, 255, "bytes", "the preamble"),
    ("link", "sync_bytes"): (0, 255, "bytes", "the sync word"),
    ("link", "header_bytes"): (0, 255, "bytes", "the packet header"),
    ("link", "crc_bytes"): (0, 255, "bytes", "the packet CRC"),
    ("link", "fec_n"): (0, 255, "bytes", "the FEC code length"),
    ("link", "fec_k"): (0, 255, "bytes", "the FEC data length"),
    ("link", "turnaround_s"): (0.0, 1.0, "s", "the radio's turnaround"),
    ("link", "carrier_sense_s"): (0.0, 1.0, "s", "the carrier-sense time"),
    ("link", "sense_delay_s"): (0.0, 1.0, "s", "the carrier-sense delay"),
    ("link", "backoff_slot_s"): (0.0, 1.0, "s", "the back-off slot"),
    ("link", "backoff_max_slots"): (0, 1024, "", "the most back-off slots"),
    ("link", "tx_limit_s"): (0.0, 3600.0, "s", "the longest transmission (0: none)"),
    ("link", "tx_pause_s"): (0.0, 3600.0, "s", "the pause after the longest transmission"),
    ("link", "uart_baud"): (0, 4_000_000, "baud", "the UART rate"),
    ("link", "uart_bits_per_byte"): (0, 16, "bits", "UART bits per byte (start, data, stop)"),
    ("link", "modem_buffer_bytes"): (0, 1 << 20, "bytes", "the modem buffer"),
    ("link", "cts_off_free_bytes"): (0, 1 << 20, "bytes", "free space below which CTS drops"),
    ("link", "cts_on_free_bytes"): (0, 1 << 20, "bytes", "free space above which CTS rises"),
    ("link", "host_queue_bytes"): (0, 1 << 24, "bytes", "the host's queue"),
    ("link", "uart_out_buffer_bytes"): (0, 1 << 20, "bytes", "the UART output buffer"),
    ("link", "flush_gap_s"): (0.0, 1.0, "s", "the gap that flushes a packet"),
    ("link", "partial_flush_s"): (0.0, 10.0, "s", "the time that flushes a partial packet"),
    ("link", "ber"): (0.0, 0.5, "", "the bit error rate"),
    ("link", "tx_power_dbm"): (-50.0, 50.0, "dBm", "the transmit power"),
    ("link", "antenna_gain_dbi"): (-30.0, 50.0, "dBi", "the antenna gain"),
    ("link", "extra_loss_db"): (0.0, 300.0, "dB", "extra path loss"),
    ("link", "sensitivity_dbm"): (-200.0, 0.0, "dBm", "the receiver sensitivity"),
    ("link", "ber_at_sensitivity"): (0.0, 0.5, "", "the bit error rate at the sensitivity"),
    ("link", "noise_floor_dbm"): (-250.0, 0.0, "dBm", "the noise floor"),
    ("link", "nominal_range_m"): (0.0, 1e6, "m", "the nominal range"),
    ("link", "mavlink_version"): (1, 2, "", "the MAVLink version"),
    ("link", "uplink"): (0.0, 1000.0, "Hz", "a message's rate"),
    ("link", "downlink"): (0.0, 1000.0, "Hz", "a message's rate"),
    ("link", "ground"): (0.0, 1000.0, "Hz", "a message's rate"),
    ("link", "max_utilisation"): (0.0, 1.0, "", "the largest channel utilisation allowed"),
    ("fault", "at_s"): (0.0, DAY_S, "s", "when the fault starts"),
    ("fault", "duration_s"): (0.0, DAY_S, "s", "how long the fault lasts"),
}


def _bound(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _range_text(table: str, key: str) -> str:
    lo, hi, unit, what = RANGES[(table, key)]
    return f"{what}: {_bound(lo)}..{_bound(hi)}" + (f" {unit}" if unit else "")


def _in_range(table: str, key: str):
    """A validator: the value (or each element of a vector) within the key's range."""
    lo, hi, unit, what = RANGES[(table, key)]
    within = f"{_bound(lo)}..{_bound(hi)}" + (f" {unit}" if unit else "")

    def check(value):
        values = value if isinstance(value, list) else [value]
        if not all(lo <= v <= hi for v in values):
            raise ValueError(f"must be within {within} ({what}); got {value!r}")
        return value

    return AfterValidator(check)


def _rates_in_range(table: str, key: str):
    """A validator: every number of a ``MESSAGE = rate`` table within the key's range (the
    words, e.g. "guidance", are the core's to check)."""
    lo, hi, unit, what = RANGES[(table, key)]

    def check(table_value):
        for message, rate in table_value.items():
            number = isinstance(rate, (int, float)) and not isinstance(rate, bool)
            if number and not lo <= rate <= hi:
                raise ValueError(
                    f"{key}.{message}: must be within {_bound(lo)}..{_bound(hi)} {unit} ({what}); got {rate!r}"
                )
        return table_value

    return AfterValidator(check)


def _ranged(table: str, key: str, base=None):
    """``base`` (Num; Int for an integer range) limited to the key's range, the range in its
    description."""
    lo, hi, _, _ = RANGES[(table, key)]
    if base is None:
        base = Int if isinstance(lo, int) and isinstance(hi, int) else Num
    return Annotated[base, _in_range(table, key), Field(description=_range_text(table, key))]


def _schema_type(hint, table: str = "", key: str = ""):
    """A core dataclass field's type hint -> the strict pydantic type of its fleet-file key
    (a number within its range, ``RANGES[(table, key)]``)."""
    if hint is float:
        return _ranged(table, key, Num)
    if hint is bool:
        return Bool
    if hint is int:
        return _ranged(table, key, Int)
    if hint is str:
        return Str
    if hint is dict or typing.get_origin(hint) is dict:
        if (table, key) in RANGES:  # MESSAGE = rate: the numbers within the range
            return Annotated[
                dict[Str, Any], _rates_in_range(table, key), Field(description=_range_text(table, key))
            ]
        return dict[Str, Any]
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple and args and Ellipsis not in args:
        return _vector(len(args), _in_range(table, key), Field(description=_range_text(table, key)))
    if origin in (Union, types.UnionType):
        (only,) = [a for a in args if a is not type(None)]  # TOML has no null: None is "not given"
        return _schema_type(only, table, key)
    raise TypeError(f"no fleet-file type for {hint!r}")


def _core_keys(cls, skip: tuple[str, ...] = ()) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.init and f.name not in skip)


def _core_fields(cls, table: str, skip: tuple[str, ...] = ()) -> dict:
    """Optional pydantic fields for a core dataclass's keywords; None means "the core's default".
    ``table``: where their ranges are (``RANGES``)."""
    hints = typing.get_type_hints(cls)
    return {name: (Optional[_schema_type(hints[name], table, name)], None) for name in _core_keys(cls, skip)}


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
# the budget's vehicle count is the fleet's, its radio [link]'s, its guidance rate and onboard
# flag [guidance]'s
BUDGET_KEYS = _core_keys(BudgetConfig, skip=("n_vehicles", "radio", "guidance_rate_hz", "onboard"))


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

    The scheme, and for UDP and TCP the options and ``HOST:PORT``, are checked here; a device or a busy
    port can only be found out by opening it.
    """
    scheme, rest, options = parse_url(url)
    if scheme not in SCHEMES:
        raise TransportError(f"unknown transport scheme {scheme!r} in {url!r}; {URL_GRAMMAR}")
    if scheme in ("udpin", "udpout", "tcpin"):
        check_options(url, options, ())
        parse_host_port(url, rest)
    elif scheme == "tcp":
        check_options(url, options, ("timeout",))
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
    alt_m: _ranged("origin", "alt_m") | None = None


class FleetTable(_Table):
    name: Str | None = None
    description: Str | None = None
    duration_s: Annotated[_ranged("fleet", "duration_s"), Field(gt=0)]
    seed: _ranged("fleet", "seed") | None = None
    origin: Origin | None = None


Formation = create_model(
    "Formation",
    __base__=_Table,
    **_core_fields(Pattern, "pattern"),
    centre_m=(
        Optional[
            _vector(
                3, _in_range("formation", "centre_m"), Field(description=_range_text("formation", "centre_m"))
            )
        ],
        None,
    ),
)
Schedule = create_model(
    "Schedule",
    __base__=_Table,
    at_s=(Annotated[_ranged("schedule", "at_s"), Field(gt=0)], ...),
    **_core_fields(Pattern, "pattern"),
)
Guidance = create_model(
    "Guidance",
    __base__=_Table,
    rate_hz=(Optional[Annotated[_ranged("guidance", "rate_hz"), Field(gt=0)]], None),
    position_source=(Optional[Literal[POSITION_SOURCES]], None),
    where=(Optional[Literal[GUIDANCE_WHERE]], None),
    onboard_rate_hz=(Optional[Annotated[_ranged("guidance", "onboard_rate_hz"), Field(gt=0)]], None),
    neighbour_timeout_s=(Optional[Annotated[_ranged("guidance", "neighbour_timeout_s"), Field(gt=0)]], None),
    neighbour_hold_s=(Optional[Annotated[_ranged("guidance", "neighbour_hold_s"), Field(gt=0)]], None),
    onboard_failsafe=(Optional[Literal[ONBOARD_FAILSAFES]], None),
    onboard_relative_speed_mps=(
        Optional[Annotated[_ranged("guidance", "onboard_relative_speed_mps"), Field(gt=0)]],
        None,
    ),
    **_core_fields(GuidanceParams, "guidance"),
)


class Airframe(_Table):
    """A vehicle's published facts where they are not the emulated Savanna's (VehicleFacts)."""

    wingspan_m: _ranged("airframe", "wingspan_m") | None = None
    airspeed_min_mps: _ranged("airframe", "airspeed_min_mps") | None = None
    airspeed_cruise_mps: _ranged("airframe", "airspeed_cruise_mps") | None = None
    airspeed_max_mps: _ranged("airframe", "airspeed_max_mps") | None = None
    bank_max_deg: _ranged("airframe", "bank_max_deg") | None = None
    gps: Literal[tuple(GPS_CLASSES)] | None = None
    speed_is_airspeed: bool | None = None  # the speed it is told is an airspeed (ArduPlane: yes)


class VehicleDefaults(_Table):
    airframe: Airframe | None = None
    autopilot: Literal[AUTOPILOTS] | None = None
    loop_rate_hz: LoopRate | None = None
    avionics: Avionics | None = None
    command_profile: CommandProfile | None = None


def _check_listen(url: str) -> str:
    if not url.startswith("udpin:"):
        raise ValueError(
            f"must be a udpin: URL (the station's one server socket for the network's vehicles); got {url!r}"
        )
    return url


class Network(_Table):
    """One MAVLink network of the station: its own sysid space (1..250) behind its own endpoint."""

    name: Name
    # the station's server socket for the network's vehicles without a gcs_url of their own
    # (as --listen for one network); None: --listen's, or on the bench a socket of its own
    listen: Annotated[Url, AfterValidator(_check_listen)] | None = None


class Vehicle(_Table):
    name: Name
    network: Name | None = None  # a [[network]] name; default the first network
    sysid: Annotated[Int, AfterValidator(_check_sysid)] | None = None
    position_m: (
        _vector(
            3, _in_range("vehicle", "position_m"), Field(description=_range_text("vehicle", "position_m"))
        )
        | None
    ) = None
    heading_deg: _ranged("vehicle", "heading_deg") | None = None
    loop_rate_hz: LoopRate | None = None
    avionics: Avionics | None = None
    command_profile: CommandProfile | None = None
    gcs_url: Url | None = None
    firmware_url: Url | None = None
    signing_key_file: Str | None = None
    autopilot: Literal[AUTOPILOTS] | None = None
    airframe: Airframe | None = None


Wind = create_model("Wind", __base__=_Table, **_core_fields(WindParams, "wind"))
Gps = create_model(
    "Gps",
    __base__=_Table,
    **_core_fields(GpsParams, "gps", skip=tuple(k for k in _core_keys(GpsParams) if k not in GPS_KEYS)),
)
Link = create_model(
    "Link",
    __base__=_Table,
    mode=(Optional[Literal[LINK_MODES]], None),
    preset=(Optional[Literal[tuple(PRESETS)]], None),
    topology=(Optional[Literal[TOPOLOGIES]], None),
    reports=(Optional[Literal[REPORTS]], None),
    **_core_fields(RadioParams, "link"),
    **_core_fields(BudgetConfig, "link", skip=("n_vehicles", "radio", "guidance_rate_hz", "onboard")),
)


class Signing(_Table):
    key_file: Str


class Fault(_Table):
    kind: Literal[FAULT_KINDS]
    at_s: _ranged("fault", "at_s")
    duration_s: Annotated[_ranged("fault", "duration_s"), Field(gt=0)]
    vehicle: Name | None = None


class Document(_Table):
    fleet: FleetTable
    formation: Formation | None = None
    schedule: list[Schedule] = []
    guidance: Guidance | None = None
    vehicles: VehicleDefaults | None = None
    network: list[Network] = []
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
    ("vehicles", "airframe"): tuple(Airframe.model_fields),
    ("network",): tuple(Network.model_fields),
    ("vehicle",): tuple(Vehicle.model_fields),
    ("vehicle", "airframe"): tuple(Airframe.model_fields),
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
