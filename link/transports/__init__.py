"""Transports as URL schemes: one small class per scheme, as pyserial's ``urlhandler`` package.

This package owns how the link's byte streams reach the outside world. It knows nothing about
MAVLink or the radio: a transport moves opaque bytes, never raises because a peer vanished
(it counts the event instead), and exposes a file descriptor for selectors.

URL grammar (``open_transport`` restates it in every error)::

    udpout:HOST:PORT             UDP client: sends to HOST:PORT, receives the replies
    udpin:HOST:PORT              UDP server: binds HOST:PORT (PORT 0 = ephemeral); replies go
                                 to the last peer that sent a datagram
    tcp:HOST:PORT[?timeout=S]    TCP client: connects to HOST:PORT (retrying for S seconds,
                                 default 10), reconnects if the server drops it
    tcpin:HOST:PORT              TCP server: listens on HOST:PORT (PORT 0 = ephemeral) and
                                 serves one peer at a time
    serial:DEVICE[?baud=N][&rtscts=0|1]
                                 a pyserial device (baud default 57600, rtscts default 0)
    pty:[?link=PATH]             a new pseudo-terminal pair; ``endpoint`` is the slave device
                                 path (e.g. /dev/pts/5); ``link`` makes a symlink PATH -> slave

A ``//`` after the colon is tolerated (``udpin://127.0.0.1:0``). Options are ``?key=value``
pairs joined by ``&``; an unknown scheme or option raises :class:`TransportError`.

Example
-------
>>> from link.transports import open_transport
>>> with open_transport("udpin:127.0.0.1:0") as server:   # doctest: +SKIP
...     print(server.endpoint)                              # udp:127.0.0.1:40123
"""

from __future__ import annotations

import importlib
import select
from dataclasses import dataclass, field
from urllib.parse import parse_qsl

__all__ = [
    "Transport",
    "TransportError",
    "TransportStats",
    "open_transport",
    "URL_GRAMMAR",
    "SCHEMES",
]

URL_GRAMMAR = (
    "transport URLs are: 'udpout:HOST:PORT' | 'udpin:HOST:PORT' (PORT 0 = ephemeral) | "
    "'tcp:HOST:PORT[?timeout=S]' | 'tcpin:HOST:PORT' | 'serial:DEVICE[?baud=N][&rtscts=0|1]' | 'pty:[?link=PATH]'"
)

# scheme -> "module:class", imported on first use (pyserial's protocol_handler_packages idea).
SCHEMES: dict[str, str] = {
    "udpout": "link.transports.udp:UdpOutTransport",
    "udpin": "link.transports.udp:UdpInTransport",
    "tcp": "link.transports.tcp:TcpClientTransport",
    "tcpin": "link.transports.tcp:TcpServerTransport",
    "serial": "link.transports.serial_port:SerialTransport",
    "pty": "link.transports.pty:PtyTransport",
}


class TransportError(ValueError):
    """A transport URL or option is invalid, or the transport could not be opened."""


@dataclass
class TransportStats:
    """Counters every transport keeps instead of raising on peer trouble."""

    bytes_read: int = 0
    bytes_written: int = 0
    reads: int = 0
    writes: int = 0
    bytes_dropped: int = 0  # write() could not deliver these (no peer, buffer full, error)
    write_errors: int = 0  # OS errors swallowed on write (peer gone, EAGAIN, ...)
    read_errors: int = 0  # OS errors swallowed on read (ICMP refused, EIO, ...)
    notes: dict[str, int] = field(default_factory=dict)  # per-cause counts, e.g. {"no_peer": 3}

    def count(self, cause: str, n: int = 1) -> None:
        self.notes[cause] = self.notes.get(cause, 0) + n

    def wrote(self, offered: int, written: int) -> None:
        """One write() call: ``written`` of the ``offered`` bytes delivered, the rest dropped."""
        self.writes += 1
        self.bytes_written += written
        if written < offered:
            self.bytes_dropped += offered - written


class Transport:
    """Base class: an open byte stream with a printable endpoint.

    Subclasses set ``endpoint`` and implement :meth:`_read_ready`, :meth:`write`,
    :meth:`fileno` and :meth:`close`. :meth:`read` waits with ``select`` and then calls
    ``_read_ready``.

    Attributes
    ----------
    url : str
        The URL the transport was opened with.
    endpoint : str
        Printable address a peer can attach to: ``udp:HOST:PORT`` (the socket this transport
        receives on; attach with ``udpout:HOST:PORT``) or a device path such as ``/dev/pts/5``.
    stats : TransportStats
        Byte and error counters.
    """

    scheme: str = ""
    url: str = ""
    endpoint: str = ""
    datagram: bool = False  # True: reads return whole datagrams and the writer cannot be held off

    def __init__(self) -> None:
        self.stats = TransportStats()
        self.closed = False

    # -- options -----------------------------------------------------------------------
    @classmethod
    def from_url(cls, url: str, rest: str, options: dict[str, str]) -> Transport:
        """Build the transport from the URL remainder (after ``scheme:``) and its options."""
        raise NotImplementedError

    # -- IO ------------------------------------------------------------------------------
    def read(self, timeout_s: float = 0.0, max_bytes: int | None = None) -> bytes:
        """Return the bytes available now, waiting up to ``timeout_s``; ``b""`` on timeout.

        ``max_bytes`` caps a stream read (pty, serial) so a runner can leave bytes in the
        kernel buffer and thereby block the writer (backpressure); a UDP read always returns
        one whole datagram. Never raises because a peer vanished: such errors are counted in
        ``stats``.
        """
        if self.closed:
            return b""
        try:
            ready, _, _ = select.select([self.fileno()], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            self.stats.read_errors += 1
            return b""
        if not ready:
            return b""
        data = self._read_ready(max_bytes)
        if data:
            self.stats.reads += 1
            self.stats.bytes_read += len(data)
        return data

    def _read_ready(self, max_bytes: int | None) -> bytes:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        """Send ``data``; never raises on a missing peer (the bytes are counted as dropped)."""
        raise NotImplementedError

    def fileno(self) -> int:
        raise NotImplementedError

    @property
    def pending_bytes(self) -> int:
        """Bytes accepted by :meth:`write` but still held in user space (0 for most schemes)."""
        return 0

    def flush_pending(self) -> None:
        """Push held bytes on as far as the OS takes them, never blocking (no-op by default)."""

    def close(self) -> None:
        self.closed = True

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.url!r} endpoint={self.endpoint!r}>"


def parse_url(url: str) -> tuple[str, str, dict[str, str]]:
    """Split ``scheme:rest?k=v&k=v`` into (scheme, rest, options); raise TransportError."""
    if not isinstance(url, str) or ":" not in url:
        raise TransportError(f"bad transport URL {url!r}: no scheme; {URL_GRAMMAR}")
    scheme, _, rest = url.partition(":")
    scheme = scheme.strip().lower()
    if rest.startswith("//"):
        rest = rest[2:]
    rest, _, query = rest.partition("?")
    options: dict[str, str] = {}
    if query:
        try:
            pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=True)
        except ValueError as exc:
            raise TransportError(f"bad options in {url!r} ({exc}); {URL_GRAMMAR}") from None
        for key, value in pairs:
            if key in options:
                raise TransportError(f"option {key!r} given twice in {url!r}; {URL_GRAMMAR}")
            options[key] = value
    return scheme, rest, options


def check_options(url: str, options: dict[str, str], allowed: tuple[str, ...]) -> None:
    """Raise TransportError naming the first option not in ``allowed``."""
    for key in options:
        if key not in allowed:
            allowed_txt = ", ".join(allowed) if allowed else "none"
            raise TransportError(f"unknown option {key!r} in {url!r} (allowed: {allowed_txt}); {URL_GRAMMAR}")


def open_transport(url: str) -> Transport:
    """Open the transport a URL names (see the module docstring for the grammar).

    Raises
    ------
    TransportError
        Unknown scheme or option, a malformed address, or the OS refused to open it.
    """
    scheme, rest, options = parse_url(url)
    target = SCHEMES.get(scheme)
    if target is None:
        raise TransportError(f"unknown transport scheme {scheme!r} in {url!r}; {URL_GRAMMAR}")
    module_name, _, class_name = target.partition(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    return cls.from_url(url, rest, options)
