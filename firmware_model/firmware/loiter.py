"""The firmware's loiter navigation: the heading that flies a circle about a point (LOITER, RTL).

Sans-IO, one vehicle: :meth:`LoiterNavigator.update` takes the firmware's position report (the
latest fix, dead-reckoned to ``now_s`` with its velocity) and returns the heading setpoint that
the existing autopilot tracks (command shaper -> Davison servo, ``command_shaper.py``), with
AIRSPEED_CRUISE and the trim pitch. The endpoint runs it at :data:`NAV_RATE_HZ` in LOITER and RTL
(``endpoint.py``; modes in ``mode.py``).

What ArduPlane does. LOITER and RTL call ``AP_L1_Control::update_loiter(centre, radius,
direction)``: far from the circle it steers towards it with the L1 law (Park, Deyst and How,
"A New Nonlinear Guidance Logic for Trajectory Tracking", AIAA 2004), near it a PD law on the
radial error plus the centripetal feed-forward V^2 / R; its output is a lateral acceleration,
turned into a bank angle for the roll controller. ``WP_LOITER_RAD`` is the radius (default
60 m), its sign the direction (positive clockwise, negative counter-clockwise).

What this firmware does instead, and why. Its inner loop tracks a *heading*, not a bank or a
lateral acceleration: the shaper turns a heading error e into a coordinated turn of rate
``k_psi * e`` (within the bank and roll-rate limits). So the guidance is a heading field, the
circular-orbit vector field of Nelson, Barber, McLain and Beard ("Vector Field Path Following
for Miniature Air Vehicles", IEEE Trans. Robotics 23(3), 2007, Eq. 13)::

    chi_d = gamma + lambda * (pi/2 + atan(k (d - R) / R))  +  lambda * V / (R k_psi) * w

with gamma the bearing of the vehicle from the centre, d its distance, R = |WP_LOITER_RAD|,
lambda = +1 clockwise / -1 counter-clockwise, k the field's gain (:data:`FIELD_GAIN`). Far out
the field points at the centre (the capture, L1's job in ArduPlane), on the circle along the
tangent, inside outward. The last term is the centripetal feed-forward in heading form: a
steady turn at V / R needs the heading command to lead by V / (R k_psi), the shaper's lag, or
the circle settles wider than R; w = 1 / (1 + (k (d - R) / R)^2) fades it out away from the
circle, where the field asks for no turn. Near the circle the radial error obeys
e' = -(V k / R) e: a time constant R / (V k) = 2.4 s for 60 m at 12.5 m/s, slow against the
heading loop's 1 / k_psi = 0.5 s.

Simplified against ArduPlane: no wind correction (the heading is flown as the course, so in
wind the circle drifts and stretches; the paper flies in still air); the height is held by a
proportional height-to-pitch law about the trim pitch (:func:`height_hold_pitch`), not by
ArduPlane's TECS (energy control of throttle and pitch together): at the trim pitch alone the
vehicle sinks in the steady 15 deg bank (measured: 11 m in 150 s), with it the error settles
within a metre; a radius below the turn at the bank limit, V^2 / (g tan ROLL_LIMIT_DEG), is
flown wider (the bank saturates).
RTL loiters about home at the same radius (ArduPlane's RTL_RADIUS 0 = WP_LOITER_RAD) and at the
height where it was entered (ArduPlane climbs or descends to RTL_ALTITUDE). Entered before the
first GPS fix (a failsafe early in the flight), either circles home at the height where that
first fix finds the vehicle (``endpoint.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from link.validate import Check

NAV_RATE_HZ = 10.0  # ArduPlane runs update_navigation at 10 Hz
FIELD_GAIN = 2.0  # k: radial error -> heading offset; see the time constant in the docstring
LOITER_RADIUS_DEFAULT_M = 60.0  # ArduPlane WP_LOITER_RAD default; + clockwise
LOITER_RADIUS_MIN_M = 30.0  # assumed: above the 27.6 m turn at 12.5 m/s and the 30 deg bank limit
# Height hold: at constant speed the climb rate is about V * (theta - theta_trim), so a pitch of
# K_h (h_target - h) closes the height loop with time constant 1 / (V K_h) = 4 s at 12.5 m/s.
HEIGHT_GAIN_RAD_PER_M = 0.02  # assumed
HEIGHT_PITCH_MAX_RAD = math.radians(5.0)  # assumed: the most the height hold adds to trim pitch


@dataclass(frozen=True)
class LoiterTarget:
    """A circle to fly: centre (local NED north, east, m) and signed radius (+ clockwise)."""

    centre_ne_m: tuple[float, float]
    radius_m: float

    def __post_init__(self) -> None:
        Check(self).rule(
            math.isfinite(self.radius_m) and abs(self.radius_m) >= LOITER_RADIUS_MIN_M,
            f"loiter radius must be finite with |R| >= {LOITER_RADIUS_MIN_M:g} m; got {self.radius_m!r}",
            "radius_m",
        )


def loiter_heading(
    pos_ne_m: tuple[float, float],
    target: LoiterTarget,
    speed_mps: float,
    k_psi_per_s: float,
    gain: float = FIELD_GAIN,
) -> float:
    """Heading setpoint (rad, 0 = north, clockwise, in (-pi, pi]) at ``pos_ne_m`` (module docstring)."""
    dn = pos_ne_m[0] - target.centre_ne_m[0]
    de = pos_ne_m[1] - target.centre_ne_m[1]
    radius = abs(target.radius_m)
    lam = 1.0 if target.radius_m > 0 else -1.0
    d = math.hypot(dn, de)
    gamma = math.atan2(de, dn)
    x = gain * (d - radius) / radius
    lead = speed_mps / (radius * k_psi_per_s) / (1.0 + x * x)
    chi = gamma + lam * (0.5 * math.pi + math.atan(x) + lead)
    return math.atan2(math.sin(chi), math.cos(chi))


def height_hold_pitch(height_target_m: float, height_m: float, theta_trim_rad: float) -> float:
    """Total pitch setpoint (rad) that holds ``height_target_m`` (module docstring)."""
    dtheta = HEIGHT_GAIN_RAD_PER_M * (height_target_m - height_m)
    return theta_trim_rad + min(max(dtheta, -HEIGHT_PITCH_MAX_RAD), HEIGHT_PITCH_MAX_RAD)


class LoiterNavigator:
    """One vehicle's loiter navigation: a target and the time of its next update.

    ``update(now_s, pos_ne_m, speed_mps)`` returns a new heading setpoint when an update is
    due (every 1 / :data:`NAV_RATE_HZ`), else None (the setpoint stays).
    """

    def __init__(self, target: LoiterTarget, k_psi_per_s: float, now_s: float) -> None:
        if not (math.isfinite(k_psi_per_s) and k_psi_per_s > 0):
            raise ValueError(f"k_psi_per_s must be > 0; got {k_psi_per_s!r}")
        self.target = target
        self.k_psi_per_s = float(k_psi_per_s)
        self.next_s = float(now_s)

    def update(self, now_s: float, pos_ne_m: tuple[float, float], speed_mps: float) -> float | None:
        if now_s + 1e-9 < self.next_s:
            return None
        self.next_s += 1.0 / NAV_RATE_HZ
        if self.next_s <= now_s:  # fell behind: do not burst
            self.next_s = now_s + 1.0 / NAV_RATE_HZ
        return loiter_heading(pos_ne_m, self.target, speed_mps, self.k_psi_per_s)
