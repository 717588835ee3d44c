"""Every core's parameter dataclass names the field it refuses (link.validate.ParamError.field),
and the fleet file reports that field as its key and line: no key is found by rebuilding the
object with each key left out."""

import pytest

from firmware_model.autopilots.avionics import AvionicsParams
from firmware_model.firmware.command_shaper import ShaperParams
from firmware_model.firmware.endpoint import EndpointParams
from firmware_model.firmware.estimator_fixed import EstimatorParams
from firmware_model.firmware.nav_filter import PositionReportParams
from firmware_model.firmware.servo_fixed import PwmParams
from firmware_model.runner import RunnerParams
from firmware_model.sensors.adc import AdcParams
from firmware_model.sensors.gps import GpsParams
from firmware_model.vehicle_params import VehicleParams
from firmware_model.world.wind import WindParams
from gcs.ground_endpoint import GroundParams
from gcs.guidance import GuidanceParams
from gcs.plausibility import PlausibilityParams
from gcs.realtime_station import RealtimeError, RealtimeParams
from hil.fleet import FleetError, load_fleet
from link.budget import BudgetConfig, BudgetError
from link.radio.params import RadioParams
from link.validate import ParamError


@pytest.mark.parametrize(
    "cls,kwargs,fields",
    [
        (GuidanceParams, {"phi_max_deg": 85.0}, ("phi_max_deg",)),
        (GuidanceParams, {"U_min_mps": 20.0, "U_max_mps": 15.0}, ("U_max_mps", "U_min_mps")),
        (GuidanceParams, {"lead_s": 9.0}, ("lead_s",)),
        (GroundParams, {"heartbeat_rate_hz": 0.0}, ("heartbeat_rate_hz",)),
        (GroundParams, {"clock_probes": -1}, ("clock_probes",)),
        (PlausibilityParams, {"wind_max_mps": -1.0}, ("wind_max_mps",)),
        (RealtimeParams, {"speedup": 0.0}, ("speedup",)),
        (WindParams, {"min_airspeed_mps": 0.0}, ("min_airspeed_mps",)),
        (WindParams, {"recompute_tol": -1.0}, ("recompute_tol",)),
        (AvionicsParams, {"calibration_samples": 0}, ("calibration_samples",)),
        (VehicleParams, {"gps_rate_hz": 0.0}, ("gps_rate_hz",)),
        (AdcParams, {"gain_error_lsb": -1.0}, ("gain_error_lsb",)),
        (GpsParams, {"common_fraction": 2.0}, ("common_fraction",)),
        (RunnerParams, {"max_lag_s": 0.0}, ("max_lag_s",)),
        (EstimatorParams, {"kinematic_noise_rps": 0.0}, ("kinematic_noise_rps",)),
        (PwmParams, {"pulse_min_us": 0.0}, ("pulse_min_us", "pulse_max_us")),
        (PositionReportParams, {"vertical_time_constant_s": 0.0}, ("vertical_time_constant_s",)),
        (ShaperParams, {"decel_mps2": 0.0}, ("decel_mps2",)),
        (EndpointParams, {"param_rate_hz": 0.0}, ("param_rate_hz",)),
        (RadioParams, {"fec_n": 1, "fec_k": 1}, ("fec_k", "fec_n")),
        (BudgetConfig, {"max_utilisation": 1.5}, ("max_utilisation",)),
        (BudgetConfig, {"downlink": {"NOPE": 1.0}}, ("downlink",)),
    ],
)
def test_a_refusal_names_its_fields(cls, kwargs, fields):
    with pytest.raises(ParamError) as info:
        cls(**kwargs)
    assert info.value.fields == fields and info.value.field == fields[0]
    assert fields[0] in str(info.value)


def test_the_cores_own_errors_stay_their_own_and_value_errors():
    with pytest.raises(RealtimeError, match="argument --speedup: must be > 0"):
        RealtimeParams(speedup=0.0)
    with pytest.raises(BudgetError, match="guidance_rate_hz: must be > 0"):
        BudgetConfig(guidance_rate_hz=0.0)
    assert issubclass(ParamError, ValueError)


@pytest.mark.parametrize(
    "table,key",
    [
        ("[link]\nfec_n = 1\n", "[link] fec_n"),  # the rule's other field is the one the file gives
        ("[link]\nfec_k = 999\n", "[link] fec_k"),
        ("[link]\nsense_delay_s = 1.0\n", "[link] sense_delay_s"),
        ("[link]\ncarrier_sense_s = 0.0\nsense_delay_s = 0.001\n", "[link] sense_delay_s"),
        ("[guidance]\nU_max_mps = 5.0\n", "[guidance] U_max_mps"),
        ("[guidance]\nU_min_mps = 30.0\n", "[guidance] U_min_mps"),
        ("[wind]\nmin_airspeed_mps = 0.0\n", "[wind] min_airspeed_mps"),
    ],
)
def test_the_fleet_file_reports_the_field_as_its_key_and_line(tmp_path, repo_root, table, key):
    text = (repo_root / "examples" / "paper-ideal.toml").read_text()
    header = table.split("\n")[0] + "\n"
    f = tmp_path / "f.toml"
    f.write_text(text.replace(header, table, 1) if header in text else text + table)  # into its table
    with pytest.raises(FleetError) as info:
        load_fleet(f)
    assert info.value.key == key, str(info.value)
    name = key.split()[-1]
    assert f.read_text().splitlines()[info.value.line - 1].startswith(f"{name} = ")
