"""The real-time station loop's cost per vehicle: prints figures, asserts nothing.

    python tools/bench_station.py [--n 10,100,250] [--networks K] [--duration S] [--sockets per-vehicle|one] [--profile N]

What is measured: ``gcs.realtime_station.RealtimeStation`` (with its ``GroundEndpoint`` and
``FormationGuidance``, as ``gcs --fleet F`` runs them) flying N synthetic vehicles over loopback
UDP, no radio, guidance at 1 Hz. The vehicles are a separate process (its CPU is not the
station's): each sends HEARTBEAT (GUIDED, armed) and GLOBAL_POSITION_INT once a second, spread
evenly over the second, from one socket per vehicle (``--sockets per-vehicle``, as one
``firmware-model`` transport per vehicle) or all from one socket (``--sockets one``), and counts
the SET_ATTITUDE_TARGET frames it gets back. The vehicles sit on the formation's ring (a ring of
N at 5 m spacing), moving with its centre; the station and the vehicles share one epoch
(``start_wall_s``, clock offset 0, as the bench gives them), so no clock probes are sent.

Where the time goes (``--profile``): besides decoding, the loop's per-turn work scans every
vehicle (``GroundEndpoint.poll`` and ``next_event_s``, ``RealtimeStation._read``'s
``bound_source`` per sysid, ``_print_changes``), and ``GroundEndpoint.receive`` checks every
vehicle for staleness after each datagram; with one datagram per vehicle per second (and a
turn per datagram until the loop is busy enough to batch them) that part grows as N^2. The
section "the GroundEndpoint alone" fits receive's per-datagram cost as a + b N.

Figures per N: the station process's CPU seconds per guidance update per vehicle, over the
updates after the second (steady state: every vehicle reporting and GUIDED); the updates
achieved against 1 Hz, the late ones, the SET_ATTITUDE_TARGET frames the vehicles got; and the
largest fleet one core carries at 1 Hz, ``1 / (CPU s per update per vehicle)``, which assumes
the per-vehicle cost is flat in N (the figures at several N say whether it is).

MAVLink's system id is one byte and this project's vehicles use 1..250 (``link.wire.SYSID_MAX``;
0 is broadcast, 251..255 ground software), so one MAVLink network addresses at most 250
vehicles. ``--networks K`` flies each N over K networks (``[[network]]`` tables, vehicle k in
network k mod K, one station socket per network: ``python tools/bench_station.py --n 2000
--networks 8`` is issue 21's fleet); with one network N is at most 250. The formation law alone
(``FormationGuidance.guidance``: Eqs. 1-8 and 4-5, the KD-tree repulsion above 40 vehicles) is
timed in-process beside the wire figures, and the wire's per-vehicle cost at the largest N
measured is carried to larger N (a lower bound: see "Where the time goes").

``--profile N`` adds a cProfile of the station at that N (top functions by own time).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import math
import os
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SPACING_M = 5.0  # between neighbours on the ring (assumed: well beyond the safety distance)
MIN_RING_M = 10.0

# The synthetic vehicles (a separate interpreter): argv[1] is a JSON job.
_VEHICLES = r"""
import json, math, selectors, socket, sys, time
from link import wire
from pymavlink.dialects.v20 import common as mavlink
job = json.loads(sys.argv[1])
n, t0, end = job["n"], job["t0"], job["t0"] + job["duration_s"]
stations = [("127.0.0.1", p) for p in job["ports"]]  # each vehicle's network's station socket
offsets, centre0, speed, origin = job["offsets"], job["centre0"], job["speed"], tuple(job["origin"])
socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n if job["per_vehicle"] else 1)]
sel = selectors.DefaultSelector()
for s in socks:
    s.bind(("127.0.0.1", 0)); s.setblocking(False); sel.register(s, selectors.EVENT_READ)
codecs = [wire.WireCodec(s, 1, 2) for s in job["sysids"]]
parser = wire.WireCodec(0, 0, 2)
hb = wire.heartbeat_fields(armed=True, guided=True, failsafe=False)
got = {}
sent = 0
slot = 1.0 / n
k_next = 0  # the next (second, vehicle) send, as an index: second = k // n, vehicle = k % n
def station_s():
    return time.monotonic() - t0
while time.monotonic() < end:
    due = k_next * slot
    timeout = max(0.0, min(0.05, due - station_s()))
    for key, _ in sel.select(timeout):
        while True:
            try:
                data = key.fileobj.recv(65536)
            except BlockingIOError:
                break
            for m in parser.parse(data):
                got[m.get_type()] = got.get(m.get_type(), 0) + 1
    now = station_s()
    while k_next * slot <= now:
        i = k_next % n
        t = k_next * slot
        c = codecs[i]
        north = centre0[0] + speed * t + offsets[i][0]
        east = centre0[1] + offsets[i][1]
        down = centre0[2] + offsets[i][2]
        lat, lon, alt = wire.ned_to_geodetic((north, east, down), origin)
        pos = wire.GlobalPosition(time_s=t, lat_deg=lat, lon_deg=lon, alt_m=alt, relative_alt_m=-down,
                                  vel_ned_mps=(speed, 0.0, 0.0), course_rad=0.0)
        frames = c.pack(c.mav.heartbeat_encode(**hb)) + c.pack(pos.encode(c.mav))
        socks[i if job["per_vehicle"] else 0].sendto(frames, stations[i])
        sent += 2
        k_next += 1
print(json.dumps({"sent": sent, "received": got}))
"""


def fleet_text(n: int, rate_hz: float, networks: int = 1) -> tuple[str, list, float]:
    """A fleet file of n ideal vehicles on one ring (no radio); its offsets and ring radius.
    ``networks`` > 1: that many ``[[network]]`` tables, vehicle k in network k mod networks
    (its sysid its place there + 1)."""
    rho_d = max(MIN_RING_M, SPACING_M * n / (2 * math.pi))
    offsets = [
        [rho_d * math.cos(2 * math.pi * k / n), rho_d * math.sin(2 * math.pi * k / n), 0.0] for k in range(n)
    ]
    lines = [
        "[fleet]",
        f'name = "station-bench-{n}"',
        "duration_s = 3600.0",
        "seed = 1",
        "[formation]",
        "C_h = 2.0",
        "C_e = 1.0",
        "L_e = 1.0",
        "C_r = 2.0",
        "L_r = 2.0",
        "mu = 0.0",
        f"rho_d = {rho_d!r}",
        "T = [1.0, 0.0]",
        "euler_deg = [0.0, 0.0, 0.0]",
        "speed_mps = 12.5",
        "[guidance]",
        f"rate_hz = {rate_hz!r}",
        'position_source = "gps"',
        "[vehicles]",
        'avionics = "ideal"',
        "[link]",
        'mode = "mavlink"',
        'downlink = { GLOBAL_POSITION_INT = "guidance", HEARTBEAT = 1.0 }',
        "ground = { HEARTBEAT = 1.0 }",
    ]
    if networks > 1:
        for j in range(networks):
            lines += ["[[network]]", f'name = "n{j + 1}"']
        for k, off in enumerate(offsets):
            lines += [
                "[[vehicle]]",
                f'name = "V{k + 1}"',
                f'network = "n{k % networks + 1}"',
                f"position_m = {off!r}",
            ]
    else:
        for k, off in enumerate(offsets):
            lines += ["[[vehicle]]", f'name = "V{k + 1}"', f"sysid = {k + 1}", f"position_m = {off!r}"]
    return "\n".join(lines) + "\n", offsets, rho_d


def run_station(
    n: int,
    duration_s: float,
    per_vehicle: bool,
    profile: bool = False,
    networks: int = 1,
) -> dict:
    from gcs.realtime_station import RealtimeParams, RealtimeStation, open_ports
    from hil.compose import station_config
    from hil.fleet import load_fleet

    with tempfile.TemporaryDirectory(prefix="bench-station-") as tmp:
        text, offsets, rho_d = fleet_text(n, 1.0, networks)
        path = Path(tmp) / "fleet.toml"
        path.write_text(text)
        fleet = load_fleet(path)
        cfg = station_config(fleet)
        # one server socket per network (port 0: gcs.realtime_station.group_by_url opens each its own)
        ports = open_ports(cfg, {v.name: "udpin:127.0.0.1:0" for v in cfg.vehicles})
        port_of = {name: int(p.transport.endpoint.rsplit(":", 1)[1]) for p in ports for name in p.names}
        # the epoch lies ahead of the station's construction (warm-up, shape targets) and of the
        # vehicles' interpreter start
        c0 = time.perf_counter()
        t0 = time.monotonic() + 3.0 + min(0.02 * n, 12.0)
        params = RealtimeParams(
            speedup=1.0,
            duration_s=duration_s,
            status_every_s=0.0,
            start_wall_s=t0,
            clock_offset_s=0.0,
            request_position_rate=False,
        )
        devnull = open(os.devnull, "w")
        station = RealtimeStation(cfg, ports, params, Path(tmp) / "out", stream=devnull)
        build_s = time.perf_counter() - c0
        job = {
            "n": n,
            "t0": t0,
            "duration_s": duration_s,
            "ports": [port_of[v.name] for v in cfg.vehicles],
            "sysids": [v.sysid for v in cfg.vehicles],
            "offsets": offsets,
            "centre0": list(fleet.centre0_m),
            "speed": 12.5,
            "origin": list(fleet.origin_lla),
            "per_vehicle": per_vehicle,
        }
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        veh = subprocess.Popen(
            [sys.executable, "-c", _VEHICLES, json.dumps(job)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env=env,
        )
        marks: dict = {}

        def hook() -> None:  # CPU at the second update (steady state) and at the end
            k = len(station.updates)
            if k >= 2 and "cpu2" not in marks:
                marks["cpu2"], marks["k2"] = time.process_time(), k
                marks["ru2"] = resource.getrusage(resource.RUSAGE_SELF)

        pr = cProfile.Profile() if profile else None
        try:
            if pr is not None:
                pr.enable()
            record = station.run(hook=hook)
            if pr is not None:
                pr.disable()
            cpu_end = time.process_time()
            ru_end = resource.getrusage(resource.RUSAGE_SELF)
        finally:
            station.close()
            devnull.close()
        out, err = veh.communicate(timeout=60)
    if veh.returncode != 0:
        raise RuntimeError(f"synthetic vehicles failed: {err[-800:]}")
    vehicles = json.loads(out.strip().splitlines()[-1])
    updates = len(record.t_s)
    res = {
        "n": n,
        "networks": networks,
        "rho_d": rho_d,
        "build_s": build_s,
        "updates": updates,
        "late": record.link["late_updates"],
        "rate_hz": record.link["achieved_guidance_rate_hz"],
        "vehicles": vehicles,
        "lateness_max_s": record.link["lateness_s"].get("max_s"),
    }
    if "cpu2" in marks and updates > marks["k2"]:
        res["cpu_per_update_s"] = (cpu_end - marks["cpu2"]) / (updates - marks["k2"])
        res["cpu_per_update_per_vehicle_s"] = res["cpu_per_update_s"] / n
        k = (updates - marks["k2"]) * n
        res["user_per_vehicle_s"] = (ru_end.ru_utime - marks["ru2"].ru_utime) / k
        res["system_per_vehicle_s"] = (ru_end.ru_stime - marks["ru2"].ru_stime) / k
    if pr is not None:
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(14)
        pstats.Stats(pr, stream=s).sort_stats("cumulative").print_stats(22)
        res["profile"] = "\n".join(ln for ln in s.getvalue().splitlines() if ln.strip())
    return res


def formation_law_cost(n: int, repeats: int) -> float:
    """CPU seconds of one FormationGuidance.guidance for n vehicles on the ring (in-process).
    Beyond 250 the station's configuration is widened directly (the law knows no sysids)."""
    import dataclasses

    from gcs.config import StationVehicle
    from gcs.formation import FormationGuidance
    from hil.compose import station_config
    from hil.fleet import load_fleet

    with tempfile.TemporaryDirectory(prefix="bench-law-") as tmp:
        text, _, _ = fleet_text(min(n, 250), 1.0)
        path = Path(tmp) / "fleet.toml"
        path.write_text(text)
        cfg = station_config(load_fleet(path))
    if n > 250:
        _, offsets, rho_d = fleet_text(n, 1.0)
        vehicles = tuple(
            StationVehicle(name=f"V{k + 1}", sysid=k + 1, offset_m=tuple(off), heading_deg=0.0, url=None)
            for k, off in enumerate(offsets)
        )
        phases = tuple(dataclasses.replace(ph, pattern=ph.pattern.replace(rho_d=rho_d)) for ph in cfg.phases)
        cfg = dataclasses.replace(cfg, vehicles=vehicles, facts=(cfg.facts[0],) * n, phases=phases)
    st = FormationGuidance(cfg)
    pos = np.array([np.asarray(cfg.centre0_m) + np.asarray(v.offset_m) for v in cfg.vehicles])
    vel = np.tile([12.5, 0.0, 0.0], (len(pos), 1))
    st.report_all(0.0, pos, vel)
    st.guidance(0.0)  # compile / warm
    c0 = time.process_time()
    for k in range(repeats):
        st.report_all(0.01 * (k + 1), pos, vel)
        st.guidance(0.01 * (k + 1))
    return (time.process_time() - c0) / repeats


def receive_cost(n: int, seconds: int = 5, sleep_s: float = 0.0, batch: int = 1) -> dict:
    """The sans-IO ``GroundEndpoint`` in-process: CPU per received datagram (one vehicle's
    HEARTBEAT + GLOBAL_POSITION_INT, as the synthetic vehicles send), and per ``poll`` +
    ``next_event_s`` (what every turn of the loop runs), for n vehicles all LIVE.

    ``sleep_s`` > 0: the process sleeps that long before each ``batch`` datagrams, as the
    real-time loop waits for them; only the receiving is timed (what a wake-up costs)."""
    from gcs.ground_endpoint import GroundEndpoint, GroundParams
    from hil.compose import station_config
    from hil.fleet import load_fleet
    from link import wire

    with tempfile.TemporaryDirectory(prefix="bench-recv-") as tmp:
        text, offsets, _ = fleet_text(n, 1.0)
        path = Path(tmp) / "fleet.toml"
        path.write_text(text)
        fleet = load_fleet(path)
    cfg = station_config(fleet)
    ground = GroundEndpoint.from_config(cfg, GroundParams.for_link(cfg.link, clock_offset_s=0.0), now_s=0.0)
    codecs = [wire.WireCodec(k + 1, 1, 2) for k in range(n)]
    hb = wire.heartbeat_fields(armed=True, guided=True, failsafe=False)
    datagrams = []  # (time, bytes) for `seconds` seconds of the synthetic schedule
    for k in range(seconds * n):
        i, t = k % n, k / n
        c = codecs[i]
        ned = (
            fleet.centre0_m[0] + 12.5 * t + offsets[i][0],
            fleet.centre0_m[1] + offsets[i][1],
            fleet.centre0_m[2],
        )
        lat, lon, alt = wire.ned_to_geodetic(ned, fleet.origin_lla)
        pos = wire.GlobalPosition(
            time_s=t,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            relative_alt_m=-ned[2],
            vel_ned_mps=(12.5, 0.0, 0.0),
            course_rad=0.0,
        )
        datagrams.append((t, c.pack(c.mav.heartbeat_encode(**hb)) + c.pack(pos.encode(c.mav))))
    warm = n  # the first second: every vehicle heard, bound and LIVE
    for k, (t, d) in enumerate(datagrams[:warm]):
        ground.receive(d, t, (0, ("127.0.0.1", 1000 + k % n)))
    spent = 0.0
    rest = list(enumerate(datagrams[warm:], start=warm))
    for j in range(0, len(rest), batch):
        if sleep_s > 0.0:
            time.sleep(sleep_s)
        c0 = time.process_time()
        for k, (t, d) in rest[j : j + batch]:
            ground.receive(d, t, (0, ("127.0.0.1", 1000 + k % n)))
        spent += time.process_time() - c0
    per_datagram = spent / len(rest)
    c0 = time.process_time()
    turns = 200
    t_end = datagrams[-1][0]
    for k in range(turns):
        ground.poll(t_end + 1e-4 * k)
        ground.next_event_s()
    per_turn = (time.process_time() - c0) / turns
    return {"per_datagram_s": per_datagram, "per_turn_s": per_turn}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--n", default="10,100,250", help="fleet sizes through the wire, comma-separated (<= 250)"
    )
    ap.add_argument("--law-n", default="10,100,300,1000", help="fleet sizes for the formation law alone")
    ap.add_argument(
        "--duration", type=float, default=12.0, help="station seconds per fleet size (default 12)"
    )
    ap.add_argument(
        "--sockets",
        choices=("per-vehicle", "one"),
        default="per-vehicle",
        help="the vehicles send from one socket each, or all from one (default per-vehicle)",
    )
    ap.add_argument(
        "--profile", type=int, default=None, metavar="N", help="also profile the station at N vehicles"
    )
    ap.add_argument(
        "--networks",
        type=int,
        default=1,
        metavar="K",
        help="fly each fleet over K MAVLink networks (N <= 250 K; default 1)",
    )
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    sizes = [int(x) for x in args.n.split(",") if x]
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; guidance 1 Hz; "
        f"{args.duration:g} s per size; vehicles' sockets: {args.sockets}",
        flush=True,
    )
    print("== the station through the wire (UDP, MAVLink 2, no radio) ==")
    per_vehicle_io = []
    for n in sizes:
        if n > 250 * args.networks:
            print(
                f"N = {n}: beyond the 250 system ids MAVLink leaves for vehicles (link.wire.SYSID_MAX) "
                f"on each of {args.networks} network(s); skipped (--networks K)"
            )
            continue
        r = run_station(n, args.duration, args.sockets == "per-vehicle", networks=args.networks)
        sat = r["vehicles"]["received"].get("SET_ATTITUDE_TARGET", 0)
        if "cpu_per_update_per_vehicle_s" not in r:
            print(
                f"N = {n}: only {r['updates']} guidance updates; no steady-state figure "
                f"(vehicles sent {r['vehicles']['sent']}, got {r['vehicles']['received']})"
            )
            continue
        c = r["cpu_per_update_per_vehicle_s"]
        per_vehicle_io.append((n, c))
        print(
            f"N = {n:4d} ({args.networks} network{'s' if args.networks > 1 else ''}): "
            f"{r['cpu_per_update_s'] * 1e3:8.2f} ms CPU per update = {c * 1e6:7.1f} us per vehicle "
            f"(user {r['user_per_vehicle_s'] * 1e6:.0f}, system {r['system_per_vehicle_s'] * 1e6:.0f}); "
            f"{r['updates']} updates at {r['rate_hz'] or 0:.3f} Hz ({r['late']} late, max lateness "
            f"{(r['lateness_max_s'] or 0) * 1e3:.1f} ms); SET_ATTITUDE_TARGET received {sat} "
            f"(~{sat / n:.1f} per vehicle); one core at 1 Hz if the cost per vehicle stayed flat: {1.0 / c:,.0f} vehicles; station built in "
            f"{r['build_s']:.2f} s",
            flush=True,
        )
    print()
    print("== the formation law alone (FormationGuidance.guidance, in-process, CPU per update) ==")
    law = {}
    for n in [int(x) for x in args.law_n.split(",") if x]:
        law[n] = formation_law_cost(n, repeats=20 if n <= 300 else 5)
        print(
            f"N = {n:5d}: {law[n] * 1e3:8.2f} ms per update = {law[n] / n * 1e6:6.1f} us per vehicle",
            flush=True,
        )
    print()
    print("== the GroundEndpoint alone (sans-IO, in-process, CPU) ==")
    recv = {}
    for n in [x for x in sizes if x <= 250]:  # one network's endpoint
        recv[n] = receive_cost(n)
        print(
            f"N = {n:4d}: receive {recv[n]['per_datagram_s'] * 1e6:7.1f} us per datagram (one vehicle's "
            f"HEARTBEAT + GLOBAL_POSITION_INT); poll + next_event_s {recv[n]['per_turn_s'] * 1e6:7.1f} us per turn",
            flush=True,
        )
    if recv:  # what a wake-up costs: the same datagrams after a sleep each, or in batches
        n_w = max(recv)
        for sleep_s, batch in ((0.004, 1), (0.04, 10)):
            w = receive_cost(n_w, seconds=3, sleep_s=sleep_s, batch=batch)
            print(
                f"N = {n_w:4d}: receive {w['per_datagram_s'] * 1e6:7.1f} us per datagram when the process "
                f"sleeps {sleep_s * 1e3:g} ms before each {batch} (back to back: "
                f"{recv[n_w]['per_datagram_s'] * 1e6:.1f} us)",
                flush=True,
            )
    if len(recv) >= 2:
        (n1, r1), (n2, r2) = sorted(recv.items())[0], sorted(recv.items())[-1]
        slope = (r2["per_datagram_s"] - r1["per_datagram_s"]) / (n2 - n1)
        base = r1["per_datagram_s"] - slope * n1
        tslope = (r2["per_turn_s"] - r1["per_turn_s"]) / (n2 - n1)
        print(
            f"fit: receive = {base * 1e6:.1f} us + {slope * 1e9:.0f} ns x N per datagram, poll + next_event_s = "
            f"{tslope * 1e9:.0f} ns x N per turn; one datagram per vehicle per second, so the receive side "
            f"alone at N vehicles costs N ({base * 1e6:.1f} us + {slope * 1e9:.0f} ns N) per second:"
        )
        for n in (300, 1000):
            print(
                f"  N = {n}: {n * (base + slope * n) * 1e3:.0f} ms per second "
                f"({n * slope * n * 1e3:.0f} ms of it the per-datagram scan of every vehicle)"
            )
    if per_vehicle_io:
        n_ref, c_ref = per_vehicle_io[-1]
        io_per_vehicle = c_ref - law.get(n_ref, formation_law_cost(n_ref, 20)) / n_ref
        print()
        print(
            f"per-vehicle cost outside the formation law at N = {n_ref} (wire, endpoint, tlog, loop): "
            f"{io_per_vehicle * 1e6:.1f} us per update"
        )
        for n in sorted(law):
            est = n * io_per_vehicle + law[n]
            print(
                f"lower bound at N = {n:5d}: {est * 1e3:8.1f} ms CPU per 1 Hz update = {est * 100:.1f} % of one core "
                f"(the per-vehicle cost held at its N = {n_ref} value; the scans of every vehicle per datagram "
                f"and per turn grow with N)"
            )
    if args.profile:
        r = run_station(
            args.profile, args.duration, args.sockets == "per-vehicle", profile=True, networks=args.networks
        )
        print()
        print(
            f"== cProfile of the station at N = {args.profile} (whole run: by own time, then cumulative) =="
        )
        print(r.get("profile", "")[:6000])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
