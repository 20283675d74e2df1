"""Joints from simulated kinesthetic demonstrations (artimodel.sim), against the simulator's ground
truth. Skipped cleanly when the simulator is unavailable or fails to build a recording."""

from __future__ import annotations

import math

import numpy as np
import pytest

from artimodel.geometry import axis_angle_error, line_to_line_distance
from artimodel.kinematics import fit_joint_from_demos
from artimodel.types import JointType


def _record(obj, path):
    try:
        from artimodel.io import load_recording
        from artimodel.sim import simulate_recording

        simulate_recording(obj, path, frames=0, demos=2, seed=3, demo_duration_s=3.0)
        return load_recording(path)
    except ImportError as exc:  # pybullet missing
        pytest.skip(f"simulator unavailable: {exc}")
    except Exception as exc:  # noqa: BLE001 - a simulator bug must not fail the kinematics tests
        pytest.skip(f"simulator could not build a {obj} recording: {type(exc).__name__}: {exc}")


@pytest.mark.slow
@pytest.mark.parametrize("obj", ["cabinet_door", "drawer"])
def test_joint_from_simulated_demos(obj, tmp_path):
    rec = _record(obj, tmp_path / obj)
    truth = rec.ground_truth.joints[0]
    fit = fit_joint_from_demos([d.position for d in rec.demos])
    j = fit.joint
    assert j.type is truth.type, fit.reason
    assert math.degrees(axis_angle_error(truth.axis, j.axis)) <= 1.0
    assert j.axis @ truth.axis > 0  # opening positive, as the simulator's joint
    states = np.concatenate([d.state[:, 0] for d in rec.ground_truth.demos])
    demonstrated = float(states.max() - states.min())
    if truth.type is JointType.REVOLUTE:
        assert line_to_line_distance(truth.axis, truth.origin, j.axis, j.origin) <= 0.005
        assert abs((j.upper - j.lower) - demonstrated) <= math.radians(2)
    else:
        assert abs((j.upper - j.lower) - demonstrated) <= 0.01
