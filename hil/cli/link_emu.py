"""``link-emu``: the MU-2-429 radio between real endpoints, in real time; and the link budget.

Owns argument parsing, building the endpoints and the model, printing endpoints and stats,
and signal handling. The relay loop is ``link/relay.py``; the model ``link/radio/``.

Run mode (default)::

    link-emu [--transport udp|pty] [--vehicles N | --names A,B,C | --fleet FILE] [options]

makes one endpoint for the ground station (``gcs``) and one per vehicle, prints them one per
line as ``NAME ENDPOINT`` (or one JSON object with ``--json``), flushes stdout, and relays
until SIGINT/SIGTERM or ``--duration``, then prints the final stats.

* UDP: each endpoint is a UDP server socket (``udpin``); the program attaches with
  ``udpout:HOST:PORT`` (MAVProxy ``--master=udpout:127.0.0.1:14550``, pymavlink
  ``mavlink_connection("udpout:127.0.0.1:14550")``). Ports: gcs = ``--port-base`` (14550),
  vehicle i (0-based) = port-base + 11 + i (A = 14561, B = 14562, ...); ``--port-base 0``
  makes every port ephemeral.
* pty: each endpoint is a virtual serial port (``/dev/pts/N``, optionally symlinked as
  ``--link-dir/NAME``); open it as a serial device at any baud rate.

Budget mode::

    link-emu budget [--fleet FILE] [--vehicles N] [--rate HZ] [--mavlink 1|2] [--signing] ...

Exit codes: 0 on success, 2 on a bad argument or fleet file (one line on stderr).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys

import numpy as np

from hil.link_table import FleetLinkError, load_link_config
from link.radio.params import PRESETS, RadioParams, params_from_mapping

DEFAULT_NAMES = "ABCDEFGHIJKLMNOPQRSTUVWXYZ"
GCS_NAME = "gcs"
VEHICLE_PORT_OFFSET = 11  # A = base + 11: 14561 with the MAVLink default 14550


class UsageError(ValueError):
    pass


def _radio_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("radio parameters (defaults: the MU-2-429, see link/radio/params.py)")
    g.add_argument("--preset", choices=sorted(PRESETS), help="start from a radio preset: mu2 (4800 bps, default),"
                   " sik (64 kbps, 57600 baud), 9600 (a 9600 bps modem)")
    g.add_argument("--air-bps", type=float, help="air data rate, bit/s (MU-2: 4800)")
    g.add_argument("--uart-baud", type=int, help="host UART baud rate (MU-2 default 19200)")
    g.add_argument("--ber", type=float, help="bit-error rate applied to every packet (default 0)")
    g.add_argument("--fec", action="store_true", default=None, help="enable RS(255,247) FEC (MU-2-R option)")
    g.add_argument("--channel", type=int, help="radio channel 0..39 (429.25 + 0.0125 k MHz); all radios share it")
    g.add_argument("--no-rtscts", action="store_true", help="host ignores CTS: a full modem buffer drops bytes")
    g.add_argument("--flush-gap-ms", type=float, help="send buffered frames after this UART silence (default 5)")
    g.add_argument("--link-budget", action="store_true", default=None,
                   help="add distance-based bit errors (10 mW, free space; radios at --param nominal_range_m)")
    g.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="set any RadioParams field, e.g. --param carrier_sense_s=0.01 (repeatable)")


def _radio_from_args(args, base: RadioParams) -> RadioParams:
    if args.preset:
        base = params_from_mapping(PRESETS[args.preset], base)
    values: dict = {}
    for opt, key in (("air_bps", "air_bps"), ("uart_baud", "uart_baud"), ("ber", "ber"),
                     ("fec", "fec"), ("channel", "channel"), ("link_budget", "link_budget")):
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
            raise UsageError(f"--param {item!r}: expected KEY=VALUE")
        values[key.strip()] = value.strip()
    return params_from_mapping(values, base, "command line")


def _run_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="link-emu",
        description="Emulate the MU-2-429 radio link (4800 bps half-duplex 2FSK, CSMA) between a ground"
                    " station and vehicles, over UDP sockets or virtual serial ports (ptys), in real time."
                    " Prints one 'NAME ENDPOINT' line per endpoint, then relays until SIGINT/SIGTERM."
                    " See also: link-emu budget --help.",
    )
    p.add_argument("--transport", choices=("udp", "pty"), default="udp",
                   help="endpoint kind: udp (UDP server sockets; attach with udpout:HOST:PORT) or pty"
                        " (virtual serial ports) (default udp)")
    who = p.add_argument_group("fleet")
    who.add_argument("--vehicles", type=int, help="number of vehicles, named A, B, C, ... (default 3)")
    who.add_argument("--names", help="comma-separated vehicle names, e.g. A,B,C")
    who.add_argument("--fleet", help="fleet TOML file: vehicle names from [[vehicle]] name, radio parameters"
                                     " from the optional [link] table (command-line options override it)")
    who.add_argument("--gcs-name", default=GCS_NAME, help="name of the ground endpoint (default gcs)")
    where = p.add_argument_group("endpoints")
    where.add_argument("--host", default="127.0.0.1", help="UDP bind address (default 127.0.0.1)")
    where.add_argument("--port-base", type=int, default=14550,
                       help="UDP port of gcs; vehicle i gets port-base+11+i; 0 = all ephemeral (default 14550)")
    where.add_argument("--link-dir", help="pty mode: also make symlinks DIR/NAME to each pty")
    where.add_argument("--endpoint", action="append", default=[], metavar="NAME=URL",
                       help="attach NAME to any transport URL instead (udpout:H:P, udpin:H:P,"
                            " serial:/dev/ttyUSB0?baud=19200, pty:), e.g. a real radio or device (repeatable)")
    model = p.add_argument_group("link model")
    model.add_argument("--ideal", action="store_true", help="no radio: relay bytes instantly and losslessly")
    model.add_argument("--mesh", action="store_true",
                       help="every radio delivers everything it hears (default: star, vehicles hear only gcs)")
    model.add_argument("--seed", type=int, default=0, help="random seed for backoff and bit errors (default 0)")
    model.add_argument("--speedup", type=float, default=1.0,
                       help="model seconds per wall second, e.g. 10 runs the radio 10x fast (default 1)")
    _radio_args(p)
    out = p.add_argument_group("output")
    out.add_argument("--json", action="store_true", help="print endpoints and stats as JSON lines")
    out.add_argument("--stats", type=float, default=0.0, metavar="SECONDS",
                     help="also print stats every SECONDS of wall time (final stats are always printed)")
    out.add_argument("--duration", type=float, help="exit after this many wall seconds (default: run until signalled)")
    return p


def _budget_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="link-emu budget",
        description="Bandwidth/latency budget of the fleet's MAVLink traffic on the radio channel: wire sizes,"
                    " utilisation, largest guidance rate and fleet, latency per message, verdict."
                    " Inputs from --fleet's [link] table (keys documented in hil/link_table.py) and/or options.",
    )
    p.add_argument("--fleet", help="fleet TOML file ([[vehicle]] count, [link] table)")
    p.add_argument("--vehicles", type=int, help="number of vehicles (default: the fleet's, else 3)")
    p.add_argument("--rate", type=float, help="guidance rate, Hz (default: [link] guidance_rate_hz, else 1.0)")
    p.add_argument("--mavlink", type=int, choices=(1, 2), help="MAVLink version (default 2)")
    p.add_argument("--signing", action="store_true", default=None, help="MAVLink 2 signing (+13 B per frame)")
    p.add_argument("--extensions", action="store_true", default=None,
                   help="count MAVLink 2 extension fields (e.g. SET_ATTITUDE_TARGET.thrust_body)")
    p.add_argument("--uplink", help="ground->each vehicle messages, NAME=RATE[,NAME=RATE]; RATE in Hz or 'guidance'"
                                    " (default SET_ATTITUDE_TARGET=guidance)")
    p.add_argument("--downlink", help="each vehicle->ground messages (default GLOBAL_POSITION_INT=guidance,HEARTBEAT=1)")
    p.add_argument("--ground", help="the ground station's own messages (default HEARTBEAT=1)")
    p.add_argument("--max-utilisation", type=float, help="design limit for the verdict (default 0.8)")
    p.add_argument("--simulate", type=float, default=0.0, metavar="SECONDS",
                   help="also run the emulator on a virtual clock for SECONDS and report measured figures")
    p.add_argument("--seed", type=int, default=0, help="seed for --simulate (default 0)")
    p.add_argument("--phases", choices=("random", "staggered", "aligned"), default="random",
                   help="--simulate: vehicle send times: random (free-running clocks, default), staggered"
                        " (vehicle i at i/(n+1) of the period) or aligned (all at once, 1 ms scatter: GPS-aligned fixes)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    _radio_args(p)
    return p


def _parse_streams(text: str, opt: str) -> dict:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, rate = item.partition("=")
        if not sep:
            raise UsageError(f"{opt} {item!r}: expected NAME=RATE")
        rate = rate.strip()
        if rate != "guidance":
            try:
                rate = float(rate)
            except ValueError:
                raise UsageError(f"{opt} {item!r}: RATE must be a number (Hz) or 'guidance'") from None
        out[name.strip().upper()] = rate
    return out


def budget_main(argv: list[str]) -> int:
    from link import budget as bud

    args = _budget_parser().parse_args(argv)
    try:
        table: dict = {}
        n = 3
        radio = RadioParams()
        if args.fleet:
            cfg = load_link_config(args.fleet)
            radio, table = cfg.radio, dict(cfg.budget)
            n = len(cfg.vehicle_names) or n
        radio = _radio_from_args(args, radio)
        if args.vehicles is not None:
            n = args.vehicles
        for opt, key in (("rate", "guidance_rate_hz"), ("mavlink", "mavlink_version"), ("signing", "signing"),
                         ("extensions", "mavlink_extensions"), ("max_utilisation", "max_utilisation")):
            if getattr(args, opt) is not None:
                table[key] = getattr(args, opt)
        for opt in ("uplink", "downlink", "ground"):
            if getattr(args, opt) is not None:
                table[opt] = _parse_streams(getattr(args, opt), f"--{opt}")
        config = bud.BudgetConfig.from_table(table, radio, n, f"{args.fleet}: [link]" if args.fleet else "budget:")
        report = bud.compute(config)
        if args.simulate > 0:
            report.simulation = bud.simulate(config, args.simulate, args.seed, args.phases)
    except (FleetLinkError, UsageError, bud.BudgetError, ValueError) as exc:
        print(f"link-emu budget: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report.to_dict(), default=float))
    else:
        print(bud.format_report(report))
    return 0


def _format_stats(stats: dict, final: bool) -> str:
    head = "final" if final else "stats"
    if stats.get("ideal"):
        parts = [f"{n}: in={r['bytes_offered']} out={r['bytes_delivered']}" for n, r in stats["radios"].items()]
        return f"{head} t={stats['time_s']:.1f}s ideal | " + " | ".join(parts)
    ch = stats["channel"]
    parts = []
    for name, r in stats["radios"].items():
        drops = {k: v for k, v in r["drops"].items() if v}
        parts.append(f"{name}: offered={r['bytes_offered']} sent={r['bytes_sent']} delivered={r['bytes_delivered']}"
                     f" air={r['air_utilisation'] * 100:.1f}% queue={r['queue_bytes']}(max {r['queue_max_bytes']})"
                     f" drops={drops or 0}")
    if "relay" in stats:
        r = stats["relay"]
        parts.append(f"relay: turns={r['turns']} max_lag={r['max_lag_s'] * 1e3:.1f}ms late={r['late_events']}")
    return (f"{head} t={stats['time_s']:.1f}s channel={ch['utilisation'] * 100:.1f}%"
            f" packets={ch['transmissions']} collided={ch['collided_transmissions']} | " + " | ".join(parts))


def run_main(argv: list[str]) -> int:
    from link.ideal import IdealLink
    from link.radio.network import RadioNetwork
    from link.relay import Relay, print_endpoints
    from link.transports import TransportError, open_transport

    args = _run_parser().parse_args(argv)
    transports: dict = {}
    try:
        radio = RadioParams()
        names: list[str] = []
        connect: dict[str, str] = {}
        topology = "star"
        if args.fleet:
            cfg = load_link_config(args.fleet)
            # [[vehicle]] connect URLs are the ground station's business, not link-emu's
            radio, names, topology = cfg.radio, cfg.vehicle_names, cfg.topology
        radio = _radio_from_args(args, radio)
        if args.names:
            names = [n.strip() for n in args.names.split(",") if n.strip()]
        elif args.vehicles is not None:
            if not 1 <= args.vehicles <= 200:
                raise UsageError(f"--vehicles {args.vehicles}: must be 1..200")
            names = [DEFAULT_NAMES[i] if i < 26 else f"V{i + 1}" for i in range(args.vehicles)]
        elif not names:
            names = list(DEFAULT_NAMES[:3])
        all_names = [args.gcs_name] + names
        if len(set(all_names)) != len(all_names):
            raise UsageError(f"endpoint names must be unique, got {all_names}")
        if not args.speedup > 0:
            raise UsageError(f"--speedup {args.speedup}: must be > 0")
        if not 0 <= args.port_base <= 65535 - VEHICLE_PORT_OFFSET - len(names):
            raise UsageError(f"--port-base {args.port_base}: out of range")
        for item in args.endpoint:
            name, sep, url = item.partition("=")
            if not sep or name not in all_names:
                raise UsageError(f"--endpoint {item!r}: expected NAME=URL with NAME one of {', '.join(all_names)}")
            connect[name] = url
        for i, name in enumerate(all_names):
            if name in connect:
                url = connect[name]
            elif args.transport == "udp":
                port = 0 if args.port_base == 0 else args.port_base + (0 if i == 0 else VEHICLE_PORT_OFFSET + i - 1)
                url = f"udpin:{args.host}:{port}"
            else:
                url = f"pty:?link={args.link_dir.rstrip('/')}/{name}" if args.link_dir else "pty:"
            transports[name] = open_transport(url)
    except (FleetLinkError, UsageError, TransportError, ValueError) as exc:
        for t in transports.values():
            t.close()
        print(f"link-emu: error: {exc}", file=sys.stderr)
        return 2

    hub = None if (args.mesh or topology == "mesh") else args.gcs_name
    if args.ideal:
        model = IdealLink(all_names, hub=hub)
    else:
        model = RadioNetwork(all_names, radio, rng=np.random.default_rng(args.seed), hub=hub)
    relay = Relay(transports, model, speedup=args.speedup, output_backpressure=args.ideal)

    print_endpoints(transports, args.json)

    def emit(stats: dict, final: bool = False) -> None:
        if args.json:
            print(json.dumps({"final" if final else "stats": stats}, default=float))
        else:
            print(_format_stats(stats, final))
        sys.stdout.flush()

    def stop(signum, frame):
        relay.stop_requested = True

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        relay.run(args.duration, args.stats, emit)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        model.poll(relay.model_now_s())
        emit(dict(model.stats(), relay=relay.stats()), final=True)
        relay.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "budget":
        return budget_main(argv[1:])
    if argv and argv[0] == "run":
        argv = argv[1:]
    return run_main(argv)


if __name__ == "__main__":
    sys.exit(main())
