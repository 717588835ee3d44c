"""Virtual serial port pairs for bench tests of real devices, with or without the radio.

Each pair is two ptys bridged in this process: what one side writes the other reads. With
``--radio`` the bytes cross the MU-2-429 model on the way (one independent radio link per
pair, RTS/CTS backpressure to the writer, latency and air rate as configured); without it
they cross instantly and losslessly.

    python tools/vserial.py                      # one ideal pair, prints "a0 /dev/pts/N" and "b0 ..."
    python tools/vserial.py --pairs 2 --radio --air-bps 9600 --link-dir /tmp/vs
    python tools/vserial.py --radio --json --stats 5

Prints ``NAME ENDPOINT`` lines (names a0, b0, a1, b1, ...) or one JSON object, flushes, and
runs until SIGINT/SIGTERM or ``--duration``, then prints final stats.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys

import numpy as np

from hil.cli.link_emu import UsageError, _radio_args, _radio_from_args
from link.ideal import IdealLink
from link.radio.network import RadioNetwork
from link.radio.params import RadioParams
from link.relay import Relay, print_endpoints
from link.transports import TransportError, open_transport


class PairedLinks:
    """Several independent two-ended links behind the one drive API the relay expects."""

    def __init__(self, links: dict[str, object]) -> None:
        self.links = links  # endpoint name -> its link model
        self._models = list(dict.fromkeys(links.values()))

    def receive(self, name: str, data: bytes, now_s: float) -> None:
        self.links[name].receive(name, data, now_s)

    def poll(self, now_s: float) -> list[tuple[str, bytes]]:
        return [item for m in self._models for item in m.poll(now_s)]

    def next_event_s(self) -> float:
        return min((m.next_event_s() for m in self._models), default=math.inf)

    def host_room(self, name: str) -> int:
        return self.links[name].host_room(name)

    def stats(self) -> dict:
        return {f"pair{i}": m.stats() for i, m in enumerate(self._models)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="vserial", description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", type=int, default=1, help="number of pty pairs (default 1)")
    p.add_argument("--radio", action="store_true", help="put the MU-2-429 radio model between the two sides")
    p.add_argument("--seed", type=int, default=0, help="random seed of the radio model (default 0)")
    p.add_argument("--speedup", type=float, default=1.0, help="model seconds per wall second (default 1)")
    p.add_argument("--link-dir", help="also make symlinks DIR/a0, DIR/b0, ...")
    p.add_argument("--json", action="store_true", help="print endpoints and stats as JSON lines")
    p.add_argument("--stats", type=float, default=0.0, metavar="SECONDS", help="print stats every SECONDS")
    p.add_argument("--duration", type=float, help="exit after this many wall seconds")
    _radio_args(p)
    args = p.parse_args(argv)
    transports = {}
    try:
        if not 1 <= args.pairs <= 64:
            raise UsageError(f"--pairs {args.pairs}: must be 1..64")
        radio = _radio_from_args(args, RadioParams())
        links = {}
        for i in range(args.pairs):
            a, b = f"a{i}", f"b{i}"
            model = (
                RadioNetwork([a, b], radio, rng=np.random.default_rng(args.seed + i), hub=None)
                if args.radio
                else IdealLink([a, b], hub=None)
            )
            for name in (a, b):
                url = f"pty:?link={args.link_dir.rstrip('/')}/{name}" if args.link_dir else "pty:"
                transports[name] = open_transport(url)
                links[name] = model
    except (UsageError, TransportError, ValueError) as exc:
        for t in transports.values():
            t.close()
        print(f"vserial: error: {exc}", file=sys.stderr)
        return 2
    model = PairedLinks(links)
    relay = Relay(transports, model, speedup=args.speedup, output_backpressure=not args.radio)
    print_endpoints(transports, args.json)

    def emit(stats: dict, final: bool = False) -> None:
        key = "final" if final else "stats"
        print(
            json.dumps({key: stats}, default=float)
            if args.json
            else f"{key} {json.dumps(stats, default=float)}"
        )
        sys.stdout.flush()

    def stop(signum, frame):
        relay.stop_requested = True

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, stop)
    try:
        relay.run(args.duration, args.stats, emit)
    finally:
        model.poll(relay.model_now_s())
        emit(model.stats(), final=True)
        relay.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
