"""``gcs``: the ground station's command line.

    gcs fly [--fleet FILE] [--seed N] --lockstep [--out DIR]
                                        fly the fleet file in the lockstep simulation
    gcs fly [--fleet FILE] [--seed N] [--connect NAME=URL ...] [--listen URL] [--speedup K]
        [--duration S] [--out DIR]      the real-time ground station over MAVLink
    gcs check [--fleet FILE] [--seed N] [--json]   the preflight that flies nothing (hil/preflight_check.py)
    gcs warmup [--quiet]                fill the kernel and design caches (hil/warmup.py)
    gcs replay RUN_DIR --web [HOST:]PORT [--speed X]   a finished run through the live view's page
                                        (hil/cli/replay.py)

``fly`` is the default command: ``gcs --fleet F --lockstep`` is ``gcs fly --fleet F --lockstep``
(the table :data:`COMMANDS` has room for more). Without ``--fleet`` it flies the embedded
default, the paper scenario (``hil/fleets/paper-ideal.toml``, also
``examples/paper-ideal.toml``). A bad fleet file or argument prints one line naming the file,
line, key and problem (``hil/cli/common.py``), and exits with code 2 before anything starts.
The real-time station (``gcs/realtime_station.py``) prints ``NAME ENDPOINT`` per vehicle, then
one status line per vehicle per second; SIGINT/SIGTERM or ``--duration`` (simulated seconds)
stop it cleanly (exit 0) after writing ``summary.json`` and ``telemetry.tlog`` into ``--out``.
One run writes into a ``--out`` folder at a time (an ``fcntl`` lock on its ``OUT_LOCK`` file),
and only into a new or empty one unless ``--force`` (``make run`` and ``make lockstep`` pass it:
they write ``out/paper-ideal`` again and again); a refusal is one line, exit 2.
"""

from __future__ import annotations

import json
import sys
from importlib import import_module
from pathlib import Path

from hil.cli.common import (
    DURATION,
    SPEEDUP,
    URL_HELP,
    CliParser,
    fail,
    name_url,
    number,
    run_subcommand,
    seed,
    stop_on_signals,
    transport_url,
    web_address,
    with_default_subcommand,
)
from hil.exit_codes import ExitCode
from hil.fault_report import fault_lines
from hil.fleet import load_fleet

PROG = "gcs"


def _fly_arguments(ap: CliParser) -> None:
    ap.add_argument(
        "--fleet",
        metavar="FILE",
        help="fleet file (TOML, hil/fleet/); default: the embedded paper scenario",
    )
    ap.add_argument(
        "--seed",
        type=seed,
        metavar="N",
        help="seed of the run's random generators, over the fleet's [fleet] seed",
    )
    ap.add_argument(
        "--lockstep",
        action="store_true",
        help="run the deterministic lockstep simulation (virtual clock, emulated vehicles in-process)",
    )
    ap.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: out/<fleet name>); it must be empty or new unless --force,"
        " and one run at a time writes there (a lock file, OUT_LOCK)",
    )
    ap.add_argument(
        "--force", action="store_true", help="write into a --out folder that holds an earlier run's files"
    )
    ap.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key file (64 hex digits on one line, chmod 600), over the fleet "
        "file's [signing] key_file: the station signs everything it sends and accepts only "
        "correctly signed frames (RADIO_STATUS excepted); in real time its timestamp is "
        "kept in FILE.gcs-timestamp beside it (link/signing.py)",
    )
    ap.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")
    ap.add_argument("--json", action="store_true", help="print summary.json to stdout instead of the table")
    ap.add_argument(
        "--check",
        action="store_true",
        help=f"exit with code {ExitCode.CHECKS_FAILED} if any of the scenario's checks fails",
    )
    ap.add_argument("--quiet", "-q", action="store_true", help="print only errors")
    rt = ap.add_argument_group("real time (without --lockstep)")
    rt.add_argument(
        "--connect",
        action="append",
        default=[],
        type=name_url,
        metavar="NAME=URL",
        help="transport URL of vehicle NAME, over its [[vehicle]] gcs_url (repeatable)",
    )
    rt.add_argument(
        "--listen",
        metavar="URL",
        type=transport_url,
        help="one transport shared by every vehicle without its own URL, told apart by "
        "sysid, e.g. udpin:127.0.0.1:14550 (PORT 0: any; the endpoint is printed)",
    )
    rt.add_argument(
        "--speedup",
        type=SPEEDUP,
        default=1.0,
        metavar="K",
        help="station seconds per wall second, to match firmware-model --speedup K (default 1)",
    )
    rt.add_argument(
        "--duration",
        type=DURATION,
        default=None,
        metavar="S",
        help="stop after S simulated (station) seconds; the wall time is S / --speedup "
        "(default: the fleet's duration_s when the bench starts the vehicles, else "
        "until SIGINT or SIGTERM)",
    )
    rt.add_argument(
        "--mirror",
        action="append",
        default=[],
        type=transport_url,
        metavar="URL",
        help="a read-only copy of every vehicle's traffic for other ground software, e.g. "
        "udpout:127.0.0.1:14551 for QGroundControl or MAVProxy listening there (repeatable); "
        "what arrives from it is refused and counted",
    )
    rt.add_argument(
        "--mirror-allow-commands",
        action="store_true",
        help="forward what arrives from a --mirror to the vehicle it targets (route binding "
        "and signing still apply)",
    )
    rt.add_argument(
        "--web",
        type=web_address,
        metavar="[HOST:]PORT",
        help="serve the live view (the formation, the ground track, the link, the vehicles) "
        "and its WebSocket feed on HOST:PORT, loopback unless HOST is given (PORT 0: any; the "
        "address is printed); docs/guide/web-view.md",
    )
    rt.add_argument(
        "--rt-priority",
        type=number(int, ge=1, le=99),
        metavar="N",
        default=None,
        help="fly the station's guidance loop under the SCHED_FIFO real-time scheduler at "
        "priority N (1..99; needs root or CAP_SYS_NICE): another process on the same cores, "
        "such as a browser showing --web, then cannot delay it (the vehicles and the web "
        "server keep the default scheduler)",
    )
    rt.add_argument(
        "--sitl",
        metavar="PATH",
        default=None,
        help='the ArduPlane SITL binary for the fleet\'s autopilot = "arduplane-sitl" vehicles '
        "(default: $ARDUPLANE_SITL)",
    )
    rt.add_argument(
        "--takeoff",
        action="store_true",
        help="let the bring-up arm and take off the SITL or real vehicles and fly them to their "
        "hold points (never by default: without it the station engages vehicles already loitering)",
    )
    rt.add_argument(
        "--transport",
        choices=("udp", "pty"),
        default="udp",
        help="how the bench connects the vehicles and the radio it starts: loopback UDP or "
        "ptys (virtual serial ports) (default udp)",
    )


def _print_table(summary: dict, out_dir: Path, written: list[Path]) -> None:
    print(f"fleet {summary['fleet']} ({summary['source']}): {len(summary['vehicles'])} vehicles")
    print(
        f"{'phase':>5} {'rho_d':>6} {'start':>6} {'end':>6} {'max|err| at end':>16} {'max dist centre':>16} {'settle':>7}"
    )
    for ph in summary["phases"]:
        settle = "never" if ph["settle_s"] is None else f"{ph['settle_s']:.2f}s"
        print(
            f"{ph['index']:>5} {ph['rho_d']:>6g} {ph['start_s']:>6g} {ph['end_s']:>6g} "
            f"{ph['max_abs_radius_error_m_at_end']:>15.3f}m {ph['max_distance_from_centre_m_at_end']:>15.3f}m {settle:>7}"
        )
    print(f"min separation {summary['min_separation_m']:.3f} m at {summary['min_separation_at_s']:.2f} s")
    peaks = ", ".join(
        f"{k} {v['peak_cmd_min']:+.3f}..{v['peak_cmd_max']:+.3f} (limit {v['limit'][0]:+g}..{v['limit'][1]:+g})"
        for k, v in summary["peak_input"].items()
    )
    print(f"commanded inputs: {peaks}")
    print(f"saturated fraction {summary['saturated_fraction']:.4f}")
    print(
        f"simulated {summary['sim_s']:.1f} s in {summary['wall_s']:.3f} s wall "
        f"({summary['realtime_factor']:.0f}x real time; setup {summary['setup_s']:.2f} s)"
    )
    for line in fault_lines(summary.get("faults", [])):
        print(line)
    onboard = (summary.get("link") or {}).get("onboard")
    if onboard:
        from hil.summary import formation_line

        print(formation_line(onboard))
    for c in summary["checks"]:
        print(f"  [{'PASS' if c['pass'] else 'FAIL'}] {c['name']}: {c['value']:.3f}")
    print(f"wrote {out_dir}/ ({', '.join(p.name for p in written)})")


def _out_dir(args, config) -> Path:
    """The output folder, proven writable before anything flies (a run that cannot write its
    results must not fly first and fail at the end), and left as it was found: the folders the
    probe had to make are removed again, so a later refusal leaves nothing behind."""
    out_dir = Path(args.out) if args.out else Path("out") / config.name
    if out_dir.exists() and not out_dir.is_dir():
        raise fail(PROG, f"argument --out: {out_dir} exists and is not a folder")
    made = [p for p in (out_dir, *out_dir.parents) if not p.exists()]
    try:
        _mkdir(out_dir)
        probe = out_dir / ".write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise fail(PROG, f"argument --out: {out_dir}: cannot write there ({exc.strerror})") from None
    finally:
        for p in made:  # deepest first
            try:
                p.rmdir()
            except OSError:
                pass
    return out_dir


def _mkdir(path: Path, tries: int = 5) -> None:
    """``mkdir -p`` that survives a parallel run's probe removing a shared empty parent
    between our making it and making the folder inside it (FileNotFoundError: try again)."""
    for k in range(tries):
        try:
            path.mkdir(parents=True, exist_ok=True)
            return
        except FileNotFoundError:
            if k + 1 == tries:
                raise


OUT_LOCK = ".gcs-run.lock"  # in the --out folder: held (fcntl) for the whole of a run
_held_locks: list = []  # the open lock file of the run in progress (closing it releases the lock)


def _claim_out_dir(args, out_dir: Path) -> None:
    """Take the output folder for this run: an exclusive ``fcntl`` lock on ``OUT_LOCK`` inside it,
    held until the process ends, so a second run into the same folder is refused at once (two
    writers would each print "wrote ..." and one summary would be lost); then refuse a folder
    that holds anything but the lock file unless ``--force``. Both refusals are one line, exit 2."""
    import fcntl

    _mkdir(out_dir)
    fh = open(out_dir / OUT_LOCK, "a")  # noqa: SIM115 - held open for the run
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise fail(
            PROG, f"argument --out: {out_dir}: another run is writing there (lock {OUT_LOCK})"
        ) from None
    others = sorted(p.name for p in out_dir.iterdir() if p.name != OUT_LOCK)
    if others and not getattr(args, "force", False):
        fh.close()
        raise fail(
            PROG,
            f"argument --out: {out_dir} already holds a run ({', '.join(others[:3])}"
            f"{', ...' if len(others) > 3 else ''}); choose another folder or pass --force",
        )
    _held_locks.append(fh)


def fly(args) -> int:
    """``gcs fly``: everything is checked before anything starts; the --out lock is released
    when the run returns (or with the process)."""
    try:
        return _fly(args)
    finally:
        while _held_locks:
            _held_locks.pop().close()


def _fly(args) -> int:
    config = load_fleet(args.fleet, seed=args.seed)
    if args.signing_key is not None:
        from hil.compose import with_signing_key_file
        from link.signing import SigningKeyError

        try:
            config = with_signing_key_file(config, args.signing_key)
        except SigningKeyError as exc:
            raise fail(PROG, f"argument --signing-key: {exc}") from None
    if args.lockstep and (
        args.connect
        or args.listen
        or args.duration is not None
        or args.speedup != 1.0
        or args.web
        or args.mirror
        or args.rt_priority is not None
    ):
        raise fail(
            PROG,
            "--connect, --listen, --speedup, --duration, --web, --mirror and --rt-priority apply "
            "only without --lockstep",
        )
    if args.rt_priority is not None:
        _check_rt_priority(args.rt_priority)
    if args.mirror_allow_commands and not args.mirror:
        raise fail(PROG, "--mirror-allow-commands needs a --mirror URL")
    sitl = [v.name for v in config.vehicles if v.autopilot == "arduplane-sitl"]
    if args.lockstep and sitl:
        # the lockstep simulation flies emulated airframes only: it would fly the paper's Savanna
        # in an ArduPlane's place, at the wrong speeds, and report figures of nothing real
        raise fail(
            PROG,
            f"--lockstep: {', '.join(sitl)} {'is' if len(sitl) == 1 else 'are'} ArduPlane SITL "
            f'(autopilot = "arduplane-sitl"), which only the bench flies; drop --lockstep and give '
            "--sitl PATH (or ARDUPLANE_SITL)",
        )
    if not args.lockstep and sitl:
        from hil.bench.sitl import sitl_binary
        from hil.bench.spawn import BenchError

        try:
            sitl_binary(args.sitl)
        except BenchError as exc:
            raise fail(PROG, f"argument --sitl: {exc}") from None
    out_dir = _out_dir(args, config)
    if args.lockstep:
        _claim_out_dir(args, out_dir)
        return _lockstep(args, config, out_dir)
    names = [v.name for v in config.vehicles]
    for name, _url in args.connect:
        if name not in names:
            raise fail(
                PROG,
                f"argument --connect: no vehicle named {name!r} in {config.source} "
                f"(vehicles: {', '.join(names)})",
            )
    _claim_out_dir(args, out_dir)
    connect = dict(args.connect)
    listens = _network_listens(config)
    if args.listen is None and any(
        not (connect.get(v.name) or v.gcs_url or listens.get(v.network)) for v in config.vehicles
    ):
        return _bench(args, config, out_dir)
    return _realtime(args, config, out_dir)


def _network_listens(config) -> dict[int, str]:
    """Network index -> its ``[[network]] listen`` URL, for the networks that give one."""
    return {k: n.listen for k, n in enumerate(config.networks) if n.listen is not None}


def _bench(args, config, out_dir: Path) -> int:
    """The one-command bench (``hil/bench``): spawn what the fleet does not connect, fly it in
    real time, stop every child, write summary.json; the exit code is ``hil.bench.session``'s."""
    from hil.bench.session import BenchSession

    session = BenchSession(
        config,
        out_dir,
        speedup=args.speedup,
        transport=args.transport,
        connect=dict(args.connect),
        duration_s=args.duration,
        check=args.check,
        quiet=args.quiet or args.json,
        fleet_file=args.fleet,
        signing=_station_signing(config),
        web=args.web,
        mirrors=_open_mirrors(args),
        sitl_path=args.sitl,
        takeoff=args.takeoff,
        rt_priority=args.rt_priority,
    )
    from gcs.web import WebError

    with stop_on_signals(session.stop):
        try:
            code = session.run()
        except WebError as exc:
            raise fail(PROG, str(exc)) from None
    if args.json and getattr(session, "summary", None) is not None:
        print(json.dumps(session.summary, indent=2))
    return code


def _lockstep(args, config, out_dir: Path) -> int:
    # The heavy imports (the vehicle models, matplotlib) come after the checks, so that --help
    # and bad input answer at once.
    from gcs.preflight import forecast
    from hil.compose import station_config
    from hil.lockstep.simulation import run_lockstep
    from hil.summary import write_outputs

    warnings = [w for f in forecast(station_config(config)) for w in f.warnings]
    if not args.quiet and not args.json:
        for w in warnings:
            print(f"preflight warning: {w}", file=sys.stderr)
    result = run_lockstep(config)
    result.summary["preflight_warnings"] = warnings
    written = write_outputs(result, out_dir, figures=not args.no_figures)
    if args.json:
        print(json.dumps(result.summary, indent=2))
    elif not args.quiet:
        _print_table(result.summary, out_dir, written)
    if args.check and not all(c["pass"] for c in result.summary["checks"]):
        return ExitCode.CHECKS_FAILED
    return ExitCode.OK


def _realtime(args, config, out_dir: Path) -> int:
    """The real-time ground station (``gcs/realtime_station.py``); ``summary.json`` in the
    lockstep run's schema (``hil/summary.py``)."""
    from gcs.realtime_station import RealtimeError, RealtimeParams, RealtimeStation, open_ports, resolve_urls
    from hil.compose import station_config
    from hil.summary import StationView, flight_failures, summarise_station_view, write_summary
    from link.transports import TransportError

    station_cfg = station_config(config)
    try:
        params = RealtimeParams(
            speedup=args.speedup,
            duration_s=args.duration,
            status_every_s=0.0 if args.quiet else 1.0,
            rt_priority=args.rt_priority,
        )
        urls = resolve_urls(station_cfg, dict(args.connect), args.listen, _network_listens(config))
        ports = open_ports(station_cfg, urls)
        try:
            mirrors = _open_mirrors(args)
        except BaseException:
            for p in ports:
                p.transport.close()
            raise
    except RealtimeError as exc:
        raise fail(PROG, str(exc)) from None
    except TransportError as exc:
        raise fail(PROG, f"argument --connect/--listen: {exc}") from None
    station = feed = None
    stop_requested = []

    def stop() -> None:
        stop_requested.append(True)
        if station is not None:
            station.stop()

    # the handlers stay until summary.json is written: a signal during the write only repeats
    # the stop request instead of killing the process halfway
    with stop_on_signals(stop):
        try:
            station = RealtimeStation(
                station_cfg,
                ports,
                params,
                out_dir,
                stream=sys.stdout,
                signing=_station_signing(config),
                mirrors=mirrors,
            )
            view = StationView(config, station.shape_targets)  # the summary, as the rows go by
            station.updates.sinks.append(view.feed_block)
            if args.web is not None:
                feed = _start_web(station, args.web, args.duration, args.quiet)
            if stop_requested:
                station.stop()
            record = station.run()
        finally:
            if feed is not None:
                feed.close()
            if station is not None:
                station.close()
            else:
                for p in ports:
                    p.transport.close()
                for m in mirrors:
                    m.transport.close()
        summary = summarise_station_view(config, record, view=view)
        unheard = [v.name for v in station.ground.vehicles if v.last_position_rx_s is None]
        summary["checks"] += flight_failures(config, summary, unheard)
        write_summary(summary, out_dir)
    if args.json:
        print(json.dumps(summary, indent=2))
    elif not args.quiet:
        link = summary["link"]
        rate = link.get("achieved_guidance_rate_hz")
        print(
            f"gcs: stopped at {summary['station_s']:.1f} s; {link.get('guidance_updates', 0)} guidance updates"
            + (f" at {rate:.2f} Hz" if rate else "")
            + f"; wrote {out_dir}/ (summary.json, telemetry.tlog)",
            flush=True,
        )
    # the exit codes of every gcs run, with their meanings: hil/exit_codes.py
    heard = any(v.last_position_rx_s is not None for v in station.ground.vehicles)
    if stop_requested:
        code = ExitCode.INTERRUPTED
    elif not heard:
        code = ExitCode.NO_VEHICLE
        if not args.quiet:
            print("gcs: no vehicle ever reported a position", file=sys.stderr, flush=True)
    elif args.check and not all(c["pass"] for c in summary["checks"]):
        code = ExitCode.CHECKS_FAILED
        if not args.quiet:
            for c in summary["checks"]:
                if not c["pass"]:
                    print(f"gcs: [FAIL] {c['name']}: {c['value']:.3f}", file=sys.stderr, flush=True)
    else:
        code = ExitCode.OK
    return code


def _check_rt_priority(priority: int) -> None:
    """Refuse --rt-priority before anything starts when the system would refuse SCHED_FIFO."""
    from link.loop import fifo_priority

    try:
        with fifo_priority(priority):
            pass
    except (OSError, AttributeError) as exc:
        raise fail(PROG, f"argument --rt-priority: SCHED_FIFO refused ({exc})") from None


def _open_mirrors(args) -> list:
    """The ``--mirror`` transports (``gcs/mirror.py``), opened before anything flies."""
    from gcs.mirror import open_mirrors
    from link.transports import TransportError

    try:
        return open_mirrors(args.mirror, allow_commands=args.mirror_allow_commands)
    except TransportError as exc:
        raise fail(PROG, f"argument --mirror: {exc}") from None


def _start_web(station, address: str, duration_s, quiet: bool):
    """The live view on ``address`` (``hil/web_view.py``); its URL is printed."""
    from gcs.web import WebError
    from hil.web_view import start_web

    try:
        feed = start_web(station, address, duration_s=duration_s)
    except WebError as exc:
        raise fail(PROG, str(exc)) from None
    if not quiet:
        print(f"web {feed.url}", flush=True)
    return feed


def _station_signing(config):
    """The real-time station's signing: wall-clock timestamps, persisted beside the key file
    (raises fail() when that file is corrupt or cannot be written)."""
    import time

    from hil.compose import link_signing
    from link.signing import TimestampStoreError, unix_timestamp_source

    try:
        return link_signing(config, unix_timestamp_source(time.time), persist=True)
    except TimestampStoreError as exc:
        raise fail(PROG, f"signing: {exc}") from None


#: subcommand -> (help, its arguments, its run); "fly" is the default. A name "module:function"
#: is imported when that subcommand is parsed or run, so a flight does not import the
#: campaign's modules (``gcs sweep``) nor the preflight's (``gcs check``).
COMMANDS = {
    "fly": (
        "fly a fleet file: the lockstep simulation, or the real-time station (the default command)",
        _fly_arguments,
        fly,
    ),
    "sweep": (
        "fly a campaign of seeded lockstep flights on Dask into one table and its plots",
        "hil.cli.sweep:add_sweep_arguments",
        "hil.cli.sweep:sweep_main",
    ),
    "check": (
        "the preflight that flies nothing: servo ranks and eigenvalues, the field's stationary sets "
        "and mu*, spacing against the safety distance, the link budget, the guidance loop's margin",
        "hil.cli.gcs_check:add_check_arguments",
        "hil.cli.gcs_check:check_main",
    ),
    "replay": (
        "play a finished run folder (telemetry.tlog, summary.json, the time series) through the live "
        "view's page, at any speed, with a time slider",
        "hil.cli.replay:add_replay_arguments",
        "hil.cli.replay:replay_main",
    ),
    "warmup": (
        "fill the numba kernel cache and the design cache, so that the first flight starts warm "
        "(make install runs it)",
        "hil.cli.warmup:add_warmup_arguments",
        "hil.cli.warmup:warmup_main",
    ),
}


def _resolve(target):
    """A COMMANDS entry's function: itself, or "module:function" imported now."""
    if isinstance(target, str):
        module, name = target.split(":")
        return getattr(import_module(module), name)
    return target


def build_parser(only: str | None = None) -> CliParser:
    """The parser; with ``only`` a subcommand's name, only that subcommand gets its arguments
    (the others are listed with their help), so parsing one imports nothing of the others."""
    ap = CliParser(
        prog=PROG,
        description=(
            "Ground station for fixed-wing formation flight with bifurcating potential fields "
            "(AIAA 2010, Eqs. 1-8). Evaluates the steering and repulsive potentials for every "
            "vehicle and sends it attitude guidance (U, phi, theta, psi)."
        ),
        epilog="Without a command, 'fly' is meant. Example: gcs --fleet examples/paper-ideal.toml "
        "--lockstep --out out/paper. " + URL_HELP,
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=CliParser)
    for name, (text, arguments, _run) in COMMANDS.items():
        p = sub.add_parser(name, help=text, description=text, epilog=URL_HELP)
        if only is None or only == name:
            _resolve(arguments)(p)
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = with_default_subcommand(sys.argv[1:] if argv is None else argv, tuple(COMMANDS), "fly")
    chosen = argv[0] if argv and argv[0] in COMMANDS else None
    return run_subcommand(
        PROG,
        argv,
        tuple(COMMANDS),
        "fly",
        lambda: build_parser(chosen),
        lambda name: _resolve(COMMANDS[name][2]),
    )


if __name__ == "__main__":
    raise SystemExit(main())
