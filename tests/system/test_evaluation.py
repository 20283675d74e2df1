"""The evaluation's aggregation and table (artimodel.evaluation), on hand-made case results."""

from __future__ import annotations

import math

import pytest

from artimodel.errors import InputError
from artimodel.evaluation import aggregate, format_table, run_suite


def _case(obj, axis, pos, trace_axis, trace_pos=None, count_ok=True):
    tj = {"type": "revolute", "true_type": "revolute", "type_correct": True, "axis_deg": trace_axis}
    if trace_pos is not None:
        tj["position_mm"] = trace_pos
    return {
        "object": obj,
        "joint_count_correct": count_ok,
        "vision_joint_count_correct": count_ok,
        "joints": [
            {"type_correct": True, "true_type": "revolute", "axis_deg": axis, "position_mm": pos}
        ],
        "trace_joint": tj,
        "state_errors": [[0.5], [1.5]],
        "state_errors_held": [[2.0], [4.0], [9.0]],
        "force": {"opening": {"ratio": 0.02, "ratio_moving": 0.01}},
        "executions": [True, False],
    }


def test_aggregate_medians_and_vision_position():
    res = [
        _case("car_door", 0.1, 1.0, 0.2, 10.0),
        _case("car_door", 0.3, 3.0, 0.4, 30.0, count_ok=False),
        _case("car_door", 0.2, 2.0, 5.0),  # a prismatic-like trace joint: no position
        {"object": "car_door", "error": "SimulationError: boom"},
    ]
    agg = aggregate(res, {})
    assert agg["n_cases"] == 4 and agg["n_failed"] == 1
    assert agg["type_accuracy"] == pytest.approx(3 / 4)  # the failed case counts as wrong
    assert agg["joint_count_accuracy"] == pytest.approx(2 / 3)
    assert agg["axis_deg_median"] == pytest.approx(0.2)
    assert agg["position_mm_median"] == pytest.approx(2.0)
    assert agg["trace_axis_deg_median"] == pytest.approx(0.4)
    assert agg["trace_position_mm_median"] == pytest.approx(20.0)
    assert agg["state_deg_median"] == pytest.approx(1.0)  # arm parked: the held frames apart
    assert agg["state_held_deg_median"] == pytest.approx(4.0)
    assert agg["execution_success"] == pytest.approx(0.5)
    table = format_table({"car_door": agg}, agg)
    head = table.splitlines()[0]
    assert "vision pos mm" in head and "vision axis deg" in head and "held state deg" in head
    row = table.splitlines()[2]
    assert row.startswith("| car_door") and "20.0" in row


def test_aggregate_without_results_is_nan():
    agg = aggregate([], {})
    assert agg["n_cases"] == 0 and math.isnan(agg["trace_position_mm_median"])


@pytest.mark.parametrize("jobs", [0, -1, 1.5, True, "2"])
def test_bad_jobs(jobs, tmp_path):
    with pytest.raises(InputError, match="positive integer"):
        run_suite("quick", workdir=tmp_path, jobs=jobs)


def test_suite_cases_carry_the_camera_placement():
    pytest.importorskip("pybullet")
    from artimodel.evaluation import suite_cases

    assert {c.camera for c in suite_cases("quick")} == {"framed"}
    assert {c.camera for c in suite_cases("quick", camera="near")} == {"near"}
    with pytest.raises(InputError, match="Expected --camera one of .*got 'close'"):
        suite_cases("quick", camera="close")
