"""Joint axis refitted for a hand that slides along the handle (kinematics.slip), against seeded
ground truth."""

import math

import numpy as np
import pytest

from artimodel.geometry import axis_angle_error, line_to_line_distance
from artimodel.kinematics import fit_joint_from_demos, refit_for_hand_slip
from artimodel.types import JointType


def _min_jerk(t):
    return 10 * t**3 - 15 * t**4 + 6 * t**5


def _out_and_back(n, peak, rng):
    """State profile of one demonstration: 0 -> peak -> 0 (minimum jerk), shape (n,)."""
    split = rng.uniform(0.42, 0.55)
    t = np.linspace(0, 1, n)
    up = t <= split
    s = np.empty(n)
    s[up] = peak * _min_jerk(t[up] / split)
    s[~up] = peak * (1 - _min_jerk((t[~up] - split) / (1 - split)))
    return s


def _door_demos(seed, axis, origin, slide_m=0.02, radius=0.5, noise=1e-4, open_only=False):
    """Grasp paths of a revolute door whose hand slides along the (vertical) handle, parallel to
    the hinge axis, by up to ``slide_m`` over each demonstration."""
    rng = np.random.default_rng(seed)
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    u = np.cross(a, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    demos = []
    for _ in range(3):
        n = 3000
        peak = math.radians(rng.uniform(70, 85))
        th = peak * _min_jerk(np.linspace(0, 1, n)) if open_only else _out_and_back(n, peak, rng)
        h0, h1 = rng.uniform(-1, 1, 2) * slide_m
        h = h0 + (h1 - h0) * _min_jerk(np.linspace(0, 1, n))
        p = origin + radius * (np.cos(th)[:, None] * u + np.sin(th)[:, None] * v) + h[:, None] * a
        demos.append(p + rng.normal(0, noise, p.shape))
    return demos


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_sliding_hand_no_longer_tilts_a_door_axis(seed):
    axis = np.array([0.0, 0.0, 1.0])
    origin = np.array([0.8, -0.2, 0.6])
    demos = _door_demos(seed, axis, origin)
    fit = fit_joint_from_demos(demos)
    joint, info = refit_for_hand_slip(fit.joint, demos)
    before = math.degrees(axis_angle_error(fit.joint.axis, axis))
    after = math.degrees(axis_angle_error(joint.axis, axis))
    assert joint.type is JointType.REVOLUTE
    assert info["n_demos_used"] == 3
    assert after <= 0.25, (before, after)
    assert after < before
    assert 1e3 * line_to_line_distance(joint.axis, joint.origin, axis, origin) <= 1.0
    # the limits still span the demonstrated range, from the first sample (state 0)
    assert joint.lower == pytest.approx(0.0, abs=math.radians(0.5))
    assert math.radians(68) <= joint.upper <= math.radians(87)


def test_the_sliding_drift_tilts_the_stacked_fit_at_all():
    """The problem exists: over seeds, the plane fit tilts by most of a degree or more."""
    axis = np.array([0.0, 0.0, 1.0])
    errs = []
    for seed in range(4):
        demos = _door_demos(seed, axis, np.zeros(3))
        errs.append(math.degrees(axis_angle_error(fit_joint_from_demos(demos).joint.axis, axis)))
    assert max(errs) >= 0.5


def test_no_slide_leaves_the_axis_where_it_was():
    axis = np.array([0.3, 0.1, 1.0])
    axis /= np.linalg.norm(axis)
    demos = _door_demos(5, axis, np.array([0.1, 0.2, 0.3]), slide_m=0.0)
    fit = fit_joint_from_demos(demos)
    joint, _ = refit_for_hand_slip(fit.joint, demos)
    assert math.degrees(axis_angle_error(joint.axis, axis)) <= 0.05


def test_drawer_whose_hand_slides_across_the_slide():
    rng = np.random.default_rng(7)
    d = np.array([1.0, 0.2, 0.0])
    d /= np.linalg.norm(d)
    side = np.cross(d, [0, 0, 1.0])
    demos = []
    for _ in range(3):
        n = 2500
        s = _out_and_back(n, rng.uniform(0.25, 0.3), rng)
        o0, o1 = rng.uniform(-1, 1, 2) * 0.02
        o = o0 + (o1 - o0) * _min_jerk(np.linspace(0, 1, n))
        p = np.array([0.5, 0.0, 0.4]) + s[:, None] * d + o[:, None] * side
        demos.append(p + rng.normal(0, 1e-4, p.shape))
    fit = fit_joint_from_demos(demos)
    joint, info = refit_for_hand_slip(fit.joint, demos)
    assert joint.type is JointType.PRISMATIC
    assert math.degrees(axis_angle_error(joint.axis, d)) <= 0.2
    assert joint.upper == pytest.approx(max(np.max(dd @ d - dd[0] @ d) for dd in demos), abs=2e-3)


def test_demonstrations_that_only_open_are_not_used():
    demos = _door_demos(1, [0, 0, 1.0], np.zeros(3), open_only=True)
    fit = fit_joint_from_demos(demos)
    joint, info = refit_for_hand_slip(fit.joint, demos)
    assert info["n_demos_used"] == 0
    assert joint is fit.joint
