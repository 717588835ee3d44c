"""Benchmarks of the link emulator. Prints figures; asserts nothing.

1. Lockstep: model events per second of the sans-IO RadioNetwork on a virtual clock, and
   model seconds simulated per wall second, for 4 / 10 / 50 radios under full channel load.
2. Real time: CPU cost of a ``link-emu`` process relaying real UDP traffic at full channel
   load (every vehicle offered more than the whole channel), per radio, with the relay's own
   lateness (worst event lateness, events later than 5 ms) -- the emulator is the bottleneck
   if its lateness grows or the channel utilisation falls below the offered saturation.

    python tools/bench_link.py                 # everything (about 1.5 min)
    python tools/bench_link.py --quick         # fewer radios, shorter runs
    python tools/bench_link.py --only lockstep
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from link.radio import RadioNetwork, RadioParams
from link.radio.params import PRESETS, params_from_mapping
from link.transports import open_transport

LINK_EMU = Path(sys.executable).with_name("link-emu")


def _gpi(mav, k: int) -> bytes:
    return mav.global_position_int_encode(k, 350000000, 1390000000, 1000, 1000, 100, 2, 3, 9000).pack(mav)


def bench_lockstep(n_radios: int, params: RadioParams, model_s: float, rate_hz: float) -> dict:
    names = ["gcs"] + [f"V{i}" for i in range(1, n_radios)]
    net = RadioNetwork(names, params, rng=np.random.default_rng(0), hub="gcs")
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = _gpi(mav, 1)
    rng = np.random.default_rng(1)
    period = 1.0 / rate_hz
    writes = [(float(rng.uniform(0, period)), n) for n in names]  # heap of (next write, radio)
    heapq.heapify(writes)
    t = 0.0
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    while t < model_s:
        t = min(writes[0][0], net.next_event_s(), model_s)
        while writes[0][0] <= t:
            tw, n = heapq.heappop(writes)
            net.receive(n, frame, tw)
            heapq.heappush(writes, (tw + period, n))
        net.poll(t)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    st = net.stats()
    return {
        "radios": n_radios,
        "air_bps": params.air_bps,
        "model_s": model_s,
        "wall_s": wall,
        "events": net.events,
        "events_per_s": net.events / cpu,
        "model_s_per_wall_s": model_s / wall,
        "utilisation": st["channel"]["utilisation"],
        "collided": st["channel"]["collided_transmissions"],
        "packets": st["channel"]["transmissions"],
    }


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_realtime(n_radios: int, wall_s: float, preset: str, rate_hz: float) -> dict:
    args = [str(LINK_EMU), "--json", "--port-base", "0", "--vehicles", str(n_radios - 1), "--preset", preset]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ep = json.loads(proc.stdout.readline())["endpoints"]
    clients = {n: open_transport("udpout:" + e.removeprefix("udp:")) for n, e in ep.items()}
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = _gpi(mav, 1)
    period = 1.0 / rate_hz
    rng = np.random.default_rng(2)
    next_w = {n: time.monotonic() + float(rng.uniform(0, period)) for n in clients}
    time.sleep(0.2)
    cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
    received = 0
    while time.monotonic() - t0 < wall_s:
        now = time.monotonic()
        for n, tw in next_w.items():
            if tw <= now:
                clients[n].write(frame)
                next_w[n] = tw + period
        for c in clients.values():
            received += len(c.read(0.0))
        time.sleep(0.001)
    cpu = _cpu_s(proc.pid) - cpu0
    elapsed = time.monotonic() - t0
    proc.terminate()
    out, _ = proc.communicate(timeout=10)
    for c in clients.values():
        c.close()
    final = json.loads(out.strip().splitlines()[-1])["final"]
    offered = sum(r["bytes_offered"] for r in final["radios"].values())
    return {
        "radios": n_radios,
        "preset": preset,
        "wall_s": elapsed,
        "cpu_fraction": cpu / elapsed,
        "cpu_per_radio": cpu / elapsed / n_radios,
        "offered_Bps": offered / final["elapsed_s"],
        "utilisation": final["channel"]["utilisation"],
        "packets": final["channel"]["transmissions"],
        "collided": final["channel"]["collided_transmissions"],
        "relay": final["relay"],
        "client_rx_Bps": received / elapsed,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer radios and shorter runs")
    p.add_argument("--only", choices=("lockstep", "realtime"), help="run one section")
    args = p.parse_args(argv)
    sizes = [4, 10] if args.quick else [4, 10, 50]
    if args.only in (None, "lockstep"):
        print("== lockstep: sans-IO RadioNetwork on a virtual clock, every radio sending GLOBAL_POSITION_INT")
        print(
            f"{'radios':>6} {'air bps':>8} {'model s':>8} {'events':>8} {'events/s':>10} {'model s/wall s':>15}"
            f" {'util':>6} {'packets':>8} {'collided':>8}"
        )
        for preset in ("mu2", "sik"):
            params = params_from_mapping(PRESETS[preset])
            for n in sizes:
                # offered load: each radio alone offers ~1/3 of the channel, all together several times it
                rate = params.air_bps / 8 / 40 / 3
                r = bench_lockstep(n, params, 60.0 if args.quick else 300.0, rate)
                print(
                    f"{r['radios']:6d} {r['air_bps']:8.0f} {r['model_s']:8.0f} {r['events']:8d}"
                    f" {r['events_per_s']:10.0f} {r['model_s_per_wall_s']:15.1f} {r['utilisation']:6.2f}"
                    f" {r['packets']:8d} {r['collided']:8d}"
                )
    if args.only in (None, "realtime"):
        print("== real time: link-emu process over UDP at full channel load (CPU from /proc/PID/stat)")
        print(
            f"{'radios':>6} {'preset':>6} {'wall s':>6} {'CPU %':>6} {'CPU %/radio':>11} {'offered B/s':>11}"
            f" {'util':>5} {'max lag ms':>10} {'late ev':>7}"
        )
        for preset in ("mu2", "sik"):
            for n in sizes:
                rate = (8.0 if preset == "mu2" else 100.0) * (4 / n)  # total ~ 8x / 1.3x the channel
                r = bench_realtime(n, 8.0 if args.quick else 15.0, preset, max(rate, 0.5))
                speed = r["relay"]["speedup"]
                print(
                    f"{r['radios']:6d} {r['preset']:>6} {r['wall_s']:6.1f} {r['cpu_fraction'] * 100:6.1f}"
                    f" {r['cpu_per_radio'] * 100:11.2f} {r['offered_Bps']:11.0f} {r['utilisation']:5.2f}"
                    f" {r['relay']['max_lag_s'] / speed * 1e3:10.2f} {r['relay']['late_events']:7d}"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
