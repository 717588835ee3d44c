
# How a vehicle's autopilot is emulated (firmware_model.vehicle.VehicleParams.avionics):
#   "ideal"       the servo sees truth, float arithmetic (the paper's simulation)
#   "fixed-servo" the servo sees truth, SH7145F fixed-point arithmetic and PWM
#   "emulated"    EB-85A GPS, IDG-300/ADXL330 through the 10-bit A/D, fixed-point estimator and servo
AVIONICS_KINDS = ("ideal", "fixed-servo", "emulated")
