"""The real-time runner in-process: one VehicleBatch, several vehicles, real loopback UDP sockets."""

from __future__ import annotations

import time

import numpy as np
import pytest

from firmware_model.firmware.endpoint import VehicleEndpoint
from firmware_model.runner import RealtimeRunner, RunnerParams
from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from link import wire
from link.transports import open_transport

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]


@pytest.fixture
def rig():
    n = 3
    fleet = VehicleBatch(
        [InitialCondition((0.0, 20.0 * k, -100.0), 0.0) for k in range(n)],
        VehicleParams(),
        rng=np.random.default_rng(2),
    )
    sinks = [open_transport("udpin:127.0.0.1:0") for _ in range(n)]
    links = [open_transport("udpout:" + s.endpoint.removeprefix("udp:")) for s in sinks]
    endpoints = [VehicleEndpoint(fleet, k, 20 + k) for k in range(n)]
    yield fleet, endpoints, links, sinks
    for t in sinks + links:
        t.close()


def _drain(sinks) -> list[list]:
    codec = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    out = []
    for s in sinks:
        msgs = []
        while True:
            data = s.read(0.0)
            if not data:
                break
            msgs += codec.parse(data)
        out.append(msgs)
    return out


def test_runs_the_fleet_at_its_rate_times_speedup(rig):
    fleet, endpoints, links, sinks = rig
    runner = RealtimeRunner(fleet, endpoints, links, RunnerParams(speedup=10.0))
    t0 = time.monotonic()
    s = runner.run(3.0)
    wall = time.monotonic() - t0
    assert s["ticks"] == 300 and abs(fleet.time_s - 3.0) < 1e-9
    # 3 s simulated at 10x: paced, it cannot finish early (a loaded machine only makes it later,
    # so no upper bound here: that it kept the pace is slips == 0 and the lateness figures)
    assert wall >= 0.3 * 0.9
    assert s["slips"] == 0 and s["vehicles"] == 3
    assert s["period_wall_ms"] == pytest.approx(1.0)
    for key in ("period_jitter_ms", "lateness_ms", "work_ms"):
        assert {"p50", "p99", "max"} <= set(s[key])  # the keys scripts read, and percentiles in order
        assert 0 <= s[key]["p50"] <= s[key]["p99"] <= s[key]["max"], (key, s[key])
    assert s["lateness_ms"]["count"] == 300 and s["work_ms"]["count"] == 300
    assert s["period_jitter_ms"]["count"] == 299  # one interval fewer than ticks
    assert 0 < s["busy"] < 1
    per_vehicle = _drain(sinks)
    for k, msgs in enumerate(per_vehicle):
        hbs = [m for m in msgs if m.get_type() == "HEARTBEAT"]
        gpis = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
        assert {m.get_srcSystem() for m in msgs} == {20 + k}  # each vehicle on its own link
        assert len(hbs) in (3, 4)  # 1 Hz over 3 s (vehicle k's first one is phase-shifted)
        assert abs(len(gpis) - 3.0 * fleet.params.gps_rate_hz) <= 1
    runner.close()
    assert all(t.closed for t in links)


def test_inbound_bytes_reach_the_right_endpoint(rig):
    fleet, endpoints, links, sinks = rig
    runner = RealtimeRunner(fleet, endpoints, links, RunnerParams(speedup=10.0))
    runner.run(0.2)  # the vehicles send first, so the sinks learn their peers
    _drain(sinks)
    gcs = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    sinks[1].write(
        gcs.pack(
            gcs.mav.command_long_encode(
                21, 1, wire.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, wire.CUSTOM_MODE_GUIDED, 0, 0, 0, 0, 0
            )
        )
    )
    runner.run(0.5)
    assert [ep.guided for ep in endpoints] == [False, True, False]
    acks = [m for m in _drain(sinks)[1] if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[0].result == wire.mavlink.MAV_RESULT_ACCEPTED
    runner.close()


def test_oversize_datagrams_are_dropped_unparsed_and_counted(rig):
    """A datagram larger than any station turn's frames (a flood) is counted and not parsed: a
    GUIDED request inside one does nothing; the same request alone is obeyed."""
    from firmware_model.runner import MAX_DATAGRAM_BYTES

    fleet, endpoints, links, sinks = rig
    runner = RealtimeRunner(fleet, endpoints, links, RunnerParams(speedup=10.0))
    runner.run(0.2)  # the vehicles send first, so the sinks learn their peers
    _drain(sinks)
    gcs = wire.WireCodec(wire.GCS_SYSID, wire.GCS_COMPID)
    guided = gcs.pack(
        gcs.mav.command_long_encode(
            21, 1, wire.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, wire.CUSTOM_MODE_GUIDED, 0, 0, 0, 0, 0
        )
    )
    for _ in range(3):
        sinks[1].write(guided + bytes(MAX_DATAGRAM_BYTES))  # a valid frame, then padding
    runner.run(0.5)
    assert runner.oversize_datagrams == 3 and runner.summary()["oversize_datagrams"] == 3
    assert [ep.guided for ep in endpoints] == [False, False, False]
    sinks[1].write(guided)
    runner.run(0.8)
    assert [ep.guided for ep in endpoints] == [False, True, False]
    runner.close()


def test_a_stalled_process_slips_instead_of_bursting(rig):
    fleet, endpoints, links, sinks = rig
    jumped = []

    def clock() -> float:  # the wall clock, plus one 1 s jump (as if the process was stopped)
        if fleet.ticks >= 20 and not jumped:
            jumped.append(True)
        return time.monotonic() + (1.0 if jumped else 0.0)

    runner = RealtimeRunner(fleet, endpoints, links, RunnerParams(speedup=5.0), clock=clock)
    t0 = time.monotonic()
    s = runner.run(1.0)
    wall = time.monotonic() - t0
    assert s["slips"] == 1 and s["ticks"] == 100
    # Re-anchored: the 80 ticks after the jump are still paced (2 ms each at 5x). A catch-up
    # burst would have run them back to back, finishing the 1 s of flight in about 0.05 s.
    assert wall >= 0.9 * 0.2  # paced; no upper bound (a loaded machine is only slower)
    assert s["lateness_ms"]["max"] < 100.0  # the jump is not reported as lateness
    runner.close()


def test_bad_runner_parameters_name_themselves():
    for kwargs, match in (
        ({"speedup": 0}, "speedup"),
        ({"speedup": float("inf")}, "speedup"),
        ({"max_lag_s": -1.0}, "max_lag_s"),
    ):
        with pytest.raises(ValueError, match=match):
            RunnerParams(**kwargs)
