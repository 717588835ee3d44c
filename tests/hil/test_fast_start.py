"""A single lockstep flight imports only what it needs: not python-control (its servo gains come
from the design cache), not the campaign stack (dask, distributed, pyarrow: ``gcs sweep``'s),
not matplotlib (``--no-figures``); and a flight with a cold design cache and one with a warm
cache write the same time series, bit for bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from link import design_cache

# scipy.optimize and scipy.special: the safety distance's root-find, needless for a fleet with no GPS error
HEAVY = (
    "control",
    "dask",
    "distributed",
    "pyarrow",
    "matplotlib",
    "hil.campaign",
    "scipy.signal",
    "scipy.optimize",
    "scipy.special",
)

_FLY = """
import json, sys
from hil.cli.gcs import main
code = main(["--lockstep", "--no-figures", "--quiet", "--force", "--out", sys.argv[1]])
print(json.dumps({"code": int(code), "modules": sorted(sys.modules)}))
"""


def _fly(out, cache):
    env = {**os.environ, design_cache.CACHE_ENV: str(cache), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-c", _FLY, str(out)], capture_output=True, text=True, env=env, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["code"] == 0
    return {m for m in report["modules"] if any(m == h or m.startswith(h + ".") for h in HEAVY)}


def test_a_warm_lockstep_flight_imports_no_design_campaign_or_plot_stack(tmp_path):
    cache = tmp_path / "cache"
    cold = _fly(tmp_path / "cold", cache)
    assert "control" in cold  # the cold cache designed the servos with python-control
    warm = _fly(tmp_path / "warm", cache)
    assert warm == set(), f"a single flight imported {sorted(warm)}"
    with (
        np.load(tmp_path / "cold" / "timeseries.npz") as a,
        np.load(tmp_path / "warm" / "timeseries.npz") as b,
    ):
        assert a.files == b.files
        for name in a.files:
            assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name
