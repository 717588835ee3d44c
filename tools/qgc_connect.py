"""QGroundControl's connect sequence, driven with pymavlink through the MU-2 model, timed.

    python tools/qgc_connect.py [--fleet examples/paper-radio.toml] [--vehicles 1 3] [--all-lists]
                                [--write hil/preflight/qgc_connect.json]

Starts ``link-emu`` (the fleet's radio: the MU-2-429 at 4800 bps for ``paper-radio.toml``) and
``firmware-model`` for the first N vehicles of the fleet, as the bench starts them
(``hil/bench/spawn.py``), and plays QGroundControl on the ground end of the radio: a GCS
HEARTBEAT (sysid 255, compid 190) at 1 Hz, and for every vehicle whose HEARTBEAT it hears, its
own run of the steps of QGroundControl's InitialConnectStateMachine, all vehicles at once as
QGroundControl runs them, each step with QGroundControl's timeouts and retries:

1. AUTOPILOT_VERSION: MAV_CMD_REQUEST_MESSAGE, 3 tries of 3 s (``Vehicle``'s command retries),
   beside the ArduPilot plugin's REQUEST_DATA_STREAMs (sent once, as it does);
2. PROTOCOL_VERSION (when AUTOPILOT_VERSION says MAVLINK2): REQUEST_MESSAGE;
3. component information: REQUEST_MESSAGE COMPONENT_METADATA, then COMPONENT_INFORMATION;
4. standard modes: REQUEST_MESSAGE AVAILABLE_MODES;
5. parameters: PARAM_REQUEST_LIST (4 tries of 5 s for the first PARAM_VALUE), then, if the
   values stop for 3 s before all have come, PARAM_REQUEST_READ of each missing index (5 rounds);
6. the mission, 7. the fence, 8. the rally points: MISSION_REQUEST_LIST with the type, 5 tries
   of 1.5 s (``PlanManager``), MISSION_REQUEST_INT for each item, MISSION_ACK at the end. The
   fence and rally steps run only when AUTOPILOT_VERSION says MISSION_FENCE / MISSION_RALLY,
   as QGroundControl's managers check (``--all-lists``: always).

A step a vehicle refuses (a COMMAND_ACK other than ACCEPTED) is passed, as QGroundControl passes
it; a step whose tries all go unanswered has *timed out*. The connect of a vehicle runs from its
first HEARTBEAT to its last step. Prints one line per step and vehicle and the totals, or JSON
with ``--json``; ``--write FILE`` keeps the figures for ``gcs check``'s budget
(``hil/preflight/link_budget.py`` reads ``hil/preflight/qgc_connect.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import selectors
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from hil.bench.children import Children  # noqa: E402
from hil.bench.plan import station_url, tool  # noqa: E402
from link.transports import open_transport  # noqa: E402

GCS_SYSID, GCS_COMPID = 255, 190  # QGroundControl's
COMMAND_TIMEOUT_S, COMMAND_TRIES = 3.0, 3  # Vehicle::_mavCommandAckTimeoutMSecs, _mavCommandMaxRetryCount
PARAM_FIRST_TIMEOUT_S, PARAM_FIRST_TRIES = 5.0, 4  # ParameterManager's initial request list
PARAM_STALL_S, PARAM_READ_ROUNDS = 3.0, 5  # waiting-for-params timeout; single-param retries
MISSION_TIMEOUT_S, MISSION_TRIES = 1.5, 5  # PlanManager::_ackTimeoutMilliseconds, _maxRetryCount
STREAMS = (1, 2, 3, 6, 10, 11, 12)  # APMFirmwarePlugin::initializeStreamRates: the data streams it sets
MSG_PROTOCOL_VERSION, MSG_COMPONENT_INFORMATION, MSG_COMPONENT_METADATA, MSG_AVAILABLE_MODES = (
    300,
    395,
    397,
    435,
)
GIVE_UP_S = 120.0


def fleet_with(path: Path, n: int, out: Path) -> Path:
    """The fleet file with only its first ``n`` [[vehicle]] tables."""
    lines = Path(path).read_text().splitlines(keepends=True)
    kept, k, inside = [], -1, False
    for line in lines:
        head = line.strip()
        if head.startswith("[[vehicle]]"):
            k, inside = k + 1, True
        elif re.match(r"^\[[^\[]", head):
            inside = False
        if not (inside and k >= n):
            kept.append(line)
    out.write_text("".join(kept))
    return out


class Step:
    """One step of one vehicle's connect: its tries, outcome and time."""

    def __init__(self, name: str, t0: float) -> None:
        self.name, self.t0 = name, t0
        self.tries, self.outcome, self.t1 = 0, None, None

    def done(self, outcome: str, now: float) -> None:
        self.outcome, self.t1 = outcome, now

    def row(self) -> dict:
        return {"step": self.name, "outcome": self.outcome, "tries": self.tries, "s": self.t1 - self.t0}


class VehicleConnect:
    """QGroundControl's InitialConnectStateMachine for one vehicle (module docstring)."""

    def __init__(self, sysid: int, mav, send, now: float, all_lists: bool) -> None:
        self.sysid, self.mav, self.send = sysid, mav, send
        self.t0, self.all_lists = now, all_lists
        self.caps = 0
        self.steps: list[Step] = []
        self.plan = [
            self._autopilot_version,
            self._protocol_version,
            self._component_info,
            self._standard_modes,
            self._parameters,
            self._list(mavlink.MAV_MISSION_TYPE_MISSION, "mission", 0),
            self._list(
                mavlink.MAV_MISSION_TYPE_FENCE, "fence", mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            ),
            self._list(
                mavlink.MAV_MISSION_TYPE_RALLY, "rally", mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            ),
        ]
        self.gen = self._run()
        self.wait = None  # (predicate(msg) -> outcome or None, deadline)
        self.t_done = None
        for s in STREAMS:  # the ArduPilot plugin's stream rates, at once
            self.send(self.mav.request_data_stream_encode(sysid, 1, s, 2, 1))
        self._advance(now, None)

    # each step is a generator of (action, predicate, timeout) waits
    def _command(self, step: Step, command: int, *params: float, want_msg: str | None = None):
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(COMMAND_TRIES):
            step.tries += 1
            self.send(self.mav.command_long_encode(self.sysid, 1, command, 0, *p))
            end = self.now + COMMAND_TIMEOUT_S
            while self.now < end:
                msg = yield end
                if msg is None:
                    continue
                if msg.get_type() == "COMMAND_ACK" and msg.command == command:
                    if msg.result != mavlink.MAV_RESULT_ACCEPTED:
                        return "refused"
                    if want_msg is None:
                        return "ok"
                elif want_msg is not None and msg.get_type() == want_msg:
                    return ("ok", msg)  # the message may overtake its ACK on the channel
        return "timeout"  # (an ACCEPTED whose message never came is a timeout too)

    def _autopilot_version(self, step: Step):
        got = yield from self._command(
            step,
            mavlink.MAV_CMD_REQUEST_MESSAGE,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
            want_msg="AUTOPILOT_VERSION",
        )
        if isinstance(got, tuple):
            self.caps = int(got[1].capabilities)
            return "ok"
        return got

    def _protocol_version(self, step: Step):
        if not self.caps & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2:
            return "skipped"
        got = yield from self._command(
            step, mavlink.MAV_CMD_REQUEST_MESSAGE, MSG_PROTOCOL_VERSION, want_msg="PROTOCOL_VERSION"
        )
        return got[0] if isinstance(got, tuple) else got

    def _component_info(self, step: Step):
        got = yield from self._command(step, mavlink.MAV_CMD_REQUEST_MESSAGE, MSG_COMPONENT_METADATA)
        if got == "refused":
            got = yield from self._command(step, mavlink.MAV_CMD_REQUEST_MESSAGE, MSG_COMPONENT_INFORMATION)
        return got

    def _standard_modes(self, step: Step):
        return (yield from self._command(step, mavlink.MAV_CMD_REQUEST_MESSAGE, MSG_AVAILABLE_MODES))

    def _parameters(self, step: Step):
        values: dict[int, float] = {}
        count = None
        for _ in range(PARAM_FIRST_TRIES):
            step.tries += 1
            self.send(self.mav.param_request_list_encode(self.sysid, 1))
            end = self.now + PARAM_FIRST_TIMEOUT_S
            while self.now < end and count is None:
                msg = yield end
                if msg is not None and msg.get_type() == "PARAM_VALUE":
                    count = int(msg.param_count)
                    values[int(msg.param_index)] = msg.param_value
            if count is not None:
                break
        if count is None:
            return "timeout"
        rounds = 0
        while len(values) < count:
            end = self.now + PARAM_STALL_S
            while self.now < end and len(values) < count:
                msg = yield end
                if msg is not None and msg.get_type() == "PARAM_VALUE":
                    values[int(msg.param_index)] = msg.param_value
                    end = self.now + PARAM_STALL_S
            if len(values) >= count:
                break
            rounds += 1
            if rounds > PARAM_READ_ROUNDS:
                return "timeout"
            for i in range(count):
                if i not in values:
                    step.tries += 1
                    self.send(self.mav.param_request_read_encode(self.sysid, 1, b"", i))
        return "ok"

    def _list(self, kind: int, name: str, cap: int):
        def step_fn(step: Step):
            if cap and not self.all_lists and not self.caps & cap:
                return "skipped"
            count = None
            for _ in range(MISSION_TRIES):
                step.tries += 1
                self.send(self.mav.mission_request_list_encode(self.sysid, 1, kind))
                end = self.now + MISSION_TIMEOUT_S
                while self.now < end and count is None:
                    msg = yield end
                    if msg is None:
                        continue
                    if msg.get_type() == "MISSION_COUNT" and msg.mission_type == kind:
                        count = int(msg.count)
                    elif msg.get_type() == "MISSION_ACK" and msg.mission_type == kind:
                        return "refused"
                if count is not None:
                    break
            if count is None:
                return "timeout"
            for seq in range(count):
                got = False
                for _ in range(MISSION_TRIES):
                    step.tries += 1
                    self.send(self.mav.mission_request_int_encode(self.sysid, 1, seq, kind))
                    end = self.now + MISSION_TIMEOUT_S
                    while self.now < end and not got:
                        msg = yield end
                        got = msg is not None and msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq
                    if got:
                        break
                if not got:
                    return "timeout"
            self.send(self.mav.mission_ack_encode(self.sysid, 1, mavlink.MAV_MISSION_ACCEPTED, kind))
            return "ok"

        step_fn.__name__ = name
        return step_fn

    def _run(self):
        for fn in self.plan:
            step = Step(fn.__name__.strip("_"), self.now)
            self.steps.append(step)
            outcome = yield from fn(step)
            step.done(outcome, self.now)

    def _advance(self, now: float, msg) -> None:
        self.now = now
        try:
            self.deadline = self.gen.send(msg) if self.wait is not None else next(self.gen)
            self.wait = True
        except StopIteration:
            self.t_done, self.deadline, self.wait = now, None, None

    def feed(self, now: float, msg) -> None:
        if self.t_done is None:
            self._advance(now, msg)

    def tick(self, now: float) -> None:
        if self.t_done is None and self.deadline is not None and now >= self.deadline:
            self._advance(now, None)

    def result(self) -> dict:
        return {
            "sysid": self.sysid,
            "connect_s": None if self.t_done is None else self.t_done - self.t0,
            "capabilities": self.caps,
            "steps": [s.row() for s in self.steps if s.t1 is not None],
            "timed_out": [s.name for s in self.steps if s.outcome == "timeout"],
        }


def connect(fleet: Path, n: int, all_lists: bool, seed: int | None = None) -> dict:
    """Start link-emu and firmware-model for the first ``n`` vehicles and connect as QGroundControl."""
    with tempfile.TemporaryDirectory(prefix="qgc-connect-") as tmp, Children() as kids:
        f = fleet_with(fleet, n, Path(tmp) / "fleet.toml")
        seed_args = [] if seed is None else ["--seed", str(seed)]
        le = kids.start(
            "link-emu",
            tool("link-emu")
            + [
                "run",
                "--fleet",
                str(f),
                "--transport",
                "udp",
                "--port-base",
                "0",
                "--json",
                "--start-on-stdin",
            ]
            + seed_args,
            stdin=True,
        )
        eps = json.loads(le.lines(1, 120)[0])["endpoints"]
        names = [k for k in eps if k != "gcs"]
        argv = tool("firmware-model") + ["--fleet", str(f), "--start-on-stdin"] + seed_args
        for name in names:
            argv += ["--vehicle-url", f"{name}={station_url(eps[name])}"]
        fm = kids.start("firmware-model", argv, stdin=True)
        printed = dict(ln.split(" ", 1) for ln in fm.lines(len(names), 180))
        gcs = open_transport(station_url(eps["gcs"]))
        try:
            t_start = time.monotonic() + 0.3
            fm.send(f"start {t_start!r}")
            peers = [f"gcs={gcs.endpoint}"] + [f"{nm}={printed[nm]}" for nm in names]
            le.send(" ".join([f"start {t_start!r}", *peers]))
            return _drive(gcs, n, all_lists, t_start)
        finally:
            gcs.close()


def _drive(gcs, n: int, all_lists: bool, t_start: float) -> dict:
    mav = mavlink.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
    mav.robust_parsing = True
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    tx = {"frames": 0, "bytes": 0}

    def send(msg) -> None:
        buf = msg.pack(mav)
        tx["frames"] += 1
        tx["bytes"] += len(buf)
        gcs.write(bytes(buf))

    sel = selectors.DefaultSelector()
    sel.register(gcs.fileno(), selectors.EVENT_READ)
    vehicles: dict[int, VehicleConnect] = {}
    next_beat = t_start
    first_heard = None
    end = t_start + GIVE_UP_S
    try:
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_beat:
                send(mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
                next_beat += 1.0
            deadlines = [v.deadline for v in vehicles.values() if v.deadline is not None]
            timeout = max(0.0, min([next_beat, *deadlines]) - now)
            if sel.select(min(timeout, 0.05)):
                data = gcs.read(0.0)
                now = time.monotonic()
                for msg in parser.parse_buffer(data or b"") or []:
                    src = msg.get_srcSystem()
                    if src in (GCS_SYSID, 51):
                        continue
                    if src not in vehicles and msg.get_type() == "HEARTBEAT":
                        first_heard = now if first_heard is None else first_heard
                        vehicles[src] = VehicleConnect(src, mav, send, now, all_lists)
                    elif src in vehicles:
                        vehicles[src].feed(now, msg)
            now = time.monotonic()
            for v in list(vehicles.values()):
                v.tick(now)
            if len(vehicles) == n and all(v.t_done is not None for v in vehicles.values()):
                break
    finally:
        sel.close()
    rows = [vehicles[k].result() for k in sorted(vehicles)]
    done = [v.t_done for v in vehicles.values() if v.t_done is not None]
    return {
        "vehicles": n,
        "heard": len(vehicles),
        "all_lists": all_lists,
        "first_heartbeat_s": None if first_heard is None else first_heard - t_start,
        "connect_s": max(done) - first_heard if len(done) == n and first_heard is not None else None,
        "per_vehicle": rows,
        "timed_out": sorted({s for r in rows for s in r["timed_out"]}),
        "ground_tx": tx,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fleet", default=str(ROOT / "examples" / "paper-radio.toml"))
    ap.add_argument("--vehicles", type=int, nargs="+", default=[1, 3])
    ap.add_argument(
        "--all-lists", action="store_true", help="ask for the fence and rally lists whatever the capabilities"
    )
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--write", metavar="FILE", help="keep the figures (for gcs check's budget)")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    results = [connect(Path(args.fleet), n, args.all_lists, args.seed) for n in args.vehicles]
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for r in results:
            print(
                f"{r['vehicles']} vehicle(s): connect {r['connect_s']:.2f} s after the first HEARTBEAT"
                if r["connect_s"] is not None
                else f"{r['vehicles']} vehicle(s): connect not complete ({r['heard']} heard)"
            )
            for v in r["per_vehicle"]:
                steps = ", ".join(
                    f"{s['step']} {s['outcome']} {s['s']:.2f}s/{s['tries']}" for s in v["steps"]
                )
                print(f"  sysid {v['sysid']}: {v['connect_s'] or float('nan'):.2f} s: {steps}")
            print(f"  steps timed out: {', '.join(r['timed_out']) or 'none'}")
    if args.write:
        from hil.fleet import load_fleet

        radio = load_fleet(args.fleet).link.budget.radio
        doc = {
            "what": "QGroundControl's connect sequence through link-emu's radio model, tools/qgc_connect.py",
            "fleet": Path(args.fleet).name,
            "air_bps": radio.air_bps,
            "all_lists": args.all_lists,
            "connect_s": {str(r["vehicles"]): r["connect_s"] for r in results},
            "timed_out": {str(r["vehicles"]): r["timed_out"] for r in results},
        }
        Path(args.write).write_text(json.dumps(doc, indent=2) + "\n")
    return 0 if all(r["connect_s"] is not None and not r["timed_out"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
