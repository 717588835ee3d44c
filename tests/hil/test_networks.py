"""Several MAVLink networks in one station (issue 21): the ``[[network]]`` schema and its errors,
and the real-time station on two networks over loopback UDP (real sockets, in-process): the
same sysid on both, each vehicle gets its own setpoints on its own network's socket."""

from __future__ import annotations

import io
import math
import socket
import threading
import time

import pytest

from gcs import realtime_station as rs
from gcs.ground_vehicle import vehicle_key
from hil.compose import station_config
from hil.fleet import FleetError, load_fleet
from link import wire

HEAD = """
[fleet]
name = "nets"
duration_s = 60.0
[formation]
C_h = 2.0
C_e = 1.0
L_e = 1.0
C_r = 2.0
L_r = 2.0
mu = 0.0
rho_d = 10.0
T = [1.0, 0.0]
euler_deg = [0.0, 0.0, 0.0]
speed_mps = 12.5
[guidance]
rate_hz = 2.0
position_source = "gps"
[vehicles]
avionics = "ideal"
[link]
mode = "mavlink"
downlink = { GLOBAL_POSITION_INT = "guidance", HEARTBEAT = 1.0 }
ground = { HEARTBEAT = 1.0 }
"""


def fleet_text(networks=("n1", "n2"), vehicles=(("A", "n1", None), ("B", "n2", None)), extra=""):
    lines = [HEAD, extra]
    for n in networks:
        lines += ["[[network]]", f'name = "{n}"']
    for k, (name, net, sysid) in enumerate(vehicles):
        a = 2 * math.pi * k / max(2, len(vehicles))
        r = 10.0 * (1 + k % 2)  # every other one off the ring: neighbours' commands differ
        lines += [
            "[[vehicle]]",
            f'name = "{name}"',
            f"position_m = [{r * math.cos(a)!r}, {r * math.sin(a) + 3 * (k % 2)!r}, 0.0]",
        ]
        if net is not None:
            lines.append(f'network = "{net}"')
        if sysid is not None:
            lines.append(f"sysid = {sysid}")
    return "\n".join(lines) + "\n"


def load(tmp_path, text):
    path = tmp_path / "fleet.toml"
    path.write_text(text)
    return load_fleet(path)


def refused(tmp_path, text) -> str:
    with pytest.raises(FleetError) as exc:
        load(tmp_path, text)
    return str(exc.value)


# -- the schema -----------------------------------------------------------------------------------
def test_networks_parse_and_default_sysids_count_within_each_network(tmp_path):
    vs = (("A", "n1", None), ("B", "n2", None), ("C", "n1", None), ("D", None, None))
    f = load(tmp_path, fleet_text(vehicles=vs))
    assert [n.name for n in f.networks] == ["n1", "n2"]
    assert [(v.name, v.network, v.sysid) for v in f.vehicles] == [
        ("A", 0, 1),
        ("B", 1, 1),
        ("C", 0, 2),
        ("D", 0, 3),  # no network named: the first
    ]
    cfg = station_config(f)
    assert cfg.networks == ("n1", "n2")
    assert [(v.network, v.sysid) for v in cfg.vehicles] == [(0, 1), (1, 1), (0, 2), (0, 3)]


def test_no_networks_is_one_network_keyed_by_sysid(repo_root):
    f = load_fleet(repo_root / "examples" / "paper-ideal.toml")
    assert f.networks == () and {v.network for v in f.vehicles} == {0}
    assert station_config(f).networks == ()
    assert [vehicle_key(0, v.sysid) for v in f.vehicles] == [v.sysid for v in f.vehicles]


def test_the_same_sysid_in_two_networks_is_fine(tmp_path):
    f = load(tmp_path, fleet_text(vehicles=(("A", "n1", 7), ("B", "n2", 7))))
    assert [v.sysid for v in f.vehicles] == [7, 7]


def test_a_duplicate_sysid_within_a_network_is_refused_at_its_key_and_line(tmp_path):
    text = fleet_text(vehicles=(("A", "n1", 7), ("B", "n2", 7), ("C", "n1", 7)))
    msg = refused(tmp_path, text)
    line = next(
        k
        for k, ln in enumerate(text.splitlines(), 1)
        if ln == "sysid = 7" and k > text.splitlines().index('name = "C"')
    )
    assert f"fleet.toml:{line}: " in msg
    assert "[[vehicle]] #3 sysid: duplicate sysid 7 in network 'n1'" in msg


@pytest.mark.parametrize(
    ("networks", "vehicles", "extra", "needle"),
    [
        (
            ("n1", "n2"),
            (("A", "n3", None),),
            "",
            "[[vehicle]] #1 network: no [[network]] named 'n3' (networks: n1, n2)",
        ),
        ((), (("A", "n1", None),), "", "no [[network]] named 'n1' (the file names no networks)"),
        (("n1", "n1"), (("A", None, None),), "", "[[network]] #2 name: duplicate network name 'n1'"),
    ],
)
def test_network_names_are_checked(tmp_path, networks, vehicles, extra, needle):
    assert needle in refused(tmp_path, fleet_text(networks, vehicles, extra))


def test_a_listen_url_must_be_a_udpin_socket_and_not_shared(tmp_path):
    text = fleet_text().replace('name = "n1"', 'name = "n1"\nlisten = "udpout:127.0.0.1:14550"')
    assert "[[network]] #1 listen: " in refused(tmp_path, text) and "udpin:" in refused(tmp_path, text)
    same = fleet_text().replace('name = "n1"', 'name = "n1"\nlisten = "udpin:127.0.0.1:14550"')
    same = same.replace('name = "n2"', 'name = "n2"\nlisten = "udpin:127.0.0.1:14550"')
    assert "[[network]] #2 listen: 'udpin:127.0.0.1:14550' is already network 'n1''s" in refused(
        tmp_path, same
    )
    anyport = fleet_text().replace('name = "n1"', 'name = "n1"\nlisten = "udpin:127.0.0.1:0"')
    anyport = anyport.replace('name = "n2"', 'name = "n2"\nlisten = "udpin:127.0.0.1:0"')
    assert [n.listen for n in load(tmp_path, anyport).networks] == ["udpin:127.0.0.1:0"] * 2


def test_past_250_vehicles_one_network_says_to_split(tmp_path):
    vs = tuple((f"V{k}", None, None) for k in range(251))
    msg = refused(tmp_path, fleet_text((), vs))
    assert "[[vehicle]] #251 sysid: the default (its place + 1) is past 250" in msg and "[[network]]" in msg
    f = load(tmp_path, fleet_text(("n1", "n2"), tuple((f"V{k}", f"n{k % 2 + 1}", None) for k in range(300))))
    assert max(v.sysid for v in f.vehicles) == 150 and len({(v.network, v.sysid) for v in f.vehicles}) == 300


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ('mode = "mavlink"', '[link] mode: "radio" models one radio network'),
        ('[guidance]\nwhere = "onboard"\n', '[guidance] where: "onboard" needs one network'),
    ],
)
def test_what_several_networks_do_not_do_yet_is_refused(tmp_path, extra, needle):
    text = fleet_text()
    if extra.startswith("mode"):
        text = text.replace(extra, 'mode = "radio"')
    else:
        table, line = extra.strip().split("\n")
        text = text.replace(f"{table}\n", f"{table}\n{line}\n", 1)
    assert needle in refused(tmp_path, text)


def test_signing_with_several_networks_is_refused(tmp_path):
    key = tmp_path / "key"
    key.write_text("00112233445566778899aabbccddeeff" * 2)
    key.chmod(0o600)
    text = fleet_text() + f'[signing]\nkey_file = "{key}"\n'
    assert "[signing]: signing is for one network" in refused(tmp_path, text)


def test_a_url_shared_by_two_networks_is_refused_and_port_0_opens_one_socket_each(tmp_path):
    cfg = station_config(load(tmp_path, fleet_text()))
    with pytest.raises(rs.RealtimeError, match="would carry the vehicles of networks n1, n2"):
        rs.open_ports(cfg, {"A": "udpin:127.0.0.1:45999", "B": "udpin:127.0.0.1:45999"})
    ports = rs.open_ports(cfg, rs.resolve_urls(cfg, {}, "udpin:127.0.0.1:0"))
    try:
        assert [(p.network, p.names, p.keys) for p in ports] == [(0, ["A"], [1]), (1, ["B"], [257])]
        assert ports[0].transport.endpoint != ports[1].transport.endpoint
    finally:
        for p in ports:
            p.transport.close()


# -- the station on two networks, end to end ------------------------------------------------------
def _address(port) -> tuple[str, int]:
    host, number = port.transport.endpoint.removeprefix("udp:").rsplit(":", 1)
    return host, int(number)


def test_two_networks_same_sysid_each_vehicle_gets_its_own_setpoints(tmp_path):
    """A on network n1 and B on network n2, both sysid 1, each a socket of its own sending to
    its network's station socket: both are bound and LIVE, and every SET_ATTITUDE_TARGET either
    receives is addressed to sysid 1 and carries the commands the station computed for it, not
    for the other (their positions differ, so their commands do)."""
    f = load(tmp_path, fleet_text(vehicles=(("A", "n1", 1), ("B", "n2", 1))))
    cfg = station_config(f)
    ports = rs.open_ports(
        cfg, rs.resolve_urls(cfg, {}, None, {0: "udpin:127.0.0.1:0", 1: "udpin:127.0.0.1:0"})
    )
    t0 = time.monotonic() + 0.3
    params = rs.RealtimeParams(
        duration_s=4.0,
        status_every_s=0.0,
        start_wall_s=t0,
        clock_offset_s=0.0,
        request_position_rate=False,
    )
    st = rs.RealtimeStation(cfg, ports, params, tmp_path / "out", stream=io.StringIO())
    st.start_at(t0)
    commands: dict[int, list] = {}  # station time of an update (ms) -> (psi, U) per vehicle index

    def hook(station, step, now_s):
        commands[round(now_s * 1000)] = [
            (float(step.commands.psi_rad[i]), float(step.commands.U_mps[i])) for i in range(2)
        ]

    st.update_hooks.append(hook)
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    got: list[list] = [[], []]
    record = {}
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
            s.settimeout(0.01)
        runner = threading.Thread(target=lambda: record.setdefault("r", st.run()))
        runner.start()
        codecs = [wire.WireCodec(1, 1, 2) for _ in range(2)]  # sysid 1 on both networks
        parsers = [wire.WireCodec(0, 0, 2) for _ in range(2)]
        hb = wire.heartbeat_fields(armed=True, guided=True, failsafe=False)
        offsets = [v.offset_m for v in cfg.vehicles]
        next_send = 0.0
        while runner.is_alive():
            now = time.monotonic() - t0
            if now >= next_send:
                for k in range(2):
                    c = codecs[k]
                    ned = (
                        cfg.centre0_m[0] + 12.5 * max(now, 0.0) + offsets[k][0],
                        offsets[k][1],
                        cfg.centre0_m[2],
                    )
                    lat, lon, alt = wire.ned_to_geodetic(ned, cfg.origin_lla)
                    pos = wire.GlobalPosition(
                        time_s=max(now, 0.0),
                        lat_deg=lat,
                        lon_deg=lon,
                        alt_m=alt,
                        relative_alt_m=-ned[2],
                        vel_ned_mps=(12.5, 0.0, 0.0),
                        course_rad=0.0,
                    )
                    frames = c.pack(c.mav.heartbeat_encode(**hb)) + c.pack(pos.encode(c.mav))
                    socks[k].sendto(frames, _address(ports[k]))
                next_send = now + 0.25
            for k in range(2):
                try:
                    data = socks[k].recv(65536)
                except (TimeoutError, BlockingIOError):
                    continue
                got[k].extend(parsers[k].parse(data))
        runner.join()
    finally:
        for s in socks:
            s.close()
        st.close()
    ground = record["r"].link["ground"]
    assert {n: (v["network"], v["sysid"], v["link_state"]) for n, v in ground["vehicles"].items()} == {
        "A": ("n1", 1, "LIVE"),
        "B": ("n2", 1, "LIVE"),
    }
    assert ground["counters"]["foreign_source_frames"] == 0 and ground["counters"]["unknown_sysid"] == 0
    for k in range(2):
        sps = [m for m in got[k] if m.get_type() == "SET_ATTITUDE_TARGET"]
        assert len(sps) >= 3, f"vehicle {k} got {len(sps)} setpoints"
        matched = 0
        for m in sps:
            assert m.target_system == 1
            sp = wire.Setpoint.from_msg(m)
            want = commands.get(round(sp.time_s * 1000))
            if want is None:
                continue
            psi = sp.euler_rad()[2]
            mine, other = want[k][0], want[1 - k][0]
            assert abs(math.remainder(psi - mine, 2 * math.pi)) < 1e-3
            if abs(math.remainder(mine - other, 2 * math.pi)) > 1e-2:
                matched += 1  # a setpoint that could only be this vehicle's
        assert matched >= 1
