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
separation from 0.027 m without it to 0.64 m (see README, "Choices the paper leaves open").

Who feeds it: the lockstep simulation (truth or emulated GPS fixes), and, in the real-time
ground station, GLOBAL_POSITION_INT messages. Nothing here touches a socket or a clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.config import StationConfig
from gcs.guidance import AttitudeCommands, attitude_commands
from gcs.potential import Pattern, pattern_rho, velocity_field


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
        self._ready = False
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

    def report(self, i: int, time_s: float, pos_ned_m, vel_ned_mps) -> None:
        """Latest position fix of vehicle i (time of validity, NED position and velocity)."""
        self.report_time[i] = time_s
        self.report_pos[i] = pos_ned_m
        self.report_vel[i] = vel_ned_mps

    def report_all(self, time_s: float, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray) -> None:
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
        lead = self.config.guidance.lead_s
        if lead > 0:
            # look-ahead: the field at where each vehicle will be, relative to the moving centre
            v_rel = self.report_vel - self._vel[k]
            v_des = velocity_field(rel + v_rel * lead, pattern)
        else:
            v_des = velocity_field(rel, pattern)
        course = np.arctan2(self.report_vel[:, 1], self.report_vel[:, 0])
        cmds = attitude_commands(v_des, course, self.config.guidance)
        return GuidanceStep(now_s, k, pattern, centre, rel, v_des, cmds)

