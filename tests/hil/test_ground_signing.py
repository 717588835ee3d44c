"""The station with a signing key: it signs everything it sends
(one stream per destination, link ID = target sysid), accepts only correctly signed frames
(RADIO_STATUS excepted), counts the others by kind, and tags what it accepted as signed."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.ground_endpoint import GroundEndpoint, GroundParams
from link import wire
from link.signing import LinkSigning

KEY = bytes(range(32))
ORIGIN = (35.0, 139.0, 100.0)
T0 = 3_000_000_000_000


class Clock:
    def __init__(self) -> None:
        self.t = T0

    def __call__(self) -> int:
        return self.t


def ground(clock) -> GroundEndpoint:
    return GroundEndpoint(
        [("A", 1), ("B", 2)],
        ORIGIN,
        GroundParams(clock_offset_s=0.0),
        now_s=0.0,
        signing=LinkSigning(KEY, clock),
    )


def vehicle_frames(codec, t: float) -> bytes:
    lat, lon, alt = wire.ned_to_geodetic((12.5 * t, 0.0, -100.0), ORIGIN)
    pos = wire.GlobalPosition(t, lat, lon, alt, 100.0, (12.5, 0.0, 0.0), 0.0)
    return codec.pack(codec.mav.heartbeat_encode(**wire.heartbeat_fields(True, True, False))) + codec.pack(
        pos.encode(codec.mav)
    )


def test_signed_vehicle_frames_are_taken_and_tagged_unsigned_and_forged_are_refused():
    clock = Clock()
    g = ground(clock)
    signed = wire.WireCodec(1, 1, signing=LinkSigning(KEY, clock))
    plain = wire.WireCodec(2, 1)
    forger = wire.WireCodec(2, 1, signing=LinkSigning(bytes(range(1, 33)), clock))
    msgs = g.receive(vehicle_frames(signed, 0.2), 0.2)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "GLOBAL_POSITION_INT"]
    assert all(wire.signing_verdict(m).kind == "ok" for m in msgs)  # route binding can bind on these
    assert g.receive(vehicle_frames(plain, 0.2) + vehicle_frames(forger, 0.4), 0.4) == []
    c = g.counters
    assert (c["signing_ok"], c["signing_unsigned"], c["signing_bad_signature"]) == (2, 2, 2)
    assert c["positions"] == 1 and c["heartbeats"] == 1
    assert g.vehicles[1].report is None and g.vehicles[1].heard_s is None  # B was never heard
    modem = mavlink2.MAVLink(None, 51, 68)
    g.receive(bytes(modem.radio_status_encode(200, 190, 80, 10, 5, 3, 1).pack(modem)), 0.5)
    assert g.radio_status is not None and c["signing_unsigned_allowed"] == 1


def test_a_replayed_position_is_refused():
    clock = Clock()
    g = ground(clock)
    v = wire.WireCodec(1, 1, signing=LinkSigning(KEY, clock))
    first = vehicle_frames(v, 0.2)
    clock.t += 100
    g.receive(first + vehicle_frames(v, 0.4), 0.4)
    assert g.counters["positions"] == 2
    g.receive(first, 0.6)  # heard on the air, sent again
    assert g.counters["signing_replay"] == 2 and g.counters["positions"] == 2


def test_everything_the_station_sends_is_signed_per_destination_and_verifies_under_pymavlink():
    clock = Clock()
    g = ground(clock)
    v1 = wire.WireCodec(1, 1, signing=LinkSigning(KEY, clock))
    v2 = wire.WireCodec(2, 1, signing=LinkSigning(KEY, clock))
    g.receive(vehicle_frames(v1, 0.2) + vehicle_frames(v2, 0.2), 0.2)
    out = g.poll(0.2)
    zeros = np.zeros(2)
    step = SimpleNamespace(
        commands=SimpleNamespace(U_mps=np.full(2, 12.5), phi_rad=zeros, theta_rad=zeros, psi_rad=zeros)
    )
    cmds = g.commands(step, 0.2)
    frames = {k: out.get(k, b"") + cmds.get(k, b"") for k in set(out) | set(cmds)}
    rx = mavlink2.MAVLink(None, 1, 1)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    rx.signing.allow_unsigned_callback = lambda mav, msgid: False
    for key, data in sorted(frames.items()):
        got = rx.parse_buffer(data) or []
        assert got and all(m.get_type() != "BAD_DATA" for m in got), key
        assert {bytes(m.get_msgbuf())[-13] for m in got} == {key}  # link ID = the destination (0: broadcast)
    assert rx.signing.badsig_count == 0 and rx.signing.goodsig_count == sum(
        len(wire.WireCodec(9, 9).parse(d)) for d in frames.values()
    )


def test_a_flood_of_unsigned_and_badly_signed_frames_raises_rate_limited_alarms():
    """Found: a signed fleet under an unsigned flood refused ~2 436 frames but raised no alarm
    (an unsigned fleet raises foreign_source for the same flood)."""
    clock = Clock()
    g = ground(clock)
    signed = wire.WireCodec(1, 1, signing=LinkSigning(KEY, clock))
    plain = wire.WireCodec(2, 1)
    forger = wire.WireCodec(1, 1, signing=LinkSigning(bytes(range(1, 33)), clock))
    g.receive(vehicle_frames(signed, 0.1), 0.1)
    for k in range(100):  # 5 s of 20 Hz: two unsigned and two badly signed frames each
        t = 0.2 + 0.05 * k
        clock.t += 50_000 * 100
        g.receive(vehicle_frames(plain, t) + vehicle_frames(forger, t), t, source=(0, ("127.0.0.1", 9)))
    c = g.counters
    assert c["signing_unsigned"] == 200 and c["signing_bad_signature"] == 200
    assert g.alarm_counts["unsigned_frames"] == 200 and g.alarm_counts["bad_signature"] == 200
    lines = [a for a in g.take_alarms() if a[2] in ("unsigned_frames", "bad_signature")]
    assert 8 <= len(lines) <= 12  # one line per kind per second, not one per frame
    assert all(who == "station" for _, who, _, _ in lines)
    assert "refused (signing_unsigned, 2 so far)" in next(a[3] for a in lines if a[2] == "unsigned_frames")
    assert g.vehicles[0].report is not None and g.vehicles[1].report is None
