"""Routes and identities, the GUIDED re-request rule, plausibility gates.

Each test first plays the attack or fault (a forged or misrouted frame, a restarted vehicle, a
forged report), then checks the station's answer.
The ground runs against real vehicle endpoints over the in-memory ``Pair`` of
``test_ground_vehicle_pair.py`` (no sockets, no clock); the firmware-model's udpin binding runs
over real loopback UDP.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.firmware.endpoint import EndpointParams, VehicleEndpoint
from firmware_model.runner import RealtimeRunner, RunnerParams
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from gcs.formation import FormationGuidance
from gcs.ground_endpoint import GroundEndpoint, GroundParams
from gcs.link_state import LinkState
from gcs.plausibility import PlausibilityParams, ReportGate
from hil.compose import station_config
from hil.fleet import parse_fleet
from link import wire
from link.peer_binding import ACCEPT, BOUND, FOREIGN, REBIND_AFTER_S, REBOUND, UNBOUND, PeerBinding
from link.transports import open_transport
from link.wire import mavlink
from tests.hil.test_ground_vehicle_pair import ORIGIN, Pair, _two_vehicle_fleet, station_commands

GUIDED, CRUISE, LOITER = wire.CUSTOM_MODE_GUIDED, wire.CUSTOM_MODE_CRUISE, wire.CUSTOM_MODE_LOITER


@pytest.fixture(scope="module")
def design():
    from firmware_model.firmware.servo_design import design_servo

    return design_servo(100.0)


def _flying_pair(design, **kw):
    """A two-vehicle pair flown by a station until both are GUIDED; returns (pair, commands)."""
    p = Pair(design, **kw)
    commands = station_commands(p, FormationGuidance(station_config(parse_fleet(_two_vehicle_fleet()))))
    p.run(2.0, commands)
    assert all(ep.guided and not ep.failsafe for ep in p.eps)
    return p, commands


def _mode_requests(p, sysid, since_s=-math.inf):
    return [
        m
        for t, _, m in p.sent_of("COMMAND_LONG", key=sysid)
        if m.command == mavlink.MAV_CMD_DO_SET_MODE and t >= since_s
    ]


def _heartbeat(sysid, guided, failsafe=False, mode=CRUISE):
    c = wire.WireCodec(sysid, wire.VEHICLE_COMPID)
    return c.pack(c.mav.heartbeat_encode(**wire.heartbeat_fields(True, guided, failsafe, mode)))


def _position(sysid, boot_s, pos_ned_m, vel=(12.5, 0.0, 0.0)):
    c = wire.WireCodec(sysid, wire.VEHICLE_COMPID)
    lat, lon, alt = wire.ned_to_geodetic(np.asarray(pos_ned_m, dtype=float), ORIGIN)
    return c.pack(wire.GlobalPosition(boot_s, lat, lon, alt, alt - ORIGIN[2], vel, 0.0).encode(c.mav))


def _set_mode(src_sysid, target, mode):
    c = wire.WireCodec(src_sysid, wire.GCS_COMPID)
    return c.pack(
        c.mav.command_long_encode(
            target,
            1,
            mavlink.MAV_CMD_DO_SET_MODE,
            0,
            float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(mode),
            0,
            0,
            0,
            0,
            0,
        )
    )


# -- item 3: routes and identities ------------------------------------------------------------------
def test_the_binding_core_binds_on_first_contact_and_moves_only_after_silence():
    b = PeerBinding()
    assert b.offer("fuzzer", "GLOBAL_POSITION_INT", False, 0.0) == UNBOUND
    assert b.offer("real", "HEARTBEAT", True, 0.1) == BOUND
    assert b.offer("real", "GLOBAL_POSITION_INT", False, 0.2) == ACCEPT
    assert b.offer("fuzzer", "HEARTBEAT", True, 1.0) == FOREIGN  # the real one was heard 0.8 s ago
    assert b.offer("new-port", "HEARTBEAT", True, 0.2 + REBIND_AFTER_S + 0.01) == REBOUND
    assert b.offer("real", "HEARTBEAT", True, 4.0) == FOREIGN
    assert (b.binds, b.rebinds) == (2, 1)
    assert dict(b.foreign) == {"HEARTBEAT": 2} and dict(b.unbound) == {"GLOBAL_POSITION_INT": 1}


def test_a_fuzzer_on_the_shared_socket_no_longer_takes_a_vehicles_route():
    """Found: the shared udpin socket learnt each sysid's address from any valid frame, so
    setpoints meant for B and C went to a fuzzer."""
    g = GroundEndpoint([("A", 1), ("B", 2)], ORIGIN, GroundParams(clock_offset_s=0.0))
    real_b, fuzzer = (0, ("127.0.0.1", 5001)), (0, ("127.0.0.1", 6666))
    g.receive(_heartbeat(2, False), 0.1, real_b)
    g.receive(_position(2, 0.1, (0.0, 0.0, -100.0)), 0.1, real_b)
    for k in range(5):  # valid frames with B's sysid from the fuzzer's address
        g.receive(
            _heartbeat(2, True) + _position(2, 0.2 + 0.1 * k, (1.0, 0.0, -100.0)), 0.2 + 0.1 * k, fuzzer
        )
    assert g.bound_source(2) == real_b
    v = g.vehicles[1]
    assert dict(v.binding.foreign) == {"HEARTBEAT": 5, "GLOBAL_POSITION_INT": 5}
    assert g.counters["foreign_source_frames"] == 10 and v.report.boot_s == pytest.approx(0.1)
    assert not v.guided_now  # the forged GUIDED heartbeats were not believed
    assert g.alarm_counts["foreign_source"] == 10
    assert [a[2] for a in g.take_alarms()] == ["foreign_source"]  # one line a second, all counted
    s = g.summary(1.0)["vehicles"]["B"]
    assert s["address"]["source"] == str(real_b) and s["address"]["foreign_frames_by_type"]["HEARTBEAT"] == 5
    # nothing was heard from A: its frames from the fuzzer before any heartbeat are not taken either
    g.receive(_position(1, 0.7, (0.0, 0.0, -100.0)), 0.7, fuzzer)
    assert g.vehicles[0].report is None and g.counters["unbound_frames"] == 1


def test_forged_heartbeats_no_longer_hide_a_real_failsafe():
    """Found: the station showed LIVE GUIDED while A had been in failsafe for 6.2 s."""
    g = GroundEndpoint([("A", 1)], ORIGIN, GroundParams(clock_offset_s=0.0))
    real, forger = (0, ("127.0.0.1", 5001)), (0, ("127.0.0.1", 7777))
    g.receive(_heartbeat(1, True, mode=GUIDED) + _position(1, 0.0, (0.0, 0.0, -100.0)), 0.0, real)
    g.receive(_heartbeat(1, False, failsafe=True), 1.0, real)
    for k in range(7):
        g.receive(_heartbeat(1, True, mode=GUIDED), 1.1 + k, forger)
        g.receive(_heartbeat(1, False, failsafe=True), 1.5 + k, real)
    assert g.vehicles[0].state is LinkState.FAILSAFE and g.vehicles[0].status.failsafe


def test_a_restarted_vehicle_on_a_new_port_is_rebound_after_its_old_address_falls_silent():
    g = GroundEndpoint([("A", 1)], ORIGIN, GroundParams(clock_offset_s=0.0))
    old, new = (0, ("127.0.0.1", 5001)), (0, ("127.0.0.1", 5002))
    g.receive(_heartbeat(1, True, mode=GUIDED) + _position(1, 0.0, (0.0, 0.0, -100.0)), 0.0, old)
    g.receive(_heartbeat(1, False), 1.0, new)  # the old process may still be alive: not yet
    assert g.bound_source(1) == old
    g.receive(_heartbeat(1, False), REBIND_AFTER_S + 0.5, new)
    assert g.bound_source(1) == new and g.vehicles[0].binding.rebinds == 1
    assert g.alarm_counts["rebind"] == 1


def test_firmware_model_on_udpin_answers_the_first_ground_heartbeat_and_drops_the_rest():
    """Found: firmware-model on udpin: sent its telemetry to whoever sent last."""
    fleet = VehicleBatch(
        [InitialCondition((0.0, 0.0, -100.0), 0.0)], VehicleParams(), rng=np.random.default_rng(2)
    )
    server = open_transport("udpin:127.0.0.1:0")
    to = "udpout:" + server.endpoint.removeprefix("udp:")
    fuzzer, gcs, late_gcs = open_transport(to), open_transport(to), open_transport(to)
    gcs_codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    ground_hb = gcs_codec.pack(
        gcs_codec.mav.heartbeat_encode(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
        )
    )
    try:
        fuzzer.write(b"\xfd\x09garbage" * 3)  # before any ground: served, answered nowhere
        gcs.write(ground_hb)  # the ground station: binds
        fuzzer.write(ground_hb)  # a second "ground" from another address: dropped
        fuzzer.write(_set_mode(wire.GCS_SYSID, 20, CRUISE))
        runner = RealtimeRunner(fleet, [VehicleEndpoint(fleet, 0, 20)], [server], RunnerParams(speedup=10.0))
        summary = runner.run(1.5)
        got = {}
        for name, t in (("gcs", gcs), ("fuzzer", fuzzer), ("late", late_gcs)):
            frames = []
            while data := t.read(0.0):
                frames += wire.WireCodec(0, 0).parse(data)
            got[name] = {m.get_type() for m in frames}
        assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= got["gcs"]
        assert got["fuzzer"] == set() and got["late"] == set()
        b = summary["peer_binding"][0]
        assert b["binds"] == 1 and b["foreign_frames_by_type"] == {"datagram": 2}
        assert b["unbound_frames_by_type"] == {"datagram": 1}
        assert summary["counters"][0]["commands"] == 0  # the fuzzer's CRUISE never reached the vehicle
    finally:
        runner.close()
        for t in (fuzzer, gcs, late_gcs):
            t.close()


# -- item 2: GUIDED re-requested unless a person has taken the vehicle over -------------------------
def test_a_restarted_vehicle_back_in_cruise_is_asked_for_guided_again(design):
    """Found: a restarted firmware-model stayed in CRUISE for good (3 275 setpoints refused)."""
    p, commands = _flying_pair(design)
    t0 = p.ground_now
    p.eps[0] = VehicleEndpoint(p.fleet, 0, p.sysids[0], 2, EndpointParams(), now_s=p.fleet.time_s)  # CRUISE
    p.run(3.0, commands)
    assert p.eps[0].guided and p.ground.vehicles[0].guided_now
    assert len(_mode_requests(p, p.sysids[0], t0)) >= 1
    v = p.ground.vehicles[0]
    assert v.mode_lost == 1 and v.reengagements == 1 and p.ground.alarm_counts["mode_lost"] == 1
    assert p.eps[0].counters["setpoint_not_guided"] <= 60  # 50 Hz until the request is answered


def test_a_forged_guided_heartbeat_before_the_vehicle_appears_does_not_stop_the_switch(design):
    """Found: one forged GUIDED heartbeat before the real vehicle appears had the same effect."""
    p = Pair(design)
    p.downlink_open = [False, False]
    p.run(0.5)
    p.ground.receive(_heartbeat(p.sysids[0], True, mode=GUIDED), p.ground_now)
    assert p.ground.vehicles[0].engaged  # believed: nothing tells it from the real vehicle yet
    p.downlink_open = [True, True]
    p.run(3.0)
    assert all(ep.guided for ep in p.eps)
    assert _mode_requests(p, p.sysids[0])


@pytest.mark.parametrize("attacker_sysid", [wire.GCS_SYSID, 77])
def test_an_unexplained_cruise_command_from_a_third_process_is_undone(design, attacker_sysid):
    """Found: a single CRUISE command from a third process took a vehicle out of the formation."""
    p, commands = _flying_pair(design)
    t0 = p.ground_now
    p.eps[1].receive(_set_mode(attacker_sysid, p.sysids[1], CRUISE), p.fleet.time_s)
    assert not p.eps[1].guided
    p.run(2.5, commands)
    assert p.eps[1].guided and _mode_requests(p, p.sysids[1], t0)
    assert p.ground.vehicles[1].taken_over is None


def test_an_operator_on_another_gcs_takes_a_vehicle_over_and_hands_it_back(design):
    p, commands = _flying_pair(design)
    t0 = p.ground_now
    p.eps[0].receive(_set_mode(254, p.sysids[0], LOITER), p.fleet.time_s)  # ACKed to GCS 254
    p.run(4.0, commands)
    v = p.ground.vehicles[0]
    assert p.eps[0].mode.state.name == "LOITER"
    assert v.taken_over == "mode LOITER set by GCS 254" and v.takeovers == 1
    assert _mode_requests(p, p.sysids[0], t0) == []  # respected: not fought
    assert p.ground.summary(p.ground_now)["vehicles"]["V0"]["taken_over"] == v.taken_over
    p.eps[0].receive(_set_mode(254, p.sysids[0], GUIDED), p.fleet.time_s)  # the operator gives it back
    p.run(1.5, commands)
    assert v.taken_over is None and v.guided_now
    # and the station's own operator (take_over / hand_back, e.g. from a CLI)
    p.ground.take_over(1, "operator: manual inspection")
    p.eps[1].receive(_set_mode(wire.GCS_SYSID, p.sysids[1], CRUISE), p.fleet.time_s)
    t1 = p.ground_now
    p.run(2.0, commands)
    assert not p.eps[1].guided and _mode_requests(p, p.sysids[1], t1) == []
    p.ground.hand_back(1)
    p.run(2.0, commands)
    assert p.eps[1].guided


def test_after_a_loiter_failsafe_guided_is_asked_for_once_the_link_is_live_again(design):
    """FS_LONG_ACTN 2: the failsafe flies LOITER (CRITICAL), which setpoints cannot clear: that
    is recovery, not a takeover."""
    p, commands = _flying_pair(design, endpoint_params=EndpointParams(failsafe_action=2))
    p.uplink_open = [False, True]  # V0's uplink fails: no setpoints, no mode requests
    p.run(3.5, commands)
    assert p.eps[0].mode.state.name == "LOITER" and p.eps[0].failsafe
    v = p.ground.vehicles[0]
    assert v.state is LinkState.FAILSAFE and v.taken_over is None
    p.uplink_open = [True, True]
    t0 = p.ground_now
    p.run(2.5, commands)
    assert p.eps[0].guided and not p.eps[0].failsafe and _mode_requests(p, p.sysids[0], t0)
    assert v.state is LinkState.LIVE


def test_the_wings_level_failsafe_is_left_to_the_setpoints(design):
    p, commands = _flying_pair(design)
    p.uplink_open = [False, True]
    p.run(3.0, commands)
    assert p.eps[0].failsafe
    p.uplink_open = [True, True]
    t0 = p.ground_now
    p.run(1.0, commands)
    assert p.eps[0].guided and not p.eps[0].failsafe and _mode_requests(p, p.sysids[0], t0) == []


# -- item 4: plausibility gates -----------------------------------------------------------------------
def _forged(p, i, boot_s, pos_ned_m, vel=None):
    fix = p.fleet.latest_fix(i)
    return _position(p.sysids[i], boot_s, pos_ned_m, tuple(fix.vel_ned_mps) if vel is None else vel)


def test_a_latitude_of_214_7_degrees_is_refused(design):
    """Found: a forged GLOBAL_POSITION_INT at lat 214.7 deg was accepted (radius error +484 228 m)."""
    p = Pair(design, n=1)
    p.run(1.0)
    before = p.ground.vehicles[0].report
    c = wire.WireCodec(p.sysids[0], 1)
    msg = c.mav.global_position_int_encode(
        wire.boot_ms(p.fleet.time_s), 2_147_000_000, 1_390_000_000, 100_000, 100_000, 1250, 0, 0, 0
    )
    p.ground.receive(c.pack(msg), p.ground_now)
    v = p.ground.vehicles[0]
    assert v.report is before and dict(v.rejected) == {"lat_range": 1}
    assert p.ground.summary(p.ground_now)["vehicles"]["V0"]["rejected_positions_by_reason"] == {
        "lat_range": 1
    }
    assert p.ground.counters["rejected_positions"] == 1


def test_a_plausible_looking_fix_300_m_east_is_refused(design):
    """Found: a forged fix 300 m east drove the minimum separation to 0.394 m."""
    p = Pair(design, n=2)
    p.run(1.0)
    fix = p.fleet.latest_fix(0)
    v = p.ground.vehicles[0]
    before = v.report
    p.ground.receive(
        _forged(p, 0, fix.time_s + 0.1, fix.pos_ned_m + np.array([0.0, 300.0, 0.0])), p.ground_now
    )
    assert dict(v.rejected) == {"jump": 1} and v.report is before
    p.run(1.0)  # the real reports go on being followed
    assert v.state is LinkState.LIVE and v.report.boot_s > fix.time_s + 0.5


class _ForgerAhead:
    """A source-address forger on an unsigned fleet: every GLOBAL_POSITION_INT vehicle 0 sends
    is copied as it arrives, its time_boot_ms ``ahead_s`` later and its position walked
    ``walk_m`` further east at every frame (the real frame's velocity kept)."""

    def __init__(self, p, ahead_s=0.4, walk_m=4.0, copies=1):
        self.p, self.ahead_s, self.walk_m, self.copies = p, ahead_s, walk_m, copies
        self.codec = wire.WireCodec(0, 0)
        self.frames = 0
        self._receive = p.ground.receive
        p.ground.receive = self.receive

    def receive(self, data, now_s, *args):
        self._receive(data, now_s, *args)
        for msg in self.codec.parse(data):
            if msg.get_type() != "GLOBAL_POSITION_INT" or msg.get_srcSystem() != self.p.sysids[0]:
                continue
            pos = wire.GlobalPosition.from_msg(msg)
            ned = np.asarray(wire.geodetic_to_ned(pos.lat_deg, pos.lon_deg, pos.alt_m, ORIGIN))
            for k in range(self.copies):
                self.frames += 1
                boot = pos.time_s + self.ahead_s + 0.01 * k
                walked = ned + np.array([0.0, self.walk_m * self.frames, 0.0])
                self._receive(_position(self.p.sysids[0], boot, walked, pos.vel_ned_mps), now_s)


@pytest.mark.parametrize("offset", ["known", "estimated"])
@pytest.mark.parametrize("copies", [1, 5])
def test_a_forger_copying_reports_ahead_of_the_vehicle_no_longer_locks_it_out(design, offset, copies):
    """Found: a forger copying V0's reports 0.4 s ahead, walked 4 m per frame, was followed, and
    the station refused 815 real reports as time_repeat (the fixed 11.4 m allowance per report
    let the forged track drift at hundreds of m/s)."""
    gp = GroundParams(clock_offset_s=0.0) if offset == "known" else GroundParams(clock_probes=0)
    p, commands = _flying_pair(design, ground_params=gp)
    v = p.ground.vehicles[0]
    accepted_before = p.ground.counters["positions"]
    forger = _ForgerAhead(p, copies=copies)
    p.run(6.0, commands)
    assert forger.frames > 20
    fix = p.fleet.latest_fix(0)
    # the real vehicle is followed: its latest report is its own fix, on its own clock
    assert v.state is LinkState.LIVE
    assert v.report.boot_s <= fix.time_s + 1e-6
    assert np.linalg.norm(v.report.pos_ned_m - fix.pos_ned_m) < 10.0
    real_refused = v.rejected.get("time_repeat", 0)
    real_sent = p.ground.counters["positions"] - accepted_before + real_refused
    assert real_refused <= 5, dict(v.rejected)
    assert sum(v.rejected.values()) - real_refused >= forger.frames - 5, dict(v.rejected)
    assert real_sent > 0


def test_a_forged_time_boot_no_longer_shifts_the_formation_clock(design):
    """Found: a forged time_boot_ms shifted the formation clock by 1.95 s for every vehicle."""
    gp = GroundParams(clock_offset_s=None, clock_probes=0)
    p = Pair(design, n=2, ground_params=gp, offset_s=40.0)
    p.run(2.0)
    epoch = p.ground.epoch_s
    fix = p.fleet.latest_fix(0)
    p.ground.receive(_forged(p, 0, fix.time_s + 1.95, fix.pos_ned_m), p.ground_now)
    assert p.ground.epoch_s == epoch and p.ground.vehicles[0].rejected == {"time_ahead": 1}
    p.run(1.0)
    assert p.ground.epoch_s == epoch


def test_a_reboot_is_told_apart_from_an_isolated_jump_back(design):
    p = Pair(design, n=1, ground_params=GroundParams(clock_offset_s=None, clock_probes=0), offset_s=30.0)
    p.run(3.0)
    v = p.ground.vehicles[0]
    fix = p.fleet.latest_fix(0)
    # an isolated jump back (a forgery, or a stale replay): refused, and the old timeline goes on
    p.ground.receive(_forged(p, 0, 0.3, fix.pos_ned_m), p.ground_now)
    p.run(0.5)
    assert v.rejected == {"time_back": 1} and v.new_timelines == 0 and v.report.boot_s > 3.0
    # a reboot: the vehicle's clock starts again and goes on (the old one stops)
    p.downlink_open = [False]
    t = p.ground_now
    for k in range(3):
        fix = p.fleet.latest_fix(0)
        p.ground.receive(_forged(p, 0, 0.2 + 0.2 * k, fix.pos_ned_m), t + 0.2 * k)
    assert v.new_timelines == 1 and v.rejected["time_back"] == 3  # the jump and one follow-up waited
    assert v.report.boot_s == pytest.approx(0.6) and v.offset_s == pytest.approx(t + 0.4 - 0.6, abs=1e-3)
    assert p.ground.alarm_counts["reboot"] == 1


def test_a_vehicle_whose_reports_are_all_refused_goes_stale(design):
    p = Pair(design, n=1, ground_params=GroundParams(clock_offset_s=0.0, stale_after_s=0.7))
    p.run(1.0)
    p.downlink_open = [False]
    v = p.ground.vehicles[0]
    for _k in range(10):  # forged reports 300 m off, 0.2 s apart: none followed
        fix = p.fleet.latest_fix(0)
        p.ground.receive(_forged(p, 0, fix.time_s, fix.pos_ned_m + np.array([0.0, 300.0, 0.0])), p.ground_now)
        p.run(0.2)
    assert v.state is LinkState.STALE and v.rejected["jump"] >= 9


@settings(max_examples=60, deadline=None)
@given(st.floats(9.0, 17.0), st.floats(-math.pi, math.pi), st.floats(0.02, 2.0), st.integers(0, 2**32 - 1))
def test_a_real_vehicle_flying_within_its_envelope_is_never_refused(speed, heading, dt, seed):
    """Reports of a vehicle at up to its maximum airspeed plus the wind allowance, with GPS
    errors up to twice the stated accuracy, pass every gate."""
    gp = PlausibilityParams()
    gate = ReportGate(gp, ORIGIN)
    rng = np.random.default_rng(seed)
    vel = (speed + gp.wind_max_mps) * np.array([math.cos(heading), math.sin(heading), 0.0])
    pos = np.array([100.0, -50.0, -100.0])
    for k in range(20):
        boot = 5.0 + k * dt
        err = rng.uniform(-1, 1, 3)
        err *= min(1.0, 2 * gp.gps_accuracy_m / np.linalg.norm(err))
        lat, lon, alt = wire.ned_to_geodetic(pos + vel * k * dt + err, ORIGIN)
        verdict = gate.check(boot, lat, lon, alt, vel, boot + 0.1 + 0.3 * rng.random(), 0.1)
        assert verdict.accepted, verdict.reason
