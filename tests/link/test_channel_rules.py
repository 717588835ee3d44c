"""Hidden terminals in the shared medium (link/radio/channel.py).

The rule under test: a packet is lost to a collision at a receiver only if the overlapping
carrier is *audible at that receiver*; carrier sense likewise only defers to audible
carriers. Reachability comes from the link budget (``link_budget=True``, radio positions):
a radio hears another when the free-space received power reaches its sensitivity.

Geometry used below (a line, metres, ``R`` = the free-space range of the default radio):

    B ------------------- gcs --- A                 B hidden from A: |AB| > R
    <------ R - 50 ------>  100                     but both in range of gcs

and a vehicle "far" 2000 km away, out of range of everyone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from link.radio import RadioNetwork, RadioParams, analytic
from link.radio.channel import OK, Channel, Transmission

P = RadioParams(link_budget=True, radio_status=False)


def free_space_range_m(p: RadioParams) -> float:
    """Distance at which the received power falls to the sensitivity (bisection on the model)."""
    lo, hi = 1.0, 1e9
    assert analytic.rx_power_dbm(lo, p) > p.sensitivity_dbm > analytic.rx_power_dbm(hi, p)
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if analytic.rx_power_dbm(mid, p) >= p.sensitivity_dbm:
            lo = mid
        else:
            hi = mid
    return lo


R = free_space_range_m(P)
POSITIONS = {
    "gcs": (0.0, 0.0, 0.0),
    "A": (0.0, 100.0, 0.0),
    "B": (0.0, -(R - 50.0), 0.0),
    "far": (2.0e6, 0.0, 0.0),
}


def _placed_channel(names):
    ch = Channel([P] * len(names), np.random.default_rng(0), hub=0)
    for i, n in enumerate(names):
        ch.set_position(i, POSITIONS[n])
    return ch


def test_the_geometry_is_a_hidden_terminal():
    """The premise of the tests below, read from the channel's own reachability model."""
    ch = _placed_channel(["gcs", "A", "B", "far"])
    gcs, a, b, far = range(4)
    assert ch.link(gcs, a).audible and ch.link(a, gcs).audible
    assert ch.link(gcs, b).audible and ch.link(b, gcs).audible
    assert not ch.link(b, a).audible and not ch.link(a, b).audible  # hidden from each other
    for other in (gcs, a, b):
        assert not ch.link(far, other).audible and not ch.link(other, far).audible


def _tx(src: int, start_s: float, payload: bytes = b"x" * 40) -> Transmission:
    air = P.air_time_s(len(payload))
    return Transmission(src, P.channel, start_s, start_s + air, start_s + air + P.turnaround_s, payload)


@pytest.mark.parametrize("interferer", ["B", "far"])
def test_an_inaudible_carrier_does_not_collide_at_the_receiver(interferer):
    """gcs -> A while a vehicle A cannot hear transmits at the same time: A gets the packet."""
    ch = _placed_channel(["gcs", "A", interferer])
    ground, other = _tx(0, 0.0), _tx(2, 0.01)  # fully overlapping on air
    ch.start(ground)
    ch.start(other)
    fates = {dst: outcome for dst, outcome, *_ in ch.finish(ground)}
    assert fates[1] == OK
    # the interferer itself: transmitting (B), or below sensitivity ("far")
    assert fates[2] == ("half_duplex" if interferer == "B" else "out_of_range")


def test_an_audible_carrier_does_collide_at_the_receiver():
    """Control for the test above: the same overlap from a vehicle A can hear is a collision."""
    ch = _placed_channel(["gcs", "A", "A"])  # the interferer stands next to A
    ground, other = _tx(0, 0.0), _tx(2, 0.01)
    ch.start(ground)
    ch.start(other)
    fates = {dst: outcome for dst, outcome, *_ in ch.finish(ground)}
    assert fates[1] == "collision"


def _network(names):
    net = RadioNetwork(list(names), P, rng=np.random.default_rng(4), hub="gcs")
    for n in names:
        net.set_position(n, POSITIONS[n])
    return net


@pytest.mark.parametrize("interferer", ["B", "far"])
def test_a_ground_frame_is_not_lost_to_an_out_of_range_vehicle(frames, lockstep, interferer):
    """End to end through the modems. Frames of one length written at one instant key up at
    one instant, so neither radio can defer to the other."""
    net = _network(["gcs", "A", interferer])
    command = frames.set_attitude_target(i=1)
    report = frames.set_attitude_target(i=2)  # any 51 bytes: the channel does not read them
    got, _ = lockstep(net, [(0.0, "gcs", command), (0.0, interferer, report)], until_s=2.0)
    assert bytes(got["A"]) == command
    st = net.stats()["radios"]
    assert st["A"]["drops"]["collision"] == 0 and st["A"]["packets_received"] == 1
    assert net.stats()["channel"]["collided_transmissions"] == 2  # they did overlap on air


def test_hidden_vehicles_do_not_defer_and_collide_at_the_ground(frames, lockstep):
    """The classic hidden terminal: B cannot sense A's carrier, keys up over it, and both
    packets are lost at the ground radio, which hears both."""
    net = _network(["gcs", "A", "B"])
    f = frames.global_position_int()
    lag = P.carrier_sense_s  # A's carrier is long detectable when B listens
    got, _ = lockstep(net, [(0.0, "A", f), (lag, "B", f)], until_s=2.0)
    st = net.stats()["radios"]
    assert st["B"]["busy_senses"] == 0
    assert st["gcs"]["drops"]["collision"] == 2
    assert not got["gcs"]
