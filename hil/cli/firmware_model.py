"""``firmware-model``: emulated autopilots speaking MAVLink in real time.

One vehicle (``--sysid``, ``--position``, ``--heading``) or one per ``[[vehicle]]`` of a fleet
file (``--fleet``), all in one process: one ``VehicleBatch``, one endpoint and one transport each
(``runner.py``). On start it prints one line per vehicle, ``NAME ENDPOINT``, flushed: the pty
device path for ``pty:``, the local UDP address otherwise. SIGINT or SIGTERM stop it cleanly
(transports closed, a one-line JSON summary on stderr, exit code 0). A bad argument or fleet
file prints one line naming the option (or file, line and key) and the problem, and exits with
2 before anything starts (``hil/cli/common.py``).

A fleet file is read whole through the one schema (``hil/fleet/``), so this program
refuses what ``gcs`` and ``link-emu`` refuse. What a vehicle uses of it: ``[fleet] seed,
origin``; ``[formation] centre_m`` and the vehicles' start (``position_m`` from the centre,
``heading_deg``); ``[vehicles]`` / ``[[vehicle]] loop_rate_hz, avionics``; ``[wind]``; the
``[link]`` rates and report schedule; under ``[guidance] where = "onboard"`` each vehicle's own
guidance (``hil.compose.onboard_guidance``: the field law, its rate, the neighbour timeout and
failsafe), its neighbours every other vehicle of the fleet, heard through whatever its transport
delivers (link-emu's mesh); and each vehicle's ``firmware_url`` (else the ``--connect`` template).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from dataclasses import dataclass

from firmware_model import AVIONICS_KINDS
from firmware_model.vehicle_params import LOOP_RATE_RANGE_HZ
from hil.cli.common import (
    DURATION,
    DURATION_HELP,
    DURATION_RANGE_S,
    SPEEDUP,
    START_ON_STDIN_HELP,
    URL_HELP,
    CliParser,
    fail,
    guarded,
    name_url,
    number,
    read_start_line,
    seed,
    stop_on_signals,
    stop_on_stdin_eof,
    transport_url,
)
from hil.fleet import DEFAULT_ORIGIN_LLA, check_transport_url, load_fleet
from link.transports import TransportError
from link.wire import SYSID_MAX, SYSID_MIN

PROG = "firmware-model"
DEFAULT_CONNECT = "udpout:127.0.0.1:14550"  # where MAVProxy and QGroundControl listen by default
DEFAULT_POSITION_M = (0.0, 0.0, -100.0)  # a lone vehicle: 100 m above the origin
POSITION_MAX_M = 100_000.0  # --position: within 100 km of the origin (the flat-earth frame's reach)
ORIGIN_ALT_RANGE_M = (-500.0, 20_000.0)  # --origin ALT (LAT and LON are checked after parsing)
POSITION_RATE_MAX_HZ = 100.0  # --position-rate: at most the default loop rate


@dataclass(frozen=True)
class VehicleConfig:
    name: str
    sysid: int
    pos_ned_m: tuple[float, float, float]
    heading_deg: float
    url: str
    network: int = 0  # its MAVLink network in the fleet (an index), for the truth channel


def build_parser() -> CliParser:
    p = CliParser(
        prog=PROG,
        description=(
            "Emulated autopilots (the paper's SH7145F servo on its linear airframe) speaking "
            "MAVLink in real time. Each vehicle sends HEARTBEAT (1 Hz) and GLOBAL_POSITION_INT "
            "(per GPS fix), accepts SET_ATTITUDE_TARGET in GUIDED, answers COMMAND_LONG, and "
            "falls back to wings level / last heading / trim speed when setpoints stop."
        ),
        epilog=(
            f"{URL_HELP} udpout: sends to a ground station listening there; udpin: listens; "
            "pty: makes a virtual serial port and prints its path. On start it prints one line per "
            "vehicle, 'NAME ENDPOINT' (the pty device, or the local UDP address). SIGINT or SIGTERM: "
            "clean exit, code 0, with a one-line JSON summary (timing, per-vehicle counters of bad "
            "input) on stderr. A bad argument or fleet file: one line on stderr, code 2. Examples: "
            "firmware-model --sysid 1 --connect udpout:127.0.0.1:14551 ; "
            "firmware-model --fleet fleet.toml --connect pty: --speedup 2"
        ),
    )
    src = p.add_argument_group("what to fly")
    src.add_argument(
        "--sysid",
        type=number(int, ge=SYSID_MIN, le=SYSID_MAX),
        default=None,
        help=f"MAVLink system id of the single vehicle, {SYSID_MIN}..{SYSID_MAX} (default 1). "
        "Component id is always 1 (the autopilot).",
    )
    src.add_argument(
        "--name", default=None, help="name printed for the single vehicle (default vehicle<SYSID>)"
    )
    src.add_argument(
        "--fleet",
        metavar="FILE",
        default=None,
        help="fly one vehicle per [[vehicle]] of this fleet file (the one fleet schema, "
        "hil/fleet/, checked whole as gcs does): name, sysid, position_m from "
        "[formation] centre_m, heading_deg, firmware_url; [fleet] seed and origin; "
        "loop_rate_hz and avionics; [wind]. "
        "Cannot be combined with --sysid, --name, --position or --heading.",
    )
    src.add_argument(
        "--position",
        nargs=3,
        type=number(ge=-POSITION_MAX_M, le=POSITION_MAX_M),
        metavar=("N", "E", "D"),
        default=None,
        help="initial NED position in metres relative to the fleet origin "
        "(default 0 0 -100: 100 m above the origin)",
    )
    src.add_argument(
        "--heading",
        type=number(ge=-360, le=360),
        metavar="DEG",
        default=None,
        help="initial heading in degrees, 0 = north, 90 = east (default 0)",
    )
    src.add_argument(
        "--origin",
        nargs=3,
        type=number(ge=ORIGIN_ALT_RANGE_M[0], le=ORIGIN_ALT_RANGE_M[1]),
        metavar=("LAT", "LON", "ALT"),
        default=None,
        help="fleet origin, WGS-84 degrees and metres MSL; GLOBAL_POSITION_INT and "
        "HOME_POSITION are relative to it; LAT within -90..90, LON within -180..180 "
        "(default: the fleet file's, else "
        f"{' '.join(f'{v:g}' for v in DEFAULT_ORIGIN_LLA)})",
    )
    link = p.add_argument_group("link")
    link.add_argument(
        "--connect",
        metavar="URL",
        default=None,
        help=f"transport URL for every vehicle without its own firmware_url (default "
        f"{DEFAULT_CONNECT}). May contain {{sysid}}, {{name}} or {{index}}, e.g. "
        "udpin:127.0.0.1:146{sysid:02d}. pty: prints the device path.",
    )
    link.add_argument(
        "--vehicle-url",
        action="append",
        default=[],
        type=name_url,
        metavar="NAME=URL",
        help="transport URL of fleet vehicle NAME, over its firmware_url and --connect (repeatable)",
    )
    link.add_argument(
        "--truth",
        metavar="URL",
        default=None,
        type=transport_url,
        help="also send every vehicle's true position (LOCAL_POSITION_NED at 10 Hz, "
        "firmware_model/world/truth_report.py) to this transport: a side channel for a "
        "bench's safety monitor, never the radio",
    )
    link.add_argument(
        "--in-flight-at",
        type=number(ge=0, le=DURATION_RANGE_S[1]),
        metavar="T",
        help="with --fleet: start the vehicles in flight where the fleet's formation is at "
        "formation time T s (each at its offset from the centre, on that phase's course): "
        "an autopilot process restarted while its airframe flies on. Its clock still "
        "starts at 0, as a rebooted autopilot's does",
    )
    link.add_argument("--start-on-stdin", action="store_true", help=START_ON_STDIN_HELP)
    link.add_argument(
        "--mavlink",
        type=int,
        choices=(1, 2),
        default=2,
        help="MAVLink wire version sent (both are parsed; default 2)",
    )
    link.add_argument(
        "--signing-key",
        metavar="FILE",
        default=None,
        help="MAVLink 2 signing key file (64 hex digits on one line, chmod 600), over the "
        "fleet file's [signing] key_file: every frame sent is signed, and only correctly "
        "signed frames are acted on (RADIO_STATUS excepted); link/signing.py",
    )
    link.add_argument(
        "--failsafe-timeout",
        type=number(ge=0.05, le=60),
        metavar="S",
        default=2.0,
        help="simulated seconds without a valid setpoint in GUIDED before the command-loss "
        "failsafe (wings level, last heading, trim speed); default 2.0, between "
        "PX4's 1 s and ArduPlane's 3 s",
    )
    link.add_argument(
        "--position-rate",
        type=number(ge=0, le=POSITION_RATE_MAX_HZ),
        metavar="HZ",
        default=0.0,
        help="GLOBAL_POSITION_INT rate; 0 (default) sends one per new GPS fix",
    )
    sim = p.add_argument_group("simulation")
    sim.add_argument(
        "--seed",
        type=seed,
        default=None,
        help="seed of the random generator (sensor noise, offsets); default: the fleet "
        "file's, else 0. Same seed, same vehicles.",
    )
    sim.add_argument(
        "--speedup",
        type=SPEEDUP,
        metavar="K",
        default=1.0,
        help="run K times faster than real time (default 1); timeouts and rates are in simulated seconds",
    )
    lo, hi = LOOP_RATE_RANGE_HZ
    sim.add_argument(
        "--loop-rate",
        type=number(ge=lo, le=hi),
        metavar="HZ",
        default=None,
        help=f"autopilot loop rate, {lo:g}..{hi:g} Hz (default: the fleet file's, else 100 Hz)",
    )
    sim.add_argument(
        "--avionics",
        choices=AVIONICS_KINDS,
        default=None,
        help="'ideal': the servo sees truth (the paper's simulation); 'fixed-servo': "
        "truth with the SH7145F fixed-point servo and PWM; 'emulated': "
        "EB-85A GPS, IDG-300/ADXL330 through the 10-bit A/D, fixed point "
        "(default: the fleet file's, else ideal)",
    )
    sim.add_argument(
        "--rt-priority",
        type=number(int, ge=1, le=99),
        metavar="N",
        default=None,
        help="run under the SCHED_FIFO real-time scheduler at priority N (1..99; "
        "needs root or CAP_SYS_NICE). On a loaded machine this is what keeps the "
        "loop-period jitter under 2 ms (tools/bench_firmware.py --fifo measures it)",
    )
    sim.add_argument("--duration", type=DURATION, metavar="S", default=None, help=DURATION_HELP)
    return p


def _url(template: str, index: int, sysid: int, name: str, option: str = "--connect") -> str:
    try:
        url = template.format(sysid=sysid, index=index, name=name)
    except (KeyError, IndexError, ValueError) as exc:
        raise fail(
            PROG,
            f"argument {option}: bad placeholder in {template!r} ({exc}); "
            "use {sysid}, {name} or {index}",
        ) from None
    try:
        return check_transport_url(url)
    except TransportError as exc:
        raise fail(PROG, f"argument {option}: {exc}") from None


def resolve(args) -> tuple[list[VehicleConfig], dict]:
    """Vehicles and settings from the arguments (and fleet file); raises UsageError or FleetError."""
    settings = {
        "seed": 0,
        "origin_lla": DEFAULT_ORIGIN_LLA,
        "loop_rate_hz": None,
        "avionics": None,
        "wind": None,
        "gps": None,
        "fleet": None,
    }
    template = args.connect or DEFAULT_CONNECT
    if args.fleet is not None:
        for opt, value in (
            ("--sysid", args.sysid),
            ("--name", args.name),
            ("--position", args.position),
            ("--heading", args.heading),
        ):
            if value is not None:
                raise fail(
                    PROG, f"argument {opt}: cannot be combined with --fleet (the file gives it per vehicle)"
                )
        config = load_fleet(args.fleet, seed=args.seed)
        settings.update(
            seed=config.seed,
            origin_lla=config.origin_lla,
            loop_rate_hz=config.loop_rate_hz,
            avionics=config.avionics,
            wind=config.wind,
            gps=config.gps,
            fleet=config,
        )
        names = [v.name for v in config.vehicles]
        given = dict(args.vehicle_url)
        for name in given:
            if name not in names:
                raise fail(
                    PROG,
                    f"argument --vehicle-url: no vehicle named {name!r} in {config.source} "
                    f"(vehicles: {', '.join(names)})",
                )
        vehicles = [
            VehicleConfig(
                v.name,
                v.sysid,
                tuple(c + o for c, o in zip(config.centre0_m, v.offset_m)),
                v.heading_deg,
                given.get(v.name) or v.firmware_url or _url(template, k, v.sysid, v.name),
                network=v.network,
            )
            for k, v in enumerate(config.vehicles)
        ]
        if args.in_flight_at is not None:  # an autopilot restarted in flight: where the formation is now
            from hil.compose import initial_conditions

            ics = initial_conditions(config, args.in_flight_at)
            vehicles = [
                dataclasses.replace(
                    v, pos_ned_m=tuple(ic.pos_ned_m), heading_deg=math.degrees(ic.heading_rad)
                )
                for v, ic in zip(vehicles, ics)
            ]
    else:
        if args.vehicle_url:
            raise fail(PROG, "argument --vehicle-url: needs --fleet (it names a fleet file's vehicle)")
        if args.in_flight_at is not None:
            raise fail(PROG, "argument --in-flight-at: needs --fleet (the formation it joins)")
        sysid = args.sysid if args.sysid is not None else 1
        name = args.name if args.name is not None else f"vehicle{sysid}"
        if not name or any(c.isspace() for c in name):
            raise fail(PROG, f"argument --name: must be non-empty without spaces; got {name!r}")
        pos = tuple(args.position) if args.position is not None else DEFAULT_POSITION_M
        heading = args.heading if args.heading is not None else 0.0
        vehicles = [VehicleConfig(name, sysid, pos, heading, _url(template, 0, sysid, name))]
    for key, value in (("seed", args.seed), ("loop_rate_hz", args.loop_rate), ("avionics", args.avionics)):
        if value is not None:
            settings[key] = value
    if args.origin is not None:
        lat, lon, alt = args.origin
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise fail(
                PROG,
                f"argument --origin: latitude must be within -90..90 and longitude -180..180; got {lat} {lon}",
            )
        settings["origin_lla"] = (lat, lon, alt)
    settings["signing_key"] = _signing_key(args, settings["fleet"])
    return vehicles, settings


def _signing_key(args, fleet) -> bytes | None:
    """The fleet-wide signing key: ``--signing-key FILE``, else the fleet file's; None: none. A
    fleet's vehicles with keys of their own keep them (``hil.compose.vehicle_signing``)."""
    from link.signing import SigningKeyError, load_key_file

    key = fleet.signing_key if fleet is not None else None
    if args.signing_key is not None:
        try:
            key = load_key_file(args.signing_key)
        except SigningKeyError as exc:
            raise fail(PROG, f"argument --signing-key: {exc}") from None
    signed = key is not None or (fleet is not None and fleet.per_vehicle_keys)
    if signed and args.mavlink != 2:
        raise fail(
            PROG, "argument --mavlink: signing needs MAVLink 2 (MAVLink 1 frames cannot carry a signature)"
        )
    return key


def run(args) -> int:
    vehicles, settings = resolve(args)
    if args.rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (OSError, AttributeError) as exc:
            raise fail(PROG, f"argument --rt-priority: SCHED_FIFO refused ({exc})") from None

    # The heavy imports (the airframe, servo design) come after the checks, so that --help and
    # bad input answer at once.
    import numpy as np

    from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
    from firmware_model.runner import RealtimeRunner, RunnerParams
    from firmware_model.sensors.gps import GpsParams
    from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
    from link.transports import open_transport

    kwargs = {k: settings[k] for k in ("loop_rate_hz", "avionics") if settings[k] is not None}
    # the GPS error's fleet-common part is seeded by the fleet's seed alone, as in lockstep
    # (hil.compose.vehicle_params), so vehicles in separate processes share it
    gps = dataclasses.replace(settings["gps"] or GpsParams(), common_seed=settings["seed"])
    try:  # every value was checked already (argument types, the fleet schema): a refusal here is a bug
        if settings["fleet"] is not None:  # the one composition of a fleet's vehicles (hil/compose.py)
            from hil.compose import vehicle_params

            vparams = dataclasses.replace(
                vehicle_params(settings["fleet"]), origin_lla=tuple(settings["origin_lla"]), gps=gps, **kwargs
            )
        else:
            vparams = VehicleParams(
                origin_lla=tuple(settings["origin_lla"]), wind=settings["wind"], gps=gps, **kwargs
            )
        fleet_cfg = settings["fleet"]
        phases = [0.0] * len(vehicles)
        onboard = None
        if fleet_cfg is not None:
            # the fleet's [link] rates and report schedule, as the lockstep run (hil/compose.py)
            from hil.compose import endpoint_params, onboard_guidance, report_schedule

            schedule = report_schedule(fleet_cfg, radio=fleet_cfg.link.mode == "radio")
            phases = list(schedule.phases_s)
            changes = {"failsafe_timeout_s": args.failsafe_timeout}
            if args.position_rate:
                changes["position_rate_hz"] = args.position_rate
            eparams = endpoint_params(fleet_cfg, schedule, **changes)
            # [guidance] where = "onboard": each vehicle flies the field itself, its neighbours
            # every other vehicle of the fleet (in this process or not), as in lockstep
            onboard = onboard_guidance(fleet_cfg)
        else:
            eparams = EndpointParams(
                failsafe_timeout_s=args.failsafe_timeout, position_rate_hz=args.position_rate
            )
        rparams = RunnerParams(speedup=args.speedup)
    except ValueError as exc:
        raise fail(PROG, str(exc)) from None

    transports = []
    truth = None
    try:
        for v in vehicles:
            transports.append(open_transport(v.url))
        if args.truth:
            truth = open_transport(args.truth)
    except TransportError as exc:
        for t in transports:
            t.close()
        if len(transports) == len(vehicles):
            raise fail(PROG, f"argument --truth: cannot open {args.truth!r}: {exc}") from None
        raise fail(PROG, f"vehicle {v.name}: cannot open {v.url!r}: {exc}") from None

    runner = None
    stop_requested = []

    def stop() -> None:
        stop_requested.append(True)
        if runner is not None:
            runner.stop()

    try:
        with stop_on_signals(stop):
            fleet = VehicleBatch(
                [
                    InitialCondition(pos_ned_m=v.pos_ned_m, heading_rad=math.radians(v.heading_deg))
                    for v in vehicles
                ],
                vparams,
                rng=np.random.default_rng(settings["seed"]),
            )
            signings = _signings(settings, len(vehicles))
            endpoints = [
                VehicleEndpoint(
                    fleet,
                    i,
                    v.sysid,
                    args.mavlink,
                    eparams,
                    now_s=phases[i],
                    signing=signings[i],
                    **({} if onboard is None else onboard.kwargs()),  # one law per vehicle
                )
                for i, v in enumerate(vehicles)
            ]
            runner = RealtimeRunner(
                fleet,
                endpoints,
                transports,
                rparams,
                truth=truth,
                truth_networks=[v.network for v in vehicles],
            )
            _warm_up(fleet, endpoints)
            if stop_requested:
                runner.stop()
            for v, t in zip(vehicles, transports):
                print(f"{v.name} {t.endpoint}", flush=True)
            start = None
            if args.start_on_stdin:
                start = read_start_line(PROG)
                if start is None:
                    print(
                        f"{PROG}: stdin closed before the start line (the bench is gone): not flying",
                        file=sys.stderr,
                        flush=True,
                    )
                    return 1
                stop_on_stdin_eof(stop)  # the bench is gone: stop, do not fly on as an orphan
            summary = runner.run(args.duration, start_wall_s=start)
        summary["names"] = [v.name for v in vehicles]
        print(f"{PROG}: summary " + json.dumps(summary, allow_nan=True), file=sys.stderr, flush=True)
        return 0
    finally:
        if runner is not None:
            runner.close()
        else:
            for t in transports:
                t.close()


def _signings(settings, n: int) -> list:
    """Each vehicle endpoint's signing, on wall-clock timestamps (link/signing.py): a fleet's by
    the one composition (``hil.compose.vehicle_signing``: its own key or the fleet's, its link
    only with per-vehicle keys), a lone vehicle's from ``--signing-key``; None: unsigned."""
    import time

    from link.signing import LinkSigning, unix_timestamp_source

    clock = unix_timestamp_source(time.time)
    fleet = settings["fleet"]
    if fleet is not None:
        from hil.compose import vehicle_signing

        keyed = dataclasses.replace(
            fleet, signing_key=settings["signing_key"]
        )  # --signing-key over the file's
        return [vehicle_signing(keyed, i, clock) for i in range(n)]
    key = settings["signing_key"]
    return [None if key is None else LinkSigning(key, clock) for _ in range(n)]


def _warm_up(fleet, endpoints) -> None:
    """Compile before the endpoint line (a cold start): one tick of a copy of the fleet,
    so the numba kernels are built and the first real tick is on time."""
    import copy

    twin = copy.deepcopy(fleet)
    twin.tick()


def main(argv: list[str] | None = None) -> int:
    return guarded(PROG, lambda: run(build_parser().parse_args(argv)))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
