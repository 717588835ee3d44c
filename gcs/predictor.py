"""The station's model of how a vehicle follows its setpoints: the predictor of the link law.

Over the MU-2 radio at 1 Hz a report is about 0.5 s old when the station uses it, the guidance
it then writes takes about 0.5 s to reach the vehicle, and the vehicle holds it for a second.
The paper's law evaluates the field where the vehicle *was*; the link law
(``[guidance] law = "link"``, ``gcs/formation.py``) evaluates it where the vehicle *will be*
while the new command is in force, as a Smith predictor does: the plant model runs the commands
already sent (still in flight or being held) forward from the report's time of validity.

The model is the vehicle's published behaviour (``gcs.config.VehicleFacts``), nothing else:

- speed: the airspeed reference slews towards the commanded airspeed, clamped to
  [airspeed_min, airspeed_max], at most ``accel_max_mps2`` up and ``decel_max_mps2`` down;
  in still air ground speed is airspeed;
- heading: a coordinated turn whose rate follows the braking curve of the vehicle's heading
  loop, ``r_des = sign(e) min(r_max, k |e|, sqrt(2 rdot_max |e|))`` with
  ``r_max = g tan(bank_max) / U`` and ``rdot_max = g roll_rate_max / U``, the rate itself slewing
  at ``rdot_max`` (the bank's rate limit);
- vertical: the reported climb rate is held (the field's plane hold is slow; a second of
  prediction at the paper's few dm/s moves a vehicle by decimetres).

The state of a vehicle's heading loop (its turn rate) is not reported; it is estimated from the
change of course between its last two reports. The model ignores the servo's own lag (~0.1 s,
poles near -10 s^-1) and the wind (the paper flies in still air): ``tests/gcs/test_predictor.py``
measures what that costs against the emulated vehicle.

Sans-IO: times are passed in; nothing here reads a clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from link.units import GRAVITY_MPS2


@dataclass(frozen=True)
class FollowModel:
    """The published limits of how a vehicle follows setpoints (one set for the fleet)."""

    U_min_mps: float
    U_max_mps: float
    accel_mps2: float
    decel_mps2: float
    bank_max_rad: float
    roll_rate_max_rps: float
    heading_gain_per_s: float

    @classmethod
    def from_facts(cls, facts) -> FollowModel:
        """The most conservative of a fleet's ``VehicleFacts`` (slowest response, narrowest envelope)."""
        return cls(
            U_min_mps=max(f.airspeed_min_mps for f in facts),
            U_max_mps=min(f.airspeed_max_mps for f in facts),
            accel_mps2=min(f.accel_max_mps2 for f in facts),
            decel_mps2=min(f.decel_max_mps2 for f in facts),
            bank_max_rad=math.radians(min(f.bank_max_deg for f in facts)),
            roll_rate_max_rps=math.radians(min(f.roll_rate_max_dps for f in facts)),
            heading_gain_per_s=min(f.heading_gain_per_s for f in facts),
        )


@njit(cache=True)
def _predict_kernel(
    pos,
    U,
    psi,
    r,
    vz,
    t0,
    t1,
    cmd_t,
    cmd_U,
    cmd_psi,
    n_cmd,
    U_min,
    U_max,
    up,
    down,
    tan_bank,
    roll_rate,
    k,
    dt,
):
    """Advance every vehicle from its own t0[i] to t1 in place (see the module docstring)."""
    g = GRAVITY_MPS2
    two_pi = 2.0 * np.pi
    for i in range(pos.shape[0]):
        t = t0[i]
        while t < t1 - 1e-9:
            h = min(dt, t1 - t)
            # the command in force at t: the last whose effect time is <= t (none: keep flying)
            j = -1
            for m in range(n_cmd):
                if cmd_t[m] <= t + 1e-9:
                    j = m
            if j >= 0:
                target = min(max(cmd_U[j, i], U_min), U_max)
                U[i] += min(max(target - U[i], -down * h), up * h)
                Ui = max(U[i], 1.0)
                r_max = g * tan_bank / Ui
                rdot = g * roll_rate / Ui
                e = cmd_psi[j, i] - psi[i]
                e = np.pi - ((np.pi - e) % two_pi)
                mag = min(min(r_max, k * abs(e)), np.sqrt(2.0 * rdot * abs(e)))
                r_des = mag if e >= 0 else -mag
                r[i] += min(max(r_des - r[i], -rdot * h), rdot * h)
            # midpoint heading over the step
            ps = psi[i] + 0.5 * r[i] * h
            pos[i, 0] += U[i] * np.cos(ps) * h
            pos[i, 1] += U[i] * np.sin(ps) * h
            pos[i, 2] += vz[i] * h
            p = psi[i] + r[i] * h
            psi[i] = np.pi - ((np.pi - p) % two_pi)
            t += h


@dataclass
class Prediction:
    """Predicted states of n vehicles at one time."""

    time_s: float
    pos_ned_m: np.ndarray  # (n, 3)
    speed_mps: np.ndarray  # (n,) horizontal
    course_rad: np.ndarray  # (n,)
    turn_rate_rps: np.ndarray  # (n,)
    vz_mps: np.ndarray  # (n,)

    @property
    def vel_ned_mps(self) -> np.ndarray:
        return np.column_stack(
            [self.speed_mps * np.cos(self.course_rad), self.speed_mps * np.sin(self.course_rad), self.vz_mps]
        )

    def copy(self) -> Prediction:
        return Prediction(
            self.time_s,
            self.pos_ned_m.copy(),
            self.speed_mps.copy(),
            self.course_rad.copy(),
            self.turn_rate_rps.copy(),
            self.vz_mps.copy(),
        )


class CommandHistory:
    """The commands the station has sent, with the time each takes effect (send time + latency)."""

    def __init__(self, n: int, keep: int = 8) -> None:
        self.n = n
        self.keep = keep
        self.t = np.zeros(0)
        self.U = np.zeros((0, n))
        self.psi = np.zeros((0, n))

    def add(self, effect_s: float, U_mps: np.ndarray, psi_rad: np.ndarray) -> None:
        self.t = np.append(self.t, effect_s)[-self.keep :]
        self.U = np.vstack([self.U, np.asarray(U_mps, dtype=float)[None, :]])[-self.keep :]
        self.psi = np.vstack([self.psi, np.asarray(psi_rad, dtype=float)[None, :]])[-self.keep :]


def state_from_reports(
    time_s: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    prev_time_s: np.ndarray,
    prev_vel: np.ndarray,
    model: FollowModel,
):
    """Initial model state per vehicle from its latest report (and the one before, for the turn rate)."""
    pos = np.array(pos, dtype=float)
    vel = np.asarray(vel, dtype=float)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    course = np.arctan2(vel[:, 1], vel[:, 0])
    dt = np.asarray(time_s, dtype=float) - np.asarray(prev_time_s, dtype=float)
    prev_course = np.arctan2(prev_vel[:, 1], prev_vel[:, 0])
    d = np.pi - ((np.pi - (course - prev_course)) % (2.0 * np.pi))
    ok = np.isfinite(dt) & (dt > 1e-3) & (dt < 3.0)
    r = np.where(ok, d / np.where(ok, dt, 1.0), 0.0)
    r_max = GRAVITY_MPS2 * math.tan(model.bank_max_rad) / np.maximum(speed, 1.0)
    r = np.clip(r, -r_max, r_max)
    return pos, speed, course, r, vel[:, 2].copy()


def predict(
    model: FollowModel,
    t0_s: np.ndarray,
    pos: np.ndarray,
    speed: np.ndarray,
    course: np.ndarray,
    turn_rate: np.ndarray,
    vz: np.ndarray,
    t1_s: float,
    history: CommandHistory,
    dt_s: float = 0.02,
) -> Prediction:
    """Every vehicle's state at ``t1_s``, flown from its own ``t0_s`` under the commands of ``history``."""
    pos = np.array(pos, dtype=float)
    U = np.array(speed, dtype=float)
    psi = np.array(course, dtype=float)
    r = np.array(turn_rate, dtype=float)
    vz = np.array(vz, dtype=float)
    _predict_kernel(
        pos,
        U,
        psi,
        r,
        vz,
        np.asarray(t0_s, dtype=float),
        float(t1_s),
        history.t,
        history.U,
        history.psi,
        history.t.size,
        model.U_min_mps,
        model.U_max_mps,
        model.accel_mps2,
        model.decel_mps2,
        math.tan(model.bank_max_rad),
        model.roll_rate_max_rps,
        model.heading_gain_per_s,
        dt_s,
    )
    return Prediction(float(t1_s), pos, U, psi, r, vz)


def advance(
    model: FollowModel, state: Prediction, t1_s: float, history: CommandHistory, dt_s: float = 0.02
) -> Prediction:
    """``state`` flown on to ``t1_s``."""
    n = state.pos_ned_m.shape[0]
    return predict(
        model,
        np.full(n, state.time_s),
        state.pos_ned_m,
        state.speed_mps,
        state.course_rad,
        state.turn_rate_rps,
        state.vz_mps,
        t1_s,
        history,
        dt_s,
    )
