"""``gcs``: the ground station's command line.

    gcs [--fleet FILE] --lockstep [--out DIR]   fly the fleet file in the lockstep simulation
    gcs [--fleet FILE] [--connect NAME=URL ...] [--listen URL] [--speedup K] [--duration S]
        [--out DIR]                             the real-time ground station over MAVLink

Without ``--fleet`` it flies the embedded default, the paper scenario
(``hil/fleets/paper-ideal.toml``, also ``examples/paper-ideal.toml``). A bad fleet file or
argument prints one line naming the file, key and problem, and exits with code 2 before
anything starts. The real-time station (``gcs/realtime_station.py``) prints ``NAME ENDPOINT`` per
vehicle, then one status line per vehicle per second; SIGINT/SIGTERM or ``--duration`` stop it
cleanly (exit 0) after writing ``summary.json`` and ``telemetry.tlog`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_CHECKS_FAILED = 1


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"gcs: {message} (see gcs --help)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="gcs",
        description=(
            "Ground station for fixed-wing formation flight with bifurcating potential fields "
            "(AIAA 2010, Eqs. 1-8). Evaluates the steering and repulsive potentials for every "
            "vehicle and sends it attitude guidance (U, phi, theta, psi)."
        ),
        epilog="Example: gcs --fleet examples/paper-ideal.toml --lockstep --out out/paper",
    )
    ap.add_argument("--fleet", metavar="FILE", help="fleet file (TOML); default: the embedded paper scenario")
    ap.add_argument(
        "--lockstep",
        action="store_true",
        help="run the deterministic lockstep simulation (virtual clock, emulated vehicles in-process)",
    )
    ap.add_argument("--out", metavar="DIR", help="output folder (default: out/<fleet name>)")
    ap.add_argument("--no-figures", action="store_true", help="skip the PNG figures (faster)")
    ap.add_argument("--json", action="store_true", help="print summary.json to stdout instead of the table")
    ap.add_argument(
        "--check",
        action="store_true",
        help=f"exit with code {EXIT_CHECKS_FAILED} if any of the scenario's checks fails",
    )
    ap.add_argument("--quiet", "-q", action="store_true", help="print only errors")
    rt = ap.add_argument_group("real time (without --lockstep)")
    rt.add_argument("--connect", action="append", default=[], metavar="NAME=URL",
                    help="transport URL of vehicle NAME (udpout:HOST:PORT, udpin:HOST:PORT, "
                         "serial:DEVICE[?baud=N], pty:), over its [[vehicle]] connect (repeatable)")
    rt.add_argument("--listen", metavar="URL",
                    help="one transport shared by every vehicle without its own URL, told apart by "
                         "sysid, e.g. udpin:127.0.0.1:14550 (PORT 0: any; the endpoint is printed)")
    rt.add_argument("--speedup", type=float, default=1.0, metavar="K",
                    help="station seconds per wall second, to match firmware-model --speedup K (default 1)")
    rt.add_argument("--duration", type=float, default=None, metavar="S",
                    help="stop after S station (simulated) seconds (default: run until SIGINT/SIGTERM)")
    return ap


def _print_table(summary: dict, out_dir: Path, warnings: list[str], written: list[Path]) -> None:
    print(f"fleet {summary['fleet']} ({summary['source']}): {len(summary['vehicles'])} vehicles")
    for w in warnings:
        print(f"preflight warning: {w}")
    print(f"{'phase':>5} {'rho_d':>6} {'start':>6} {'end':>6} {'max|err| at end':>16} {'max dist centre':>16} {'settle':>7}")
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
    for c in summary["checks"]:
        print(f"  [{'PASS' if c['pass'] else 'FAIL'}] {c['name']}: {c['value']:.3f}")
    print(f"wrote {out_dir}/ ({', '.join(p.name for p in written)})")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from hil.fleet_file import FleetError, load_fleet

    try:
        config = load_fleet(args.fleet)
    except FleetError as exc:
        print(f"gcs: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.lockstep:
        return _realtime(args, config)
    if args.connect or args.listen or args.duration is not None or args.speedup != 1.0:
        print("gcs: --connect, --listen, --speedup and --duration apply only without --lockstep", file=sys.stderr)
        return EXIT_BAD_INPUT
    out_dir = Path(args.out) if args.out else Path("out") / config.name
    if out_dir.exists() and not out_dir.is_dir():
        print(f"gcs: --out {out_dir}: exists and is not a folder", file=sys.stderr)
        return EXIT_BAD_INPUT

    from hil.lockstep.simulation import run_lockstep
    from gcs.preflight import forecast
    from hil.summary import write_outputs

    warnings = [w for f in forecast(config) for w in f.warnings]
    if not args.quiet and not args.json:
        for w in warnings:
            print(f"preflight warning: {w}", file=sys.stderr)
    result = run_lockstep(config)
    result.summary["preflight_warnings"] = warnings
    written = write_outputs(result, out_dir, figures=not args.no_figures)
    if args.json:
        print(json.dumps(result.summary, indent=2))
    elif not args.quiet:
        _print_table(result.summary, out_dir, [], written)
    if args.check and not all(c["pass"] for c in result.summary["checks"]):
        return EXIT_CHECKS_FAILED
    return 0


def _realtime(args, config) -> int:
    """The real-time ground station (``gcs/realtime_station.py``); 2 on bad input, else 0."""
    import signal

    from hil.fleet_file import FleetError
    from gcs.ground_endpoint import link_settings
    from gcs.realtime_station import (
        RealtimeError,
        RealtimeParams,
        RealtimeStation,
        open_ports,
        resolve_urls,
    )
    from link.transports import TransportError

    out_dir = Path(args.out) if args.out else Path("out") / config.name
    try:
        if out_dir.exists() and not out_dir.is_dir():
            raise RealtimeError(f"--out {out_dir}: exists and is not a folder")
        connect = {}
        for item in args.connect:
            name, sep, url = item.partition("=")
            if not sep or not name or not url:
                raise RealtimeError(f"argument --connect: expected NAME=URL; got {item!r}")
            connect[name] = url
        params = RealtimeParams(speedup=args.speedup, duration_s=args.duration,
                                status_every_s=0.0 if args.quiet else 1.0)
        link_settings(config)  # a bad [link] table is a bad fleet file
        urls = resolve_urls(config, connect, args.listen)
        ports = open_ports(config, urls)
    except (RealtimeError, FleetError) as exc:
        print(f"gcs: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except TransportError as exc:
        print(f"gcs: argument --connect/--listen: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    station = None
    stop_requested = []

    def _stop(signum, frame):
        stop_requested.append(signum)
        if station is not None:
            station.stop()

    old = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        station = RealtimeStation(config, ports, params, out_dir, stream=sys.stdout)
        if stop_requested:
            station.stop()
        summary = station.run()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if station is not None:
            station.close()
        else:
            for p in ports:
                p.transport.close()
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    elif not args.quiet:
        g = summary["guidance"]
        print(f"gcs: stopped at {summary['station_s']:.1f} s; {g['updates']} guidance updates"
              + (f" at {g['achieved_rate_hz']:.2f} Hz" if g["achieved_rate_hz"] else "")
              + f"; wrote {out_dir}/ (summary.json, telemetry.tlog)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
