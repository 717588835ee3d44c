"""What a run writes: ``summary.json``, ``timeseries.npz`` / ``.csv`` and the figures.

``summary.json`` has ONE schema for the lockstep run and the real-time station
(:func:`summarise` and :func:`summarise_station_view`); ``tests/e2e/test_lockstep_vs_realtime.py``
flies one fleet both ways and compares them. Keys:

- ``fleet``, ``source``, ``seed``, ``vehicles``; ``runner`` ("lockstep" | "realtime");
  ``position_view``: what the figures are computed from: "truth" (lockstep: every loop tick)
  or "station" (real time: the vehicles' reports dead-reckoned to each guidance update).
- ``phases``: one object per schedule phase (:func:`phase_table`): ``index``, ``rho_d``,
  ``mu``, ``T``, ``euler_deg``, ``start_s``, ``end_s``, ``complete`` (the run reached the
  phase's end), ``last_sample_s``, ``max_abs_radius_error_m_at_end`` (over vehicles, last
  sample of the phase), ``radius_error_m_at_end`` per vehicle,
  ``max_distance_from_centre_m_at_end`` (3-D), and ``settle_s``: time from the phase start
  until every vehicle *stays* within ``settle_tol_m`` (1 m) of its target rho_d for the rest of
  the phase; null if some vehicle is outside at the phase's end.
  Shape and offset (definitions below): ``target_rho_m``, ``shape_error_m_at_end``
  = ``{"median", "max", "per_vehicle", "in_plane", "out_of_plane"}`` (median and max over
  vehicles of the 3-D shape error at the phase's last sample, ``per_vehicle`` its value, >= 0;
  ``in_plane`` and ``out_of_plane`` the same three keys of its two components, ``per_vehicle``
  signed), the error budget ``gps_floor_m_at_end`` and ``guidance_residual_m_at_end`` (the
  same three keys, 3-D; null where the run has no GPS fixes beside the truth: real time),
  ``shape_settle_s`` (as ``settle_s``, on the
  shape error with the same tolerance), ``centroid_offset_m_at_end``, ``max_centroid_offset_m``
  (over the phase's samples) and ``median_abs_radius_error_m_at_end`` (to set beside the shape
  error's median).
- ``min_separation_m`` (smallest pairwise 3-D distance over the run, of the positions the
  summary has: truth in lockstep, the station's view in real time) with when and which pair.
- ``true_min_separation_m`` (with ``true_min_separation_at_s``, ``true_min_separation_pair``):
  the same of the TRUE positions. Lockstep: the truth, so equal to ``min_separation_m``. Real
  time: null, until truth from the vehicles is available to the station's summary.
- ``peak_input``: per surface ``de``, ``dt``, ``da``, ``dr``: the most negative and most
  positive values the servo law commanded before saturation (``peak_cmd_min``, ``peak_cmd_max``),
  the largest ``|cmd|``, the applied peak, and the ``limit`` [min, max]. The servo runs in
  velocity form with the saturated input fed back (anti-windup), so a commanded value is the
  applied value of the previous tick plus this tick's increment. Empty in real time (the
  station does not see the surfaces).
- ``saturated_fraction``: share of loop ticks in which any vehicle's commanded surface lay
  outside its limits (``saturated_fraction_by_surface`` per surface); null in real time.
- ``checks``: the paper scenario's acceptance figures, each with value, threshold and pass.
- ``sim_s``, ``wall_s`` (the event loop only), ``setup_s`` (lockstep: building the vehicles and
  designing the servo), ``realtime_factor`` = sim_s / wall_s.
- ``link``: when the run flew through MAVLink (lockstep ``[link] mode`` = "mavlink" | "radio",
  and every real-time run): guidance rate achieved, report age at use (``all`` and per
  vehicle), frames per type (``rx``, ``tx``), the ground endpoint's summary (``ground``); the
  lockstep adds per-radio stats and each vehicle endpoint's counters
  (``hil/lockstep/mavlink_link.py``, ``MavlinkLink.finish``), the real-time station its
  lateness, jitter and ports (``gcs.realtime_station.RealtimeStation.record``). Such a run also
  writes ``telemetry.tlog`` (pymavlink's tlog format, every frame the ground received and sent).
- Real time only: ``speedup``, ``station_s``, ``formation_epoch_s``.

Shape and offset (``gcs/shape.py`` computes them, for both runners, from the positions each
has). Positions ``r_i`` are relative to the virtual (formation) centre, n vehicles:

- **centroid** ``c(t) = mean_i r_i(t)`` (over ground: ``centroid_ned_m`` = centre + c);
- **centroid offset** ``|c(t)|``: the centroid against the virtual centre, 3-D, per sample;
- **shape error** of vehicle i: its 3-D distance from the nearest point of the phase's
  pattern laid about the CENTROID. In plane: ``rho_i`` of Eq. 7 with the phase's own pattern
  (its mu, T and Euler angles: ``gcs.potential.pattern_rho``) evaluated on ``r_i - c``, minus
  the phase's **target rho**; out of plane: ``z'`` of ``r_i - c`` in the pattern plane's frame
  (altitude about the fleet's mean for the paper's flat patterns); the shape error is the
  hypot of the two. The target is the field's own equilibrium for
  that phase: the fleet's start offsets relaxed through the schedule with
  ``gcs.preflight.equilibrium`` (as ``gcs.preflight.forecast`` does, continued until the field's
  residual speed is below 1e-5 m/s), then the median rho of the equilibrium about its own
  centroid (``gcs.shape.shape_targets``, once per run and pattern). For a ring it is rho_d plus
  the repulsion's push (paper 5 m ring: 5.012 m); for a cluster the equilibrium's circumradius,
  the repulsion spacing (paper: 0.601 m). A fleet on the field's equilibrium has shape error 0;
  a common translation of the fleet changes the centroid offset, not the shape error. Vehicles
  on the right ring but unevenly spaced do show a shape error: their centroid is off the ring's
  centre (the spacing is set by the repulsion alone, weak at ring distances);
- **GPS floor** and **guidance residual** (lockstep, ``gcs.shape.error_budget``): the shape
  error a perfect controller would leave with the run's own GPS errors (each vehicle's fix
  minus its truth at the fix's time of validity; the fleet-common part cancels), and the shape
  error of the fixes themselves. A floor near the total says the sensors limit the formation;
  a residual near it, guidance;
- **true minimum separation**: the smallest pairwise 3-D distance of the TRUE positions.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from firmware_model.world.airframe import SURFACES
from gcs.config import phase_indices_at
from gcs.shape import shape_series, shape_targets

SETTLE_TOL_M = 1.0
RING_TOL_M = 1.0  # the paper scenario's check: ring phases within 1.0 m of rho_d at the phase end
CLUSTER_TOL_M = 2.0  # cluster phase: every UAV within 2.0 m of the centre
MIN_SEPARATION_M = 0.5


def settle_time_s(
    t: np.ndarray, err: np.ndarray, start_s: float, tol_m: float = SETTLE_TOL_M
) -> float | None:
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


def jsonable(x):
    """Plain JSON types, for ``summary.json``: numpy scalars and arrays, tuples, and
    non-finite floats as null (JSON has no inf or nan)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    return x


def _at_end(row: np.ndarray, names: list[str]) -> dict:
    """``{"median", "max", "per_vehicle"}`` of one sample's per-vehicle figures: median and max
    of their magnitudes, ``per_vehicle`` as they are (signed components stay signed)."""
    row = np.asarray(row, dtype=float)
    return {
        "median": float(np.median(np.abs(row))),
        "max": float(np.max(np.abs(row))),
        "per_vehicle": {nm: float(row[i]) for i, nm in enumerate(names)},
    }


def shape_at_end(shape: dict, last: int, names: list[str]) -> dict:
    """``shape_error_m_at_end`` of the sample ``last``: the 3-D error's median, max and
    per-vehicle values, and beside them its ``in_plane`` and ``out_of_plane`` components."""
    out = _at_end(shape["shape_error_m"][last], names)
    out["in_plane"] = _at_end(shape["shape_in_plane_m"][last], names)
    out["out_of_plane"] = _at_end(shape["shape_out_of_plane_m"][last], names)
    return out


def budget_at_end(shape: dict, last: int, names: list[str]) -> dict:
    """``gps_floor_m_at_end`` and ``guidance_residual_m_at_end`` of the sample ``last`` (null
    each when the run has no fixes to split the error with)."""
    out = {}
    for key in ("gps_floor_m", "guidance_residual_m"):
        row = shape.get(key)
        ok = row is not None and np.all(np.isfinite(row[last]))
        out[f"{key}_at_end"] = _at_end(row[last], names) if ok else None
    return out


def _min_separation(pos: np.ndarray | None, t: np.ndarray, key: str = "min_separation") -> dict:
    """``{key}_m``, ``{key}_at_s``, ``{key}_pair`` of positions (T, n, 3); null without positions."""
    none = {f"{key}_m": None, f"{key}_at_s": None, f"{key}_pair": None}
    if pos is None or pos.shape[0] == 0 or pos.shape[1] < 2:
        return none
    n = pos.shape[1]
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(pos[:, i, :] - pos[:, j, :], axis=2)  # (T, pairs)
    k, p = np.unravel_index(np.argmin(d), d.shape)
    return {f"{key}_m": float(d[k, p]), f"{key}_at_s": float(t[k]), f"{key}_pair": [int(i[p]), int(j[p])]}


def phase_table(
    phases,
    t: np.ndarray,
    err: np.ndarray,
    rel: np.ndarray,
    names: list[str],
    end_s: float,
    complete_tol_s: float = 0.0,
    shape: dict | None = None,
) -> list[dict]:
    """One row per schedule phase seen, the same in lockstep and real time.

    Samples of a phase are those in [start, next start) (the sample at a change belongs to the
    next phase); the last phase's run to ``end_s`` inclusive. ``err`` (T, n) is rho - rho_d,
    ``rel`` (T, n, 3) the positions relative to the formation centre, ``shape`` the run's
    ``shape_error_m``, ``shape_in_plane_m``, ``shape_out_of_plane_m`` (T, n),
    ``centroid_offset_m`` (T,) and ``target_rho_m`` (T,) (``gcs.shape.shape_series``; None: no
    shape keys), with ``gps_floor_m`` and ``guidance_residual_m`` (T, n) if the run has them
    (``gcs.shape.budget_series``; else those keys are null). A phase is ``complete`` when its last
    sample is within ``complete_tol_s`` of its end (a real-time run may stop early). Phases with
    no sample are left out.
    """
    rows = []
    for k, ph in enumerate(phases):
        start = ph.start_s
        final = k + 1 == len(phases)
        end = float(end_s) if final else phases[k + 1].start_s
        sel = np.flatnonzero((t >= start - 1e-9) & ((t <= end + 1e-9) if final else (t < end - 1e-9)))
        if sel.size == 0:
            continue
        last = sel[-1]
        rows.append(
            _phase_row(
                k,
                ph,
                end,
                t[last],
                err[last],
                rel[last],
                names,
                complete_tol_s,
                settle_time_s(t[sel], err[sel], start),
            )
        )
        if shape is not None:
            co = shape["centroid_offset_m"]
            rows[-1].update(
                _shape_keys(
                    shape["target_rho_m"][last],
                    shape,
                    last,
                    names,
                    settle_time_s(t[sel], shape["shape_error_m"][sel], start),
                    co[last],
                    np.max(co[sel]),
                    err[last],
                )
            )
    return rows


def _phase_row(k, ph, end_s, t_last, err_last, rel_last, names, complete_tol_s, settle_s) -> dict:
    """A phase row's keys without the shape keys, from its last sample (``err_last`` (n,),
    ``rel_last`` (n, 3)): :func:`phase_table`'s and :meth:`StationView.phase_rows`' alike."""
    p = ph.pattern
    return {
        "index": k,
        "rho_d": p.rho_d,
        "mu": p.mu,
        "T": list(p.T),
        "euler_deg": list(p.euler_deg),
        "start_s": float(ph.start_s),
        "end_s": float(end_s),
        "complete": bool(t_last >= end_s - complete_tol_s - 1e-9),
        "last_sample_s": float(t_last),
        "max_abs_radius_error_m_at_end": float(np.max(np.abs(err_last))),
        "radius_error_m_at_end": {nm: float(err_last[i]) for i, nm in enumerate(names)},
        "max_distance_from_centre_m_at_end": float(np.max(np.linalg.norm(rel_last, axis=1))),
        "settle_s": settle_s,
    }


def _shape_keys(target_rho_m, shape, i, names, shape_settle_s, co_last, co_max, err_last) -> dict:
    """A phase row's shape keys: ``shape``'s series at row ``i`` (``gcs.shape.shape_series``)."""
    return {
        "target_rho_m": float(target_rho_m),
        "shape_error_m_at_end": shape_at_end(shape, i, names),
        **budget_at_end(shape, i, names),
        "shape_settle_s": shape_settle_s,
        "centroid_offset_m_at_end": float(co_last),
        "max_centroid_offset_m": float(co_max),
        "median_abs_radius_error_m_at_end": float(np.median(np.abs(err_last))),
    }


_SHAPE_ROW_KEYS = ("shape_error_m", "shape_in_plane_m", "shape_out_of_plane_m")


class StationView:
    """The station-view summary figures, computed as the rows go by (bounded memory).

    Fed blocks of a real-time run's guidance updates (``gcs.update_record.Block``: the record
    hands its older rows here before it drops them, and the rows it still holds at the end),
    it keeps per phase only what :func:`phase_table` reads (the last sample, the settle
    bookkeeping, the largest centroid offset) and the smallest pairwise separation so far, so
    :meth:`phase_rows` and :meth:`min_separation` equal :func:`phase_table` and
    :func:`_min_separation` over every row at once (``tests/hil/test_station_view.py``).
    Rows outside the schedule's span are left out, as :func:`summarise_station_view` does.
    """

    def __init__(self, config, targets) -> None:
        self.config = config
        self.targets = tuple(targets)
        self.duration_s = float(config.duration_s)
        self.rows_in = 0  # rows fed, in the span or not
        self._phase: dict[int, dict] = {}
        self._sep: tuple | None = None  # (distance, time, pair)

    def feed_block(self, block) -> None:
        self.feed(block.t_form_s, block.radius_error_m, block.rel_pos_m)

    def feed(self, t, err, rel) -> None:
        """Rows (k,), (k, n), (k, n, 3), oldest first, after every row fed before."""
        t, err, rel = np.asarray(t, dtype=float), np.asarray(err, dtype=float), np.asarray(rel, dtype=float)
        self.rows_in += int(t.size)
        keep = (t >= -1e-9) & (t <= self.duration_s + 1e-9)
        t, err, rel = t[keep], err[keep], rel[keep]
        if t.size == 0:
            return
        cfg = self.config
        phase_idx = phase_indices_at(cfg.phases, t)
        shape = shape_series(cfg.phases, phase_idx, rel, self.targets)
        sep = _min_separation(rel, t)
        if sep["min_separation_m"] is not None and (
            self._sep is None or sep["min_separation_m"] < self._sep[0]
        ):
            self._sep = (sep["min_separation_m"], sep["min_separation_at_s"], sep["min_separation_pair"])
        se, co = shape["shape_error_m"], shape["centroid_offset_m"]
        phases = cfg.phases
        for k, ph in enumerate(phases):
            start = ph.start_s
            final = k + 1 == len(phases)
            end = self.duration_s if final else phases[k + 1].start_s
            sel = np.flatnonzero((t >= start - 1e-9) & ((t <= end + 1e-9) if final else (t < end - 1e-9)))
            if sel.size == 0:
                continue
            st = self._phase.setdefault(
                k, {"end": end, "radius": _Settle(), "shape": _Settle(), "max_co": -math.inf}
            )
            st["radius"].feed(t[sel], err[sel])
            st["shape"].feed(t[sel], se[sel])
            st["max_co"] = max(st["max_co"], float(np.max(co[sel])))
            last = sel[-1]
            st["last"] = (
                t[last],
                err[last].copy(),
                rel[last].copy(),
                {key: shape[key][last : last + 1].copy() for key in _SHAPE_ROW_KEYS},
                co[last],
                shape["target_rho_m"][last],
            )

    def min_separation(self) -> dict:
        if self._sep is None:
            return _min_separation(None, np.zeros(0))
        d, at, pair = self._sep
        return {"min_separation_m": d, "min_separation_at_s": at, "min_separation_pair": pair}

    def phase_rows(self, names: list[str], complete_tol_s: float = 0.0) -> list[dict]:
        """:func:`phase_table`'s rows (with the shape keys) of every row fed."""
        rows = []
        for k, ph in enumerate(self.config.phases):
            st = self._phase.get(k)
            if st is None:
                continue
            t_last, err, rel, sh, co, target = st["last"]
            start = ph.start_s
            row = _phase_row(
                k, ph, st["end"], t_last, err, rel, names, complete_tol_s, st["radius"].settle_s(start)
            )
            row.update(_shape_keys(target, sh, 0, names, st["shape"].settle_s(start), co, st["max_co"], err))
            rows.append(row)
        return rows


class _Settle:
    """:func:`settle_time_s` of a phase's samples fed in blocks: whether any sample and the
    latest one were outside the tolerance, and the time of the first sample after the last
    outside one."""

    def __init__(self, tol_m: float = SETTLE_TOL_M) -> None:
        self.tol_m = tol_m
        self.any_outside = False
        self.last_outside = False
        self.after_t: float | None = None

    def feed(self, t: np.ndarray, err: np.ndarray) -> None:
        outside = np.any(np.abs(err) > self.tol_m, axis=1)
        if outside.any():
            self.any_outside = True
            j = int(np.flatnonzero(outside)[-1])
            self.after_t = float(t[j + 1]) if j + 1 < t.size else None
        elif self.last_outside:
            self.after_t = float(t[0])
        self.last_outside = bool(outside[-1])

    def settle_s(self, start_s: float) -> float | None:
        if self.last_outside:
            return None
        if not self.any_outside:
            return 0.0
        return float(self.after_t - start_s)


def summarise(config, ts: dict, fleet=None) -> dict:
    """``summary.json`` of a lockstep run, from its time series (truth at every loop tick)."""
    t = ts["t_s"]
    names = [str(x) for x in ts["names"]]
    tick_s = float(t[1] - t[0]) if t.size > 1 else 0.0  # the sample before a change ends its phase
    shape = {k: ts[k] for k in (*_SHAPE_ROW_KEYS, "centroid_offset_m", "target_rho_m")}
    shape.update({k: ts[k] for k in ("gps_floor_m", "guidance_residual_m") if k in ts})
    phases = phase_table(
        config.phases,
        t,
        ts["radius_error_m"],
        ts["pos_form_m"],
        names,
        float(t[-1]),
        complete_tol_s=tick_s,
        shape=shape,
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
        "runner": "lockstep",
        "position_view": "truth",
        "seed": config.seed,
        "vehicles": names,
        "phases": phases,
        **_min_separation(ts["pos_ned_m"], t),
        **_min_separation(
            ts["pos_ned_m"], t, "true_min_separation"
        ),  # the lockstep's positions are the truth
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
    # the truth where it is known (lockstep; real time with emulated vehicles), else the reports
    sep = summary.get("true_min_separation_m")
    if sep is None:
        sep = summary.get("min_separation_m")
    if sep is not None:
        checks.append(
            {
                "name": f"min separation > {MIN_SEPARATION_M} m",
                "value": sep,
                "threshold": MIN_SEPARATION_M,
                "pass": sep > MIN_SEPARATION_M,
            }
        )
    if summary.get("saturated_fraction") is not None:  # the station alone cannot see the surfaces
        checks.append(
            {
                "name": "inputs within limits (saturated_fraction = 0)",
                "value": summary["saturated_fraction"],
                "threshold": 0.0,
                "pass": summary["saturated_fraction"] == 0.0,
            }
        )
    return checks


def flight_failures(config, summary: dict, unheard: list[str]) -> list[dict]:
    """What a real-time run did not fly of what its checks check, as failed checks (one each).

    The scenario's checks (:func:`_checks`) are made only of the phases the run has samples of,
    so a run that flew nothing would pass them all. This says what is missing: each vehicle in
    ``unheard`` (never a position report), no guidance update at all, and each schedule phase
    that the run's formation time should have reached (its start at least two guidance periods
    before the run's end, and before the fleet's duration) but that has no sample."""
    out = [
        {"name": f"vehicle {nm} heard (a position report)", "value": 0.0, "threshold": 1.0, "pass": False}
        for nm in unheard
    ]
    updates = int(summary.get("link", {}).get("guidance_updates", 0) or 0)
    if updates == 0:
        out.append({"name": "guidance updates > 0", "value": 0.0, "threshold": 1.0, "pass": False})
    epoch = summary.get("formation_epoch_s")
    flown_s = 0.0 if epoch is None else float(summary.get("station_s", 0.0)) - float(epoch)
    end_s = min(flown_s, float(config.duration_s))
    margin_s = 2.0 / config.guidance_rate_hz
    seen = {ph["index"] for ph in summary.get("phases", [])}
    for k, ph in enumerate(config.phases):
        if k not in seen and ph.start_s + margin_s <= end_s:
            out.append(
                {
                    "name": f"phase {k} (rho_d={ph.pattern.rho_d:g}, from {ph.start_s:g} s) reached",
                    "value": 0.0,
                    "threshold": 1.0,
                    "pass": False,
                }
            )
    return out


def summarise_station_view(
    config, record, truth: dict | None = None, view: StationView | None = None
) -> dict:
    """``summary.json`` of a real-time run, in the lockstep run's schema.

    ``record`` is what the real-time station saw (``gcs.realtime_station.StationRecord``): one
    row per guidance update, positions from the vehicles' reports dead-reckoned to the update
    (``position_view`` "station"). The surfaces are the vehicles' own business, so the input
    figures are empty and ``saturated_fraction`` is null; the saturation check is left out.
    ``truth``: the bench's truth monitor (``hil.bench.truth_monitor.SeparationMonitor.summary``),
    whose true minimum separation the separation check then uses, as lockstep's does.
    """
    names = [v.name for v in config.vehicles]
    period = 1.0 / config.guidance_rate_hz
    # the schedule's span only (StationView): before it the vehicles are not yet all reporting,
    # after it they may stop and their last reports are dead-reckoned into nonsense. The shape
    # figures come from the station's own positions and the targets it flew with. The rows the
    # record handed on before (``record.rows_flushed``) are already in ``view``.
    if view is None:
        targets = record.target_rho_m or shape_targets([v.offset_m for v in config.vehicles], config.phases)
        view = StationView(config, targets)
    view.feed(record.t_s, record.radius_error_m, record.pos_form_m)
    phases = view.phase_rows(names, complete_tol_s=2 * period)
    sep = view.min_separation()
    # the station sees only its reports; the truth comes from the emulators' side channel
    true_sep = _min_separation(None, record.t_s, "true_min_separation")
    if truth is not None:
        true_sep = {
            k: truth[k]
            for k in ("true_min_separation_m", "true_min_separation_at_s", "true_min_separation_pair")
        }
    out = {
        "fleet": config.name,
        "source": config.source,
        "runner": "realtime",
        "position_view": "station",
        "seed": config.seed,
        "vehicles": names,
        "phases": phases,
        **sep,
        **true_sep,
        "peak_input": {},
        "saturated_fraction": None,
        "saturated_fraction_by_surface": {},
    }
    out["checks"] = _checks(out)
    sim_s = float(record.station_run_s)
    out.update(
        {
            "sim_s": sim_s,
            "wall_s": sim_s / record.speedup,
            "realtime_factor": record.speedup,
            "speedup": record.speedup,
            "station_s": sim_s,
            "formation_epoch_s": record.formation_epoch_s,
            "link": record.link,
        }
    )
    if truth is not None:
        out["truth"] = truth
    missing = int(getattr(record, "rows_flushed", 0)) + int(record.t_s.size) - view.rows_in
    if missing > 0:  # a record that dropped rows no view was given: say the figures lack them
        out["rows_missing_from_summary"] = missing
    return jsonable(out)


def formation_line(onboard: dict) -> str:
    """Onboard guidance: the formation's changes, who holds them, and who has not acknowledged."""
    f = onboard["formation"]
    missing = f["unacknowledged"]
    who = (
        "every vehicle holds every change"
        if not missing
        else "NOT acknowledged: " + ", ".join(f"{name} change {k}" for name, k in missing)
    )
    # the vehicles' own counters (none from vehicles the bench did not start)
    dropouts = ", ".join(f"{n} {v['neighbour_dropouts']}" for n, v in onboard.get("vehicles", {}).items())
    return (
        f"onboard guidance: {f['changes']} formation changes, {who}; {f['late']} late; "
        f"neighbour dropouts {dropouts}; separation alarms {f['separation_alarms']}"
    )


def write_summary(summary: dict, out_dir: str | Path) -> Path:
    """Write ``summary.json`` atomically (a temporary file renamed over it): a reader never
    sees half a file, whatever stops the process."""
    out = Path(out_dir)
    path = out / "summary.json"
    tmp = out / ".summary.json.tmp"
    tmp.write_text(json.dumps(jsonable(summary), indent=2) + "\n")
    os.replace(tmp, path)
    return path


CSV_SCALARS = (
    "airspeed_mps",
    "cmd_U_mps",
    "cmd_phi_rad",
    "cmd_theta_rad",
    "cmd_psi_rad",
    "ref_U_mps",
    "ref_phi_rad",
    "ref_theta_rad",
    "ref_psi_rad",
    "rho_m",
    "radius_error_m",
    "shape_error_m",
    "shape_in_plane_m",
    "shape_out_of_plane_m",
)


def write_timeseries_csv(ts: dict, path: Path) -> None:
    """Long format: one row per (time, vehicle)."""
    names = [str(x) for x in ts["names"]]
    header = [
        "t_s",
        "vehicle",
        "phase_index",
        "rho_d_m",
        "north_m",
        "east_m",
        "down_m",
        "x_form_m",
        "y_form_m",
        "z_form_m",
        "vn_mps",
        "ve_mps",
        "vd_mps",
        "phi_rad",
        "theta_rad",
        "psi_rad",
        "p_rps",
        "q_rps",
        "r_rps",
    ]
    header += list(CSV_SCALARS)
    header += ["target_rho_m", "centroid_offset_m", "centroid_north_m", "centroid_east_m", "centroid_down_m"]
    header += [f"{s}_cmd" for s in SURFACES] + [f"{s}_applied" for s in SURFACES]
    # the numbers of every row as one (T * n, m) float block, formatted with one % template per
    # row: the same text as formatting each value with its f-string format, several times faster
    T, n = ts["t_s"].shape[0], len(names)

    def each_vehicle(a):  # (T, n, c)
        return np.asarray(a, dtype=float).reshape(T, n, -1)

    def each_sample(a):  # (T, c), the same in every vehicle's row
        a = np.asarray(a, dtype=float).reshape(T, 1, -1)
        return np.broadcast_to(a, (T, n, a.shape[2]))

    blocks = [
        ("%.4f", each_vehicle(ts["pos_ned_m"])),
        ("%.4f", each_vehicle(ts["pos_form_m"])),
        ("%.4f", each_vehicle(ts["vel_ned_mps"])),
        ("%.6f", each_vehicle(ts["euler_rad"])),
        ("%.6f", each_vehicle(ts["rates_rps"])),
        *(("%.6f", np.asarray(ts[key], dtype=float).reshape(T, n, 1)) for key in CSV_SCALARS),
        ("%.6f", each_sample(ts["target_rho_m"])),
        ("%.6f", each_sample(ts["centroid_offset_m"])),
        ("%.4f", each_sample(ts["centroid_ned_m"])),
        ("%.6f", each_vehicle(ts["surf_cmd"])),
        ("%.6f", each_vehicle(ts["surf"])),
    ]
    row_fmt = (
        ",".join(["%.4f", "%s", "%d", "%g"] + [f for f, b in blocks for _ in range(b.shape[2])]) + "\r\n"
    )
    values = np.concatenate([b for _, b in blocks], axis=2).reshape(T * n, -1).tolist()
    quoted = []
    for nm in names:  # csv's quoting of a name (a comma or a quote in it)
        buf = io.StringIO()
        csv.writer(buf).writerow([nm])
        quoted.append(buf.getvalue()[:-2])
    t_s, phase, rho_d = ts["t_s"].tolist(), ts["phase_index"].tolist(), ts["rho_d_m"].tolist()
    lines = [
        row_fmt % (t_s[k], quoted[i], int(phase[k]), rho_d[k], *values[k * n + i])
        for k in range(T)
        for i in range(n)
    ]
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerow(header)
        fh.write("".join(lines))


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
    written.append(write_summary(result.summary, out))
    return written
