"""The real-time station's record of its guidance updates: one row per update, in columns.

``RealtimeStation`` keeps, per guidance update, the formation and station times, each vehicle's
radius error, position relative to the centre and report age, and the centre itself; the run's
summary (the lockstep schema) is computed from them at the end. Kept as Python lists of small
arrays, that cost about 800 B per update (2.3 MiB a minute at 50 Hz with three vehicles,
measured with ``tools/bench_memory.py``); here each column is one float64 array that doubles
when full, (2 + 3 + 5 n) x 8 B per update: 160 B with three vehicles. The record grows with
the run's length (updates), never with what arrives on the wire.
"""

from __future__ import annotations

import numpy as np

FIRST_CAPACITY = 1024


class UpdateRecord:
    """Columns of ``n`` vehicles' per-update figures, grown by doubling."""

    def __init__(self, n: int, capacity: int = FIRST_CAPACITY) -> None:
        self.n = int(n)
        self.rows = 0
        self._t = np.empty((capacity, 2))  # formation time, station time
        self._rho_err = np.empty((capacity, n))
        self._rel_pos = np.empty((capacity, n, 3))
        self._centre = np.empty((capacity, 3))
        self._ages = np.empty((capacity, n))

    def __len__(self) -> int:
        return self.rows

    def add(self, t_form_s: float, station_s: float, rho_err, rel_pos, centre, ages) -> None:
        k = self.rows
        if k == self._t.shape[0]:
            self._grow()
        self._t[k] = (t_form_s, station_s)
        self._rho_err[k] = rho_err
        self._rel_pos[k] = rel_pos
        self._centre[k] = centre
        self._ages[k] = ages
        self.rows = k + 1

    def _grow(self) -> None:
        for name in ("_t", "_rho_err", "_rel_pos", "_centre", "_ages"):
            old = getattr(self, name)
            new = np.empty((2 * old.shape[0], *old.shape[1:]))
            new[: old.shape[0]] = old
            setattr(self, name, new)

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, a).nbytes for a in ("_t", "_rho_err", "_rel_pos", "_centre", "_ages"))

    # the columns so far (copies: the record goes on growing)
    @property
    def t_form_s(self) -> np.ndarray:
        return self._t[: self.rows, 0].copy()

    @property
    def station_s(self) -> np.ndarray:
        return self._t[: self.rows, 1].copy()

    @property
    def radius_error_m(self) -> np.ndarray:
        return self._rho_err[: self.rows].copy()

    @property
    def rel_pos_m(self) -> np.ndarray:
        return self._rel_pos[: self.rows].copy()

    @property
    def centre_ned_m(self) -> np.ndarray:
        return self._centre[: self.rows].copy()

    @property
    def ages_s(self) -> np.ndarray:
        return self._ages[: self.rows].copy()
