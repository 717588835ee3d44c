"""The vehicles' onboard guidance law, filled with the station's own field code.

``firmware_model/firmware/onboard.py`` declares what a vehicle needs of a guidance law
(``OnboardLaw``) and never imports ``gcs``; this composition module fills it with
``gcs.potential.velocity_field`` (Eqs. 1-8) and ``gcs.guidance.attitude_commands`` (Eqs. 4-5),
so the ground and the vehicles fly one field, evaluated by one piece of code.

:class:`FieldLaw` evaluates, for the vehicle alone, the field of the formation change in force
(``link.wire.FormationChange``: mu, rho_d, T, Euler angles, the virtual centre's state; the
fleet file's gains C_h, C_e, L_e, C_r, L_r, C_p, loaded before flight) at its own position,
with its live neighbours' predicted positions in the repulsion sum (Eq. 8). The law is the
paper's with its look-ahead (``[guidance] lead_s``, gcs/formation.py "Look-ahead"): the field at
``r + lead (v - v_centre)`` for the vehicle and each neighbour. The ground's link law (its Smith
predictor over the command latency and hold) has nothing to compensate onboard: the vehicle's
own state is a loop tick old, its output applied at once, and only the neighbours' positions are
a report old, predicted to now by the vehicle.

Speed inside the envelope the airframe follows (the link law's rule 2, gcs/formation.py): the
speed is kept within a band symmetric about trim (the smaller side of the published envelope,
``gcs.config.VehicleFacts``) and its change per evaluation within what the vehicle's slower
side (``decel_max_mps2``) meets over one evaluation period, up and down alike. The limit keeps
the direction of the field: the velocity relative to the centre is scaled down as a whole
(``v_c + s (v_des - v_c)``, the largest s <= 1 whose speed is within the limits), not its
along-track part alone. At the paper's C_h = 2 the field asks for 2 m/s of radial speed; a
fixed-wing vehicle turns in a second but changes its speed by 2 m/s in 8 s, so clamping the
speed alone turns the relative motion abeam and moves each vehicle round the pattern, which
sets the spacing of a ring grown from the cluster. One law per vehicle: it remembers its last
speed command.

Relative speed bound (``[guidance] onboard_relative_speed_mps``, optional). Far from its
pattern the field asks for C_h m/s relative to the centre (the cone of Eq. 6): at the paper's
C_h = 2 that is 2 m/s, which the airframe meets across track in a second and along track in 8 s
(0.25 m/s² below trim), so the vehicles grow a ring from the cluster unevenly. The bound scales
the relative velocity ``v - v_c`` down to it as a whole, keeping its direction; within
``bound / C_h`` of the pattern the field is untouched, so the stiffness there is still C_h.
Measured at seeds 1 and 2 (bound 0.75 m/s): the worst shape error at the phase ends 0.57 / 0.76
/ 1.06 and 0.55 / 0.25 / 1.07 m, against 0.40 / 0.61 / 3.15 and 1.04 / 0.27 / 1.85 m unbounded.

Matched heading. The speed limit bounds the command, not the airframe: the vehicle still reaches
a new speed in seconds (its thrust is small below trim) and its heading in half a second. So the
heading steers to the field's velocity with the cross-track part of the relative velocity scaled
by how much of its along-track part the vehicle's measured speed has reached (``_matched``;
demands under ``MATCH_MIN_MPS`` are not scaled); the speed command is the field's. Measured at
seeds 2 and 3 (lockstep): the 20 m ring's worst shape error 3.24 / 2.60 m without it, 1.85 /
1.16 m with it (examples/paper-radio.toml at the same seeds: 1.21 / 1.38 m).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gcs.guidance import GuidanceParams, attitude_commands
from gcs.potential import Pattern, velocity_field
from gcs.predictor import FollowModel
from link import wire

MATCH_MIN_MPS = 0.2  # an along-track demand below this is not matched (near the pattern: noise)


class FieldLaw:
    """``firmware_model.firmware.onboard.OnboardLaw`` from ``gcs.potential`` (module docstring).

    Parameters
    ----------
    gains : Pattern
        The fleet's pattern (its first phase): the field's gains and cut-offs; each change
        replaces mu, rho_d, T, the Euler angles and the centre's speed and course.
    guidance : GuidanceParams
        Eqs. 4-5's limits and the look-ahead ``lead_s``.
    facts : sequence of gcs.config.VehicleFacts
        The vehicles' published envelope (trim, speed limits, deceleration).
    period_s : float
        The evaluation period (the speed command's rate limit per evaluation).
    relative_speed_max_mps : float, optional
        The bound on the field's velocity relative to the centre (module docstring); None: none.
    """

    def __init__(
        self,
        gains: Pattern,
        guidance: GuidanceParams,
        facts,
        period_s: float,
        relative_speed_max_mps: float | None = None,
    ) -> None:
        self.relative_speed_max_mps = relative_speed_max_mps
        self.gains = gains
        self.guidance = guidance
        self._patterns: dict[wire.FormationChange, Pattern] = {}
        model = FollowModel.from_facts(facts)
        trim = max(f.airspeed_trim_mps for f in facts)
        lo = max(guidance.U_min_mps, model.U_min_mps)
        hi = min(guidance.U_max_mps, model.U_max_mps)
        half = min(trim - lo, hi - trim)
        self.U_band = (trim - half, trim + half)
        self.dU_max = model.decel_mps2 * period_s
        self.U_prev: float | None = None

    def pattern(self, change: wire.FormationChange) -> Pattern:
        """The full pattern of a change (cached: a change is evaluated many times)."""
        p = self._patterns.get(change)
        if p is None:
            vn, ve, _vd = change.centre_vel_ned_mps
            p = dataclasses.replace(
                self.gains,
                mu=change.mu,
                rho_d=change.rho_d,
                T=tuple(change.T),
                euler_deg=tuple(change.euler_deg),
                speed_mps=math.hypot(vn, ve),
                course_deg=math.degrees(math.atan2(ve, vn)),
            )
            self._patterns[change] = p
        return p

    def setpoint(self, now_s, change, own_pos, own_vel, nb_pos, nb_vel) -> tuple[float, float, float, float]:
        pattern = self.pattern(change)
        centre = change.centre_at(now_s)
        pos = np.vstack([np.asarray(own_pos, dtype=float)[None, :], np.asarray(nb_pos, dtype=float)])
        vel = np.vstack([np.asarray(own_vel, dtype=float)[None, :], np.asarray(nb_vel, dtype=float)])
        rel = pos - centre
        lead = self.guidance.lead_s
        if lead > 0:
            rel = rel + (vel - np.asarray(change.centre_vel_ned_mps)) * lead
        v_c = np.asarray(change.centre_vel_ned_mps, dtype=float)
        v_des = velocity_field(rel, pattern)[0]
        bound = self.relative_speed_max_mps
        if bound is not None:
            dv = v_des - v_c
            norm = float(np.linalg.norm(dv))
            if norm > bound:
                v_des = v_c + dv * (bound / norm)
        v_des = self._within_speed_limits(v_des, v_c)
        course = np.array([math.atan2(vel[0, 1], vel[0, 0])])
        c = attitude_commands(v_des[None, :], course, self.guidance)
        v_head = self._matched(v_des, v_c, vel[0])
        if v_head is not v_des:  # the heading and pitch of the matched velocity, the speed of v_des
            h = attitude_commands(v_head[None, :], course, self.guidance)
            c.phi_rad, c.theta_rad, c.psi_rad = h.phi_rad, h.theta_rad, h.psi_rad
        U = min(max(float(c.U_mps[0]), self.U_band[0]), self.U_band[1])
        if self.U_prev is not None:
            U = min(max(U, self.U_prev - self.dU_max), self.U_prev + self.dU_max)
        self.U_prev = U
        return U, float(c.phi_rad[0]), float(c.theta_rad[0]), float(c.psi_rad[0])

    def _matched(self, v_des: np.ndarray, v_c: np.ndarray, own_vel: np.ndarray) -> np.ndarray:
        """The velocity the heading steers to: the relative velocity's cross-track part scaled by
        how much of its along-track part the vehicle's speed has reached (module docstring)."""
        speed_c = math.hypot(v_c[0], v_c[1])
        if speed_c < 1e-6:
            return v_des
        u = np.array([v_c[0] / speed_c, v_c[1] / speed_c, 0.0])
        rel = v_des - v_c
        r_a = float(rel @ u)
        if abs(r_a) < MATCH_MIN_MPS:
            return v_des
        a = float((own_vel - v_c) @ u)
        s = min(max(a / r_a, 0.0), 1.0)
        cross = rel - r_a * u
        cross[2] = 0.0  # the plane hold's vertical part is the pitch's, not scaled
        return v_des - (1.0 - s) * cross

    def _within_speed_limits(self, v_des: np.ndarray, v_c: np.ndarray) -> np.ndarray:
        """``v_c + s (v_des - v_c)`` with the largest s in [0, 1] whose speed is within the band
        and the rate limit (module docstring); ``v_des`` itself if the centre's own speed is
        outside them (then only the speed is clamped)."""
        lo, hi = self.U_band
        if self.U_prev is not None:
            lo, hi = max(lo, self.U_prev - self.dU_max), min(hi, self.U_prev + self.dU_max)

        def fits(x: np.ndarray) -> bool:
            return lo - 1e-9 <= float(np.linalg.norm(x)) <= hi + 1e-9

        if fits(v_des) or not fits(v_c):
            return v_des
        dv = v_des - v_c
        a, b = 0.0, 1.0  # fits at a, not at b
        for _ in range(30):
            m = 0.5 * (a + b)
            a, b = (m, b) if fits(v_c + m * dv) else (a, m)
        return v_c + a * dv
