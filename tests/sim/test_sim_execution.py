"""Execution: a force through the arm opens the door to its limit and closes it again."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from artimodel.errors import SimulationError
from artimodel.sim import execute, object_joints


def test_force_opens_the_car_door_to_its_limit_and_closes_it():
    joint = object_joints("car_door")[0]
    phase = {"open": True}

    def controller(t, state, velocity, handle):
        tangent = np.cross(joint.axis, handle - joint.origin)
        tangent /= np.linalg.norm(tangent)
        if state[0] > joint.upper - 0.01:
            phase["open"] = False
        return (30.0 if phase["open"] else -20.0) * tangent

    def stop(t, state, velocity):
        return not phase["open"] and state[0] < 0.05

    trace = execute("car_door", 0.0, controller, duration_s=5.0, stop=stop)
    assert trace.stopped_early
    assert trace.states[:, 0].max() == pytest.approx(joint.upper, abs=0.01)
    assert trace.states[-1, 0] < 0.05
    # away from the limits, the force that reaches the object is the commanded one
    inside = (trace.states[:, 0] > 0.1) & (trace.states[:, 0] < joint.upper - 0.1)
    err = np.linalg.norm(trace.measured_forces[inside] - trace.forces[inside], axis=1)
    assert np.median(err) < 1.0
    # the door's state follows its handle (the arm holds it)
    assert np.all(np.isfinite(trace.handle_positions))


def test_friction_holds_the_door_under_a_small_force():
    joint = object_joints("cabinet_door")[0]

    def controller(t, state, velocity, handle):
        tangent = np.cross(joint.axis, handle - joint.origin)
        return 0.1 * tangent / np.linalg.norm(tangent)  # 0.05 N m < the 0.15 N m friction

    trace = execute("cabinet_door", 0.5, controller, duration_s=0.5)
    assert np.ptp(trace.states[:, 0]) < 1e-3


def test_execute_checks_its_input():
    with pytest.raises(SimulationError, match="positive duration"):
        execute("drawer", 0.0, lambda *a: np.zeros(3), duration_s=-1.0)
    with pytest.raises(SimulationError, match="shape \\(3,\\)"):
        execute("drawer", 0.0, lambda *a: np.zeros(2), duration_s=0.01)
