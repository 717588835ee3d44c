"""tools/test_report.py: the docs' test figures from a real pytest run's JUnit XML.

A small test file with one test of each outcome is run by pytest in a subprocess (its own
JUnit XML, as ``make test`` writes it); the report must count each outcome, list the skip and
xfail reasons, and fail with exit 2 and one line on a file that is not JUnit XML.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "test_report.py"

OUTCOMES = """
import pytest

def test_passes():
    assert 1 + 1 == 2

def test_passes_too():
    assert "a" * 2 == "aa"

def test_fails():
    assert 1 == 2

@pytest.mark.skip(reason="no radio | on this bench")
def test_skipped():
    pass

@pytest.mark.xfail(reason="pins an unmet target", strict=True)
def test_expected_failure():
    assert False
"""


def _junit(tmp_path: Path) -> Path:
    (tmp_path / "test_outcomes.py").write_text(OUTCOMES)
    xml = tmp_path / "junit.xml"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "-p",
            "no:xdist",
            f"--junitxml={xml}",
            "--rootdir",
            str(tmp_path),
            str(tmp_path / "test_outcomes.py"),
        ],
        cwd=tmp_path,
        # the outer run's PYTEST_ADDOPTS, xdist worker ids and the like are not the inner run's
        env={k: v for k, v in os.environ.items() if not k.startswith("PYTEST")},
        capture_output=True,
        check=False,  # one test fails on purpose
        timeout=120,
    )
    assert xml.exists()
    return xml


def _report(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True, timeout=60)


def test_counts_each_outcome_and_lists_reasons(tmp_path):
    xml = _junit(tmp_path)
    out = tmp_path / "tests.md"
    done = _report(str(xml), "--out", str(out), "--command", "pytest test_outcomes.py")
    assert done.returncode == 0, done.stderr
    text = out.read_text()
    assert "Last recorded run: `pytest test_outcomes.py`" in text
    # tests | passed | failed | errors | skipped | expected failures | time
    row = next(line for line in text.splitlines() if line.startswith("| 5 |"))
    assert [cell.strip() for cell in row.strip("|").split("|")][:6] == ["5", "2", "1", "0", "1", "1"]
    assert "- 1 x no radio / on this bench" in text  # a "|" would break the table's markdown
    assert "- 1 x pins an unmet target" in text


def test_prints_to_stdout_with_dash(tmp_path):
    xml = _junit(tmp_path)
    done = _report(str(xml), "--out", "-")
    assert done.returncode == 0, done.stderr
    assert "| 5 | 2 | 1 | 0 | 1 | 1 |" in done.stdout
    assert "`make test`" in done.stdout


def test_refuses_a_file_that_is_not_junit(tmp_path):
    bogus = tmp_path / "not-junit.xml"
    bogus.write_text("<coverage/>")
    out = tmp_path / "tests.md"
    done = _report(str(bogus), "--out", str(out))
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "no <testsuite>" in done.stderr
    assert not out.exists()
