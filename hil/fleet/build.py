"""A fleet document the schema accepted -> :class:`hil.fleet.config.FleetConfig` (the second pass).

The cores' own dataclasses check the values: each refuses with a ``link.validate.ParamError``
that names its field, and the field is the fleet file's key (``[link] ber`` is
``RadioParams.ber``), so a refusal is reported at that key and its line. Then the rules across
tables run: the schedule's times, unique vehicle names and sysids, one loop rate and avionics
per fleet, the signing keys (read by ``link.signing.load_key_file``) and MAVLink 2, the link
budget at the one guidance rate (``[guidance] rate_hz``), the fault script. Every refusal is a
:class:`hil.fleet.errors.Fail` at a key path.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from pydantic import BaseModel

from firmware_model.sensors.gps import GpsParams
from firmware_model.world.wind import WindParams
from gcs.config import Phase
from gcs.guidance import GuidanceParams
from gcs.potential import Pattern
from hil.fleet.config import FaultSpec, FleetConfig, LinkSettings, NetworkSpec, VehicleSpec
from hil.fleet.errors import Fail, KeyPath
from hil.fleet.schema import (
    AUTOPILOTS,
    BUDGET_KEYS,
    DEFAULT_AVIONICS,
    DEFAULT_CENTRE_M,
    DEFAULT_GUIDANCE_RATE_HZ,
    DEFAULT_LOOP_RATE_HZ,
    DEFAULT_ORIGIN_LLA,
    GPS_KEYS,
    GUIDANCE_KEYS,
    GUIDANCE_WHERE,
    LINK_MODES,
    NETWORKS_MAX,
    PATTERN_KEYS,
    POSITION_SOURCES,
    RADIO_KEYS,
    REPORTS,
    REQUIRED_PATTERN_KEYS,
    TOPOLOGIES,
    WIND_KEYS,
    Document,
    Origin,
    VehicleDefaults,
)
from link import wire
from link.budget import GUIDANCE, BudgetConfig
from link.radio.params import PRESETS, RadioParams
from link.signing import SigningKeyError, load_key_file
from link.validate import ParamError


def given(model: BaseModel | None, keys: tuple[str, ...]) -> dict:
    """The keys of ``keys`` the document gives in ``model`` (pass-1 types), in ``keys`` order."""
    if model is None:
        return {}
    return {k: getattr(model, k) for k in keys if k in model.model_fields_set}


def _tuples(values: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}


def core(make, keys: dict, where: KeyPath):
    """``make(**keys)``, a core object; its refusal is reported at the field it names.

    A rule across fields names them all (``fec_k``, ``fec_n``): the first the document gives is
    the key reported. A refusal that names no field is the table's."""
    try:
        return make(**keys)
    except ValueError as exc:
        fields = exc.fields if isinstance(exc, ParamError) else ()
        key = next((f for f in fields if f in keys), fields[0] if fields else None)
        text = str(exc)
        if key is None:
            raise Fail(where, text) from None
        raise Fail((*where, key), text.removeprefix(f"{key}: ")) from None  # no "KEY: KEY: ..."


def _pattern(values: dict, where: KeyPath) -> Pattern:
    missing = [k for k in REQUIRED_PATTERN_KEYS if k not in values]
    if missing:
        raise Fail(where, f"missing required keys: {', '.join(missing)}")
    return core(Pattern, _tuples(values), where)


def _phases(doc: Document, duration_s: float) -> list[Phase]:
    """``[formation]`` and every ``[[schedule]]``: the pattern from each change on."""
    base = given(doc.formation, PATTERN_KEYS)
    phases = [Phase(0.0, _pattern(base, ("formation",)))]
    last_t, current = 0.0, dict(base)
    for k, item in enumerate(doc.schedule):
        where = ("schedule", k)
        t = item.at_s
        if t <= last_t:
            raise Fail((*where, "at_s"), f"must be later than the previous change ({last_t:g} s); got {t:g}")
        if t >= duration_s:
            raise Fail((*where, "at_s"), f"must be before the end of the run ({duration_s:g} s); got {t:g}")
        last_t = t
        current.update(given(item, PATTERN_KEYS))
        phases.append(Phase(t, _pattern(current, where)))
    return phases


def key_file_path(key_file: str, base_dir: Path) -> Path:
    """``key_file`` as the fleet file means it: a relative path is relative to the fleet file."""
    path = Path(key_file).expanduser()
    return path if path.is_absolute() else base_dir / path


def _signing_key(key_file: str, base_dir: Path, where: KeyPath) -> bytes:
    try:
        return load_key_file(key_file_path(key_file, base_dir))
    except SigningKeyError as exc:
        raise Fail(where, str(exc)) from None


def _networks(doc: Document) -> tuple[NetworkSpec, ...]:
    """The ``[[network]]`` tables: unique names and listening URLs, at most NETWORKS_MAX."""
    out: list[NetworkSpec] = []
    for k, n in enumerate(doc.network):
        where = ("network", k)
        if k >= NETWORKS_MAX:
            raise Fail(where, f"at most {NETWORKS_MAX} networks in one station")
        if any(n.name == other.name for other in out):
            raise Fail((*where, "name"), f"duplicate network name {n.name!r}")
        if n.listen is not None and not n.listen.endswith(":0") and any(n.listen == o.listen for o in out):
            raise Fail(
                (*where, "listen"),
                f"{n.listen!r} is already network {out[[o.listen for o in out].index(n.listen)].name!r}'s",
            )
        out.append(NetworkSpec(n.name, n.listen))
    return tuple(out)


def _vehicles(
    doc: Document, course_deg: float, base_dir: Path, networks: tuple[NetworkSpec, ...] = ()
) -> list[VehicleSpec]:
    vdef = doc.vehicles or VehicleDefaults()
    loop_rate = vdef.loop_rate_hz if vdef.loop_rate_hz is not None else DEFAULT_LOOP_RATE_HZ
    avionics = vdef.avionics or DEFAULT_AVIONICS
    profile = vdef.command_profile or wire.COMMAND_PROFILES[0]
    autopilot = vdef.autopilot or AUTOPILOTS[0]
    airframe0 = {} if vdef.airframe is None else vdef.airframe.model_dump(exclude_none=True)
    vehicles: list[VehicleSpec] = []
    names = [n.name for n in networks]
    sysids: list[set[int]] = [set() for _ in networks] or [set()]  # per network
    placed = [0] * len(sysids)  # vehicles in each network so far
    for k, v in enumerate(doc.vehicle):
        where = ("vehicle", k)
        if any(v.name == other.name for other in vehicles):
            raise Fail((*where, "name"), f"duplicate vehicle name {v.name!r}")
        if v.network is not None and v.network not in names:
            raise Fail(
                (*where, "network"),
                f"no [[network]] named {v.network!r}"
                + (f" (networks: {', '.join(names)})" if names else " (the file names no networks)"),
            )
        net = names.index(v.network) if v.network is not None else 0
        sysid = v.sysid if v.sysid is not None else placed[net] + 1
        placed[net] += 1
        label = f" in network {names[net]!r}" if names else ""
        if sysid in sysids[net]:
            raise Fail((*where, "sysid"), f"duplicate sysid {sysid}{label}")
        sysids[net].add(sysid)
        if sysid > wire.SYSID_MAX:  # a default past the range: too many vehicles without sysids
            raise Fail(
                (*where, "sysid"),
                f"the default (its place{label} + 1) is past {wire.SYSID_MAX}; give one"
                + ("" if names else ", or split the fleet over [[network]] tables"),
            )
        key_file = v.signing_key_file
        airframe = dict(airframe0)
        if v.airframe is not None:
            airframe.update(v.airframe.model_dump(exclude_none=True))
        _check_airframe(
            airframe, (*where, "airframe") if v.airframe is not None else ("vehicles", "airframe")
        )
        spec = VehicleSpec(
            name=v.name,
            sysid=sysid,
            offset_m=tuple(v.position_m) if v.position_m is not None else (0.0, 0.0, 0.0),
            heading_deg=v.heading_deg if v.heading_deg is not None else course_deg,
            gcs_url=v.gcs_url,
            firmware_url=v.firmware_url,
            loop_rate_hz=v.loop_rate_hz if v.loop_rate_hz is not None else loop_rate,
            avionics=v.avionics or avionics,
            command_profile=v.command_profile or profile,
            signing_key=None
            if key_file is None
            else _signing_key(key_file, base_dir, (*where, "signing_key_file")),
            signing_key_file=None if key_file is None else key_file_path(key_file, base_dir),
            autopilot=v.autopilot or autopilot,
            airframe=tuple(sorted(airframe.items())),
            network=net,
        )
        if (
            spec.command_profile in wire.ARDUPLANE_ONLY_PROFILES
            and spec.autopilot == "emulated"
            and not spec.gcs_url
        ):
            raise Fail(
                (*where, "command_profile"),
                f"{spec.command_profile!r} is flown by ArduPlane's own heading hold, which the "
                'emulated firmware does not have: give autopilot = "arduplane-sitl" or a gcs_url',
            )
        if spec.autopilot != "emulated" and spec.gcs_url is not None:
            raise Fail(
                (*where, "gcs_url"),
                f"autopilot {spec.autopilot!r} is started by the bench, which sets its URL",
            )
        first = vehicles[0] if vehicles else spec
        if (spec.loop_rate_hz, spec.avionics) != (first.loop_rate_hz, first.avionics):
            key = "loop_rate_hz" if spec.loop_rate_hz != first.loop_rate_hz else "avionics"
            raise Fail(
                (*where, key),
                "all vehicles of one fleet must share loop_rate_hz and avionics "
                f"(#1 has {first.loop_rate_hz:g} Hz, {first.avionics!r})",
            )
        vehicles.append(spec)
    return vehicles


def airspeed_limits(airframe: dict) -> tuple[float, float, float]:
    """(min, cruise, max) airspeed of a vehicle's airframe facts; the emulated Savanna's where
    the fleet file gives none (``link.wire`` AIRSPEED_MIN/TRIM/MAX_MPS)."""
    return (
        float(airframe.get("airspeed_min_mps", wire.AIRSPEED_MIN_MPS)),
        float(airframe.get("airspeed_cruise_mps", wire.AIRSPEED_TRIM_MPS)),
        float(airframe.get("airspeed_max_mps", wire.AIRSPEED_MAX_MPS)),
    )


def _check_airframe(airframe: dict, where: KeyPath) -> None:
    lo, cruise, hi = airspeed_limits(airframe)
    if not lo < cruise < hi:
        raise Fail(
            where,
            "airspeed_min_mps < airspeed_cruise_mps < airspeed_max_mps must hold "
            f"(given or the emulated airframe's); got {lo:g} / {cruise:g} / {hi:g} m/s",
        )


def speed_band(guidance: GuidanceParams, vehicles) -> tuple[float, float, float]:
    """(lo, cruise, hi): the airspeeds every vehicle may be commanded, [guidance] U_min/U_max_mps
    within each vehicle's airframe range, and the fastest cruise (the link law's centre)."""
    limits = [airspeed_limits(v.airframe_facts) for v in vehicles]
    lo = max([guidance.U_min_mps] + [a for a, _, _ in limits])
    hi = min([guidance.U_max_mps] + [c for _, _, c in limits])
    return lo, max(b for _, b, _ in limits), hi


def _guidance_for(g, guidance: GuidanceParams, vehicles) -> GuidanceParams:
    """[guidance] U_min/U_max_mps default to the vehicles' common airspeed range when any vehicle
    states its airframe (else the emulated Savanna's, GuidanceParams' own defaults)."""
    if not any(v.airframe for v in vehicles):
        return guidance
    limits = [airspeed_limits(v.airframe_facts) for v in vehicles]
    changes = {}
    if g is None or g.U_min_mps is None:
        changes["U_min_mps"] = max(a for a, _, _ in limits)
    if g is None or g.U_max_mps is None:
        changes["U_max_mps"] = min(c for _, _, c in limits)
    return dataclasses.replace(guidance, **changes) if changes else guidance


def _check_speed_band(g, guidance: GuidanceParams, vehicles, pattern_speeds) -> None:
    """An empty or inverted band is the fleet file's error, never a silent clip: the station
    would otherwise command one end of it to every vehicle without a word."""
    lo, cruise, hi = speed_band(guidance, vehicles)
    given_key = g is not None and (g.U_min_mps is not None or g.U_max_mps is not None)
    where = ("guidance", "U_min_mps") if given_key else ("vehicle", 0, "airframe")
    if not any(v.airframe for v in vehicles) and not given_key:
        where = ("guidance",)
    ranges = "; ".join(
        f"{v.name} {a:g}..{c:g}"
        for v, (a, _, c) in zip(vehicles, (airspeed_limits(v.airframe_facts) for v in vehicles))
    )
    if not lo < hi:
        raise Fail(
            where,
            f"the speed band is empty: [guidance] U_min_mps..U_max_mps {guidance.U_min_mps:g}..{guidance.U_max_mps:g} "
            f"within the vehicles' airspeed ranges ({ranges} m/s) leaves {lo:g}..{hi:g} m/s",
        )
    if not lo < cruise < hi and guidance.law == "link":
        raise Fail(
            ("guidance", "law"),
            f'law "link" centres its band on the cruise airspeed {cruise:g} m/s, outside the '
            f"speed band {lo:g}..{hi:g} m/s",
        )
    for k, u in pattern_speeds:
        if not lo <= u <= hi:
            raise Fail(
                k,
                f"the formation speed {u:g} m/s is outside the speed band {lo:g}..{hi:g} m/s "
                f"([guidance] U_min/U_max_mps within the vehicles' airspeed ranges: {ranges} m/s)",
            )


def _link(doc_link, guidance_rate_hz: float, n_vehicles: int, guidance_where: str = "ground") -> LinkSettings:
    """``[link]`` -> LinkSettings: the radio, the budget at the guidance rate, the station's rates.

    Onboard guidance sends no setpoints: the uplink may not name SET_ATTITUDE_TARGET; unless the
    file gives them, the uplink is empty, the ground's burst has one COMMAND_LONG per guidance
    period and the downlink its COMMAND_ACK (the air time of the formation's changes, one part
    per period to one vehicle: ``gcs/formation_commander.py``)."""
    where = ("link",)
    link = doc_link
    mode = (link.mode if link is not None else None) or LINK_MODES[0]
    preset = link.preset if link is not None else None
    topology = (link.topology if link is not None else None) or TOPOLOGIES[0]
    reports = (link.reports if link is not None else None) or REPORTS[0]
    base = RadioParams() if preset is None else dataclasses.replace(RadioParams(), **PRESETS[preset])
    radio = core(lambda **kw: dataclasses.replace(base, **kw), given(link, RADIO_KEYS), where)
    keys = given(link, BUDGET_KEYS)
    if guidance_where == "onboard":
        if "SET_ATTITUDE_TARGET" in keys.get("uplink", {}):
            raise Fail(
                (*where, "uplink", "SET_ATTITUDE_TARGET"),
                'must not be given with [guidance] where = "onboard": the vehicles fly their own field',
            )
        keys.setdefault("uplink", {})
        if "ground" not in keys:
            keys["ground"] = {**BudgetConfig().ground, "COMMAND_LONG": GUIDANCE}
        if "downlink" not in keys:
            keys["downlink"] = {**BudgetConfig().downlink, "COMMAND_ACK": GUIDANCE}

    def make(**kw) -> BudgetConfig:
        return BudgetConfig(
            n_vehicles=n_vehicles,
            radio=radio,
            guidance_rate_hz=guidance_rate_hz,
            onboard=guidance_where == "onboard",
            **kw,
        )

    budget = core(make, keys, where)
    up = budget.uplink.get("SET_ATTITUDE_TARGET", GUIDANCE)
    if up != GUIDANCE and not math.isclose(float(up), guidance_rate_hz, rel_tol=1e-9):
        raise Fail(
            (*where, "uplink", "SET_ATTITUDE_TARGET"),
            f'must be "guidance" (the station sends one per guidance update at '
            f"{guidance_rate_hz:g} Hz); got {up!r}",
        )
    downlink = keys.get("downlink")
    if downlink is not None and "GLOBAL_POSITION_INT" in downlink:
        position_rate = budget.rate(downlink["GLOBAL_POSITION_INT"])
    elif mode == "radio":
        position_rate = budget.rate(budget.downlink.get("GLOBAL_POSITION_INT", GUIDANCE))  # the default
    else:
        position_rate = None
    vehicle_hb = budget.rate(budget.downlink.get("HEARTBEAT", 1.0))
    ground_hb = budget.rate(budget.ground.get("HEARTBEAT", 1.0))
    if reports == "polled":  # the heartbeats go in the slots (gcs/report_polls.py)
        for side, table, hz in (
            ("downlink", budget.downlink, vehicle_hb),
            ("ground", budget.ground, ground_hb),
        ):
            periods = guidance_rate_hz / hz
            if abs(periods - round(periods)) > 1e-6 or round(periods) < 1:
                raise Fail(
                    (*where, side, "HEARTBEAT"),
                    f'with reports = "polled" the heartbeat goes in the slots of the guidance '
                    f"period, so its period must be a whole number of guidance periods "
                    f'({1 / guidance_rate_hz:g} s): "guidance", or the guidance rate divided by a '
                    f"whole number; got {table.get('HEARTBEAT', 1.0)!r} ({hz:g} Hz)",
                )
    return LinkSettings(
        mode=mode,
        mavlink_version=int(budget.mavlink_version),
        radio=radio,
        topology=topology,
        reports=reports,
        position_rate_hz=position_rate,
        vehicle_heartbeat_rate_hz=vehicle_hb,
        ground_heartbeat_rate_hz=ground_hb,
        budget=budget,
    )


def _signed(
    doc: Document, link: LinkSettings, vehicles: list[VehicleSpec], fleet_key: bytes | None
) -> LinkSettings:
    """``link`` for the fleet's signing keys: checked usable together, and with a budget that
    counts the 13-byte signature when there are any."""
    own = [k for k, v in enumerate(vehicles) if v.signing_key is not None]
    if fleet_key is None and not own:
        return link
    where = ("signing", "key_file") if fleet_key is not None else ("vehicle", own[0], "signing_key_file")
    if link.mavlink_version != 2:
        raise Fail(
            where, "signing needs MAVLink 2 ([link] mavlink_version = 1 frames cannot carry a signature)"
        )
    if given(doc.link, ("signing",)).get("signing") is False:
        raise Fail(("link", "signing"), "false contradicts the signing keys (every frame is signed)")
    if own and fleet_key is None and len(own) < len(vehicles):
        k = next(k for k in range(len(vehicles)) if k not in own)
        raise Fail(
            ("vehicle", k, "signing_key_file"),
            "missing: with per-vehicle keys every vehicle needs one (or give a fleet key, [signing] key_file)",
        )
    return dataclasses.replace(link, budget=dataclasses.replace(link.budget, signing=True))


def _faults(items, duration_s: float, names: set[str], link_mode: str) -> tuple[FaultSpec, ...]:
    faults: list[FaultSpec] = []
    for k, f in enumerate(items):
        where = ("fault", k)
        if f.kind in VEHICLE_FAULTS and f.vehicle is None:
            raise Fail((*where, "vehicle"), f"a {f.kind} needs the vehicle it happens to")
        if f.kind not in VEHICLE_FAULTS and f.vehicle is not None:
            raise Fail((*where, "vehicle"), f"a {f.kind} is not any one vehicle's; remove vehicle")
        if f.vehicle is not None and f.vehicle not in names:
            raise Fail((*where, "vehicle"), f"no [[vehicle]] named {f.vehicle!r}")
        if f.at_s >= duration_s:
            raise Fail(
                (*where, "at_s"), f"must be before the end of the run ({duration_s:g} s); got {f.at_s:g}"
            )
        spec = FaultSpec(f.kind, f.at_s, f.duration_s, f.vehicle)
        for other in faults:
            same = (other.kind, other.vehicle) == (spec.kind, spec.vehicle)
            if same and other.at_s < spec.end_s and spec.at_s < other.end_s:
                raise Fail(
                    (*where, "at_s"), f"overlaps the {other.kind} from {other.at_s:g} s to {other.end_s:g} s"
                )
        faults.append(spec)
    for k, f in enumerate(faults):
        if f.kind == "radio_silence" and link_mode == "direct":
            raise Fail(
                ("fault", k, "kind"),
                'a radio_silence needs MAVLink frames ([link] mode = "mavlink" or "radio"; this fleet\'s is "direct")',
            )
        if f.kind == "radio_outage" and link_mode != "radio":
            raise Fail(
                ("fault", k, "kind"),
                f'a radio_outage needs the radio ([link] mode = "radio"; this fleet\'s is {link_mode!r})',
            )
    return tuple(faults)


VEHICLE_FAULTS = ("gps_dropout", "radio_silence")  # the faults that happen to one vehicle
# the pattern's keys a formation change carries (link.wire.FormationChange); the rest are the
# vehicles' configuration under onboard guidance, so the schedule may not change them
CHANGE_KEYS = ("mu", "rho_d", "T", "euler_deg", "speed_mps", "course_deg")


def _onboard(doc: Document, link: LinkSettings) -> None:
    """The rules of ``[guidance] where = "onboard"``: the vehicles must hear each other (MAVLink
    frames; over the radio a mesh), and the schedule changes only what a change carries."""
    if link.mode == "direct":
        raise Fail(
            ("guidance", "where"),
            '"onboard" needs MAVLink frames between the vehicles ([link] mode = "mavlink" or "radio")',
        )
    if link.mode == "radio" and link.topology != "mesh":
        raise Fail(
            ("link", "topology"),
            'must be "mesh" with [guidance] where = "onboard": each vehicle hears its neighbours\' reports',
        )
    for k, item in enumerate(doc.schedule):
        for key in sorted(item.model_fields_set & set(PATTERN_KEYS)):
            if key not in CHANGE_KEYS and key != "at_s":
                raise Fail(
                    ("schedule", k, key),
                    f'cannot change in flight with [guidance] where = "onboard": a formation change '
                    f"carries {', '.join(CHANGE_KEYS)}; the field's gains are the vehicles' configuration",
                )


def _several_networks(doc: Document, link: LinkSettings, vehicles, guidance_where: str) -> None:
    """What one station does not yet do across several MAVLink networks: the radio model (one
    link-emu network), onboard guidance (the vehicles hear their neighbours by sysid), signing
    (a stream's replay window is per sysid) and ArduPlane SITL (its ports are per sysid)."""
    if link.mode == "radio":
        raise Fail(
            ("link", "mode"), '"radio" models one radio network; with several [[network]] use "mavlink"'
        )
    if guidance_where == "onboard":
        raise Fail(
            ("guidance", "where"), '"onboard" needs one network: the vehicles tell neighbours apart by sysid'
        )
    if doc.signing is not None:
        raise Fail(
            ("signing",),
            "signing is for one network: with several [[network]] each sysid's replay window would be shared",
        )
    for k, v in enumerate(vehicles):
        if v.signing_key is not None:
            raise Fail(
                ("vehicle", k, "signing_key_file"), "signing is for one network (several [[network]] given)"
            )
        if v.autopilot != "emulated":
            raise Fail(
                ("vehicle", k, "autopilot"), f"{v.autopilot!r} is for one network (several [[network]] given)"
            )


def build(doc: Document, data: dict, source: str, base_dir: Path) -> FleetConfig:
    """The FleetConfig of ``doc`` (``data``: the document as parsed; ``base_dir``: where
    relative key files are). Raises :class:`Fail`."""
    fleet = doc.fleet
    duration = fleet.duration_s
    origin = fleet.origin or Origin()
    origin_lla = tuple(
        v if v is not None else d
        for v, d in zip((origin.lat_deg, origin.lon_deg, origin.alt_m), DEFAULT_ORIGIN_LLA)
    )
    form = doc.formation
    centre0 = tuple(form.centre_m) if form is not None and form.centre_m is not None else DEFAULT_CENTRE_M
    phases = _phases(doc, duration)

    g = doc.guidance
    rate = g.rate_hz if g is not None and g.rate_hz is not None else DEFAULT_GUIDANCE_RATE_HZ
    position_source = (g.position_source if g is not None else None) or POSITION_SOURCES[0]
    guidance = core(GuidanceParams, given(g, GUIDANCE_KEYS), ("guidance",))

    networks = _networks(doc)
    vehicles = _vehicles(doc, phases[0].pattern.course_deg, base_dir, networks)
    guidance = _guidance_for(g, guidance, vehicles)
    if any(v.airframe for v in vehicles) or (
        g is not None and (g.U_min_mps is not None or g.U_max_mps is not None)
    ):
        speeds = [(("formation", "speed_mps"), phases[0].pattern.speed_mps)]
        speeds += [(("schedule", k, "speed_mps"), ph.pattern.speed_mps) for k, ph in enumerate(phases[1:])]
        _check_speed_band(g, guidance, vehicles, speeds)
    wind = None if doc.wind is None else core(WindParams, _tuples(given(doc.wind, WIND_KEYS)), ("wind",))
    gps = core(GpsParams, given(doc.gps, GPS_KEYS), ("gps",))
    guidance_where = (g.where if g is not None else None) or GUIDANCE_WHERE[0]
    link = _link(doc.link, rate, len(vehicles), guidance_where)
    key_file = doc.signing.key_file if doc.signing is not None else None
    key = None if key_file is None else _signing_key(key_file, base_dir, ("signing", "key_file"))
    link = _signed(doc, link, vehicles, key)
    faults = _faults(doc.fault, duration, {v.name for v in vehicles}, link.mode)
    if guidance_where == "onboard":
        _onboard(doc, link)
    if len(networks) > 1:
        _several_networks(doc, link, vehicles, guidance_where)
    emulated = [v.name for v in vehicles if v.autopilot == "emulated" and v.gcs_url is None]
    if link.reports == "polled" and emulated:
        raise Fail(
            ("link", "reports"),
            f'"polled" is for autopilots whose report streams cannot be phased (ArduPlane SITL, '
            f"connected airframes); {', '.join(emulated)} {'is' if len(emulated) == 1 else 'are'} "
            "emulated, and the emulated firmware streams its reports in its own slot",
        )
    onboard = {
        k: getattr(g, k)
        for k in (
            "onboard_rate_hz",
            "neighbour_timeout_s",
            "neighbour_hold_s",
            "onboard_failsafe",
            "onboard_relative_speed_mps",
        )
        if g is not None and getattr(g, k) is not None
    }
    timeout = onboard.get("neighbour_timeout_s", FleetConfig.neighbour_timeout_s)
    if onboard.get("neighbour_hold_s") is not None and onboard["neighbour_hold_s"] < timeout:
        raise Fail(
            ("guidance", "neighbour_hold_s"),
            f"{onboard['neighbour_hold_s']!r} s is shorter than neighbour_timeout_s ({timeout!r} s): "
            "a neighbour would leave the repulsion sum while it still counts as heard",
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
        signing_key_file=None if key_file is None else key_file_path(key_file, base_dir),
        faults=faults,
        guidance_where=guidance_where,
        networks=networks,
        **onboard,
    )
