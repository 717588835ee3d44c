"""QGroundControl's connect sequence (``tools/qgc_connect.py``) through link-emu's MU-2 model at
4800 bps, against a firmware-model subprocess: every step completes and none times out, the
mission, fence and rally lists included (they went unanswered before the vehicle served the
mission protocol)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

ROOT = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location("qgc_connect", ROOT / "tools" / "qgc_connect.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_one_vehicle_connects_as_qgroundcontrol_drives_it():
    tool = _tool()
    r = tool.connect(ROOT / "examples" / "paper-radio.toml", 1, all_lists=True)
    assert r["heard"] == 1 and r["timed_out"] == [], r
    (v,) = r["per_vehicle"]
    outcomes = {s["step"]: s["outcome"] for s in v["steps"]}
    assert outcomes == {
        "autopilot_version": "ok",
        "protocol_version": "refused",  # as ArduPilot: FAILED, QGroundControl goes on
        "component_info": "refused",
        "standard_modes": "refused",
        "parameters": "ok",
        "mission": "ok",
        "fence": "ok",
        "rally": "ok",
    }
    assert r["connect_s"] is not None and r["connect_s"] < 60.0
