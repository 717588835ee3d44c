"""The separation alarm from the station's own view (hil/bench/view_separation.py): reports
dead-reckoned to the present, the view's error bound, one alarm per excursion."""

import numpy as np

from gcs.ground_vehicle import PositionReport
from hil.bench.view_separation import ViewSeparation


def report(t, pos, vel=(0.0, 0.0, 0.0)):
    return PositionReport(t, t, t, np.array(pos, float), np.array(vel, float))


def test_two_planes_flown_too_close_raise_one_alarm_per_excursion():
    view = ViewSeparation(["A", "B"], safety_m=1.93, relative_m=[0.05, 0.05], accel_max_mps2=[12.8, 12.8])
    assert view.update([report(0.0, (0, 0, -100)), report(0.0, (0, 30, -100))], 0.0) == []
    # B closes on A at 10 m/s: in the view (the report 0.1 s old, moved on) they are 2.0 m apart
    raised = view.update([report(1.0, (0, 0, -100)), report(0.9, (0, 3.0, -100), (0, -10.0, 0))], 1.0)
    assert [a.pair for a in raised] == [("A", "B")]
    assert abs(raised[0].separation_m - 2.0) < 1e-9
    assert abs(raised[0].bound_m - (0.05 + 0.5 * 12.8 * 0.01)) < 1e-9
    assert view.update([report(1.1, (0, 0, -100)), report(1.1, (0, 1.5, -100))], 1.1) == []  # still in alarm
    view.update([report(2.0, (0, 0, -100)), report(2.0, (0, 20, -100))], 2.0)  # apart: clears
    assert len(view.update([report(3.0, (0, 0, -100)), report(3.0, (0, 1.0, -100))], 3.0)) == 1
    s = view.summary()
    assert s["view_separation_alarms"] == 2 and s["view_min_separation_m"] == 1.0
    # when each excursion began, for a test to hold against the truth
    assert [(a["time_s"], a["pair"]) for a in s["view_separation_alarms_at"]] == [
        (1.0, ["A", "B"]),
        (3.0, ["A", "B"]),
    ]
    assert abs(s["view_separation_alarms_at"][1]["separation_m"] - 1.0) < 1e-9


def test_the_bound_grows_with_the_reports_age_and_stale_reports_bound_nothing():
    view = ViewSeparation(["A", "B"], safety_m=1.93, relative_m=[0.05, 0.05], accel_max_mps2=[12.8, 12.8])
    # 5 m apart in the view, but B's report is 0.8 s old: it may have turned 4.1 m off its line
    raised = view.update([report(1.0, (0, 0, -100)), report(0.2, (0, 5.0, -100))], 1.0)
    assert len(raised) == 1 and raised[0].bound_m > 4.0
    fresh = ViewSeparation(["A", "B"], 1.93, [0.05, 0.05], [12.8, 12.8])
    assert fresh.update([report(1.0, (0, 0, -100)), report(1.0, (0, 5.0, -100))], 1.0) == []
    assert fresh.update([report(9.0, (0, 0, -100)), report(1.0, (0, 0.5, -100))], 9.0) == []  # B 8 s old
    assert fresh.summary()["view_separation_alarms"] == 0
