"""The formation change: what the ground sends a vehicle that evaluates the field itself.

Part of the wire contract (``link.wire`` package docstring). Under onboard guidance each vehicle
evaluates the paper's field (Eqs. 1-8) from its own fix and its neighbours' overheard
GLOBAL_POSITION_INT, so the ground no longer steers it; it commands the formation instead. A
:class:`FormationChange` is one phase of the schedule: the pattern's parameters that the
paper's sequence changes (mu and rho_d, Eq. 6; T and the Euler angles, Eq. 7), the time it takes
effect, and the virtual centre's state at an epoch (the moving formation, ERRATA "Moving
formation"), so that every vehicle moves the same centre the same way.

Three COMMAND_LONGs carry one change, the MAVLink user commands (``MAV_CMD_USER_1..3``, 31010-31012,
"user defined": no autopilot gives them another meaning), each acknowledged by its own
COMMAND_ACK::

    USER_1  p1 change index  p2 at_s (fleet time)  p3 mu  p4 rho_d  p5 T[0]  p6 T[1]  p7 epoch_s
    USER_2  p1 change index  p2..p4 Euler angles (deg, 3-2-1)  p5..p7 centre N, E, D (m) at epoch_s
    USER_3  p1 change index  p2..p4 centre velocity N, E, D (m/s)  p5..p7 0

Times are fleet time (the formation schedule's clock, which every vehicle keeps from its GPS:
the emulation's vehicles share it). Params are float32 on the wire: 8 ms resolution at a day,
8 mm at 100 km, far inside the GPS error. A vehicle holds a change once all three parts of its
index have arrived (:class:`FormationParts`); a part re-sent with the same index replaces the
one held (the ground's retries are idempotent). The field's gains (C_h, C_e, L_e, C_r, L_r, C_p)
are the vehicle's configuration, loaded before flight, not part of a change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

#: the three parts of a change, in order
FORMATION_COMMANDS = (mavlink.MAV_CMD_USER_1, mavlink.MAV_CMD_USER_2, mavlink.MAV_CMD_USER_3)
INDEX_MAX = 255  # changes per flight (the schedule's phases); an index is a float32 param


def _f32(x: float) -> float:
    return float(np.float32(x))


@dataclass(frozen=True)
class FormationChange:
    """One phase of the formation schedule as the vehicles receive it (module docstring)."""

    index: int
    at_s: float
    mu: float
    rho_d: float
    T: tuple[float, float]
    euler_deg: tuple[float, float, float]
    centre_ned_m: tuple[float, float, float]  # the virtual centre at epoch_s
    centre_vel_ned_mps: tuple[float, float, float]
    epoch_s: float

    def __post_init__(self) -> None:
        if not (isinstance(self.index, int) and 0 <= self.index <= INDEX_MAX):
            raise ValueError(f"index must be an integer within 0..{INDEX_MAX}; got {self.index!r}")
        values = (
            self.at_s,
            self.mu,
            self.rho_d,
            *self.T,
            *self.euler_deg,
            *self.centre_ned_m,
            *self.centre_vel_ned_mps,
            self.epoch_s,
        )
        if len(values) != 15 or not all(math.isfinite(v) for v in values):
            raise ValueError("a formation change needs finite numbers: T of 2, Euler angles and centre of 3")

    def centre_at(self, t_s: float) -> np.ndarray:
        """The virtual centre (NED m) at fleet time ``t_s``: moved from its epoch state."""
        centre: np.ndarray = np.asarray(self.centre_ned_m) + np.asarray(self.centre_vel_ned_mps) * (
            t_s - self.epoch_s
        )
        return centre

    def command_params(self) -> tuple[tuple[int, tuple[float, ...]], ...]:
        """The three (MAV_CMD, params 1-7) that carry it."""
        k = float(self.index)
        return (
            (FORMATION_COMMANDS[0], (k, self.at_s, self.mu, self.rho_d, *self.T, self.epoch_s)),
            (FORMATION_COMMANDS[1], (k, *self.euler_deg, *self.centre_ned_m)),
            (FORMATION_COMMANDS[2], (k, *self.centre_vel_ned_mps, 0.0, 0.0, 0.0)),
        )

    def on_wire(self) -> FormationChange:
        """This change as a receiver decodes it (every value rounded to float32)."""
        parts = FormationParts()
        for command, params in self.command_params():
            parts.take(command, tuple(_f32(p) for p in params))
        change = parts.complete(self.index)
        assert change is not None  # all three parts were just taken
        return change

    @classmethod
    def from_parts(
        cls, p1: tuple[float, ...], p2: tuple[float, ...], p3: tuple[float, ...]
    ) -> FormationChange:
        """A change from the params of its three commands (each params 1-7)."""
        return cls(
            index=int(p1[0]),
            at_s=float(p1[1]),
            mu=float(p1[2]),
            rho_d=float(p1[3]),
            T=(float(p1[4]), float(p1[5])),
            epoch_s=float(p1[6]),
            euler_deg=(float(p2[1]), float(p2[2]), float(p2[3])),
            centre_ned_m=(float(p2[4]), float(p2[5]), float(p2[6])),
            centre_vel_ned_mps=(float(p3[1]), float(p3[2]), float(p3[3])),
        )


def change_index(params: tuple[float, ...]) -> int | None:
    """The change index of a part's params (param1), or None if it is not one."""
    k = params[0]
    if not math.isfinite(k) or k != int(k) or not 0 <= k <= INDEX_MAX:
        return None
    return int(k)


class FormationParts:
    """The parts of changes received so far, by index; a change is complete with all three."""

    def __init__(self) -> None:
        self._parts: dict[int, dict[int, tuple[float, ...]]] = {}

    def take(self, command: int, params: tuple[float, ...]) -> int | None:
        """Keep one part; returns its index, or None if the part is malformed (refused)."""
        if command not in FORMATION_COMMANDS or len(params) != 7:
            return None
        k = change_index(params)
        if k is None or not all(math.isfinite(p) for p in params):
            return None
        self._parts.setdefault(k, {})[command] = tuple(float(p) for p in params)
        return k

    def complete(self, index: int) -> FormationChange | None:
        """The change ``index`` if all three of its parts are held and make a valid change."""
        parts = self._parts.get(index, {})
        if any(c not in parts for c in FORMATION_COMMANDS):
            return None
        try:
            return FormationChange.from_parts(*(parts[c] for c in FORMATION_COMMANDS))
        except ValueError:
            return None
