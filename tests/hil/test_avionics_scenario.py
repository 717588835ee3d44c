"""The paper scenario (Figs. 7-8) flown with the emulated SH7145F avionics, in lockstep, seeded.

The fleet is the paper's (``hil/fleets/paper-ideal.toml``) with ``avionics = "emulated"`` (EB-85A
GPS, IDG-300/ADXL330 through the 10-bit A/D, fixed-point estimator, servo and PWM) and
``position_source = "gps"`` (the station flies on the firmware's position reports).

These bounds are regression bounds for the emulated twin, with margin over what it measures
(seed 1: throttle saturated in 0.122 of the ticks, 0.032 after the first 5 s; ring errors at
the phase ends 5.36 m and 4.20 m; cluster 6.68 m from the centre; minimum separation 1.61 m).
They are *not* the paper's thresholds (1 m on the rings, 2 m cluster, no saturation;
``tests/gcs/test_paper_scenario.py``), which an EB-85A cannot be expected to meet: its error is
2.6 m CEP (2.21 m per axis, 3.3 m vertically), correlated over 60 s, and the station places
each vehicle where its *report* says it is. Measured at the phase ends (seed 1), the radius
error equals minus the report's radial error to within about 1 m: phase 0 [-0.57, -1.53, 5.36]
against [-0.58, -1.34, 5.93] m, phase 1 [1.90, 2.81, 4.18] against [2.40, 2.36, 4.00] m,
phase 2 [-4.21, 0.72, -1.48] against [-4.47, 1.76, -2.44] m; the cluster's 3-D distance
(5.0-6.7 m) is mostly the 4.8-5.9 m vertical report error. What the firmware can fix is the
saturation (0.835 of the ticks with the raw fix reported) and the airspeed bias (see
``autopilot_avionics.py``, "Position report", and ``EstimatorParams``).
"""

from pathlib import Path

import numpy as np
import pytest

from hil.fleet import parse_fleet
from hil.lockstep.simulation import run_lockstep

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

FLEET = Path(__file__).resolve().parents[2] / "hil" / "fleets" / "paper-ideal.toml"


@pytest.fixture(scope="module")
def run():
    data = tomllib.loads(FLEET.read_text())
    data["fleet"]["name"] = "paper-avionics"
    data["vehicles"]["avionics"] = "emulated"
    data["guidance"]["position_source"] = "gps"
    data["gps"] = {"common_fraction": 0.0}  # the independent GPS errors these bounds were measured with
    assert data["fleet"]["seed"] == 1
    return run_lockstep(parse_fleet(data, "paper-avionics"))


def test_throttle_saturation_is_bounded(run):
    s = run.summary
    assert s["saturated_fraction"] <= 0.2  # measured 0.122 (0.78 before the position filter)
    by = s["saturated_fraction_by_surface"]
    assert by["de"] == by["da"] == by["dr"] == 0.0
    ts = run.timeseries
    dt = ts["surf_cmd"][:, :, 1]
    lo, hi = ts["surf_limits"][1]  # throttle [min, max], N
    late = ts["t_s"] >= 5.0  # after the vehicles have chased the GPS's altitude error
    assert np.mean(((dt < lo) | (dt > hi))[late].any(axis=1)) <= 0.08  # measured 0.032
    peak = s["peak_input"]["dt"]
    assert -1.2 <= peak["peak_cmd_min"] and peak["peak_cmd_max"] <= 3.0  # measured -0.73..1.90


def test_formation_errors_are_bounded_by_the_gps(run):
    phases = run.summary["phases"]
    assert [p["rho_d"] for p in phases] == [5.0, 0.0, 20.0]
    assert phases[0]["max_abs_radius_error_m_at_end"] <= 7.5  # measured 5.36
    assert phases[1]["max_distance_from_centre_m_at_end"] <= 9.0  # measured 6.68
    assert phases[2]["max_abs_radius_error_m_at_end"] <= 6.5  # measured 4.20
    assert run.summary["min_separation_m"] >= 1.0  # measured 1.61


def test_airspeed_follows_its_reference(run):
    ts = run.timeseries
    x = slice(100, None)
    # the servo's own tracking: airspeed against the shaped reference (0.23 m/s high with the
    # raw fix, when the clipped throttle noise pushed it up); measured 0.00
    assert abs(np.mean(ts["airspeed_mps"][x] - ts["ref_U_mps"][x])) <= 0.1
    # against the guidance command (measured 0.32: the shaper slews up at 3 m/s^2 and down at
    # 0.25 m/s^2, so a noisy command is followed high; 0.84 with the raw fix)
    assert np.mean(ts["airspeed_mps"][x] - ts["cmd_U_mps"][x]) <= 0.5
