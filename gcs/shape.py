"""The formation's shape told apart from its offset: centroid, centroid offset, shape
error and its target, for any set of positions (truth in lockstep, the station's dead-reckoned
reports in real time), and the split of the shape error into what the GPS leaves and what
guidance leaves. Sans-IO: plain functions of positions and patterns.

The radius error ``rho_i - rho_d`` (Eq. 7 about the virtual centre) mixes two things: where the
fleet is as a whole, and how it is arranged. A common GPS error or a fleet drifting ahead of
the virtual leader moves every vehicle alike; that is the *offset*. What is left is the *shape*.

Definitions (positions ``r_i`` relative to the virtual centre, NED metres; n vehicles):

- centroid ``c = mean_i r_i`` (over ground: the centre plus ``c``);
- centroid offset ``|c|``, 3-D: the fleet's common offset from the virtual centre;
- shape error ``e_i``: the 3-D distance of vehicle i from the nearest point of the phase's
  target pattern laid about the **centroid**. In the formation plane's frame (Eq. 7's DCM:
  ``r' = R (r_i - c)``, ``gcs.potential.pattern_frame``) it has two components:

  - **in plane** ``rho_i(r_i - c) - rho_t``: Eq. 7's pattern coordinate with the phase's own
    pattern (its T, mu and Euler angles: ``gcs.potential.pattern_rho``), minus the phase's
    target ``rho_t``; signed (> 0 outside a ring, beyond a line);
  - **out of plane** ``z'``: the height above (< 0) or below (> 0, NED) the pattern's plane
    through the centroid; for the paper's flat patterns, altitude about the fleet's mean;

  and ``e_i = sqrt(in_plane^2 + out_of_plane^2)`` (>= 0). For a ring or a cluster (T = [1 0]:
  a circle of radius rho_t in the plane) and a line (T = [0 1]: the line x' = rho_t in the
  plane) this is exactly the distance from the nearest point of the pattern, since |grad rho|
  = 1 in the plane; for a mixed T the in-plane part is the coordinate's error. A common
  translation of the fleet changes the centroid offset and leaves every ``e_i`` unchanged.
- target ``rho_t`` (:func:`shape_targets`): the field's own equilibrium, not ``rho_d``. The
  fleet's start offsets are relaxed through the schedule (``gcs.preflight.equilibrium``, as
  ``gcs.preflight.forecast`` does, continued until the field's residual speed is below
  ``tol_mps``), and ``rho_t`` is the median rho of that equilibrium about its own centroid. For a
  ring it is rho_d plus what the repulsion adds (the paper's 5 m ring: 5.012 m); for a cluster
  (rho_d = 0) the circumradius the repulsion holds the vehicles at (the paper's: 0.601 m). A
  fleet on the field's equilibrium has shape error 0.

The error budget (:func:`error_budget`): with navigation solutions ``p_i`` (the fixes the
guidance flies on) and their errors ``g_i = p_i - r_i`` against the truth,

- the **guidance residual** is the shape error of the navigation solutions themselves: what a
  perfect receiver would show, the part guidance leaves;
- the **GPS floor** is the shape error a perfect controller would have: one that puts every
  navigation solution exactly on the pattern. Each ``p_i`` is moved to its nearest pattern
  point ``q_i`` (the pattern laid about the solutions' centroid, a Newton step on rho, exact
  for rings and lines); the truth is then ``q_i - (g_i - mean g)`` about that centre, and its
  3-D distance from the pattern is the floor. The fleet-common part of the error moves every
  vehicle alike and cancels; what is left is the receivers' own errors about their centroid.

One caveat of the centroid: a ring's equilibrium spaces the vehicles evenly, but the force that
spaces them is the repulsion alone, weak at ring spacings (exp(-s / L_r)). Vehicles on the right
ring but unevenly spaced have their centroid off the ring's centre, so they show a shape error
(and a centroid offset) that the radius error does not: they are not yet on the equilibrium.
That is guidance's part of the budget, not the GPS's.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from gcs.potential import pattern_frame, pattern_rho, velocity_field
from gcs.preflight import FIELD_MODULES, equilibrium
from link.design_cache import cached_arrays, library_versions, source_digest

RELAX_CHUNK_STEPS = 2000  # gcs.preflight.equilibrium's default: the forecast's own relaxation
RELAX_MAX_CHUNKS = 60  # at most 6000 s of relaxation (0.05 s steps)
RELAX_TOL_MPS = 1e-5  # residual field speed of a relaxed equilibrium (~1 mm of ring spacing)


def centroid(rel: np.ndarray) -> np.ndarray:
    """Mean of the vehicles' positions, (..., n, 3) -> (..., 3)."""
    return np.asarray(rel, dtype=float).mean(axis=-2)


def centroid_offset(rel: np.ndarray) -> np.ndarray:
    """|centroid - virtual centre| (3-D) of positions relative to the centre, (..., n, 3) -> (...)."""
    return np.linalg.norm(centroid(rel), axis=-1)


def rho_about_centroid(rel: np.ndarray, pattern) -> np.ndarray:
    """Eq. 7's rho of each vehicle about the fleet's centroid, (..., n, 3) -> (..., n)."""
    rel = np.asarray(rel, dtype=float)
    about = rel - centroid(rel)[..., None, :]
    return pattern_rho(about.reshape(-1, 3), pattern).reshape(rel.shape[:-1])


def _frame(rel: np.ndarray, pattern) -> np.ndarray:
    """Positions (..., 3) in the formation plane's frame, same shape."""
    return pattern_frame(rel.reshape(-1, 3), pattern).reshape(rel.shape)


def _components_in_frame(rp: np.ndarray, pattern, target_rho_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(in-plane, out-of-plane) error of positions already in the plane's frame about the
    pattern's centre, (..., 3) -> (...), (...)."""
    T0, T1 = pattern.T
    in_plane = T0 * np.hypot(rp[..., 0], rp[..., 1]) + T1 * rp[..., 0] - target_rho_m
    return in_plane, rp[..., 2].copy()


def shape_components(rel: np.ndarray, pattern, target_rho_m: float) -> tuple[np.ndarray, np.ndarray]:
    """In-plane and out-of-plane shape error of each vehicle, (..., n, 3) -> (..., n) twice,
    signed (module docstring). Zero for a single vehicle (one point has no shape)."""
    rel = np.asarray(rel, dtype=float)
    if rel.shape[-2] < 2:
        z = np.zeros(rel.shape[:-1])
        return z, z.copy()
    about = rel - centroid(rel)[..., None, :]
    return _components_in_frame(_frame(about, pattern), pattern, target_rho_m)


def shape_error(rel: np.ndarray, pattern, target_rho_m: float) -> np.ndarray:
    """3-D shape error of each vehicle, (..., n, 3) -> (..., n), >= 0: its distance from the
    nearest point of the target pattern about the centroid (module docstring)."""
    return np.hypot(*shape_components(rel, pattern, target_rho_m))


def _nearest_pattern_point(rp: np.ndarray, pattern, target_rho_m: float) -> np.ndarray:
    """The pattern point nearest each position in the plane's frame, (..., 3): z' = 0 and one
    Newton step of rho onto rho_t in the plane (exact for a ring, a cluster and a line)."""
    T0, T1 = pattern.T
    x, y = rp[..., 0], rp[..., 1]
    l = np.hypot(x, y)
    safe = np.where(l > 1e-12, l, 1.0)
    # grad of rho = T0 (x, y) / l + T1 (1, 0) in the plane (at l = 0 the ring's is any direction)
    gx = np.where(l > 1e-12, T0 * x / safe, T0) + T1
    gy = np.where(l > 1e-12, T0 * y / safe, 0.0)
    g2 = gx * gx + gy * gy
    step = (T0 * l + T1 * x - target_rho_m) / np.where(g2 > 0, g2, 1.0)
    q = np.zeros_like(rp)
    q[..., 0] = x - step * gx
    q[..., 1] = y - step * gy
    return q


def error_budget(
    truth_rel: np.ndarray, nav_rel: np.ndarray, pattern, target_rho_m: float
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The GPS floor and the guidance residual (module docstring), each as (in-plane,
    out-of-plane) per vehicle, (..., n, 3) -> (..., n) twice; the 3-D figure is their hypot.

    ``truth_rel`` and ``nav_rel``: the true positions and the navigation solutions (both at the
    solutions' time of validity), relative to the virtual centre.
    """
    truth_rel = np.asarray(truth_rel, dtype=float)
    nav_rel = np.asarray(nav_rel, dtype=float)
    residual = shape_components(nav_rel, pattern, target_rho_m)
    if nav_rel.shape[-2] < 2:
        return {"gps_floor": shape_components(nav_rel, pattern, target_rho_m), "guidance_residual": residual}
    err = nav_rel - truth_rel
    own = err - err.mean(axis=-2, keepdims=True)  # the receivers' own errors about their centroid
    about = nav_rel - centroid(nav_rel)[..., None, :]
    q = _nearest_pattern_point(_frame(about, pattern), pattern, target_rho_m)
    floor = _components_in_frame(q - _frame(own, pattern), pattern, target_rho_m)
    return {"gps_floor": floor, "guidance_residual": residual}


def relaxed_equilibrium(rel0: np.ndarray, pattern, tol_mps: float = RELAX_TOL_MPS) -> np.ndarray:
    """``gcs.preflight.equilibrium`` continued until every vehicle's speed relative to the centre
    is below ``tol_mps`` (or ``RELAX_MAX_CHUNKS`` chunks have run)."""
    rel = equilibrium(rel0, pattern, steps=RELAX_CHUNK_STEPS)
    v_centre = pattern.centre_velocity_ned_mps
    for _ in range(RELAX_MAX_CHUNKS - 1):
        if np.max(np.abs(velocity_field(rel, pattern) - v_centre)) <= tol_mps:
            break
        rel = equilibrium(rel, pattern, steps=RELAX_CHUNK_STEPS)
    return rel


def shape_targets(offsets_m, phases) -> tuple[float, ...]:
    """Target rho of each phase: the median rho, about its own centroid, of the field's
    equilibrium reached from the previous phase's (the first from the start ``offsets_m``).

    Computed once per pattern: a pattern seen again in the schedule keeps its first target. The
    answer is remembered per (offsets, schedule), so the runs of one campaign relax it once, and
    kept in the design cache (``link/design_cache.py``, keyed by the offsets, each phase's
    pattern and the source of the field's modules), so a start reads it.
    """
    offsets = tuple(tuple(float(x) for x in row) for row in np.asarray(offsets_m, dtype=float).reshape(-1, 3))
    return _shape_targets(offsets, tuple(phases))


@lru_cache(maxsize=64)
def _shape_targets(offsets: tuple, phases: tuple) -> tuple[float, ...]:
    key = (
        np.array(offsets, dtype=float),
        tuple(repr(ph.pattern) for ph in phases),
        (RELAX_TOL_MPS, RELAX_CHUNK_STEPS, RELAX_MAX_CHUNKS),
        library_versions("numpy", "scipy"),
        source_digest(*_FIELD_MODULES),
    )
    targets = cached_arrays(
        "shape-targets", key, lambda: {"rho_t": np.array(_relax_targets(offsets, phases))}
    )
    return tuple(float(t) for t in targets["rho_t"])


_FIELD_MODULES = (__name__, *FIELD_MODULES)  # the modules whose code decides the relaxed targets


def _relax_targets(offsets: tuple, phases: tuple) -> tuple[float, ...]:
    rel = np.array(offsets, dtype=float).reshape(-1, 3)
    cache: dict = {}
    out = []
    for ph in phases:
        p = ph.pattern
        if p not in cache:
            if rel.shape[0] < 2:
                cache[p] = (float(p.rho_d), rel)
            else:
                eq = relaxed_equilibrium(rel, p)
                cache[p] = (float(np.median(rho_about_centroid(eq, p))), eq)
        target, rel = cache[p]
        out.append(target)
    return tuple(out)


def shape_series(phases, phase_index: np.ndarray, rel: np.ndarray, targets) -> dict[str, np.ndarray]:
    """The shape figures of a run, one row per sample.

    ``phase_index`` (T,) is the phase in force at each sample, ``rel`` (T, n, 3) the positions
    relative to the virtual centre, ``targets`` one rho per phase (:func:`shape_targets`).
    Returns ``centroid_rel_m`` (T, 3), ``centroid_offset_m`` (T,), ``shape_error_m`` (T, n, the
    3-D error), its components ``shape_in_plane_m`` and ``shape_out_of_plane_m`` (T, n, signed)
    and ``target_rho_m`` (T,).
    """
    rel = np.asarray(rel, dtype=float)
    phase_index = np.asarray(phase_index, dtype=int)
    T, n = rel.shape[:2]
    inp = np.full((T, n), np.nan)
    out = np.full((T, n), np.nan)
    target = np.full(T, np.nan)
    for k, ph in enumerate(phases):
        sel = phase_index == k
        if sel.any():
            inp[sel], out[sel] = shape_components(rel[sel], ph.pattern, targets[k])
            target[sel] = targets[k]
    c = centroid(rel) if T else np.zeros((0, 3))
    return {
        "centroid_rel_m": c,
        "centroid_offset_m": np.linalg.norm(c, axis=-1),
        "shape_error_m": np.hypot(inp, out),
        "shape_in_plane_m": inp,
        "shape_out_of_plane_m": out,
        "target_rho_m": target,
    }


def budget_series(
    phases, phase_index: np.ndarray, truth_rel: np.ndarray, nav_rel: np.ndarray, targets
) -> dict[str, np.ndarray]:
    """:func:`error_budget` per sample: ``gps_floor_m`` and ``guidance_residual_m`` (T, n, 3-D),
    from true positions and navigation solutions (T, n, 3) relative to the virtual centre."""
    truth_rel = np.asarray(truth_rel, dtype=float)
    nav_rel = np.asarray(nav_rel, dtype=float)
    phase_index = np.asarray(phase_index, dtype=int)
    T, n = truth_rel.shape[:2]
    out = {"gps_floor_m": np.full((T, n), np.nan), "guidance_residual_m": np.full((T, n), np.nan)}
    ok = np.all(np.isfinite(nav_rel), axis=(1, 2))
    for k, ph in enumerate(phases):
        sel = (phase_index == k) & ok
        if sel.any():
            b = error_budget(truth_rel[sel], nav_rel[sel], ph.pattern, targets[k])
            out["gps_floor_m"][sel] = np.hypot(*b["gps_floor"])
            out["guidance_residual_m"][sel] = np.hypot(*b["guidance_residual"])
    return out
