"""The exit codes every run of ``gcs`` shares, each declared with what it means.

One table for the lockstep run, the real-time station, the bench (``hil/bench/session.py``),
the campaign (``gcs sweep``, ``hil/cli/sweep.py``) and the preflight (``gcs check``), so that
they cannot drift apart: the command lines (``hil/cli/``) and the runs they start
(``hil/bench``, ``hil/campaign``) all import it from here, below both of them.
"""

from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    """A process exit code and its meaning (:attr:`meaning`, printed by the bench's summary)."""

    meaning: str

    def __new__(cls, code: int, meaning: str) -> ExitCode:
        member = int.__new__(cls, code)
        member._value_ = code
        member.meaning = meaning
        return member

    OK = 0, "the run ended at its duration (and, with --check, every check passed)"
    CHECKS_FAILED = 1, "with --check: a check failed"
    BAD_INPUT = 2, "bad input (a fleet file, an argument): nothing started"
    NO_VEHICLE = 3, "no vehicle ever reported a position"
    CHILD_DIED = 4, "a process the bench started died (its last words are printed)"
    INTERRUPTED = 130, "interrupted by SIGINT or SIGTERM (summary.json is still written)"
