"""UDP transports: ``udpout:HOST:PORT`` (client) and ``udpin:HOST:PORT`` (server).

One datagram is one :meth:`read` result, so MAVLink-over-UDP framing (one or more whole frames
per datagram) is preserved. Peer trouble never raises: Linux reports an ICMP "port
unreachable" as ``ConnectionRefusedError`` on a later call, and that is counted in
``stats.read_errors``/``stats.write_errors``.
"""

from __future__ import annotations

import socket

from link.transports import URL_GRAMMAR, Transport, TransportError, check_options

MAX_DATAGRAM_BYTES = 65535


def parse_host_port(url: str, rest: str) -> tuple[str, int]:
    """Parse ``HOST:PORT`` (``[v6addr]:PORT`` allowed); raise TransportError."""
    host, sep, port_txt = rest.rpartition(":")
    if not sep or not host:
        raise TransportError(f"expected HOST:PORT in {url!r}; {URL_GRAMMAR}")
    host = host.strip("[]")
    try:
        port = int(port_txt)
    except ValueError:
        raise TransportError(f"port {port_txt!r} is not an integer in {url!r}; {URL_GRAMMAR}") from None
    if not 0 <= port <= 65535:
        raise TransportError(f"port {port} out of range 0..65535 in {url!r}; {URL_GRAMMAR}")
    return host, port


def _family(host: str) -> int:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def _local_for(host: str) -> str:
    """Bind a client to loopback when it talks to loopback, else to any interface."""
    if host == "::1":
        return "::1"
    if host.startswith("127.") or host == "localhost":
        return "127.0.0.1"
    return ""


def _format(addr: tuple) -> str:
    host, port = addr[0], addr[1]
    return f"udp:[{host}]:{port}" if ":" in host else f"udp:{host}:{port}"


class _UdpTransport(Transport):
    datagram = True

    def __init__(self, url: str, sock: socket.socket) -> None:
        super().__init__()
        self.url = url
        self.sock = sock
        sock.setblocking(False)
        self.endpoint = _format(sock.getsockname())
        self.peer: tuple | None = None
        self.last_source: tuple | None = None  # the sender of the datagram read last

    def _read_ready(self, max_bytes: int | None = None) -> bytes:
        try:
            data, addr = self.sock.recvfrom(MAX_DATAGRAM_BYTES)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # ConnectionRefusedError from an ICMP unreachable, etc.
            self.stats.read_errors += 1
            self.stats.count("read_oserror")
            return b""
        self._on_datagram(addr)
        return data

    def _on_datagram(self, addr: tuple) -> None:
        self.last_source = addr

    def write(self, data: bytes) -> None:
        if not data or self.closed:
            return
        if self.peer is None:
            self.stats.bytes_dropped += len(data)
            self.stats.count("no_peer")
            return
        try:
            self.sock.sendto(bytes(data), self.peer)
        except OSError:  # refused, ENOBUFS, EAGAIN, network down: count, never raise
            self.stats.write_errors += 1
            self.stats.bytes_dropped += len(data)
            self.stats.count("write_oserror")
            return
        self.stats.wrote(len(data), len(data))

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        if not self.closed:
            self.sock.close()
        super().close()


class UdpOutTransport(_UdpTransport):
    """``udpout:HOST:PORT``: sends every write to HOST:PORT and reads the replies.

    The socket binds an ephemeral local port at once (so ``endpoint``, the local address, is
    known before the first write) and is connected, so only the server's replies are read and
    a closed server port shows up as counted errors. No options.
    """

    scheme = "udpout"

    @classmethod
    def from_url(cls, url: str, rest: str, options: dict[str, str]) -> UdpOutTransport:
        check_options(url, options, ())
        host, port = parse_host_port(url, rest)
        if port == 0:
            raise TransportError(f"udpout needs a destination port, not 0, in {url!r}; {URL_GRAMMAR}")
        sock = socket.socket(_family(host), socket.SOCK_DGRAM)
        try:
            sock.bind((_local_for(host), 0))
            remote = socket.getaddrinfo(host, port, sock.family, socket.SOCK_DGRAM)[0][4]
            sock.connect(remote)  # replies only from the server; ICMP errors get reported
        except OSError as exc:
            sock.close()
            raise TransportError(f"cannot open {url!r}: {exc}") from None
        t = cls(url, sock)
        t.peer = remote
        return t


class UdpInTransport(_UdpTransport):
    """``udpin:HOST:PORT``: binds HOST:PORT; writes go to the last peer that sent.

    Before any peer has sent, writes are dropped and counted as ``no_peer``. No options.
    Following the last sender lets any local process take the replies with one empty
    datagram, so this default is for a socket that must accept several senders and whose
    owner decides itself where replies go (the identity binding, ``link/peer_binding.py``):
    it sets ``follow_sender = False`` and ``peer`` as it decides; ``last_source`` is the
    sender of the datagram read last either way. A socket with one peer calls
    :meth:`bind_first_valid` (or :meth:`bind_to`) instead.
    """

    scheme = "udpin"
    follow_sender = True
    # with bind_first_valid / bind_to: the one peer's datagrams only (see _on_datagram)
    _accept = None
    foreign_datagrams = 0  # dropped: from another sender than the bound peer
    unbound_datagrams = 0  # dropped: before the peer was bound, and not a valid first datagram
    last_foreign: tuple | None = None  # the sender of the latest foreign datagram

    def bind_first_valid(self, valid) -> None:
        """Bind the peer to the first sender whose datagram ``valid(data)`` accepts (a valid
        MAVLink frame, say) and never move it: every datagram from another sender is dropped
        unread and counted in ``foreign_datagrams`` (before the binding: ``unbound_datagrams``)."""
        self.follow_sender = False
        self._accept = valid

    def bind_to(self, addr: tuple) -> None:
        """Bind the peer to ``addr`` (told by whoever started it); others as :meth:`bind_first_valid`."""
        self.follow_sender = False
        self._accept = lambda data: False
        self.peer = tuple(addr)

    def _read_ready(self, max_bytes: int | None = None) -> bytes:
        if self._accept is None:
            return super()._read_ready(max_bytes)
        self.last_source = None
        data = super()._read_ready(max_bytes)
        addr = self.last_source
        if addr is None:  # no datagram
            return data
        if self.peer is None:
            if not self._accept(data):
                self.unbound_datagrams += 1
                self.stats.count("unbound_datagram")
                return b""
            self.peer = addr
        elif addr != self.peer:
            self.foreign_datagrams += 1
            self.last_foreign = addr
            self.stats.count("foreign_datagram")
            return b""
        return data

    @classmethod
    def from_url(cls, url: str, rest: str, options: dict[str, str]) -> UdpInTransport:
        check_options(url, options, ())
        host, port = parse_host_port(url, rest)
        sock = socket.socket(_family(host), socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError as exc:
            sock.close()
            raise TransportError(f"cannot bind {url!r}: {exc}") from None
        return cls(url, sock)

    def _on_datagram(self, addr: tuple) -> None:
        self.last_source = addr
        if self.follow_sender:
            self.peer = addr
