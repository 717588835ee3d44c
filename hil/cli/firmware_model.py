"""``firmware-model``: emulated autopilots speaking MAVLink in real time (issue 3, section 5).

One vehicle (``--sysid``, ``--position``, ``--heading``) or one per ``[[vehicle]]`` of a fleet
file (``--fleet``), all in one process: one ``VehicleBatch``, one endpoint and one transport each
(``runner.py``). On start it prints one line per vehicle, ``NAME ENDPOINT``, flushed: the pty
device path for ``pty:``, the local UDP address otherwise. SIGINT or SIGTERM stop it cleanly
(transports closed, a one-line JSON summary on stderr, exit code 0). A bad argument or fleet
file prints one line naming the option (or file and key) and the problem, and exits with 2
before anything starts.

Fleet files are the ground station's format (``hil/fleet_file.py``); this program reads only what a
vehicle needs and ignores the rest: ``[fleet] seed, origin``; ``[formation] centre_m,
course_deg``; ``[vehicles] loop_rate_hz, avionics``; ``[[vehicle]] name, sysid, position_m``
(an NED offset from ``centre_m``), ``heading_deg``, ``connect``.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

from firmware_model import AVIONICS_KINDS

DEFAULT_CONNECT = "udpout:127.0.0.1:14550"  # where MAVProxy and QGroundControl listen by default
DEFAULT_CENTRE_M = (0.0, 0.0, -100.0)  # the fleet format's default formation centre
DEFAULT_ORIGIN_LLA = (35.0, 139.0, 0.0)  # the fleet format's and VehicleParams' default


# parameter names in the models' ValueErrors -> the option that sets them
_PARAM_OPTIONS = {
    "loop_rate_hz": "--loop-rate",
    "avionics": "--avionics",
    "origin": "--origin",
    "failsafe_timeout_s": "--failsafe-timeout",
    "position_rate_hz": "--position-rate",
    "speedup": "--speedup",
}


class UsageError(Exception):
    """A bad option or fleet file: the one line to print before exiting with code 2."""


@dataclass(frozen=True)
class VehicleConfig:
    name: str
    sysid: int
    pos_ned_m: tuple[float, float, float]
    heading_deg: float
    connect: str


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UsageError(message)


def _positive(allow_zero: bool = False):
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number; got {text!r}") from None
        ok = math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
        if not ok:
            raise argparse.ArgumentTypeError(f"must be a finite number {'>= 0' if allow_zero else '> 0'}; got {text!r}")
        return v
    return conv


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return v


def _sysid(text: str) -> int:
    from link.wire import SYSID_MAX, SYSID_MIN

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer {SYSID_MIN}..{SYSID_MAX}; got {text!r}") from None
    if not SYSID_MIN <= v <= SYSID_MAX:
        raise argparse.ArgumentTypeError(
            f"must be within {SYSID_MIN}..{SYSID_MAX} (0 is broadcast, 251..255 ground software); got {v}"
        )
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer; got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer; got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="firmware-model",
        description=(
            "Emulated autopilots (the paper's SH7145F servo on its linear airframe) speaking "
            "MAVLink in real time. Each vehicle sends HEARTBEAT (1 Hz) and GLOBAL_POSITION_INT "
            "(per GPS fix), accepts SET_ATTITUDE_TARGET in GUIDED, answers COMMAND_LONG, and "
            "falls back to wings level / last heading / trim speed when setpoints stop."),
        epilog=(
            "Transport URLs: udpout:HOST:PORT (send to a ground station listening there), "
            "udpin:HOST:PORT (listen; PORT 0 = any), serial:DEVICE[?baud=N], pty: (make a "
            "virtual serial port and print its path). On start it prints one line per vehicle, "
            "'NAME ENDPOINT' (the pty device, or the local UDP address). SIGINT or SIGTERM: clean "
            "exit, code 0, with a one-line JSON summary (timing, per-vehicle counters of bad input) "
            "on stderr. A bad argument or fleet file: one line on stderr, code 2. Examples: "
            "firmware-model --sysid 1 --connect udpout:127.0.0.1:14551 ; "
            "firmware-model --fleet fleet.toml --connect pty: --speedup 2"),
    )
    src = p.add_argument_group("what to fly")
    src.add_argument("--sysid", type=_sysid, default=None,
                     help="MAVLink system id of the single vehicle, 1..250 (default 1). "
                          "Component id is always 1 (the autopilot).")
    src.add_argument("--name", default=None,
                     help="name printed for the single vehicle (default vehicle<SYSID>)")
    src.add_argument("--fleet", metavar="FILE", default=None,
                     help="fly one vehicle per [[vehicle]] of this fleet file (the gcs format, TOML; "
                          "reads name, sysid, position_m = NED offset from [formation] centre_m, "
                          "heading_deg (default [formation] course_deg), connect; [fleet] seed and "
                          "origin; [vehicles] loop_rate_hz and avionics; other keys are ignored). "
                          "Cannot be combined with --sysid, --name, --position or --heading.")
    src.add_argument("--position", nargs=3, type=_finite, metavar=("N", "E", "D"), default=None,
                     help="initial NED position in metres relative to the fleet origin "
                          "(default 0 0 -100: 100 m above the origin)")
    src.add_argument("--heading", type=_finite, metavar="DEG", default=None,
                     help="initial heading in degrees, 0 = north, 90 = east (default 0)")
    src.add_argument("--origin", nargs=3, type=_finite, metavar=("LAT", "LON", "ALT"), default=None,
                     help="fleet origin, WGS-84 degrees and metres MSL; GLOBAL_POSITION_INT and "
                          "HOME_POSITION are relative to it (default: the fleet file's, else 35 139 0)")
    link = p.add_argument_group("link")
    link.add_argument("--connect", metavar="URL", default=None,
                      help=f"transport URL for every vehicle without its own 'connect' (default "
                           f"{DEFAULT_CONNECT}). May contain {{sysid}}, {{name}} or {{index}}, e.g. "
                           "udpin:127.0.0.1:146{sysid:02d}. pty: prints the device path.")
    link.add_argument("--mavlink", type=int, choices=(1, 2), default=2,
                      help="MAVLink wire version sent (both are parsed; default 2)")
    link.add_argument("--failsafe-timeout", type=_positive(), metavar="S", default=2.0,
                      help="seconds without a valid setpoint in GUIDED before the command-loss "
                           "failsafe (wings level, last heading, trim speed); default 2.0, between "
                           "PX4's 1 s and ArduPlane's 3 s")
    link.add_argument("--position-rate", type=_positive(allow_zero=True), metavar="HZ",
                      default=0.0,
                      help="GLOBAL_POSITION_INT rate; 0 (default) sends one per new GPS fix")
    sim = p.add_argument_group("simulation")
    sim.add_argument("--seed", type=_seed, default=None,
                     help="seed of the random generator (sensor noise, offsets); default: the fleet "
                          "file's, else 0. Same seed, same vehicles.")
    sim.add_argument("--speedup", type=_positive(), metavar="K", default=1.0,
                     help="run K times faster than real time (default 1); timeouts and rates are "
                          "in simulated seconds")
    sim.add_argument("--loop-rate", type=_positive(), metavar="HZ", default=None,
                     help="autopilot loop rate (default: the fleet file's, else 100 Hz)")
    sim.add_argument("--avionics", choices=AVIONICS_KINDS, default=None,
                     help="'ideal': the servo sees truth (the paper's simulation); 'fixed-servo': "
                          "truth with the SH7145F fixed-point servo and PWM; 'emulated': "
                          "EB-85A GPS, IDG-300/ADXL330 through the 10-bit A/D, fixed point "
                          "(default: the fleet file's, else ideal)")
    sim.add_argument("--rt-priority", type=int, metavar="N", default=None,
                     help="run under the SCHED_FIFO real-time scheduler at priority N (1..99; "
                          "needs root or CAP_SYS_NICE). On a loaded machine this is what keeps the "
                          "loop-period jitter under 2 ms (tools/bench_firmware.py --fifo measures it)")
    sim.add_argument("--duration", type=_positive(), metavar="S", default=None,
                     help="stop after S simulated seconds (default: run until SIGINT/SIGTERM)")
    return p


# -- fleet file ----------------------------------------------------------------------------------
def _num(src: str, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UsageError(f"{src}: {key}: must be a finite number; got {value!r}")
    return float(value)


def _vec3(src: str, key: str, value) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise UsageError(f"{src}: {key}: must be a list of 3 numbers; got {value!r}")
    return tuple(_num(src, key, v) for v in value)  # type: ignore[return-value]


def _table(src: str, data: dict, name: str) -> dict:
    t = data.get(name, {})
    if not isinstance(t, dict):
        raise UsageError(f"{src}: [{name}]: must be a table")
    return t


def read_fleet_file(path: str) -> tuple[list[dict], dict]:
    """Vehicles (name, sysid, pos_ned_m, heading_deg, connect) and fleet-wide settings."""
    from link import wire

    src = path
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise UsageError(f"{src}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise UsageError(f"{src}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{src}: TOML syntax error: {exc}") from None
    fleet = _table(src, data, "fleet")
    formation = _table(src, data, "formation")
    vdefaults = _table(src, data, "vehicles")
    settings: dict = {}
    if "seed" in fleet:
        seed = fleet["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise UsageError(f"{src}: [fleet] seed: must be a non-negative integer; got {seed!r}")
        settings["seed"] = seed
    if "origin" in fleet:
        o = fleet["origin"]
        if not isinstance(o, dict):
            raise UsageError(f"{src}: [fleet] origin: must be {{lat_deg, lon_deg, alt_m}}; got {o!r}")
        settings["origin_lla"] = (
            _num(src, "[fleet] origin.lat_deg", o.get("lat_deg", DEFAULT_ORIGIN_LLA[0])),
            _num(src, "[fleet] origin.lon_deg", o.get("lon_deg", DEFAULT_ORIGIN_LLA[1])),
            _num(src, "[fleet] origin.alt_m", o.get("alt_m", DEFAULT_ORIGIN_LLA[2])),
        )
    if "loop_rate_hz" in vdefaults:
        rate = _num(src, "[vehicles] loop_rate_hz", vdefaults["loop_rate_hz"])
        if rate <= 0:
            raise UsageError(f"{src}: [vehicles] loop_rate_hz: must be > 0; got {rate}")
        settings["loop_rate_hz"] = rate
    if "avionics" in vdefaults:
        if vdefaults["avionics"] not in AVIONICS_KINDS:
            raise UsageError(f"{src}: [vehicles] avionics: must be one of {AVIONICS_KINDS}; got {vdefaults['avionics']!r}")
        settings["avionics"] = vdefaults["avionics"]
    centre = _vec3(src, "[formation] centre_m", formation.get("centre_m", list(DEFAULT_CENTRE_M)))
    course = _num(src, "[formation] course_deg", formation.get("course_deg", 0.0))

    vlist = data.get("vehicle")
    if not isinstance(vlist, list) or not vlist:
        raise UsageError(f"{src}: [[vehicle]]: at least one [[vehicle]] table is required")
    vehicles, names, sysids = [], set(), set()
    for k, v in enumerate(vlist):
        where = f"[[vehicle]] #{k + 1}"
        if not isinstance(v, dict):
            raise UsageError(f"{src}: {where}: must be a table")
        name = v.get("name", f"vehicle{k + 1}")
        if not isinstance(name, str) or not name or any(c.isspace() for c in name):
            raise UsageError(f"{src}: {where} name: must be a non-empty string without spaces; got {name!r}")
        if name in names:
            raise UsageError(f"{src}: {where} name: duplicate vehicle name {name!r}")
        names.add(name)
        sysid = v.get("sysid", k + 1)
        if isinstance(sysid, bool) or not isinstance(sysid, int) or not wire.SYSID_MIN <= sysid <= wire.SYSID_MAX:
            raise UsageError(f"{src}: {where} sysid: must be an integer within {wire.SYSID_MIN}..{wire.SYSID_MAX}; got {sysid!r}")
        if sysid in sysids:
            raise UsageError(f"{src}: {where} sysid: duplicate sysid {sysid}")
        sysids.add(sysid)
        offset = _vec3(src, f"{where} position_m", v.get("position_m", [0.0, 0.0, 0.0]))
        heading = _num(src, f"{where} heading_deg", v.get("heading_deg", course))
        connect = v.get("connect")
        if connect is not None and (not isinstance(connect, str) or not connect):
            raise UsageError(f"{src}: {where} connect: must be a transport URL string; got {connect!r}")
        vehicles.append({
            "name": name,
            "sysid": sysid,
            "pos_ned_m": tuple(c + o for c, o in zip(centre, offset)),
            "heading_deg": heading,
            "connect": connect,
        })
    return vehicles, settings


def _format_connect(template: str, index: int, sysid: int, name: str) -> str:
    try:
        return template.format(sysid=sysid, index=index, name=name)
    except (KeyError, IndexError, ValueError) as exc:
        raise UsageError(f"argument --connect: bad placeholder in {template!r} ({exc}); "
                         "use {sysid}, {name} or {index}") from None


def resolve(args) -> tuple[list[VehicleConfig], dict]:
    """Vehicles and settings from the arguments (and fleet file); raises UsageError."""
    settings = {"seed": 0, "origin_lla": DEFAULT_ORIGIN_LLA, "loop_rate_hz": 100.0, "avionics": "ideal"}
    template = args.connect or DEFAULT_CONNECT
    if args.fleet is not None:
        for opt, value in (("--sysid", args.sysid), ("--name", args.name),
                           ("--position", args.position), ("--heading", args.heading)):
            if value is not None:
                raise UsageError(f"argument {opt}: cannot be combined with --fleet (the file gives it per vehicle)")
        raw, file_settings = read_fleet_file(args.fleet)
        settings.update(file_settings)
        vehicles = [
            VehicleConfig(v["name"], v["sysid"], v["pos_ned_m"], v["heading_deg"],
                          v["connect"] or _format_connect(template, k, v["sysid"], v["name"]))
            for k, v in enumerate(raw)
        ]
    else:
        sysid = args.sysid if args.sysid is not None else 1
        name = args.name if args.name is not None else f"vehicle{sysid}"
        if not name or any(c.isspace() for c in name):
            raise UsageError(f"argument --name: must be non-empty without spaces; got {name!r}")
        pos = tuple(args.position) if args.position is not None else DEFAULT_CENTRE_M
        heading = args.heading if args.heading is not None else 0.0
        vehicles = [VehicleConfig(name, sysid, pos, heading, _format_connect(template, 0, sysid, name))]
    if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
        raise UsageError(f"argument --rt-priority: must be within 1..99; got {args.rt_priority}")
    for key, value in (("seed", args.seed), ("loop_rate_hz", args.loop_rate), ("avionics", args.avionics)):
        if value is not None:
            settings[key] = value
    if args.origin is not None:
        lat, lon, alt = args.origin
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise UsageError(f"argument --origin: latitude must be within -90..90 and longitude -180..180; got {lat} {lon}")
        settings["origin_lla"] = (lat, lon, alt)
    return vehicles, settings


# -- main ----------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        vehicles, settings = resolve(args)
    except UsageError as exc:
        print(f"firmware-model: error: {exc}", file=sys.stderr)
        return 2

    if args.rt_priority is not None:
        import os

        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
        except (OSError, AttributeError) as exc:
            print(f"firmware-model: error: argument --rt-priority: SCHED_FIFO refused ({exc})", file=sys.stderr)
            return 2

    # Transports first (a bad URL is a bad argument), the heavy imports after: --help and bad
    # arguments answer at once.
    from link.transports import TransportError, open_transport

    transports = []
    try:
        for v in vehicles:
            transports.append(open_transport(v.connect))
    except TransportError as exc:
        for t in transports:
            t.close()
        print(f"firmware-model: error: argument --connect: {exc}", file=sys.stderr)
        return 2

    import numpy as np

    from firmware_model.endpoint import EndpointParams, VehicleEndpoint
    from firmware_model.runner import RealtimeRunner, RunnerParams
    from firmware_model.vehicle import VehicleBatch, InitialCondition, VehicleParams

    try:
        vparams = VehicleParams(loop_rate_hz=settings["loop_rate_hz"], avionics=settings["avionics"],
                                origin_lla=tuple(settings["origin_lla"]))
        eparams = EndpointParams(failsafe_timeout_s=args.failsafe_timeout, position_rate_hz=args.position_rate)
        rparams = RunnerParams(speedup=args.speedup)
    except ValueError as exc:
        for t in transports:
            t.close()
        text = str(exc)
        option = next((opt for key, opt in _PARAM_OPTIONS.items() if key in text), None)
        where = f"argument {option}: " if option else ""
        if option in ("--loop-rate", "--avionics") and args.fleet is not None:
            where = f"argument {option} (or [vehicles] in {args.fleet}): "
        print(f"firmware-model: error: {where}{text}", file=sys.stderr)
        return 2

    runner = None
    stop_requested = []

    def _stop(signum, frame):  # noqa: ARG001 - signal handler signature
        stop_requested.append(signum)
        if runner is not None:
            runner.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        fleet = VehicleBatch(
            [InitialCondition(pos_ned_m=v.pos_ned_m, heading_rad=math.radians(v.heading_deg)) for v in vehicles],
            vparams,
            rng=np.random.default_rng(settings["seed"]),
        )
        endpoints = [VehicleEndpoint(fleet, i, v.sysid, args.mavlink, eparams) for i, v in enumerate(vehicles)]
        runner = RealtimeRunner(fleet, endpoints, transports, rparams)
        if stop_requested:
            runner.stop()
        for v, t in zip(vehicles, transports):
            print(f"{v.name} {t.endpoint}", flush=True)
        summary = runner.run(args.duration)
        summary["names"] = [v.name for v in vehicles]
        print("firmware-model: summary " + json.dumps(summary, allow_nan=True), file=sys.stderr, flush=True)
        return 0
    finally:
        if runner is not None:
            runner.close()
        else:
            for t in transports:
                t.close()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
