"""The emulated vehicle: the paper's airframe, its SH7145F avionics and their MAVLink endpoint.

How a vehicle's autopilot is emulated (``firmware_model.vehicle.VehicleParams.avionics``) is
one of :data:`AVIONICS_KINDS`, the keys of the table ``firmware_model.vehicle.AUTOPILOTS``:

- "ideal": the servo sees truth, float arithmetic (the paper's simulation);
- "fixed-servo": the servo sees truth, SH7145F fixed-point arithmetic and PWM;
- "emulated": EB-85A GPS, IDG-300/ADXL330 through the 10-bit A/D, fixed-point estimator and
  servo.

Importing the package (or the kinds) loads no numerical module.
"""

from firmware_model.autopilots.seam import AVIONICS_KINDS

__all__ = ["AVIONICS_KINDS"]
