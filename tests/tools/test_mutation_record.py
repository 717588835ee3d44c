"""tools/mutation.py's record of scores and the table the docs include (no mutmut run).

The record is what the docs' mutation table is rendered from, so a run must replace what it
measured, keep what it cannot measure (the triage's equivalent count), and add a recheck's
time to the run it rechecks.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
mutation = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mutation)


def _row(module: str, killed: int, total: int, seconds: float, load: float) -> dict:
    return {
        "module": module,
        "killed": killed,
        "checked": total,
        "total": total,
        "score": killed / total,
        "seconds": seconds,
        "load_avg": load,
    }


def test_fresh_run_replaces_measures_and_keeps_equivalent():
    before = {
        "gcs/guidance.py": {
            "mutants": 150,
            "tested": 150,
            "killed": 140,
            "score": 0.9333,
            "equivalent": 4,
            "date": "2026-12-21",
            "note": "hand-kept",
        }
    }
    after = mutation.record_rows(
        before, [_row("gcs/guidance.py", 148, 152, 56.0, 0.7)], "fresh", 2, "2026-12-25"
    )
    e = after["gcs/guidance.py"]
    assert (e["mutants"], e["killed"], e["equivalent"], e["date"]) == (152, 148, 4, "2026-12-25")
    assert "note" not in e
    assert before["gcs/guidance.py"]["killed"] == 140  # the caller's record is not changed


def test_recheck_adds_its_seconds_and_keeps_the_first_load():
    first = mutation.record_rows({}, [_row("link/wire.py", 790, 808, 1000.0, 12.0)], "fresh", 1, "d1")
    again = mutation.record_rows(first, [_row("link/wire.py", 804, 808, 50.0, 1.0)], "recheck", 1, "d2")
    e = again["link/wire.py"]
    assert (e["seconds"], e["load_avg"], e["kind"], e["killed"]) == (1050.0, 12.0, "fresh + recheck", 804)
    assert e["equivalent"] is None  # never triaged: shown as "?"
    assert "| link/wire.py | 808 | 808 | 804 | **99.5 %** | ? | n/a | d2 |" in mutation.render(again)


def test_render_orders_modules_as_the_tool_runs_them():
    rows = [_row(m, 1, 2, 1.0, 0.5) for m in reversed(list(mutation.MODULES))]
    text = mutation.render(mutation.record_rows({}, rows, "fresh", 2, "d"))
    listed = [
        line.split("|")[1].strip() for line in text.splitlines() if line.startswith("| ") and ".py" in line
    ]
    assert listed == list(mutation.MODULES)
    assert "fresh, 1 s, load 0.5, --max-children 2" in text
