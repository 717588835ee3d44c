"""Test helpers that watch a RadioNetwork's channel (shared by the radio model's test files)."""

from __future__ import annotations


def tap_air(net):
    """Record every packet (``Transmission``) the channel carries, in the order keyed up."""
    seen = []
    start = net.channel.start

    def spy(tx):
        seen.append(tx)
        start(tx)

    net.channel.start = spy
    return seen
