"""``gcs sweep``: fly a campaign of fleet variations times seeds, into one table and its plots.

    gcs sweep [--fleet FILE] [--campaign FILE] [--set KEY=SPEC ...] [--seeds SPEC]
              [--sample N] [--sample-seed S] [--out DIR]
              [--scheduler tcp://HOST:PORT | --scheduler-file FILE] [--workers N]
              [--keep-runs] [--retry-failed] [--no-plots] [--dry-run] [--max-flights N]

Also ``python -m hil.cli.sweep ...``. The grammar of ``--set`` and ``--seeds`` and the
campaign file are in ``hil/campaign/spec.py``. Every variation is applied to the base fleet and
checked with the fleet schema before anything flies; a bad one is one line naming the file, the
key, the problem and the variation, and exit code 2. So is a campaign of more flights than
``--max-flights`` (default 10 000, at most 1 000 000), counted from the specs before any run
list is built, and ``--dry-run`` too. Then the runs not yet in ``OUT/table.parquet``
fly on Dask (``hil/campaign/run.py``, ``hil/campaign/worker.py``). The folder gets ``table.parquet``, ``table.csv``
(``hil/campaign/table.py``), ``campaign.json`` (``hil/campaign/record.py``), ``plots/``
(``hil/campaign/plots.py``) and, with ``--keep-runs``, ``runs/RUN_ID/`` (each run's
``summary.json``, time series, ``telemetry.tlog``). Exit code 0 when every run has a row (failed
runs included: their ``error`` says why), 130 when stopped by Ctrl-C or SIGTERM (the rows done
are kept; the same command resumes). A signal while flying stops the submitting within
``hil.campaign.run.POLL_S``, cancels the tasks on the cluster, writes the rows done and closes
the cluster; one during the cluster's start stops the campaign as soon as the cluster is up (a
half-started LocalCluster cannot be closed cleanly); a second signal stops at once.

``hil/cli/gcs.py`` wires :func:`add_sweep_arguments` and :func:`sweep_main` in as the ``sweep``
subcommand (the table ``COMMANDS``). The campaign itself (spec, runs on Dask, table, plots) is
``hil/campaign``, which knows nothing of command lines; this is its command line.
"""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

from hil.campaign.record import (
    CampaignMismatch,
    check_same_campaign,
    new_record,
    read_record,
    utc_now,
    write_record,
)
from hil.campaign.spec import (
    DEFAULT_MAX_FLIGHTS,
    MAX_FLIGHTS,
    MAX_SEED,
    BaseFleet,
    SpecError,
    campaign_size,
    merge_variations,
    parse_seeds,
    parse_set,
    points,
    read_campaign_file,
    runs,
)
from hil.cli.common import CliParser, fail, guarded, number
from hil.exit_codes import ExitCode
from hil.fleet import FleetError

PROG = "gcs sweep"
SWEEP_HELP = "fly a campaign: fleet variations x seeds on Dask, into one table (Parquet, CSV) and its plots"

SHOW_ERRORS = 3
MAX_WORKERS = 1024  # LocalCluster processes on one machine


def add_sweep_arguments(ap) -> None:
    """The ``gcs sweep`` options, on ``ap`` (an argparse parser or subparser)."""
    ap.add_argument(
        "--fleet",
        metavar="FILE",
        help="the base fleet file (default: the campaign file's fleet, else the embedded paper scenario)",
    )
    ap.add_argument(
        "--campaign",
        metavar="FILE",
        help="a campaign file (TOML: fleet, seeds, sample, sample_seed, out, [set]); options add to it",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=SPEC",
        dest="variations",
        help="vary a dotted fleet key (repeatable): V1,V2,... | A:B:linN | A:B:logN | "
        "uniform(A,B) | loguniform(A,B) | normal(MU,SIGMA) | randint(A,B) | choice(V1,...); "
        "KEY+KEY2=... gives several keys one value",
    )
    ap.add_argument("--seeds", metavar="SPEC", help="seeds: 1-100, 1,5,9 or both (default: the fleet's seed)")
    ap.add_argument(
        "--sample",
        type=number(int, ge=1, le=MAX_FLIGHTS),
        metavar="N",
        help="draw N points from the distributions (times the value lists, times the seeds)",
    )
    ap.add_argument(
        "--sample-seed",
        type=number(int, ge=0, le=MAX_SEED),
        metavar="S",
        help="seed of the draws (default 0)",
    )
    ap.add_argument(
        "--max-flights",
        type=number(int, ge=1, le=MAX_FLIGHTS),
        default=DEFAULT_MAX_FLIGHTS,
        metavar="N",
        help=f"refuse a campaign of more than N flights (points x seeds), --dry-run too "
        f"(default {DEFAULT_MAX_FLIGHTS})",
    )
    ap.add_argument("--out", metavar="DIR", help="campaign folder (default: out/sweep-<fleet name>)")
    where = ap.add_argument_group("where it flies (default: a LocalCluster, one worker process per core)")
    where.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="the scheduler of an existing Dask cluster"
    )
    where.add_argument(
        "--scheduler-file", metavar="FILE", help="the scheduler file of an existing Dask cluster"
    )
    where.add_argument(
        "--workers",
        type=number(int, ge=1, le=MAX_WORKERS),
        metavar="N",
        help="LocalCluster worker processes (default: the cores)",
    )
    ap.add_argument(
        "--keep-runs",
        action="store_true",
        help="write each run's folder in OUT/runs/ (off: 10 000 run folders are many files)",
    )
    ap.add_argument("--retry-failed", action="store_true", help="fly again the runs whose row has an error")
    ap.add_argument(
        "--no-plots", action="store_true", help="skip the plots (python -m hil.campaign.plots OUT draws them)"
    )
    ap.add_argument(
        "--dry-run", action="store_true", help="check every variation, print the runs, fly nothing"
    )
    ap.add_argument(
        "--progress-interval",
        type=number(ge=0.01, le=3600),
        default=10.0,
        metavar="S",
        help="seconds between progress lines when stderr is not a terminal (default 10)",
    )
    ap.add_argument("--quiet", "-q", action="store_true", help="print only errors")


def _describe(point: dict) -> str:
    return ", ".join(f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}" for k, v in point.items())


def _check_points(base: BaseFleet, pts: list[dict]) -> None:
    """Every variation applied and checked with the fleet schema; the first bad one raises."""
    for point in pts:
        try:
            base.config(point)
        except FleetError as exc:
            raise FleetError(
                exc.source, exc.key, f"{exc.problem} (variation {_describe(point)})", exc.line
            ) from None


@contextmanager
def _stop_on_signals(stop: threading.Event):
    """SIGINT and SIGTERM set ``stop``: the flight loop polls it (``hil.campaign.run.execute``)
    and stops cleanly; a second signal raises KeyboardInterrupt at once (the user insists)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):  # noqa: ARG001 - the signal module's signature
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler_before in old.items():
            signal.signal(sig, handler_before)


def sweep_main(args) -> int:
    """``gcs sweep``: check everything, then fly what the table lacks."""
    try:
        return _sweep(args)
    except KeyboardInterrupt:  # before the flights (checking, starting the cluster) or after them
        print(f"{PROG}: interrupted", file=sys.stderr, flush=True)
        return ExitCode.INTERRUPTED


def _sweep(args) -> int:
    if args.scheduler and args.scheduler_file:
        raise fail(PROG, "give --scheduler or --scheduler-file, not both")
    if args.workers and (args.scheduler or args.scheduler_file):
        raise fail(PROG, "--workers sizes the LocalCluster; an existing cluster has its own workers")
    if args.scheduler_file and not Path(args.scheduler_file).is_file():
        raise fail(
            PROG,
            f"argument --scheduler-file: {args.scheduler_file} is not a file "
            "(dask scheduler --scheduler-file FILE writes it)",
        )
    limit = args.max_flights
    try:
        cf = read_campaign_file(args.campaign, limit) if args.campaign else None
        base = BaseFleet.read(args.fleet or (cf.fleet if cf else None))
        variations = merge_variations(
            cf.variations if cf else (), tuple(parse_set(s, limit) for s in args.variations)
        )
        seeds = (
            parse_seeds(args.seeds, limit=limit) if args.seeds else (cf.seeds if cf and cf.seeds else None)
        )
        sample = args.sample if args.sample is not None else (cf.sample if cf else None)
        sample_seed = (
            args.sample_seed if args.sample_seed is not None else ((cf.sample_seed if cf else None) or 0)
        )
        n_flights = campaign_size(variations, sample, len(seeds) if seeds else 1)
        if n_flights > limit:
            raise SpecError(
                f"the campaign is {n_flights} flights (points x seeds), more than --max-flights "
                f"{limit}: narrow it, or raise --max-flights (at most {MAX_FLIGHTS})"
            )
        pts = points(variations, sample, sample_seed)
    except SpecError as exc:
        raise fail(PROG, str(exc)) from None
    base_config = base.config({})
    seeds = seeds or (base_config.seed,)
    _check_points(base, pts)
    varied = [k for v in variations for k in v.keys]
    campaign_runs = runs(base.sha256, pts, seeds)
    out = Path(args.out or (cf.out if cf and cf.out else None) or Path("out") / f"sweep-{base_config.name}")
    if out.exists() and not out.is_dir():
        raise fail(PROG, f"argument --out: {out} exists and is not a folder")
    try:
        previous = read_record(out)
        check_same_campaign(previous, out, base.sha256, varied)
    except CampaignMismatch as exc:
        raise fail(PROG, str(exc)) from None
    say = (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, flush=True))
    say(
        f"{PROG}: {base.source}: {len(pts)} variation{'s' * (len(pts) != 1)} x {len(seeds)} "
        f"seed{'s' * (len(seeds) != 1)} = {len(campaign_runs)} runs, all checked"
    )
    if args.dry_run:
        for r in campaign_runs[:20]:
            say(f"  {r.run_id} seed {r.seed}" + (f": {_describe(dict(r.overrides))}" if r.overrides else ""))
        if len(campaign_runs) > 20:
            say(f"  ... and {len(campaign_runs) - 20} more")
        return ExitCode.OK

    # Dask, pyarrow and the models come after the checks, so that --help and bad input answer at once.
    from hil.campaign.progress import Progress
    from hil.campaign.run import ClusterUnreachable, cluster_info, dashboard_link, execute, open_client
    from hil.campaign.table import CSV, PARQUET, CampaignTable

    record = new_record(
        base=base,
        variations=variations,
        sample=sample,
        sample_seed=sample_seed,
        seeds=seeds,
        n_runs=len(campaign_runs),
        varied=varied,
        command=sys.argv,
        previous=previous,
    )
    table = CampaignTable(out, varied, drop_failed=args.retry_failed)
    keep_dir = str((out / "runs").resolve()) if args.keep_runs else None
    progress = (
        None if args.quiet else Progress(len(campaign_runs), interval_s=args.progress_interval, prog=PROG)
    )
    stop = threading.Event()
    try:
        with (
            _stop_on_signals(stop),
            open_client(args.scheduler, args.scheduler_file, args.workers, stop) as client,
        ):
            record["cluster"] = info = cluster_info(client)
            write_record(out, record)
            link = dashboard_link(client)
            say(
                f"{PROG}: cluster {info['scheduler']}: {info['workers']} workers, {info['threads']} threads"
                + (f"; dashboard {link}" if link else "")
            )
            outcome = execute(
                client, base, campaign_runs, table, keep_dir=keep_dir, progress=progress, stop=stop
            )
    except ClusterUnreachable as exc:
        raise fail(PROG, f"cannot reach the cluster: {exc}") from None
    record["finished_utc"] = utc_now()
    record["outcome"] = {
        "skipped": outcome.skipped,
        "flown": outcome.flown,
        "failed": outcome.failed,
        "interrupted": outcome.interrupted,
        "wall_s": round(outcome.wall_s, 3),
        "rows": table.n_rows,
    }
    write_record(out, record)
    rate = outcome.flown / outcome.wall_s * 60.0 if outcome.wall_s > 0 else 0.0
    say(
        f"{PROG}: {outcome.flown} runs flown ({outcome.failed} failed), {outcome.skipped} already in the table, "
        f"in {outcome.wall_s:.1f} s ({rate:.0f} runs/min)"
    )
    for text, count in list(outcome.errors.items())[:SHOW_ERRORS]:
        say(f"  {count} x {text[:300]}")
    if outcome.interrupted:
        print(
            f"{PROG}: interrupted; {table.n_rows} rows in {out / PARQUET}; the same command resumes",
            file=sys.stderr,
            flush=True,
        )
        return ExitCode.INTERRUPTED
    written = [PARQUET, CSV, "campaign.json"]
    if not args.no_plots and table.n_rows:
        from hil.campaign.plots import plot_campaign  # matplotlib: only when drawing

        plot_campaign(out)
        written.append("plots/")
    if keep_dir:
        written.append("runs/")
    say(f"wrote {out}/ ({', '.join(written)})")
    return ExitCode.OK


def main(argv: list[str] | None = None) -> int:
    ap = CliParser(
        prog=PROG,
        description=SWEEP_HELP[:1].upper() + SWEEP_HELP[1:] + ". Every variation is "
        "checked before anything flies; runs already in OUT/table.parquet are skipped.",
    )
    add_sweep_arguments(ap)
    return guarded(PROG, lambda: sweep_main(ap.parse_args(sys.argv[1:] if argv is None else argv)))


if __name__ == "__main__":
    raise SystemExit(main())
