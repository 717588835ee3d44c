"""The heading response identified from a lockstep run's tlog (gcs/heading_id.py) against the
emulated vehicle's own truth: examples/paper-ideal-ardupilot.toml (command profile "ardupilot":
each vehicle banks to the commanded roll) flown with the station's view of a real link, a 10 Hz
MAVLink pipe and GPS position reports, one ring at C_h 0.5 (its commands stay within the
firmware's 15 deg/s roll-rate limit, so the response is the linear one the model states).

The truth is the same model fitted to what the firmware knows: the roll the vehicle was
commanded and its true course rate at every loop tick (timeseries.npz). The tlog fit, from 5 Hz
reports on the station's clock, must describe that true response as well as the truth's own fit
does, and find the delay the truth has, plus the reports' age at most."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from gcs.heading_id import HeadingSeries, fit_series, identify, predict, r2
from tests.fleet_toml import dump_fleet

ROOT = Path(__file__).resolve().parents[2]


def fly(tmp_path: Path, avionics: str) -> Path:
    data = tomllib.loads((ROOT / "examples/paper-ideal-ardupilot.toml").read_text())
    data["fleet"]["duration_s"] = 40.0
    data["formation"]["C_h"] = 0.5
    data.pop("schedule")
    data["guidance"].update(rate_hz=10.0, position_source="gps")
    data["vehicles"]["avionics"] = avionics
    data["link"] = {"mode": "mavlink"}
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(dump_fleet(data))
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli.gcs",
            "--fleet",
            str(fleet),
            "--lockstep",
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return out


def truth_series(ts, i: int, sysid: int) -> HeadingSeries:
    """Vehicle ``i``'s commanded roll and true course rate at every loop tick."""
    t, v = ts["t_s"], ts["vel_ned_mps"][:, i]
    course = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    rate = (course[2:] - course[:-2]) / (t[2:] - t[:-2])
    return HeadingSeries(sysid, t, ts["cmd_phi_rad"][:, i], t[1:-1], rate, np.hypot(v[1:-1, 0], v[1:-1, 1]))


@pytest.mark.parametrize("avionics", ["ideal", "emulated"])
def test_the_tlog_fit_describes_the_vehicles_true_response(tmp_path, avionics):
    out = fly(tmp_path, avionics)
    fits = identify((out / "telemetry.tlog").read_bytes(), [1, 2, 3])
    ts = np.load(out / "timeseries.npz")
    assert [str(n) for n in ts["names"]] == ["A", "B", "C"]
    for i, sysid in enumerate((1, 2, 3)):
        fit, truth = fits[sysid], truth_series(ts, i, sysid)
        best = fit_series(truth)
        on_truth = r2(*predict(fit, truth))
        assert best.r2 > 0.85 and fit.r2 > 0.85, (fit.describe(), best.describe())
        # the tlog's model predicts the true course rate as well as the truth's own best fit
        assert on_truth >= best.r2 - 0.02, (on_truth, fit.describe(), best.describe())
        # its delay is the truth's plus at most the reports' age (a 5 Hz fix, up to 0.2 s old)
        assert best.delay_s - 0.05 <= fit.delay_s <= best.delay_s + 0.2 + 0.05, (
            fit.describe(),
            best.describe(),
        )
