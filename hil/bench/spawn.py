"""Starting the bench's children: ``link-emu`` and ``firmware-model``, and the station's ports.

``start_radio`` spawns link-emu and reads its endpoint line; ``start_vehicles`` spawns
firmware-model, which prints one endpoint line per vehicle once it has compiled (the warm-up
tick). ``radio_peers`` is link-emu's start line's peers, ``ports_with`` the station's ports when
its listening socket is already open (``hil/bench/session.py`` says the order).
"""

from __future__ import annotations

import json
from pathlib import Path

from hil.bench.children import Children
from hil.bench.plan import station_url, tool

READY_TIMEOUT_S = 180.0  # assumed: a cold numba cache compiles for up to ~1 min on a loaded 2-core machine


class BenchError(RuntimeError):
    """The bench could not start: one line for the user (``ExitCode.CHILD_DIED``)."""


def start_radio(session, kids: Children, tmp: Path) -> dict[str, str]:
    argv = tool("link-emu") + [
        "run",
        "--fleet",
        session.fleet_file,
        "--transport",
        session.transport,
        "--port-base",
        "0",
        "--json",
        "--stats",
        "1",
        "--speedup",
        repr(session.speedup),
        "--start-on-stdin",
        "--seed",
        str(session.config.seed),
    ]
    session.air_log = tmp / "air.csv"  # copied into the run folder at the end (results.py)
    argv += ["--air-log", str(session.air_log)]
    if session.transport == "pty":
        (tmp / "radio").mkdir()
        argv += ["--link-dir", str(tmp / "radio")]
    le = session.radio_child = kids.start("link-emu", argv, stdin=True)
    line = le.lines(1, READY_TIMEOUT_S)[0]
    try:
        return json.loads(line)["endpoints"]
    except (ValueError, KeyError):
        raise BenchError(f"link-emu: unexpected endpoint line {line!r}") from None


def start_vehicles(session, kids: Children, urls: dict[str, str], truth_url: str):
    argv = tool("firmware-model") + [
        "--fleet",
        session.fleet_file,
        "--seed",
        str(session.config.seed),
        "--speedup",
        repr(session.speedup),
        "--start-on-stdin",
        "--truth",
        truth_url,
    ]
    for name in session.plan.spawned:
        argv += ["--vehicle-url", f"{name}={urls[name]}"]
    if (
        session.config.signing_key_file is not None
    ):  # the key may be gcs --signing-key's, not the fleet file's
        argv += ["--signing-key", str(session.config.signing_key_file)]
    fm = kids.start("firmware-model", argv, stdin=True)
    lines = fm.lines(len(session.config.vehicles), READY_TIMEOUT_S)
    printed = dict(ln.split(" ", 1) for ln in lines)
    return fm, printed


def radio_peers(transport: str, eps: dict, ports, printed: dict, spawned) -> list[str]:
    """link-emu's endpoints' peers, ``NAME=udp:HOST:PORT``, for its start line: the station's
    socket for the ground endpoint, firmware-model's for each vehicle's. link-emu binds each
    endpoint to its peer before it reads a datagram, so a local process that sends first (an
    empty datagram, an announcement, is enough to bind a UDP endpoint on first use) takes
    none of them. Over ptys there is nothing to bind."""
    if transport != "udp":
        return []
    gcs_url = station_url(eps["gcs"])
    peers = [f"gcs={p.transport.endpoint}" for p in ports if p.url == gcs_url][:1]
    peers += [f"{n}={printed[n]}" for n in spawned if printed.get(n, "").startswith("udp:")]
    return peers


def ports_with(station_cfg, urls: dict[str, str], listen) -> list:
    """The station's ports when its listening sockets for the spawned vehicles are already
    open (``listen``: network index -> socket, or one socket for network 0): each network's
    socket for its spawned vehicles (told apart by sysid), one transport per other URL."""
    from gcs.realtime_station import Port, open_url_ports

    if not isinstance(listen, dict):
        listen = {0: listen}
    spawned: dict[int, list] = {k: [] for k in listen}
    others = []
    for v in station_cfg.vehicles:
        if v.name in urls:
            others.append(v)
        else:  # spawned (or a SITL of the bench's, which has its own port after these: one network)
            spawned[v.network if v.network in spawned else min(spawned)].append(v)
    ports = [
        Port(sock.url, sock, [v.name for v in vs], [v.sysid for v in vs], network=k)
        for k, (sock, vs) in ((k, (listen[k], spawned[k])) for k in sorted(listen))
    ]
    return ports + open_url_ports(station_cfg, others, urls)
