"""SET_ATTITUDE_TARGET, the ground's guidance setpoint (:class:`Setpoint`), including its
MAVLink 2 ``thrust_body`` extension.

Part of the wire contract; the contract itself (messages, fields, profiles) is the ``link.wire``
package docstring.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from link.wire.frames import _MAGIC_V2, _thrust_body
from link.wire.identity import (
    TYPEMASK_ATTITUDE_IGNORE,
    TYPEMASK_THROTTLE_IGNORE,
    TYPEMASK_THRUST_BODY_SET,
)
from link.wire.units import boot_ms, quaternion_to_euler

# -- guidance setpoint ---------------------------------------------------------------------------
#: pymavlink releases that know SET_ATTITUDE_TARGET's ``thrust_body`` extension decode (and encode)
#: it; the others drop it, and :meth:`Setpoint.from_msg` reads it from the raw frame instead.
_PYMAVLINK_THRUST_BODY = "thrust_body" in mavlink.MAVLink_set_attitude_target_message.fieldnames
_NO_THRUST_BODY = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Setpoint:
    """SET_ATTITUDE_TARGET: the ground's guidance setpoint, its fields in wire order.

    ``time_s`` goes as ``time_boot_ms`` (1 ms, :func:`boot_ms`); ``q``, the rates and the thrusts
    are float32 on the wire. What a vehicle takes of it is the ``type_mask`` (the TYPEMASK_*
    bits, read by the properties below, or by :func:`ardupilot_axes` for the "ardupilot"
    profile) and its command profile (the module docstring): neither side reads a bit itself.
    """

    time_s: float  # the sender's clock (time_boot_ms)
    target_system: int  # the vehicle's sysid, or 0: every vehicle
    target_component: int  # VEHICLE_COMPID, or 0
    type_mask: int  # TYPEMASK_* bits: the fields to ignore, or THRUST_BODY_SET
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # [w, x, y, z], body in NED
    body_rates_rps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw; never flown
    thrust: float = 0.0  # 0..1: airspeed (profile "paper") or throttle ("ardupilot")
    # the MAVLink 2 extension (PX4's fixed-wing thrust); zeros when a v2 frame's extension was
    # truncated away, None when the frame has none (MAVLink 1)
    thrust_body: tuple[float, float, float] | None = _NO_THRUST_BODY

    @property
    def uses_attitude(self) -> bool:
        """ATTITUDE_IGNORE clear: ``q`` is the attitude setpoint."""
        return not self.type_mask & TYPEMASK_ATTITUDE_IGNORE

    @property
    def uses_thrust(self) -> bool:
        """THROTTLE_IGNORE clear: the thrust is the speed (or throttle) setpoint."""
        return not self.type_mask & TYPEMASK_THROTTLE_IGNORE

    @property
    def thrust_body_set(self) -> bool:
        """THRUST_BODY_SET (PX4): ``thrust_body[0]`` instead of ``thrust``."""
        return bool(self.type_mask & TYPEMASK_THRUST_BODY_SET)

    def euler_rad(self) -> tuple[float, float, float]:
        """(phi, theta, psi) of ``q`` (:func:`quaternion_to_euler`: ValueError if not a rotation)."""
        return quaternion_to_euler(self.q)

    def commanded_thrust(self) -> float:
        """The thrust flown: ``thrust_body[0]`` with THRUST_BODY_SET, unless the frame has no
        extension at all (MAVLink 1), where the plain ``thrust`` is all there is."""
        if self.thrust_body_set and self.thrust_body is not None:
            return self.thrust_body[0]
        return self.thrust

    def encode(self, mav: mavlink.MAVLink) -> mavlink.MAVLink_set_attitude_target_message:
        """The pymavlink message. A non-zero ``thrust_body`` needs a pymavlink that knows the
        field (ValueError otherwise); zeros are what MAVLink 2 sends without one."""
        extension = {}
        if self.thrust_body is not None and any(self.thrust_body):
            if not _PYMAVLINK_THRUST_BODY:
                raise ValueError("this pymavlink predates SET_ATTITUDE_TARGET.thrust_body")
            extension["thrust_body"] = list(self.thrust_body)
        roll_rate, pitch_rate, yaw_rate = self.body_rates_rps
        return mav.set_attitude_target_encode(
            boot_ms(self.time_s),
            self.target_system,
            self.target_component,
            self.type_mask,
            self.q,
            roll_rate,
            pitch_rate,
            yaw_rate,
            self.thrust,
            **extension,
        )

    @classmethod
    def from_msg(cls, msg: mavlink.MAVLink_set_attitude_target_message) -> Setpoint:
        """Decode a SET_ATTITUDE_TARGET as parsed (its frame tells MAVLink 1 from 2)."""
        return cls(
            time_s=msg.time_boot_ms / 1000.0,
            target_system=int(msg.target_system),
            target_component=int(msg.target_component),
            type_mask=int(msg.type_mask),
            q=(float(msg.q[0]), float(msg.q[1]), float(msg.q[2]), float(msg.q[3])),
            body_rates_rps=(float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate)),
            thrust=float(msg.thrust),
            thrust_body=_thrust_body_of(msg),
        )


def _thrust_body_of(msg: mavlink.MAVLink_set_attitude_target_message) -> tuple[float, float, float] | None:
    """``thrust_body`` of a parsed SET_ATTITUDE_TARGET: None for a MAVLink 1 frame (or a message
    never framed), else pymavlink's field where it has one, else the raw extension."""
    frame = msg.get_msgbuf()
    if not frame or frame[0] != _MAGIC_V2:
        return None
    if _PYMAVLINK_THRUST_BODY:
        x, y, z = msg.thrust_body
        return (float(x), float(y), float(z))
    return _thrust_body(frame) or _NO_THRUST_BODY  # a v2 frame ending at the base: zeros truncated
