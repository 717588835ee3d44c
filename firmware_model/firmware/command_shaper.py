"""Command shaping between guidance setpoints and the servo (ERRATA "Gains at -10 are large").

The Davison servo with poles near -10 s^-1 has large gains: a raw 10 deg heading step asks for
about 4 rad of aileron, a raw speed step for tens of newtons of thrust. So the firmware feeds
the servo *shaped* references, updated every loop tick, that a 0.1 s closed loop can follow
inside the actuator limits. Every limit below is a parameter (``ShaperParams``); the defaults
are our choice for a 0.93 m-span, 290 g foam airframe (assumed, not from the paper), checked by
the paper scenario's ``saturated_fraction`` and ``peak_input``.

Speed. ``U_ref`` slews towards the commanded airspeed, clamped to [U_min, U_max], at most
``accel_mps2`` up and ``decel_mps2`` down (the thrust can only reach -0.35 N, i.e. about
-0.8 m/s^2 with X_dt = 2.32 /kg, so deceleration is the slower side).

Pitch. ``theta_ref`` (total pitch) slews towards the command at ``pitch_rate_dps`` within
+-``pitch_max_deg``; the servo sees it as a perturbation from trim theta0.

Heading and bank, coordinated. The heading reference is second order: its rate ``r_ref``
follows a braking curve towards the wrapped heading error e::

    r_des = sign(e) * min(r_max, k_psi |e|, sqrt(2 rdot_max |e|))
    r_ref -> r_des at |d r_ref / dt| <= rdot_max;  psi_ref += r_ref dt

with r_max = g tan(phi_max) / U_ref (the steady coordinated turn at the bank limit) and
rdot_max = g * roll_rate_max / U_ref (roll rate limit, small-angle). The bank reference is
the coordinated-turn bank of that rate, ``phi_ref = atan(U_ref r_ref / g)``, so phi and psi
(both outputs of the lateral servo) never ask for contradictory things. The roll angle carried
on the wire (SET_ATTITUDE_TARGET) is the ground station's estimate of the same quantity; this
firmware recomputes it at its loop rate from the shaped heading, because the guidance arrives
at 1-2 Hz over the radio and a held bank would overshoot the heading. Both are logged.

Command profile "ardupilot" (``link/wire/``, "Command profiles"; per vehicle, the
``attitude`` mask of :class:`CommandShaper`). ArduPlane in GUIDED flies the roll and pitch of
SET_ATTITUDE_TARGET (``ArduPlane/mode_guided.cpp`` ``ModeGuided::update``: ``nav_roll_cd`` =
the forced roll clamped to +-``roll_limit_cd``, ``nav_pitch_cd`` = the forced pitch within the
pitch limits) and reads no heading: its yaw controller only coordinates the turn
(``AP_YawController``: the yaw rate of the coordinated turn, g tan(phi) / V). So for these
vehicles the bank is the input and the heading the consequence::

    phi_ref -> clamp(phi_cmd, +-phi_max) at |d phi_ref / dt| <= roll_rate_max
    r_ref = g tan(phi_ref) / U_ref;  psi_ref += r_ref dt

Speed and pitch are shaped as above (ArduPlane's pitch limits are the clamp; its TECS flies
the airspeed target). The lateral servo still sees a consistent (phi_ref, psi_ref) pair, now
derived from the commanded roll rather than the commanded heading; psi_cmd is not read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from link.units import GRAVITY_MPS2
from link.validate import Check
from link.wire import AIRSPEED_MAX_MPS, AIRSPEED_MIN_MPS


@dataclass(frozen=True)
class ShaperParams:
    """Limits of the shaped references (all assumed: our choice for the paper's airframe)."""

    # the speed envelope of the wire contract (link.wire, where the assumed values are argued)
    U_min_mps: float = AIRSPEED_MIN_MPS
    U_max_mps: float = AIRSPEED_MAX_MPS
    # Thrust reaches 5.45 N (X_dt = 2.32 /kg: 12 m/s^2) but only -0.35 N down (-0.8 m/s^2),
    # so deceleration is slow: 0.25 m/s^2 keeps dt off its lower limit in the paper scenario.
    accel_mps2: float = 3.0
    decel_mps2: float = 0.25
    pitch_max_deg: float = 15.0
    pitch_rate_dps: float = 10.0
    phi_max_deg: float = 30.0
    # Roll damping is strong (L_p = -56.4 /s) against the aileron's L_da = -26.9 /s^2, so full
    # aileron holds only p = 26.9 * 0.79 / 56.4 = 0.38 rad/s (21.6 deg/s): the roll-rate limit
    # must sit below that, with margin for the servo's transients.
    roll_rate_dps: float = 15.0
    # Heading-error to turn-rate gain. With the field's small-signal stiffness G = C_h (1/s) the
    # cross-track loop is y'' + k y' + k G y = 0 (zeta = 0.5 sqrt(k / G)); k = 2 with C_h = 2
    # and the station's 0.2 s look-ahead is damped enough to stop the cluster's vehicles
    # overshooting into each other, and slow enough for the roll-rate limit (measured: the
    # paper scenario's checks, tests/gcs/test_paper_scenario.py).
    k_psi_per_s: float = 2.0

    def __post_init__(self) -> None:
        check = Check(self, "shaper.")
        check.positive(
            "U_min_mps",
            "accel_mps2",
            "decel_mps2",
            "pitch_max_deg",
            "pitch_rate_dps",
            "phi_max_deg",
            "roll_rate_dps",
            "k_psi_per_s",
        )
        check.rule(
            self.U_max_mps > self.U_min_mps,
            f"U_max_mps must exceed U_min_mps ({self.U_min_mps}); got {self.U_max_mps}",
            "U_max_mps",
            "U_min_mps",
        )
        check.rule(self.phi_max_deg < 80, f"phi_max_deg must be < 80; got {self.phi_max_deg}", "phi_max_deg")


@njit(cache=True)
def _shape_kernel(
    U_cmd,
    theta_cmd,
    psi_cmd,
    U_ref,
    theta_ref,
    psi_ref,
    r_ref,
    phi_ref,
    U_min,
    U_max,
    up,
    down,
    pitch_min,
    pitch_max,
    pitch_step,
    tan_phi_max,
    roll_rate,
    k_psi,
    dt,
):
    """One tick of the shaping above, in place; the wraps are ``link.units.wrap_pi`` inline.

    ``U_min``, ``U_max``, ``pitch_min``, ``pitch_max``, ``tan_phi_max``, ``roll_rate``: per
    vehicle, shape (n,) (each vehicle's firmware has its own tunables: ``params.py``)."""
    g = GRAVITY_MPS2  # a module global: numba compiles it in as a constant
    two_pi = 2.0 * np.pi
    for i in range(U_cmd.shape[0]):
        target = min(max(U_cmd[i], U_min[i]), U_max[i])
        U_ref[i] += min(max(target - U_ref[i], -down * dt), up * dt)
        th = min(max(theta_cmd[i], pitch_min[i]), pitch_max[i])
        theta_ref[i] += min(max(th - theta_ref[i], -pitch_step), pitch_step)
        U = U_ref[i]
        r_max = g * tan_phi_max[i] / U
        rdot_max = g * roll_rate[i] / U
        e = psi_cmd[i] - psi_ref[i]
        e = np.pi - ((np.pi - e) % two_pi)
        mag = min(min(r_max, k_psi * abs(e)), np.sqrt(2.0 * rdot_max * abs(e)))
        r_des = mag if e >= 0 else -mag
        r_ref[i] += min(max(r_des - r_ref[i], -rdot_max * dt), rdot_max * dt)
        p = psi_ref[i] + r_ref[i] * dt
        psi_ref[i] = np.pi - ((np.pi - p) % two_pi)
        phi_ref[i] = np.arctan(U * r_ref[i] / g)


@njit(cache=True)
def _attitude_kernel(idx, phi_cmd, U_ref, psi_ref, r_ref, phi_ref, tan_phi_max, roll_rate, dt):
    """Profile "ardupilot", vehicles ``idx``: bank to the commanded roll, rate-limited; heading
    from the coordinated turn (module docstring). Speed and pitch are shaped already."""
    g = GRAVITY_MPS2
    two_pi = 2.0 * np.pi
    for i in idx:
        phi_max = np.arctan(tan_phi_max[i])
        target = min(max(phi_cmd[i], -phi_max), phi_max)
        step = roll_rate[i] * dt
        phi_ref[i] += min(max(target - phi_ref[i], -step), step)
        r_ref[i] = g * np.tan(phi_ref[i]) / U_ref[i]
        p = psi_ref[i] + r_ref[i] * dt
        psi_ref[i] = np.pi - ((np.pi - p) % two_pi)


class CommandShaper:
    """Shaped references for n vehicles; ``update`` once per loop tick.

    ``attitude``: (n,) bool, True for the vehicles of command profile "ardupilot" (they bank to
    the commanded roll); default none of them.
    """

    def __init__(
        self, n: int, dt_s: float, params: ShaperParams | None = None, attitude: np.ndarray | None = None
    ) -> None:
        self.p = params or ShaperParams()
        self.n = n
        self.dt_s = dt_s
        mask = np.zeros(n, dtype=bool) if attitude is None else np.asarray(attitude, dtype=bool)
        if mask.shape != (n,):
            raise ValueError(f"attitude must have shape ({n},); got {mask.shape}")
        self.attitude = mask
        self._attitude_idx = np.flatnonzero(mask).astype(np.int64)
        self.U_ref = np.zeros(n)
        self.theta_ref = np.zeros(n)  # total pitch
        self.psi_ref = np.zeros(n)
        self.r_ref = np.zeros(n)
        self.phi_ref = np.zeros(n)
        self._pitch_step = np.deg2rad(self.p.pitch_rate_dps) * dt_s
        # Per-vehicle limits (rad, m/s), started from the params; a vehicle's firmware changes
        # its own at run time (PARAM_SET: firmware_model/firmware/params.py).
        self.U_min = np.full(n, float(self.p.U_min_mps))
        self.U_max = np.full(n, float(self.p.U_max_mps))
        self.pitch_min = np.full(n, -np.deg2rad(self.p.pitch_max_deg))
        self.pitch_max = np.full(n, np.deg2rad(self.p.pitch_max_deg))
        self.phi_max = np.full(n, np.deg2rad(self.p.phi_max_deg))
        self.roll_rate = np.full(n, np.deg2rad(self.p.roll_rate_dps))

    def reset(self, U_mps, theta_rad, psi_rad) -> None:
        self.U_ref[:] = U_mps
        self.theta_ref[:] = theta_rad
        self.psi_ref[:] = psi_rad
        self.r_ref[:] = 0.0
        self.phi_ref[:] = 0.0

    def update(
        self, U_cmd: np.ndarray, theta_cmd: np.ndarray, psi_cmd: np.ndarray, phi_cmd: np.ndarray | None = None
    ) -> None:
        """Advance all references one tick towards the commands (arrays of shape (n,)).

        ``phi_cmd`` (the commanded roll) is read for the ``attitude`` vehicles only, and needed
        when there are any; their ``psi_cmd`` is not read.
        """
        p = self.p
        idx = self._attitude_idx
        if idx.size:
            if phi_cmd is None:
                raise ValueError("phi_cmd is needed for the vehicles that fly the commanded roll")
            held = (self.psi_ref[idx].copy(), self.r_ref[idx].copy(), self.phi_ref[idx].copy())
        _shape_kernel(
            np.asarray(U_cmd, dtype=float),
            np.asarray(theta_cmd, dtype=float),
            np.asarray(psi_cmd, dtype=float),
            self.U_ref,
            self.theta_ref,
            self.psi_ref,
            self.r_ref,
            self.phi_ref,
            self.U_min,
            self.U_max,
            p.accel_mps2,
            p.decel_mps2,
            self.pitch_min,
            self.pitch_max,
            self._pitch_step,
            np.tan(self.phi_max),
            self.roll_rate,
            p.k_psi_per_s,
            self.dt_s,
        )
        if idx.size:
            self.psi_ref[idx], self.r_ref[idx], self.phi_ref[idx] = held  # undo the heading law
            _attitude_kernel(
                idx,
                np.asarray(phi_cmd, dtype=float),
                self.U_ref,
                self.psi_ref,
                self.r_ref,
                self.phi_ref,
                np.tan(self.phi_max),
                self.roll_rate,
                self.dt_s,
            )
