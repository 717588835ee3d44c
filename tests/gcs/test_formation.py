"""The station core: moving centre, report extrapolation, look-ahead."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gcs.config import phase_indices_at
from gcs.formation import FormationGuidance
from gcs.potential import velocity_field
from hil.compose import station_config
from hil.fleet import load_fleet


def test_centre_moves_at_u_c_along_course_piecewise():
    cfg = load_fleet()
    st = FormationGuidance(station_config(cfg))
    np.testing.assert_allclose(st.centre_at(0.0), [0, 0, -100])
    np.testing.assert_allclose(st.centre_at(25.0), [12.5 * 25.0, 0, -100])


def test_centres_and_phases_of_a_time_series_are_the_scalar_answers_bit_for_bit():
    """The recorder's vectorised centre and phase of every row (a 120 s run has 12 000 rows)
    are centre_at's and phase_index_at's, to the last bit, at and around each phase change."""
    cfg = load_fleet(Path(__file__).resolve().parents[2] / "examples" / "paper-radio.toml")
    st = FormationGuidance(station_config(cfg))
    starts = [ph.start_s for ph in cfg.phases]
    assert len(starts) >= 3
    t = np.concatenate(
        [
            np.arange(0.0, cfg.duration_s + 1e-9, 0.01),
            [s + d for s in starts for d in (-1e-9, -1e-12, 0.0, 1e-13, 1e-9)],
            np.random.default_rng(1).uniform(-1.0, cfg.duration_s + 1.0, 500),
        ]
    )
    idx = phase_indices_at(cfg.phases, t)
    assert idx.dtype == np.int64
    assert idx.tolist() == [cfg.phase_index_at(x) for x in t]
    assert set(idx.tolist()) == set(range(len(starts)))
    got = st.centres_at(t)
    want = np.array([st.centre_at(x) for x in t])
    assert got.shape == (t.size, 3) and got.tobytes() == want.tobytes()
    assert st.centres_at(np.array([])).shape == (0, 3)


def test_guidance_needs_every_report_then_uses_the_field():
    cfg = load_fleet()
    cfg = dataclasses.replace(cfg, guidance=dataclasses.replace(cfg.guidance, lead_s=0.0))
    st = FormationGuidance(station_config(cfg))
    with pytest.raises(RuntimeError, match="A, B, C"):
        st.guidance(0.0)
    pos = np.array([[9.0, 0, -100], [-4, 7, -100], [-4, -7, -100]])
    st.report_all(0.0, pos, np.tile([12.5, 0, 0], (3, 1)))
    step = st.guidance(0.0)
    expected = velocity_field(pos - [0, 0, -100], cfg.phases[0].pattern)
    np.testing.assert_allclose(step.v_des_ned_mps, expected)
    np.testing.assert_allclose(step.rho_m, np.linalg.norm(pos[:, :2], axis=1))


def test_old_reports_are_dead_reckoned_to_now():
    cfg = load_fleet()
    cfg = dataclasses.replace(cfg, guidance=dataclasses.replace(cfg.guidance, lead_s=0.0))
    st = FormationGuidance(station_config(cfg))
    pos = np.array([[9.0, 0, -100], [-4, 7, -100], [-4, -7, -100]])
    st.report_all(0.0, pos, np.tile([12.5, 0, 0], (3, 1)))
    step = st.guidance(0.4)
    # both the vehicles and the centre moved 5 m north: same relative positions
    np.testing.assert_allclose(step.rel_pos_m, pos - [0, 0, -100], atol=1e-12)
