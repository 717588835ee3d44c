"""Shared fixtures: seeded generators, the repository root, the paper scenario run once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20101)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def paper_run():
    """The paper scenario (examples/paper-ideal.toml) flown once per test session."""
    from hil.fleet_file import load_fleet
    from hil.lockstep.simulation import run_lockstep

    return run_lockstep(load_fleet(ROOT / "examples" / "paper-ideal.toml"))
