"""The station core: moving centre, report extrapolation, look-ahead."""

import dataclasses

import numpy as np
import pytest

from gcs.formation import FormationGuidance
from gcs.potential import velocity_field
from hil.compose import station_config
from hil.fleet import load_fleet


def test_centre_moves_at_u_c_along_course_piecewise():
    cfg = load_fleet()
    st = FormationGuidance(station_config(cfg))
    np.testing.assert_allclose(st.centre_at(0.0), [0, 0, -100])
    np.testing.assert_allclose(st.centre_at(25.0), [12.5 * 25.0, 0, -100])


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
