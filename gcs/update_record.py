"""The real-time station's record of its guidance updates: a bounded ring of rows, in columns.

``RealtimeStation`` keeps, per guidance update, the formation and station times, each vehicle's
radius error, position relative to the centre and report age, and the centre itself: (2 + 3 +
5 n) x 8 B per update, 160 B with three vehicles. Kept whole, that grows with the run (about
8 kB per simulated second at 50 Hz, 16 kB with the doubling's slack: 230 MB in four hours), so
the record holds at most ``keep`` rows (``KEEP_ROWS``). When it is full its older half is handed,
as one block of columns (:class:`Block`), to every sink in :attr:`UpdateRecord.sinks`, and
dropped. The run's summary is computed by such a sink as the rows go by (the composition
layer's ``hil.summary.StationView``), so its figures are those of every row, in flat memory.

The record's own figures over every row are running statistics: the count, the first and last
station time (the achieved guidance rate), and the report ages at use: count, max and mean over
all, p50 and p95 over the most recent ``AGE_SAMPLES`` (per vehicle; twice that over all
vehicles). Up to that many (a 50 Hz station for 21 minutes) they are exactly the figures of
the unbounded columns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from link.loop import Samples

FIRST_CAPACITY = 1024
KEEP_ROWS = 8192  # rows held at most: 164 s at 50 Hz, 1.3 MB with three vehicles
AGE_SAMPLES = 1 << 16  # report ages kept per vehicle for the quantiles


@dataclass(frozen=True)
class Block:
    """Consecutive rows of the record, oldest first, as columns (copies)."""

    t_form_s: np.ndarray  # (k,)
    station_s: np.ndarray  # (k,)
    radius_error_m: np.ndarray  # (k, n)
    rel_pos_m: np.ndarray  # (k, n, 3)
    centre_ned_m: np.ndarray  # (k, 3)
    ages_s: np.ndarray  # (k, n)

    def __len__(self) -> int:
        return int(self.t_form_s.size)


class AgeStats:
    """The report ages at use, over every update: ``quantiles_s`` figures in bounded memory."""

    def __init__(self, n: int, size: int = AGE_SAMPLES) -> None:
        self.each = [Samples(size) for _ in range(n)]
        self.all = Samples(2 * size)

    def add(self, ages) -> None:
        for i, a in enumerate(ages):
            a = float(a)
            if math.isfinite(a):
                self.each[i].add(a)
                self.all.add(a)

    @staticmethod
    def figures(s: Samples) -> dict:
        """count, p50, p95, max and mean, as ``link.loop.quantiles_s`` gives them."""
        if s.count == 0:
            return {"count": 0}
        kept = s.values()
        p50, p95 = np.percentile(kept, [50, 95])
        mean = kept.mean() if s.count <= s.size else s.total / s.count
        return {
            "count": int(s.count),
            "p50_s": float(p50),
            "p95_s": float(p95),
            "max_s": float(s.max),
            "mean_s": float(mean),
        }


class UpdateRecord:
    """Columns of ``n`` vehicles' per-update figures: at most ``keep`` rows (None: every row),
    the older half handed to :attr:`sinks` when full."""

    def __init__(
        self, n: int, capacity: int = FIRST_CAPACITY, keep: int | None = KEEP_ROWS, age_samples=AGE_SAMPLES
    ) -> None:
        if keep is not None and keep < 2:
            raise ValueError(f"keep must be >= 2 rows or None; got {keep!r}")
        self.n = int(n)
        self.keep = keep
        capacity = capacity if keep is None else min(capacity, keep)
        self.held = 0  # rows in the columns now
        self.rows = 0  # rows ever added
        self.flushed = 0  # rows handed to the sinks and dropped
        self.sinks: list = []  # callables taking one Block
        self.first_station_s: float | None = None
        self.last_station_s: float | None = None
        self.ages = AgeStats(self.n, age_samples)
        self._t = np.empty((capacity, 2))  # formation time, station time
        self._rho_err = np.empty((capacity, n))
        self._rel_pos = np.empty((capacity, n, 3))
        self._centre = np.empty((capacity, 3))
        self._ages = np.empty((capacity, n))

    _COLUMNS = ("_t", "_rho_err", "_rel_pos", "_centre", "_ages")

    def __len__(self) -> int:
        """Rows ever added (the guidance updates), held or not."""
        return self.rows

    def add(self, t_form_s: float, station_s: float, rho_err, rel_pos, centre, ages) -> None:
        k = self.held
        if k == self._t.shape[0]:
            if self.keep is not None and k >= self.keep:
                self._flush(k // 2)
                k = self.held
            else:
                self._grow()
        self._t[k] = (t_form_s, station_s)
        self._rho_err[k] = rho_err
        self._rel_pos[k] = rel_pos
        self._centre[k] = centre
        self._ages[k] = ages
        self.held = k + 1
        self.rows += 1
        if self.first_station_s is None:
            self.first_station_s = float(station_s)
        self.last_station_s = float(station_s)
        self.ages.add(self._ages[k])

    def _grow(self) -> None:
        size = 2 * self._t.shape[0] if self.keep is None else min(2 * self._t.shape[0], self.keep)
        for name in self._COLUMNS:
            old = getattr(self, name)
            new = np.empty((size, *old.shape[1:]))
            new[: old.shape[0]] = old
            setattr(self, name, new)

    def block(self, stop: int | None = None) -> Block:
        """The held rows [0, stop) as a :class:`Block` (copies)."""
        stop = self.held if stop is None else stop
        return Block(
            self._t[:stop, 0].copy(),
            self._t[:stop, 1].copy(),
            self._rho_err[:stop].copy(),
            self._rel_pos[:stop].copy(),
            self._centre[:stop].copy(),
            self._ages[:stop].copy(),
        )

    def _flush(self, rows: int) -> None:
        """Hand the oldest ``rows`` to the sinks, then drop them."""
        blk = self.block(rows)
        for sink in self.sinks:
            sink(blk)
        for name in self._COLUMNS:
            a = getattr(self, name)
            a[: self.held - rows] = a[rows : self.held]
        self.held -= rows
        self.flushed += rows

    def achieved_rate_hz(self) -> float | None:
        """Updates per station second, first to last (``link.loop.achieved_rate_hz`` of every row)."""
        if self.rows < 2 or not self.last_station_s > self.first_station_s:
            return None
        return float((self.rows - 1) / (self.last_station_s - self.first_station_s))

    def ages_summary(self, names) -> dict:
        """``report_age_at_use_s``: ``all`` and per vehicle (:class:`AgeStats`)."""
        return {
            "all": AgeStats.figures(self.ages.all),
            **{nm: AgeStats.figures(self.ages.each[i]) for i, nm in enumerate(names)},
        }

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, a).nbytes for a in self._COLUMNS)

    # the columns held (copies: the record goes on growing)
    @property
    def t_form_s(self) -> np.ndarray:
        return self._t[: self.held, 0].copy()

    @property
    def station_s(self) -> np.ndarray:
        return self._t[: self.held, 1].copy()

    @property
    def radius_error_m(self) -> np.ndarray:
        return self._rho_err[: self.held].copy()

    @property
    def rel_pos_m(self) -> np.ndarray:
        return self._rel_pos[: self.held].copy()

    @property
    def centre_ned_m(self) -> np.ndarray:
        return self._centre[: self.held].copy()

    @property
    def ages_s(self) -> np.ndarray:
        return self._ages[: self.held].copy()
