"""Campaigns (``gcs sweep``): many seeded lockstep flights of fleet variations, on Dask, into one
table and its plots.

- ``spec.py``: what to fly: the base fleet, ``--set KEY=SPEC`` variations (values, ranges,
  distributions), ``--seeds``, ``--sample``, the campaign TOML file; the runs, each with its id.
- ``worker.py``: what runs on a Dask worker: its one-off setup (a WorkerPlugin) and the flight
  task, a pure function of (base fleet, variation, seed).
- ``run.py``: how it is flown: the cluster (a LocalCluster by default, or an existing one), the
  tasks, failures, Ctrl-C, resume.
- ``progress.py``: the progress line (runs done, runs per minute, ETA), drawn by ``rich.progress``
  on a terminal.
- ``table.py``: the table (Parquet + CSV), one row per run, ``summary.json`` flattened.
- ``record.py``: ``campaign.json`` (base fleet, variations, seeds, version, commit, machine).
- ``plots.py``: each metric against each varied key, drawn from the table alone.

The ``gcs sweep`` arguments and entry point are ``hil/cli/sweep.py``: the command lines sit
above what they start, and nothing here imports them.
"""
