"""tools/fidelity_map.py: ground against onboard guidance, side by side, from two campaigns.

Two campaign folders are written as ``gcs sweep`` writes them (``table.parquet`` with the
summary's flattened keys, ``campaign.json`` with the base fleet's text): one of a ground fleet,
one of an onboard fleet at another C_h. Each row must say where its field is evaluated and its
C_h (from the campaign's base fleet), the uplink's air time (the ground radio's
``air_utilisation``, median over the seeds), and the figure must be drawn from both.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location("fidelity_map", ROOT / "tools" / "fidelity_map.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _campaign(folder: Path, fleet: str, text: str, uplink: list[float], shape: list[float]) -> Path:
    """A campaign of len(uplink) seeds at two GPS splits: its table and campaign.json."""
    n = len(uplink)
    rows = {
        "run_id": [f"r{k}" for k in range(2 * n)],
        "seed": [1 + k % n for k in range(2 * n)],
        "gps.common_fraction": [0.9573] * n + [1.0] * n,
        "error": [None] * (2 * n),
        "fleet": [fleet] * (2 * n),
        "true_min_separation_m": [4.0] * (2 * n),
        "saturated_fraction": [0.0] * (2 * n),
        "link.radio.channel.utilisation": [0.45] * (2 * n),
        "link.radio.channel.collided_transmissions": [0] * (2 * n),
        "link.radio.radios.gcs.air_utilisation": uplink * 2,
    }
    for v in "ABC":
        rows[f"link.vehicles.{v}.failsafe_engaged"] = [0] * (2 * n)
    for k in range(2):
        rows[f"phases.{k}.shape_error_m_at_end.max"] = [x + 0.1 * k for x in shape] * 2
        rows[f"phases.{k}.centroid_offset_m_at_end"] = [4.0] * (2 * n)
    folder.mkdir()
    pq.write_table(pa.table(rows), folder / "table.parquet")
    (folder / "campaign.json").write_text(json.dumps({"base_fleet": {"source": fleet, "text": text}}))
    return folder


def test_ground_and_onboard_rows_have_their_c_h_and_uplink_air_time(tmp_path, capsys):
    fm = _tool()
    ground = _campaign(
        tmp_path / "ground", "paper-radio", "[formation]\nC_h = 0.5\n", [0.26, 0.27, 0.28], [0.8, 0.9, 1.0]
    )
    onboard = _campaign(
        tmp_path / "onboard",
        "paper-radio-onboard",
        '[formation]\nC_h = 2.0\n[guidance]\nwhere = "onboard"\n',
        [0.07, 0.08, 0.09],
        [0.7, 0.6, 0.5],
    )
    rows, errors = fm.figures(ground)
    assert errors == 0 and len(rows) == 2
    assert {(r["where"], r["C_h"], r["fleet"]) for r in rows} == {("ground", 0.5, "paper-radio")}
    assert rows[0]["uplink_med"] == pytest.approx(0.27)
    assert rows[0]["shape_med"] == pytest.approx(1.0)  # the worst phase (the second), median of seeds
    rows, _ = fm.figures(onboard)
    assert {(r["where"], r["C_h"]) for r in rows} == {("onboard", 2.0)}
    assert rows[0]["uplink_med"] == pytest.approx(0.08)

    png = tmp_path / "map.png"
    assert fm.main([str(ground), str(onboard), "--png", str(png)]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.startswith(("ground", "onboard"))]
    assert len(lines) == 4
    assert any(ln.split()[:2] == ["onboard", "2"] and "8.0%" in ln for ln in lines), out
    assert any(ln.split()[:2] == ["ground", "0.5"] and "27.0%" in ln for ln in lines), out
    assert png.stat().st_size > 10_000
