"""What an emulated vehicle publishes about itself: span, position error and speed envelope.

The ground station holds no airframe or sensor constant (its preflight warns when the
formation would put vehicles closer than their span or their stated position error); it is
told these facts by each vehicle. :func:`describe_vehicle` is the emulated vehicle's own
description, as plain data whose keys are the fields of the station's ``VehicleFacts``
(``gcs/config.py``; this package never imports ``gcs``: the composition layer moves the dict
across). Every value is SI and comes from this package's parameter tables:

- ``wingspan_m``: the Savanna's 930 mm span (paper Table 7), from the airframe data file
  (``data/airframe_savanna.toml``, read by ``airframe.py``);
- ``gps_accuracy_m``: the EB-85A's stated positional accuracy, the total error, 2.6 m (paper
  Table 6; ``params.gps.accuracy_m``, read in ``gps.py`` as CEP);
- ``gps_relative_m``: the part of that error which is each receiver's own (multipath,
  receiver noise), expressed as ``gps_accuracy_m`` is: ``params.gps.own_accuracy_m`` =
  accuracy x sqrt(1 - common_fraction), 0.54 m CEP with the default split (``gps.py``: the
  fleet-common part, satellite clock/ephemeris, ionosphere, troposphere, cancels between two
  receivers of one fleet). With ``common_fraction = 0`` it is the whole accuracy.
- ``gps_sigma_ned_m``, ``gps_common_fraction``, ``gps_own_correlation``: the GPS error model
  itself, from which the station bounds the relative error of two receivers (its safety
  distance, ``gcs/safety.py``): total 1-sigma per axis (``params.gps.sigma_ned_m``: 2.21 /
  2.21 / 3.31 m), the fleet-common variance fraction (``params.gps.common_fraction``) and the
  correlation of two receivers' own parts (0: the model draws them independently), and
  ``gps_resolution_ned_m``, a fix's quantization step per axis (NMEA 0.0001 arcmin of
  latitude and longitude at the longest degree, 0.185 m; 0.1 m of altitude). None for
  the kinds fed truth ("ideal", "fixed-servo"): their reports carry no GPS error, so the
  separation they can keep is bounded by their report alone.
- ``position_report_error_m``: the largest error of a position report itself, its
  resolution (GLOBAL_POSITION_INT: 1e-7 deg of latitude and longitude, 1 mm of altitude;
  half a step per axis, the longest degree of latitude): :data:`POSITION_REPORT_ERROR_M`,
  7.9 mm.
- ``speed_is_airspeed``: True; the speed the station commands is an airspeed, as ArduPlane's
  DO_CHANGE_SPEED is (in still air it is the ground speed too).
- ``airspeed_min_mps`` / ``airspeed_trim_mps`` / ``airspeed_max_mps``: the speed envelope of
  the wire contract (``link.wire``), which the firmware's command shaper enforces.
- ``accel_max_mps2`` / ``decel_max_mps2`` / ``bank_max_deg`` / ``roll_rate_max_dps`` /
  ``heading_gain_per_s``: how the vehicle follows a setpoint, i.e. its command shaper's limits
  (``command_shaper.ShaperParams`` of ``params.shaper``: accel_mps2, decel_mps2, phi_max_deg,
  roll_rate_dps, k_psi_per_s). The station's link-designed guidance predicts the vehicle with
  them (``gcs/predictor.py``); a real vehicle would publish its autopilot's parameters
  (ArduPlane: LIM_ROLL_CD, the roll rate limit, TECS's speed-rate limits).

The kind of avionics emulation changes only the GPS error model: "ideal" and "fixed-servo"
feed the autopilot truth and report it, so they publish no GPS error model (their safety
distance is their span plus their report's error). They describe the same aircraft with the
same EB-85A otherwise: ``gps_accuracy_m`` and ``gps_relative_m`` state the hardware's figures
whichever kind flies (the station's plausibility checks use them).
"""

from __future__ import annotations

import math

from firmware_model.vehicle import AUTOPILOTS, VehicleParams
from firmware_model.world.airframe import Airframe, load_airframe
from link.wire import AIRSPEED_MAX_MPS, AIRSPEED_MIN_MPS, AIRSPEED_TRIM_MPS

#: metres of the longest degree of latitude (WGS-84, at the poles: pi / 180 a (1 - e^2) / (1 - e^2)^1.5)
_M_PER_DEG_MAX = 111_694.0
#: GLOBAL_POSITION_INT's resolution error, half a step per axis: 1e-7 deg north and east, 1 mm down
POSITION_REPORT_ERROR_M = math.sqrt(2 * (0.5e-7 * _M_PER_DEG_MAX) ** 2 + 0.0005**2)


def describe_vehicle(params: VehicleParams, airframe: Airframe | None = None) -> dict:
    """The vehicle's published facts (module docstring), as a dict of floats.

    ``params.avionics`` enters only as whether the kind reports truth (no GPS error model).
    ``airframe`` defaults to the paper's, as ``vehicle.VehicleBatch`` does.
    """
    if not isinstance(params, VehicleParams):
        raise TypeError(f"describe_vehicle needs a VehicleParams; got {type(params).__name__}")
    af = airframe or load_airframe()
    sh = params.shaper
    gps = params.gps  # the receiver the emulated avionics build (vehicle.py passes it on)
    reads_truth = bool(AUTOPILOTS[params.avionics].reads_truth)
    return {
        "wingspan_m": float(af.wingspan_m),
        "gps_accuracy_m": float(gps.accuracy_m),  # the total
        "gps_relative_m": float(gps.own_accuracy_m),  # each receiver's own part, read as the total is
        "airspeed_min_mps": float(AIRSPEED_MIN_MPS),
        "airspeed_trim_mps": float(AIRSPEED_TRIM_MPS),
        "airspeed_max_mps": float(AIRSPEED_MAX_MPS),
        "accel_max_mps2": float(sh.accel_mps2),
        "decel_max_mps2": float(sh.decel_mps2),
        "bank_max_deg": float(sh.phi_max_deg),
        "roll_rate_max_dps": float(sh.roll_rate_dps),
        "heading_gain_per_s": float(sh.k_psi_per_s),
        "gps_sigma_ned_m": None if reads_truth else tuple(float(v) for v in gps.sigma_ned_m),
        "gps_common_fraction": float(gps.common_fraction),
        "gps_own_correlation": 0.0,  # the model draws each receiver's own part independently
        "gps_resolution_ned_m": (
            float(gps.latlon_resolution_arcmin / 60.0 * _M_PER_DEG_MAX),
            float(gps.latlon_resolution_arcmin / 60.0 * _M_PER_DEG_MAX),
            float(gps.alt_resolution_m),
        ),
        "position_report_error_m": POSITION_REPORT_ERROR_M,
        # DO_CHANGE_SPEED is an airspeed target, as ArduPlane's (the command shaper holds it)
        "speed_is_airspeed": True,
    }
