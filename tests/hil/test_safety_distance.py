"""The safety distance (gcs/safety.py): span + the 95 % radius of two vehicles' relative
position error, from the vehicles' published GPS error model; checked against the closed forms
and against the GPS model's own draws (firmware_model/sensors/gps.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.description import POSITION_REPORT_ERROR_M, describe_vehicle
from firmware_model.sensors.gps import GpsParams, gps_init
from firmware_model.vehicle import VehicleParams
from gcs.config import VehicleFacts
from gcs.safety import GpsErrorModel, radius_95_m, relative_sigma_ned_m, safety_distance


def test_the_95_percent_radius_has_the_closed_forms():
    assert radius_95_m((1.0, 0.0, 0.0)) == pytest.approx(1.959964, abs=1e-5)  # 1-D: 1.96 sigma
    assert radius_95_m((1.0, 1.0, 0.0)) == pytest.approx(math.sqrt(-2 * math.log(0.05)), rel=1e-5)  # Rayleigh
    assert radius_95_m((1.0, 1.0, 1.0)) == pytest.approx(math.sqrt(7.814728), rel=1e-5)  # chi, 3 dof
    assert radius_95_m((2.0, 2.0, 2.0)) == pytest.approx(2 * radius_95_m((1.0, 1.0, 1.0)), rel=1e-9)
    assert radius_95_m((0.0, 0.0, 0.0)) == 0.0


def test_the_common_part_cancels_between_two_receivers_and_the_own_parts_add():
    m = GpsErrorModel((2.0, 2.0, 3.0), common_fraction=0.75)
    np.testing.assert_allclose(relative_sigma_ned_m(m, m), math.sqrt(2 * 0.25) * np.array([2.0, 2.0, 3.0]))
    np.testing.assert_allclose(relative_sigma_ned_m(m, None), [2.0, 2.0, 3.0])  # nothing cancels
    np.testing.assert_allclose(relative_sigma_ned_m(None, None), 0.0)
    full = GpsErrorModel((2.0, 2.0, 3.0), common_fraction=0.75, own_correlation=1.0)
    np.testing.assert_allclose(relative_sigma_ned_m(full, full), 0.0, atol=1e-12)


def _facts(**params) -> VehicleFacts:
    return VehicleFacts(**describe_vehicle(VehicleParams(**params)))


def test_the_paper_airframe_and_gps_need_more_than_2_5_m():
    sd = safety_distance([_facts(avionics="emulated")] * 3)
    # EB-85A 2.6 m CEP, vertical 1.5 x, common 0.957: own 0.456 m per horizontal axis; two
    # receivers differ by 0.645 / 0.645 / 0.968 m per axis, 0.650 / 0.650 / 0.969 m with the
    # NMEA quantization (0.185 m, 0.1 m); their 95 % sphere 2.21 m
    own = math.sqrt(2 * (1 - GpsParams().common_fraction)) * np.asarray(GpsParams().sigma_ned_m)
    np.testing.assert_allclose(own, [0.6453, 0.6453, 0.9680], atol=1e-3)
    quant = np.array([0.1862, 0.1862, 0.1]) ** 2 * 2 / 12
    np.testing.assert_allclose(sd.relative_sigma_ned_m, np.sqrt(own**2 + quant), atol=1e-4)
    assert sd.relative_m == pytest.approx(radius_95_m(sd.relative_sigma_ned_m) + 2 * POSITION_REPORT_ERROR_M)
    assert sd.relative_m == pytest.approx(2.22, abs=0.01)
    assert sd.safety_m == pytest.approx(3.15, abs=0.01) and sd.safety_m >= 2.5
    text = sd.derivation()
    assert "wingspan 0.93 m" in text and "95% radius" in text and "0.650" in text
    # the horizontal plane alone would give the 1.58 m: not a CEP (0.54 m), a bound
    assert radius_95_m((own[0], own[1], 0.0)) == pytest.approx(1.58, abs=0.01)


def test_ideal_sensors_leave_the_span_and_the_reports_resolution():
    sd = safety_distance([_facts(avionics="ideal")] * 3)
    assert sd.safety_m == pytest.approx(0.93 + 2 * POSITION_REPORT_ERROR_M)
    assert POSITION_REPORT_ERROR_M == pytest.approx(0.0079, abs=1e-4)  # GLOBAL_POSITION_INT 1e-7 deg, 1 mm
    assert "no GPS error" in sd.derivation()
    # an ideal vehicle beside one with a GPS: that one's whole error is relative error
    mixed = safety_distance([_facts(avionics="ideal"), _facts(avionics="emulated")])
    assert mixed.safety_m > safety_distance([_facts(avionics="emulated")] * 2).safety_m


@pytest.mark.parametrize("common_fraction", [0.0, 0.8, GpsParams().common_fraction, 1.0])
def test_the_gps_models_own_draws_stay_inside_the_radius_95_percent_of_the_time(common_fraction):
    params = GpsParams(common_fraction=common_fraction, common_seed=3)
    n = 40_000  # one fleet of 40000 receivers: 20000 pairs sharing the common part
    state = gps_init(params, n, np.random.default_rng(11))
    d = state.pos_error_ned_m[0::2] - state.pos_error_ned_m[1::2]
    q = np.array([params.latlon_resolution_arcmin / 60 * 111_694.0] * 2 + [params.alt_resolution_m])
    rng = np.random.default_rng(5)
    d += q * (rng.uniform(-0.5, 0.5, d.shape) - rng.uniform(-0.5, 0.5, d.shape))  # both fixes quantized
    facts = _facts(avionics="emulated", gps=params)
    r95 = safety_distance([facts, facts]).relative_m - 2 * POSITION_REPORT_ERROR_M
    inside = float(np.mean(np.linalg.norm(d, axis=1) <= r95))
    if common_fraction < 1.0:
        assert inside == pytest.approx(0.95, abs=0.005), (common_fraction, r95, inside)
    else:  # quantization alone is not Gaussian: the Gaussian of its variance is conservative
        assert 0.95 <= inside < 0.99, (common_fraction, r95, inside)


def test_the_preflight_warns_below_the_safety_distance(repo_root):
    from gcs.preflight import forecast
    from hil.compose import station_config
    from hil.fleet import load_fleet

    path = repo_root / "examples" / "paper-radio.toml"
    assert [w for f in forecast(station_config(load_fleet(path))) for w in f.warnings] == []
    pessimistic = forecast(station_config(load_fleet(path, overrides={"gps.common_fraction": 0.8})))
    (warning,) = [w for f in pessimistic for w in f.warnings]
    assert "phase 1" in warning and "4.78 m apart" in warning and "5.70 m safety distance" in warning
