"""Shared fixtures: seeded generators, the repository root, the paper scenario run once;
and the Hypothesis settings profile every property test runs under."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parents[1]

# Property tests are deterministic by default: examples derive from each test's source (not a
# random seed) and no example database is replayed, so every run, here or in CI, draws the same
# examples; a failure prints its reproduction blob. too_slow is a wall-clock check, off so a
# loaded machine cannot fail a deterministic test. A test's own @settings(max_examples=...)
# still applies. HYPOTHESIS_PROFILE=explore draws fresh random examples for a bug hunt.
settings.register_profile(
    "deterministic",
    derandomize=True,
    max_examples=100,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "explore", max_examples=1000, deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20101)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_run():
    """The paper scenario (examples/paper-ideal.toml) flown once per test session."""
    from hil.fleet import load_fleet
    from hil.lockstep.simulation import run_lockstep

    return run_lockstep(load_fleet(ROOT / "examples" / "paper-ideal.toml"))


def pytest_collection_modifyitems(config, items):
    """Tests marked ``realtime`` race the wall clock (real processes at a speed-up, rates and
    deadlines measured in seconds): under pytest-xdist (``make test`` runs ``-n 2 --dist
    loadgroup``) they all go to one worker, so two real-time benches never share the machine's
    two cores; the other worker runs the deterministic tests beside them."""
    for item in items:
        if item.get_closest_marker("realtime") is not None:
            item.add_marker(pytest.mark.xdist_group("realtime"))
