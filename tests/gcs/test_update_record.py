"""The station's per-update record in columns (gcs/update_record.py): it grows by doubling,
keeps every row exactly, and costs (2 + 3 + 5 n) x 8 bytes per update."""

from __future__ import annotations

import numpy as np

from gcs.update_record import UpdateRecord


def test_rows_survive_the_growth_exactly():
    rng = np.random.default_rng(3)
    rec = UpdateRecord(3, capacity=4)
    rows = [
        (float(k), 100.0 + k, rng.normal(size=3), rng.normal(size=(3, 3)), rng.normal(size=3), rng.random(3))
        for k in range(37)
    ]
    for r in rows:
        rec.add(*r)
    assert len(rec) == 37
    assert np.array_equal(rec.t_form_s, [r[0] for r in rows]) and np.array_equal(
        rec.station_s, [r[1] for r in rows]
    )
    assert np.array_equal(rec.radius_error_m, np.array([r[2] for r in rows]))
    assert np.array_equal(rec.rel_pos_m, np.array([r[3] for r in rows]))
    assert np.array_equal(rec.centre_ned_m, np.array([r[4] for r in rows]))
    assert np.array_equal(rec.ages_s, np.array([r[5] for r in rows]))
    assert rec.nbytes == 64 * (2 + 3 + 5 * 3) * 8  # capacity 4 -> 8 -> 16 -> 32 -> 64


def test_an_empty_record_has_empty_columns_of_the_right_shape():
    rec = UpdateRecord(2)
    assert (
        rec.rel_pos_m.shape == (0, 2, 3) and rec.radius_error_m.shape == (0, 2) and rec.t_form_s.shape == (0,)
    )
