"""The ground's MAVLink endpoint (gcs/ground_endpoint.py) against real vehicle endpoints.

An in-memory pair (h11's ConnectionPair idea): a real ``VehicleBatch`` with one
``firmware_model.firmware.endpoint.VehicleEndpoint`` per vehicle and the ``GroundEndpoint``, joined by
byte queues with optional one-way delays and drops; no sockets, no clock. The ground's clock may
be offset from the vehicles' to exercise the time-of-validity mapping.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
from firmware_model.firmware.servo_design import design_servo
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from gcs.formation import FormationGuidance
from gcs.ground_endpoint import GroundEndpoint, GroundParams
from gcs.guidance import AttitudeCommands
from gcs.link_state import LinkState
from hil.compose import station_config
from hil.fleet import FleetError, load_fleet, parse_fleet
from link import wire
from link.wire import mavlink

ORIGIN = (35.0, 139.0, 0.0)


@pytest.fixture(scope="module")
def design():
    return design_servo(100.0)


class Pair:
    """Ground + n vehicles over in-memory queues. Ground time = vehicle time + ``offset_s``."""

    def __init__(
        self,
        design,
        n=2,
        ground_params=None,
        endpoint_params=None,
        offset_s=0.0,
        delay_down=lambda k: 0.0,
        seed=3,
        phases_s=None,
    ):
        init = [
            InitialCondition(pos_ned_m=(10.0 * i, 5.0 * i, -100.0), heading_rad=0.1 * i) for i in range(n)
        ]
        self.fleet = VehicleBatch(
            init, VehicleParams(origin_lla=ORIGIN), np.random.default_rng(seed), design=design
        )
        ep = endpoint_params or EndpointParams()
        self.sysids = [11 + i for i in range(n)]
        phases_s = phases_s or [0.0] * n  # like vehicles booted at different times (streams at a rate)
        self.eps = [
            VehicleEndpoint(self.fleet, i, s, 2, ep, now_s=phases_s[i]) for i, s in enumerate(self.sysids)
        ]
        self.offset_s = offset_s
        gp = ground_params or GroundParams(clock_offset_s=offset_s)
        self.ground = GroundEndpoint(
            [(f"V{i}", s) for i, s in enumerate(self.sysids)], ORIGIN, gp, now_s=self.ground_now
        )
        self.delay_down = delay_down
        self.down: deque = deque()  # (due ground time, bytes)
        self.k = [0] * n  # outputs per vehicle (the argument of delay_down)
        self.uplink_open = [True] * n
        self.downlink_open = [True] * n
        self.sent: list = []  # (ground time, key, message) everything the ground sent
        self.codec = wire.WireCodec(0, 0)

    @property
    def ground_now(self) -> float:
        return self.fleet.time_s + self.offset_s

    def deliver_up(self, out: dict) -> None:
        for key, data in out.items():
            for m in self.codec.parse(data):
                self.sent.append((self.ground_now, key, m))
            for i, ep in enumerate(self.eps):
                if self.uplink_open[i] and key in (0, ep.sysid):
                    ep.receive(data, self.fleet.time_s)

    def step(self, commands=None) -> None:
        now = self.ground_now
        while self.down and self.down[0][0] <= now + 1e-12:
            self.ground.receive(self.down.popleft()[1], now)
        self.deliver_up(self.ground.poll(now))
        if commands is not None:
            self.deliver_up(commands(now))
        for i, ep in enumerate(self.eps):
            out = ep.poll(self.fleet.time_s)
            if out and self.downlink_open[i]:
                self.down.append((now + self.delay_down(self.k[i]), out))
                self.down = deque(sorted(self.down, key=lambda item: item[0]))
                self.k[i] += 1
        self.fleet.tick()

    def run(self, duration_s: float, commands=None) -> None:
        for _ in range(round(duration_s / self.fleet.dt_s)):
            self.step(commands)

    def sent_of(self, kind: str, key=None) -> list:
        return [(t, k, m) for t, k, m in self.sent if m.get_type() == kind and (key is None or k == key)]


def station_commands(pair, station):
    def commands(now):
        pair.ground.feed_station(station)
        if not station.ready:
            return {}
        return pair.ground.commands(station.guidance(pair.ground.formation_time(now)), now)

    return commands


# -- heartbeat and the mode switch ---------------------------------------------------------------
def test_heartbeat_at_one_hz_as_a_ground_station(design):
    p = Pair(design)
    p.run(3.02)
    hb = p.sent_of("HEARTBEAT")
    assert [round(t, 6) for t, _, _ in hb] == [0.0, 1.0, 2.0, 3.0]
    for _, key, m in hb:
        assert key == 0  # to every vehicle
        assert (m.get_srcSystem(), m.get_srcComponent()) == (wire.GCS_SYSID, wire.GCS_COMPID) == (255, 190)
        assert m.type == mavlink.MAV_TYPE_GCS
    assert all(ep.last_gcs_heartbeat_s is not None for ep in p.eps)


def test_mode_switch_goes_only_to_heard_vehicles_and_is_retried_until_acknowledged(design):
    p = Pair(design, ground_params=GroundParams(clock_offset_s=0.0, engage_together=False))
    p.downlink_open = [False, False]
    p.run(2.5)
    assert p.sent_of("COMMAND_LONG") == []  # nobody heard: no radio time spent on anyone
    p.downlink_open = [True, False]
    p.uplink_open = [False, False]  # V0 is heard but does not hear us
    p.run(3.0)
    reqs = p.sent_of("COMMAND_LONG", key=p.sysids[0])
    times = [t for t, _, _ in reqs]
    assert len(reqs) == 3 and np.allclose(np.diff(times), 1.0)
    for k, (_, _, m) in enumerate(reqs):
        assert (m.target_system, m.target_component, m.command) == (
            p.sysids[0],
            1,
            mavlink.MAV_CMD_DO_SET_MODE,
        )
        assert m.param1 == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and m.param2 == wire.CUSTOM_MODE_GUIDED
        assert m.confirmation == k
    assert not p.sent_of("COMMAND_LONG", key=p.sysids[1])  # V1 still unheard
    p.uplink_open = [True, True]
    p.run(2.0)
    v0 = p.ground.vehicles[0]
    assert v0.engaged and p.eps[0].guided
    assert v0.mode_acks == {mavlink.MAV_RESULT_ACCEPTED: 1}
    assert v0.status.guided and v0.status.mode_name == "GUIDED"
    n = len(p.sent_of("COMMAND_LONG", key=p.sysids[0]))
    p.run(3.0)  # no setpoints: the vehicle's command-loss failsafe, which setpoints clear
    assert v0.status.failsafe and v0.state is LinkState.FAILSAFE
    assert len(p.sent_of("COMMAND_LONG", key=p.sysids[0])) == n  # done: no more requests


def test_guided_is_asked_of_no_vehicle_until_every_vehicle_has_reported(design):
    """engage_together (the default): a vehicle switched before the station can guide the whole
    fleet would sit in GUIDED without setpoints and reach its command-loss failsafe."""
    p = Pair(design)
    p.downlink_open = [True, False]  # V1 unheard: the station cannot guide the fleet yet
    p.run(3.0)
    assert p.sent_of("COMMAND_LONG") == [] and not p.eps[0].guided
    p.downlink_open = [True, True]
    p.run(1.5)
    for k, sid in enumerate(p.sysids):
        reqs = p.sent_of("COMMAND_LONG", key=sid)
        assert reqs and all(m.command == mavlink.MAV_CMD_DO_SET_MODE for _, _, m in reqs)
        assert min(t for t, _, _ in reqs) >= 3.0 and p.eps[k].guided


def test_a_heartbeat_showing_guided_ends_the_switch_without_any_request(design):
    p = Pair(design, endpoint_params=EndpointParams(initial_mode="GUIDED"))
    p.run(1.5)
    assert all(v.engaged for v in p.ground.vehicles)
    # V0's first heartbeat comes with its first frames: never asked. V1's comes half a second
    # after its first position (the endpoint's stagger): asked once, then its heartbeat ends it.
    assert p.sent_of("COMMAND_LONG", key=p.sysids[0]) == []
    assert len(p.sent_of("COMMAND_LONG", key=p.sysids[1])) == 1


# -- reports ---------------------------------------------------------------------------------------
def test_positions_become_reports_in_local_ned_at_their_fix_time(design):
    p = Pair(design)
    station = FormationGuidance(
        station_config(load_fleet())
    )  # any 3-vehicle station; we only read its reports
    p.run(1.05)  # the pipe delivers at the next tick: the 1.0 s fix has arrived, 1.2 s not yet
    for i, v in enumerate(p.ground.vehicles):
        fix = p.fleet.latest_fix(i)
        r = v.report
        assert v.state is LinkState.LIVE
        # GLOBAL_POSITION_INT resolution: 1e-7 deg (1.1 cm), 1 mm altitude, 1 cm/s, 1 ms
        np.testing.assert_allclose(r.pos_ned_m, fix.pos_ned_m, atol=0.012)
        np.testing.assert_allclose(r.vel_ned_mps, fix.vel_ned_mps, atol=0.0051)
        assert r.time_station_s == pytest.approx(fix.time_s, abs=5e-4)
    assert p.ground.feed_station(station) == 2
    assert p.ground.feed_station(station) == 0  # only new reports are handed on
    np.testing.assert_allclose(station.report_time[:2], [v.report.time_station_s for v in p.ground.vehicles])


def test_estimated_offset_is_the_smallest_delay_and_the_first_vehicle_sets_the_epoch(design):
    gp = GroundParams(clock_offset_s=None, clock_probes=0)  # from the position reports alone
    p = Pair(design, ground_params=gp, offset_s=100.0, delay_down=lambda k: 0.03 + 0.02 * (k % 3))
    p.run(4.0)
    for v in p.ground.vehicles:
        # min over samples of (rx - boot) = true offset + smallest delay (30 ms; 50, 70 ms too)
        assert v.offset_s == pytest.approx(100.03, abs=1e-6)
    assert p.ground.epoch_s == p.ground.vehicles[0].offset_s
    # formation time is the vehicles' time minus the common smallest delay (the bias, documented)
    assert p.ground.formation_time(p.ground_now) == pytest.approx(p.fleet.time_s - 0.03, abs=1e-6)


def test_clock_probes_give_one_offset_to_vehicles_on_one_clock(design):
    """Rate-driven streams at different phases send fixes of different ages: the position-only
    estimate then differs per vehicle (here by 0.15 s), the ATTITUDE probes do not."""
    ep = EndpointParams(position_rate_hz=1.0)
    runs = {}
    for probes in (0, 3):
        p = Pair(
            design,
            ground_params=GroundParams(clock_offset_s=None, clock_probes=probes),
            offset_s=20.0,
            endpoint_params=ep,
            phases_s=[0.0, 0.55],
            delay_down=lambda k: 0.05,
        )
        p.run(4.0)
        runs[probes] = [v.offset_s for v in p.ground.vehicles]
        if probes:
            probes_sent = [
                m for _, _, m in p.sent_of("COMMAND_LONG") if m.command == mavlink.MAV_CMD_REQUEST_MESSAGE
            ]
            assert len(probes_sent) == 2 * probes and all(
                m.param1 == mavlink.MAVLINK_MSG_ID_ATTITUDE for m in probes_sent
            )
            assert all(v.probe_samples == probes for v in p.ground.vehicles)
    assert runs[0][1] - runs[0][0] == pytest.approx(0.15, abs=1e-6)  # fix 0.15 s old when sent
    assert runs[3] == [pytest.approx(20.05, abs=1e-6)] * 2  # the link's 50 ms, for both


def test_a_reboot_restarts_the_offset_estimate(design):
    gp = GroundParams(clock_offset_s=None, clock_probes=0)
    p = Pair(design, n=1, ground_params=gp, offset_s=50.0)
    p.run(3.0)
    assert p.ground.vehicles[0].offset_s == pytest.approx(50.01, abs=1e-6)  # the pipe's one tick
    later = p.ground_now
    # a vehicle whose time_boot starts again at 0 s while the ground clock runs on; the jump
    # back and two consistent reports after it confirm the reboot (gcs/plausibility.py)
    codec = wire.WireCodec(p.sysids[0], 1)
    for k in range(3):
        boot = 0.2 + 0.2 * k
        frame = codec.pack(
            wire.GlobalPosition(boot, 35.0, 139.0, 100.0, 100.0, (12.5, 0, 0), 0.0).encode(codec.mav)
        )
        p.ground.receive(frame, later + 0.2 * k)
        assert (p.ground.vehicles[0].new_timelines == 1) == (k == 2)
    assert p.ground.vehicles[0].offset_s == pytest.approx(later - 0.2)


# -- setpoints ---------------------------------------------------------------------------------------
class _Step:
    def __init__(self, U, phi, theta, psi):
        self.commands = AttitudeCommands(np.array(U), np.array(phi), np.array(theta), np.array(psi))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(9.0, 17.0),
            st.floats(-0.5, 0.5),
            st.floats(-0.25, 0.25),
            st.floats(-math.pi + 1e-3, math.pi),
        ),
        min_size=2,
        max_size=2,
    )
)
def test_setpoints_carry_the_commands_through_the_wire_contract(design, cmds):
    g = GroundEndpoint([("A", 4), ("B", 9)], ORIGIN)
    U, phi, theta, psi = (list(x) for x in zip(*cmds))
    out = g.commands(_Step(U, phi, theta, psi), 2.5)
    assert set(out) == {4, 9}
    codec = wire.WireCodec(0, 0)
    for i, sysid in enumerate((4, 9)):
        (m,) = codec.parse(out[sysid])
        assert m.get_type() == "SET_ATTITUDE_TARGET"
        assert (m.target_system, m.target_component) == (sysid, wire.VEHICLE_COMPID)
        assert m.type_mask == wire.TYPEMASK_BODY_RATES_IGNORE == 7
        assert m.time_boot_ms == 2500
        e = wire.quaternion_to_euler(m.q)
        assert e[0] == pytest.approx(phi[i], abs=1e-5) and e[1] == pytest.approx(theta[i], abs=1e-5)
        assert math.remainder(e[2] - psi[i], 2 * math.pi) == pytest.approx(0.0, abs=1e-5)
        assert m.thrust == pytest.approx(wire.airspeed_to_thrust(U[i]), abs=1e-7)
        assert wire.thrust_to_airspeed(m.thrust) == pytest.approx(U[i], abs=1e-5)


def test_a_guided_vehicle_flies_the_setpoints(design):
    p = Pair(design)
    cmds = {"U": [14.0, 10.0], "psi": [0.5, -0.4]}
    step = _Step(cmds["U"], [0.1, -0.1], [0.0, 0.02], cmds["psi"])
    p.run(1.0)
    p.run(0.5, commands=lambda now: p.ground.commands(step, now))
    assert all(ep.guided for ep in p.eps)
    for i in range(2):
        U, _phi, _theta, psi = p.fleet.setpoint(i)
        assert (U, psi) == pytest.approx((cmds["U"][i], cmds["psi"][i]), abs=1e-5)
        assert p.eps[i].counters["setpoint_not_guided"] == 0  # the switch came first


# -- link states ---------------------------------------------------------------------------------
def test_stale_at_the_timeout_and_live_again_on_the_next_report(design):
    p = Pair(design, ground_params=GroundParams(clock_offset_s=0.0, stale_after_s=0.7))
    p.run(1.0)
    v = p.ground.vehicles[1]
    assert v.state is LinkState.LIVE
    p.downlink_open = [True, False]
    last = v.last_position_rx_s
    assert p.ground.next_event_s() <= last + 0.7 + 1e-6  # the deadline is an event
    p.run(1.0)
    assert v.state is LinkState.STALE and p.ground.vehicles[0].state is LinkState.LIVE
    t_stale = v.link.history[-1][0]
    assert last + 0.7 < t_stale <= last + 0.7 + p.fleet.dt_s + 1e-9
    p.downlink_open = [True, True]
    p.run(0.5)
    assert v.state is LinkState.LIVE


def test_failsafe_follows_the_vehicles_heartbeat_and_clears_on_setpoints(design):
    p = Pair(design)
    station = FormationGuidance(station_config(parse_fleet(_two_vehicle_fleet())))
    commands = station_commands(p, station)
    p.run(2.0, commands)
    assert all(ep.guided and not ep.failsafe for ep in p.eps)
    p.run(4.0)  # setpoints stop: the vehicles' command-loss failsafe (2 s), told by HEARTBEAT
    assert all(ep.failsafe for ep in p.eps)
    assert all(v.state is LinkState.FAILSAFE for v in p.ground.vehicles)
    assert any("Failsafe" in text for _, _, text in p.ground.vehicles[0].statustexts)
    p.run(2.5, commands)
    assert not any(ep.failsafe for ep in p.eps)
    assert all(v.state is LinkState.LIVE for v in p.ground.vehicles)
    names = [(a.name, b.name) for _, a, _, b in p.ground.vehicles[0].link.history]
    assert names == [("UNKNOWN", "LIVE"), ("LIVE", "FAILSAFE"), ("FAILSAFE", "LIVE")]


def _two_vehicle_fleet() -> dict:
    return {
        "fleet": {
            "duration_s": 30.0,
            "origin": {"lat_deg": ORIGIN[0], "lon_deg": ORIGIN[1], "alt_m": ORIGIN[2]},
        },
        "formation": {
            "C_h": 2.0,
            "C_e": 1.0,
            "L_e": 1.0,
            "C_r": 2.0,
            "L_r": 2.0,
            "mu": 0.0,
            "rho_d": 5.0,
            "T": [1.0, 0.0],
            "euler_deg": [0.0, 0.0, 0.0],
            "speed_mps": 12.5,
            "course_deg": 0.0,
            "centre_m": [0.0, 0.0, -100.0],
        },
        "vehicle": [
            {"name": "V0", "sysid": 11, "position_m": [0.0, 0.0, 0.0]},
            {"name": "V1", "sysid": 12, "position_m": [10.0, 5.0, 0.0]},
        ],
    }


# -- bad input ------------------------------------------------------------------------------------
def test_bad_bytes_are_counted_and_valid_frames_around_them_still_work(design):
    p = Pair(design, n=1)
    p.run(0.3)
    codec = wire.WireCodec(p.sysids[0], 1)
    mav = codec.mav
    fix = p.fleet.latest_fix(0)  # a plausible next report: just after the latest fix, where it was
    lat, lon, alt = wire.ned_to_geodetic(fix.pos_ned_m, ORIGIN)
    good = codec.pack(
        wire.GlobalPosition(fix.time_s + 0.05, lat, lon, alt, alt, (12.0, 1.0, 0.0), 0.1).encode(mav)
    )
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    data = b"\x00garbage\xfe\x03" + bytes(bad_crc) + good[:15] + good + b"\xfd\x09"
    g = p.ground
    g.receive(data, p.ground_now)
    c = g.counters
    assert c["garbage_bytes"] > 0 and c["crc_errors"] + c["truncated_frames"] >= 2
    assert g.vehicles[0].report.boot_s == pytest.approx(fix.time_s + 0.05)


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_raise(data):
    g = GroundEndpoint([("A", 1), ("B", 2)], ORIGIN)
    g.receive(data, 1.0)
    g.poll(1.5)
    c = g.counters
    # no byte is garbage twice, and valid frames do not overlap: the shortest (MAVLink 1, empty
    # payload) is 8 bytes, so no more of them than fit in the input
    assert c["garbage_bytes"] <= len(data)
    assert c["frames_ok"] <= len(data) // 8
    if c["frames_ok"] == 0:  # nothing valid heard: nothing believed
        assert all(v.report is None for v in g.vehicles) and c["positions"] == c["heartbeats"] == 0


def test_unknown_sysids_are_counted_and_the_ground_radios_status_is_kept():
    g = GroundEndpoint([("A", 1)], ORIGIN)
    other = wire.WireCodec(77, 1)
    radio = wire.WireCodec(51, 68)
    g.receive(other.pack(other.mav.heartbeat_encode(**wire.heartbeat_fields(True, False, False))), 0.1)
    g.receive(radio.pack(radio.mav.radio_status_encode(200, 190, 90, 30, 31, 2, 0)), 0.2)
    assert g.counters["unknown_sysid"] == 1
    assert g.radio_status == {
        "rssi": 200,
        "remrssi": 190,
        "txbuf": 90,
        "noise": 30,
        "remnoise": 31,
        "rxerrors": 2,
        "fixed": 0,
    }
    assert g.vehicles[0].state is LinkState.UNKNOWN and g.vehicles[0].heard_s is None


def test_mavlink1_ground_sends_v1_frames():
    g = GroundEndpoint([("A", 1)], ORIGIN, GroundParams(mavlink_version=1))
    out = g.poll(0.0)
    assert out[0][0] == mavlink.PROTOCOL_MARKER_V1


# -- stream requests ---------------------------------------------------------------------------------
def test_position_stream_requests_are_staggered_and_retried_until_acknowledged(design):
    p = Pair(design, n=3, ground_params=GroundParams(clock_offset_s=0.0, request_position_rate_hz=1.0))
    p.uplink_open = [False, True, True]
    p.run(2.7)
    reqs = [
        (t, k, m)
        for t, k, m in p.sent_of("COMMAND_LONG")
        if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    ]
    by = {s: [round(t, 6) for t, k, _ in reqs if k == s] for s in p.sysids}
    assert by[p.sysids[1]] == [pytest.approx(1 / 3, abs=0.011)]  # acknowledged at once
    assert by[p.sysids[2]] == [pytest.approx(2 / 3, abs=0.011)]
    # V0: asked as soon as heard, then retried on its slot's grid (whole periods)
    assert by[p.sysids[0]] == [pytest.approx(0.01), pytest.approx(1.0), pytest.approx(2.0)]
    for _, _, m in reqs:
        assert m.param1 == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT and m.param2 == 1e6
    v1 = p.ground.vehicles[1]
    assert v1.stream_done and v1.stream_result == mavlink.MAV_RESULT_ACCEPTED
    n_before = v1.rx_types["GLOBAL_POSITION_INT"]
    p.run(3.0)
    assert v1.rx_types["GLOBAL_POSITION_INT"] - n_before == 3  # now 1 Hz instead of 5


# -- parameters and the [link] table ----------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"stale_after_s": 0.0}, "ground.stale_after_s"),
        ({"heartbeat_rate_hz": float("nan")}, "ground.heartbeat_rate_hz"),
        ({"mavlink_version": 3}, "ground.mavlink_version"),
        ({"request_position_rate_hz": -1.0}, "ground.request_position_rate_hz"),
        ({"clock_probes": 1.5}, "ground.clock_probes"),
    ],
)
def test_bad_ground_parameters_name_themselves(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GroundParams(**kwargs)


def test_a_fleet_file_with_a_bad_link_mode_fails_at_load(repo_root):
    import tomllib

    data = tomllib.loads((repo_root / "examples" / "paper-ideal.toml").read_text())
    data["link"] = {"mode": "radioo"}
    with pytest.raises(FleetError, match=r"\[link\] mode: must be one of"):
        parse_fleet(data, "paper.toml")
    data["link"] = {"ber": 0.0}  # no mode: the table is link/'s alone, as before
    parse_fleet(data, "paper.toml")


# -- the timer heap (gcs/due_index.py) -------------------------------------------------------------
def _scanned_next_event_s(g) -> float:
    """next_event_s as the full scan over every vehicle computed it before the timer heap."""
    all_reported = all(v.last_position_rx_s is not None for v in g.vehicles)
    t = g.handshake.next_heartbeat_s
    for v in g.vehicles:
        if g.mode_rule.wants_guided(v, all_reported):
            t = min(t, v.mode.next_s)
        if v.heard_s is not None:
            t = min(t, v.stream.next_s)
            if g.handshake.probing and v.probe_samples < g.params.clock_probes:
                t = min(t, v.probe.next_s)
        if v.link.state is LinkState.LIVE:
            t = min(t, v.last_position_rx_s + g.params.stale_after_s + 1e-9)
    return max(t, g.now_s)


def test_timer_heap_answers_as_the_full_scan_through_drops_takeovers_and_stale_links(design):
    """Each tick, the heap's next_event_s equals the scan over every vehicle, while links drop
    and come back (retries, stale timeouts), a vehicle is taken over and handed back, and the
    clock probes run (no known clock offset)."""
    rng = np.random.default_rng(7)
    p = Pair(
        design, n=5, ground_params=GroundParams(clock_offset_s=None), phases_s=[0.0, 0.13, 0.41, 0.07, 0.77]
    )
    p.downlink_open = [False] * 5
    checked = 0
    states = set()
    for k in range(1500):  # 15 s at 100 Hz
        t = k * p.fleet.dt_s
        if k % 50 == 0:
            p.downlink_open = [bool(x) for x in rng.random(5) < (0.2 if t < 3.0 else 0.8)]
            p.uplink_open = [bool(x) for x in rng.random(5) < 0.7]
        if k == 600:
            p.ground.take_over(2, "operator")
        if k == 900:
            p.ground.hand_back(2)
        assert p.ground.next_event_s() == _scanned_next_event_s(p.ground), f"tick {k}"
        p.step()
        states.update(v.link.state for v in p.ground.vehicles)
        checked += 1
    assert checked == 1500
    # the run went through what the timers are for: a live link went stale, a stream request
    # was answered, the mode request was retried
    assert LinkState.LIVE in states and len(states) > 2, states
    assert any(v.stream.next_s == math.inf for v in p.ground.vehicles)
    assert len(p.sent_of("COMMAND_LONG")) > 5


def test_a_poll_with_nothing_due_looks_at_no_vehicle(design, monkeypatch):
    """With every vehicle heard and its requests answered, a poll between heartbeats hands the
    handshake no vehicle at all: the turn's cost does not grow with the fleet."""
    p = Pair(design, n=4)
    p.run(3.5)
    g = p.ground
    seen = []
    real = g.handshake.requests

    def requests(now_s, all_reported, out, vehicles=None):
        seen.append(None if vehicles is None else list(vehicles))
        return real(now_s, all_reported, out, vehicles)

    monkeypatch.setattr(g.handshake, "requests", requests)
    now = p.ground_now
    nxt = g.next_event_s()
    assert nxt > now
    g.poll(now + 0.5 * (nxt - now))
    assert seen == [[]]


def test_take_changed_names_every_vehicle_whose_link_state_or_engagement_changed(design):
    """What the real-time station's status lines scan instead of the whole fleet each turn."""
    p = Pair(design, n=3, ground_params=GroundParams(clock_offset_s=0.0, engage_together=False))
    g = p.ground
    p.downlink_open = [True, False, True]
    seen = {v.index: (v.state, v.engaged) for v in g.vehicles}
    for _ in range(600):  # 6 s: two vehicles heard and engaged; then vehicle 2 goes quiet
        if p.fleet.time_s > 3.0:
            p.downlink_open[2] = False
        p.step()
        named = {v.index for v in g.take_changed()}
        for v in g.vehicles:
            now = (v.state, v.engaged)
            if now != seen[v.index]:
                assert v.index in named, (p.fleet.time_s, v.index, seen[v.index], now)
            seen[v.index] = now
    assert g.vehicles[0].engaged and g.vehicles[2].engaged and not g.vehicles[1].engaged
    assert g.vehicles[2].state is not LinkState.LIVE  # it went stale: a timed change
    assert 1 not in {v.index for v in g.take_changed()}
