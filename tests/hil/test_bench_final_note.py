"""The bench's closing lines (hil/bench/results.py final_note): the station's own separation
alarms are reported as such, never as foreign traffic (the ATTACKED line)."""

from __future__ import annotations

from types import SimpleNamespace

from hil.bench.results import final_note


def _note(by_kind: dict) -> list[str]:
    lines: list[str] = []
    session = SimpleNamespace(safety_m=2.04, out_dir="out", screen=SimpleNamespace(note=lines.append))
    summary = {
        "station_s": 10.0,
        "link": {"guidance_updates": 5},
        "phases": [],
        "alarms": {"by_kind": by_kind},
        "checks": [],
    }
    final_note(session, summary, 0)
    return lines


def test_view_separation_alarms_are_not_an_attack():
    lines = _note({"view-separation": 12})
    assert not any("ATTACKED" in ln for ln in lines)
    (line,) = [ln for ln in lines if "separation alarms from the station's own view" in ln]
    assert ": 12 " in line


def test_foreign_traffic_is_still_an_attack():
    lines = _note({"view-separation": 1, "radio-foreign": 3})
    (attacked,) = [ln for ln in lines if "ATTACKED" in ln]
    assert "radio-foreign 3" in attacked and "view-separation" not in attacked
