"""Soak: >= 1 000 000 random and mutated inputs into each place input reaches.

The four targets and their bars are ``tests/support/fuzz_targets.py``'s (test scaffolding, run
from this repository: the fleet target's corpus is its ``examples/``): the vehicle endpoint, the
station endpoint, the link emulator's radio network and the fleet loader. Each runs in its own
process (``--jobs`` at a time), fed one input at a time; every ``--serve-every`` inputs the
target is given valid traffic and must serve it (a mode ACKed, a setpoint applied, a fix sent;
the ground's reports handled and setpoints out; frames across the radio intact; a valid fleet
file loading unchanged).

Engines:

- ``atheris`` (default when it imports): libFuzzer's coverage-guided mutation of a seed corpus
  of valid inputs, with this project's modules instrumented. Half the inputs (first byte odd)
  are turned into a frame of a handled message with those payload bytes and a correct CRC
  (``tests.support.fuzz_targets.frame_with_crc``), since no mutator guesses a CRC; the fleet target takes
  the bytes as the file. libFuzzer's ``-timeout`` catches a hang.
- ``random``: ``tests.support.fuzz_targets.Mutator`` (a third random bytes, the rest mutated valid
  inputs, half of those structure-aware with random field values and a correct CRC), seeded.
  A SIGALRM per input (``--timeout-s``) catches a hang.

The bar, per target: no exception escapes (a ``FleetError`` is the loader's answer), no input
takes longer than ``--timeout-s``, every serve round passes, and memory stays bounded: RSS is
sampled every 10 % of the run and printed (start, after 10 %, end, peak); ``--rss-growth-mib``
is the allowed growth after the first 10 % (default 50 MiB). Printed per target: inputs,
inputs per second, serve rounds, the slowest input, RSS. Exit code 0 when every target kept
its bar, 1 otherwise (the failing input is saved to ``--crash-dir``).

The fleet target writes each input to a file in a ``tempfile`` directory: ``TMPDIR=/dev/shm``
keeps them in memory (about four times the inputs per second of a disk ``/tmp``).

Usage::

    .venv/bin/python tools/fuzz_soak.py                         # all four, 1 000 000 each
    .venv/bin/python tools/fuzz_soak.py --targets vehicle --frames 20000 --engine random
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGET_NAMES = ("vehicle", "station", "radio", "fleet")


def rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class Hang(Exception):
    pass


def _on_alarm(signum, frame):  # noqa: ARG001
    raise Hang()


class Soak:
    """One target's run (in a child process): feed, serve, measure."""

    def __init__(
        self, name: str, frames: int, seed: int, serve_every: int, timeout_s: float, crash_dir: Path
    ) -> None:
        import numpy as np

        from tests.support.fuzz_targets import ServiceLost, make_target, mutator_for

        self.np = np
        self.ServiceLost = ServiceLost
        self.name, self.frames, self.serve_every = name, frames, serve_every
        self.timeout_s, self.crash_dir = timeout_s, crash_dir
        self.rng = np.random.default_rng(seed)
        self.target = make_target(name, np.random.default_rng(seed + 1), ROOT)
        self.mutator = mutator_for(self.target, np.random.default_rng(seed + 2))
        self.inputs = 0
        self.slowest_s = 0.0
        self.rss = {"start": rss_mib()}
        self.t0 = time.perf_counter()

    def crash(self, data: bytes, why: str) -> dict:
        self.crash_dir.mkdir(parents=True, exist_ok=True)
        path = self.crash_dir / f"{self.name}-{self.inputs}.bin"
        path.write_bytes(data)
        return self.result(ok=False, failure=f"{why} (input saved to {path})")

    def one(self, data: bytes) -> dict | None:
        """Feed one input (and serve when due); a dict when the bar broke."""
        self.inputs += 1
        start = time.perf_counter()
        try:
            self.target.feed(data)
            if self.inputs % self.serve_every == 0:
                self.target.serve()
        except self.ServiceLost as exc:
            return self.crash(data, f"service lost after input {self.inputs}: {exc}")
        except Hang:
            return self.crash(data, f"hang: input {self.inputs} took more than {self.timeout_s} s")
        except Exception as exc:  # noqa: BLE001 - the bar: nothing escapes
            return self.crash(
                data,
                f"crash on input {self.inputs}: {type(exc).__name__}: {exc}\n"
                + traceback.format_exc(limit=8),
            )
        self.slowest_s = max(self.slowest_s, time.perf_counter() - start)
        if self.inputs % max(1, self.frames // 10) == 0:
            self.rss.setdefault("after_10pct", rss_mib())
            self.rss["peak"] = max(self.rss.get("peak", 0.0), rss_mib())
            print(
                f"{self.name}: {self.inputs} inputs, {self.inputs / (time.perf_counter() - self.t0):.0f}/s, "
                f"RSS {rss_mib():.0f} MiB",
                file=sys.stderr,
                flush=True,
            )
        return None

    def result(self, ok: bool = True, failure: str | None = None) -> dict:
        wall = time.perf_counter() - self.t0
        self.rss["end"] = rss_mib()
        self.rss["peak"] = max(self.rss.get("peak", 0.0), self.rss["end"])
        return {
            "target": self.name,
            "ok": ok,
            "failure": failure,
            "inputs": self.inputs,
            "wall_s": round(wall, 1),
            "inputs_per_s": round(self.inputs / wall) if wall > 0 else None,
            "slowest_input_ms": round(self.slowest_s * 1e3, 2),
            "rss_mib": {k: round(v, 1) for k, v in self.rss.items()},
            "stats": self.target.stats(),
        }

    def bounded(self, res: dict, growth_mib: float) -> dict:
        r = res["rss_mib"]
        grew = r["end"] - r.get("after_10pct", r["start"])
        res["rss_growth_after_10pct_mib"] = round(grew, 1)
        if res["ok"] and grew > growth_mib:
            res["ok"], res["failure"] = (
                False,
                f"memory: RSS grew {grew:.0f} MiB after the first 10 % (> {growth_mib:g})",
            )
        return res


def run_random(soak: Soak) -> dict:
    signal.signal(signal.SIGALRM, _on_alarm)
    for _ in range(soak.frames):
        data = soak.mutator.next()
        signal.setitimer(signal.ITIMER_REAL, soak.timeout_s)
        broke = soak.one(data)
        signal.setitimer(signal.ITIMER_REAL, 0)
        if broke is not None:
            return broke
    return soak.result()


def run_atheris(soak_args: dict) -> None:
    """libFuzzer drives; the result is printed from inside the callback (libFuzzer exits the
    process with C exit(), which skips Python's atexit)."""
    import atheris

    # numba kernels must not be instrumented (numba cannot type atheris' probes): import the
    # modules that hold them first, then instrument what the inputs reach
    import firmware_model.vehicle  # noqa: F401
    import gcs.guidance  # noqa: F401
    import gcs.predictor  # noqa: F401
    import link.signing
    import link.wire

    with atheris.instrument_imports(include=["link", "firmware_model", "gcs", "hil", "tests.support"]):
        import firmware_model.firmware.endpoint  # noqa: F401
        import gcs.ground_endpoint  # noqa: F401
        import hil.fleet  # noqa: F401
        import link.radio.network  # noqa: F401
        import tests.support.fuzz_targets as ft  # instrumented with what it imports
    for cls in (link.wire.FrameParser, link.wire.WireCodec, link.signing.Verifier):  # imported before
        for attr, fn in list(vars(cls).items()):
            if callable(fn) and hasattr(fn, "__code__"):
                setattr(cls, attr, atheris.instrument_func(fn))
    soak = Soak(**soak_args)
    corpus_dir = Path(soak_args["crash_dir"]) / f"corpus-{soak.name}"
    corpus_dir.mkdir(parents=True, exist_ok=True)
    for k, item in enumerate(soak.target.corpus()):
        (corpus_dir / f"seed{k}").write_bytes(item)
    is_frames = soak.name != "fleet"
    msgids = ft.FUZZ_MSGIDS

    def test_one(data: bytes) -> None:
        if is_frames and len(data) >= 3 and data[0] & 1:  # payload bytes in a frame with a valid CRC
            data = ft.frame_with_crc(
                msgids[data[1] % len(msgids)],
                data[3:],
                sysid=data[2] % 4 or 255,
                compid=1 if data[2] < 128 else 190,
            )
        broke = soak.one(data)
        if broke is not None or soak.inputs >= soak.frames:
            res = broke or soak.result()
            print(json.dumps(res), flush=True)
            getattr(soak.target, "close", lambda: None)()  # os._exit skips the finalizers
            os._exit(0 if res["ok"] else 1)

    max_len = 20000 if not is_frames else 600
    atheris.Setup(
        [
            sys.argv[0],
            f"-runs={soak.frames + 1000}",
            f"-timeout={int(max(1, soak.timeout_s))}",
            f"-max_len={max_len}",
            f"-seed={soak_args['seed'] + 1}",
            "-rss_limit_mb=4096",
            "-print_final_stats=0",
            f"-artifact_prefix={soak_args['crash_dir']}/",
            str(corpus_dir),
        ],
        test_one,
    )
    atheris.Fuzz()


def child(args) -> int:
    soak_args = dict(
        name=args.child,
        frames=args.frames,
        seed=args.seed,
        serve_every=args.serve_every,
        timeout_s=args.timeout_s,
        crash_dir=Path(args.crash_dir),
    )
    if args.engine == "atheris":
        run_atheris(soak_args)
        return 1  # not reached: the callback exits
    soak = Soak(**soak_args)
    try:
        res = soak.bounded(run_random(soak), args.rss_growth_mib)
    finally:
        getattr(soak.target, "close", lambda: None)()
    res["engine"] = "random"
    print(json.dumps(res), flush=True)
    return 0 if res["ok"] else 1


def engine_of(choice: str) -> str:
    if choice != "auto":
        return choice
    try:
        import atheris  # noqa: F401
    except ImportError:
        return "random"
    return "atheris"


def parent(args) -> int:
    engine = engine_of(args.engine)
    pending = list(args.targets)
    running: list[tuple[str, subprocess.Popen]] = []
    results = []
    t0 = time.perf_counter()
    while pending or running:
        while pending and len(running) < args.jobs:
            name = pending.pop(0)
            argv = [
                sys.executable,
                __file__,
                "--child",
                name,
                "--frames",
                str(args.frames),
                "--seed",
                str(args.seed),
                "--serve-every",
                str(args.serve_every),
                "--timeout-s",
                str(args.timeout_s),
                "--engine",
                engine,
                "--crash-dir",
                args.crash_dir,
                "--rss-growth-mib",
                str(args.rss_growth_mib),
            ]
            env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONHASHSEED="0")
            running.append(
                (name, subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT))
            )
        name, proc = running.pop(0)
        out, _ = proc.communicate()
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        if lines:
            res = json.loads(lines[-1])
            res.setdefault("engine", engine)
            if engine == "atheris":  # the growth check of the random engine, from the child's samples
                r = res["rss_mib"]
                res["rss_growth_after_10pct_mib"] = round(r["end"] - r.get("after_10pct", r["start"]), 1)
                if res["ok"] and res["rss_growth_after_10pct_mib"] > args.rss_growth_mib:
                    res["ok"], res["failure"] = False, "memory: RSS grew after the first 10 %"
        else:
            res = {
                "target": name,
                "ok": False,
                "engine": engine,
                "failure": f"the child exited {proc.returncode} without a result (a crash below Python?)",
            }
        results.append(res)
        _print_row(res)
    print(
        f"total: {sum(r.get('inputs', 0) for r in results)} inputs in {time.perf_counter() - t0:.0f} s wall; "
        f"{'every target kept its bar' if all(r['ok'] for r in results) else 'FAILED'}"
    )
    if args.json:
        print(json.dumps(results))
    return 0 if all(r["ok"] for r in results) else 1


def _print_row(r: dict) -> None:
    if "inputs" not in r:
        print(f"{r['target']:8s} FAILED: {r['failure']}", flush=True)
        return
    rss = r["rss_mib"]
    print(
        f"{r['target']:8s} {r['engine']:8s} {r['inputs']:>9d} inputs  {r['inputs_per_s']:>6d}/s  "
        f"{r['wall_s']:>7.1f} s  serve rounds {r['stats']['rounds']:>5d}  slowest {r['slowest_input_ms']:.1f} ms  "
        f"RSS start {rss['start']:.0f} / 10% {rss.get('after_10pct', float('nan')):.0f} / end {rss['end']:.0f} / "
        f"peak {rss['peak']:.0f} MiB  {'ok' if r['ok'] else 'FAILED: ' + str(r['failure'])}",
        flush=True,
    )
    print(f"         {json.dumps(r['stats'])}", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", nargs="+", choices=TARGET_NAMES, default=list(TARGET_NAMES))
    ap.add_argument("--frames", type=int, default=1_000_000, help="inputs per target (default 1 000 000)")
    ap.add_argument("--engine", choices=("auto", "atheris", "random"), default="auto")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--serve-every", type=int, default=1000, help="valid traffic every N inputs (default 1000)"
    )
    ap.add_argument("--timeout-s", type=float, default=5.0, help="one input longer than this is a hang")
    ap.add_argument("--rss-growth-mib", type=float, default=50.0)
    ap.add_argument("--jobs", type=int, default=2, help="targets run at once (default 2)")
    ap.add_argument("--crash-dir", default=str(ROOT / "out" / "fuzz"))
    ap.add_argument("--json", action="store_true", help="also print the results as one JSON line")
    ap.add_argument("--child", choices=TARGET_NAMES, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.frames < 1 or args.serve_every < 1 or args.jobs < 1 or not args.timeout_s > 0:
        ap.error("--frames, --serve-every and --jobs must be >= 1, --timeout-s > 0")
    return child(args) if args.child else parent(args)


if __name__ == "__main__":
    sys.exit(main())
