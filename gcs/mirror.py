"""Mirrors: read-only copies of the fleet's traffic for other ground software (``--mirror URL``).

A mirror is one more transport (``link.transports``: ``udpout:127.0.0.1:14551`` for a
QGroundControl or MAVProxy listening there, ``udpin:HOST:PORT`` for one that connects), and
the station shares its links with it as mavlink-router shares one link between endpoints:

- **Out.** Every frame a vehicle of the fleet sent, as the station received it, byte for byte
  (signature included), and link-emu's RADIO_STATUS. Only what the ground endpoint accepted
  goes out: a frame that failed signing, or that came from an address other than the one its
  sysid is bound to (``gcs/ground_intake.py``, "Identities"), is not copied. The station's own
  frames are not copied (the mirror sees the vehicles, not a second ground station), nor are the
  vehicles' COMMAND_ACKs, the answers to the station's commands: ground software on the
  mirror, which uses the same ground sysid (255), would take the ACCEPTED of the station's
  GUIDED request for the answer to a mode change typed there and refused.
- **In.** A mirror is read-only: every frame that arrives from it is refused and counted by
  message name (``refused``), HEARTBEAT excepted (ground software sends its own once a second:
  counted in ``heartbeats``, never forwarded). The first refusal of each message name raises an
  alarm line. With ``allow_commands`` (``--mirror-allow-commands``) the frames are forwarded
  instead, unchanged, to the vehicle their ``target_system`` names (every vehicle for 0 or a
  message without one), through the station's routing: to the vehicle's bound address only, and
  a frame that is not signed with the fleet's key is still refused by a signing vehicle; they
  never reach the station's own endpoint, so a mirror cannot speak for a vehicle.

Sans-IO but for the transport: :meth:`Mirror.copy` queues bytes, :meth:`Mirror.flush` writes
them once per turn, and :meth:`Mirror.take` parses what arrived.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from link.wire.frames import FrameParser

MAX_DATAGRAM_BYTES = 1400  # one write to a mirror at most (a UDP datagram under the usual MTU)


@dataclass
class Mirror:
    """One ``--mirror`` transport and what passed through it."""

    url: str
    transport: object  # link.transports.Transport
    allow_commands: bool = False
    copied_frames: int = 0
    copied_bytes: int = 0
    received_frames: int = 0
    heartbeats: int = 0  # the mirror's own HEARTBEATs: never forwarded
    refused: Counter = field(default_factory=Counter)  # message name -> frames refused
    forwarded: Counter = field(default_factory=Counter)  # message name -> frames forwarded (allowed)
    _out: bytearray = field(default_factory=bytearray)
    _parser: FrameParser | None = None

    def __post_init__(self) -> None:
        mav = mavlink.MAVLink(None, srcSystem=0, srcComponent=0)
        mav.robust_parsing = True
        self._parser = FrameParser(mav)

    def copy(self, frame: bytes) -> None:
        """Queue one frame for the mirror (written at :meth:`flush`, in datagrams of at most
        MAX_DATAGRAM_BYTES of whole frames)."""
        if self._out and len(self._out) + len(frame) > MAX_DATAGRAM_BYTES:
            self.flush()
        self._out.extend(frame)
        self.copied_frames += 1
        self.copied_bytes += len(frame)

    def flush(self) -> None:
        if self._out:
            self.transport.write(bytes(self._out))
            self._out.clear()

    def take(self, max_reads: int = 64) -> list:
        """What arrived from the mirror: ``(message, raw frame)`` pairs to forward (only with
        ``allow_commands``); the rest is counted here and dropped. Returns at once."""
        out = []
        for _ in range(max_reads):
            data = self.transport.read(0.0)
            if not data:
                break
            for msg in self._parser.feed(data):
                self.received_frames += 1
                kind = msg.get_type()
                if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                    self.heartbeats += 1
                elif not self.allow_commands:
                    self.refused[kind] += 1
                else:
                    self.forwarded[kind] += 1
                    out.append((msg, bytes(msg.get_msgbuf())))
        return out

    def summary(self) -> dict:
        return {
            "url": self.url,
            "endpoint": self.transport.endpoint,
            "allow_commands": self.allow_commands,
            "copied_frames": self.copied_frames,
            "copied_bytes": self.copied_bytes,
            "received_frames": self.received_frames,
            "heartbeats": self.heartbeats,
            "refused": dict(sorted(self.refused.items())),
            "refused_total": sum(self.refused.values()),
            "forwarded": dict(sorted(self.forwarded.items())),
            "stats": vars(self.transport.stats),
        }


def target_of(msg) -> int:
    """The sysid a frame is for: its ``target_system`` field, 0 (every vehicle) without one."""
    return int(getattr(msg, "target_system", 0) or 0)


def open_mirrors(urls, allow_commands: bool = False) -> list[Mirror]:
    """Open one Mirror per URL (raises ``link.transports.TransportError``; none left open)."""
    from link.transports import open_transport

    out: list[Mirror] = []
    try:
        for url in urls:
            out.append(Mirror(url, open_transport(url), allow_commands))
    except Exception:
        for m in out:
            m.transport.close()
        raise
    return out
