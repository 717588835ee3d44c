"""The separation alarm from the station's own view (hil/bench/view_separation.py): a pair's
reports compared at the newer one, the view's error bound, one alarm per excursion."""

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


def test_a_pair_is_compared_at_its_newer_report_not_moved_to_the_present():
    """Polled at 0.5 Hz, both reports may be 2 s old when the station looks: moved to the present
    at 12.8 m/s^2 each would be a 51 m bound (the false alarms flown with SITL); compared at the
    newer report, only the 0.5 s between the two slots is dead-reckoned."""
    view = ViewSeparation(["A", "B"], safety_m=1.93, relative_m=[0.05, 0.05], accel_max_mps2=[12.8, 12.8])
    raised = view.update(
        [report(1.0, (0, 0, -100), (20, 0, 0)), report(0.5, (-10, 40, -100), (20, 0, 0))], 3.0
    )
    assert raised == [] and abs(view.min_separation_m - 40.0) < 1e-9  # B moved 0.5 s: level with A
    assert abs(view.min_margin_m - (40.0 - 0.05 - 0.5 * 12.8 * 0.25 - 1.93)) < 1e-9
    # too close at that instant: the alarm says which instant it is of
    (a,) = view.update(
        [report(5.0, (0, 0, -100), (20, 0, 0)), report(4.5, (-10, 1.0, -100), (20, 0, 0))], 6.0
    )
    assert a.time_s == 6.0 and a.at_s == 5.0 and abs(a.bound_m - (0.05 + 1.6)) < 1e-9
    assert view.summary()["view_separation_alarms_at"][0]["at_s"] == 5.0
