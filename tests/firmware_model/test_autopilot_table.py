"""The autopilot seam (firmware_model/autopilots/seam.py): one Protocol, one table, one signature."""

from __future__ import annotations

import ast
import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import firmware_model
from firmware_model.autopilots.seam import AVIONICS_KINDS, Autopilot
from firmware_model.firmware.servo_design import design_servo
from firmware_model.vehicle import AUTOPILOTS, InitialCondition, VehicleBatch, VehicleParams
from firmware_model.world.airframe import load_airframe
from firmware_model.world.dynamics import AirframeDynamics

AF = load_airframe()
DESIGN = design_servo(100.0, AF)
SIGNATURE = ("design", "airframe", "n", "rng", "origin_lla")
PACKAGE = Path(firmware_model.__file__).parent


def test_the_kinds_are_the_table_keys():
    assert AVIONICS_KINDS == tuple(AUTOPILOTS) == firmware_model.AVIONICS_KINDS
    assert set(AVIONICS_KINDS) == {"ideal", "fixed-servo", "emulated"}


@pytest.mark.parametrize("kind", AVIONICS_KINDS)
def test_every_kind_has_the_one_constructor_signature(kind):
    params = list(inspect.signature(AUTOPILOTS[kind]).parameters.values())
    assert tuple(p.name for p in params[: len(SIGNATURE)]) == SIGNATURE
    assert all(p.kind is p.POSITIONAL_OR_KEYWORD for p in params[: len(SIGNATURE)])
    # anything beyond the five is keyword-only and optional; no catch-all
    for p in params[len(SIGNATURE) :]:
        assert p.kind is p.KEYWORD_ONLY and p.default is not p.empty, (kind, p)
    assert not any(p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL) for p in params)


@pytest.mark.parametrize("kind", AVIONICS_KINDS)
def test_every_kind_builds_from_the_table_and_flies_a_tick(kind):
    n = 2
    dyn = AirframeDynamics(AF, n, DESIGN.dt_s, np.tile([0.0, 0.0, -100.0], (n, 1)), np.array([0.0, 1.0]))
    ap = AUTOPILOTS[kind](DESIGN, AF, n, np.random.default_rng(7), VehicleParams().origin_lla)
    assert isinstance(ap, Autopilot)
    assert isinstance(ap.reads_truth, bool)
    ap.reset(dyn.truth)
    ref = np.stack([np.full(n, AF.U0_mps), np.zeros(n), np.zeros(n), dyn.truth.euler_rad[:, 2]], axis=1)
    for _ in range(5):
        surf_cmd, surf = ap.step(dyn.truth, ref, dyn.time_s)
        dyn.step(surf)
    assert surf_cmd.shape == surf.shape == (n, 4)
    assert np.all(surf >= AF.surface_min) and np.all(surf <= AF.surface_max)
    assert ap.estimate.shape == (n, 9) and np.all(np.isfinite(ap.estimate))


def test_an_object_missing_part_of_the_contract_is_not_an_autopilot():
    class NoFix:
        estimate = np.zeros((1, 9))
        reads_truth = True

        def reset(self, truth): ...

        def step(self, truth, ref, now_s): ...

    assert not isinstance(NoFix(), Autopilot)


@pytest.mark.parametrize("kind", AVIONICS_KINDS)
def test_the_vehicle_takes_its_autopilot_from_the_table(kind):
    fleet = VehicleBatch([InitialCondition()], VehicleParams(avionics=kind), np.random.default_rng(1))
    assert type(fleet.autopilot) is AUTOPILOTS[kind]
    # a truth-fed autopilot has no GPS: the vehicle publishes an exact fix from the start;
    # the emulated one's first report comes from its own GPS, later
    assert (fleet.latest_fix(0) is not None) == fleet.autopilot.reads_truth


def _project_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return names


AUTOPILOT_FILES = sorted(
    p for p in (PACKAGE / "autopilots").glob("*.py") if p.stem not in {"__init__", "seam"}
)


def test_the_three_autopilot_files_are_found():
    assert [p.stem for p in AUTOPILOT_FILES] == ["avionics", "fixed_servo", "ideal"]


@pytest.mark.parametrize("path", AUTOPILOT_FILES, ids=lambda p: p.name)
def test_no_autopilot_imports_another(path):
    siblings = {f"firmware_model.autopilots.{p.stem}" for p in AUTOPILOT_FILES} - {
        f"firmware_model.autopilots.{path.stem}"
    }
    imported = _project_imports(path)
    assert not imported & siblings
    assert "firmware_model.autopilots.seam" not in imported and "firmware_model.vehicle" not in imported


def test_naming_the_kinds_loads_no_numerical_module():
    code = (
        "import sys; from firmware_model import AVIONICS_KINDS; "
        "print(sorted(m for m in ('numpy', 'numba', 'scipy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
