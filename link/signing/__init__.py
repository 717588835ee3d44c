"""MAVLink 2 message signing: key files, the signer, the verifier, the persisted timestamp.

Owns the signing rules of the MAVLink specification (mavlink-devguide
``en/guide/message_signing.md``, the text of mavlink.io's "Message Signing" page) as sans-IO
cores, and the thin IO pieces around them. Every name is importable from here
(``from link.signing import load_key_file, LinkSigning``); each lives in one module:

- ``keys.py``: the 32-byte secret, the key file (:func:`load_key_file`,
  :func:`write_key_file`) and :func:`key_from_passphrase`;
- ``timestamps.py``: the signing timestamp (10 us since 2015), the clock source
  (:func:`unix_timestamp_source`) and the persisted timestamp (:class:`TimestampStore`,
  :func:`timestamp_file_for`) with ArduPilot's restart margin;
- ``frames.py``: the frame layout, :class:`Signer`, :class:`Verifier` and its :class:`Verdict`
  (the spec's sending and "Accepting signed packets" rules);
- ``endpoint.py``: one endpoint's signing, :class:`LinkSigning` (used by
  ``link.wire.WireCodec``), link IDs and per-vehicle keys.

Neither core reads a clock, a file or a socket; the clock is injected (``timestamp_source`` /
``now_timestamp``: callables returning the current timestamp in signing units, e.g.
``unix_timestamp_source(time.time)`` in a runner). pymavlink's signing
(``dialects/v20/common.py``: ``sign_packet``, ``check_signature``) is the reference
implementation; the tests check byte-for-byte interop.
"""

from link.signing.endpoint import LinkSigning, link_id_of
from link.signing.frames import (
    DEFAULT_ACCEPT_UNSIGNED,
    IFLAG_SIGNED,
    MAX_STREAMS,
    NEW_STREAM_LIMIT,
    RADIO_STATUS_MSGID,
    SIGNATURE_BLOCK_LEN,
    VERDICTS,
    Signer,
    Verdict,
    Verifier,
)
from link.signing.keys import KEY_LEN, SigningKeyError, key_from_passphrase, load_key_file, write_key_file
from link.signing.timestamps import (
    EPOCH_2015_UNIX_S,
    RESTART_MARGIN,
    SAVE_EVERY,
    TICKS_PER_S,
    TIMESTAMP_MAX,
    TimestampStore,
    TimestampStoreError,
    timestamp_file_for,
    timestamp_from_unix,
    unix_timestamp_source,
)

__all__ = [
    "KEY_LEN",
    "SIGNATURE_BLOCK_LEN",
    "IFLAG_SIGNED",
    "EPOCH_2015_UNIX_S",
    "TICKS_PER_S",
    "TIMESTAMP_MAX",
    "NEW_STREAM_LIMIT",
    "RESTART_MARGIN",
    "SAVE_EVERY",
    "MAX_STREAMS",
    "RADIO_STATUS_MSGID",
    "DEFAULT_ACCEPT_UNSIGNED",
    "VERDICTS",
    "SigningKeyError",
    "TimestampStoreError",
    "load_key_file",
    "write_key_file",
    "key_from_passphrase",
    "timestamp_from_unix",
    "unix_timestamp_source",
    "TimestampStore",
    "Signer",
    "Verdict",
    "Verifier",
    "LinkSigning",
    "link_id_of",
    "timestamp_file_for",
]
