"""HEARTBEAT: the fields for a vehicle state and their decoding (:class:`VehicleStatus`).

Part of the wire contract; the contract itself (messages, fields, profiles) is the ``link.wire``
package docstring.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from link.wire.identity import (
    BASE_MODE_ALWAYS,
    CUSTOM_MODE_CRUISE,
    CUSTOM_MODE_GUIDED,
    MODE_NAMES,
    VEHICLE_AUTOPILOT,
    VEHICLE_MAV_TYPE,
)


# -- heartbeat -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class VehicleStatus:
    """What a HEARTBEAT says about a vehicle, decoded with this contract."""

    armed: bool
    guided: bool  # flying the ground station's setpoints
    failsafe: bool  # command-loss failsafe engaged (system_status CRITICAL)
    custom_mode: int
    mode_name: str


def heartbeat_fields(
    armed: bool, guided: bool, failsafe: bool, holding_mode: int = CUSTOM_MODE_CRUISE
) -> dict[str, int]:
    """HEARTBEAT fields for a vehicle state (see the table in the module docstring).

    ``holding_mode``: the custom_mode reported when not flying guidance setpoints (CRUISE,
    LOITER or RTL; the command-loss failsafe's wings-level hold is CRUISE)."""
    base_mode = BASE_MODE_ALWAYS
    if armed:
        base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if guided and not failsafe:
        base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    custom_mode = CUSTOM_MODE_GUIDED if guided and not failsafe else int(holding_mode)
    if failsafe:
        status = mavlink.MAV_STATE_CRITICAL
    elif armed:
        status = mavlink.MAV_STATE_ACTIVE
    else:
        status = mavlink.MAV_STATE_STANDBY
    return {
        "type": VEHICLE_MAV_TYPE,
        "autopilot": VEHICLE_AUTOPILOT,
        "base_mode": base_mode,
        "custom_mode": custom_mode,
        "system_status": status,
    }


def decode_heartbeat(msg: mavlink.MAVLink_heartbeat_message) -> VehicleStatus:
    """A vehicle's HEARTBEAT as a :class:`VehicleStatus`."""
    base = int(msg.base_mode)
    custom = int(msg.custom_mode)
    return VehicleStatus(
        armed=bool(base & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
        guided=bool(base & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED) and custom == CUSTOM_MODE_GUIDED,
        failsafe=int(msg.system_status) == mavlink.MAV_STATE_CRITICAL,
        custom_mode=custom,
        mode_name=MODE_NAMES.get(custom, f"MODE({custom})"),
    )
