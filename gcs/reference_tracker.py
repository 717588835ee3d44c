"""The "track" law: the paper's field flown by a kinematic reference formation, which each
airframe then tracks through ArduPlane's GUIDED (or any autopilot that holds a roll and an
airspeed), sans-IO.

Why. The paper's analysis (Eqs. 1-3) assumes each vehicle's velocity *is* the field's,
``dr_i/dt = v_i``. A real fixed-wing only turns by banking and only changes speed through its
autopilot's speed loop, and the paper's law puts the field's stiffness straight onto that
airframe: Eq. 6's slope is ``C_h e / sqrt(e^2 + 1)``, a gain of C_h per second inside a metre of
the pattern and a constant C_h m/s beyond it. Flown on three ArduPlane SITL planes that is a
relay around the plane's heading response: at C_h = 2 a +-34 deg roll limit cycle, at C_h = 1 a
field too weak to close the 100-200 m the planes engage from (the paper law's 0.2 deg of roll).

What. The field moves a *reference* formation, one point per vehicle relative to the moving
centre, exactly as the paper's kinematics say (Eqs. 1-8 with Eq. 2's virtual leader, the
fleet's C_h, mu, rho_d, T, Euler angles, repulsion and ring spacing)::

    dq_i/dt = v_i(q) - u_c          (q: the reference positions relative to the centre)

integrated at the guidance updates (Euler sub-steps of at most ``TrackParams.step_s``), from
the vehicles' own positions at the first update. Each vehicle then flies to its reference
point, with the reference's velocity as feed-forward, in the frame of that velocity (along:
the reference's ground track; cross: to its right; down)::

    v_des = u_c + dq_i/dt + (k_along e_a + ki_along int e_a) t + k_cross e_c n + k_down e_d d

``e = q_i - r_i``: the vehicle's offset from its point. ``v_des`` then goes through Eqs. 4-5
(``gcs.guidance.attitude_commands``): ``|v_des|`` the speed (Eq. 4), ``atan2`` the heading
(Eq. 5), and the heading loop's bank. The gains are chosen slower than the airframe's loops
(ArduPlane's roll settles in about RLL2SRV_TCONST 0.5 s, its heading under the ground's
``k_psi`` in about a second, TECS's airspeed in TECS_TIME_CONST 5 s): ``k_cross`` 0.25/s,
``k_along`` 0.15/s, so the outer loop never fights the inner ones. The along-track integral
takes out a steady speed bias the station cannot see, such as ArduPlane's airspeed being
equivalent, not true (over the ground 1.068 times the airspeed asked, measured on SITL); it is
bounded at ``ki_limit_mps`` (anti-windup).

The leash. A reference that runs away from its vehicle (a pattern change the airframe cannot
follow at once, a vehicle held at its speed limit) is pulled back to within ``leash_m`` of it,
so the tracking error, and the bank and speed it asks for, stay bounded; the reference then
waits for its vehicle rather than leaving it behind.

Safety. The references keep Eq. 8's repulsion among themselves, and each vehicle flies within
a few metres of its reference in steady flight, but the repulsion acts on references, not on
the vehicles: the ground's separation alarm (``gcs/ground_alarms.py``) watches the vehicles
themselves.

Where it is not the paper. The formation's geometry (where the vehicles end up, and how fast
the pattern moves there, at most C_h) is the paper's field; the tracking loop around it is this
module's. ``law = "paper"`` is the literal law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.potential import Pattern, velocity_field


@dataclass(frozen=True)
class TrackParams:
    """The tracking loop's gains and limits (assumed, chosen for ArduPlane's GUIDED; module doc)."""

    k_along_per_s: float = 0.15
    ki_along_per_s2: float = 0.01
    ki_limit_mps: float = 3.0
    k_cross_per_s: float = 0.25
    k_down_per_s: float = 0.2
    leash_m: float = 25.0
    step_s: float = 0.1  # the reference's integration step (Euler)
    gap_s: float = 2.0  # a longer gap between updates is not integrated (the station was stopped)


class ReferenceTracker:
    """The reference formation and each vehicle's tracking state (module docstring)."""

    def __init__(self, n: int, params: TrackParams | None = None) -> None:
        self.n = n
        self.params = params or TrackParams()
        self.ref_rel_m: np.ndarray | None = None  # (n, 3) reference points relative to the centre
        self.ref_rate_mps = np.zeros((n, 3))  # dq/dt at the latest update
        self.along_integral_m_s = np.zeros(n)
        self.time_s: float | None = None

    def _advance(self, dt: float, pattern: Pattern) -> None:
        u_c = pattern.centre_velocity_ned_mps
        steps = max(1, math.ceil(dt / self.params.step_s - 1e-9))
        h = dt / steps
        q = self.ref_rel_m
        assert q is not None
        for _ in range(steps):
            q = q + (velocity_field(q, pattern) - u_c) * h
        self.ref_rel_m = q

    def desired_velocity(self, now_s: float, rel_m: np.ndarray, pattern: Pattern) -> np.ndarray:
        """(n, 3) desired ground velocity (NED) for the vehicles at ``rel_m`` (relative to the
        centre, at ``now_s``) under ``pattern``: the reference advanced to now, then tracked."""
        p = self.params
        rel_m = np.asarray(rel_m, dtype=float)
        if self.ref_rel_m is None or self.time_s is None:
            self.ref_rel_m = rel_m.copy()
            dt = 0.0
        else:
            dt = now_s - self.time_s
            if 0.0 < dt <= p.gap_s:
                self._advance(dt, pattern)
            elif dt > p.gap_s:  # a stopped station: start the reference again where they are
                self.ref_rel_m = rel_m.copy()
                dt = 0.0
        self.time_s = now_s
        u_c = pattern.centre_velocity_ned_mps
        rate = velocity_field(self.ref_rel_m, pattern) - u_c
        # the leash: a reference further than leash_m from its vehicle is pulled back to it
        off = self.ref_rel_m - rel_m
        dist = np.linalg.norm(off, axis=1)
        far = dist > p.leash_m
        if np.any(far):
            self.ref_rel_m[far] = rel_m[far] + off[far] * (p.leash_m / dist[far])[:, None]
            off = self.ref_rel_m - rel_m
        self.ref_rate_mps = rate
        v_ref = u_c + rate
        # the reference's ground track: along (t) and cross (n, to the right) in the horizontal
        h = np.hypot(v_ref[:, 0], v_ref[:, 1])
        safe = np.where(h > 1e-6, h, 1.0)
        t = np.zeros((self.n, 3))
        t[:, 0] = np.where(h > 1e-6, v_ref[:, 0] / safe, 1.0)
        t[:, 1] = np.where(h > 1e-6, v_ref[:, 1] / safe, 0.0)
        nvec = np.stack([-t[:, 1], t[:, 0], np.zeros(self.n)], axis=1)
        e_a = np.einsum("ij,ij->i", off, t)
        e_c = np.einsum("ij,ij->i", off, nvec)
        e_d = off[:, 2]
        if dt > 0.0:
            lim = p.ki_limit_mps / p.ki_along_per_s2 if p.ki_along_per_s2 > 0 else 0.0
            self.along_integral_m_s = np.clip(self.along_integral_m_s + e_a * dt, -lim, lim)
        along = p.k_along_per_s * e_a + p.ki_along_per_s2 * self.along_integral_m_s
        v = v_ref + along[:, None] * t + (p.k_cross_per_s * e_c)[:, None] * nvec
        v[:, 2] += p.k_down_per_s * e_d
        return v

    def reference_ned_m(self, centre_ned_m: np.ndarray) -> np.ndarray:
        """(n, 3) the reference points over ground (for logging and the view)."""
        assert self.ref_rel_m is not None
        return self.ref_rel_m + centre_ned_m
