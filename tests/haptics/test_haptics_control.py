"""Policy execution (haptics/control.py) on a synthetic door with known dynamics (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import HapticsError
from artimodel.haptics.control import PolicyController, motion_direction
from artimodel.haptics.policy import fit_force_policy
from artimodel.haptics.synthetic import (
    door_mechanism,
    simulate_controller,
    synthetic_demonstrations,
)


@pytest.fixture(scope="module")
def door():
    mech = door_mechanism()
    demos, _ = synthetic_demonstrations(mech, n_demos=3, seed=0)
    return mech, fit_force_policy(mech.joint, demos)


def _run(mech, ctrl, s0):
    t, s, v = simulate_controller(mech, ctrl, s0, 12.0, stop=ctrl.stop)
    top = int(np.argmax(s))
    return s, top


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_policy_controller_opens_fully_then_closes(door, seed):
    mech, policy = door
    s0 = np.random.default_rng(seed).uniform(0.0, 0.6)
    ctrl = PolicyController(policy, mech.joint)
    s, top = _run(mech, ctrl, s0)
    assert s[0] == pytest.approx(s0)
    assert mech.joint.upper - s[top] <= np.deg2rad(2.0)
    assert s[top:].min() - mech.joint.lower <= np.deg2rad(2.0)
    assert ctrl.done and ctrl.switch_time is not None
    assert [p for _, _, p in ctrl.log][-1] == "close"


def test_pure_feed_forward_stops_short_of_the_limit(door):
    """The demonstrations end below the mechanical limit: the learned force alone does not get there
    (the reason for the feedback term)."""
    mech, policy = door
    ctrl = PolicyController(policy, mech.joint, feedback=False)
    s, top = _run(mech, ctrl, np.deg2rad(8.0))
    assert mech.joint.upper - s[top] > np.deg2rad(0.5)


def test_controller_output_and_errors(door):
    mech, policy = door
    ctrl = PolicyController(policy, mech.joint)
    p = mech.handle(0.2)
    f = ctrl(0.0, np.array([0.2]), np.array([0.0]), p)
    assert f.shape == (3,) and np.all(np.isfinite(f))
    t = motion_direction(mech.joint, p)
    assert f @ t > 0  # pushes the door open in the opening phase
    np.testing.assert_allclose(np.linalg.norm(t), np.linalg.norm(p[:2]))  # |axis x r| = radius
    with pytest.raises(HapticsError, match="goal"):
        PolicyController(policy, mech.joint, goal="spin")
    with pytest.raises(HapticsError, match="ForcePolicy"):
        PolicyController({"phases": {}}, mech.joint)
