"""``serial:DEVICE[?baud=N][&rtscts=0|1]``: a real (or virtual) serial device via pyserial.

The port is opened raw 8N1, non-blocking. A device that disappears (USB unplugged, the far end
of a pty closed) is counted in ``stats`` and reads return ``b""``; nothing raises after open.
"""

from __future__ import annotations

import serial

from link.transports import URL_GRAMMAR, Transport, TransportError, check_options

DEFAULT_BAUD = 57600  # assumed: the common SiK/MAVLink telemetry rate
READ_CHUNK_BYTES = 4096


def _parse_bool(url: str, key: str, value: str) -> bool:
    if value in ("1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off", ""):
        return False
    raise TransportError(f"option {key}={value!r} must be 0 or 1 in {url!r}; {URL_GRAMMAR}")


class SerialTransport(Transport):
    """A pyserial device. Options: ``baud`` (default 57600), ``rtscts`` (default 0)."""

    scheme = "serial"

    def __init__(self, url: str, port: serial.Serial) -> None:
        super().__init__()
        self.url = url
        self.port = port
        self.endpoint = port.port

    @classmethod
    def from_url(cls, url: str, rest: str, options: dict[str, str]) -> SerialTransport:
        check_options(url, options, ("baud", "rtscts"))
        if not rest:
            raise TransportError(f"serial needs a device path in {url!r}; {URL_GRAMMAR}")
        try:
            baud = int(options.get("baud", DEFAULT_BAUD))
        except ValueError:
            raise TransportError(
                f"option baud={options['baud']!r} is not an integer in {url!r}; {URL_GRAMMAR}"
            ) from None
        if baud <= 0:
            raise TransportError(f"option baud={baud} must be positive in {url!r}; {URL_GRAMMAR}")
        rtscts = _parse_bool(url, "rtscts", options.get("rtscts", "0"))
        try:
            port = serial.Serial(rest, baudrate=baud, rtscts=rtscts, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(f"cannot open {url!r}: {exc}") from None
        return cls(url, port)

    def _read_ready(self, max_bytes: int | None = None) -> bytes:
        try:
            size = max(self.port.in_waiting, READ_CHUNK_BYTES)
            if max_bytes is not None:
                size = max(1, min(size, max_bytes))
            return self.port.read(size)
        except (serial.SerialException, OSError):  # device gone / far end of a pty closed
            self.stats.read_errors += 1
            self.stats.count("read_error")
            return b""

    def write(self, data: bytes) -> None:
        if not data or self.closed:
            return
        try:
            n = self.port.write(bytes(data)) or 0
        except serial.SerialTimeoutException:  # write_timeout=0: output buffer full
            n = 0
            self.stats.count("buffer_full")
        except (serial.SerialException, OSError):
            n = 0
            self.stats.write_errors += 1
            self.stats.count("write_error")
        self.stats.wrote(len(data), n)

    def fileno(self) -> int:
        return self.port.fileno()

    def close(self) -> None:
        if not self.closed:
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass
        super().close()
