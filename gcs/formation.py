"""The ground station's formation core (Fig. 5), sans-IO.

It holds the latest position report of every vehicle, the formation schedule and the moving
formation centre, and turns them into attitude guidance::

    reports (pos, vel, time of fix) -> positions relative to the centre at `now`
      -> velocity field, Eqs. 1-8 (gcs.potential) -> Eqs. 4-5 (gcs.guidance) -> commands

Moving centre. The centre is a virtual leader that starts at the fleet file's ``centre_m`` and
moves at each phase's ``speed_mps`` along its ``course_deg`` (ERRATA "Moving formation"); a
schedule change of speed or course changes its velocity from that instant on (piecewise-linear
path, :meth:`FormationGuidance.centre_at`).

Report age. A report is extrapolated to ``now`` along its reported velocity (dead reckoning
over the report's age), so the field is evaluated where the vehicle is, not where its last GPS
fix was. With ideal reports the age is zero.

Look-ahead (an extension beyond the paper, ``[guidance] lead_s``, default 0.2 s; 0 is the
paper's law). The field is evaluated at each vehicle's position ``lead_s`` ahead along its
velocity relative to the centre. A fixed-wing aircraft changes its velocity only by turning
(bank, roll-rate limited) or by thrust, so it lags the field; with the paper's stiff C_h = 2
that lag lets converging vehicles overshoot into each other. The look-ahead is phase lead
(v_des = -grad F(r + tau v_rel)), i.e. damping: it lifts the paper cluster's minimum
separation from 0.027 m without it to 0.64 m (docs/design/paper-choices.md, "Look-ahead").

Link law (``[guidance] law = "link"``; "paper" above, the law as printed, is the baseline). Designed for
the paper's own radio: reports ~0.5 s old at use, commands ~0.5 s in flight, each held for the
guidance period. It uses only what a real station has: the reports with their time of validity,
the expected command latency (``command_latency_s``, the link budget's burst time), its own
guidance period, and the vehicles' published model (``VehicleFacts``). Per update at ``now``:

1. delay and hold compensation (a Smith predictor, ``gcs/predictor.py``): each vehicle is flown
   in the model from its report's time of validity, under the commands already sent (each from
   the time it takes effect), to ``now + command_latency_s`` (when the new command takes effect)
   and on to the middle of the interval it will be held; the field is evaluated there, relative
   to where the centre will be then;
2. speed inside the envelope the airframe follows: the speed command is clamped symmetrically
   about trim (the smaller of the two sides of the envelope), and its change from the predicted
   speed is limited to what the vehicle's slower side (``decel_max_mps2``) meets over one hold,
   up and down alike, so a speed-up is never easier than the slow-down that must undo it;
3. the heading loop's course is the predicted course at the command's effect time.

Track law (``[guidance] law = "track"``, ``gcs/reference_tracker.py``). Designed for ArduPlane's
GUIDED: the field moves a kinematic reference formation (the paper's Eqs. 1-3 taken literally,
``dr/dt = v``), and each vehicle tracks its reference point with the reference's velocity as
feed-forward, cross-track through the heading loop's roll and along-track through the airspeed
(with an integral for the airspeed-to-ground-speed bias). The field's stiffness is then never
closed on the airframe; the tracking gains are.

The field itself (and so its stiffness C_h) is the fleet file's; ``gcs.preflight.loop_margin``
gives the guidance loop's stability margin for a stiffness at the link's delay and hold.

Who feeds it: the lockstep simulation (truth or emulated GPS fixes), and, in the real-time
ground station, GLOBAL_POSITION_INT messages. Nothing here touches a socket or a clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.config import StationConfig, phase_indices_at
from gcs.guidance import AttitudeCommands, attitude_commands
from gcs.potential import Pattern, pattern_rho, velocity_field
from gcs.predictor import CommandHistory, FollowModel, advance, predict, state_from_reports
from gcs.reference_tracker import ReferenceTracker, TrackParams


@dataclass
class GuidanceStep:
    """What one guidance update computed (kept for logging)."""

    time_s: float
    phase_index: int
    pattern: Pattern
    centre_ned_m: np.ndarray  # (3,)
    rel_pos_m: np.ndarray  # (n, 3) positions relative to the centre
    v_des_ned_mps: np.ndarray  # (n, 3) desired velocity over ground
    commands: AttitudeCommands

    @property
    def rho_m(self) -> np.ndarray:
        """(n,) pattern coordinate of Eq. 7 (computed on demand: not needed to fly)."""
        return pattern_rho(self.rel_pos_m, self.pattern)


class FormationGuidance:
    def __init__(self, config: StationConfig) -> None:
        self.config = config
        self.n = len(config.vehicles)
        self.report_pos = np.full((self.n, 3), np.nan)
        self.report_vel = np.zeros((self.n, 3))
        self.report_time = np.full(self.n, np.nan)
        self.prev_report_time = np.full(self.n, np.nan)  # the report before the latest (turn rate)
        self.prev_report_vel = np.zeros((self.n, 3))
        self._ready = False
        g = config.guidance
        self.law = g.law
        self.hold_s = 1.0 / config.guidance_rate_hz
        if self.law == "link":
            self.model = FollowModel.from_facts(config.facts)
            self.history = CommandHistory(self.n)
            trim = max(f.airspeed_trim_mps for f in config.facts)
            lo, hi = max(g.U_min_mps, self.model.U_min_mps), min(g.U_max_mps, self.model.U_max_mps)
            half = min(trim - lo, hi - trim)
            if not half > 0.0:  # the fleet file refuses this first (hil/fleet/build.py speed_band)
                raise ValueError(
                    f"the speed band is empty: {lo:g}..{hi:g} m/s around the cruise airspeed {trim:g} m/s"
                )
            self.U_band = (trim - half, trim + half)
            self.dU_max = self.model.decel_mps2 * self.hold_s
        if self.law == "track":
            self.tracker = ReferenceTracker(
                self.n,
                TrackParams(
                    k_along_per_s=g.track_k_along_per_s,
                    ki_along_per_s2=g.track_ki_along_per_s2,
                    k_cross_per_s=g.track_k_cross_per_s,
                    leash_m=g.track_leash_m,
                ),
            )
        self._centre0 = np.asarray(config.centre0_m, dtype=float)
        # centre position at each phase start, for the piecewise-linear path
        starts = [ph.start_s for ph in config.phases]
        self._starts = np.array(starts)
        self._vel = np.array([ph.pattern.centre_velocity_ned_mps for ph in config.phases])
        pos = [self._centre0.copy()]
        for k in range(1, len(starts)):
            pos.append(pos[-1] + self._vel[k - 1] * (starts[k] - starts[k - 1]))
        self._centre_at_start = np.array(pos)

    def centre_at(self, t_s: float, k: int | None = None) -> np.ndarray:
        """The formation centre at ``t_s`` (``k``: the phase index, if the caller knows it)."""
        if k is None:
            k = self.config.phase_index_at(t_s)
        return self._centre_at_start[k] + self._vel[k] * (t_s - self._starts[k])

    def centres_at(self, t_s) -> np.ndarray:
        """:meth:`centre_at` of every time in ``t_s``, as rows (len, 3): the same arithmetic
        element by element, so the same bits."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        k = phase_indices_at(self.config.phases, t)
        return self._centre_at_start[k] + self._vel[k] * (t - self._starts[k])[:, None]

    def report(self, i: int, time_s: float, pos_ned_m, vel_ned_mps) -> None:
        """Latest position fix of vehicle i (time of validity, NED position and velocity)."""
        if time_s != self.report_time[i]:
            self.prev_report_time[i] = self.report_time[i]
            self.prev_report_vel[i] = self.report_vel[i]
        self.report_time[i] = time_s
        self.report_pos[i] = pos_ned_m
        self.report_vel[i] = vel_ned_mps

    def report_all(self, time_s: float, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray) -> None:
        new = self.report_time != time_s
        self.prev_report_time[new] = self.report_time[new]
        self.prev_report_vel[new] = self.report_vel[new]
        self.report_time[:] = time_s
        self.report_pos[:] = pos_ned_m
        self.report_vel[:] = vel_ned_mps

    @property
    def ready(self) -> bool:
        """Every vehicle has reported at least once (sticky: reports never go away)."""
        if not self._ready:
            self._ready = bool(np.all(np.isfinite(self.report_time)))
        return self._ready

    def guidance(self, now_s: float) -> GuidanceStep:
        """Commands for every vehicle at ``now_s`` from the latest reports."""
        if not self.ready:
            missing = [self.config.vehicles[i].name for i in np.flatnonzero(~np.isfinite(self.report_time))]
            raise RuntimeError(f"no position report yet from {', '.join(missing)}")
        k = self.config.phase_index_at(now_s)
        pattern = self.config.phases[k].pattern
        age = (now_s - self.report_time)[:, None]
        pos_now = self.report_pos + self.report_vel * age
        centre = self.centre_at(now_s, k)
        rel = pos_now - centre
        if self.law == "link":
            return self._guidance_link(now_s, k, pattern, centre, rel)
        lead = self.config.guidance.lead_s
        if self.law == "track":
            v_des = self.tracker.desired_velocity(now_s, rel, pattern)
        elif lead > 0:
            # look-ahead: the field at where each vehicle will be, relative to the moving centre
            v_rel = self.report_vel - self._vel[k]
            v_des = velocity_field(rel + v_rel * lead, pattern)
        else:
            v_des = velocity_field(rel, pattern)
        course = np.arctan2(self.report_vel[:, 1], self.report_vel[:, 0])
        cmds = attitude_commands(v_des, course, self.config.guidance)
        return GuidanceStep(now_s, k, pattern, centre, rel, v_des, cmds)

    def _guidance_link(
        self, now_s: float, k: int, pattern: Pattern, centre: np.ndarray, rel: np.ndarray
    ) -> GuidanceStep:
        """The link law (module docstring): predict, evaluate over the hold, speed inside the envelope."""
        g = self.config.guidance
        t_effect = now_s + g.command_latency_s
        t_mid = t_effect + 0.5 * self.hold_s
        state = state_from_reports(
            self.report_time,
            self.report_pos,
            self.report_vel,
            self.prev_report_time,
            self.prev_report_vel,
            self.model,
        )
        at_effect = predict(self.model, self.report_time, *state, t_effect, self.history)
        at_mid = advance(self.model, at_effect, t_mid, self.history)
        k_mid = self.config.phase_index_at(t_mid)
        v_des = velocity_field(
            at_mid.pos_ned_m - self.centre_at(t_mid, k_mid), self.config.phases[k_mid].pattern
        )
        cmds = attitude_commands(v_des, at_effect.course_rad, g)
        U = np.clip(cmds.U_mps, *self.U_band)
        # the change from the speed the vehicle is being asked to hold now (its reference), not
        # from its measured speed: a measured speed swings with every climb and dive
        U_prev = self.history.U[-1] if self.history.t.size else np.clip(at_effect.speed_mps, *self.U_band)
        cmds.U_mps = np.clip(U, U_prev - self.dU_max, U_prev + self.dU_max)
        self.history.add(t_effect, cmds.U_mps, cmds.psi_rad)
        return GuidanceStep(now_s, k, pattern, centre, rel, v_des, cmds)
