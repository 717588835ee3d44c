"""``gcs replay``: a finished run folder played through the live view's page (``hil/replay.py``).

    gcs replay RUN_DIR --web [HOST:]PORT [--speed X] [--paused] [--once] [--fleet FILE]

Serves the live view's page (``gcs/web``) on ``--web``, loopback unless a host is given, and
plays the run's guidance updates through it at ``--speed`` run seconds per wall second. The page
shows a time slider (seek), play/pause and the speed. It prints ``web URL`` and one line about
the run, then plays to the end and holds the last update until SIGINT or SIGTERM (exit 130, as
the live station), or, with ``--once``, exits 0 there. A missing folder, a folder without
``telemetry.tlog`` or ``summary.json``, a fleet file that is not there, or a port in use is one
line on stderr and exit 2 (``hil/exit_codes.py``), before anything is served.
"""

from __future__ import annotations

import queue
import sys
import time

from hil.cli.common import CliParser, fail, number, stop_on_signals, web_address
from hil.exit_codes import ExitCode

PROG = "gcs replay"


def add_replay_arguments(ap: CliParser) -> None:
    from hil.replay import SPEED_RANGE

    ap.add_argument(
        "run_dir", metavar="RUN_DIR", help="a finished run's --out folder (summary.json, telemetry.tlog)"
    )
    ap.add_argument(
        "--web",
        type=web_address,
        required=True,
        metavar="[HOST:]PORT",
        help="serve the page on HOST:PORT, loopback unless HOST is given (PORT 0: any; the "
        "address is printed); docs/guide/web-view.md",
    )
    ap.add_argument(
        "--speed",
        type=number(ge=SPEED_RANGE[0], le=SPEED_RANGE[1]),
        default=1.0,
        metavar="X",
        help="run seconds per wall second (default 1; the page can change it)",
    )
    ap.add_argument("--paused", action="store_true", help="start paused at the run's start")
    ap.add_argument(
        "--once", action="store_true", help="exit 0 at the run's end (default: hold it until SIGINT)"
    )
    ap.add_argument(
        "--fleet",
        metavar="FILE",
        help="the run's fleet file, over the one summary.json names (when that one has moved)",
    )
    ap.add_argument("--quiet", "-q", action="store_true", help="print only errors")


def replay_main(args) -> int:
    from gcs.web import WebError, WebFeed, parse_address
    from hil.replay import Replay, ReplayError, hello_of, load_run

    host, port = parse_address(args.web)
    try:
        run = load_run(args.run_dir, args.fleet)
    except ReplayError as exc:
        raise fail(PROG, str(exc)) from None
    controls: queue.SimpleQueue = queue.SimpleQueue()
    replay = Replay(run, speed=args.speed, wall0=time.monotonic(), paused=args.paused)
    try:
        feed = WebFeed(host, port, hello_of(run, args.speed), on_control=controls.put).start()
    except WebError as exc:
        raise fail(PROG, str(exc)) from None
    if not args.quiet:
        print(f"web {feed.url}", flush=True)
        print(
            f"replay {run.path}: {run.summary.get('fleet')} ({run.summary.get('runner')}, "
            f"{len(run.station.vehicles)} vehicles), {run.start_s:.2f}..{run.end_s:.2f} s, "
            f"{len(run)} updates from the {run.source_kind}, at x{args.speed:g}",
            flush=True,
        )
    stopped = []

    def stop() -> None:
        stopped.append(True)
        controls.put(None)  # wakes the loop

    try:
        with stop_on_signals(stop):
            while not stopped:
                now = time.monotonic()
                for msg in replay.poll(now, time.time()):
                    feed.publish(msg)
                if args.once and replay.finished:
                    break
                wait = min(max(replay.next_wake(time.monotonic()) - time.monotonic(), 0.0), 0.5)
                try:
                    item = controls.get(timeout=wait) if wait > 0 else controls.get_nowait()
                except queue.Empty:
                    continue
                while item is not None:
                    replay.control(item, time.monotonic())
                    try:
                        item = controls.get_nowait()
                    except queue.Empty:
                        break
    finally:
        feed.close()
    if stopped:
        if not args.quiet:
            print(
                f"gcs replay: stopped at {replay.time_s(time.monotonic()):.2f} s", file=sys.stderr, flush=True
            )
        return ExitCode.INTERRUPTED
    return ExitCode.OK
