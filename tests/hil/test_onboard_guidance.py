"""Onboard guidance in lockstep (``[guidance] where = "onboard"``): examples/paper-radio-onboard.toml
flown through the MU-2 radio model as a mesh, with a neighbour silenced for 5 s.

What is held: every vehicle holds every formation change before its time (the ground's
commander, gcs/formation_commander.py); the ground sends no setpoint; no failsafe; the true
minimum separation stays above the safety distance (wingspan + GPS relative error); while B's
radio is silent (40-45 s, the cluster phase: the closest spacing of the schedule) A and C drop
it from their repulsion sum after the 3 s neighbour timeout and take it back at its first
report, and B, which still hears them, keeps flying its own field. And the fleet file's rules:
onboard needs MAVLink frames and a mesh, and the schedule changes only what a change carries.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hil.cli.gcs import main as gcs_main
from hil.cli.link_emu import main as link_emu_main
from hil.compose import station_config
from hil.fleet import load_fleet
from hil.fleet.errors import FleetError
from hil.lockstep.simulation import run_lockstep
from hil.summary import formation_line
from link import budget as bud

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "paper-radio-onboard.toml"
SILENCE = '\n[[fault]]\nkind = "radio_silence"\nvehicle = "B"\nat_s = 40.0\nduration_s = 5.0\n'


def fleet_with(tmp_path: Path, extra: str = "", replace: tuple[str, str] | None = None, name="f.toml"):
    text = EXAMPLE.read_text()
    if replace is not None:
        assert replace[0] in text
        text = text.replace(*replace)
    path = tmp_path / name
    path.write_text(text + extra)
    return path


@pytest.fixture(scope="module")
def silenced(tmp_path_factory):
    path = fleet_with(tmp_path_factory.mktemp("onboard"), SILENCE)
    config = load_fleet(path, seed=3)
    return config, run_lockstep(config)


def test_every_change_is_held_before_its_time_and_no_setpoint_is_sent(silenced):
    config, res = silenced
    link = res.summary["link"]
    f = link["onboard"]["formation"]
    assert f["unacknowledged"] == [] and f["late"] == 0
    for name, v in f["vehicles"].items():
        held = {int(k): t for k, t in v["held_at_s"].items()}
        assert sorted(held) == [0, 1, 2]
        assert all(held[k] < f["change_times_s"][k] for k in (1, 2)), (name, held)
    assert "SET_ATTITUDE_TARGET" not in link["frames"]["tx"]
    assert all(v["setpoints_applied"] == 0 for v in link["vehicles"].values())
    assert all(v["updates"] > 900 for v in link["onboard"]["vehicles"].values())  # ~10 Hz


def test_no_failsafe_and_the_true_separation_stays_safe(silenced):
    config, res = silenced
    facts = station_config(config).facts
    safety = max(f.wingspan_m for f in facts) + max(f.gps_relative_m for f in facts)
    assert res.summary["true_min_separation_m"] >= safety
    assert all(v["failsafe_engaged"] == 0 for v in res.summary["link"]["vehicles"].values())


def test_dropping_the_silent_neighbour_from_the_sum_is_what_costs_separation(silenced, tmp_path):
    """The example holds a lost neighbour in the repulsion sum, predicted, for 30 s; dropped at
    its 3 s timeout instead, the same silence brings the vehicles closer (seed 3: 3.36 m held,
    below the 3.15 m safety distance dropped; docs/results/paper-radio-onboard.md)."""
    _config, held = silenced
    path = fleet_with(tmp_path, SILENCE, replace=("neighbour_hold_s = 30.0", "neighbour_hold_s = 3.0"))
    dropped = run_lockstep(load_fleet(path, seed=3))
    assert dropped.summary["true_min_separation_m"] < held.summary["true_min_separation_m"] - 0.3


def test_a_silent_neighbour_is_lost_and_comes_back(silenced):
    _config, res = silenced
    link = res.summary["link"]
    assert link["silenced_bytes"]["B"] > 0 and link["silenced_bytes"]["A"] == 0
    nb = link["onboard"]["vehicles"]
    for name in ("A", "C"):
        assert nb[name]["neighbour_dropouts"] >= 1 and nb[name]["neighbour_returns"] >= 1, (name, nb[name])
        assert nb[name]["no_neighbours"] == 0  # the other neighbour stays: it flies on
    assert nb["B"]["no_neighbours"] == 0  # B hears the others throughout
    ts = res.timeseries
    during = (ts["t_s"] > 40.0) & (ts["t_s"] < 45.0)
    assert np.all(np.isfinite(ts["cmd_U_mps"][during]))


def test_onboard_needs_frames_and_a_mesh(tmp_path):
    with pytest.raises(FleetError, match='topology: must be "mesh"'):
        load_fleet(fleet_with(tmp_path, replace=('topology = "mesh"', 'topology = "star"')))
    with pytest.raises(FleetError, match="needs MAVLink frames"):
        load_fleet(fleet_with(tmp_path, replace=('mode = "radio"', 'mode = "direct"')))
    with pytest.raises(FleetError, match="SET_ATTITUDE_TARGET: must not be given"):
        load_fleet(
            fleet_with(tmp_path, replace=("uplink = {}", 'uplink = { SET_ATTITUDE_TARGET = "guidance" }'))
        )


def test_the_schedule_may_change_only_what_a_change_carries(tmp_path):
    with pytest.raises(FleetError, match="C_h: cannot change in flight"):
        load_fleet(
            fleet_with(tmp_path, replace=("at_s = 30.0\nrho_d = 0.0", "at_s = 30.0\nrho_d = 0.0\nC_h = 1.0"))
        )
    config = load_fleet(
        fleet_with(tmp_path, replace=("at_s = 30.0\nrho_d = 0.0", "at_s = 30.0\nrho_d = 0.0\nmu = 0.1"))
    )
    assert config.guidance_where == "onboard" and config.link.budget.onboard
    assert config.link.budget.uplink == {}


def test_the_budget_and_the_check_know_onboard_guidance(capsys):
    assert link_emu_main(["budget", "--fleet", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    assert "Largest report rate with the modelled overheads" in out
    assert "Onboard guidance loop: neighbours' reports at 1 Hz" in out
    paper = load_fleet(ROOT / "examples" / "paper-radio.toml").link.budget
    onboard = load_fleet(EXAMPLE).link.budget
    assert bud.compute(onboard).utilisation < bud.compute(paper).utilisation  # no setpoints
    assert gcs_main(["check", "--fleet", str(EXAMPLE), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    names = [c["name"] for c in doc["checks"]]
    assert any(n.startswith("onboard attraction loop") for n in names)
    assert any(n.startswith("onboard repulsion loop") for n in names)
    assert doc["loop"]["command_latency_s"] == 0.0 and doc["loop"]["hold_s"] == pytest.approx(0.1)
    # the delay asked of the neighbours' reports alone: C_h = 2 has no margin there
    assert doc["loop"]["phase_margin_deg"] < 0 < doc["loop"]["onboard"]["own_state"]["phase_margin_deg"]


def test_the_run_table_shows_who_has_not_acknowledged():
    onboard = {
        "formation": {"changes": 3, "unacknowledged": [["B", 2]], "late": 0, "separation_alarms": 0},
        "vehicles": {"A": {"neighbour_dropouts": 0}, "B": {"neighbour_dropouts": 1}},
    }
    line = formation_line(onboard)
    assert "NOT acknowledged: B change 2" in line and "neighbour dropouts A 0, B 1" in line
    onboard["formation"]["unacknowledged"] = []
    assert "every vehicle holds every change" in formation_line(onboard)


def test_the_bench_screen_shows_each_vehicles_changes_held_instead_of_a_setpoint_latency():
    """Under onboard guidance the ground sends no setpoint, so the bench screen's last figure is
    how many formation changes each vehicle has acknowledged (hil/bench/view.py, screen.py)."""
    import io

    from rich.console import Console

    from hil.bench.screen import BenchScreen

    def view(changes, held, latency):
        run = {
            "station_s": 12.0,
            "t_form_s": 12.0,
            "phase": 0,
            "rho_d": 5.0,
            "duration_s": 120.0,
            "speedup": 1.0,
            "channel_utilisation": 0.45,
            "collisions": 0,
            "min_separation_m": 4.8,
            "safety_m": 3.15,
            "alarms": 0,
            "changes": changes,
        }
        row = dict.fromkeys(
            ("age_s", "rho_err_m", "shape_err_m", "shape_h_m", "U_mps", "phi_deg", "psi_deg"), 0.5
        )
        vehicles = [
            dict(row, name=n, link="LIVE", mode="GUIDED", changes_held=h, setpoint_latency_s=latency)
            for n, h in zip("AB", held)
        ]
        return {"fleet": "f", "run": run, "vehicles": vehicles, "alarm_lines": []}

    line = BenchScreen.line(view(3, (3, 1), None))
    assert "A LIVE GUIDED" in line and "held 3/3" in line and "held 1/3" in line and "lat" not in line
    assert "lat 0.475s" in BenchScreen.line(view(None, (None, None), 0.475))
    out = io.StringIO()
    Console(file=out, width=200).print(BenchScreen.render(view(3, (3, 1), None)))
    assert "changes held" in out.getvalue() and "1/3" in out.getvalue()
