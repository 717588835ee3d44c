"""MAVLink 2 signing keys: the 32-byte secret, its key file, and the passphrase key.

The MAVLink specification (mavlink-devguide ``en/guide/message_signing.md``, mavlink.io's
"Message Signing" page): "The secret key is 32 bytes of binary data" (:data:`KEY_LEN`); SHA-256
of a passphrase is the spec's recommended key (MAVProxy's ``passphrase_to_key``:
:func:`key_from_passphrase`).

A key file (:func:`load_key_file`, :func:`write_key_file`) holds the key as 64 hex characters
on one line, mode 0o600 or stricter: a file that group or others may read or write is refused.
Keys are never logged, formatted into messages or shown in ``repr``; every error
(:class:`SigningKeyError`) names the file and the problem, never the key.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
from pathlib import Path

KEY_LEN = 32  # spec: "The secret key is 32 bytes of binary data"
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


class SigningKeyError(ValueError):
    """A signing key file that cannot be used; the message names the file and the problem."""


def check_key(key) -> bytes:
    """``key`` as bytes; ValueError unless it is exactly :data:`KEY_LEN` bytes (never shown)."""
    if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_LEN:
        got = f"{len(key)} bytes" if isinstance(key, (bytes, bytearray)) else type(key).__name__
        raise ValueError(f"signing key must be {KEY_LEN} bytes; got {got}")
    return bytes(key)


def load_key_file(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte key in ``path``: 64 hex characters on one line (surrounding whitespace ok).

    Raises :class:`SigningKeyError`, naming the file and the problem, when the file is missing,
    unreadable, not a regular file, readable or writable by group or others (``mode & 0o077``),
    or not 64 hex characters. The key itself never appears in a message.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise SigningKeyError(f"signing key file {path}: does not exist") from None
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot be read ({exc.strerror})") from None
    try:
        st = os.fstat(fd)  # the file opened, not whatever the name points to by now
        if not stat.S_ISREG(st.st_mode):
            raise SigningKeyError(f"signing key file {path}: not a regular file")
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise SigningKeyError(
                f"signing key file {path}: mode {mode:#o} lets group or others read or write it; "
                f"it must be 0o600 or stricter (chmod 600 {path})"
            )
        try:
            raw = os.read(fd, 4096)
        except OSError as exc:
            raise SigningKeyError(f"signing key file {path}: cannot be read ({exc.strerror})") from None
    finally:
        os.close(fd)
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise SigningKeyError(f"signing key file {path}: not ASCII; expected 64 hex characters") from None
    if "\n" in text or "\r" in text:
        raise SigningKeyError(f"signing key file {path}: more than one line; expected 64 hex characters")
    if not _HEX_KEY.fullmatch(text):
        what = f"{len(text)} characters" if len(text) != 64 else "64 characters, not all hex digits"
        raise SigningKeyError(f"signing key file {path}: holds {what}; expected 64 hex characters")
    return bytes.fromhex(text)


def write_key_file(path, key: bytes) -> None:
    """Create ``path`` with mode 0o600 holding ``key`` as 64 hex characters and a newline.

    Refuses (SigningKeyError) to overwrite an existing file.
    """
    key = check_key(key)
    path = Path(path)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SigningKeyError(f"signing key file {path}: already exists; not overwritten") from None
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot be created ({exc.strerror})") from None
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        os.write(fd, (key.hex() + "\n").encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of a passphrase: the spec's recommended key, MAVProxy's ``passphrase_to_key``."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()
