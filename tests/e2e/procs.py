"""Helpers for end-to-end tests that drive real subprocesses."""

from __future__ import annotations

import os
import selectors
import subprocess
import threading
import time


def read_lines(proc: subprocess.Popen, n: int, timeout_s: float = 30.0) -> list[str]:
    """The first ``n`` stdout lines, read from the raw descriptor (no buffering surprises)."""
    fd = proc.stdout.fileno()
    buf = b""
    sel = selectors.DefaultSelector()
    sel.register(fd, selectors.EVENT_READ)
    end = time.monotonic() + timeout_s
    while buf.count(b"\n") < n and time.monotonic() < end:
        if sel.select(max(0.0, end - time.monotonic())):
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            buf += chunk
    sel.close()
    lines = buf.decode().splitlines()[:n]
    if len(lines) < n:
        proc.kill()
        raise AssertionError(f"printed {lines!r}; stderr: {proc.stderr.read()}")
    return lines


class Lines:
    """Collects a process's stdout lines in a thread (a select() on a buffered text pipe would
    wait for bytes that already sit in Python's buffer)."""

    def __init__(self, proc) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self.times: list[float] = []  # time.monotonic() when each line arrived
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._pump, daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        try:
            for line in self.proc.stdout:
                with self._cond:
                    self.lines.append(line.rstrip("\n"))
                    self.times.append(time.monotonic())
                    self._cond.notify_all()
        except (ValueError, OSError):
            pass  # the pipe was closed under us (first() timed out and reaped the process)
        with self._cond:
            self.lines.append(None)  # end of output
            self._cond.notify_all()

    def first(self, n: int, timeout_s: float) -> list[str]:
        with self._cond:
            ok = self._cond.wait_for(lambda: len(self.lines) >= n or None in self.lines, timeout_s)
            got = [x for x in self.lines[:n] if x is not None]
        if not ok or len(got) < n:
            self.proc.kill()
            _, err = self.proc.communicate(timeout=10)
            raise AssertionError(
                f"expected {n} endpoint lines within {timeout_s} s; got {got}; "
                f"exit {self.proc.returncode}; stderr: {err[-2000:]}"
            )
        return got

    def all(self, timeout_s: float = 30.0) -> str:
        self._thread.join(timeout_s)
        return "\n".join(x for x in self.lines if x is not None)
