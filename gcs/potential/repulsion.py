"""The repulsive potential F^R of Eq. 8 and its gradient, exact and with a KD-tree cutoff.

``F^R_i = C_r sum_{j != i} exp(-|r_i - r_j| / L_r)`` (Eq. 8). The exact all-pairs sum is
row-blocked; the cutoff sum takes only pairs within r_c (``scipy.spatial.cKDTree``) and
``cutoff_error_bound`` bounds its error against the exact one (derivation in "Scale
(repulsion)" of the ``gcs.potential`` package docstring).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from gcs.potential.pattern import Pattern, _as_positions

# Row block for the exact all-pairs sum when n is large, to bound temporary memory
# (block * n * 3 float64 = 24 MB at n = 1000).
_EXACT_BLOCK_ROWS = 1000


def _repulsion_exact(pos: np.ndarray, C_r: float, L_r: float, want_pot: bool, want_grad: bool):
    """Exact all-pairs sum. Returns (F^R (n,) or None, grad_i F^R_i (n,3) or None)."""
    n = pos.shape[0]
    pot = np.empty(n) if want_pot else None
    grad = np.empty((n, 3)) if want_grad else None
    for start in range(0, n, _EXACT_BLOCK_ROWS):
        stop = min(n, start + _EXACT_BLOCK_ROWS)
        diff = pos[start:stop, None, :] - pos[None, :, :]  # r_i - r_j, (b, n, 3)
        r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        ex = np.exp(r * (-1.0 / L_r))  # self pair: r = 0 exactly, exp = 1
        if want_pot:
            pot[start:stop] = C_r * (ex.sum(axis=1) - 1.0)
        if want_grad:
            # grad_i exp(-r/L_r) = -(1/L_r) exp(-r/L_r) (r_i - r_j)/r; 0 at r = 0 (convention).
            w = np.divide(ex, r, out=np.zeros_like(r), where=r > 0.0)
            grad[start:stop] = np.einsum("ij,ijk->ik", w, diff) * (-C_r / L_r)
    return pot, grad


def _neighbour_pairs(pos: np.ndarray, cutoff_m: float):
    """Pairs (i, j), i < j, with |r_ij| <= cutoff: index arrays, separation components
    (3, m) of r_i - r_j, and distances (m,).

    Components are gathered from contiguous 1-D coordinate arrays with ``np.take`` (several
    times faster than 2-D fancy indexing ``pos[i]``).
    """
    from scipy.spatial import (
        cKDTree,
    )  # here: scipy.spatial costs 0.3 s to import, and only the cutoff sum needs it

    tree = cKDTree(pos, balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(cutoff_m, output_type="ndarray")
    i = np.ascontiguousarray(pairs[:, 0])
    j = np.ascontiguousarray(pairs[:, 1])
    cols = np.ascontiguousarray(pos.T)
    diff = np.empty((3, i.shape[0]))
    for c in range(3):
        np.subtract(np.take(cols[c], i), np.take(cols[c], j), out=diff[c])
    r = np.sqrt(diff[0] * diff[0] + diff[1] * diff[1] + diff[2] * diff[2])
    return i, j, diff, r


def _repulsion_cutoff(
    pos: np.ndarray, C_r: float, L_r: float, cutoff_m: float, want_pot: bool, want_grad: bool
):
    n = pos.shape[0]
    i, j, diff, r = _neighbour_pairs(pos, cutoff_m)
    ex = np.exp(r * (-1.0 / L_r))
    pot = grad = None
    if want_pot:
        pot = C_r * (np.bincount(i, ex, minlength=n) + np.bincount(j, ex, minlength=n))
    if want_grad:
        # grad_i of pair (i, j) is w (r_i - r_j); grad_j is its negative. w = 0 at r = 0.
        w = np.divide(ex, r, out=np.zeros_like(r), where=r > 0.0)
        w *= -C_r / L_r
        grad = np.empty((n, 3))
        for c in range(3):
            fc = diff[c] * w
            grad[:, c] = np.bincount(i, fc, minlength=n) - np.bincount(j, fc, minlength=n)
    return pot, grad


def _repulsion(pos, C_r, L_r, cutoff_m, want_pot, want_grad):
    if C_r == 0.0 or pos.shape[0] < 2:
        n = pos.shape[0]
        return (np.zeros(n) if want_pot else None), (np.zeros((n, 3)) if want_grad else None)
    if cutoff_m is None:
        return _repulsion_exact(pos, C_r, L_r, want_pot, want_grad)
    return _repulsion_cutoff(pos, C_r, L_r, cutoff_m, want_pot, want_grad)


def repulsive_potential(positions, C_r, L_r, *, cutoff_m: float | None = None) -> np.ndarray:
    """Eq. 8: F^R_i = C_r sum_{j != i} exp(-|r_ij| / L_r) for each vehicle; shape (n,).

    Parameters
    ----------
    positions : array_like, shape (n, 3)
        NED metres (any common origin).
    C_r, L_r : float
        Amplitude and length scale [m] of Eq. 8.
    cutoff_m : float or None
        None: the exact all-pairs sum (row-blocked, memory O(1000 n)). A radius: only pairs
        within it (KD-tree); error per vehicle <= m_i C_r exp(-cutoff/L_r) (``cutoff_error_bound``).
    """
    pos = _as_positions(positions)
    return _repulsion(pos, float(C_r), float(L_r), cutoff_m, True, False)[0]


def repulsive_gradient(positions, C_r, L_r, *, cutoff_m: float | None = None) -> np.ndarray:
    """grad_i F^R_i of Eq. 8 with respect to r_i, shape (n, 3); ``-grad`` pushes vehicles apart.

    ``grad_i F^R_i = -(C_r / L_r) sum_{j != i} exp(-|r_ij| / L_r) r_ij / |r_ij|``,
    ``r_ij = r_i - r_j``; a coincident pair (|r_ij| = 0) contributes 0 (documented convention).
    ``cutoff_m`` as in ``repulsive_potential``; error <= m_i (C_r / L_r) exp(-cutoff / L_r).
    """
    pos = _as_positions(positions)
    return _repulsion(pos, float(C_r), float(L_r), cutoff_m, False, True)[1]


class CutoffBound(NamedTuple):
    """Worst-case error of the cutoff repulsion against the exact sum, per vehicle."""

    grad_mps: np.ndarray  # (n,) bound on |grad error| [m/s]
    potential: np.ndarray  # (n,) bound on |F^R error|
    outside: np.ndarray  # (n,) m_i: vehicles beyond the cutoff
    cutoff_m: float | None  # None when the exact sum is used (bounds are 0)


def cutoff_error_bound(
    positions, pattern_or_C_r, L_r: float | None = None, cutoff_m: float | None = None
) -> CutoffBound:
    """Bound of the cutoff repulsion's error, ``m_i (C_r/L_r) exp(-r_c/L_r)`` (and ``m_i C_r ...``).

    Call as ``cutoff_error_bound(positions, pattern)`` (the cutoff ``velocity_field`` uses for
    this n; 0 when it uses the exact sum) or ``cutoff_error_bound(positions, C_r, L_r, cutoff_m)``.
    ``m_i`` is counted exactly: n - 1 minus the neighbours within r_c.
    """
    pos = _as_positions(positions)
    n = pos.shape[0]
    if isinstance(pattern_or_C_r, Pattern):
        p = pattern_or_C_r
        C_r, L_r, cutoff_m = p.C_r, p.L_r, p.cutoff_for(n)
    else:
        C_r = float(pattern_or_C_r)
        if L_r is None:
            raise TypeError("cutoff_error_bound(positions, C_r, L_r, cutoff_m): L_r is required")
    if cutoff_m is None or n < 2:
        z = np.zeros(n)
        return CutoffBound(z, z.copy(), np.zeros(n, dtype=np.int64), cutoff_m)
    i, j, _, _ = _neighbour_pairs(pos, cutoff_m)
    inside = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    outside = (n - 1) - inside
    per_pair = C_r * math.exp(-cutoff_m / L_r)
    return CutoffBound(outside * (per_pair / L_r), outside * per_pair, outside, cutoff_m)
