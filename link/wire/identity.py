"""Identity, mode numbers and SET_ATTITUDE_TARGET ``type_mask`` bits of the wire contract.

System and component ids of the vehicle and the ground station, ArduPlane's ``custom_mode``
numbers (so generic ground stations name the modes), and the one definition of the type_mask
bits.

Part of the wire contract; the contract itself (messages, fields, profiles) is the ``link.wire``
package docstring.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

# -- identity ----------------------------------------------------------------------------------
GCS_SYSID = 255  # MAVProxy / QGroundControl convention
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
VEHICLE_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1: MAVSDK's test for "an autopilot"
VEHICLE_MAV_TYPE = mavlink.MAV_TYPE_FIXED_WING
VEHICLE_AUTOPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA  # so GCSs name modes with ArduPlane's table
SYSID_MIN, SYSID_MAX = 1, 250  # 0 is broadcast; 251..255 are by convention ground software

# -- modes (ArduPlane custom_mode numbers, so MAVProxy/QGC display the names) -------------------
CUSTOM_MODE_CRUISE = 7  # ArduPlane CRUISE: hold heading and speed (our "holding")
CUSTOM_MODE_GUIDED = 15  # ArduPlane GUIDED: fly the ground station's attitude targets
CUSTOM_MODE_RTL = 11  # ArduPlane RTL: fly to home (the fleet origin) and loiter there
CUSTOM_MODE_LOITER = 12  # ArduPlane LOITER: circle the point where the mode was entered
#: The modes the emulated vehicle has (no MANUAL, CIRCLE, AUTO: it flies no mission and has no RC).
MODE_NAMES = {
    CUSTOM_MODE_CRUISE: "CRUISE",
    CUSTOM_MODE_GUIDED: "GUIDED",
    CUSTOM_MODE_RTL: "RTL",
    CUSTOM_MODE_LOITER: "LOITER",
}

BASE_MODE_ALWAYS = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED

# -- SET_ATTITUDE_TARGET type_mask bits (pymavlink's ATTITUDE_TARGET_TYPEMASK) ------------------
# The one definition of the bits: :class:`Setpoint` and :func:`ardupilot_axes` read a mask with
# these names, the ground builds one from them; no other module spells a bit.
TYPEMASK_BODY_ROLL_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE  # 1
TYPEMASK_BODY_PITCH_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE  # 2
TYPEMASK_BODY_YAW_RATE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE  # 4
TYPEMASK_BODY_RATES_IGNORE = (
    TYPEMASK_BODY_ROLL_RATE_IGNORE | TYPEMASK_BODY_PITCH_RATE_IGNORE | TYPEMASK_BODY_YAW_RATE_IGNORE
)  # = 7, what MAVSDK sends
# THRUST_BODY_SET (32) is in current common.xml but not in every pymavlink release.
TYPEMASK_THRUST_BODY_SET = getattr(mavlink, "ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET", 32)
TYPEMASK_THROTTLE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE  # 64
TYPEMASK_ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
