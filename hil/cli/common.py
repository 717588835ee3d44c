"""The one command-line convention of ``gcs``, ``firmware-model`` and ``link-emu``.

Owns what the three programs share on their command lines, so that they behave alike:

- :class:`CliParser`: a bad argument is ONE line on stderr, ``PROG: error: MESSAGE``, and exit
  code 2 (``ExitCode.BAD_INPUT``; every code is ``hil/exit_codes.py``'s; argparse would print its
  usage too); the same for a bad fleet file
  (``PROG: FILE:LINE: KEY: PROBLEM``, ``hil.fleet.FleetError``), a bad URL or a bad number,
  always before anything starts (:func:`guarded`);
- argparse types that check numbers (:func:`number`: finite, in range) and transport URLs
  (:func:`transport_url`: the grammar of ``link.transports.URL_GRAMMAR``, checked without
  opening anything, as the fleet file's URLs are);
- subcommands: :func:`with_default_subcommand` lets ``link-emu --transport pty`` mean
  ``link-emu run --transport pty`` and ``gcs --lockstep`` mean ``gcs fly --lockstep``;
- every numeric option has a stated range, checked at parse time and shown in ``--help`` (the
  formatter appends ``[range ...]`` to the help of every :func:`number` option); the shared
  ones are here: seeds (:func:`seed`, 0..2**32-1, numpy's legacy seeding range), speed-ups
  (:data:`SPEEDUP_RANGE`), durations (:data:`DURATION_RANGE_S`), ports;
- ``--duration S`` is simulated (model) seconds in every program: the wall time is
  S / ``--speedup`` (:data:`DURATION_HELP`);
- signal handling: :func:`stop_on_signals`, a context manager that makes SIGINT and SIGTERM call
  a stop callback and puts the previous handlers back on exit.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

from hil.exit_codes import ExitCode
from hil.fleet import FleetError, check_transport_url
from link.transports import URL_GRAMMAR, TransportError

SEED_MAX = 2**32 - 1  # numpy's legacy seeding range; what every tool's --seed takes
# Real-time speed-up: the loops run on the wall clock K times fast, so the CPU they need grows
# with K. Measured (2-core machine): the paper bench (station + 3 vehicles) costs 0.157 CPU s per
# simulated second (gcs --fleet examples/paper-ideal.toml --speedup 1, --duration 20 minus 2), so
# two idle cores carry about K = 13; under load guidance stays on time only to K = 1..4 (gcs
# --speedup K --duration 20: 49.1 Hz and 14 late updates at 1, 40.6 Hz and 80 late at 4, under
# 2 Hz at 8..64). 32 leaves room for a machine a few times faster; above it no loop keeps up.
# Below 0.1, a 30 s scenario takes over 5 minutes.
SPEEDUP_RANGE = (0.1, 32.0)
DURATION_RANGE_S = (0.001, 86400.0)  # simulated seconds: up to a day
DURATION_HELP = (
    "stop after S simulated (model) seconds; the wall time is S / --speedup "
    "(default: run until SIGINT or SIGTERM)"
)
URL_HELP = URL_GRAMMAR[:1].upper() + URL_GRAMMAR[1:] + "."


class UsageError(Exception):
    """A bad argument, URL or number: ``PROG: error: MESSAGE``, then exit code 2."""

    def __init__(self, message: str, prog: str | None = None) -> None:
        super().__init__(f"{prog}: error: {message}" if prog else message)
        self.prog, self.message = prog, message


class CliParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and exit code 2 (via :func:`guarded`), and
    whose help states every numeric option's range (:class:`RangeHelpFormatter`)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", RangeHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{message} (see {self.prog} --help)", self.prog)


def guarded(prog: str, body: Callable[[], int]) -> int:
    """Run a program's ``body``; a bad argument or fleet file is one line on stderr and 2."""
    try:
        return body()
    except UsageError as exc:
        print(exc, file=sys.stderr, flush=True)
    except FleetError as exc:
        print(f"{prog}: {exc}", file=sys.stderr, flush=True)
    return ExitCode.BAD_INPUT


def fail(prog: str, message: str) -> UsageError:
    """The error to raise for a bad argument found after parsing: ``raise fail(prog, ...)``."""
    return UsageError(message, prog)


def with_default_subcommand(argv: Sequence[str], commands: Sequence[str], default: str) -> list[str]:
    """``argv`` with ``default`` in front unless it starts with a subcommand or asks for help."""
    argv = list(argv)
    if argv and (argv[0] in commands or argv[0] in ("-h", "--help")):
        return argv
    return [default, *argv]


def run_subcommand(
    prog: str,
    argv: Sequence[str] | None,
    commands: Sequence[str],
    default: str,
    build_parser: Callable[[], argparse.ArgumentParser],
    run_of: Callable[[str], Callable[[argparse.Namespace], int]],
) -> int:
    """A program with subcommands: parse ``argv`` (``default`` when none is named), run the
    chosen one (``run_of(name)(args)``), and turn bad input into one line and exit 2."""
    argv = with_default_subcommand(sys.argv[1:] if argv is None else argv, commands, default)

    def body() -> int:
        args = build_parser().parse_args(argv)
        return run_of(args.command)(args)

    return guarded(prog, body)


# -- argument types ------------------------------------------------------------------------------
def number(
    kind: type = float,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Callable[[str], float]:
    """An argparse type: a finite ``kind`` (float or int) within the given bounds."""
    what = "a finite number" if kind is float else "an integer"
    if ge is not None and le is not None:
        span = f"{_num(ge)}..{_num(le)}"
    else:
        bounds = [
            f"> {_num(gt)}" if gt is not None else "",
            f">= {_num(ge)}" if ge is not None else "",
            f"< {_num(lt)}" if lt is not None else "",
            f"<= {_num(le)}" if le is not None else "",
        ]
        span = " and ".join(b for b in bounds if b)
    what += f" within {span}" if ge is not None and le is not None else (f" {span}" if span else "")

    def convert(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}; got {text!r}") from None
        ok = (
            math.isfinite(value)
            and (gt is None or value > gt)
            and (ge is None or value >= ge)
            and (lt is None or value < lt)
            and (le is None or value <= le)
        )
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {what}; got {text!r}")
        return value

    convert.__name__ = kind.__name__  # argparse names the type in some messages
    convert.range_text = span  # type: ignore[attr-defined] # shown in --help by RangeHelpFormatter
    return convert


def _num(value: float) -> str:
    """A bound as people write it: 65535, 4294967295, 0.1, 1e+09 (integers up to 2**32 in full)."""
    return str(int(value)) if float(value).is_integer() and abs(value) <= 2**32 else f"{value:g}"


def seed(text: str) -> int:
    """An argparse type: a seed, an integer within 0..SEED_MAX."""
    return _SEED(text)


_SEED = number(int, ge=0, le=SEED_MAX)
seed.range_text = _SEED.range_text  # type: ignore[attr-defined]
seed.__name__ = "int"

SPEEDUP = number(ge=SPEEDUP_RANGE[0], le=SPEEDUP_RANGE[1])
DURATION = number(ge=DURATION_RANGE_S[0], le=DURATION_RANGE_S[1])
PORT = number(int, ge=0, le=65535)


class RangeHelpFormatter(argparse.HelpFormatter):
    """Appends ``[range ...]`` to the help of every option whose type states a range."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        span = getattr(action.type, "range_text", "")
        if span and action.help is not argparse.SUPPRESS:
            text = f"{text} [range {span}]" if text else f"[range {span}]"
        return text


def transport_url(text: str) -> str:
    """An argparse type: a transport URL (``link.transports.URL_GRAMMAR``), checked, not opened."""
    try:
        return check_transport_url(text)
    except TransportError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def web_address(text: str) -> str:
    """An argparse type: ``[HOST:]PORT`` for ``--web`` (checked here, bound when the run starts)."""
    from gcs.web.server import WebError, parse_address

    try:
        parse_address(text)
    except WebError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("argument --web: ")) from None
    return text


def name_url(text: str) -> tuple[str, str]:
    """An argparse type: ``NAME=URL``."""
    name, sep, url = text.partition("=")
    if not sep or not name or not url:
        raise argparse.ArgumentTypeError(f"expected NAME=URL; got {text!r}")
    return name, transport_url(url)


# -- signals --------------------------------------------------------------------------------------
@contextmanager
def stop_on_signals(
    stop: Callable[[], None], signals: Sequence[int] = (signal.SIGINT, signal.SIGTERM)
) -> Iterator[None]:
    """Within the block, each of ``signals`` calls ``stop()``; the previous handlers return after."""

    def handler(signum, frame):  # noqa: ARG001 - the signal module's signature
        stop()

    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


START_ON_STDIN_HELP = (
    "after printing the endpoint lines, wait for one line 'start T' on stdin: simulated "
    "time 0 is then at time.monotonic() = T (the bench, hil/bench, gives the station, the "
    "vehicles and the radio one epoch this way); stdin closed before that line, or after "
    "it, stops the process (the bench is gone)"
)


def read_start_line(prog: str, peers: dict | None = None) -> float | None:
    """The bench's start line on stdin, ``start T`` (T: time.monotonic() of simulated time 0);
    None when stdin closes before it: the bench is gone (killed during its children's start-up),
    and the caller must stop without running, not run on as an orphan.

    With ``peers`` (a dict, filled in) the line may also name each endpoint's one peer,
    ``start T NAME=udp:HOST:PORT ...``: the address the bench knows its own process holds, so no
    other local process can take the endpoint by speaking first."""
    line = sys.stdin.readline()
    if not line:
        return None
    word, *values = line.split()
    try:
        t = float(values[0]) if values else math.nan
    except ValueError:
        t = math.nan
    named = {}
    for token in values[1:]:
        name, _, endpoint = token.partition("=")
        host, _, port = endpoint.removeprefix("udp:").rpartition(":")
        if peers is None or not name or not endpoint.startswith("udp:") or not port.isdigit():
            t = math.nan
            break
        named[name] = (host, int(port))
    if word != "start" or not math.isfinite(t):
        want = "'start T'" if peers is None else "'start T [NAME=udp:HOST:PORT ...]'"
        raise fail(prog, f"--start-on-stdin: expected {want} on stdin; got {line.strip()!r}")
    if peers is not None:
        peers.update(named)
    return t


def stop_on_stdin_eof(stop: Callable[[], None]) -> None:
    """After the start line: when stdin closes, call ``stop()`` (from a daemon thread).

    The bench holds the write end of its children's stdin; when the bench dies, however it dies
    (SIGKILL included), the pipe closes and the child stops on its own instead of flying on as an
    orphan. Lines after the start line are read and ignored."""
    import threading

    def watch() -> None:
        try:
            for _line in sys.stdin:
                pass
        except (OSError, ValueError):
            pass
        stop()

    threading.Thread(target=watch, name="stdin-eof", daemon=True).start()
