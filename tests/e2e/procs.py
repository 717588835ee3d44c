"""Helpers for end-to-end tests that drive real subprocesses."""

from __future__ import annotations

import os
import selectors
import subprocess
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
