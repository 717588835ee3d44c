"""What runs on a campaign's worker: its one-off setup, and the flight task.

- **The setup, once.** :class:`CampaignSetup` is a Dask WorkerPlugin, so every worker, and every
  worker that joins or is restarted later, runs :func:`prepare_worker` once: it keeps the base
  fleet (by content hash) for the tasks, imports the models and flies a one-second warm-up of
  the base fleet, which loads the numba kernels and designs the servo (memoised in
  ``firmware_model.firmware.servo_design`` by what it depends on: loop rate, airframe). The preflight
  forecast is memoised here by the station's configuration, which the seed does not change.
  Then each task flies in the warm process.
- **The flight task.** :func:`fly` is a pure function of (base fleet, variation, seed): the
  base fleet with the variation and ``fleet.seed`` applied, checked (``parse_fleet``), flown
  (``run_lockstep``), with the preflight warnings as ``gcs --lockstep`` adds them; with
  ``keep_dir``, the run's folder is written there too (``hil.summary.write_outputs``, no
  figures). Any exception of the flight becomes the row's ``error``. The row travels back as
  one pickled blob (:func:`pack_row`).
- **Several seeds of one variation in one task.** :func:`fly_batch` is what the campaign
  submits: a variation and a few of its seeds. With :func:`fly` it checks the variation once
  (``BaseFleet.variation``) and flies the seeds in a loop, each from that checked
  configuration; the designs, the airframe and the preflight forecast are this process's
  already, so what a flight still builds is what its seed draws (the vehicles' start state and
  noise streams, the station's estimates). Every row is the row :func:`fly` gives for that
  seed alone. One task for several flights also pays the scheduler's round trip once.
"""

from __future__ import annotations

import copy
import logging
import os
import pickle
import socket
import time
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

from distributed import get_worker
from distributed.diagnostics.plugin import WorkerPlugin

from gcs.preflight import forecast
from hil.campaign.spec import BaseFleet
from hil.campaign.table import cell, summary_row
from hil.compose import station_config
from hil.fleet import FleetConfig, parse_fleet
from hil.lockstep.simulation import LockstepResult, run_lockstep
from hil.summary import write_outputs

WARM_UP_S = 1.0  # simulated seconds of the worker's warm-up flight


_BASES: dict[str, BaseFleet] = {}  # the campaigns' base fleets this worker process was given


@lru_cache(maxsize=1024)
def _preflight(station) -> tuple[str, ...]:
    """``gcs --lockstep``'s preflight warnings; a function of the station's configuration only."""
    return tuple(w for f in forecast(station) for w in f.warnings)


def fly_config(config: FleetConfig) -> LockstepResult:
    """One lockstep flight, its summary as ``gcs --lockstep`` writes it (with the preflight warnings)."""
    station = station_config(config)
    try:
        warnings = _preflight(station)
    except TypeError:  # a station configuration that cannot be hashed: not memoised
        warnings = tuple(w for f in forecast(station) for w in f.warnings)
    result = run_lockstep(config)
    result.summary["preflight_warnings"] = list(warnings)
    return result


def warm_up(base: BaseFleet) -> None:
    """Fly the base fleet for :data:`WARM_UP_S` (no schedule): numba kernels, servo design."""
    data = copy.deepcopy(base.data)
    data.pop("schedule", None)
    data.setdefault("fleet", {})["duration_s"] = WARM_UP_S
    try:
        fly_config(parse_fleet(data, base.source))
    except Exception:  # noqa: BLE001 - a warm-up is an optimisation; the flights report errors
        logging.getLogger(__name__).debug("warm-up flight failed", exc_info=True)


def prepare_worker(base: BaseFleet, warm: bool = True) -> None:
    """Keep ``base`` for the tasks of its campaign and, with ``warm``, fly the warm-up."""
    first = base.sha256 not in _BASES
    _BASES[base.sha256] = base
    if warm and first:
        warm_up(base)


class CampaignSetup(WorkerPlugin):
    """Dask WorkerPlugin: :func:`prepare_worker` once on every worker, joining ones included."""

    idempotent = True  # registering it again (a resumed campaign) does not redo the setup

    def __init__(self, base: BaseFleet, warm: bool = True) -> None:
        self.base, self.warm = base, warm
        self.name = f"formation-hil-campaign-{base.sha256[:16]}"

    def setup(self, worker=None) -> None:  # noqa: ARG002 - the plugin protocol's signature
        prepare_worker(self.base, self.warm)


def _worker_name() -> str:
    try:
        return get_worker().address
    except ValueError:
        return f"{socket.gethostname()}:{os.getpid()}"


def error_text(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def lead_columns(run_id: str, seed: int, overrides) -> dict:
    return {"run_id": run_id, "seed": seed, **{k: cell(v) for k, v in overrides}}


def pack_row(row: dict) -> bytes:
    """A row as one pickled blob: Dask would serialise each value of a dict as a frame of its own
    (some 160 frames a row; 3 ms a task on this 2-core machine, against 0.1 ms as one blob)."""
    return pickle.dumps(row, protocol=pickle.HIGHEST_PROTOCOL)


def unpack_row(result: bytes | dict) -> dict:
    """A task's result as a row (a task may also return the dict itself)."""
    return pickle.loads(result) if isinstance(result, bytes) else result


def _base(base_sha256: str) -> BaseFleet:
    base = _BASES.get(base_sha256)
    if base is None:
        raise RuntimeError(
            f"this worker was not given the campaign's base fleet {base_sha256[:16]} "
            "(its CampaignSetup plugin did not run)"
        )
    return base


def _flown_row(row: dict, config: FleetConfig, overrides: tuple, run_id: str, keep_dir: str | None) -> None:
    result = fly_config(config)
    if keep_dir is not None:
        write_outputs(result, Path(keep_dir) / run_id, figures=False)
    row.update(summary_row(result.summary, {k for k, _ in overrides}))


def fly(base_sha256: str, overrides: tuple, seed: int, run_id: str, keep_dir: str | None = None) -> bytes:
    """The flight task: one row of the table (see hil/campaign/table.py), packed (:func:`pack_row`)."""
    t0 = time.perf_counter()
    row = lead_columns(run_id, seed, overrides)
    row.update(error=None, run_wall_s=None, worker=_worker_name())
    try:
        _flown_row(row, _base(base_sha256).config(dict(overrides), seed), overrides, run_id, keep_dir)
    except Exception as exc:  # noqa: BLE001 - a failed flight is a row, not the campaign's end
        row["error"] = error_text(exc)
    row["run_wall_s"] = time.perf_counter() - t0
    return pack_row(row)


def failed_row(run_id: str, seed: int, overrides: tuple, error: str) -> dict:
    """The row of a flight that gave none: its lead columns and why."""
    return {**lead_columns(run_id, seed, overrides), "error": error, "run_wall_s": None, "worker": None}


def _fly_seeds(base_sha256: str, overrides: tuple, seeds: tuple, keep_dir: str | None) -> list[dict]:
    """:func:`fly`'s rows for each (seed, run id), the variation checked once."""
    t0 = time.perf_counter()
    worker = _worker_name()
    try:
        at, failure = _base(base_sha256).variation(dict(overrides)), None
    except Exception as exc:  # noqa: BLE001 - the variation's error is each of its rows'
        at, failure = None, error_text(exc)
    rows = []
    for seed, run_id in seeds:
        row = lead_columns(run_id, seed, overrides)
        row.update(error=failure, run_wall_s=None, worker=worker)
        if at is not None:
            try:
                _flown_row(row, at(seed), overrides, run_id, keep_dir)
            except Exception as exc:  # noqa: BLE001 - a failed flight is a row, not the campaign's end
                row["error"] = error_text(exc)
        t1 = time.perf_counter()
        row["run_wall_s"], t0 = t1 - t0, t1
        rows.append(row)
    return rows


def fly_batch(
    task: Callable, base_sha256: str, overrides: tuple, seeds: tuple, keep_dir: str | None = None
) -> bytes:
    """The campaign's task: the rows of one variation at each (seed, run id) of ``seeds``, in
    order, packed as one list (:func:`pack_row`). ``task`` is the flight task (:func:`fly`, or a
    stand-in of its signature); with :func:`fly` the variation is checked once for all the
    seeds (module docstring). A flight task that raises gives its flight a row with the error."""
    if task is fly:
        return pack_row(_fly_seeds(base_sha256, overrides, tuple(seeds), keep_dir))
    rows = []
    for seed, run_id in seeds:
        try:
            result = task(base_sha256, overrides, seed, run_id, keep_dir)
        except Exception as exc:  # noqa: BLE001 - a failed flight is a row, not the campaign's end
            rows.append(failed_row(run_id, seed, overrides, error_text(exc)))
            continue
        if isinstance(result, (bytes, dict)):
            rows.append(unpack_row(result))
        else:
            rows.append(
                failed_row(run_id, seed, overrides, f"the task returned {type(result).__name__}, not a row")
            )
    return pack_row(rows)
