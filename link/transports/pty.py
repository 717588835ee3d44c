"""``pty:[?link=PATH]``: a new pseudo-terminal pair, the virtual serial port.

The transport holds the master side; a peer (MAVProxy, QGroundControl, the firmware model,
``serial:`` in another process) opens the slave, whose path is ``endpoint``. Both sides are
put in raw mode (termios: no echo, no line editing, no CR/LF mapping, 8 bits) so MAVLink bytes
pass untouched, and the master is non-blocking.

The transport keeps its own descriptor on the slave open, so the master never sees EIO
between peers, and the raw settings persist until a peer changes them. Bytes written while
no peer reads wait in the kernel's tty buffer; when that is full, up to
``PENDING_LIMIT_BYTES`` more wait here and then writes are dropped and counted.
"""

from __future__ import annotations

import errno
import os
import tty

from link.transports import URL_GRAMMAR, Transport, TransportError, check_options

READ_CHUNK_BYTES = 65536
PENDING_LIMIT_BYTES = 65536  # bytes held in user space when the tty buffer is full


class PtyTransport(Transport):
    """A pseudo-terminal pair. Option: ``link=PATH`` makes a symlink PATH -> slave device."""

    scheme = "pty"

    def __init__(self, url: str, link_path: str | None = None) -> None:
        super().__init__()
        self.url = url
        self.master_fd, self.slave_fd = os.openpty()
        try:
            tty.setraw(self.master_fd)
            tty.setraw(self.slave_fd)
            os.set_blocking(self.master_fd, False)
            self.slave_path = os.ttyname(self.slave_fd)
            self.link_path = None
            if link_path:
                if os.path.islink(link_path):
                    os.unlink(link_path)
                os.symlink(self.slave_path, link_path)
                self.link_path = link_path
        except OSError as exc:
            self._close_fds()
            raise TransportError(f"cannot open {url!r}: {exc}") from None
        self.endpoint = self.slave_path
        self._pending = bytearray()

    @classmethod
    def from_url(cls, url: str, rest: str, options: dict[str, str]) -> PtyTransport:
        check_options(url, options, ("link",))
        if rest:
            raise TransportError(f"pty takes no device ({rest!r}) in {url!r}; {URL_GRAMMAR}")
        link_path = options.get("link")
        if link_path == "":
            raise TransportError(f"option link= needs a path in {url!r}; {URL_GRAMMAR}")
        return cls(url, link_path)

    def _read_ready(self, max_bytes: int | None = None) -> bytes:
        size = READ_CHUNK_BYTES if max_bytes is None else max(1, min(max_bytes, READ_CHUNK_BYTES))
        try:
            return os.read(self.master_fd, size)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: no slave open (cannot happen while we hold it, kept for safety)
            self.stats.read_errors += 1
            self.stats.count("read_oserror")
            return b""

    @property
    def pending_bytes(self) -> int:
        """Bytes accepted by :meth:`write` but not yet in the kernel's tty buffer."""
        return len(self._pending)

    def flush_pending(self) -> None:
        """Push held bytes into the tty buffer as far as it takes them (never blocks)."""
        while self._pending and not self.closed:
            try:
                n = os.write(self.master_fd, self._pending)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self.stats.write_errors += 1
                self.stats.count("write_oserror" if exc.errno != errno.EIO else "no_peer")
                self.stats.bytes_dropped += len(self._pending)
                self._pending.clear()
                return
            self.stats.bytes_written += n
            del self._pending[:n]

    def write(self, data: bytes) -> None:
        if not data or self.closed:
            return
        self.stats.writes += 1
        room = PENDING_LIMIT_BYTES - len(self._pending)
        if len(data) > room:
            self.stats.bytes_dropped += len(data) - max(room, 0)
            self.stats.count("buffer_full")
            data = data[: max(room, 0)]
        self._pending += data
        self.flush_pending()

    def fileno(self) -> int:
        return self.master_fd

    def _close_fds(self) -> None:
        for fd in (self.master_fd, self.slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass

    def close(self) -> None:
        if not self.closed:
            self._close_fds()
            if self.link_path and os.path.islink(self.link_path):
                try:
                    os.unlink(self.link_path)
                except OSError:
                    pass
        super().close()
