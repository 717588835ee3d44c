"""Per-vehicle signing keys (link/signing/endpoint.py, "Per-vehicle keys"): the station signs each link ID
with its vehicle's key and verifies each sender with its own; a vehicle takes only its own link
(and link 0); one vehicle's key signs nothing another vehicle accepts. pymavlink is the
reference: what the station signs for B verifies under pymavlink with B's key alone."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from link import wire
from link.signing import LinkSigning, Signer, Verifier

T0 = 3_000_000_000_000
KEYS = {1: bytes(range(32)), 2: bytes(range(1, 33)), 3: bytes(range(2, 34))}


def _sat(target: int, sysid: int = 255, compid: int = 190) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return bytes(mav.set_attitude_target_encode(1, target, 1, 7, [1.0, 0, 0, 0], 0, 0, 0, 0.5).pack(mav))


def _station():
    return LinkSigning(None, lambda: T0, link_keys=KEYS, sender_keys=KEYS)


def _vehicle(sysid: int):
    return LinkSigning(KEYS[sysid], lambda: T0, link_filter=sysid)


def test_the_station_signs_each_link_with_its_vehicles_key():
    signer = _station().signer()
    for sysid, key in KEYS.items():
        frame = signer.sign(_sat(sysid), sysid)
        own = Verifier(key, now_timestamp=lambda: T0)
        assert own.verify(frame).kind == "ok"
        for other, other_key in KEYS.items():
            if other != sysid:
                assert Verifier(other_key, now_timestamp=lambda: T0).verify(frame).kind == "bad_signature"
    with pytest.raises(ValueError, match="no signing key for link ID 0"):
        signer.sign(_sat(0), 0)  # nothing is common: no broadcast


def test_pymavlink_verifies_the_stations_frame_for_b_with_bs_key():
    frame = _station().signer().sign(_sat(2), 2)
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    mav.signing.secret_key = KEYS[2]
    mav.signing.link_id = 0
    mav.signing.timestamp = T0 - 100
    mav.signing.allow_unsigned_callback = None
    msgs = mav.parse_buffer(frame)
    assert [m.get_type() for m in msgs] == ["SET_ATTITUDE_TARGET"] and mav.signing.badsig_count == 0


def test_the_station_verifies_each_sender_with_its_own_key():
    counters = {}
    ver = _station().verifier(counters)
    for sysid, key in KEYS.items():
        frame = Signer(key, 0, lambda: T0).sign(_sat(0, sysid, 1), 0)
        assert ver.verify(frame).kind == "ok"
    # vehicle 1's key, claiming to be vehicle 2: refused
    forged = Signer(KEYS[1], 0, lambda: T0 + 10).sign(_sat(0, 2, 1), 0)
    assert ver.verify(forged).kind == "bad_signature"
    # a sysid without a key (no fleet key): refused, never verified with anyone's
    stranger = Signer(KEYS[1], 0, lambda: T0 + 20).sign(_sat(0, 9, 1), 0)
    assert ver.verify(stranger).kind == "bad_signature"
    assert counters["signing_ok"] == 3 and counters["signing_bad_signature"] == 2


def test_a_vehicle_takes_its_own_link_and_link_zero_only():
    counters = {}
    ver = _vehicle(2).verifier(counters)
    signer = Signer(KEYS[2], 0, lambda: T0)
    assert ver.verify(signer.sign(_sat(2), 2)).kind == "ok"
    assert ver.verify(signer.sign(_sat(0), 0)).kind == "ok"
    assert ver.verify(Signer(KEYS[1], 0, lambda: T0).sign(_sat(1), 1)).kind == "other_link"
    assert counters["signing_other_link"] == 1 and counters["signing_bad_signature"] == 0


def test_a_lost_key_commands_only_its_own_vehicle():
    """Vehicle 1's key in an attacker's hands: it signs commands for vehicles 2 and 3 on their
    link IDs (and on link 0); they refuse every one."""
    attacker = Signer(KEYS[1], 0, lambda: T0 + 1000)
    for victim in (2, 3):
        ver = _vehicle(victim).verifier({})
        for link in (victim, 0):
            assert ver.verify(attacker.sign(_sat(victim), link)).kind == "bad_signature"
    assert _vehicle(1).verifier({}).verify(attacker.sign(_sat(1), 1)).kind == "ok"  # its own: lost


def test_the_ground_endpoint_sends_each_heartbeat_to_one_vehicle_in_turn_on_its_link():
    from gcs.ground_endpoint import GroundEndpoint

    ground = GroundEndpoint([("A", 1), ("B", 2), ("C", 3)], (35.0, 139.0, 0.0), signing=_station())
    codecs = {sysid: wire.WireCodec(sysid, 1, signing=_vehicle(sysid)) for sysid in (1, 2, 3)}
    turns = []
    for beat in range(6):
        out = ground.poll(float(beat))
        assert 0 not in out and len(out) == 1
        ((sysid, data),) = out.items()
        turns.append(sysid)
        for other, codec in codecs.items():
            got = [m.get_type() for m in codec.parse(bytes(data))]
            assert got == (["HEARTBEAT"] if other == sysid else []), (beat, other)
    assert turns == [1, 2, 3, 1, 2, 3]
    assert all(c.parser.counters["signing_other_link"] == 4 for c in codecs.values())
