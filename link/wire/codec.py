"""The per-codec MAVLink version and signing glue: :class:`WireCodec` packs and parses frames,
signing and verifying them with ``link/signing.py`` when given a key.

Part of the wire contract; the contract itself (messages, fields, profiles) is the ``link.wire``
package docstring.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from link.signing import LinkSigning, Verdict
from link.wire.frames import FrameParser


# -- codec ---------------------------------------------------------------------------------------
class _NullFile:
    """pymavlink's MAVLink wants a file for ``send``; the codec only packs, so writes vanish."""

    def write(self, data: bytes) -> None:  # pragma: no cover - never called by WireCodec
        pass


class WireCodec:
    """A pymavlink ``MAVLink`` codec with a per-codec wire version; sans-IO.

    ``pack(msg)`` returns the frame bytes (and advances the sequence number); ``parser`` turns
    bytes back into messages with bad input counted (:class:`FrameParser`).
    """

    def __init__(
        self,
        sysid: int,
        compid: int,
        mavlink_version: int = 2,
        counters: dict[str, int] | None = None,
        signing: LinkSigning | None = None,
    ) -> None:
        if mavlink_version not in (1, 2):
            raise ValueError(f"mavlink_version must be 1 or 2; got {mavlink_version!r}")
        if signing is not None and mavlink_version != 2:
            raise ValueError("signing needs MAVLink 2: MAVLink 1 frames cannot carry a signature")
        if not 0 <= int(sysid) <= 255:
            raise ValueError(f"sysid must be within 0..255; got {sysid!r}")
        if not 0 <= int(compid) <= 255:
            raise ValueError(f"compid must be within 0..255; got {compid!r}")
        self.version = mavlink_version
        self.mav = mavlink.MAVLink(_NullFile(), int(sysid), int(compid))
        self.mav.robust_parsing = True
        self.parser = FrameParser(self.mav, counters)
        # MAVLink 2 signing (link/signing.py): sign every frame packed, verify every frame parsed
        self.signing = signing
        self.signer = None if signing is None else signing.signer()
        self.verifier = None if signing is None else signing.verifier(self.parser.counters)

    @property
    def sysid(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def compid(self) -> int:
        return int(self.mav.srcComponent)

    def pack(self, msg: mavlink.MAVLink_message, link_id: int | None = None) -> bytes:
        """Frame ``msg`` in this codec's version with the next sequence number; with signing,
        signed on ``link_id`` (default: the signing's rule, ``LinkSigning.link_id_for``)."""
        buf = msg.pack(self.mav, force_mavlink1=self.version == 1)
        if self.signing is not None and self.signer is not None:
            buf = self.signer.sign(buf, self.signing.link_id_for(msg) if link_id is None else link_id)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.mav.total_packets_sent += 1
        self.mav.total_bytes_sent += len(buf)
        return bytes(buf)

    def parse(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """All complete, valid messages in ``data`` (plus what was buffered before).

        With signing, only the frames the verifier accepts (correctly signed, or accepted
        unsigned: RADIO_STATUS); each carries its verdict (:func:`signing_verdict`). The others
        are counted by kind (``signing_<kind>``) and dropped here, before any handler.
        """
        msgs = self.parser.feed(data)
        if self.verifier is None:
            return msgs
        kept: list[mavlink.MAVLink_message] = []
        for msg in msgs:
            verdict = self.verifier.verify(msg.get_msgbuf())
            if not verdict.accepted:
                continue
            msg.signing_verdict = verdict
            if verdict.kind == "ok" and self.signer is not None and verdict.timestamp is not None:
                self.signer.observe(verdict.timestamp)  # spec: a newer incoming timestamp is ours
            kept.append(msg)
        return kept

    def close(self) -> None:
        """Persist the signer's timestamp (a clean shutdown); a no-op without signing."""
        if self.signer is not None:
            self.signer.close()


def signing_verdict(msg: mavlink.MAVLink_message) -> Verdict | None:
    """The signing verdict of a message a signing :class:`WireCodec` accepted (``kind`` "ok":
    correctly signed; "unsigned_allowed": RADIO_STATUS), or None when nothing verified it."""
    return getattr(msg, "signing_verdict", None)
