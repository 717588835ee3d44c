"""One fleet, flown in lockstep and in real time, gives one summary schema and the same flight.

The fleet is the paper scenario through MAVLink bytes on an ideal link (``[link] mode =
"mavlink"``): in lockstep the frames cross a perfect pipe on the virtual clock; in real time
``gcs`` and ``firmware-model`` are separate processes on loopback UDP at ``--speedup 2``. Both
runs fly the same vehicles (same seed, same start), the same 5 Hz GPS fixes and 50 Hz guidance.

Bounds, and why. What differs between the two runs is only *when* things happen:

- in real time the station's 50 Hz updates fall at an arbitrary phase against the vehicles'
  100 Hz loop (up to one loop period, 10 ms, later or earlier than in lockstep), and each
  setpoint reaches the vehicle after the loopback transit and the receiving process's next
  turn (measured below 1 ms of wall time, i.e. < 2 ms of station time at speedup 2; at 4x a CI machine running the rest of the suite beside it fell a few updates short of 50 Hz);
- the formation clock is tied to the vehicles' boot through the clock-offset estimate
  (``gcs/ground_endpoint.py``), exact in lockstep, good to about a millisecond on loopback;
- the vehicles keep real time (no slip of their loop; checked: a slip moves the vehicles'
  clock against the formation's by the slip itself, e.g. 0.33 s made the 20 m ring end 0.66 m
  off on a machine loaded by other work);
- the real-time figures are the station's view (reports dead-reckoned to each update) where
  the lockstep figures are truth: with exact 5 Hz fixes (ideal avionics, 1 cm / 1e-7 deg
  quantisation) dead reckoning a vehicle turning at up to 0.4 rad/s at 12.5 m/s over up to
  0.2 s is off by at most 1/2 V w tau^2 = 0.10 m.

- guidance starts at the first update after every vehicle has reported, and the 5 Hz fix
  epochs fall at an arbitrary phase of the station's update grid in real time: the start can
  differ by up to one fix period, 0.2 s.

A timing offset dt moves a vehicle flying at 12.5 m/s by 12.5 dt along track: 10-15 ms is
0.13-0.19 m. The ring phases converge (the field is contracting in rho), so such offsets do
not grow; but a ring still converging at its phase's end (the 20 m ring: the field's radial
speed is bounded by C_h = 2 m/s, so it arrives just in time) changes its end-of-phase error by
up to 2 m/s times the start offset: 0.4 m for 0.2 s. So the end-of-phase radius errors must
agree within 0.5 m (0.4 m start-up + 0.1 m view); measured 0.18 and 0.35 m in two runs. The cluster phase ends with the vehicles 0.6-0.7 m from the centre in a slowly
rotating triangle whose orientation depends on the history, but the distance from the centre
is set by the field's equilibrium: within 0.5 m too. The minimum separation happens during the
cluster's convergence, where small offsets change the closest approach: within 0.25 m. The
two runs must pass and fail the same ring and cluster checks wherever the lockstep figure is
farther than 0.5 m from the check's tolerance (the 20 m ring, 0.964 m off against 1 m, is not:
seen once to end over 1 m in real time, within the 0.5 m bound).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from hil.fleet import parse_fleet
from hil.lockstep.simulation import run_lockstep
from hil.summary import CLUSTER_TOL_M, RING_TOL_M
from tests.e2e.procs import Lines

pytestmark = [pytest.mark.e2e, pytest.mark.realtime]

BIN = Path(sys.executable).parent
SPEEDUP = "2"
RADIUS_BOUND_M = 0.5
SEPARATION_BOUND_M = 0.25
SCHEMA_KEYS = {
    "fleet",
    "source",
    "seed",
    "runner",
    "position_view",
    "vehicles",
    "phases",
    "min_separation_m",
    "min_separation_at_s",
    "min_separation_pair",
    "peak_input",
    "saturated_fraction",
    "saturated_fraction_by_surface",
    "checks",
    "sim_s",
    "wall_s",
    "realtime_factor",
    "link",
}
PHASE_KEYS = {
    "index",
    "rho_d",
    "mu",
    "T",
    "euler_deg",
    "start_s",
    "end_s",
    "complete",
    "last_sample_s",
    "max_abs_radius_error_m_at_end",
    "radius_error_m_at_end",
    "max_distance_from_centre_m_at_end",
    "settle_s",
    "target_rho_m",
    "shape_error_m_at_end",
    "gps_floor_m_at_end",
    "guidance_residual_m_at_end",
    "shape_settle_s",
    "centroid_offset_m_at_end",
    "max_centroid_offset_m",
    "median_abs_radius_error_m_at_end",
}


@pytest.fixture(scope="module")
def fleet_file(tmp_path_factory, repo_root) -> Path:
    text = (repo_root / "examples" / "paper-ideal.toml").read_text()
    path = tmp_path_factory.mktemp("fleet") / "paper-mavlink.toml"
    path.write_text(text + '\n[link]\nmode = "mavlink"\n')
    return path


@pytest.fixture(scope="module")
def lockstep(fleet_file):
    cfg = parse_fleet(tomllib.loads(fleet_file.read_text()), str(fleet_file))
    return run_lockstep(cfg).summary


@pytest.fixture(scope="module")
def realtime(fleet_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("rt") / "run"
    gcs = subprocess.Popen(
        [
            str(BIN / "gcs"),
            "--fleet",
            str(fleet_file),
            "--listen",
            "udpin:127.0.0.1:0",
            "--speedup",
            SPEEDUP,
            "--duration",
            "2000",
            "--out",
            str(out),
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines = Lines(gcs)
    try:
        port = lines.first(3, 60)[0].rsplit(":", 1)[1]
        fm = subprocess.run(
            [
                str(BIN / "firmware-model"),
                "--fleet",
                str(fleet_file),
                "--connect",
                f"udpout:127.0.0.1:{port}",
                "--speedup",
                SPEEDUP,
                "--duration",
                "32",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
        assert fm.returncode == 0, fm.stderr
        fm_summary = json.loads(fm.stderr.split("firmware-model: summary ", 1)[1])
        gcs.terminate()
        gcs.wait(timeout=30)
        assert gcs.returncode == 130, (
            gcs.stderr.read()
        )  # stopped by SIGTERM: ExitCode.INTERRUPTED (hil/exit_codes.py)
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
        gcs.stdout.close()
        gcs.stderr.close()
    summary = json.loads((out / "summary.json").read_text())
    # The bounds hold while both processes keep real time; a slip (a loop re-anchored after
    # falling 0.25 s behind: an overloaded machine) shifts the vehicles' clock against the
    # formation's, by the slip itself.
    assert fm_summary["slips"] == 0, (
        "the vehicles did not keep real time at --speedup 2: the comparison is void",
        fm_summary["slips"],
    )
    return summary


def test_one_schema(lockstep, realtime):
    assert lockstep["runner"] == "lockstep" and realtime["runner"] == "realtime"
    assert SCHEMA_KEYS <= set(lockstep) and SCHEMA_KEYS <= set(realtime)
    for run in (lockstep, realtime):
        assert [p["index"] for p in run["phases"]] == [0, 1, 2]
        for p in run["phases"]:
            assert set(p) == PHASE_KEYS
            assert p["complete"]
    assert lockstep["link"]["mode"] == realtime["link"]["mode"] == "mavlink"


def test_the_same_flight_within_the_derived_bounds(lockstep, realtime):
    for lp, rp in zip(lockstep["phases"], realtime["phases"]):
        assert rp["rho_d"] == lp["rho_d"]
        if lp["rho_d"] > 0:
            key = "max_abs_radius_error_m_at_end"
        else:
            key = "max_distance_from_centre_m_at_end"
        assert abs(rp[key] - lp[key]) <= RADIUS_BOUND_M, (lp["index"], lp[key], rp[key])
    assert abs(realtime["min_separation_m"] - lockstep["min_separation_m"]) <= SEPARATION_BOUND_M
    # The same ring and cluster verdicts, wherever the bound decides them: a lockstep figure
    # within RADIUS_BOUND_M of its check's tolerance (the 20 m ring ends 0.964 m off, against 1 m)
    # may fall either side of it in real time, within the bound checked above.
    checks = lambda run: [c for c in run["checks"] if c["name"].startswith("phase")]  # noqa: E731
    decided = 0
    for lp, lc, rc in zip(lockstep["phases"], checks(lockstep), checks(realtime)):
        assert lc["name"] == rc["name"]
        if lp["rho_d"] > 0:
            margin = abs(lp["max_abs_radius_error_m_at_end"] - RING_TOL_M)
        else:
            margin = abs(lp["max_distance_from_centre_m_at_end"] - CLUSTER_TOL_M)
        if margin > RADIUS_BOUND_M:
            assert rc["pass"] == lc["pass"], (lc, rc)
            decided += 1
    assert decided >= 2  # the 5 m ring and the cluster


def test_the_same_guidance_rate(lockstep, realtime):
    assert realtime["link"]["achieved_guidance_rate_hz"] == pytest.approx(50.0, rel=0.02)
    assert lockstep["link"]["guidance_updates"] == 1501  # 30 s at 50 Hz, both ends
