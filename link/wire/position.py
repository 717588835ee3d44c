"""GLOBAL_POSITION_INT in SI units, with its scaling (:class:`GlobalPosition`).

Part of the wire contract; the contract itself (messages, fields, profiles) is the ``link.wire``
package docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from link.wire.units import boot_ms

# -- position ------------------------------------------------------------------------------------
HDG_UNKNOWN = 65535  # GLOBAL_POSITION_INT.hdg "unknown"
_INT16 = (-32768, 32767)
_INT32 = (-(2**31), 2**31 - 1)


def _clamp_int(value: float, lo_hi: tuple[int, int]) -> int:
    return int(min(max(round(value), lo_hi[0]), lo_hi[1]))


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT in SI units, with its scaling (resolutions in the field comments).

    ``course_rad`` None means unknown (hdg = 65535).
    """

    time_s: float  # since vehicle boot; 1 ms
    lat_deg: float  # 1e-7 deg
    lon_deg: float  # 1e-7 deg
    alt_m: float  # above MSL; 1 mm
    relative_alt_m: float  # above home (the fleet origin); 1 mm
    vel_ned_mps: tuple[float, float, float]  # 0.01 m/s, int16 range
    course_rad: float | None  # 0.01 deg, wrapped to [0, 2 pi)

    RESOLUTION = {
        "time_s": 1e-3,
        "lat_deg": 1e-7,
        "lon_deg": 1e-7,
        "alt_m": 1e-3,
        "relative_alt_m": 1e-3,
        "vel_ned_mps": 1e-2,
        "course_rad": math.radians(0.01),
    }

    def fields(self) -> dict[str, int]:
        """Integer message fields, rounded to the nearest LSB and clamped to the field range."""
        if self.course_rad is None or not math.isfinite(self.course_rad):
            hdg = HDG_UNKNOWN
        else:
            hdg = int(round(math.degrees(self.course_rad % (2 * math.pi)) * 100)) % 36000
        vn, ve, vd = self.vel_ned_mps
        return {
            "time_boot_ms": boot_ms(self.time_s),
            "lat": _clamp_int(self.lat_deg * 1e7, _INT32),
            "lon": _clamp_int(self.lon_deg * 1e7, _INT32),
            "alt": _clamp_int(self.alt_m * 1000, _INT32),
            "relative_alt": _clamp_int(self.relative_alt_m * 1000, _INT32),
            "vx": _clamp_int(vn * 100, _INT16),
            "vy": _clamp_int(ve * 100, _INT16),
            "vz": _clamp_int(vd * 100, _INT16),
            "hdg": hdg,
        }

    def encode(self, mav: mavlink.MAVLink) -> mavlink.MAVLink_global_position_int_message:
        return mav.global_position_int_encode(**self.fields())

    @classmethod
    def from_msg(cls, msg: mavlink.MAVLink_global_position_int_message) -> GlobalPosition:
        """Decode a GLOBAL_POSITION_INT message (any object with its fields)."""
        course = None if msg.hdg == HDG_UNKNOWN else math.radians(msg.hdg / 100.0)
        return cls(
            time_s=msg.time_boot_ms / 1000.0,
            lat_deg=msg.lat / 1e7,
            lon_deg=msg.lon / 1e7,
            alt_m=msg.alt / 1000.0,
            relative_alt_m=msg.relative_alt / 1000.0,
            vel_ned_mps=(msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
            course_rad=course,
        )
