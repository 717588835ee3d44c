"""Flying a campaign on dask.distributed: the cluster, the tasks, failures, Ctrl-C, resume.

- **The cluster.** By default a ``LocalCluster`` of one single-threaded worker process per core
  (``processes=True, threads_per_worker=1``: the flights hold the GIL); ``scheduler`` (a
  ``tcp://HOST:PORT`` address) or ``scheduler_file`` joins an existing cluster instead, started
  by ``dask scheduler`` / ``dask worker``, dask-jobqueue (SLURM, PBS), dask-kubernetes, ...
  Workers need this package installed; nothing else is copied to them. What runs on a worker
  is ``hil/campaign/worker.py``.
- **The tasks.** One per batch of runs not yet in the table: up to :data:`MAX_BATCH` seeds of
  one variation, consecutive in the campaign's order, flown in a loop by one worker
  (``hil.campaign.worker.fly_batch``: the variation checked once), keyed by a hash of their run
  ids (``hil-flight-<run id>`` for a batch of one): a retried or duplicated task is the same
  task and gives the same rows. Batches are small enough that every worker thread gets
  :data:`BATCHES_PER_THREAD` of them (the campaign's tail stays short). They are submitted
  lazily, a few per worker thread at a time (:func:`execute`), so that a campaign of any size
  is a small graph. A task Dask itself gives up on (a worker lost three times while flying
  it: KilledWorker) becomes a row with that error for each of its runs.
- **Ctrl-C** (or SIGTERM): nothing more is submitted, the tasks on the cluster are cancelled,
  the rows done are written, the cluster is closed; the same command resumes (rows in the
  table are skipped).
"""

from __future__ import annotations

import asyncio
import hashlib
import importlib.util
import logging
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from distributed import Client, LocalCluster, wait

from hil.campaign.progress import Progress
from hil.campaign.spec import BaseFleet, Run
from hil.campaign.table import CampaignTable
from hil.campaign.worker import CampaignSetup, error_text, failed_row, fly, fly_batch, unpack_row

TASK_PREFIX = "hil-flight-"
CONNECT_TIMEOUT = "30s"  # to reach an existing scheduler
REPORT_GRACE_S = 0.1  # after a cancel: time for the scheduler's report to reach this client
QUICK_CLOSE_S = 0.5  # an interrupted campaign's workers: time to leave the flight they are in
POLL_S = 0.2  # how often the flight loop looks at the stop request
MIN_WINDOW = 8  # tasks kept on the cluster at least, whatever its size
WINDOW_PER_THREAD = 4  # and per worker thread: a few queued behind each running flight
MAX_BATCH = 8  # seeds of one variation in one task at most
BATCHES_PER_THREAD = 4  # batches per worker thread at least, when the campaign is that large


# -- the cluster ----------------------------------------------------------------------------------
class ClusterUnreachable(OSError):
    """The given scheduler cannot be reached."""


@contextmanager
def open_client(
    scheduler: str | None = None,
    scheduler_file: str | None = None,
    n_workers: int | None = None,
    stop: threading.Event | None = None,
) -> Iterator[Client]:
    """A Client of the given cluster, or of a new LocalCluster (one worker process per core).

    With ``stop`` set when the block ends (the campaign was interrupted), the LocalCluster's
    worker processes are given :data:`QUICK_CLOSE_S` to finish the flight they are in, not the
    nanny's default 5 s: that flight's task is cancelled, its result is not wanted."""
    for name in ("distributed", "tornado"):
        logging.getLogger(name).setLevel(logging.ERROR)  # the campaign prints its own progress
    if scheduler or scheduler_file:
        try:
            client = (
                Client(scheduler, timeout=CONNECT_TIMEOUT)
                if scheduler
                else Client(scheduler_file=scheduler_file, timeout=CONNECT_TIMEOUT)
            )
        except OSError as exc:  # refused, timed out, a bad address
            raise ClusterUnreachable(str(exc)) from None
        try:
            yield client
        finally:
            client.close()
        return
    # The worker processes ignore SIGINT (inherited across their exec): a terminal's Ctrl-C goes
    # to the whole process group, and only this process is to act on it (cancel, write, close).
    # The scheduler's HTTP server always starts (the dashboard too when bokeh is installed): on
    # any free port, so that campaigns side by side do not collide on 8787.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        cluster = LocalCluster(
            n_workers=n_workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.CRITICAL,
        )  # the workers' shutdown chatter
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        if stop is not None and stop.is_set():
            _close_workers_quickly(cluster)
        cluster.close()


def _close_workers_quickly(cluster: LocalCluster) -> None:
    async def close_all(nannies) -> None:
        await asyncio.gather(*(n.close(timeout=QUICK_CLOSE_S) for n in nannies), return_exceptions=True)

    nannies = [w for w in cluster.workers.values() if hasattr(w, "kill")]  # processes, not threads
    try:
        cluster.sync(close_all, nannies)
    except Exception:  # noqa: BLE001 - cluster.close() below closes what is left, in its own time
        pass


def dashboard_link(client: Client) -> str | None:
    """The cluster's dashboard URL, if its scheduler serves one (it needs bokeh)."""
    try:
        if not client.run_on_scheduler(lambda: importlib.util.find_spec("bokeh") is not None):
            return None
        return client.dashboard_link
    except Exception:  # noqa: BLE001 - a missing link is not worth failing a campaign for
        return None


def cluster_info(client: Client) -> dict:
    info = client.scheduler_info()
    workers = info.get("workers", {})
    return {
        "scheduler": info.get("address"),
        "workers": len(workers),
        "threads": sum(w.get("nthreads", 0) for w in workers.values()),
    }


# -- the campaign's execution -----------------------------------------------------------------------
def _wait_cancelled(client: Client, keys: list, timeout_s: float = 5.0) -> None:
    """Wait until the scheduler has acted on a cancel (``Client.cancel`` only sends it).

    Its "cancelled" report to this client follows; a future made for one of the keys before the
    report arrives would be cancelled by it (a campaign resumed by the same client, in tests).
    """

    def known(dask_scheduler, keys):  # runs on the scheduler
        return [k for k in keys if k in dask_scheduler.tasks]

    end = time.monotonic() + timeout_s
    while client.run_on_scheduler(known, keys=keys) and time.monotonic() < end:
        time.sleep(0.02)
    time.sleep(REPORT_GRACE_S)


@dataclass
class Outcome:
    """What one execution did."""

    total: int  # runs of the campaign
    skipped: int  # already in the table
    flown: int  # rows added now
    failed: int  # of them, with an error
    interrupted: bool
    wall_s: float
    errors: dict[str, int] = field(default_factory=dict)  # error text -> count (the first few)


def _threads(client: Client) -> int:
    try:
        return sum(w.get("nthreads", 0) for w in client.scheduler_info().get("workers", {}).values())
    except Exception:  # noqa: BLE001 - a count is only a size hint
        return 0


def _window(threads: int) -> int:
    """How many tasks to keep submitted at once: a few per worker thread, so that no worker
    waits for its next task while the client holds the rest back."""
    return max(MIN_WINDOW, WINDOW_PER_THREAD * threads)


def batch_size(n_runs: int, threads: int) -> int:
    """Seeds per task: up to :data:`MAX_BATCH`, while every worker thread still gets
    :data:`BATCHES_PER_THREAD` tasks of the ``n_runs``."""
    return max(1, min(MAX_BATCH, n_runs // (BATCHES_PER_THREAD * max(threads, 1))))


def batches(runs: list[Run], size: int) -> Iterator[list[Run]]:
    """``runs`` in order, cut into lists of at most ``size`` runs of one variation each."""
    chunk: list[Run] = []
    for run in runs:
        if chunk and (len(chunk) == size or run.overrides != chunk[0].overrides):
            yield chunk
            chunk = []
        chunk.append(run)
    if chunk:
        yield chunk


def batch_key(batch: list[Run]) -> str:
    """A batch's task key: its runs' ids hashed (a batch of one: ``hil-flight-<run id>``)."""
    if len(batch) == 1:
        return TASK_PREFIX + batch[0].run_id
    digest = hashlib.sha256(" ".join(r.run_id for r in batch).encode()).hexdigest()[:16]
    return f"{TASK_PREFIX}{len(batch)}-{digest}"


def _rows_of(future, batch: list[Run]) -> list[dict]:
    """The rows of a finished task, one per run of its batch: its own, or rows whose ``error``
    says why there are none."""
    if future.status == "finished":
        result = future.result()
        rows = unpack_row(result) if isinstance(result, bytes) else result
        if isinstance(rows, list) and [r.get("run_id") for r in rows] == [r.run_id for r in batch]:
            return rows
        exc: object = f"the task returned {type(rows).__name__}, not the rows of its runs"
    elif future.status == "error":  # the task raised, or Dask gave up (KilledWorker)
        exc = future.exception()
    else:
        exc = f"the task was {future.status}"
    text = error_text(exc) if isinstance(exc, BaseException) else str(exc)
    return [failed_row(r.run_id, r.seed, r.overrides, text) for r in batch]


def _register_setup(client: Client, setup: CampaignSetup, stop: threading.Event) -> None:
    """Register the workers' setup (their warm-up flights can take many seconds) while polling
    ``stop``, so that a signal meanwhile is acted on within :data:`POLL_S`, not at the end."""
    failure: list[BaseException] = []

    def register() -> None:
        try:
            client.register_plugin(setup)
        except Exception as exc:  # noqa: BLE001 - handed to the main thread below
            failure.append(exc)

    thread = threading.Thread(target=register, name="campaign-setup", daemon=True)
    thread.start()
    while thread.is_alive() and not stop.is_set():
        thread.join(POLL_S)
    if failure and not stop.is_set():
        raise failure[0]


def execute(
    client: Client,
    base: BaseFleet,
    runs: list[Run],
    table: CampaignTable,
    *,
    keep_dir: str | None = None,
    progress: Progress | None = None,
    warm: bool = True,
    task: Callable = fly,
    stop: threading.Event | None = None,
    window: int | None = None,
    batch: int | None = None,
) -> Outcome:
    """Fly every run not in ``table`` on ``client``'s cluster, adding the rows to ``table``.

    ``task`` is the flight task (``hil.campaign.worker.fly``, or a stand-in of its signature);
    the cluster runs it through ``fly_batch``, ``batch`` seeds of one variation a task (default:
    :func:`batch_size`). The tasks are submitted lazily: at most ``window`` (default: a few
    per worker thread) are on the cluster at once, and each finished one makes room for the next, so that a campaign
    of any size is a small graph on the scheduler and a small set of futures here. The table
    is flushed as it grows (``CampaignTable.due``), and at the end sorted in the campaign's
    order. ``stop`` set (by the SIGINT/SIGTERM handler of ``gcs sweep``; it is polled every
    :data:`POLL_S`) or a KeyboardInterrupt stops the campaign cleanly: nothing more is
    submitted, the tasks on the cluster are cancelled, the rows done are written, and the
    Outcome says ``interrupted``.
    """
    t0 = time.monotonic()
    order = {r.run_id: i for i, r in enumerate(runs)}
    pending_runs = [r for r in runs if r.run_id not in table.done]
    n_todo = len(pending_runs)
    outcome = Outcome(
        total=len(runs), skipped=len(runs) - n_todo, flown=0, failed=0, interrupted=False, wall_s=0.0
    )
    stop = stop or threading.Event()
    inflight: dict = {}  # future -> its batch of runs
    if progress is not None:
        progress.total, progress.t0 = n_todo, time.monotonic()

    def top_up() -> None:
        while len(inflight) < size and not stop.is_set():
            chunk = next(todo, None)
            if chunk is None:
                return
            future = client.submit(
                fly_batch,
                task,
                base.sha256,
                chunk[0].overrides,
                tuple((r.seed, r.run_id) for r in chunk),
                keep_dir,
                key=batch_key(chunk),
            )
            inflight[future] = chunk

    try:
        if n_todo:
            _register_setup(client, CampaignSetup(base, warm), stop)
        threads = _threads(client)
        size = window or _window(threads)
        todo = batches(pending_runs, batch or batch_size(n_todo, threads))
        top_up()
        while inflight and not stop.is_set():
            try:
                done = wait(list(inflight), timeout=POLL_S, return_when="FIRST_COMPLETED").done
            except TimeoutError:
                continue
            for future in done:
                rows = _rows_of(future, inflight.pop(future))
                future.release()
                for row in rows:
                    if table.add(row):
                        outcome.flown += 1
                        if row.get("error"):
                            outcome.failed += 1
                            if len(outcome.errors) < 5 or row["error"] in outcome.errors:
                                outcome.errors[row["error"]] = outcome.errors.get(row["error"], 0) + 1
                        if progress is not None:
                            progress.update(failed=bool(row.get("error")))
            if table.due():
                table.flush(order, csv=False)  # the CSV at the end: it is for people, not for resuming
            top_up()
        if stop.is_set():
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        outcome.interrupted = True
        pending = [f for f in inflight if not f.done()]
        if pending:
            try:
                client.cancel(pending)
                _wait_cancelled(client, [f.key for f in pending])
            except Exception:  # noqa: BLE001 - the cluster may be going down too
                pass
    finally:
        for f in inflight:  # the client forgets every key now, not when the futures are collected
            f.release()
        table.flush(order)
        if progress is not None:
            progress.close()
        outcome.wall_s = time.monotonic() - t0
    return outcome
