"""The test suite's figures for the docs, from pytest's JUnit XML: count, outcomes, time.

Usage (``make test`` runs it after pytest, on the file pytest wrote)::

    python tools/test_report.py out/junit.xml                         # writes docs/generated/tests.md
    python tools/test_report.py out/junit.xml --out -                 # prints it instead
    python tools/test_report.py out/junit.xml --command "make test"   # the command named in it

The test count and time change with every commit, so the docs do not retype them: they include
``docs/generated/tests.md`` (the ``pymdownx.snippets`` extension), which this script writes from
the XML of the run that measured them. It reads the file only; it runs nothing, so it takes
well under a second however long the suite took.

What it reads (pytest's ``junit_family = xunit2``, its default): every ``<testsuite>``'s
``tests``, ``failures``, ``errors``, ``skipped``, ``time``, ``timestamp`` and ``hostname``
attributes (pytest-xdist merges its workers into one suite), and each ``<testcase>``'s
``<skipped>`` element, whose ``type`` is ``pytest.xfail`` for an expected failure and
``pytest.skip`` for a skip, and whose ``message`` is the reason. Skip and xfail reasons are
listed, each once with its count.
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = Path("docs/generated/tests.md")


@dataclass
class TestRun:
    """The figures of one pytest run, as its JUnit XML gives them."""

    tests: int = 0
    failures: int = 0
    errors: int = 0
    skipped: int = 0
    xfailed: int = 0
    seconds: float = 0.0
    timestamp: str = ""
    hostname: str = ""
    skip_reasons: Counter = field(default_factory=Counter)
    xfail_reasons: Counter = field(default_factory=Counter)

    @property
    def passed(self) -> int:
        """Tests that ran and passed: the rest of ``tests`` once the others are taken out."""
        return self.tests - self.failures - self.errors - self.skipped - self.xfailed


def read_junit(path: Path) -> TestRun:
    """Sum every ``<testsuite>`` of ``path`` into one :class:`TestRun`.

    Raises
    ------
    ValueError
        If the file is not JUnit XML (no ``<testsuite>`` element).
    """
    root = ET.parse(path).getroot()
    suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
    if not suites:
        raise ValueError(f"{path}: no <testsuite> element: not pytest's JUnit XML")
    run = TestRun()
    for suite in suites:
        run.tests += int(suite.get("tests", 0))
        run.failures += int(suite.get("failures", 0))
        run.errors += int(suite.get("errors", 0))
        run.seconds += float(suite.get("time", 0.0))
        run.timestamp = run.timestamp or suite.get("timestamp", "")
        run.hostname = run.hostname or suite.get("hostname", "")
        for case in suite.iter("testcase"):
            skip = case.find("skipped")
            if skip is None:
                continue
            reason = _reason(skip.get("message", ""))
            if skip.get("type") == "pytest.xfail":
                run.xfailed += 1
                run.xfail_reasons[reason] += 1
            else:
                run.skipped += 1
                run.skip_reasons[reason] += 1
    return run


def _reason(message: str) -> str:
    """A skip message without pytest's location prefix and without markdown table breakers."""
    message = message.strip()
    for prefix in ("Skipped: ", "xfail: "):
        message = message.removeprefix(prefix)
    return " ".join(message.split()).replace("|", "/") or "(no reason given)"


def _duration(seconds: float) -> str:
    minutes, rest = divmod(round(seconds), 60)
    return f"{minutes} min {rest:02d} s" if minutes else f"{seconds:.1f} s"


def render(run: TestRun, command: str, source: str) -> str:
    """The markdown snippet the docs include: one table and the reasons of skips and xfails."""
    date = run.timestamp[:10] if run.timestamp else "unknown date"
    lines = [
        f"<!-- written by tools/test_report.py from {source}; do not edit by hand -->",
        "",
        f"Last recorded run: `{command}` on {date}.",
        "",
        "| tests | passed | failed | errors | skipped | expected failures | pytest time |",
        "|---:|---:|---:|---:|---:|---:|---:|",
        f"| {run.tests} | {run.passed} | {run.failures} | {run.errors} | {run.skipped} "
        f"| {run.xfailed} | {_duration(run.seconds)} |",
    ]
    for title, reasons in (("Skipped", run.skip_reasons), ("Expected failures", run.xfail_reasons)):
        if reasons:
            lines += ["", f"{title}:", ""]
            lines += [f"- {count} x {reason}" for reason, count in sorted(reasons.items())]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("junit", type=Path, help="pytest's JUnit XML (pytest --junitxml=FILE)")
    ap.add_argument(
        "--out",
        default=str(DEFAULT_OUT),
        help=f"markdown file to write, '-' for stdout (default {DEFAULT_OUT})",
    )
    ap.add_argument(
        "--command", default="make test", help="the command that ran the tests, named in the text"
    )
    args = ap.parse_args(argv)
    try:
        run = read_junit(args.junit)
    except (OSError, ET.ParseError, ValueError) as exc:
        print(f"test_report: {args.junit}: {exc}", file=sys.stderr)
        return 2
    text = render(run, args.command, args.junit.name)
    if args.out == "-":
        sys.stdout.write(text)
    else:
        out = Path(args.out)
        out = out if out.is_absolute() else ROOT / out
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
