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
speed command is clamped symmetrically about trim (the smaller side of the published envelope,
``gcs.config.VehicleFacts``) and its change per evaluation limited to what the vehicle's slower
side (``decel_max_mps2``) meets over one evaluation period, up and down alike. At the paper's
C_h = 2 the field asks for +-2 m/s of radial speed; without the rule the vehicle that must slow
down saturates its thrust (12 % of ticks at seed 1) and the ring's spacing is set by that
asymmetry, not by the field. One law per vehicle: it remembers its last speed command.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gcs.guidance import GuidanceParams, attitude_commands
from gcs.potential import Pattern, velocity_field
from gcs.predictor import FollowModel
from link import wire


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
    """

    def __init__(self, gains: Pattern, guidance: GuidanceParams, facts, period_s: float) -> None:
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
        v_des = velocity_field(rel, pattern)[:1]
        course = np.array([math.atan2(vel[0, 1], vel[0, 0])])
        c = attitude_commands(v_des, course, self.guidance)
        U = min(max(float(c.U_mps[0]), self.U_band[0]), self.U_band[1])
        if self.U_prev is not None:
            U = min(max(U, self.U_prev - self.dU_max), self.U_prev + self.dU_max)
        self.U_prev = U
        return U, float(c.phi_rad[0]), float(c.theta_rad[0]), float(c.psi_rad[0])
