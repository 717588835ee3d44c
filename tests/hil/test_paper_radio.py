"""Seeded regressions of examples/paper-radio.toml in lockstep, with thresholds from the
fleet's targets (docs/results/paper-radio.md). The 20-seed statistics are the campaign's (`gcs sweep --fleet
examples/paper-radio.toml --seeds 1-20`), not the suite's.

Measured at seeds 1-3 (default GPS split; ``tools/paper_radio_seeds.py --seeds 1-3``): 3-D
shape error at phase ends median 1.52 / 0.85 / 0.83 m; the GPS floor's median 1.41 / 0.80 /
0.81 m and the guidance residual's 0.13 / 0.25 / 0.18 m (every phase is limited by the
receivers' own errors, none by guidance, since the ring spacing term, C_s); true minimum
separation >= 3.62 m against the 3.15 m safety distance, saturated_fraction <= 0.006, channel
0.67, no failsafe, no collision. Not met, pinned as a known failure: the centroid offset (median 3.4-3.7 m, the GPS's
fleet-common error, which no station can see).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.fleet import load_fleet
from hil.lockstep.simulation import run_lockstep

ROOT = Path(__file__).resolve().parents[2]
FLEET = ROOT / "examples" / "paper-radio.toml"

import sys  # noqa: E402

sys.path.insert(0, str(ROOT / "tools"))
from paper_radio_seeds import safety_distance_m, seed_figures  # noqa: E402

SEEDS = (1, 2, 3)
_cache: dict[int, dict] = {}


def figures(seed: int) -> dict:
    if seed not in _cache:
        cfg = load_fleet(FLEET, seed=seed)
        fig = seed_figures(run_lockstep(cfg).summary)
        fig["safety_m"] = safety_distance_m(cfg)
        _cache[seed] = fig
    return _cache[seed]


def test_the_fleet_flies_the_link_law_on_the_paper_hardware():
    cfg = load_fleet(FLEET)
    assert cfg.guidance.law == "link" and cfg.avionics == "emulated" and cfg.link.mode == "radio"
    assert [ph.pattern.rho_d for ph in cfg.phases] == [5.0, 0.0, 20.0]


@pytest.mark.parametrize("seed", SEEDS)
def test_shape_separation_saturation_channel(seed):
    f = figures(seed)
    for k, ph in enumerate(f["phases"]):
        assert ph["shape_error_max_m"] <= 2.0, (k, ph)  # the worst-seed target
    assert f["min_separation_m"] >= max(f["safety_m"], 1.5)
    assert f["saturated_fraction"] <= 0.05
    assert f["failsafes"] == 0
    assert f["channel_utilisation"] <= 0.8


def _median(key: str) -> list[float]:
    return [float(np.median([figures(s)["phases"][k][key] for s in SEEDS])) for k in range(3)]


def test_shape_error_median_over_the_seeds():
    med = _median("shape_error_max_m")  # 3-D
    assert med[0] <= 1.8 and med[1] <= 1.0 and med[2] <= 1.0, med


def test_guidance_leaves_little_beyond_the_gps_floor():
    # the targets: guidance residual median <= 0.3 m, shape <= floor + 0.3 m
    shape, floor = _median("shape_error_max_m"), _median("gps_floor_max_m")
    residual = _median("guidance_residual_max_m")
    assert max(residual) <= 0.3, residual
    assert all(s <= f + 0.3 for s, f in zip(shape, floor)), (shape, floor)


@pytest.mark.xfail(
    strict=True, reason="centroid offset is the GPS's common error (3-5 m), invisible to the station"
)
def test_centroid_offset_median():
    med = [np.median([figures(s)["phases"][k]["centroid_offset_m"] for s in SEEDS]) for k in range(3)]
    assert max(med) <= 3.0, med


def test_no_collisions_and_no_failsafe_in_the_slotted_schedule():
    assert all(figures(s)["collisions"] == 0 and figures(s)["failsafes"] == 0 for s in SEEDS)
