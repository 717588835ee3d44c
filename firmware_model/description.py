"""What an emulated vehicle publishes about itself: span, position error and speed envelope.

The ground station holds no airframe or sensor constant (its preflight warns when the
formation would put vehicles closer than their span or their stated position error); it is
told these facts by each vehicle. :func:`describe_vehicle` is the emulated vehicle's own
description, as plain data whose keys are the fields of the station's ``VehicleFacts``
(``gcs/config.py``; this package never imports ``gcs``: the composition layer moves the dict
across). Every value is SI and comes from this package's parameter tables:

- ``wingspan_m``: the Savanna's 930 mm span (paper Table 7), from the airframe data file
  (``data/airframe_savanna.toml``, read by ``airframe.py``);
- ``gps_accuracy_m``: the EB-85A's stated positional accuracy, 2.6 m (paper Table 6;
  ``gps.GpsParams.accuracy_m``, read there as CEP);
- ``gps_relative_m``: the part of that error which differs between two receivers of one
  fleet. Today's GPS model draws every vehicle's error independently (``gps.py``), so nothing
  is common and the relative error is the whole accuracy, 2.6 m. (Real receivers metres apart
  share most of their error, hardware.md; when the GPS model gains a common part, this value
  becomes its independent remainder.)
- ``airspeed_min_mps`` / ``airspeed_trim_mps`` / ``airspeed_max_mps``: the speed envelope of
  the wire contract (``link.wire``), which the firmware's command shaper enforces.

The kind of avionics emulation does not change the description. "ideal" and "fixed-servo"
feed the autopilot truth, but that idealisation exists only in the simulation: they describe
the same aircraft with the same EB-85A, so the station's preflight warns about the paper's
real 2.6 m GPS whichever kind flies.
"""

from __future__ import annotations

from firmware_model.airframe import Airframe, load_airframe
from firmware_model.gps import GpsParams
from firmware_model.vehicle import VehicleParams
from link.wire import AIRSPEED_MAX_MPS, AIRSPEED_MIN_MPS, AIRSPEED_TRIM_MPS


def describe_vehicle(params: VehicleParams, airframe: Airframe | None = None) -> dict:
    """The vehicle's published facts (module docstring), as a dict of floats.

    ``params.avionics`` does not enter: every kind describes the same hardware. ``airframe``
    defaults to the paper's, as ``vehicle.VehicleBatch`` does.
    """
    if not isinstance(params, VehicleParams):
        raise TypeError(f"describe_vehicle needs a VehicleParams; got {type(params).__name__}")
    af = airframe or load_airframe()
    accuracy_m = float(GpsParams().accuracy_m)  # the receiver the avionics build (AvionicsParams.gps)
    return {
        "wingspan_m": float(af.wingspan_m),
        "gps_accuracy_m": accuracy_m,
        "gps_relative_m": accuracy_m,  # independent errors per vehicle: nothing is common
        "airspeed_min_mps": float(AIRSPEED_MIN_MPS),
        "airspeed_trim_mps": float(AIRSPEED_TRIM_MPS),
        "airspeed_max_mps": float(AIRSPEED_MAX_MPS),
    }
