"""The composition layer's in-flight start (``hil.compose.initial_conditions(fleet, at_s)``,
``firmware-model --in-flight-at``): the centre moves as the station moves it."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.formation import FormationGuidance
from hil.compose import centre_at, initial_conditions, station_config
from hil.fleet import load_fleet


@pytest.mark.parametrize("example", ["paper-radio.toml", "split-rings.toml", "line.toml"])
def test_the_centre_is_the_stations_at_every_time(repo_root, example):
    fleet = load_fleet(repo_root / "examples" / example)
    station = FormationGuidance(station_config(fleet))
    for t in np.linspace(0.0, fleet.duration_s, 37):
        assert np.allclose(centre_at(fleet, t), station.centre_at(t), atol=1e-9), t


def test_vehicles_join_in_flight_at_their_offsets_on_the_phase_course(repo_root):
    fleet = load_fleet(repo_root / "examples" / "paper-radio.toml")
    at0 = initial_conditions(fleet)
    at20 = initial_conditions(fleet, 20.0)
    for _v, a, b in zip(fleet.vehicles, at0, at20):
        assert np.allclose(
            np.subtract(b.pos_ned_m, a.pos_ned_m), centre_at(fleet, 20.0) - np.asarray(fleet.centre0_m)
        )
        assert b.heading_rad == pytest.approx(np.radians(fleet.pattern_at(20.0).course_deg))
