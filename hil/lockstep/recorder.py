"""The run's time series: one row per autopilot tick, preallocated, then derived columns.

Keys and shapes (T rows, n vehicles) are the contract that ``hil.plots`` and the summary read;
``timeseries.npz`` holds exactly these arrays:

    t_s (T,)                      names (n,)
    pos_ned_m, vel_ned_mps (T,n,3)  over ground, local NED
    pos_form_m (T,n,3)            relative to the moving formation centre
    airspeed_mps (T,n)            euler_rad, rates_rps (T,n,3)
    cmd_U_mps, cmd_phi_rad, cmd_theta_rad, cmd_psi_rad (T,n)   guidance from the station
    ref_U_mps, ref_phi_rad, ref_theta_rad, ref_psi_rad (T,n)   shaped references (theta total)
    surf_cmd, surf (T,n,4)        [de rad, dt N, da rad, dr rad] before / after saturation
    surf_limits (4,2)             rho_m, radius_error_m (T,n)    rho_d_m (T,)
    phase_index (T,)              phase_start_s (P,)             centre_ned_m (T,3)

Shape and offset (definitions in ``gcs/shape.py`` and ``hil/summary.py``), from the truth:

    centroid_ned_m (T,3)          mean of the vehicles' positions, local NED
    centroid_offset_m (T,)        |centroid - formation centre|, 3-D
    shape_error_m (T,n)           3-D distance from the target pattern about the centroid
    shape_in_plane_m (T,n)        its in-plane part: rho about the centroid - target_rho_m
    shape_out_of_plane_m (T,n)    its out-of-plane part: z' about the centroid (NED, + below)
    target_rho_m (T,)             the phase's target rho: the field's equilibrium about its
                                  own centroid (gcs.shape.shape_targets)

The error budget (``gcs.shape.error_budget``), from the GPS fixes and the truth:

    fix_pos_ned_m (T,n,3)         the latest fix of each vehicle at the tick (what the firmware
                                  and its reports carry; NaN before the first), local NED
    fix_time_s (T,)               that fix's time of validity
    gps_floor_m (T,n)             the shape error a perfect controller would leave (the fixes'
                                  own errors about their centroid), 3-D
    guidance_residual_m (T,n)     the shape error of the fixes themselves, 3-D
"""

from __future__ import annotations

import numpy as np

from firmware_model.vehicle import VehicleBatch
from gcs.config import phase_indices_at
from gcs.formation import FormationGuidance, GuidanceStep
from gcs.potential import pattern_rho
from gcs.shape import budget_series, shape_series, shape_targets


class Recorder:
    def __init__(self, config, fleet: VehicleBatch, station: FormationGuidance, rows: int) -> None:
        self.config, self.fleet, self.station = config, fleet, station
        n = fleet.n
        self.k = 0
        self.t = np.zeros(rows)
        z3 = lambda: np.full((rows, n, 3), np.nan)  # noqa: E731
        z1 = lambda: np.full((rows, n), np.nan)  # noqa: E731
        self.pos, self.vel, self.euler, self.rates = z3(), z3(), z3(), z3()
        self.airspeed = z1()
        self.cmd = np.full((rows, 4, n), np.nan)  # U, phi, theta, psi
        self.ref = np.full((rows, n, 4), np.nan)  # U, theta(pert), phi, psi (fleet.ref order)
        self.surf_cmd = np.full((rows, n, 4), np.nan)
        self.surf = np.full((rows, n, 4), np.nan)
        self.fix_pos = z3()
        self.fix_t = np.full(rows, np.nan)

    def record(self, t_s: float, step: GuidanceStep | None) -> None:
        k, f = self.k, self.fleet
        tr = f.truth
        self.t[k] = t_s
        self.pos[k] = tr.pos_ned_m
        self.vel[k] = tr.vel_ned_mps
        self.euler[k] = tr.euler_rad
        self.rates[k] = tr.body_rates_rps
        self.airspeed[k] = tr.airspeed_mps
        self.cmd[k, 0] = f.sp_U
        self.cmd[k, 1] = f.sp_phi
        self.cmd[k, 2] = f.sp_theta
        self.cmd[k, 3] = f.sp_psi
        self.ref[k] = f.ref
        self.surf_cmd[k] = f.surf_cmd
        self.surf[k] = f.surf
        fix = f.latest_fixes
        if fix is not None:
            self.fix_pos[k] = fix.pos_ned_m
            self.fix_t[k] = fix.time_s
        self.k = k + 1

    def finish(self) -> dict[str, np.ndarray]:
        k = self.k
        cfg, st = self.config, self.station
        t = self.t[:k]
        phase_idx = phase_indices_at(cfg.phases, t)
        centre = st.centres_at(t)
        pos = self.pos[:k]
        rel = pos - centre[:, None, :]
        n = pos.shape[1]
        rho = np.empty((k, n))
        rho_d = np.empty(k)
        for p_i, ph in enumerate(cfg.phases):
            sel = phase_idx == p_i
            if sel.any():
                rho[sel] = pattern_rho(rel[sel].reshape(-1, 3), ph.pattern).reshape(-1, n)
                rho_d[sel] = ph.pattern.rho_d
        targets = shape_targets([v.offset_m for v in st.config.vehicles], st.config.phases)
        shape = shape_series(cfg.phases, phase_idx, rel, targets)
        budget = self._budget(t, pos, phase_idx, targets)
        af = self.fleet.airframe
        limits = np.stack([af.surface_min, af.surface_max], axis=1)
        ref = self.ref[:k]
        return {
            "t_s": t,
            "names": np.array([v.name for v in cfg.vehicles]),
            "pos_ned_m": pos,
            "pos_form_m": rel,
            "vel_ned_mps": self.vel[:k],
            "airspeed_mps": self.airspeed[:k],
            "euler_rad": self.euler[:k],
            "rates_rps": self.rates[:k],
            "cmd_U_mps": self.cmd[:k, 0],
            "cmd_phi_rad": self.cmd[:k, 1],
            "cmd_theta_rad": self.cmd[:k, 2],
            "cmd_psi_rad": self.cmd[:k, 3],
            "ref_U_mps": ref[:, :, 0],
            "ref_theta_rad": ref[:, :, 1] + af.theta0_rad,
            "ref_phi_rad": ref[:, :, 2],
            "ref_psi_rad": ref[:, :, 3],
            "surf_cmd": self.surf_cmd[:k],
            "surf": self.surf[:k],
            "surf_limits": limits,
            "rho_m": rho,
            "rho_d_m": rho_d,
            "radius_error_m": rho - rho_d[:, None],
            "phase_index": phase_idx,
            "phase_start_s": np.array([ph.start_s for ph in cfg.phases]),
            "centre_ned_m": centre,
            "centroid_ned_m": centre + shape["centroid_rel_m"],
            "centroid_offset_m": shape["centroid_offset_m"],
            "shape_error_m": shape["shape_error_m"],
            "shape_in_plane_m": shape["shape_in_plane_m"],
            "shape_out_of_plane_m": shape["shape_out_of_plane_m"],
            "target_rho_m": shape["target_rho_m"],
            **budget,
        }

    def _budget(self, t, pos, phase_idx, targets) -> dict[str, np.ndarray]:
        """The fixes, and the error budget of each tick from its latest fix and the truth at
        that fix's time of validity (the nearest tick), both relative to the centre then."""
        k = self.k
        fix_pos, fix_t = self.fix_pos[:k], self.fix_t[:k]
        T, n = pos.shape[:2]
        have = np.isfinite(fix_t)
        j = np.clip(np.searchsorted(t, np.where(have, fix_t, 0.0) - 0.5 * self._tick_s(t)), 0, max(T - 1, 0))
        centre_v = self.station.centres_at(np.where(have, fix_t, 0.0)).reshape(T, 3)
        truth_rel = pos[j] - centre_v[:, None, :]
        nav_rel = np.where(have[:, None, None], fix_pos - centre_v[:, None, :], np.nan)
        budget = budget_series(self.config.phases, phase_idx, truth_rel, nav_rel, targets)
        return {"fix_pos_ned_m": fix_pos, "fix_time_s": fix_t, **budget}

    @staticmethod
    def _tick_s(t) -> float:
        return float(t[1] - t[0]) if t.size > 1 else 0.0
