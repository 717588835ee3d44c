"""Who may speak for a system: an address bound on first contact, sans-IO.

MAVLink frames carry their sender's system id, and anyone on the channel can write any sysid.
Both ends of the link therefore tie a peer's identity to where its frames come from:

- the ground station (``gcs/ground_intake.py``): each vehicle's sysid is bound to the source
  (transport and address) of its first binding frame: its first HEARTBEAT, or with MAVLink 2
  signing on its first correctly signed frame;
- ``firmware-model`` on ``udpin:`` (``firmware_model/runner.py``): its telemetry goes to the
  first address whose datagram carried a valid HEARTBEAT from the ground station's sysid
  (255), and datagrams from any other address are dropped unread.

Afterwards frames of that peer from any other source are counted (by kind) and dropped, and
the owner raises an alarm. The binding moves (``rebinds``) only when the bound source has been
silent for ``rebind_after_s`` and a binding frame arrives from a new one: a restarted process
on a new ephemeral port, or a station restarted while the vehicles wait in their failsafe.
This is trust on first use: a forger who speaks first, or while the real peer is silent, wins
the binding until it goes silent itself; only signing closes that (the binding frame must then
be signed).

:class:`PeerBinding` never reads a clock: ``now_s`` is passed in. Its counters are keyed by
message kind (a bounded set: the dialect's names), so a flood cannot grow it.
"""

from __future__ import annotations

from collections import Counter

REBIND_AFTER_S = 3.0  # assumed: three missed 1 Hz heartbeats, past the vehicles' 2 s failsafe

ACCEPT = "accept"  # from the bound source
BOUND = "bound"  # this binding frame bound the source (first contact)
REBOUND = "rebound"  # this binding frame moved the binding after the old source fell silent
FOREIGN = "foreign"  # from another source while the binding holds: drop
UNBOUND = "unbound"  # before any binding frame, and not one itself: drop


class PeerBinding:
    """One peer's bound source.

    Attributes
    ----------
    source : hashable or None
        The bound source (e.g. ``(port index, (host, port))``); None until the first binding frame.
    heard_s : float or None
        When the bound source last sent a frame.
    binds, rebinds : int
    foreign, unbound : collections.Counter
        Frames dropped, by kind: from another source while bound; before the first binding.
    """

    def __init__(self, rebind_after_s: float = REBIND_AFTER_S) -> None:
        if not rebind_after_s > 0:
            raise ValueError(f"rebind_after_s must be > 0; got {rebind_after_s!r}")
        self.rebind_after_s = float(rebind_after_s)
        self.source = None
        self.heard_s: float | None = None
        self.binds = 0
        self.rebinds = 0
        self.foreign: Counter = Counter()
        self.unbound: Counter = Counter()

    def free(self, now_s: float) -> bool:
        """May a binding frame from a new source take the binding at ``now_s``?"""
        return self.source is None or now_s - self.heard_s > self.rebind_after_s

    def offer(self, source, kind: str, binding_frame: bool, now_s: float) -> str:
        """One frame of ``kind`` from ``source``; returns ACCEPT, BOUND, REBOUND, FOREIGN or UNBOUND.

        ``binding_frame``: the frame may bind (a HEARTBEAT, or a correctly signed frame)."""
        now_s = float(now_s)
        if self.source is not None and source == self.source:
            self.heard_s = max(self.heard_s, now_s)
            return ACCEPT
        if binding_frame and self.free(now_s):
            verdict = BOUND if self.source is None else REBOUND
            if verdict is REBOUND:
                self.rebinds += 1
            self.binds += 1
            self.source = source
            self.heard_s = now_s
            return verdict
        if self.source is None:
            self.unbound[kind] += 1
            return UNBOUND
        self.foreign[kind] += 1
        return FOREIGN

    def summary(self) -> dict:
        return {
            "source": None if self.source is None else str(self.source),
            "binds": self.binds,
            "rebinds": self.rebinds,
            "foreign_frames_by_type": dict(sorted(self.foreign.items())),
            "unbound_frames_by_type": dict(sorted(self.unbound.items())),
        }
