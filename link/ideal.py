"""A perfect link with the RadioNetwork drive API: zero delay, no loss, unlimited rate.

Owns only the routing: with a ``hub`` (the ground radio) the hub's bytes go to every other
endpoint and every other endpoint's bytes go to the hub; without one, every endpoint's bytes
go to all the others. Used by ``link-emu --ideal`` and by ``tools/vserial.py`` for plain
virtual serial port pairs, where the radio model is not wanted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

FIRST = object()


class IdealLink:
    """Routes bytes instantly; same ``receive`` / ``poll`` / ``next_event_s`` as RadioNetwork."""

    def __init__(self, names: Sequence[str], hub=FIRST) -> None:
        self.names = list(names)
        if len(set(self.names)) != len(self.names) or not self.names:
            raise ValueError(f"IdealLink needs unique names, got {self.names}")
        self.hub = self.names[0] if hub is FIRST else hub
        self._pending: dict[str, list[bytes]] = {n: [] for n in self.names}
        self.bytes_in = {n: 0 for n in self.names}
        self.bytes_out = {n: 0 for n in self.names}
        self.now_s = 0.0

    def _targets(self, src: str) -> list[str]:
        if self.hub is None or src == self.hub:
            return [n for n in self.names if n != src]
        return [self.hub]

    def receive(self, radio_id: str, data: bytes, now_s: float) -> None:
        if radio_id not in self._pending:
            raise KeyError(f"unknown endpoint {radio_id!r}; endpoints are {self.names}")
        self.now_s = max(self.now_s, now_s)
        self.bytes_in[radio_id] += len(data)
        for dst in self._targets(radio_id):
            self._pending[dst].append(bytes(data))

    def poll(self, now_s: float) -> list[tuple[str, bytes]]:
        self.now_s = max(self.now_s, now_s)
        out = []
        for name in self.names:
            if self._pending[name]:
                data = b"".join(self._pending[name])
                self._pending[name].clear()
                self.bytes_out[name] += len(data)
                out.append((name, data))
        return out

    def next_event_s(self) -> float:
        return self.now_s if any(self._pending.values()) else math.inf

    def host_room(self, radio_id: str) -> int:
        return 1 << 20

    def stats(self) -> dict:
        return {
            "time_s": self.now_s,
            "ideal": True,
            "radios": {
                n: {"bytes_offered": self.bytes_in[n], "bytes_delivered": self.bytes_out[n]}
                for n in self.names
            },
        }
