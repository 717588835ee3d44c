"""SYS_STATUS as the emulated firmware reports it: which sensors and controllers it has, sans-IO.

What each avionics kind has (``AVIONICS_SENSORS``, keyed by ``VehicleParams.avionics``), as
MAV_SYS_STATUS_SENSOR bits:

- "emulated" (``autopilot_avionics.py``): the IDG-300 gyro (3D_GYRO: MAVLink has no two-axis
  bit; it measures p and q only, no yaw rate), the ADXL330 accelerometer (3D_ACCEL), the EB-85A
  (GPS), the fixed-point estimator (AHRS). No magnetometer, barometer or pitot: none is on the
  paper's airframe, and none is modelled.
- "ideal" and "fixed-servo" (``autopilot_ideal.py``, ``autopilot_fixed_servo.py``): the servo
  reads truth: error-free rates and attitude (3D_GYRO, 3D_ACCEL, AHRS, all three axes) and an
  exact fix of truth every GPS period (GPS).

Every kind also has its control loops: attitude stabilisation and heading (the Davison servo),
motor outputs (the PWM surfaces and throttle), and, only while LOITER or RTL flies them
(``loiter.py``), horizontal position and height control: present always, enabled then.

Health. GPS: a fix no older than :data:`GPS_STALE_S` (none before the first fix); position
control needs a healthy GPS. The other sensors have no fault model and are healthy while
present. The pre-arm check bit (``ARMING_CHECK`` 1, ``params.py``): present and enabled when
ARMING_CHECK is 1, healthy when every present sensor is.

The geofence bit: the vehicle has none; its health bit is set (not breached), as ArduPilot
sets it for a fence that has not failed, so ground software does not announce a breach.

Link figures: ``errors_comm`` counts the frames the endpoint's parser rejected (CRC, truncated,
bad flags, bad payload), ``drop_rate_comm`` is their share of all frames in c% (0..10000).
``load`` is 0 and the battery fields say "unknown" (-1 / UINT16_MAX): neither the SH7145F's CPU
load nor a battery is modelled.
"""

from __future__ import annotations

from link.wire import mavlink

GPS_STALE_S = 1.0  # assumed: five missed EB-85A fixes at 5 Hz

GYRO = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
ACCEL = mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
GPS = mavlink.MAV_SYS_STATUS_SENSOR_GPS
AHRS = mavlink.MAV_SYS_STATUS_AHRS
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK
CONTROL = (
    mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
NAVIGATION = (
    mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
)
# No geofence: not present, not enabled, and "healthy" (not breached), as ArduPilot reports a
# fence that has not failed; ground software (MAVProxy's fence module) reads a clear health bit
# as a breach.
NOT_FAILED = mavlink.MAV_SYS_STATUS_GEOFENCE

#: avionics kind -> the sensors it has (module docstring)
AVIONICS_SENSORS: dict[str, int] = {
    "ideal": GYRO | ACCEL | GPS | AHRS,
    "fixed-servo": GYRO | ACCEL | GPS | AHRS,
    "emulated": GYRO | ACCEL | GPS | AHRS,
}

COMM_ERROR_COUNTERS = ("crc_errors", "truncated_frames", "bad_flags", "bad_payload")


def sensor_bits(
    avionics: str, gps_healthy: bool, navigating: bool, arming_check: bool
) -> tuple[int, int, int]:
    """(present, enabled, health) bitmasks of SYS_STATUS for a vehicle's state."""
    sensors = AVIONICS_SENSORS[avionics]
    present = sensors | CONTROL | NAVIGATION | PREARM
    enabled = sensors | CONTROL | (NAVIGATION if navigating else 0) | (PREARM if arming_check else 0)
    health = sensors | CONTROL | NAVIGATION | NOT_FAILED
    if not gps_healthy:
        health &= ~(GPS | NAVIGATION)
    if arming_check and health & sensors == sensors:
        health |= PREARM
    return present, enabled, health


def comm_figures(counters: dict[str, int]) -> tuple[int, int]:
    """(drop_rate_comm c%, errors_comm) from the endpoint's parser counters."""
    errors = sum(int(counters.get(k, 0)) for k in COMM_ERROR_COUNTERS)
    total = errors + int(counters.get("frames_ok", 0))
    rate = 0 if total == 0 else round(10000 * errors / total)
    return min(rate, 10000), min(errors, 0xFFFF)


def sys_status_encode(
    mav, avionics: str, gps_healthy: bool, navigating: bool, arming_check: bool, counters: dict[str, int]
):
    """The SYS_STATUS message (pymavlink ``mav``) for a vehicle's state."""
    present, enabled, health = sensor_bits(avionics, gps_healthy, navigating, arming_check)
    drop, errors = comm_figures(counters)
    return mav.sys_status_encode(present, enabled, health, 0, 0xFFFF, -1, -1, drop, errors, 0, 0, 0, 0)
