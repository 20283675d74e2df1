"""Joint characterisation (paper 2.2 and BIC) against seeded ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _kinsynth import door_arc, drawer_track

from artimodel.errors import KinematicsError
from artimodel.geometry import axis_angle_error, joint_state_from_points, line_to_line_distance
from artimodel.kinematics import fit_joint, fit_joint_from_demos, paper_type_rule
from artimodel.types import JointType


@pytest.mark.parametrize("seed", range(8))
def test_door_arc_with_kinect_noise_and_outliers(seed):
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0.002, 0.005)
    sweep = rng.uniform(40, 100)
    pts, axis, origin, ang = door_arc(
        rng, n=300, radius=rng.uniform(0.3, 0.8), sweep_deg=sweep, noise_m=noise, outliers=0.05
    )
    fit = fit_joint(pts)
    j = fit.joint
    assert j.type is JointType.REVOLUTE, fit.reason
    assert math.degrees(axis_angle_error(axis, j.axis)) < 2.5
    assert line_to_line_distance(axis, origin, j.axis, j.origin) < 0.005
    # opening positive, states from the first sample, limits = observed range
    assert j.lower == pytest.approx(0.0, abs=math.radians(2))
    assert j.upper == pytest.approx(math.radians(sweep), abs=math.radians(2))
    assert np.allclose(j.reference_point, pts[0], atol=4 * noise + 0.01)
    assert fit.residual_m < 2.5 * noise
    assert set(fit.bic) == {"rigid", "prismatic", "revolute"}
    assert fit.bic["revolute"] < fit.bic["prismatic"] < fit.bic["rigid"]


def test_door_axis_median_error_over_seeds():
    errs, pos = [], []
    for seed in range(12):
        rng = np.random.default_rng(100 + seed)
        pts, axis, origin, _ = door_arc(rng, noise_m=0.003, sweep_deg=80, radius=0.6)
        j = fit_joint(pts).joint
        errs.append(math.degrees(axis_angle_error(axis, j.axis)))
        pos.append(line_to_line_distance(axis, origin, j.axis, j.origin))
    assert np.median(errs) <= 0.5
    assert np.median(pos) <= 0.005


def test_axis_sign_makes_motion_positive_both_directions():
    rng = np.random.default_rng(3)
    pts, axis, origin, _ = door_arc(rng, noise_m=0.002)
    a = fit_joint(pts).joint
    b = fit_joint(pts[::-1]).joint
    assert a.axis @ axis > 0.99 and b.axis @ axis < -0.99
    s = joint_state_from_points(b, pts[::-1])
    assert np.median(s) > 0


@pytest.mark.parametrize("seed", range(6))
def test_curved_drifting_drawer_is_prismatic(seed):
    rng = np.random.default_rng(200 + seed)
    pts, d = drawer_track(rng, sagitta_m=0.004, drift_m=0.003)
    fit = fit_joint(pts)
    assert fit.joint.type is JointType.PRISMATIC, fit.reason
    assert math.degrees(axis_angle_error(d, fit.joint.axis)) < 1.0
    assert fit.joint.axis @ d > 0  # pulled out = positive
    assert fit.joint.upper - fit.joint.lower == pytest.approx(0.45, abs=0.01)


def test_min_sweep_rule_is_what_rejects_the_circle():
    rng = np.random.default_rng(5)
    pts, _ = drawer_track(rng, noise_m=0.0005, sagitta_m=0.006, drift_m=0.0)
    strict = fit_joint(pts)
    loose = fit_joint(pts, min_sweep_deg=0.0)
    assert strict.bic["revolute"] < strict.bic["prismatic"]  # BIC alone would call it revolute
    assert loose.joint.type is JointType.REVOLUTE
    assert strict.joint.type is JointType.PRISMATIC
    assert "min_sweep_deg" in strict.reason


def test_no_motion_is_rigid():
    rng = np.random.default_rng(1)
    pts = np.array([0.5, -0.2, 1.0]) + rng.normal(scale=0.003, size=(200, 3))
    fit = fit_joint(pts)
    assert fit.joint.type is JointType.RIGID
    assert fit.joint.lower == fit.joint.upper == 0.0
    exact = fit_joint(np.tile([1.0, 2.0, 3.0], (10, 1)))
    assert exact.joint.type is JointType.RIGID


def test_exact_circle_and_line_without_noise():
    rng = np.random.default_rng(0)
    pts, axis, origin, _ = door_arc(rng, noise_m=0.0, n=50)
    j = fit_joint(pts).joint
    assert j.type is JointType.REVOLUTE
    assert math.degrees(axis_angle_error(axis, j.axis)) < 1e-3
    line = np.outer(np.linspace(0, 0.3, 20), [1.0, 2.0, 2.0]) / 3.0
    j = fit_joint(line).joint
    assert j.type is JointType.PRISMATIC
    assert j.upper == pytest.approx(0.3, abs=1e-6)


def test_degenerate_inputs_raise_clear_errors():
    with pytest.raises(KinematicsError, match="at least 3 samples"):
        fit_joint(np.zeros((2, 3)))
    with pytest.raises(KinematicsError, match="NaN"):
        fit_joint(np.array([[0, 0, 0], [1, np.nan, 0], [2, 0, 0], [3, 0, 0.0]]))
    with pytest.raises(KinematicsError, match=r"shape \(n_samples, 3\)"):
        fit_joint(np.zeros((10, 2)))
    with pytest.raises(KinematicsError, match="method"):
        fit_joint(np.random.default_rng(0).normal(size=(10, 3)), method="magic")


def test_paper_rule_eq4_truth_table():
    # Y = 0 exactly when g_x = g_y = 0
    for gx in (0, 1):
        for gy in (0, 1):
            for gz in (0, 1):
                g = np.array([[gx, gy, gz]], float)
                y, _ = paper_type_rule(g, zero_tol_m=0.5)
                expect = (gx + gy + gz - gx * gy * gz) * (gx + gy - gx * gy)
                assert y[0] == expect
                assert (y[0] == 0) == (gx == 0 and gy == 0)


def test_paper_method_where_it_holds_and_where_it_breaks():
    t = np.linspace(0, 0.4, 100)[:, None]
    z_slide = np.array([0.3, 0.2, 0.1]) + t * [0, 0, 1]
    x_slide = np.array([0.3, 0.2, 0.1]) + t * [1, 0, 0]
    assert fit_joint(z_slide, method="paper").joint.type is JointType.PRISMATIC
    # as written, a slide along x is "revolute": the rule depends on the frame
    assert fit_joint(x_slide, method="paper").joint.type is JointType.REVOLUTE
    # a hinge along z through the frame's origin: the angle range theta = arctan(g_i/g_j) is right
    ang = np.radians(np.linspace(10, 80, 100))
    door = np.column_stack([0.5 * np.cos(ang), 0.5 * np.sin(ang), np.full(100, 0.2)])
    fit = fit_joint(door, method="paper")
    assert fit.joint.type is JointType.REVOLUTE
    assert abs(fit.joint.axis[2]) == 1.0
    assert fit.joint.upper == pytest.approx(math.radians(70), abs=1e-6)
    # the same door with its hinge away from the origin: the angle range is wrong
    fit_off = fit_joint(door + [1.0, 1.0, 0.0], method="paper")
    assert abs(fit_off.joint.upper - math.radians(70)) > math.radians(10)


def test_demos_bic_and_paper_average():
    rng = np.random.default_rng(9)
    base = np.random.default_rng(1)
    axis = np.array([0.0, 0.0, 1.0])
    origin = np.zeros(3)
    demos = []
    for _ in range(3):
        pts, _, _, _ = door_arc(
            np.random.default_rng(1),
            n=int(rng.integers(200, 300)),
            radius=0.5,
            sweep_deg=70,
            noise_m=0.0,
            axis=axis,
            origin=origin,
        )
        demos.append(pts + rng.normal(scale=0.003, size=pts.shape))
    fit = fit_joint_from_demos(demos)
    assert fit.joint.type is JointType.REVOLUTE
    assert math.degrees(axis_angle_error(axis, fit.joint.axis)) < 0.5
    assert fit.joint.upper == pytest.approx(math.radians(70), abs=math.radians(2))
    paper = fit_joint_from_demos(demos, method="paper")
    assert paper.joint.type is JointType.REVOLUTE
    assert base is not None
    with pytest.raises(KinematicsError, match="non-empty list"):
        fit_joint_from_demos([])
