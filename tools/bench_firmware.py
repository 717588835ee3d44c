"""Benchmark: how many emulated vehicles one firmware-model process flies in real time.

For each vehicle count N it builds what ``firmware-model --fleet`` builds (one VehicleBatch, one
endpoint and one UDP transport per vehicle, the real-time runner), points every vehicle at its
own port of a sink process, and runs for a few seconds at speedup 1 and the given loop rate.
The sink is a ground station stand-in: it switches each vehicle to GUIDED and streams
SET_ATTITUDE_TARGET at ``--setpoint-hz`` to it, so both directions carry traffic.

Printed per N (no asserts; figures only):

- loop-period jitter p50 / p99 / max (ms): |tick-to-tick interval - 1 / loop rate|;
- lateness p99 (ms): how late a tick started after its deadline;
- work p50 / p99 (ms): one tick of the fleet plus every endpoint's poll and write;
- busy: total work / wall time (1.0 means no idle time left);
- overruns (ticks started more than one period late) and slips (schedule re-anchored);
- setpoints applied / sent by the sink.

Usage::

    .venv/bin/python tools/bench_firmware.py                 # N = 1 10 25 50 75 100 150
    .venv/bin/python tools/bench_firmware.py --counts 50 100 --seconds 10 --avionics emulated
"""

from __future__ import annotations

import argparse
import math
import os
import selectors
import subprocess
import sys
import time

SINK_FLAG = "--sink"


def sink_main(n: int, setpoint_hz: float, seconds: float) -> int:
    """The ground-station stand-in: n udpin transports; guided + setpoints to each vehicle."""
    from link import wire
    from link.transports import open_transport
    from link.wire import mavlink

    transports = [open_transport("udpin:127.0.0.1:0") for _ in range(n)]
    print(" ".join(t.endpoint.removeprefix("udp:") for t in transports), flush=True)
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    sel = selectors.DefaultSelector()
    for k, t in enumerate(transports):
        sel.register(t.fileno(), selectors.EVENT_READ, k)
    sysid: dict[int, int] = {}
    next_sp: dict[int, float] = {}
    sent = 0
    q = wire.euler_to_quaternion(0.0, 0.0, math.radians(90.0))
    thrust = wire.airspeed_to_thrust(wire.AIRSPEED_TRIM_MPS)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for key, _ in sel.select(0.005):
            k = key.data
            for m in codec.parse(transports[k].read(0.0)):
                if m.get_type() == "HEARTBEAT" and k not in sysid:
                    sysid[k] = m.get_srcSystem()
                    transports[k].write(
                        codec.pack(
                            codec.mav.command_long_encode(
                                sysid[k],
                                1,
                                mavlink.MAV_CMD_DO_SET_MODE,
                                0,
                                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                wire.CUSTOM_MODE_GUIDED,
                                0,
                                0,
                                0,
                                0,
                                0,
                            )
                        )
                    )
                    next_sp[k] = time.monotonic() + (k % 25) / (25 * setpoint_hz)  # spread the stream
        now = time.monotonic()
        for k, due in next_sp.items():
            if now >= due:
                transports[k].write(
                    codec.pack(
                        codec.mav.set_attitude_target_encode(
                            0, sysid[k], 1, wire.TYPEMASK_BODY_RATES_IGNORE, list(q), 0, 0, 0, thrust
                        )
                    )
                )
                sent += 1
                next_sp[k] = due + 1.0 / setpoint_hz
    try:
        print(sent, flush=True)
    except BrokenPipeError:  # the bench stopped reading: fine
        pass
    for t in transports:
        t.close()
    return 0


def bench_one(n: int, seconds: float, loop_rate_hz: float, setpoint_hz: float, avionics: str) -> dict:
    import numpy as np

    from firmware_model.firmware.endpoint import VehicleEndpoint
    from firmware_model.runner import RealtimeRunner, RunnerParams
    from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
    from link.transports import open_transport

    sink = subprocess.Popen(
        [sys.executable, __file__, SINK_FLAG, str(n), str(setpoint_hz), str(seconds + 8.0)],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0)),
    )
    ports = sink.stdout.readline().split()
    fleet = VehicleBatch(
        [InitialCondition((10.0 * (k // 10), 10.0 * (k % 10), -100.0), 0.0) for k in range(n)],
        VehicleParams(loop_rate_hz=loop_rate_hz, avionics=avionics),
        rng=np.random.default_rng(1),
    )
    transports = [open_transport(f"udpout:{p}") for p in ports]
    endpoints = [VehicleEndpoint(fleet, k, k + 1) for k in range(n)]
    runner = RealtimeRunner(fleet, endpoints, transports, RunnerParams(speedup=1.0))
    runner.run(1.0)  # warm-up: numba compilation, first heartbeats, mode switches
    warm_applied = sum(ep.counters["setpoints_applied"] for ep in endpoints)
    cpu0 = time.process_time()
    # fresh statistics for the measured part
    measured = RealtimeRunner(fleet, endpoints, transports, RunnerParams(speedup=1.0))
    summary = measured.run(seconds)
    cpu = time.process_time() - cpu0
    runner.selector.close()
    measured.close()
    sink.terminate()
    try:
        sink.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        sink.kill()
    # summary["busy"] (the runner's own): work time / wall time over the measured run
    summary["cpu_s"] = cpu
    summary["applied"] = sum(ep.counters["setpoints_applied"] for ep in endpoints) - warm_applied
    summary["expected"] = int(n * setpoint_hz * seconds)
    return summary


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == SINK_FLAG:
        return sink_main(int(argv[1]), float(argv[2]), float(argv[3]))
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--counts",
        type=int,
        nargs="+",
        default=[1, 10, 25, 50, 75, 100, 150],
        help="vehicle counts to try (1..250: one sysid each)",
    )
    p.add_argument("--seconds", type=float, default=5.0, help="measured run per count (after 1 s warm-up)")
    p.add_argument("--loop-rate", type=float, default=100.0, help="autopilot loop rate, Hz")
    p.add_argument("--setpoint-hz", type=float, default=4.0, help="SET_ATTITUDE_TARGET rate per vehicle")
    p.add_argument("--avionics", choices=("ideal", "emulated"), default="ideal")
    p.add_argument(
        "--fifo",
        action="store_true",
        help="run the vehicle process under SCHED_FIFO (needs privileges): separates the "
        "loop's own jitter from CPU contention by other processes",
    )
    a = p.parse_args(argv)
    if any(not 1 <= n <= 250 for n in a.counts):
        p.error(f"--counts must be within 1..250 (one MAVLink sysid per vehicle); got {a.counts}")
    sched = "SCHED_OTHER"
    if a.fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            sched = "SCHED_FIFO 10"
        except (OSError, AttributeError) as exc:
            sched = f"SCHED_OTHER (SCHED_FIFO refused: {exc})"
    load = os.getloadavg()
    print(
        f"firmware-model real-time capacity: loop {a.loop_rate:g} Hz, {a.seconds:g} s per count, "
        f"{a.setpoint_hz:g} Hz setpoints per vehicle, avionics {a.avionics}; "
        f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}, {sched}"
    )
    print(
        f"{'N':>5} {'jit p50':>8} {'jit p99':>8} {'jit max':>8} {'late p99':>9} {'work p50':>9} "
        f"{'work p99':>9} {'busy':>6} {'overrun':>8} {'slips':>6} {'setpoints':>12}   (ms)"
    )
    best = None
    for n in a.counts:
        s = bench_one(n, a.seconds, a.loop_rate, a.setpoint_hz, a.avionics)
        j, w, late = s["period_jitter_ms"], s["work_ms"], s["lateness_ms"]
        print(
            f"{n:>5} {j['p50']:>8.3f} {j['p99']:>8.3f} {j['max']:>8.2f} {late['p99']:>9.3f} "
            f"{w['p50']:>9.3f} {w['p99']:>9.3f} {s['busy']:>6.2f} {s['overruns']:>8d} {s['slips']:>6d} "
            f"{s['applied']:>5d}/{s['expected']:<6d}",
            flush=True,
        )
        if j["p99"] < 2.0 and s["slips"] == 0 and s["overruns"] <= 0.01 * s["ticks"]:
            best = n
    print(f"largest N in real time with p99 jitter < 2 ms, no slips, overruns <= 1 %: {best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
