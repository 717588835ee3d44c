"""The campaign table: one row per run, as Parquet (``table.parquet``) and CSV (``table.csv``).

Columns, in this order:

- ``run_id`` (``spec.run_id``: the flight's identity), ``seed``;
- every varied key, named as given (``guidance.rate_hz``); a list or table value is its JSON;
- ``error``: null for a flight that finished, else the error as one string;
- ``run_wall_s``: the task's wall time on its worker (building the fleet, flying, summarising);
  ``worker``: the worker's address;
- every scalar of the flight's ``summary.json``, flattened with dots, list items by index
  (``phases.0.max_abs_radius_error_m_at_end``, ``min_separation_m``,
  ``link.per_vehicle.A.setpoint_rate_hz``, ``realtime_factor``, ``checks.3.pass``); a summary key
  equal to a varied key or a run column is prefixed ``summary.`` (its ``seed`` is the run's).

Only :data:`TIMING_COLUMNS` differ between two flights of one run (wall-clock figures and where
it ran); every other cell is a pure function of (base fleet, variation, seed).

Types: a column of booleans is bool, of integers int64, of numbers (integers among them) float64,
anything else string; null where a run has no such key (a failed run, a phase another variation
lacks). Floats are written with the shortest digits that read back to the same double, in the CSV
too. The Parquet file's metadata holds the varied keys (``hil.campaign.varied``), so the plots
need the table alone.

Written incrementally: as the campaign runs, :meth:`CampaignTable.flush` rewrites the Parquet
file atomically (a temporary file, then rename), at most as often as keeps the writing under
5 % of a core; at the end, or when stopped by Ctrl-C, both files. A campaign killed outright
keeps the rows of its last flush in the Parquet file (the CSV is written again by the next
run). The table read back on start is what a resumed campaign skips.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

PARQUET = "table.parquet"
CSV = "table.csv"
LEAD_COLUMNS = ("run_id", "seed")
RUN_COLUMNS = ("error", "run_wall_s", "worker")
# wall-clock figures of the flight (summary.json's) and of the task, and where it ran
TIMING_COLUMNS = ("run_wall_s", "worker", "wall_s", "setup_s", "realtime_factor")
VARIED_METADATA = b"hil.campaign.varied"
MIN_FLUSH_INTERVAL_S = 3.0
FLUSH_COST_RATIO = 20.0  # flush no more often than 20x the time the last flush took (<= 5 % of a core)


def _scalar(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return value


def flatten(summary: dict, prefix: str = "") -> dict[str, Any]:
    """Every scalar (number, bool, string, null) of a summary, keyed by its dotted path."""
    out: dict[str, Any] = {}

    def walk(node: Any, path: str) -> None:
        node = _scalar(node)
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(node, (list, tuple)):
            for i, v in enumerate(node):
                walk(v, f"{path}.{i}" if path else str(i))
        elif node is None or isinstance(node, (bool, int, float, str)):
            out[path] = node
        else:
            out[path] = str(node)

    walk(summary, prefix)
    return out


def cell(value: Any) -> Any:
    """A varied key's value as a table cell: scalars as they are, lists and tables as JSON."""
    return json.dumps(value) if isinstance(value, (list, dict)) else value


def summary_row(summary: dict, varied: set[str]) -> dict[str, Any]:
    """The summary's columns; one named like a varied key or a run column is prefixed ``summary.``
    (the summary's own ``seed`` is the run's seed, the same column)."""
    taken = set(varied) | {"run_id", *RUN_COLUMNS}
    return {(f"summary.{k}" if k in taken else k): v for k, v in flatten(summary).items()}


# -- types ------------------------------------------------------------------------------------------
def _kind(values: list) -> pa.DataType:
    seen = {type(v) for v in values if v is not None}
    if not seen:
        return pa.null()
    if seen == {bool}:
        return pa.bool_()
    if seen == {int}:
        return pa.int64()
    if seen <= {int, float}:
        return pa.float64()
    return pa.string()


def _as_text(v: Any) -> str | None:
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "true" if v else "false"
    return json.dumps(v) if isinstance(v, (list, dict)) else repr(v)


def _array(values: list, kind: pa.DataType) -> pa.Array:
    if kind == pa.string():
        return pa.array([_as_text(v) for v in values], pa.string())
    if kind == pa.float64():
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    if kind == pa.int64() and any(v is not None and abs(v) >= 2**63 for v in values):
        return pa.array([_as_text(v) for v in values], pa.string())
    return pa.array(values, kind)


def _common(a: pa.DataType, b: pa.DataType) -> pa.DataType:
    if a == b or pa.types.is_null(b):
        return a
    if pa.types.is_null(a):
        return b
    if {a, b} == {pa.int64(), pa.float64()}:
        return pa.float64()
    return pa.string()


def _cast(col: pa.ChunkedArray | pa.Array, kind: pa.DataType):
    if col.type == kind:
        return col
    if kind == pa.string():
        return pa.array([_as_text(v) for v in col.to_pylist()], pa.string())
    return col.cast(kind)


def rows_to_table(rows: list[dict], columns: list[str] | None = None) -> pa.Table:
    """Rows (dicts) -> an Arrow table; ``columns`` first, in order, then any others as first seen."""
    order = dict.fromkeys(columns or [])
    for r in rows:
        order.update(dict.fromkeys(r))
    arrays = {}
    for name in order:
        values = [r.get(name) for r in rows]
        arrays[name] = _array(values, _kind(values))
    return pa.table(arrays) if arrays else pa.table({})


def concat(a: pa.Table, b: pa.Table) -> pa.Table:
    """``a`` then ``b``: columns of both (a's order first), each in a type both fit."""
    names = list(dict.fromkeys([*a.column_names, *b.column_names]))
    if a.num_rows == 0 and all(
        n in b.column_names or pa.types.is_null(a.schema.field(n).type) for n in a.column_names
    ):
        return pa.table({n: b.column(n) if n in b.column_names else pa.nulls(b.num_rows) for n in names})
    cols = {}
    for name in names:
        ta = a.schema.field(name).type if name in a.column_names else pa.null()
        tb = b.schema.field(name).type if name in b.column_names else pa.null()
        kind = _common(ta, tb)
        ca = _cast(a.column(name), kind) if name in a.column_names else pa.nulls(a.num_rows, kind)
        cb = _cast(b.column(name), kind) if name in b.column_names else pa.nulls(b.num_rows, kind)
        cols[name] = pa.chunked_array([*_chunks(ca), *_chunks(cb)], kind)
    return pa.table(cols)


def _chunks(col) -> list:
    return list(col.chunks) if isinstance(col, pa.ChunkedArray) else [col]


def read_table(out_dir: str | Path) -> pa.Table:
    """The table of a campaign folder (``table.parquet``)."""
    return pq.read_table(Path(out_dir) / PARQUET)


def varied_keys(table: pa.Table) -> list[str]:
    """The varied keys recorded in a campaign table's metadata, in the campaign's order."""
    meta = table.schema.metadata or {}
    return json.loads(meta[VARIED_METADATA]) if VARIED_METADATA in meta else []


# -- the incremental table ---------------------------------------------------------------------------
class CampaignTable:
    """The table of one campaign folder: rows read back on start, rows added, flushed to disk."""

    def __init__(self, out_dir: str | Path, varied: list[str], *, drop_failed: bool = False) -> None:
        self.out_dir = Path(out_dir)
        self.varied = list(varied)
        self.columns = [*LEAD_COLUMNS, *self.varied, *RUN_COLUMNS]
        path = self.out_dir / PARQUET
        self.table = pq.read_table(path) if path.exists() else rows_to_table([], self.columns)
        self.table = self.table.replace_schema_metadata(None)
        if drop_failed and "error" in self.table.column_names and self.table.num_rows:
            keep = [e is None for e in self.table.column("error").to_pylist()]
            self.table = self.table.filter(pa.array(keep))
        ids = self.table.column("run_id").to_pylist() if "run_id" in self.table.column_names else []
        self.done: set[str] = set(ids)
        self.pending: list[dict] = []
        self.flushes = 0
        self._last_flush = time.monotonic()
        self._last_cost_s = 0.0

    @property
    def n_rows(self) -> int:
        return self.table.num_rows + len(self.pending)

    def add(self, row: dict) -> bool:
        """Add one run's row; False (and nothing added) if its run is in the table already."""
        if row["run_id"] in self.done:
            return False
        self.done.add(row["run_id"])
        self.pending.append(row)
        return True

    def due(self) -> bool:
        """Whether a flush is due: rows pending, and the last one long enough ago."""
        wait = max(MIN_FLUSH_INTERVAL_S, FLUSH_COST_RATIO * self._last_cost_s)
        return bool(self.pending) and time.monotonic() - self._last_flush >= wait

    def flush(self, order: dict[str, int] | None = None, csv: bool = True) -> None:
        """Write table.parquet (and with ``csv`` table.csv) with every row so far; ``order``:
        run_id -> position to sort the rows by (runs not in it last, in the order they came)."""
        t0 = time.monotonic()
        if self.pending:
            self.table = concat(self.table, rows_to_table(self.pending, self.columns))
            self.pending = []
        first = [c for c in self.columns if c in self.table.column_names]
        self.table = self.table.select(first + [c for c in self.table.column_names if c not in first])
        if order is not None and self.table.num_rows:
            end = len(order)
            keys = [order.get(r, end + i) for i, r in enumerate(self.table.column("run_id").to_pylist())]
            self.table = self.table.take(pa.array(np.argsort(keys, kind="stable")))
        table = self.table.replace_schema_metadata({VARIED_METADATA: json.dumps(self.varied).encode()})
        self.out_dir.mkdir(parents=True, exist_ok=True)
        _atomic(self.out_dir / PARQUET, lambda p: pq.write_table(table, p))
        if csv:
            _atomic(self.out_dir / CSV, lambda p: pacsv.write_csv(_csv_ready(table), p))
        self.flushes += 1
        self._last_flush = time.monotonic()
        self._last_cost_s = self._last_flush - t0


def _csv_ready(table: pa.Table) -> pa.Table:
    """Null-typed columns (no run had a value) as empty strings: the CSV writer needs a type."""
    cols = [pa.nulls(table.num_rows, pa.string()) if pa.types.is_null(c.type) else c for c in table.columns]
    return pa.table(cols, names=table.column_names)


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    write(str(tmp))
    os.replace(tmp, path)
