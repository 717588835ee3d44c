"""The emulated sensors: EB-85A GPS, IDG-300/ADXL330 IMU and the SH7145F's 10-bit A/D."""
