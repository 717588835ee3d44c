"""Helpers for the link model tests: MAVLink frames from pymavlink, a lockstep driver."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2


class Frames:
    """Real MAVLink frames of the messages the link carries (pymavlink as the codec)."""

    def __init__(self, sysid: int = 1, compid: int = 1) -> None:
        self.v2 = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.v1 = mavlink1.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signed = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signed.signing.secret_key = bytes(range(32))
        self.signed.signing.sign_outgoing = True
        self.signed.signing.link_id = 1
        self.signed.signing.timestamp = 1

    def set_attitude_target(self, version: int = 2, i: int = 1) -> bytes:
        mav = self.v1 if version == 1 else self.v2
        return mav.set_attitude_target_encode(i, 1, 1, 7, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0.5).pack(mav)

    def global_position_int(self, version: int = 2, i: int = 1) -> bytes:
        mav = self.v1 if version == 1 else self.v2
        return mav.global_position_int_encode(
            i, 350000000, 1390000000, 100000, 100000, 1250, 3, -2, 9000
        ).pack(mav)

    def heartbeat(self, version: int = 2) -> bytes:
        mav = self.v1 if version == 1 else self.v2
        return mav.heartbeat_encode(6, 8, 0, 0, 4).pack(mav)

    def big_signed(self) -> bytes:
        """A 279-byte signed MAVLink 2 frame: longer than one radio packet."""
        mav = self.signed
        return mav.file_transfer_protocol_encode(1, 1, 1, [7] * 251).pack(mav)


@pytest.fixture
def frames() -> Frames:
    return Frames()


def run_lockstep(net, writes, until_s: float, poll_every_s: float | None = None):
    """Drive ``net`` on a virtual clock: ``writes`` = [(t, radio, bytes)]; returns
    {radio: bytearray} of everything its host received, and [(t, radio, bytes)] chunks."""
    writes = sorted(writes, key=lambda w: w[0])
    got: dict[str, bytearray] = {n: bytearray() for n in net.names}
    chunks = []
    i = 0
    t = 0.0
    while True:
        t_w = writes[i][0] if i < len(writes) else math.inf
        t_e = net.next_event_s()
        t_p = t + poll_every_s if poll_every_s else math.inf
        t = min(t_w, t_e, t_p, until_s)
        while i < len(writes) and writes[i][0] <= t:
            net.receive(writes[i][1], writes[i][2], writes[i][0])
            i += 1
        for name, data in net.poll(t):
            got[name] += data
            chunks.append((t, name, data))
        if t >= until_s:
            return got, chunks


@pytest.fixture
def lockstep():
    """The lockstep driver :func:`run_lockstep`."""
    return run_lockstep
