"""Per-vehicle facts in the fleet file ([[vehicle]] airframe): they reach the station's facts,
the safety distance and the plausibility gate; an empty or inverted speed band, or an airframe
whose range is out of order, is the fleet file's error at its line, never a silent clip."""

import pytest

from gcs.config import VehicleFacts
from gcs.plausibility import PlausibilityParams
from hil.compose import station_config
from hil.fleet import FleetError, load_fleet
from hil.preflight.phases import safety_distance_m

FORMATION = """[fleet]
duration_s = 60.0
[formation]
C_h = 1.0
C_e = 1.0
L_e = 1.0
C_r = 2.0
L_r = 2.0
mu = 0.0
T = [1.0, 0.0]
euler_deg = [0.0, 0.0, 0.0]
rho_d = 40.0
speed_mps = {speed}
[guidance]
{guidance}
"""
SITL = 'airframe = { wingspan_m = 1.88, airspeed_min_mps = 15.0, airspeed_cruise_mps = 20.0, airspeed_max_mps = 25.0, bank_max_deg = 45.0, gps = "sitl" }'


def fleet_text(speed=20.0, guidance="", vehicles=(SITL, SITL)):
    text = FORMATION.format(speed=speed, guidance=guidance)
    for k, extra in enumerate(vehicles):
        text += f'[[vehicle]]\nname = "{"ABC"[k]}"\n{extra}\n'
    return text


def load(tmp_path, text):
    f = tmp_path / "f.toml"
    f.write_text(text)
    return load_fleet(f)


def test_airframe_facts_reach_the_station_and_its_safety_distance(tmp_path):
    cfg = station_config(load(tmp_path, fleet_text()))
    a, b = cfg.facts
    assert isinstance(a, VehicleFacts) and a == b
    assert (a.wingspan_m, a.airspeed_min_mps, a.airspeed_trim_mps, a.airspeed_max_mps) == (
        1.88,
        15.0,
        20.0,
        25.0,
    )
    assert (a.bank_max_deg, a.gps_accuracy_m, a.gps_relative_m, a.speed_is_airspeed) == (
        45.0,
        0.3,
        0.05,
        True,
    )
    safety, span, _ = safety_distance_m(cfg.facts)
    assert span == 1.88 and safety > 1.88
    # the guidance band defaults to the airframes' common range, not the Savanna's 17 m/s top
    assert (cfg.guidance.U_min_mps, cfg.guidance.U_max_mps) == (15.0, 25.0)
    gate = PlausibilityParams.for_vehicle(a)
    assert gate.airspeed_max_mps == 25.0 and gate.gps_accuracy_m == 0.3


def test_an_emulated_vehicle_keeps_the_savannas_facts(tmp_path):
    cfg = station_config(load(tmp_path, fleet_text(speed=12.5, vehicles=("", ""))))
    assert cfg.facts[0].wingspan_m == pytest.approx(0.93) and cfg.facts[0].airspeed_max_mps == 17.0


def test_inverted_band_is_an_error_at_its_line(tmp_path):
    """The SITL planes' 15-25 m/s against a Savanna's 17 m/s top and U_min 18: empty."""
    text = fleet_text(guidance="U_min_mps = 18.0\nU_max_mps = 24.0", vehicles=(SITL, ""))
    with pytest.raises(FleetError) as info:
        load(tmp_path, text)
    msg = str(info.value)
    assert msg.startswith(f"{tmp_path / 'f.toml'}:15: [guidance] U_min_mps: the speed band is empty")
    assert "leaves 18..17 m/s" in msg and "A 15..25; B" in msg


def test_link_law_cruise_outside_the_band_is_an_error(tmp_path):
    text = fleet_text(guidance='law = "link"\nU_max_mps = 19.0')
    with pytest.raises(
        FleetError, match=r"\[guidance\] law: law \"link\" centres its band on the cruise airspeed 20"
    ):
        load(tmp_path, text)


def test_formation_speed_outside_the_band_is_an_error(tmp_path):
    with pytest.raises(
        FleetError, match=r":13: \[formation\] speed_mps: the formation speed 30 m/s is outside"
    ):
        load(tmp_path, fleet_text(speed=30.0))


def test_airframe_range_out_of_order_is_an_error(tmp_path):
    bad = SITL.replace("airspeed_cruise_mps = 20.0", "airspeed_cruise_mps = 26.0")
    with pytest.raises(FleetError) as info:
        load(tmp_path, fleet_text(vehicles=(SITL, bad)))
    assert ":21: [[vehicle]] #2 airframe: airspeed_min_mps < airspeed_cruise_mps < airspeed_max_mps" in str(
        info.value
    )


def test_unknown_airframe_key_and_gps_class_are_refused(tmp_path):
    with pytest.raises(FleetError, match="airframe"):
        load(tmp_path, fleet_text(vehicles=(SITL.replace("wingspan_m", "span_m"), SITL)))
    with pytest.raises(FleetError, match="gps"):
        load(tmp_path, fleet_text(vehicles=(SITL.replace('"sitl"', '"nmea"'), SITL)))
