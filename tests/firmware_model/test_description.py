"""The vehicle's published description (firmware_model/description.py) against the station's
VehicleFacts and against the parameter tables each value comes from."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_model.autopilots.seam import AVIONICS_KINDS
from firmware_model.description import describe_vehicle
from firmware_model.sensors.gps import GpsParams
from firmware_model.vehicle import AUTOPILOTS, VehicleParams
from firmware_model.world.airframe import load_airframe
from gcs.config import VehicleFacts
from link import wire


def test_keys_are_exactly_the_station_facts_fields():
    d = describe_vehicle(VehicleParams())
    assert set(d) == {f.name for f in dataclasses.fields(VehicleFacts)}
    facts = VehicleFacts(**d)  # the composition layer's move, field for field
    vectors = ("gps_sigma_ned_m", "gps_resolution_ned_m")
    assert all(isinstance(getattr(facts, k), float) for k in d if k not in vectors + ("speed_is_airspeed",))
    assert facts.speed_is_airspeed is True  # DO_CHANGE_SPEED is an airspeed, as ArduPlane's
    assert all(isinstance(v, float) for v in d["gps_resolution_ned_m"])
    emulated = describe_vehicle(VehicleParams(avionics="emulated"))["gps_sigma_ned_m"]
    assert len(emulated) == 3 and all(isinstance(v, float) for v in emulated)


def test_values_come_from_the_vehicle_tables():
    d = describe_vehicle(VehicleParams())
    assert d["wingspan_m"] == load_airframe().wingspan_m == pytest.approx(0.930)  # paper Table 7: 930 mm
    assert d["gps_accuracy_m"] == GpsParams().accuracy_m == 2.6  # paper Table 6
    # the relative error is the own part of the error (the common part is the fleet's, shared)
    assert d["gps_relative_m"] == GpsParams().own_accuracy_m < d["gps_accuracy_m"]
    assert (d["airspeed_min_mps"], d["airspeed_trim_mps"], d["airspeed_max_mps"]) == (
        wire.AIRSPEED_MIN_MPS,
        wire.AIRSPEED_TRIM_MPS,
        wire.AIRSPEED_MAX_MPS,
    )
    assert d["airspeed_min_mps"] < d["airspeed_trim_mps"] < d["airspeed_max_mps"]
    assert d["airspeed_trim_mps"] == load_airframe().U0_mps  # the wire's trim is the airframe's


def test_every_avionics_kind_describes_the_same_hardware():
    # the same airframe and receiver; only the kinds fed truth publish no GPS error model
    descriptions = {k: describe_vehicle(VehicleParams(avionics=k)) for k in AVIONICS_KINDS}
    model = {k: d.pop("gps_sigma_ned_m") for k, d in descriptions.items()}
    first = next(iter(descriptions.values()))
    assert all(d == first for d in descriptions.values())
    for k in AVIONICS_KINDS:
        if AUTOPILOTS[k].reads_truth:
            assert model[k] is None, k
        else:
            np.testing.assert_allclose(model[k], GpsParams().sigma_ned_m)  # 2.21 / 2.21 / 3.31 m


def test_the_shaper_and_the_description_share_the_speed_envelope():
    sp = VehicleParams().shaper
    d = describe_vehicle(VehicleParams())
    assert (sp.U_min_mps, sp.U_max_mps) == (d["airspeed_min_mps"], d["airspeed_max_mps"])


def test_describe_vehicle_wants_vehicle_params():
    with pytest.raises(TypeError, match="VehicleParams"):
        describe_vehicle({"avionics": "ideal"})
