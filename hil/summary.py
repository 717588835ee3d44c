"""What a run writes: ``summary.json``, ``timeseries.npz`` / ``.csv`` and the figures.

``summary.json`` keys:

- ``phases``: one object per schedule phase: ``rho_d``, ``mu``, ``T``, ``euler_deg``,
  ``start_s``, ``end_s``, ``max_abs_radius_error_m_at_end`` (over vehicles, last sample of the
  phase), ``max_distance_from_centre_m_at_end`` (3-D), and ``settle_s``: time from the phase
  start until every vehicle *stays* within ``settle_tol_m`` (1 m) of its target rho_d for the
  rest of the phase; null if some vehicle is outside at the phase's end.
- ``min_separation_m`` (smallest pairwise 3-D distance over the run) with when and which pair.
- ``peak_input``: per surface ``de``, ``dt``, ``da``, ``dr``: the most negative and most
  positive values the servo law commanded before saturation (``peak_cmd_min``, ``peak_cmd_max``),
  the largest ``|cmd|``, the applied peak, and the ``limit`` [min, max]. The servo runs in
  velocity form with the saturated input fed back (anti-windup), so a commanded value is the
  applied value of the previous tick plus this tick's increment.
- ``saturated_fraction``: share of loop ticks in which any vehicle's commanded surface lay
  outside its limits (``saturated_fraction_by_surface`` per surface).
- ``checks``: the paper scenario's acceptance figures, each with value, threshold and pass.
- ``sim_s``, ``wall_s`` (the event loop only), ``setup_s`` (building the fleet and designing
  the servo), ``realtime_factor`` = sim_s / wall_s.
- ``link`` (only when the run flew through MAVLink, ``[link] mode`` = "mavlink" | "radio"): link
  stats per radio, guidance rate achieved per vehicle, report age at use, frames per type
  (keys in ``hil/lockstep/mavlink_link.py``, ``MavlinkLink.finish``). Such a run also writes
  ``telemetry.tlog`` (pymavlink's tlog format, every frame the ground received and sent).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from firmware_model.airframe import SURFACES

SETTLE_TOL_M = 1.0
RING_TOL_M = 1.0  # issue 2: ring phases within 1.0 m of rho_d at the end of the phase
CLUSTER_TOL_M = 2.0  # cluster phase: every UAV within 2.0 m of the centre
MIN_SEPARATION_M = 0.5


def settle_time_s(t: np.ndarray, err: np.ndarray, start_s: float, tol_m: float = SETTLE_TOL_M) -> float | None:
    """Time from ``start_s`` until every vehicle *stays* within ``tol_m`` of its target.

    ``t`` (k,) and ``err`` (k, n) are one phase's samples; None if some vehicle is outside at
    the last sample.
    """
    outside = np.any(np.abs(err) > tol_m, axis=1)
    if outside[-1]:
        return None
    if not outside.any():
        return 0.0
    return float(t[np.flatnonzero(outside)[-1] + 1] - start_s)


def quantiles_s(x) -> dict:
    """count, p50, p95, max and mean of the finite values of ``x`` (seconds)."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return {"count": 0}
    p50, p95 = np.percentile(a, [50, 95])
    return {"count": int(a.size), "p50_s": float(p50), "p95_s": float(p95), "max_s": float(a.max()), "mean_s": float(a.mean())}


def _min_separation(pos: np.ndarray, t: np.ndarray) -> dict:
    n = pos.shape[1]
    if n < 2:
        return {"min_separation_m": None}
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(pos[:, i, :] - pos[:, j, :], axis=2)  # (T, pairs)
    k, p = np.unravel_index(np.argmin(d), d.shape)
    return {"min_separation_m": float(d[k, p]), "min_separation_at_s": float(t[k]), "min_separation_pair": [int(i[p]), int(j[p])]}


def summarise(config, ts: dict, fleet=None) -> dict:
    t = ts["t_s"]
    err = ts["radius_error_m"]
    rel = ts["pos_form_m"]
    names = [str(x) for x in ts["names"]]
    phases = []
    for k, ph in enumerate(config.phases):
        start = ph.start_s
        final = k + 1 == len(config.phases)
        end = float(t[-1]) if final else config.phases[k + 1].start_s
        # samples of this phase: [start, end) -- the sample at a change belongs to the next phase
        sel = np.flatnonzero((t >= start - 1e-9) & ((t <= end + 1e-9) if final else (t < end - 1e-9)))
        last = sel[-1]
        settle = settle_time_s(t[sel], err[sel], start)
        p = ph.pattern
        phases.append(
            {
                "index": k,
                "rho_d": p.rho_d,
                "mu": p.mu,
                "T": list(p.T),
                "euler_deg": list(p.euler_deg),
                "start_s": float(start),
                "end_s": float(end),
                "max_abs_radius_error_m_at_end": float(np.max(np.abs(err[last]))),
                "radius_error_m_at_end": {nm: float(err[last, i]) for i, nm in enumerate(names)},
                "max_distance_from_centre_m_at_end": float(np.max(np.linalg.norm(rel[last], axis=1))),
                "settle_s": settle,
            }
        )

    surf_cmd = ts["surf_cmd"][1:]
    surf = ts["surf"][1:]
    lim = ts["surf_limits"]
    peak = {}
    sat_any = np.zeros(surf_cmd.shape[0], dtype=bool)
    sat_by = {}
    for s_i, name in enumerate(SURFACES):
        c = surf_cmd[:, :, s_i]
        lo, hi = float(lim[s_i, 0]), float(lim[s_i, 1])
        sat = np.any((c < lo - 1e-12) | (c > hi + 1e-12), axis=1)
        sat_any |= sat
        sat_by[name] = float(np.mean(sat))
        peak[name] = {
            "peak_cmd_min": float(np.min(c)),
            "peak_cmd_max": float(np.max(c)),
            "peak_abs_cmd": float(np.max(np.abs(c))),
            "peak_abs_applied": float(np.max(np.abs(surf[:, :, s_i]))),
            "limit": [lo, hi],
        }
    out = {
        "fleet": config.name,
        "source": config.source,
        "vehicles": names,
        "phases": phases,
        **_min_separation(ts["pos_ned_m"], t),
        "peak_input": peak,
        "saturated_fraction": float(np.mean(sat_any)),
        "saturated_fraction_by_surface": sat_by,
    }
    out["checks"] = _checks(out)
    return out


def _checks(summary: dict) -> list[dict]:
    checks = []
    for ph in summary["phases"]:
        if ph["rho_d"] > 0:
            checks.append(
                {
                    "name": f"phase {ph['index']} ring rho_d={ph['rho_d']:g}: every UAV within {RING_TOL_M} m of rho_d at phase end",
                    "value": ph["max_abs_radius_error_m_at_end"],
                    "threshold": RING_TOL_M,
                    "pass": ph["max_abs_radius_error_m_at_end"] <= RING_TOL_M,
                }
            )
        else:
            checks.append(
                {
                    "name": f"phase {ph['index']} cluster: every UAV within {CLUSTER_TOL_M} m of the centre at phase end",
                    "value": ph["max_distance_from_centre_m_at_end"],
                    "threshold": CLUSTER_TOL_M,
                    "pass": ph["max_distance_from_centre_m_at_end"] <= CLUSTER_TOL_M,
                }
            )
    if summary.get("min_separation_m") is not None:
        checks.append(
            {
                "name": f"min separation > {MIN_SEPARATION_M} m",
                "value": summary["min_separation_m"],
                "threshold": MIN_SEPARATION_M,
                "pass": summary["min_separation_m"] > MIN_SEPARATION_M,
            }
        )
    checks.append(
        {
            "name": "inputs within limits (saturated_fraction = 0)",
            "value": summary["saturated_fraction"],
            "threshold": 0.0,
            "pass": summary["saturated_fraction"] == 0.0,
        }
    )
    return checks


CSV_SCALARS = ("airspeed_mps", "cmd_U_mps", "cmd_phi_rad", "cmd_theta_rad", "cmd_psi_rad", "ref_U_mps",
               "ref_phi_rad", "ref_theta_rad", "ref_psi_rad", "rho_m", "radius_error_m")


def write_timeseries_csv(ts: dict, path: Path) -> None:
    """Long format: one row per (time, vehicle)."""
    names = [str(x) for x in ts["names"]]
    header = ["t_s", "vehicle", "phase_index", "rho_d_m", "north_m", "east_m", "down_m", "x_form_m", "y_form_m", "z_form_m",
              "vn_mps", "ve_mps", "vd_mps", "phi_rad", "theta_rad", "psi_rad", "p_rps", "q_rps", "r_rps"]
    header += list(CSV_SCALARS)
    header += [f"{s}_cmd" for s in SURFACES] + [f"{s}_applied" for s in SURFACES]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        T = ts["t_s"].shape[0]
        for k in range(T):
            for i, nm in enumerate(names):
                row = [f"{ts['t_s'][k]:.4f}", nm, int(ts["phase_index"][k]), f"{ts['rho_d_m'][k]:g}"]
                row += [f"{v:.4f}" for v in ts["pos_ned_m"][k, i]]
                row += [f"{v:.4f}" for v in ts["pos_form_m"][k, i]]
                row += [f"{v:.4f}" for v in ts["vel_ned_mps"][k, i]]
                row += [f"{v:.6f}" for v in ts["euler_rad"][k, i]]
                row += [f"{v:.6f}" for v in ts["rates_rps"][k, i]]
                row += [f"{ts[key][k, i]:.6f}" for key in CSV_SCALARS]
                row += [f"{v:.6f}" for v in ts["surf_cmd"][k, i]]
                row += [f"{v:.6f}" for v in ts["surf"][k, i]]
                w.writerow(row)


def write_outputs(result, out_dir: str | Path, figures: bool = True) -> list[Path]:
    """Write summary.json, timeseries.npz, timeseries.csv and (optionally) the figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    np.savez_compressed(out / "timeseries.npz", **result.timeseries)
    written.append(out / "timeseries.npz")
    write_timeseries_csv(result.timeseries, out / "timeseries.csv")
    written.append(out / "timeseries.csv")
    if figures:
        from hil.plots import plot_run

        written += [Path(p) for p in (plot_run(result.timeseries, out) or [])]
    for name, data in getattr(result, "files", {}).items():  # the link's: telemetry.tlog
        (out / name).write_bytes(data)
        written.append(out / name)
    (out / "summary.json").write_text(json.dumps(result.summary, indent=2) + "\n")
    written.append(out / "summary.json")
    return written
