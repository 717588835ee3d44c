"""TCP transports: ``tcp:HOST:PORT`` (client) and ``tcpin:HOST:PORT`` (server, one peer).

A TCP stream carries MAVLink as a byte stream (as a serial port does), so reads return what
has arrived, not whole frames. ArduPilot SITL serves its first MAVLink port this way
(``--serial0 tcp:0``, TCP 5760 + 10 x instance), which is why the client exists.

The selector contract of :class:`~link.transports.Transport` is that ``fileno()`` never
changes (the station registers it once). A TCP connection can end and a new one start, so
each transport owns one stable descriptor and moves the live socket onto it with
``os.dup2``: the connected socket while connected, the listening socket while a server
waits for a peer, and an idle pipe (never readable) while a client is between connections,
so a dead peer never makes the selector spin. Peer trouble never raises after open: it is
counted in ``stats`` (``peer_closed``, ``reconnects``, ``not_connected``).
"""

from __future__ import annotations

import errno
import os
import socket
import time

from link.transports import URL_GRAMMAR, Transport, TransportError, check_options
from link.transports.udp import parse_host_port

READ_CHUNK_BYTES = 65536
DEFAULT_CONNECT_TIMEOUT_S = 10.0  # a SITL process listens within about a second of its start
RECONNECT_INTERVAL_S = 1.0  # a lost client connection is retried at most this often
_RETRY_PAUSE_S = 0.1


def _family(host: str) -> int:
    return socket.AF_INET6 if ":" in host else socket.AF_INET


def _format(addr: tuple) -> str:
    host, port = addr[0], addr[1]
    return f"tcp:[{host}]:{port}" if ":" in host else f"tcp:{host}:{port}"


class _TcpTransport(Transport):
    """One stable descriptor (``_fd``) onto which the live socket is duplicated."""

    def __init__(self, url: str) -> None:
        super().__init__()
        self.url = url
        self._idle_r, self._idle_w = os.pipe()  # never written: a descriptor that is never ready
        self._fd = os.dup(self._idle_r)
        self.connected = False

    def _park(self) -> None:
        """Point the stable descriptor at the idle pipe (no peer)."""
        os.dup2(self._idle_r, self._fd)
        self.connected = False

    def _adopt(self, sock: socket.socket) -> None:
        """Point the stable descriptor at ``sock`` and drop the original descriptor."""
        os.dup2(sock.fileno(), self._fd)
        sock.close()

    def _lost(self, cause: str) -> None:
        self.stats.count(cause)
        self._park()
        self._on_lost()

    def _on_lost(self) -> None:  # pragma: no cover - overridden
        pass

    def _read_ready(self, max_bytes: int | None = None) -> bytes:
        if not self.connected:
            return self._read_unconnected()
        size = READ_CHUNK_BYTES if max_bytes is None else max(1, min(READ_CHUNK_BYTES, max_bytes))
        try:
            data = os.read(self._fd, size)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # reset by the peer, etc.
            self.stats.read_errors += 1
            self._lost("peer_reset")
            return b""
        if not data:  # orderly close by the peer
            self._lost("peer_closed")
        return data

    def _read_unconnected(self) -> bytes:
        return b""

    def write(self, data: bytes) -> None:
        if not data or self.closed:
            return
        self._before_write()
        if not self.connected:
            self.stats.bytes_dropped += len(data)
            self.stats.count("not_connected")
            return
        try:
            n = os.write(self._fd, bytes(data))
        except BlockingIOError:  # the kernel's send buffer is full: drop, as a radio would
            n = 0
            self.stats.count("buffer_full")
        except OSError as exc:
            n = 0
            self.stats.write_errors += 1
            if exc.errno in (errno.ENOTCONN, errno.EPIPE, errno.ECONNRESET):
                self._lost("peer_closed")
            else:
                self.stats.count("write_oserror")
        self.stats.wrote(len(data), n)

    def _before_write(self) -> None:
        pass

    def fileno(self) -> int:
        return self._fd

    def close(self) -> None:
        if not self.closed:
            for fd in (self._fd, self._idle_r, self._idle_w):
                try:
                    os.close(fd)
                except OSError:
                    pass
        super().close()


class TcpClientTransport(_TcpTransport):
    """``tcp:HOST:PORT[?timeout=S]``: connects to a TCP server (ArduPilot SITL's 5760).

    Opening retries the connection for ``timeout`` seconds (default 10; a process started a
    moment ago may not listen yet) and raises :class:`TransportError` if it never succeeds.
    A connection lost later is retried from :meth:`write`, at most once a second, without
    blocking; writes meanwhile are dropped and counted as ``not_connected``.
    """

    scheme = "tcp"

    def __init__(self, url: str, remote: tuple) -> None:
        super().__init__(url)
        self.remote = remote
        self._next_attempt = 0.0
        self._connecting = False

    @classmethod
    def from_url(cls, url: str, rest: str, options: dict[str, str]) -> TcpClientTransport:
        check_options(url, options, ("timeout",))
        host, port = parse_host_port(url, rest)
        if port == 0:
            raise TransportError(f"tcp needs a destination port, not 0, in {url!r}; {URL_GRAMMAR}")
        try:
            timeout_s = float(options.get("timeout", DEFAULT_CONNECT_TIMEOUT_S))
        except ValueError:
            raise TransportError(
                f"option timeout={options['timeout']!r} is not a number in {url!r}; {URL_GRAMMAR}"
            ) from None
        try:
            remote = socket.getaddrinfo(host, port, _family(host), socket.SOCK_STREAM)[0][4]
        except OSError as exc:
            raise TransportError(f"cannot resolve {url!r}: {exc}") from None
        t = cls(url, remote)
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            sock = socket.socket(_family(host), socket.SOCK_STREAM)
            sock.settimeout(max(0.2, min(2.0, deadline - time.monotonic())))
            try:
                sock.connect(remote)
            except OSError as exc:
                sock.close()
                if time.monotonic() >= deadline:
                    t.close()
                    raise TransportError(f"cannot connect {url!r}: {exc}") from None
                time.sleep(_RETRY_PAUSE_S)
                continue
            break
        t._ready(sock)
        return t

    def _ready(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # a setpoint must not wait
        self.endpoint = _format(sock.getsockname())
        self._adopt(sock)
        self.connected = True
        self._connecting = False

    def _on_lost(self) -> None:
        self._connecting = False
        self._next_attempt = time.monotonic() + RECONNECT_INTERVAL_S

    def _before_write(self) -> None:
        if self.connected or self.closed:
            return
        if self._connecting:
            self._check_connecting()
            return
        if time.monotonic() < self._next_attempt:
            return
        self._next_attempt = time.monotonic() + RECONNECT_INTERVAL_S
        sock = socket.socket(_family(self.remote[0]), socket.SOCK_STREAM)
        sock.setblocking(False)
        rc = sock.connect_ex(self.remote)
        if rc not in (0, errno.EINPROGRESS):
            sock.close()
            self.stats.count("reconnect_failed")
            return
        self.stats.count("reconnects")
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._adopt(sock)
        self._connecting = True
        self._check_connecting()

    def _check_connecting(self) -> None:
        """Finish a non-blocking connect on the stable descriptor, or give it up."""
        sock = socket.socket(fileno=os.dup(self._fd))
        try:
            err = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
            if err:
                self._park()
                self._connecting = False
                self.stats.count("reconnect_failed")
                return
            try:
                sock.getpeername()
            except OSError:  # still in progress
                return
            self.endpoint = _format(sock.getsockname())
            self.connected = True
            self._connecting = False
        finally:
            sock.close()

    def _read_unconnected(self) -> bytes:
        if self._connecting:  # a failed connect makes the descriptor readable: settle it
            self._check_connecting()
        return b""


class TcpServerTransport(_TcpTransport):
    """``tcpin:HOST:PORT``: listens on HOST:PORT (PORT 0 = ephemeral), serves one peer at a time.

    The first connection is accepted when the descriptor becomes readable (any read does it);
    when that peer leaves, the next connection is accepted. Writes before a peer has connected
    are dropped and counted as ``not_connected``. ``endpoint`` is the listening address
    (``tcp:HOST:PORT``; attach with ``tcp:HOST:PORT``). No options.

    ``vouch``, when set, is asked of every connection's peer address before it is served: one it
    refuses is closed at once and counted as ``refused`` (the bench's SITL links take only the
    SITL process they started: any other process on the host may connect to a loopback port).
    """

    scheme = "tcpin"

    @classmethod
    def from_url(cls, url: str, rest: str, options: dict[str, str]) -> TcpServerTransport:
        check_options(url, options, ())
        host, port = parse_host_port(url, rest)
        listener = socket.socket(_family(host), socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((host, port))
            listener.listen(1)
        except OSError as exc:
            listener.close()
            raise TransportError(f"cannot listen on {url!r}: {exc}") from None
        listener.setblocking(False)
        t = cls(url)
        t.listener = listener
        t.endpoint = _format(listener.getsockname())
        t.peer: tuple | None = None
        t.vouch = None  # (peer address) -> bool: whom to serve (class docstring)
        t._on_lost()
        return t

    def _on_lost(self) -> None:
        self.peer = None
        os.dup2(self.listener.fileno(), self._fd)  # readable when the next peer connects

    def _read_unconnected(self) -> bytes:
        try:
            conn, addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            self.stats.read_errors += 1
            return b""
        if self.vouch is not None and not self.vouch(addr):
            conn.close()
            self.stats.count("refused")
            return b""
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.peer = addr
        self._adopt(conn)
        self.connected = True
        self.stats.count("accepted")
        return b""

    def close(self) -> None:
        if not self.closed:
            self.listener.close()
        super().close()
