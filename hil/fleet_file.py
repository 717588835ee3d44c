"""The fleet file: one TOML document that says what to fly and how.

Tables (every key optional unless marked; unknown keys are errors, to catch typos)::

    [fleet]       name, description, duration_s (required), seed, origin = {lat_deg, lon_deg, alt_m}
    [formation]   the pattern at t = 0: every gcs.potential.Pattern keyword (C_h, C_e, L_e, C_r,
                  L_r, mu, rho_d, T, euler_deg, speed_mps, course_deg, plane_hold, C_p, ...),
                  plus centre_m = [n, e, d], the formation centre's NED position at t = 0
    [[schedule]]  at_s (required) and any [formation] pattern key: a parameter change at at_s
    [guidance]    rate_hz, position_source ("truth" | "gps"), and GuidanceParams keys
    [vehicles]    defaults for every [[vehicle]]: loop_rate_hz, avionics ("ideal" | "fixed-servo" |
                  "emulated": truth + float servo, truth + fixed-point servo, or the SH7145F avionics)
    [[vehicle]]   name (required), sysid, position_m = [n, e, d] offset from the centre at t = 0,
                  heading_deg, connect (a transport URL, used by the real-time runners)
    [wind]        optional: steady_ned_mps = [n, e, d], intensity ("none" | "light" | "moderate" |
                  "severe", Dryden turbulence), altitude_m (for the scale lengths); no table is
                  still air, as in the paper
    [link]        radio and MAVLink parameters, read by link/; plus ``mode`` ("direct" | "mavlink" |
                  "radio", default "direct"), the ground station's: when ``mode`` is given the
                  whole table is checked here (gcs/ground_endpoint.py ``parse_link_table``)

Errors: :class:`FleetError` carries the file, the key (``[formation] L_e``) and the problem,
and ``str()`` gives the one line the CLIs print before exiting with code 2.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, dataclass, fields
from importlib import resources
from pathlib import Path

from firmware_model import AVIONICS_KINDS as AVIONICS
from gcs.guidance import GuidanceParams
from link import wire
from gcs.potential import Pattern, PatternError

DEFAULT_FLEET = "paper-ideal.toml"
TOP_LEVEL = ("fleet", "formation", "schedule", "guidance", "vehicles", "vehicle", "wind", "link")
POSITION_SOURCES = ("truth", "gps")


class FleetError(ValueError):
    """A bad fleet file: ``FILE: [table] key: problem``."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key}: {problem}" if key else f"{source}: {problem}")


@dataclass(frozen=True)
class VehicleSpec:
    name: str
    sysid: int
    offset_m: tuple[float, float, float]  # NED offset from the formation centre at t = 0
    heading_deg: float
    connect: str | None
    loop_rate_hz: float
    avionics: str


@dataclass(frozen=True)
class Phase:
    start_s: float
    pattern: Pattern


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
    wind: object | None  # firmware_model.wind.WindParams, or None: still air
    link: dict
    raw: dict

    def phase_index_at(self, t_s: float) -> int:
        idx = 0
        for k, ph in enumerate(self.phases):
            if ph.start_s <= t_s + 1e-12:
                idx = k
        return idx

    def pattern_at(self, t_s: float) -> Pattern:
        return self.phases[self.phase_index_at(t_s)].pattern


PATTERN_KEYS = tuple(f.name for f in fields(Pattern) if f.init)


def _number(src: str, key: str, value, *, positive=False, nonneg=False, integer=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FleetError(src, key, f"must be a number; got {value!r}")
    if not math.isfinite(value):
        raise FleetError(src, key, f"must be finite; got {value!r}")
    if integer and int(value) != value:
        raise FleetError(src, key, f"must be an integer; got {value!r}")
    if positive and not value > 0:
        raise FleetError(src, key, f"must be > 0; got {value!r}")
    if nonneg and value < 0:
        raise FleetError(src, key, f"must be >= 0; got {value!r}")
    return int(value) if integer else float(value)


def _vector(src: str, key: str, value, length: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != length:
        raise FleetError(src, key, f"must be a list of {length} numbers; got {value!r}")
    return tuple(_number(src, key, v) for v in value)


def _table(src: str, data: dict, name: str, allowed: tuple[str, ...]) -> dict:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise FleetError(src, f"[{name}]", "must be a table")
    for key in table:
        if key not in allowed:
            raise FleetError(src, f"[{name}] {key}", f"unknown key (known: {', '.join(allowed)})")
    return table


REQUIRED_PATTERN_KEYS = tuple(f.name for f in fields(Pattern) if f.init and f.default is MISSING and f.default_factory is MISSING)


def _pattern(src: str, where: str, values: dict) -> Pattern:
    missing = [k for k in REQUIRED_PATTERN_KEYS if k not in values]
    if missing:
        raise FleetError(src, where, f"missing required keys: {', '.join(missing)}")
    try:
        return Pattern(**values)
    except PatternError as exc:
        message = str(exc)
        param = message.split(" ", 1)[0]
        raise FleetError(src, f"{where} {param}", message) from None
    except TypeError as exc:  # missing required Pattern keywords
        raise FleetError(src, where, str(exc).replace("Pattern.__init__()", "pattern")) from None


def parse_fleet(data: dict, source: str = "<fleet>") -> FleetConfig:
    """Validate a parsed fleet document (see the module docstring for its tables)."""
    src = source
    for key in data:
        if key not in TOP_LEVEL:
            raise FleetError(src, f"[{key}]", f"unknown table (known: {', '.join(TOP_LEVEL)})")

    fleet = _table(src, data, "fleet", ("name", "description", "duration_s", "seed", "origin"))
    if "duration_s" not in fleet:
        raise FleetError(src, "[fleet] duration_s", "is required")
    duration = _number(src, "[fleet] duration_s", fleet["duration_s"], positive=True)
    seed = _number(src, "[fleet] seed", fleet.get("seed", 0), integer=True, nonneg=True)
    origin = fleet.get("origin", {"lat_deg": 35.0, "lon_deg": 139.0, "alt_m": 0.0})
    if not isinstance(origin, dict) or set(origin) - {"lat_deg", "lon_deg", "alt_m"}:
        raise FleetError(src, "[fleet] origin", f"must be {{lat_deg, lon_deg, alt_m}}; got {origin!r}")
    lat = _number(src, "[fleet] origin.lat_deg", origin.get("lat_deg", 35.0))
    lon = _number(src, "[fleet] origin.lon_deg", origin.get("lon_deg", 139.0))
    alt = _number(src, "[fleet] origin.alt_m", origin.get("alt_m", 0.0))
    if not -90 <= lat <= 90:
        raise FleetError(src, "[fleet] origin.lat_deg", f"must be within -90..90; got {lat}")
    if not -180 <= lon <= 180:
        raise FleetError(src, "[fleet] origin.lon_deg", f"must be within -180..180; got {lon}")

    form = _table(src, data, "formation", PATTERN_KEYS + ("centre_m",))
    centre0 = _vector(src, "[formation] centre_m", form.get("centre_m", [0.0, 0.0, -100.0]), 3)
    base = {k: v for k, v in form.items() if k != "centre_m"}
    phases = [Phase(0.0, _pattern(src, "[formation]", base))]

    schedule = data.get("schedule", [])
    if not isinstance(schedule, list):
        raise FleetError(src, "[[schedule]]", "must be an array of tables ([[schedule]])")
    last_t = 0.0
    current = dict(base)
    for k, item in enumerate(schedule):
        where = f"[[schedule]] #{k + 1}"
        if not isinstance(item, dict):
            raise FleetError(src, where, "must be a table")
        for key in item:
            if key != "at_s" and key not in PATTERN_KEYS:
                raise FleetError(src, f"{where} {key}", f"unknown key (known: at_s, {', '.join(PATTERN_KEYS)})")
        if "at_s" not in item:
            raise FleetError(src, f"{where} at_s", "is required")
        t = _number(src, f"{where} at_s", item["at_s"], positive=True)
        if t <= last_t:
            raise FleetError(src, f"{where} at_s", f"must be later than the previous change ({last_t} s); got {t}")
        if t >= duration:
            raise FleetError(src, f"{where} at_s", f"must be before the end of the run ({duration} s); got {t}")
        last_t = t
        current.update({key: v for key, v in item.items() if key != "at_s"})
        phases.append(Phase(t, _pattern(src, where, current)))

    gkeys = ("rate_hz", "position_source") + tuple(f.name for f in fields(GuidanceParams))
    gtab = _table(src, data, "guidance", gkeys)
    rate = _number(src, "[guidance] rate_hz", gtab.get("rate_hz", 50.0), positive=True)
    if rate > 1000:
        raise FleetError(src, "[guidance] rate_hz", f"must be <= 1000 Hz; got {rate}")
    position_source = gtab.get("position_source", "truth")
    if position_source not in POSITION_SOURCES:
        raise FleetError(src, "[guidance] position_source", f"must be one of {POSITION_SOURCES}; got {position_source!r}")
    try:
        guidance = GuidanceParams(**{k: v for k, v in gtab.items() if k not in ("rate_hz", "position_source")})
    except ValueError as exc:
        raise FleetError(src, "[guidance]", str(exc)) from None

    vdef = _table(src, data, "vehicles", ("loop_rate_hz", "avionics"))
    loop_rate = _number(src, "[vehicles] loop_rate_hz", vdef.get("loop_rate_hz", 100.0), positive=True)
    avionics = vdef.get("avionics", "ideal")
    if avionics not in AVIONICS:
        raise FleetError(src, "[vehicles] avionics", f"must be one of {AVIONICS}; got {avionics!r}")

    vlist = data.get("vehicle", [])
    if not isinstance(vlist, list) or not vlist:
        raise FleetError(src, "[[vehicle]]", "at least one [[vehicle]] table is required")
    vehicles = []
    names: set[str] = set()
    sysids: set[int] = set()
    vkeys = ("name", "sysid", "position_m", "heading_deg", "connect", "loop_rate_hz", "avionics")
    for k, v in enumerate(vlist):
        where = f"[[vehicle]] #{k + 1}"
        if not isinstance(v, dict):
            raise FleetError(src, where, "must be a table")
        for key in v:
            if key not in vkeys:
                raise FleetError(src, f"{where} {key}", f"unknown key (known: {', '.join(vkeys)})")
        name = v.get("name")
        if not isinstance(name, str) or not name or any(c.isspace() for c in name):
            raise FleetError(src, f"{where} name", f"must be a non-empty string without spaces; got {name!r}")
        if name in names:
            raise FleetError(src, f"{where} name", f"duplicate vehicle name {name!r}")
        names.add(name)
        sysid = _number(src, f"{where} sysid", v.get("sysid", k + 1), integer=True)
        if not wire.SYSID_MIN <= sysid <= wire.SYSID_MAX:
            raise FleetError(
                src, f"{where} sysid",
                f"must be within {wire.SYSID_MIN}..{wire.SYSID_MAX} (0 is broadcast, 251..255 ground software); got {sysid}",
            )
        if sysid in sysids:
            raise FleetError(src, f"{where} sysid", f"duplicate sysid {sysid}")
        sysids.add(sysid)
        offset = _vector(src, f"{where} position_m", v.get("position_m", [0.0, 0.0, 0.0]), 3)
        heading = _number(src, f"{where} heading_deg", v.get("heading_deg", phases[0].pattern.course_deg))
        connect = v.get("connect")
        if connect is not None and not isinstance(connect, str):
            raise FleetError(src, f"{where} connect", f"must be a transport URL string; got {connect!r}")
        lr = _number(src, f"{where} loop_rate_hz", v.get("loop_rate_hz", loop_rate), positive=True)
        av = v.get("avionics", avionics)
        if av not in AVIONICS:
            raise FleetError(src, f"{where} avionics", f"must be one of {AVIONICS}; got {av!r}")
        vehicles.append(VehicleSpec(name, sysid, offset, heading, connect, lr, av))
    if len({v.loop_rate_hz for v in vehicles}) > 1 or len({v.avionics for v in vehicles}) > 1:
        raise FleetError(src, "[[vehicle]]", "all vehicles of one lockstep fleet must share loop_rate_hz and avionics")

    wind = None
    if "wind" in data:
        from firmware_model.wind import WindParams

        wtab = _table(src, data, "wind", ("steady_ned_mps", "intensity", "altitude_m"))
        kw = dict(wtab)
        if "steady_ned_mps" in kw:
            kw["steady_ned_mps"] = _vector(src, "[wind] steady_ned_mps", kw["steady_ned_mps"], 3)
        if "altitude_m" in kw:
            kw["altitude_m"] = _number(src, "[wind] altitude_m", kw["altitude_m"], positive=True)
        try:
            wind = WindParams(**kw)
        except ValueError as exc:
            raise FleetError(src, "[wind]", str(exc)) from None

    link = data.get("link", {})
    if not isinstance(link, dict):
        raise FleetError(src, "[link]", "must be a table")
    if "mode" in link:  # the ground station flies through this link: check the table now
        from gcs.ground_endpoint import parse_link_table

        parse_link_table(link, src, rate, len(vehicles))
    return FleetConfig(
        source=src,
        name=str(fleet.get("name", Path(src).stem)),
        description=str(fleet.get("description", "")),
        duration_s=duration,
        seed=seed,
        origin_lla=(lat, lon, alt),
        centre0_m=centre0,
        phases=tuple(phases),
        guidance_rate_hz=rate,
        position_source=position_source,
        guidance=guidance,
        vehicles=tuple(vehicles),
        wind=wind,
        link=link,
        raw=data,
    )


def load_fleet(path: str | Path | None = None) -> FleetConfig:
    """Read and validate a fleet file; ``None`` loads the embedded default (the paper scenario)."""
    if path is None:
        ref = resources.files("hil") / "fleets" / DEFAULT_FLEET
        with ref.open("rb") as fh:
            text = fh.read()
        source = f"<embedded {DEFAULT_FLEET}>"
    else:
        source = str(path)
        try:
            text = Path(path).read_bytes()
        except OSError as exc:
            raise FleetError(source, "", f"cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise FleetError(source, "", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise FleetError(source, "", f"TOML syntax error: {exc}") from None
    return parse_fleet(data, source)
