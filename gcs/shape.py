"""The formation's shape told apart from its offset: centroid, centroid offset, shape
error and its target, for any set of positions (truth in lockstep, the station's dead-reckoned
reports in real time). Sans-IO: plain functions of positions and patterns.

The radius error ``rho_i - rho_d`` (Eq. 7 about the virtual centre) mixes two things: where the
fleet is as a whole, and how it is arranged. A common GPS error or a fleet drifting ahead of
the virtual leader moves every vehicle alike; that is the *offset*. What is left is the *shape*.

Definitions (positions ``r_i`` relative to the virtual centre, NED metres; n vehicles):

- centroid ``c = mean_i r_i`` (over ground: the centre plus ``c``);
- centroid offset ``|c|``, 3-D: the fleet's common offset from the virtual centre;
- shape error ``e_i = rho_i(r_i - c) - rho_t``: Eq. 7's pattern coordinate with the phase's own
  pattern (its T, mu and Euler angles: ``gcs.potential.pattern_rho``) evaluated on positions
  relative to the **centroid**, minus the phase's target ``rho_t``. A common translation of the
  fleet changes the centroid offset and leaves every ``e_i`` unchanged.
- target ``rho_t`` (:func:`shape_targets`): the field's own equilibrium, not ``rho_d``. The
  fleet's start offsets are relaxed through the schedule (``gcs.preflight.equilibrium``, as
  ``gcs.preflight.forecast`` does, continued until the field's residual speed is below
  ``tol_mps``), and ``rho_t`` is the median rho of that equilibrium about its own centroid. For a
  ring it is rho_d plus what the repulsion adds (the paper's 5 m ring: 5.012 m); for a cluster
  (rho_d = 0) the circumradius the repulsion holds the vehicles at (the paper's: 0.601 m). A
  fleet on the field's equilibrium has shape error 0.

One caveat of the centroid: a ring's equilibrium spaces the vehicles evenly, but the force that
spaces them is the repulsion alone, weak at ring spacings (exp(-s / L_r)). Vehicles on the right
ring but unevenly spaced have their centroid off the ring's centre, so they show a shape error
(and a centroid offset) that the radius error does not: they are not yet on the equilibrium.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from gcs.potential import pattern_rho, velocity_field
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


def shape_error(rel: np.ndarray, pattern, target_rho_m: float) -> np.ndarray:
    """Signed shape error of each vehicle, (..., n, 3) -> (..., n): rho about the centroid minus
    the target. Zero for a single vehicle (one point has no shape)."""
    rel = np.asarray(rel, dtype=float)
    if rel.shape[-2] < 2:
        return np.zeros(rel.shape[:-1])
    return rho_about_centroid(rel, pattern) - target_rho_m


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
    Returns ``centroid_rel_m`` (T, 3), ``centroid_offset_m`` (T,), ``shape_error_m`` (T, n) and
    ``target_rho_m`` (T,).
    """
    rel = np.asarray(rel, dtype=float)
    phase_index = np.asarray(phase_index, dtype=int)
    T, n = rel.shape[:2]
    err = np.full((T, n), np.nan)
    target = np.full(T, np.nan)
    for k, ph in enumerate(phases):
        sel = phase_index == k
        if sel.any():
            err[sel] = shape_error(rel[sel], ph.pattern, targets[k])
            target[sel] = targets[k]
    c = centroid(rel) if T else np.zeros((0, 3))
    return {
        "centroid_rel_m": c,
        "centroid_offset_m": np.linalg.norm(c, axis=-1),
        "shape_error_m": err,
        "target_rho_m": target,
    }
