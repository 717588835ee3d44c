"""``link-emu``: the MU-2-429 radio between real endpoints, in real time; and the link budget.

Owns argument parsing, building the endpoints and the model, printing endpoints and stats;
the conventions (one-line errors, exit 2, ``--duration``, signals) are ``hil/cli/common.py``'s.
The relay loop is ``link/relay.py``; the model ``link/radio/``.

Run (the default command: ``link-emu --transport pty`` is ``link-emu run --transport pty``)::

    link-emu run [--transport udp|pty] [--vehicles N | --names A,B,C | --fleet FILE] [options]

makes one endpoint for the ground station (``gcs``) and one per vehicle, prints them one per
line as ``NAME ENDPOINT`` (or one JSON object with ``--json``), flushes stdout, and relays
until SIGINT/SIGTERM or ``--duration`` (simulated seconds), then prints the final stats.

* UDP: each endpoint is a UDP server socket (``udpin``) bound to one peer, the first sender
  of a valid MAVLink frame; other senders' datagrams are dropped, counted (the stats'
  ``relay.foreign_datagrams``) and warned of on stderr (``link/relay.py``). The program attaches with
  ``udpout:HOST:PORT`` (MAVProxy ``--master=udpout:127.0.0.1:14550``, pymavlink
  ``mavlink_connection("udpout:127.0.0.1:14550")``). Ports: gcs = ``--port-base`` (14550),
  vehicle i (0-based) = port-base + 11 + i (A = 14561, B = 14562, ...); ``--port-base 0``
  makes every port ephemeral.
* pty: each endpoint is a virtual serial port (``/dev/pts/N``, optionally symlinked as
  ``--link-dir/NAME``); open it as a serial device at any baud rate.

A fleet file (``--fleet``) is read whole through the one schema (``hil/fleet/``): the
vehicle names from ``[[vehicle]]``, the radio and topology from ``[link]``; a file ``gcs``
refuses is refused here too.

Budget::

    link-emu budget [--fleet FILE] [--vehicles N] [--rate HZ] [--mavlink 1|2] [--signing] ...

Exit codes: 0 on success, 2 on a bad argument or fleet file (one line on stderr).
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from hil.cli.common import (
    DURATION,
    DURATION_HELP,
    PORT,
    SPEEDUP,
    START_ON_STDIN_HELP,
    URL_HELP,
    CliParser,
    UsageError,  # noqa: F401 - tools/vserial.py uses it with _radio_args, _radio_from_args
    fail,
    name_url,
    number,
    read_start_line,
    run_subcommand,
    seed,
    stop_on_signals,
    stop_on_stdin_eof,
)
from hil.fleet import load_fleet
from hil.preflight_check import run_preflight
from link import budget as bud
from link.ideal import IdealLink
from link.radio.air_log import AirLog
from link.radio.network import RadioNetwork
from link.radio.params import PRESETS, RadioParams, params_from_mapping
from link.relay import Relay, print_endpoints
from link.transports import TransportError, open_transport

PROG = "link-emu"
DEFAULT_NAMES = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
GCS_NAME = "gcs"
VEHICLE_PORT_OFFSET = 11  # A = base + 11: 14561 with the MAVLink default 14550
MAX_VEHICLES = 200
RATE_RANGE_HZ = (0.001, 1000.0)  # message rates: the budget's 1 mHz grid up to a kHz
SIMULATE_MAX_S = 3600.0  # --simulate: an hour of simulated traffic (the burst count is bounded too)


def _radio_args(p: CliParser) -> None:
    g = p.add_argument_group("radio parameters (defaults: the MU-2-429, see link/radio/params.py)")
    g.add_argument(
        "--preset",
        choices=sorted(PRESETS),
        help="start from a radio preset: mu2 (4800 bps, default),"
        " sik (64 kbps, 57600 baud), 9600 (a 9600 bps modem)",
    )
    g.add_argument("--air-bps", type=number(ge=50, le=1e9), help="air data rate, bit/s (MU-2: 4800)")
    g.add_argument(
        "--uart-baud", type=number(int, ge=50, le=10_000_000), help="host UART baud rate (MU-2 default 19200)"
    )
    g.add_argument(
        "--ber", type=number(ge=0, lt=0.5), help="bit-error rate applied to every packet (default 0)"
    )
    g.add_argument("--fec", action="store_true", default=None, help="enable RS(255,247) FEC (MU-2-R option)")
    g.add_argument(
        "--channel",
        type=number(int, ge=0, le=39),
        help="radio channel 0..39 (429.25 + 0.0125 k MHz); all radios share it",
    )
    g.add_argument(
        "--no-rtscts", action="store_true", help="host ignores CTS: a full modem buffer drops bytes"
    )
    g.add_argument(
        "--flush-gap-ms",
        type=number(ge=0, le=1000),
        help="send buffered frames after this UART silence (default 5)",
    )
    g.add_argument(
        "--link-budget",
        action="store_true",
        default=None,
        help="add distance-based bit errors (10 mW, free space; radios at --param nominal_range_m)",
    )
    g.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="set any RadioParams field, e.g. --param carrier_sense_s=0.01 (repeatable); "
        "each value is checked: finite, and in the field's range (link/radio/params.py)",
    )


def _radio_from_args(args, base: RadioParams) -> RadioParams:
    """``base`` with the radio options applied; ValueError names the option or parameter."""
    if args.preset:
        base = params_from_mapping(PRESETS[args.preset], base)
    values: dict = {}
    for opt, key in (
        ("air_bps", "air_bps"),
        ("uart_baud", "uart_baud"),
        ("ber", "ber"),
        ("fec", "fec"),
        ("channel", "channel"),
        ("link_budget", "link_budget"),
    ):
        v = getattr(args, opt)
        if v is not None:
            values[key] = v
    if args.no_rtscts:
        values["rtscts"] = False
    if args.flush_gap_ms is not None:
        values["flush_gap_s"] = args.flush_gap_ms / 1e3
    for item in args.param:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"argument --param: expected KEY=VALUE; got {item!r}")
        values[key.strip()] = value.strip()
    return params_from_mapping(values, base, "command line")


def _radio(prog: str, args, base: RadioParams) -> RadioParams:
    try:
        return _radio_from_args(args, base)
    except ValueError as exc:
        raise fail(prog, str(exc)) from None


def _run_arguments(p: CliParser) -> None:
    p.add_argument(
        "--transport",
        choices=("udp", "pty"),
        default="udp",
        help="endpoint kind: udp (UDP server sockets; attach with udpout:HOST:PORT) or pty"
        " (virtual serial ports) (default udp)",
    )
    who = p.add_argument_group("fleet")
    who.add_argument(
        "--vehicles",
        type=number(int, ge=1, le=MAX_VEHICLES),
        help="number of vehicles, named A, B, C, ... (default 3)",
    )
    who.add_argument("--names", help="comma-separated vehicle names, e.g. A,B,C")
    who.add_argument(
        "--fleet",
        help="fleet TOML file (hil/fleet/, checked whole as gcs does): vehicle names"
        " from [[vehicle]] name, radio parameters and topology from [link]"
        " (command-line options override them)",
    )
    who.add_argument("--gcs-name", default=GCS_NAME, help="name of the ground endpoint (default gcs)")
    where = p.add_argument_group("endpoints")
    where.add_argument("--host", default="127.0.0.1", help="UDP bind address (default 127.0.0.1)")
    where.add_argument(
        "--port-base",
        type=PORT,
        default=14550,
        help="UDP port of gcs; vehicle i gets port-base+11+i; 0 = all ephemeral (default 14550)",
    )
    where.add_argument("--link-dir", help="pty mode: also make symlinks DIR/NAME to each pty")
    where.add_argument(
        "--endpoint",
        action="append",
        default=[],
        type=name_url,
        metavar="NAME=URL",
        help="attach NAME to any transport URL instead, e.g. a real radio or device"
        " (serial:/dev/ttyUSB0?baud=19200) (repeatable)",
    )
    model = p.add_argument_group("link model")
    model.add_argument("--ideal", action="store_true", help="no radio: relay bytes instantly and losslessly")
    model.add_argument(
        "--mesh",
        action="store_true",
        help="every radio delivers everything it hears (default: star, vehicles hear only gcs)",
    )
    model.add_argument(
        "--seed", type=seed, default=0, help="random seed for backoff and bit errors (default 0)"
    )
    model.add_argument(
        "--speedup",
        type=SPEEDUP,
        default=1.0,
        help="model seconds per wall second, e.g. 10 runs the radio 10x fast (default 1)",
    )
    _radio_args(p)
    out = p.add_argument_group("output")
    out.add_argument("--json", action="store_true", help="print endpoints and stats as JSON lines")
    out.add_argument(
        "--stats",
        type=number(ge=0, le=3600),
        default=0.0,
        metavar="SECONDS",
        help="also print stats every SECONDS of wall time (final stats are always printed)",
    )
    out.add_argument("--duration", type=DURATION, metavar="S", help=DURATION_HELP)
    out.add_argument(
        "--air-log",
        metavar="FILE",
        help="write one CSV line per packet on air (sender, times, bytes, collided, its MAVLink"
        " messages; link/radio/air_log.py)",
    )
    model.add_argument(
        "--start-on-stdin",
        action="store_true",
        help=START_ON_STDIN_HELP + "; the fleet's [[fault]] radio_outage windows are in that time",
    )


def _budget_arguments(p: CliParser) -> None:
    p.add_argument("--fleet", help="fleet TOML file ([[vehicle]] count, [link] table; hil/fleet/)")
    p.add_argument(
        "--vehicles",
        type=number(int, ge=1, le=MAX_VEHICLES),
        help="number of vehicles (default: the fleet's, else 3)",
    )
    p.add_argument(
        "--rate",
        type=number(ge=RATE_RANGE_HZ[0], le=RATE_RANGE_HZ[1]),
        help="guidance rate, Hz (default: the fleet's [guidance] rate_hz, else 1.0)",
    )
    p.add_argument("--mavlink", type=int, choices=(1, 2), help="MAVLink version (default 2)")
    p.add_argument("--signing", action="store_true", default=None, help="MAVLink 2 signing (+13 B per frame)")
    p.add_argument(
        "--extensions",
        action="store_true",
        default=None,
        help="count MAVLink 2 extension fields (e.g. SET_ATTITUDE_TARGET.thrust_body)",
    )
    p.add_argument(
        "--uplink",
        help="ground->each vehicle messages, NAME=RATE[,NAME=RATE]; RATE in Hz or 'guidance'"
        " (default SET_ATTITUDE_TARGET=guidance)",
    )
    p.add_argument(
        "--downlink", help="each vehicle->ground messages (default GLOBAL_POSITION_INT=guidance,HEARTBEAT=1)"
    )
    p.add_argument("--ground", help="the ground station's own messages (default HEARTBEAT=1)")
    p.add_argument(
        "--max-utilisation", type=number(gt=0, le=1), help="design limit for the verdict (default 0.8)"
    )
    p.add_argument(
        "--simulate",
        type=number(ge=0, le=SIMULATE_MAX_S),
        default=0.0,
        metavar="SECONDS",
        help="also run the emulator on a virtual clock for SECONDS (simulated) and report measured "
        f"figures; at most {bud.MAX_SIMULATED_WRITES} bursts (about 20 s of CPU), refused beforehand",
    )
    p.add_argument("--seed", type=seed, default=0, help="seed for --simulate (default 0)")
    p.add_argument(
        "--phases",
        choices=("random", "staggered", "aligned"),
        default="random",
        help="--simulate: vehicle send times: random (free-running clocks, default), staggered"
        " (vehicle i at i/(n+1) of the period) or aligned (all at once, 1 ms scatter: GPS-aligned fixes)",
    )
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    _radio_args(p)


def _parse_streams(prog: str, text: str, opt: str) -> dict:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, rate = item.partition("=")
        if not sep:
            raise fail(prog, f"argument {opt}: {item!r}: expected NAME=RATE")
        rate = rate.strip()
        if rate != "guidance":
            lo, hi = RATE_RANGE_HZ
            try:
                rate = float(rate)
            except ValueError:
                rate = math.nan
            if not lo <= rate <= hi:
                raise fail(
                    prog,
                    f"argument {opt}: {item!r}: RATE must be a number within {lo:g}..{hi:g} (Hz) or 'guidance'",
                )
        out[name.strip().upper()] = rate
    return out


def budget(args) -> int:
    prog = f"{PROG} budget"
    table: dict = {}
    base = bud.BudgetConfig()  # the fleet's budget, at its guidance rate, when one is given
    fleet = None
    if args.fleet:
        fleet = load_fleet(args.fleet)
        base = fleet.link.budget
    radio, n = base.radio, base.n_vehicles
    radio = _radio(prog, args, radio)
    if args.vehicles is not None:
        n = args.vehicles
    for opt, key in (
        ("rate", "guidance_rate_hz"),
        ("mavlink", "mavlink_version"),
        ("signing", "signing"),
        ("extensions", "mavlink_extensions"),
        ("max_utilisation", "max_utilisation"),
    ):
        if getattr(args, opt) is not None:
            table[key] = getattr(args, opt)
    for opt in ("uplink", "downlink", "ground"):
        if getattr(args, opt) is not None:
            table[opt] = _parse_streams(prog, getattr(args, opt), f"--{opt}")
    try:
        config = bud.BudgetConfig.from_table(table, radio, n, "arguments:", base=base)
        report = bud.compute(config)
        if args.simulate > 0:
            report.simulation = bud.simulate(config, args.simulate, args.seed, args.phases)
    except ValueError as exc:  # bud.BudgetError: a combination of options the budget refuses
        raise fail(prog, str(exc)) from None
    onboard = fleet is not None and fleet.guidance_where == "onboard" and not table
    loop = onboard_loop(fleet, report) if onboard else None
    if args.json:
        print(json.dumps({**report.to_dict(), **({"onboard_loop": loop} if loop else {})}, default=float))
    else:
        print(bud.format_report(report))
        if loop:
            print(format_onboard_loop(loop))
    return 0


def onboard_loop(fleet, report) -> dict:
    """The guidance loops of an onboard fleet (``hil.preflight.loop``) at this budget's latency:
    the report age of the neighbours and the margins of the two loops."""
    loop = run_preflight(fleet)["loop"]
    return {
        "report_rate_hz": fleet.link.position_rate_hz,
        "neighbour_report_age_s": loop["report_age_s"],
        "neighbour_delay_s": loop["delay_s"],
        "stiffness_per_s": loop["stiffness_per_s"],
        "margin_at_neighbour_delay_deg": loop["phase_margin_deg"],
        "max_stiffness_at_neighbour_delay_per_s": loop["max_stiffness_per_s"],
        **loop.get("onboard", {}),
    }


def format_onboard_loop(loop: dict) -> str:
    own, nb = loop["own_state"], loop.get("neighbours")
    lines = [
        "",
        f"Onboard guidance loop: neighbours' reports at {loop['report_rate_hz']:g} Hz, "
        f"{loop['neighbour_report_age_s']:.3f} s old at use (delay {loop['neighbour_delay_s']:.3f} s)",
        f"  C_h = {loop['stiffness_per_s']:g}/s at the neighbours' delay: margin "
        f"{loop['margin_at_neighbour_delay_deg']:+.1f} deg, largest C_h with 30 deg "
        f"{loop['max_stiffness_at_neighbour_delay_per_s']:.3f}/s",
        f"  C_h on the own fix (delay {own['delay_s']:.3f} s): margin {own['phase_margin_deg']:+.1f} deg, "
        f"largest {own['max_stiffness_per_s']:.3f}/s",
    ]
    if nb:
        lines.append(
            f"  repulsion through the neighbours (stiffness {nb['stiffness_per_s']:.3f}/s at "
            f"{nb['spacing_m']:.2f} m): margin {nb['phase_margin_deg']:+.1f} deg"
        )
    return "\n".join(lines)


def _format_stats(stats: dict, final: bool) -> str:
    head = "final" if final else "stats"
    if stats.get("ideal"):
        parts = [
            f"{n}: in={r['bytes_offered']} out={r['bytes_delivered']}" for n, r in stats["radios"].items()
        ]
        return f"{head} t={stats['time_s']:.1f}s ideal | " + " | ".join(parts)
    ch = stats["channel"]
    parts = []
    for name, r in stats["radios"].items():
        drops = {k: v for k, v in r["drops"].items() if v}
        parts.append(
            f"{name}: offered={r['bytes_offered']} sent={r['bytes_sent']} delivered={r['bytes_delivered']}"
            f" air={r['air_utilisation'] * 100:.1f}% queue={r['queue_bytes']}(max {r['queue_max_bytes']})"
            f" drops={drops or 0}"
        )
    if "relay" in stats:
        r = stats["relay"]
        parts.append(
            f"relay: turns={r['turns']} max_lag={r['max_lag_s'] * 1e3:.1f}ms late={r['late_events']}"
        )
    return (
        f"{head} t={stats['time_s']:.1f}s channel={ch['utilisation'] * 100:.1f}%"
        f" packets={ch['transmissions']} collided={ch['collided_transmissions']} | " + " | ".join(parts)
    )


def _names(args) -> tuple[list[str], RadioParams, str, tuple]:
    """Vehicle names, radio, topology and radio outages ([[fault]], fleet time) from the fleet
    file (if any) and the options."""
    prog = f"{PROG} run"
    radio, names, topology, outages = RadioParams(), list(DEFAULT_NAMES[:3]), "star", ()
    if args.fleet:
        config = load_fleet(args.fleet)
        # [[vehicle]] gcs_url / firmware_url are the other programs' business, not link-emu's
        radio, names, topology = config.link.radio, [v.name for v in config.vehicles], config.link.topology
        outages = config.fault_windows("radio_outage")
    radio = _radio(prog, args, radio)
    if args.names:
        names = [n.strip() for n in args.names.split(",") if n.strip()]
        if not names:
            raise fail(prog, f"argument --names: no names in {args.names!r}")
    elif args.vehicles is not None:
        names = [DEFAULT_NAMES[i] if i < 26 else f"V{i + 1}" for i in range(args.vehicles)]
    return names, radio, topology, outages


def run(args) -> int:
    prog = f"{PROG} run"
    names, radio, topology, outages = _names(args)
    all_names = [args.gcs_name] + names
    if len(set(all_names)) != len(all_names):
        raise fail(prog, f"endpoint names must be unique; got {', '.join(all_names)}")
    if args.port_base and args.port_base > 65535 - VEHICLE_PORT_OFFSET - len(names):
        raise fail(
            prog, f"argument --port-base: {args.port_base} leaves no room for {len(names)} vehicle ports"
        )
    urls = {}
    for name, url in args.endpoint:
        if name not in all_names:
            raise fail(prog, f"argument --endpoint: {name}={url}: NAME must be one of {', '.join(all_names)}")
        urls[name] = url
    for i, name in enumerate(all_names):
        if name in urls:
            continue
        if args.transport == "udp":
            port = (
                0 if args.port_base == 0 else args.port_base + (0 if i == 0 else VEHICLE_PORT_OFFSET + i - 1)
            )
            urls[name] = f"udpin:{args.host}:{port}"
        else:
            urls[name] = f"pty:?link={args.link_dir.rstrip('/')}/{name}" if args.link_dir else "pty:"

    air_file = None
    if args.air_log:
        if args.ideal:
            raise fail(prog, "argument --air-log: --ideal has no air to log")
        try:
            air_file = open(args.air_log, "w", newline="")  # noqa: SIM115 (closed with the relay)
        except OSError as exc:
            raise fail(prog, f"argument --air-log: {exc.strerror}: {args.air_log}") from None
    transports: dict = {}
    try:
        for name in all_names:
            transports[name] = open_transport(urls[name])
    except TransportError as exc:
        for t in transports.values():
            t.close()
        if air_file is not None:
            air_file.close()
        raise fail(prog, f"endpoint {name}: {exc}") from None

    hub = None if (args.mesh or topology == "mesh") else args.gcs_name
    if args.ideal:
        model = IdealLink(all_names, hub=hub)
    else:
        model = RadioNetwork(all_names, radio, rng=np.random.default_rng(args.seed), hub=hub, outages=outages)
    if air_file is not None:
        model.channel.on_finish = AirLog(model.names, air_file)
    relay = Relay(
        transports,
        model,
        speedup=args.speedup,
        output_backpressure=args.ideal,
        warn=lambda line: print(f"{PROG}: {line}", file=sys.stderr, flush=True),
    )

    def emit(stats: dict, final: bool = False) -> None:
        if args.json:
            print(json.dumps({"final" if final else "stats": stats}, default=float))
        else:
            print(_format_stats(stats, final))
        sys.stdout.flush()

    def stop() -> None:
        relay.stop_requested = True

    try:
        with stop_on_signals(stop):  # before the endpoints are printed: a peer may signal at once
            print_endpoints(transports, args.json)
            if args.start_on_stdin:
                peers: dict = {}
                start = read_start_line(f"{PROG} run", peers)
                if start is None:
                    print(
                        f"{PROG}: stdin closed before the start line (the bench is gone): not relaying",
                        file=sys.stderr,
                        flush=True,
                    )
                    return 1
                for name, addr in peers.items():  # the bench's own processes: bound before any read
                    t = transports.get(name)
                    if t is None or not hasattr(t, "bind_to"):
                        raise fail(f"{PROG} run", f"start line: {name!r} is not a UDP endpoint")
                    t.bind_to(addr)
                relay.model_clock.anchor(0.0, start)  # the bench's epoch
                stop_on_stdin_eof(stop)  # the bench is gone: stop, do not relay on as an orphan
                relay.drain_until(start)  # the radios were off: what came before the start is dropped
            wall_s = (
                None if args.duration is None else args.duration / args.speedup
            )  # Relay.run: wall seconds
            relay.run(wall_s, args.stats, emit)
    finally:
        model.poll(relay.model_now_s())
        emit(dict(model.stats(), relay=relay.stats()), final=True)
        relay.close()
        if air_file is not None:
            air_file.close()
    return 0


#: subcommand -> (help, description, its arguments, its run); "run" is the default
COMMANDS = {
    "run": (
        "emulate the radio link between a ground station and vehicles, in real time (the default command)",
        "Emulate the MU-2-429 radio link (4800 bps half-duplex 2FSK, CSMA) between a ground station and"
        " vehicles, over UDP sockets or virtual serial ports (ptys), in real time. Prints one"
        " 'NAME ENDPOINT' line per endpoint, then relays until SIGINT/SIGTERM or --duration.",
        _run_arguments,
        run,
    ),
    "budget": (
        "the bandwidth and latency budget of the fleet's MAVLink traffic on the radio channel",
        "Bandwidth/latency budget of the fleet's MAVLink traffic on the radio channel: wire sizes,"
        " utilisation, largest guidance rate and fleet, latency per message, verdict. Inputs from"
        " --fleet's [link] table (keys documented in hil/fleet/) and/or options.",
        _budget_arguments,
        budget,
    ),
}


def build_parser() -> CliParser:
    ap = CliParser(
        prog=PROG,
        description="Emulate the MU-2-429 radio link (4800 bps half-duplex 2FSK, CSMA) between a ground"
        " station and vehicles, over UDP sockets or virtual serial ports (ptys), in real time"
        " (link-emu run, the default); or compute its link budget (link-emu budget).",
        epilog="Without a command, 'run' is meant: link-emu --transport pty = link-emu run --transport pty."
        " See link-emu run --help and link-emu budget --help. " + URL_HELP,
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=CliParser)
    for name, (text, description, arguments, _run) in COMMANDS.items():
        arguments(sub.add_parser(name, help=text, description=description, epilog=URL_HELP))
    return ap


def main(argv: list[str] | None = None) -> int:
    return run_subcommand(PROG, argv, tuple(COMMANDS), "run", build_parser, lambda name: COMMANDS[name][3])


def budget_main(argv: list[str]) -> int:
    """``link-emu budget ARGS`` (``tools/budget.py``)."""
    return main(["budget", *argv])


if __name__ == "__main__":
    sys.exit(main())
