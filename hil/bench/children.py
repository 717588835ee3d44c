"""Processes the bench starts, and the guarantee that they end with it.

Each child runs in its own session (``start_new_session``), so that it and anything it starts
form one process group that :meth:`Child.stop` ends: SIGTERM, then SIGKILL after a grace time.
Its stdout and stderr are read by threads into queues (a child that fills a pipe nobody reads
would block), so the bench can wait for its endpoint lines with a timeout and show its last
words if it dies. :class:`Children` ends them all on exit, however the block is left.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import threading
import time
from collections import deque

STOP_GRACE_S = 5.0  # assumed: a child that ignores SIGTERM this long is killed
TAIL_LINES = 20  # stderr lines kept per child for the error message


class ChildError(RuntimeError):
    """A child that failed to start or died: one line for the user."""


class Child:
    """One spawned process with line queues on its stdout and stderr."""

    def __init__(
        self, name: str, argv: list[str], env: dict | None = None, stdin: bool = False, cwd: str | None = None
    ) -> None:
        self.name = name
        self.argv = argv
        self.proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
            start_new_session=True,
            env=env,
            cwd=cwd,
        )
        self.stdout: queue.Queue[str | None] = queue.Queue()
        self.stderr_tail: deque[str] = deque(maxlen=TAIL_LINES)
        self.stderr_lines: queue.Queue[str] = queue.Queue(maxsize=1000)
        self._threads = [
            threading.Thread(target=self._pump_out, daemon=True),
            threading.Thread(target=self._pump_err, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _pump_out(self) -> None:
        for line in self.proc.stdout:
            self.stdout.put(line.rstrip("\n"))
        self.stdout.put(None)

    def _pump_err(self) -> None:
        for line in self.proc.stderr:
            line = line.rstrip("\n")
            self.stderr_tail.append(line)
            try:
                self.stderr_lines.put_nowait(line)
            except queue.Full:  # nobody is reading them: keep the tail only
                pass

    def lines(self, count: int, timeout_s: float) -> list[str]:
        """The next ``count`` stdout lines, waiting at most ``timeout_s`` in all."""
        out: list[str] = []
        deadline = time.monotonic() + timeout_s
        while len(out) < count:
            try:
                line = self.stdout.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise ChildError(
                    f"{self.name} printed {len(out)} of {count} endpoint lines in {timeout_s:g} s"
                    + self._last_words()
                ) from None
            if line is None:
                self.proc.wait()
                raise ChildError(
                    f"{self.name} exited with code {self.proc.returncode} before it was ready"
                    + self._last_words()
                )
            out.append(line)
        return out

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def _last_words(self) -> str:
        time.sleep(0.05)  # let the stderr thread catch the last lines
        tail = [ln for ln in self.stderr_tail if ln.strip()]
        return f": {tail[-1]}" if tail else ""

    def died(self) -> str:
        """One line saying how it ended."""
        return f"{self.name} exited with code {self.proc.returncode}" + self._last_words()

    def stop(self, grace_s: float = STOP_GRACE_S) -> int | None:
        """End the child's process group: SIGTERM, then SIGKILL after ``grace_s``."""
        if self.proc.poll() is None:
            _signal_group(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                _signal_group(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        else:  # the leader is gone; anything it left in its group goes too
            _signal_group(self.proc.pid, signal.SIGKILL)
        for t in self._threads:
            t.join(timeout=1.0)
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        return self.proc.returncode


def _signal_group(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


class Children:
    """The bench's children; a context manager that stops every one of them on exit."""

    def __init__(self) -> None:
        self.all: list[Child] = []

    def start(self, name: str, argv: list[str], stdin: bool = False, cwd: str | None = None) -> Child:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        child = Child(name, argv, env=env, stdin=stdin, cwd=cwd)
        self.all.append(child)
        return child

    def dead(self) -> Child | None:
        """The first child that has exited, if any."""
        return next((c for c in self.all if not c.alive), None)

    def stop_all(self) -> dict[str, int | None]:
        codes = {}
        for c in reversed(self.all):  # the vehicles before the radio they talk through
            codes[c.name] = c.stop()
        return codes

    def __enter__(self) -> Children:
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()
