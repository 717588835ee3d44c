"""One endpoint's MAVLink 2 signing: :class:`LinkSigning` and the link ID of each frame.

What ``link.wire.WireCodec`` is given to sign and verify with (the rules themselves:
``link/signing/frames.py``, after mavlink-devguide ``en/guide/message_signing.md``).

On an endpoint (:class:`LinkSigning`, used by ``link.wire.WireCodec``)
-----------------------------------------------------------------------
One :class:`LinkSigning` per endpoint says everything: the key, the clock, the optional
timestamp file. The codec signs every frame it packs and verifies every frame it parses; a
frame whose verdict is not accepted is counted (``signing_<kind>`` among the endpoint's
counters: ``signing_unsigned``, ``signing_bad_signature``, ``signing_replay``,
``signing_too_old``, ``signing_malformed``; accepted: ``signing_ok``,
``signing_unsigned_allowed``) and dropped before any handler sees it, so with a key nothing
but RADIO_STATUS acts on an endpoint unless correctly signed -- requests included (the spec:
"All other packets will be rejected if not signed!"; see ``firmware_model/firmware/endpoint.py``).

Link IDs. With ``link_id=None`` (the default) each frame is signed with link ID = its
``target_system`` (0 for a message without one, as HEARTBEAT): the runners group an
endpoint's output per destination (``GroundEndpoint.poll``'s keys) and may reorder it
*between* destinations (sorted keys in lockstep, per-address datagrams in real time), but
never within one. Every destination's bytes are then one stream (link ID, sysid, compid) whose
timestamps increase in the order they reach the wire, which the receivers' replay rule needs.
A receiver keeps a separate last timestamp per link ID, so a frame meant for vehicle 2 can
never make a frame for vehicle 1 look like a replay.

Per-vehicle keys. A fleet may give each vehicle its own key (``[[vehicle]] signing_key_file``),
so that one airframe's key, if it is lost, commands no other. The station then signs each
vehicle's stream with that vehicle's key (``LinkSigning.link_keys``: link ID -> key; its
HEARTBEAT goes once per vehicle, link ID = the vehicle's sysid, as no key is common) and
verifies each sender with its own (``LinkSigning.sender_keys``: sysid -> key). A vehicle with
its own key takes only the frames signed for its link ID or link 0 (``LinkSigning.link_filter``):
the others on a shared radio are another vehicle's (``other_link``, counted, never verified).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from link.signing.frames import DEFAULT_ACCEPT_UNSIGNED, Signer, Verifier
from link.signing.keys import check_key
from link.signing.timestamps import TimestampStore
from link.validate import Check


def link_id_of(msg) -> int:
    """The link ID a frame of ``msg`` is signed with: its ``target_system`` (0 when the message
    has none, or it is out of range); see "Link IDs" in the module docstring."""
    target = getattr(msg, "target_system", 0)
    return target if isinstance(target, int) and 0 <= target <= 255 else 0


@dataclass(frozen=True)
class LinkSigning:
    """How one endpoint signs what it sends and verifies what it hears.

    Parameters
    ----------
    key
        The 32-byte secret key (never in ``repr``).
    timestamp_source
        The clock in signing units: ``unix_timestamp_source(time.time)`` in real time, the
        virtual clock in lockstep.
    store_path
        Optional :class:`TimestampStore` file for the signer (the station's).
    accept_unsigned
        Message ids accepted without a valid signature (default RADIO_STATUS).
    link_id
        None: per frame, the message's target system (:func:`link_id_of`); else this one.
    link_keys, sender_keys
        Per-vehicle keys (module docstring), the station's: the key to sign each link ID with,
        and each sender's (sysid) to verify with; ``key`` may then be None (no common key).
    link_filter
        Per-vehicle keys, a vehicle's: its sysid (frames signed for another link ID are
        ``other_link``).
    """

    key: bytes | None = field(repr=False)
    timestamp_source: Callable[[], int] = field(repr=False)
    store_path: Path | None = None
    accept_unsigned: frozenset = DEFAULT_ACCEPT_UNSIGNED
    link_id: int | None = None
    link_keys: dict | None = field(default=None, repr=False)
    sender_keys: dict | None = field(default=None, repr=False)
    link_filter: int | None = None

    def __post_init__(self) -> None:
        check = Check(self)
        if self.key is not None or not (self.link_keys and self.sender_keys):
            try:
                check_key(self.key)
            except ValueError as exc:
                check.fail(str(exc), "key")
        check.rule(
            callable(self.timestamp_source),
            "timestamp_source must be a callable returning a signing timestamp",
            "timestamp_source",
        )
        if self.link_id is not None:
            check.integer("link_id", ge=0, le=255)

    def signer(self) -> Signer:
        """A new :class:`Signer` (resuming from the store, when there is one)."""
        store = None if self.store_path is None else TimestampStore(self.store_path)
        return Signer(
            self.key,
            0 if self.link_id is None else self.link_id,
            self.timestamp_source,
            store=store,
            link_keys=self.link_keys,
        )

    def verifier(self, counters: dict[str, int] | None = None, counter_prefix: str = "signing_") -> Verifier:
        """A new :class:`Verifier` counting into ``counters`` as ``signing_<kind>``."""
        return Verifier(
            self.key,
            accept_unsigned=self.accept_unsigned,
            now_timestamp=self.timestamp_source,
            counters=counters,
            counter_prefix=counter_prefix,
            sender_keys=self.sender_keys,
            link_filter=self.link_filter,
        )

    @property
    def per_vehicle(self) -> bool:
        """Per-vehicle keys on the station's side: no key is common, so nothing is broadcast."""
        return self.key is None

    def link_id_for(self, msg) -> int:
        return link_id_of(msg) if self.link_id is None else self.link_id
