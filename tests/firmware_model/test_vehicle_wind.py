"""The VehicleBatch with wind: the steady part moves the track, turbulence is seeded and deterministic."""

import numpy as np
import pytest

from firmware_model.vehicle import InitialCondition, VehicleBatch, VehicleParams
from firmware_model.world.wind import WindParams


def fly(wind, seed=3, seconds=5.0):
    f = VehicleBatch(
        [InitialCondition((0, 0, -100), 0.0)], VehicleParams(wind=wind), np.random.default_rng(seed)
    )
    for _ in range(int(seconds * 100)):
        f.tick()
    return f


def test_steady_crosswind_drifts_the_track_by_the_wind():
    still = fly(None)
    windy = fly(WindParams(steady_ned_mps=(0.0, 1.5, 0.0), intensity="none"))
    # heading held north by the servo: the air mass carries the aircraft east at 1.5 m/s
    drift = windy.truth.pos_ned_m[0, 1] - still.truth.pos_ned_m[0, 1]
    assert drift == pytest.approx(1.5 * 5.0, rel=0.02)
    assert windy.truth.airspeed_mps[0] == pytest.approx(still.truth.airspeed_mps[0], abs=1e-6)


def test_turbulence_is_reproducible_from_the_seed_and_moves_the_airframe():
    a = fly(WindParams(intensity="light"), seed=5)
    b = fly(WindParams(intensity="light"), seed=5)
    c = fly(WindParams(intensity="light"), seed=6)
    np.testing.assert_array_equal(a.truth.pos_ned_m, b.truth.pos_ned_m)
    assert not np.array_equal(a.truth.pos_ned_m, c.truth.pos_ned_m)
    still = fly(None)
    assert np.max(np.abs(a.truth.euler_rad - still.truth.euler_rad)) > 1e-3
