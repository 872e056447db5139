"""Trial failures counted by cause, and success rates with their 95 % intervals."""
import pytest

from sim_harness.report import failure_cause, summarise, wilson_interval

BASE = {"success": False, "executed": True, "centre_on_object": True, "pushed_before_close_m": 0.0,
        "touching_after_close": True, "moved_while_closing_m": 0.0}


@pytest.mark.parametrize("change,cause", [
    ({"success": True}, None),
    ({"executed": False}, "refused"),
    ({"centre_on_object": False}, "missed_centre"),
    ({"pushed_before_close_m": 0.03}, "collision"),
    ({"finger_on_top": True}, "collision"),
    ({"moved_before_descent_m": 0.03, "pushed_before_close_m": 0.03}, "moved"),
    ({"moved_before_descent_m": 0.002, "pushed_before_close_m": 0.03}, "collision"),
    ({"touching_after_close": False, "moved_while_closing_m": 0.02}, "squeezed_out"),
    ({"touching_after_close": False, "moved_while_closing_m": 0.001}, "closed_empty"),
    ({}, "slipped"),
])
def test_each_failure_has_one_cause_read_from_its_record(change, cause):
    assert failure_cause({**BASE, **change}) == cause


def test_records_from_before_the_cause_fields_read_unknown():
    assert failure_cause({"success": False, "executed": True}) == "unknown"
    assert failure_cause({"success": False, "executed": True, "centre_on_object": True,
                          "pushed_before_close_m": 0.0}) == "unknown"


def test_wilson_interval_brackets_the_rate_and_stays_inside_0_100():
    lo, hi = wilson_interval(90, 100)
    assert lo < 90 < hi and hi - lo == pytest.approx(11.5, abs=0.5)
    assert wilson_interval(30, 30)[1] == pytest.approx(100.0) and wilson_interval(30, 30)[0] > 85
    assert wilson_interval(0, 0) is None


def test_the_summary_counts_failures_by_cause():
    record = {"mode": "rgbd", "robot": "panda", "height_m": 0.45, "model": {"name": "m"}, "strict_success": False,
              "robust": False, "predictions": 1, "planning_ms": 50.0, "round_trip_ms": 60.0, "seconds": 1.0}
    records = [{**record, **BASE, **change} for change in
               ({"success": True}, {"centre_on_object": False}, {"pushed_before_close_m": 0.05}, {},
                {"touching_after_close": False})]
    overall = summarise(records)["runs"][0]["overall"]
    assert overall["failures"] == {"refused": 0, "missed_centre": 1, "moved": 0, "collision": 1, "squeezed_out": 0,
                                   "closed_empty": 1, "slipped": 1, "unknown": 0}
    assert overall["success_ci95"] == pytest.approx(wilson_interval(1, 5))
