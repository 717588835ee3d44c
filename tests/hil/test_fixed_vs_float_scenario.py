"""The fixed-point servo against the floating-point one over the paper scenario.

Both runs see truth (ideal sensors), so the difference is the SH7145F arithmetic alone:
Q16.16 states, per-row Q-format gains, Q12.20 outputs and the 16-bit timer's PWM
quantisation (1536 steps per surface). Measured (this test prints them): largest surface
differences de 4.6e-4 rad (one PWM step), dt 0.047 N (12 steps), da 7.0e-3 rad (7 steps),
dr 2.4e-3 rad; radius error 3.6 mm. The bounds below are several times those figures and far
below the paper's checks (1 m).
"""

import dataclasses

import numpy as np

from hil.fleet import load_fleet
from hil.lockstep.simulation import run_lockstep

SURFACE_BOUND = np.array([0.005, 0.25, 0.03, 0.01])  # de rad, dt N, da rad, dr rad
RADIUS_BOUND_M = 0.02


def test_fixed_point_servo_tracks_the_float_servo_over_the_paper_scenario(paper_run):
    cfg = load_fleet()
    fixed_cfg = dataclasses.replace(
        cfg, vehicles=tuple(dataclasses.replace(v, avionics="fixed-servo") for v in cfg.vehicles)
    )
    fixed = run_lockstep(fixed_cfg)
    a, b = paper_run.timeseries, fixed.timeseries
    surf_diff = np.abs(a["surf"] - b["surf"]).max(axis=(0, 1))
    radius_diff = float(np.abs(a["radius_error_m"] - b["radius_error_m"]).max())
    print(
        f"\nfixed vs float: max surface difference [de, dt, da, dr] = {surf_diff}, radius error {radius_diff:.4f} m"
    )
    assert np.all(surf_diff <= SURFACE_BOUND), surf_diff
    assert radius_diff <= RADIUS_BOUND_M
    assert np.any(surf_diff > 0)  # the integer path really ran
    for c in fixed.summary["checks"]:
        assert c["pass"], c
