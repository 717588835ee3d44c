"""The example fleets (``examples/``), each loaded, preflighted and flown.

Per example: the file loads through the one schema; ``gcs check --json`` (the command, run
in-process) gives the verdicts the file's header promises; a lockstep flight meets the figure
the docs state for it (docs/guide/fleet-file.md, "Example fleets"). The figures are measured in the rotated formation frame of Eq. 7
(``r' = R r``, ``R = gcs.dcm.dcm(euler_deg)``) from the run's true positions:

- ``tilted-ring.toml``: at the end of the tilt every vehicle is on the 10 m ring (|l - 10| and
  |z'| within 0.1 m) and the ring is really tilted (the vehicles' altitudes span more than 9 m);
- ``line.toml``: at each phase's end every vehicle is within 0.1 m of the line x' = rho_d, none
  closer than 3 m to another over the run;
- ``split-rings.toml``: mu > mu* in the preflight, and at the end three vehicles within 0.05 m
  of the inner minimum ring and three of the outer one, each on the side it started;
- ``real-airframe.toml``: R is external (gcs_url, profile "ardupilot"), A and B emulated; the
  first 30 s in lockstep (all emulated) put every vehicle within 1 m of the 10 m ring. The
  mixed path itself (the bench spawning A and B behind link-emu, R connected as given to an
  emulator started by hand on a pty) is the e2e test at the end.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.dcm import dcm
from hil.cli.gcs import main as gcs_main
from hil.fleet import load_fleet
from hil.lockstep.simulation import run_lockstep
from tests.e2e.procs import read_lines

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def check_json(name: str, capsys) -> tuple[int, dict]:
    """``gcs check --fleet examples/NAME --json``: its exit code and its document."""
    capsys.readouterr()
    code = gcs_main(["check", "--fleet", str(EXAMPLES / name), "--json"])
    return code, json.loads(capsys.readouterr().out)


def frame_at(result, t_s: float, euler_deg) -> tuple[np.ndarray, np.ndarray]:
    """(r' per vehicle (n, 3), altitude per vehicle (n,)) at the last sample at or before t_s."""
    ts = result.timeseries
    i = int(np.searchsorted(ts["t_s"], t_s + 1e-9)) - 1
    rel = ts["pos_ned_m"][i] - ts["centre_ned_m"][i]
    return rel @ dcm(euler_deg).T, -ts["pos_ned_m"][i, :, 2]


def phase_end(result, index: int) -> float:
    return result.summary["phases"][index]["last_sample_s"]


# -- tilted ring ------------------------------------------------------------------------------------
def test_tilted_ring_holds_a_tilted_ring(capsys):
    code, doc = check_json("tilted-ring.toml", capsys)
    assert code == 0 and doc["pass"], [c for c in doc["checks"] if not c["pass"]]
    config = load_fleet(EXAMPLES / "tilted-ring.toml")
    assert [p.pattern.euler_deg for p in config.phases] == [(0.0, 0.0, 0.0), (30.0, 20.0, 0.0)]
    result = run_lockstep(config)  # 40 s, ideal avionics: about 0.5 s of flight
    rp, alt = frame_at(result, phase_end(result, 1), (30.0, 20.0, 0.0))
    ring_err = np.abs(np.hypot(rp[:, 0], rp[:, 1]) - 10.0)
    assert ring_err.max() < 0.1, ring_err
    assert np.abs(rp[:, 2]).max() < 0.1, rp[:, 2]  # in the tilted plane
    assert alt.max() - alt.min() > 9.0, alt  # flat, they were all at 100 m
    assert result.summary["true_min_separation_m"] > 5.0


# -- paper radio with faults -----------------------------------------------------------------------
def test_paper_radio_faults_flies_its_fault_script():
    """examples/paper-radio-faults.toml: the summary says what each fault did (hil/fault_report.py)."""
    config = load_fleet(EXAMPLES / "paper-radio-faults.toml")
    assert [(f.kind, f.at_s, f.end_s, f.vehicle) for f in config.faults] == [
        ("radio_outage", 40.0, 45.0, None),
        ("gps_dropout", 75.0, 85.0, "B"),
    ]
    result = run_lockstep(config)
    outage, dropout = result.summary["faults"]
    assert outage["packets_lost"] > 0
    assert {n: v["failsafes"] for n, v in outage["vehicles"].items()} == {"A": 1, "B": 1, "C": 1}
    for v in outage["vehicles"].values():
        t_stale, state = v["link_states"][0]
        assert state == "STALE" and 40.0 < t_stale < 45.0
        assert v["link_states"][-1][1] == "LIVE" and v["link_states"][-1][0] < 45.0 + 2.0
    states = [s for _t, s in dropout["link_states"]]
    assert states == ["STALE", "LIVE"] and 75.0 < dropout["link_states"][0][0] < 75.0 + 3.5
    assert result.summary["true_min_separation_m"] > 1.47  # the safety distance (gcs check)


# -- line ------------------------------------------------------------------------------------------
def test_line_holds_each_line(capsys):
    code, doc = check_json("line.toml", capsys)
    assert code == 0 and doc["pass"], [c for c in doc["checks"] if not c["pass"]]
    assert {ph["field"]["stationary_sets"][0]["shape"] for ph in doc["phases"]} == {"line"}
    config = load_fleet(EXAMPLES / "line.toml")
    assert config.phases[0].pattern.T == (0.0, 1.0)
    result = run_lockstep(config)  # 45 s, ideal avionics
    for k, ph in enumerate(config.phases):
        rp, _ = frame_at(result, phase_end(result, k), ph.pattern.euler_deg)
        off_line = np.abs(rp[:, 0] - ph.pattern.rho_d)
        assert off_line.max() < 0.1, (k, off_line)
    assert result.summary["true_min_separation_m"] > 3.0


# -- split rings -----------------------------------------------------------------------------------
def test_split_rings_end_on_two_rings(capsys):
    code, doc = check_json("split-rings.toml", capsys)
    assert code == 0 and doc["pass"], [c for c in doc["checks"] if not c["pass"]]
    field = doc["phases"][0]["field"]
    assert doc["phases"][0]["pattern"]["mu"] > field["mu_star"] == 8.0
    assert field["regime"] == "split"
    rings = sorted(
        s["rho_m"] for s in field["stationary_sets"] if s["shape"] == "ring" and s["kind"] == "min"
    )
    assert len(rings) == 2 and rings[0] < 10.0 < rings[1]
    config = load_fleet(EXAMPLES / "split-rings.toml")
    result = run_lockstep(config)  # 30 s, ideal avionics
    rp, _ = frame_at(result, phase_end(result, 0), (0.0, 0.0, 0.0))
    radius = np.hypot(rp[:, 0], rp[:, 1])
    started = np.array([np.hypot(*v.offset_m[:2]) for v in config.vehicles])
    inner = started < 10.0
    assert inner.sum() == 3
    assert np.abs(radius[inner] - rings[0]).max() < 0.05, radius
    assert np.abs(radius[~inner] - rings[1]).max() < 0.05, radius


# -- one real airframe ------------------------------------------------------------------------------
def test_real_airframe_fleet_mixes_one_external_vehicle(capsys):
    code, doc = check_json("real-airframe.toml", capsys)
    assert code == 0 and doc["pass"], [c for c in doc["checks"] if not c["pass"]]
    config = load_fleet(EXAMPLES / "real-airframe.toml")
    by_name = {v.name: v for v in config.vehicles}
    assert by_name["R"].gcs_url.startswith("serial:") and by_name["R"].command_profile == "ardupilot"
    assert all(by_name[n].gcs_url is None and by_name[n].command_profile == "paper" for n in "AB")
    assert config.link.mode == "radio"
    # lockstep: every vehicle emulated, R under its ardupilot profile; the first phase (30 s; the run must outlast the phase change at 30 s)
    result = run_lockstep(load_fleet(EXAMPLES / "real-airframe.toml", overrides={"fleet.duration_s": 30.25}))
    ph = result.summary["phases"][0]
    assert ph["complete"] and ph["max_abs_radius_error_m_at_end"] < 1.0, ph["radius_error_m_at_end"]
    assert result.summary["link"]["achieved_guidance_rate_hz"] == pytest.approx(4.0, rel=0.02)


def only_vehicle(text: str, name: str) -> str:
    """The fleet file's text with every [[vehicle]] table but ``name``'s removed."""
    parts = re.split(r"(?m)^(?=\[\[vehicle\]\]|\[link\])", text)
    keep = [
        p
        for p in parts
        if not p.startswith("[[vehicle]]") or re.search(rf'(?m)^name = "{re.escape(name)}"', p)
    ]
    return "".join(keep)


@pytest.fixture(scope="module")
def mixed_bench(tmp_path_factory):
    """The mixed path, flown once: an emulator for R started by hand on a pty stands in for the
    aircraft; the bench spawns A and B behind link-emu and connects R as given (--connect).
    Returns (the bench's summary.json, R's firmware-model summary, R's device)."""
    tmp_path = tmp_path_factory.mktemp("mixed")
    r_only = tmp_path / "R-only.toml"
    r_only.write_text(only_vehicle((EXAMPLES / "real-airframe.toml").read_text(), "R"))
    fm = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli.firmware_model",
            "--fleet",
            str(r_only),
            "--connect",
            "pty:",
            "--speedup",
            "4",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
    )
    try:
        [line] = read_lines(fm, 1, timeout_s=180.0)
        name, device = line.split()
        assert name == "R" and device.startswith("/dev/")
        out = tmp_path / "out"
        bench = subprocess.run(
            [
                sys.executable,
                "-m",
                "hil.cli.gcs",
                "--fleet",
                str(EXAMPLES / "real-airframe.toml"),
                "--speedup",
                "4",
                "--duration",
                "40",
                "--connect",
                f"R=serial:{device}?baud=57600",
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=tmp_path,
        )
    finally:
        fm.terminate()
        _, fm_err = fm.communicate(timeout=30)
        fm.stdout.close()
        fm.stderr.close()
    assert bench.returncode == 0, bench.stdout[-3000:] + bench.stderr[-3000:]
    fm_summary = json.loads(fm_err.decode().rsplit("summary ", 1)[1].splitlines()[0])
    return json.loads((out / "summary.json").read_text()), fm_summary, device


@pytest.mark.e2e
@pytest.mark.realtime
def test_real_airframe_mixed_bench_flies_the_external_vehicle(mixed_bench):
    summary, fm_summary, device = mixed_bench
    assert summary["bench"]["spawned"] == ["A", "B"] and summary["bench"]["radio"] is True
    assert summary["bench"]["connected"] == {"R": f"serial:{device}?baud=57600"}
    updates = summary["link"]["guidance_updates"]
    # 40 s at 4 Hz is 160; the station's start-up (its warm-up and shape targets, after the
    # bench's epoch: hil/bench/session.py) and the engagement take a varying share of it
    assert updates >= 20
    # R, emulated by hand, applied the station's setpoints in GUIDED (its own summary on stderr)
    [r_counters] = fm_summary["counters"]
    assert r_counters["setpoints_applied"] >= 0.9 * updates, (r_counters, updates)
    assert r_counters["setpoint_not_guided"] == 0 and r_counters["bad_setpoints"] == 0
    # A and B, spawned, applied theirs too (the bench's firmware-model counters)
    for n in "AB":
        assert summary["link"]["vehicles"][n]["setpoints_applied"] >= 0.9 * updates, summary["link"][
            "vehicles"
        ][n]


@pytest.mark.e2e
@pytest.mark.realtime
def test_real_airframe_mixed_bench_keeps_the_benchs_formation_epoch(mixed_bench):
    summary, _, _ = mixed_bench
    assert abs(summary["formation_epoch_s"]) < 1.0, summary["formation_epoch_s"]
