"""Joint refinement from per-frame object clouds (kinematics.refine), on seeded ground truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from artimodel.errors import KinematicsError
from artimodel.geometry import (
    axis_angle_error,
    line_to_line_distance,
    rotate_about_line,
    rotation_about_axis,
)
from artimodel.kinematics.refine import refine_joints_from_clouds
from artimodel.types import Joint, JointType


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _plate(rng, n, origin, u, v, size_u, size_v):
    """Random points on a rectangle spanned by unit u, v from origin."""
    a = rng.uniform(0, size_u, n)
    b = rng.uniform(0, size_v, n)
    return origin + a[:, None] * u + b[:, None] * v


def _tilted_door_frames(seed=0, n_frames=12, noise=0.0015):
    """A 0.7 x 0.5 m door plate hinged on a tilted axis, plus a static post; fresh samples and
    Gaussian noise in every frame."""
    rng = np.random.default_rng(seed)
    axis = _unit([0.05, 0.08, 1.0])
    origin = np.array([0.9, -0.5, 0.2])
    u = _unit(np.cross(axis, [1.0, 0.0, 0.0]))  # from the hinge across the door
    states = np.linspace(0.0, 1.1, n_frames) ** 1.3
    clouds = []
    for s in states:
        door = _plate(rng, 2500, origin + 0.01 * u, u, axis, 0.7, 0.5)
        door = rotate_about_line(door, axis, origin, s)
        post = origin + rng.uniform(-0.02, 0.02, (300, 3)) + rng.uniform(0, 0.5, (300, 1)) * axis
        post = post - 0.04 * u
        cloud = np.vstack([door, post]) + rng.normal(0, noise, (2800, 3))
        clouds.append(cloud)
    truth = Joint(JointType.REVOLUTE, axis, origin, 0.0, float(states[-1]))
    return clouds, states, truth


def _coarse_from(truth, tilt_deg, shift_m=0.0, jtype=None):
    """The true joint with its axis tilted by ``tilt_deg`` and its origin shifted."""
    e = _unit(np.cross(truth.axis, [0.3, 1.0, 0.2]))
    R = rotation_about_axis(e, math.radians(tilt_deg))
    return Joint(
        jtype or truth.type,
        R @ truth.axis,
        truth.origin + shift_m * e,
        truth.lower,
        truth.upper,
        name="coarse",
        reference_point=truth.origin + 0.3 * _unit(np.cross(truth.axis, e)),
    )


def test_revolute_plate_recovers_tilted_axis_from_a_far_coarse_axis():
    clouds, states, truth = _tilted_door_frames(seed=0)
    coarse = _coarse_from(truth, tilt_deg=25.0, shift_m=0.08)
    assert math.degrees(axis_angle_error(coarse.axis, truth.axis)) > 20
    joints, fs, info = refine_joints_from_clouds([coarse], clouds, return_info=True)
    assert info.refined, info.reason
    (j,) = joints
    assert j.type is JointType.REVOLUTE
    assert j.name == "coarse"
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 0.5
    assert line_to_line_distance(j.axis, j.origin, truth.axis, truth.origin) < 0.005
    sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
    err = np.degrees(np.abs(sign * (fs[:, 0] - fs[0, 0]) - (states - states[0])))
    assert np.median(err) < 0.5 and err.max() < 1.5
    # convention: zero at the first frame, opening positive, limits the observed range
    assert fs[0, 0] == 0.0
    assert j.lower == pytest.approx(fs[:, 0].min()) and j.upper == pytest.approx(fs[:, 0].max())
    assert j.upper > 1.0


def test_revolute_coarse_of_the_wrong_type_is_corrected():
    clouds, _states, truth = _tilted_door_frames(seed=1, n_frames=10)
    coarse = _coarse_from(truth, tilt_deg=60.0, jtype=JointType.PRISMATIC)
    joints, _fs, info = refine_joints_from_clouds([coarse], clouds, return_info=True)
    assert info.type_changed
    assert joints[0].type is JointType.REVOLUTE
    assert math.degrees(axis_angle_error(joints[0].axis, truth.axis)) < 0.5


def _drawer_frames(seed=0, n_frames=10, noise=0.0015):
    """An open box (bottom, two sides, back, front) slid along a slightly tilted axis out of a
    static cabinet face."""
    rng = np.random.default_rng(seed)
    axis = _unit([-1.0, 0.06, 0.03])
    ex, ey, ez = np.eye(3)
    c0 = np.array([0.8, -0.2, 0.4])
    states = np.linspace(0.0, 0.35, n_frames)
    clouds = []
    for s in states:
        parts = [
            _plate(rng, 800, c0, ex, ey, 0.45, 0.4),  # bottom
            _plate(rng, 400, c0, ex, ez, 0.45, 0.15),  # side
            _plate(rng, 400, c0 + 0.4 * ey, ex, ez, 0.45, 0.15),  # other side
            _plate(rng, 400, c0 + 0.45 * ex, ey, ez, 0.4, 0.15),  # back
            _plate(rng, 500, c0 - 0.02 * ex - 0.02 * ey, ey, ez, 0.44, 0.2),  # front
        ]
        box = np.vstack(parts) + s * axis
        face = _plate(rng, 1500, c0 + np.array([0.0, -0.25, -0.1]), ey, ez, 0.9, 0.45)
        face = face[(face[:, 1] < c0[1] - 0.03) | (face[:, 1] > c0[1] + 0.43)]
        cloud = np.vstack([box, face])
        clouds.append(cloud + rng.normal(0, noise, cloud.shape))
    truth = Joint(JointType.PRISMATIC, axis, c0, 0.0, 0.35)
    return clouds, states, truth


def test_prismatic_box_recovers_slide_direction():
    clouds, states, truth = _drawer_frames(seed=2)
    coarse = _coarse_from(truth, tilt_deg=8.0)
    joints, fs, info = refine_joints_from_clouds([coarse], clouds, return_info=True)
    assert info.refined, info.reason
    (j,) = joints
    assert j.type is JointType.PRISMATIC
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 0.5
    sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
    err = np.abs(sign * (fs[:, 0] - fs[0, 0]) - (states - states[0]))
    assert np.median(err) < 0.003 and err.max() < 0.006


def test_frames_without_points_get_nan_states():
    clouds, _states, truth = _tilted_door_frames(seed=3, n_frames=10)
    clouds[4] = np.zeros((0, 3))
    joints, fs = refine_joints_from_clouds([_coarse_from(truth, 10.0)], clouds)
    assert np.isnan(fs[4, 0]) and np.isfinite(np.delete(fs[:, 0], 4)).all()
    assert math.degrees(axis_angle_error(joints[0].axis, truth.axis)) < 0.5


def test_a_frame_showing_something_else_is_left_out():
    """One frame segmented the floor (far more points over twice the object's size): it must
    neither become the reference frame (the most points) nor stop the refinement."""
    clouds, states, truth = _tilted_door_frames(seed=6, n_frames=10)
    rng = np.random.default_rng(6)
    floor = np.column_stack(
        [rng.uniform(-0.5, 1.5, 20000), rng.uniform(-1.5, 0.5, 20000), rng.normal(0, 0.002, 20000)]
    )
    clouds[5] = floor
    joints, fs, info = refine_joints_from_clouds(
        [_coarse_from(truth, 10.0)], clouds, return_info=True
    )
    assert info.refined, info.reason
    assert info.reference_frame != 5
    assert np.isnan(fs[5, 0]) and np.isfinite(np.delete(fs[:, 0], 5)).all()
    assert math.degrees(axis_angle_error(joints[0].axis, truth.axis)) < 0.5
    assert line_to_line_distance(joints[0].axis, joints[0].origin, truth.axis, truth.origin) < 0.005
    sign = 1.0 if joints[0].axis @ truth.axis > 0 else -1.0
    ok = np.isfinite(fs[:, 0])
    err = np.degrees(np.abs(sign * fs[ok, 0] - (states[ok] - states[0])))
    assert np.median(err) < 0.5


def test_chain_is_returned_unchanged_unless_single_joint():
    clouds, _states, truth = _tilted_door_frames(seed=4, n_frames=8)
    j0 = _coarse_from(truth, 15.0)
    j1 = _coarse_from(truth, 30.0)
    j1.parent = 0
    fs_in = np.zeros((8, 2))
    joints, fs, info = refine_joints_from_clouds(
        [j0, j1], clouds, fs_in, refine_chains=False, return_info=True
    )
    assert not info.refined and "chains are not refined" in info.reason
    assert joints[0] is j0 and joints[1] is j1 and fs.shape == (8, 2)
    # as a chain: one rigid link, no child motion to refine the second joint on
    joints, fs, info = refine_joints_from_clouds(
        [j0, j1], clouds, fs_in, return_info=True, chain_fallback=False
    )
    assert not info.refined and "chain" in info.reason
    assert joints[0] is j0 and joints[1] is j1 and fs is not None and fs.shape == (8, 2)
    # by default the failed chain falls back to one joint: the clouds show one moving link
    joints, fs, info = refine_joints_from_clouds([j0, j1], clouds, fs_in, return_info=True)
    assert info.refined, info.reason
    assert "chain" in info.chain_failed and info.chain == []
    assert len(joints) == 1 and fs.shape == (8, 1) and joints[0].name == j0.name
    assert joints[0].parent == -1
    assert math.degrees(axis_angle_error(joints[0].axis, truth.axis)) < 0.5
    assert line_to_line_distance(joints[0].axis, joints[0].origin, truth.axis, truth.origin) < 0.01
    joints, fs = refine_joints_from_clouds([j0, j1], clouds, fs_in, single_joint=True)
    assert len(joints) == 1 and fs.shape == (8, 1)
    assert math.degrees(axis_angle_error(joints[0].axis, truth.axis)) < 0.5


def test_bad_input_is_rejected_with_a_clear_message():
    clouds, _states, truth = _tilted_door_frames(seed=5, n_frames=4)
    with pytest.raises(KinematicsError, match="at least 2 per-frame object clouds"):
        refine_joints_from_clouds([truth], clouds[:1])
    with pytest.raises(KinematicsError, match=r"frame_states with shape \(4, 1\)"):
        refine_joints_from_clouds([truth], clouds, np.zeros((3, 1)))
    bad = [c.copy() for c in clouds]
    bad[2][0, 0] = np.nan
    with pytest.raises(ValueError, match="frame 2"):
        refine_joints_from_clouds([truth], bad)


def test_static_object_keeps_coarse_joint():
    rng = np.random.default_rng(6)
    base = rng.uniform(0, 0.5, (2000, 3))
    clouds = [base + rng.normal(0, 0.001, base.shape) for _ in range(6)]
    j = Joint(JointType.REVOLUTE, [0, 0, 1], [0, 0, 0], 0.0, 0.1)
    joints, _fs, info = refine_joints_from_clouds([j], clouds, return_info=True)
    assert not info.refined and "move" in info.reason
    assert joints[0] is j


def test_simulated_car_door_from_depth_frames(tmp_path):
    """A small simulated recording with Kinect noise (10 frames): the object clouds from
    ``pipeline.observe`` give the tilted hinge from a coarse joint of the wrong type. (The car
    door, because its ground truth is consistent with its rendered frames to 0.1 mm; see the
    report on the cabinet door and the dishwasher.)"""
    pytest.importorskip("pybullet")
    from artimodel.io.recording import load_recording
    from artimodel.pipeline import observe, robot_pose_for_frame
    from artimodel.sim import simulate_recording

    path = simulate_recording("car_door", tmp_path / "rec", frames=10, demos=1, seed=3)
    rec = load_recording(path)
    eye = rec.meta.T_cam2world[:3, 3]
    clouds = [
        observe(rec.points(i), robot_pose_for_frame(rec, i), view_point=eye).points
        for i in range(rec.n_frames)
    ]
    truth = rec.ground_truth.joints[0]
    coarse = Joint(JointType.PRISMATIC, [1.0, 0.0, 0.0], truth.origin, 0.0, 0.5)
    joints, fs = refine_joints_from_clouds([coarse], clouds)
    (j,) = joints
    assert j.type is JointType.REVOLUTE
    # measured 0.31 deg / 24.5 mm (Kinect noise; 0.02 deg / 0.1 mm noise-free); the position is
    # the plate's weakly observed direction (module docstring): over random_state 0-5 it spreads
    # from 2.3 to 24.5 mm (median 20 mm; before the retracking and the slide tracking 0.5 to
    # 50 mm, median 8 mm), the axis direction 0.09 to 0.31 deg (before 0.07 to 0.67 deg); on
    # the standard evaluation's 20-frame car doors the median is 1.0 mm (before 3.6 mm)
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 1.0
    assert line_to_line_distance(j.axis, j.origin, truth.axis, truth.origin) < 0.03
    gt = rec.ground_truth.frame_states[:, 0]
    sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
    err = np.degrees(np.abs(sign * (fs[:, 0] - fs[0, 0]) - (gt - gt[0])))
    assert np.median(err) < 1.0


def test_simulated_dishwasher_seen_from_both_sides(tmp_path):
    """The dishwasher's 50 mm door turns past the camera's line of sight: the closed frames show
    its outer face, the open ones (the reference) its inner face. The refinement with the other
    face starts from the screw axis of the frames that see the reference's face; from the axis
    of all tracked poses (the outer face registered onto the inner one) the thickness came out 5
    to 6 mm and the axis 35 to 36 mm off on every random state 0-2 of this recording (measured
    0.06 to 0.78 deg / 0.8 to 6.8 mm, thickness 55 to 59 mm, with the same-side start)."""
    pytest.importorskip("pybullet")
    from artimodel.io.recording import load_recording
    from artimodel.pipeline import _rest_frames, observe, robot_pose_for_frame
    from artimodel.sim import simulate_recording

    path = simulate_recording("dishwasher", tmp_path / "rec", frames=12, demos=1, seed=1)
    rec = load_recording(path)
    eye = rec.meta.T_cam2world[:3, 3]
    rest = _rest_frames(rec, rec.timestamps)
    clouds = [
        observe(rec.points(i), robot_pose_for_frame(rec, i), view_point=eye).points
        for i in range(rec.n_frames)
        if not rest[i]
    ]
    truth = rec.ground_truth.joints[0]
    (j,), _fs, info = refine_joints_from_clouds(
        [], clouds, view_point=eye, random_state=0, return_info=True
    )
    assert j.type is JointType.REVOLUTE
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 1.5
    assert line_to_line_distance(j.axis, j.origin, truth.axis, truth.origin) < 0.012
    assert info.thickness_m == pytest.approx(0.05, abs=0.015)


def _two_link_chain_frames(seed=0, n_frames=16, noise=0.0015):
    """A static post, link 1 (an L of two plates) hinged on the post about a tilted axis, and
    link 2 (an L as well) hinged at link 1's far end about another tilted axis; frames move
    joint 1 first (joint 2 still), then joint 2 (joint 1 still), as the simulated phone arm."""
    rng = np.random.default_rng(seed)
    a1 = _unit([0.04, -0.03, 1.0])
    o1 = np.array([0.8, -0.3, 0.4])
    u1 = _unit(np.cross(a1, [0.0, 1.0, 0.0]))  # along link 1
    a2 = _unit([-0.05, 0.06, 1.0])
    o2 = o1 + 0.45 * u1
    u2 = _unit(np.cross(a2, np.cross(u1, a2)))  # link 2 continues along u1 at state 0
    half = n_frames // 2
    s1 = np.concatenate([np.linspace(0.0, 0.9, half), np.full(n_frames - half, 0.9)])
    s2 = np.concatenate([np.zeros(half), np.linspace(0.0, 1.0, n_frames - half + 1)[1:]])
    w1 = _unit(np.cross(a1, u1))
    w2 = _unit(np.cross(a2, u2))
    clouds = []
    for t1, t2 in zip(s1, s2, strict=True):
        l1 = np.vstack(
            [
                _plate(rng, 900, o1 + 0.03 * u1, u1, a1, 0.4, 0.12),
                _plate(rng, 500, o1 + 0.03 * u1, u1, w1, 0.4, 0.08),
            ]
        )
        l2 = np.vstack(
            [
                _plate(rng, 800, o2 + 0.03 * u2 + 0.13 * a2, u2, a2, 0.3, 0.15),
                _plate(rng, 450, o2 + 0.03 * u2 + 0.13 * a2, u2, w2, 0.3, 0.08),
            ]
        )
        l2 = rotate_about_line(rotate_about_line(l2, a2, o2, t2), a1, o1, t1)
        l1 = rotate_about_line(l1, a1, o1, t1)
        post = o1 + rng.uniform(-0.025, 0.025, (400, 3)) - rng.uniform(0, 0.3, (400, 1)) * a1
        cloud = np.vstack([post, l1, l2])
        clouds.append(cloud + rng.normal(0, noise, cloud.shape))
    j1 = Joint(JointType.REVOLUTE, a1, o1, 0.0, 0.9, name="j1")
    j2 = Joint(JointType.REVOLUTE, a2, o2, 0.0, 1.0, name="j2", parent=0)
    return clouds, np.column_stack([s1, s2]), [j1, j2]


def test_two_link_chain_recovers_both_axes():
    clouds, states, truth = _two_link_chain_frames(seed=7)
    c1 = _coarse_from(truth[0], tilt_deg=6.0, shift_m=0.02)
    c2 = _coarse_from(truth[1], tilt_deg=8.0, shift_m=0.03)
    c1.name, c2.name, c2.parent = "j1", "j2", 0
    coarse_states = states + np.random.default_rng(1).normal(0, 0.002, states.shape)
    joints, fs, info = refine_joints_from_clouds([c1, c2], clouds, coarse_states, return_info=True)
    assert info.refined, info.reason
    assert [j.name for j in joints] == ["j1", "j2"] and [j.parent for j in joints] == [-1, 0]
    assert fs.shape == (len(clouds), 2)
    for k, (j, t) in enumerate(zip(joints, truth, strict=True)):
        assert j.type is JointType.REVOLUTE
        # the coarse axes are 6 and 8 degrees off
        assert math.degrees(axis_angle_error(j.axis, t.axis)) < 1.0, k
        assert line_to_line_distance(j.axis, j.origin, t.axis, t.origin) < 0.01, k
        sign = 1.0 if j.axis @ t.axis > 0 else -1.0
        err = np.degrees(np.abs(sign * fs[:, k] - states[:, k]))
        assert np.median(err) < 1.0, k


def test_chain_refinement_that_changes_a_joint_type_keeps_the_coarse_joints():
    """Each chain level re-decides its type from screw axes; where that disagrees with the
    coarse (node-trace) types the coarse joints come back, with the reason."""
    clouds, states, truth = _two_link_chain_frames(seed=7)
    c1 = _coarse_from(truth[0], tilt_deg=6.0, shift_m=0.02)
    c2 = _coarse_from(truth[1], tilt_deg=8.0, shift_m=0.03, jtype=JointType.PRISMATIC)
    c1.name, c2.name, c2.parent = "j1", "j2", 0  # the distal joint is revolute
    coarse_states = states + np.random.default_rng(1).normal(0, 0.002, states.shape)
    joints, fs, info = refine_joints_from_clouds([c1, c2], clouds, coarse_states, return_info=True)
    assert not info.refined and info.type_changed
    assert "changed the joint types ['revolute', 'prismatic'] -> ['revolute', 'revolute']" in (
        info.reason
    )
    assert joints[0] is c1 and joints[1] is c2 and np.array_equal(fs, coarse_states)


def _thick_door_frames(seed=0, n_frames=14, noise=0.0015, thick=0.03, states_deg=None):
    """A 0.5 x 0.7 m door box ``thick`` deep, hinged at one vertical edge on its mid-plane, that
    opens by 100 degrees past the camera's line of sight: each frame holds the points of the faces
    that turn towards the camera (a convex box hides nothing else), so the first frames show the
    front face, the last ones the back face one thickness behind, plus the free edge and top."""
    rng = np.random.default_rng(seed)
    axis = np.array([0.0, 0.0, 1.0])
    origin = np.array([0.8, -0.45, 0.3])
    eye = np.array([-0.3, 0.15, 1.8])
    w, h = 0.5, 0.7
    ex, ey, ez = np.eye(3)
    # door frame: x across from the hinge, y through the thickness (+y: front), z up; turned by
    # 90 degrees about z so that the front faces the camera at state 0
    Rz = rotation_about_axis(ez, math.pi / 2)
    faces = [  # centre, outward normal, spanning unit vectors and sizes
        (np.array([w / 2, thick / 2, h / 2]), ey, ex, ez, w, h),
        (np.array([w / 2, -thick / 2, h / 2]), -ey, ex, ez, w, h),
        (np.array([w, 0.0, h / 2]), ex, ey, ez, thick, h),
        (np.array([w / 2, 0.0, h]), ez, ex, ey, w, thick),
    ]
    states = np.radians(np.linspace(0.0, 100.0, n_frames) if states_deg is None else states_deg)
    clouds = []
    for s in states:
        R = rotation_about_axis(axis, s)
        parts = []
        for c, n, e1, e2, a, b in faces:
            m = max(10, int(12000 * a * b))
            uv = rng.uniform(-0.5, 0.5, (m, 2)) * [a, b]
            p = (c + uv[:, :1] * e1 + uv[:, 1:] * e2) @ Rz.T + origin
            p = rotate_about_line(p, axis, origin, s)
            v = eye - p
            cos = (v @ (R @ Rz @ n)) / np.linalg.norm(v, axis=1)
            parts.append(p[cos > 0.15])  # faces seen at more than ~80 degrees are lost
        post = origin + rng.uniform(-0.015, 0.015, (300, 3)) + rng.uniform(0, h, (300, 1)) * axis
        cloud = np.vstack([*parts, post - 0.03 * ey])
        clouds.append(cloud + rng.normal(0, noise, cloud.shape))
    truth = Joint(JointType.REVOLUTE, axis, origin, 0.0, float(states[-1]))
    return clouds, states, truth, eye


@pytest.mark.parametrize("seed", [0, 1])
def test_thick_door_seen_from_both_sides_with_view_point(seed):
    """Past the camera's line of sight the door shows its back face, 30 mm behind the front face:
    with the camera position the back face is matched as such (thickness fitted) and the hinge
    comes out within a few mm; without it the front face is registered onto the back face and
    the hinge moves by about a thickness (measured 13 to 29 mm on seeds 0-2, 0.5 to 1.1 with)."""
    clouds, states, truth, eye = _thick_door_frames(seed=seed)
    coarse = _coarse_from(truth, tilt_deg=3.0, shift_m=0.03)
    errs = {}
    for vp in (None, eye):
        (j,), fs, info = refine_joints_from_clouds(
            [coarse], clouds, view_point=vp, return_info=True
        )
        assert info.refined, info.reason
        sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
        st = np.degrees(np.abs(sign * (fs[:, 0] - fs[0, 0]) - (states - states[0])))
        errs[vp is None] = (
            math.degrees(axis_angle_error(j.axis, truth.axis)),
            line_to_line_distance(j.axis, j.origin, truth.axis, truth.origin),
            float(np.median(st)),
            info.thickness_m,
        )
    axis_deg, pos_m, state_deg, thick_m = errs[False]
    assert axis_deg < 0.5 and pos_m < 0.004 and state_deg < 0.3
    assert thick_m == pytest.approx(0.03, abs=0.005)
    assert errs[True][1] > 0.008  # the bias the view point removes
    assert math.isnan(errs[True][3])


def test_view_point_per_frame_and_bad_shape():
    clouds, states, truth = _tilted_door_frames(seed=8, n_frames=8)
    eye = np.array([-0.3, 0.2, 1.8])
    coarse = _coarse_from(truth, 10.0)
    (j,), _fs = refine_joints_from_clouds([coarse], clouds, view_point=np.tile(eye, (8, 1)))
    # a single sheet: no face to flip onto, nothing changes
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 0.5
    assert line_to_line_distance(j.axis, j.origin, truth.axis, truth.origin) < 0.005
    with pytest.raises(KinematicsError, match=r"view_point with shape \(3,\) or \(8, 3\)"):
        refine_joints_from_clouds([coarse], clouds, view_point=np.zeros((7, 3)))


def _visible_box(rng, centre, axes, size, eye, moves, density=1.2e5):
    """Points on the faces of a box (``axes``: unit box axes as columns, ``size``: full sizes)
    moved by the rigid motions ``moves`` (list of (R, o): p -> R (p - o) + o, applied in turn),
    keeping only the faces whose outward normal faces ``eye`` (each frame shows the faces the
    camera sees, as a depth frame does)."""
    pts = []
    for i in range(3):
        j, k = [m for m in range(3) if m != i]
        n = int(density * size[j] * size[k])
        for sgn in (-1.0, 1.0):
            a = rng.uniform(-0.5, 0.5, (n, 1)) * size[j]
            b = rng.uniform(-0.5, 0.5, (n, 1)) * size[k]
            p = centre + sgn * 0.5 * size[i] * axes[:, i] + a * axes[:, j] + b * axes[:, k]
            nrm = sgn * axes[:, i]
            for R, o in moves:
                p, nrm = (p - o) @ R.T + o, R @ nrm
            if (eye - p.mean(axis=0)) @ nrm > 0:
                pts.append(p)
    return np.vstack(pts)


def _phone_arm_frames(seed=0, n_frames=20, noise=0.001, dense_first=3):
    """The phone arm's geometry (post, 0.36 m tube with a knob, 0.30 m tube at 40 degrees with a
    plate at its end; parallel vertical axes), seen from a camera above: joint 1 turns by 70
    degrees (frames 0-10), then joint 2 by 68 degrees (joint 1 still); each frame holds the box
    faces the camera sees, the first ``dense_first`` frames with 1.5 times the points (as the
    robot's gripper hides part of the object once it holds the plate)."""
    rng = np.random.default_rng(seed)
    z = np.array([0.0, 0.0, 1.0])
    o1, u1 = np.array([1.0, -0.2, 0.45]), np.array([0.0, 1.0, 0.0])
    o2 = o1 + 0.36 * u1
    u2 = np.array([-math.sin(math.radians(40.0)), math.cos(math.radians(40.0)), 0.0])
    ax1 = np.column_stack([u1, np.cross(z, u1), z])
    ax2 = np.column_stack([u2, np.cross(z, u2), z])
    eye = np.array([-0.2, 0.29, 1.8])
    n1 = 11
    s1 = np.concatenate([np.linspace(0.0, math.radians(70.0), n1), np.full(n_frames - n1, 1.0)])
    s1[n1:] = s1[n1 - 1]
    s2 = np.concatenate([np.zeros(n1), np.linspace(0.0, math.radians(68.0), n_frames - n1 + 1)[1:]])
    clouds = []
    for f, (t1, t2) in enumerate(zip(s1, s2, strict=True)):
        rho = 1.8e5 if f < dense_first else 1.2e5
        m1 = [(rotation_about_axis(z, t1), o1)]
        m2 = [(rotation_about_axis(z, t2), o2), *m1]
        end = o2 + 0.30 * u2 + 0.03 * z + 0.02 * np.cross(z, u2)
        cloud = np.vstack(
            [
                _visible_box(rng, o1 - 0.09 * z, np.eye(3), (0.05, 0.05, 0.16), eye, [], rho),
                _visible_box(rng, o1 + 0.18 * u1, ax1, (0.36, 0.03, 0.03), eye, m1, rho),
                _visible_box(rng, o2, ax1, (0.04, 0.04, 0.03), eye, m1, rho),
                _visible_box(rng, o2 + 0.15 * u2 + 0.03 * z, ax2, (0.30, 0.03, 0.03), eye, m2, rho),
                _visible_box(rng, end, ax2, (0.08, 0.02, 0.15), eye, m2, rho),
            ]
        )
        clouds.append(cloud + rng.normal(0, noise, cloud.shape))
    j1 = Joint(JointType.REVOLUTE, z, o1, 0.0, float(s1.max()), name="j1")
    j2 = Joint(JointType.REVOLUTE, z, o2, 0.0, float(s2.max()), name="j2", parent=0)
    return clouds, np.column_stack([s1, s2]), [j1, j2], eye


@pytest.mark.parametrize("seed", [1, 5])
def test_chain_children_fitted_only_near_the_frames_where_they_move(seed):
    """The run of frames where the links move rigidly together can stop short of frames where
    only the root moves (here: coarse child states that wander in frames 0-2 put the run at
    frames 3-10). Those frames are no frames where a child moves: taken for such, the child was
    fitted on frames with the root at 0 and at 70 degrees (its reference frame one of the
    first), link 1 seen from other sides looked like moving points and joint 2 came out 12 to
    15 mm off here (seeds 1 and 5; on the noise-free simulated phone arm 491 mm)."""
    clouds, states, truth, eye = _phone_arm_frames(seed)
    c1 = Joint(
        JointType.REVOLUTE,
        _unit([0.03, 0.02, 1.0]),
        truth[0].origin + [0.01, 0.01, 0.0],
        0.0,
        1.2,
        name="j1",
    )
    c2 = Joint(
        JointType.REVOLUTE,
        _unit([-0.03, 0.04, 1.0]),
        truth[1].origin + [0.02, -0.01, 0.0],
        0.0,
        1.2,
        name="j2",
        parent=0,
    )
    coarse_states = states.copy()
    coarse_states[0:3, 1] += np.radians([3.0, 6.0, 9.0])  # joint 2 rests there in truth
    joints, fs, info = refine_joints_from_clouds(
        [c1, c2], clouds, coarse_states, view_point=eye, random_state=seed, return_info=True
    )
    assert info.refined, info.reason
    assert info.child_frames == list(range(11, 20))  # joint 2 moves from frame 11 on
    # measured (seeds 1 / 5): joint 1 0.31 / 0.32 deg, 11.7 / 9.5 mm (the same before);
    # joint 2 0.41 / 0.43 deg, 2.6 / 3.5 mm (before: 0.35 / 0.42 deg, 15.2 / 12.2 mm)
    for k, (j, t, tol) in enumerate(zip(joints, truth, (0.015, 0.006), strict=True)):
        assert math.degrees(axis_angle_error(j.axis, t.axis)) < 1.0, k
        assert line_to_line_distance(j.axis, j.origin, t.axis, t.origin) < tol, k


# ----------------------------------------------------------------------------------------------
# without a coarse joint (joints=[]): the joint from the clouds alone, or a refusal


def test_no_coarse_joint_turning_plate():
    clouds, states, truth = _tilted_door_frames(seed=0, n_frames=8)
    joints, fs, info = refine_joints_from_clouds([], clouds, return_info=True)
    assert info.refined, info.reason
    (j,) = joints
    assert j.type is JointType.REVOLUTE and j.name == "joint_0" and j.parent == -1
    assert not info.type_changed
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 0.5
    assert line_to_line_distance(j.axis, j.origin, truth.axis, truth.origin) < 0.005
    sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
    err = np.degrees(np.abs(sign * fs[:, 0] - (states - states[0])))
    assert np.median(err) < 0.5


def test_no_coarse_joint_sliding_box_with_three_trials():
    clouds, states, truth = _drawer_frames(seed=1, n_frames=6)
    joints, fs, info = refine_joints_from_clouds([], clouds, return_info=True, n_trials=3)
    assert info.refined, info.reason
    (j,) = joints
    assert j.type is JointType.PRISMATIC
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 0.5
    assert len(info.trials) == 3 and all(t.refined for t in info.trials)
    assert info.axis_spread_deg < 1.0
    sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
    err = np.abs(sign * fs[:, 0] - (states - states[0]))
    assert np.median(err) < 0.003
    assert j.upper == pytest.approx(0.35, abs=0.01)


def test_no_coarse_joint_static_object_is_not_refined():
    rng = np.random.default_rng(6)
    base = rng.uniform(0, 0.5, (2000, 3))
    clouds = [base + rng.normal(0, 0.001, base.shape) for _ in range(6)]
    joints, fs, info = refine_joints_from_clouds([], clouds, return_info=True, n_trials=3)
    assert not info.refined and "move" in info.reason
    assert joints == [] and fs.shape == (6, 0)
    joints, fs = refine_joints_from_clouds([], clouds)
    assert joints == [] and fs.shape == (6, 0)


def _vanishing_part_frames(seed=0, n_frames=10, noise=0.001):
    """A static L of two plates whose far third is missing from the second half of the frames
    (hidden by the arm, or dropped by the segmentation): nothing moves."""
    rng = np.random.default_rng(seed)
    ex, ey, ez = np.eye(3)
    base = np.vstack(
        [
            _plate(rng, 3000, np.zeros(3), ex, ey, 0.6, 0.4),
            _plate(rng, 1500, np.zeros(3), ex, ez, 0.6, 0.3),
        ]
    )
    clouds = []
    for i in range(n_frames):
        b = base if i < n_frames // 2 else base[base[:, 0] < 0.35]
        clouds.append(b + rng.normal(0, noise, b.shape))
    return clouds


@pytest.mark.parametrize("seed", [0, 1])
def test_a_part_that_vanishes_without_moving_is_no_moving_part(seed):
    """Points that leave the frames without appearing elsewhere are no moving link: the motion
    tracked for them explains none (before: a slide of the missing part within the plates)."""
    clouds = _vanishing_part_frames(seed)
    joints, fs, info = refine_joints_from_clouds([], clouds, return_info=True)
    assert not info.refined and "no moving part" in info.reason
    assert joints == [] and fs.shape == (10, 0)
    coarse = Joint(JointType.PRISMATIC, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0, 0.2)
    joints, fs, info = refine_joints_from_clouds([coarse], clouds, return_info=True)
    assert not info.refined and joints[0] is coarse


def _hiding_drawer_frames(seed=0, n_frames=10, noise=0.001):
    """A drawer (bottom, two low sides, a low front) slid 0.2 m out of a cabinet front along a
    slightly tilted axis, seen from the front: what is still inside the cabinet is hidden, so the
    bottom and sides grow as it opens (they slide within themselves) and only the front strip
    and their outline show the slide."""
    rng = np.random.default_rng(seed)
    axis = _unit([-1.0, 0.03, 0.02])
    ex, ey, ez = np.eye(3)
    c0 = np.array([0.7, -0.2, 0.5])
    states = np.linspace(0.0, 0.2, n_frames)
    clouds = []
    for st in states:
        box = np.vstack(
            [
                _plate(rng, 1500, c0 + 0.01 * ex, ex, ey, 0.35, 0.3),
                _plate(rng, 400, c0 + 0.01 * ex, ex, ez, 0.35, 0.08),
                _plate(rng, 400, c0 + 0.01 * ex + 0.3 * ey, ex, ez, 0.35, 0.08),
                _plate(rng, 300, c0 + 0.06 * ez, ey, ez, 0.3, 0.04),
            ]
        )
        box = box + st * axis
        box = box[box[:, 0] < c0[0] + 0.015]  # inside the cabinet: hidden
        face = _plate(rng, 6000, c0 + np.array([0.0, -0.3, -0.3]), ey, ez, 0.9, 0.8)
        hole = (
            (face[:, 1] > c0[1] - 0.01)
            & (face[:, 1] < c0[1] + 0.31)
            & (face[:, 2] > c0[2] - 0.01)
            & (face[:, 2] < c0[2] + 0.11)
        )
        top = _plate(rng, 4000, c0 + np.array([0.0, -0.3, 0.5]), ex, ey, 0.4, 0.9)
        cloud = np.vstack([box, face[~hole], top])
        clouds.append(cloud + rng.normal(0, noise, cloud.shape))
    return clouds, states, Joint(JointType.PRISMATIC, axis, c0, 0.0, 0.2)


@pytest.mark.parametrize("seed", [0, 2])
def test_drawer_hidden_inside_the_cabinet_is_tracked_as_a_slide(seed):
    """Rigid ICP turns such a drawer (before: revolute, 88-90 degrees off, on seeds 0-2); the
    slide tracking follows it (measured 0.5 to 1.5 degrees, states within 0.2 mm, seeds 0-3).
    Without the retracking: with it, seeds 0 and 2 come out revolute again (the drawer's bottom,
    hidden in the frames that differ most, is taken as static there: module docstring)."""
    clouds, states, truth = _hiding_drawer_frames(seed)
    (j,), fs, info = refine_joints_from_clouds([], clouds, return_info=True, retrack=False)
    assert info.refined, info.reason
    assert j.type is JointType.PRISMATIC
    assert np.isfinite(info.slide_cost_ratio)  # both trackings were compared
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 2.0
    sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
    err = np.abs(sign * fs[:, 0] - (states - states[0]))
    assert np.nanmedian(err) < 0.002
    assert j.upper == pytest.approx(0.2, abs=0.01)


def test_trials_that_disagree_refuse(monkeypatch):
    """``n_trials``: the joint is returned only when the trials agree (the medoid trial's)."""
    import artimodel.kinematics.refine as refine_mod

    clouds, _states, truth = _tilted_door_frames(seed=2, n_frames=4)
    axes = {0: [0.0, 0.0, 1.0], 1: [0.0, 0.03, 1.0], 2: [0.0, 0.5, 1.0]}

    def fake(joints, cl, fs=None, *, random_state=None, n_trials=1, return_info=False, **kw):
        j = Joint(JointType.REVOLUTE, _unit(axes[random_state]), [0.0, 0.0, 0.0], 0.0, 1.0)
        return [j], np.zeros((len(cl), 1)), refine_mod.RefineInfo(refined=True)

    monkeypatch.setattr(refine_mod, "refine_joints_from_clouds", fake)
    joints, fs, info = refine_mod._trials([], clouds, None, 3, 5.0, True, {}, 0)
    assert not info.refined and "differ by up to" in info.reason and joints == []
    assert info.axis_spread_deg == pytest.approx(math.degrees(math.atan(0.5)), abs=0.01)
    axes[2] = [0.0, -0.03, 1.0]
    joints, fs, info = refine_mod._trials([], clouds, None, 3, 5.0, True, {}, 0)
    assert info.refined and len(info.trials) == 3
    assert joints[0].axis @ _unit(axes[0]) == pytest.approx(1.0)  # the medoid


# ----------------------------------------------------------------------------------------------
# the joint optimisation's point-to-plane directions


def test_symmetric_normals_sum_agreeing_normals_whatever_their_sign():
    from artimodel.kinematics.registration import SYM_AGREE_DEG, _symmetric_normals

    ref = np.array([[0.0, 0.0, 1.0]] * 3)
    t = math.radians(20.0)
    far = math.radians(SYM_AGREE_DEG + 10.0)
    frame = np.array(
        [
            [math.sin(t), 0.0, math.cos(t)],
            [-math.sin(t), 0.0, -math.cos(t)],
            [math.sin(far), 0.0, math.cos(far)],
        ]
    )
    out = _symmetric_normals(ref, frame)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0)
    half = [math.sin(t / 2), 0.0, math.cos(t / 2)]
    np.testing.assert_allclose(out[0], half, atol=1e-12)  # the bisector
    np.testing.assert_allclose(out[1], half, atol=1e-12)  # PCA normals have no sign
    np.testing.assert_allclose(out[2], ref[2])  # one of them straddles two faces: the reference's


def test_optimise_with_reference_normals_tilted_along_one_edge():
    """The reference frame's normals along the door's top edge tilted by 10 degrees towards the
    axis (the CabinetTall_46236 door against the cabinet's top plate in the reference frame:
    PCA neighbourhoods that reach into the adjoining face): along them alone the optimised axis
    came out 0.30 to 0.92 degrees off (seeds 0-3, median 0.55; 0.09 to 0.13 with the true
    normals), with the frames' normals summed in (``_symmetric_normals``) 0.06 to 0.48 (median
    0.25)."""
    from scipy.spatial import cKDTree

    from artimodel.geometry import voxel_downsample
    from artimodel.kinematics.joint_optimisation import _optimise
    from artimodel.kinematics.registration import _Frame, _normals

    errs = []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        axis = _unit([0.05, 0.08, 1.0])
        origin = np.array([0.9, -0.5, 0.2])
        u = _unit(np.cross(axis, [1.0, 0.0, 0.0]))
        states = np.linspace(0.0, 1.1, 10) ** 1.3
        voxel = 0.01
        frames = []
        for s in states:
            door = _plate(rng, 1500, origin + 0.01 * u, u, axis, 0.4, 0.3)
            door = rotate_about_line(door, axis, origin, s) + rng.normal(0, 0.002, door.shape)
            p, _ = voxel_downsample(door, voxel)
            frames.append(_Frame(p, _normals(p), cKDTree(p)))
        src = frames[0].pts
        w = _unit(np.cross(u, axis))
        nrm = np.tile(w, (len(src), 1))
        h = (src - origin) @ axis
        nrm[h > h.max() - 0.05] += math.radians(10.0) * axis
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        a0 = _unit(axis + np.array([0.03, -0.02, 0.0]))
        s0 = states + rng.normal(0, 0.01, len(states))
        radii = [4 * voxel, 3 * voxel, 2 * voxel, 1.5 * voxel, 1.5 * voxel]
        a = _optimise(
            JointType.REVOLUTE, a0, origin + 0.01 * w, s0, src, frames, 0, voxel, radii, nrm
        )[0]
        errs.append(math.degrees(axis_angle_error(a, axis)))
    assert np.median(errs) < 0.4 and max(errs) < 0.7, np.round(errs, 2)


def test_thick_door_whose_back_face_shows_at_grazing_incidence():
    """The cabinet door's case: the door opens to 82.5 degrees only, so past the camera's line of
    sight (61 degrees) its back face, 20 mm behind the front face, shows at cosines of 0.15 to
    0.38 to the camera (at 7 of 17 frames, as the simulated cabinet door's opening slows down).
    With ``FLIP_MARGIN`` 0.34 fewer than a quarter of any frame's points had turned away that far:
    no frame was taken to see the other face, the front face was registered onto the back face
    and the hinge came out 12 to 14 mm off, the thickness 0 (seeds 0-2; 0.1 to 0.2 mm, 19.7 to
    20.2 mm now)."""
    states_deg = np.r_[np.linspace(0.0, 60.0, 10), np.linspace(67.0, 82.5, 7)]
    clouds, states, truth, eye = _thick_door_frames(seed=0, thick=0.02, states_deg=states_deg)
    (j,), fs, info = refine_joints_from_clouds([], clouds, view_point=eye, return_info=True)
    assert info.refined, info.reason
    assert math.degrees(axis_angle_error(j.axis, truth.axis)) < 0.3
    assert line_to_line_distance(j.axis, j.origin, truth.axis, truth.origin) < 0.003
    assert info.thickness_m == pytest.approx(0.02, abs=0.004)
    sign = 1.0 if j.axis @ truth.axis > 0 else -1.0
    st = np.degrees(np.abs(sign * (fs[:, 0] - fs[0, 0]) - (states - states[0])))
    assert np.median(st) < 0.3


def test_optimise_with_a_second_reference_frame():
    """``_optimise(second=...)``: the moving points of an opened frame (front face, free edge)
    moved to every other frame, the reference frame included, with the same joint; the second
    frame's state is a parameter of both sets of residuals. From a start 15 mm off along the
    closed door's normal, 1 degree tilted and with states 1 degree off, the joint and every
    state (the reference's fixed) come back to the truth."""
    from scipy.spatial import cKDTree

    from artimodel.geometry import voxel_downsample
    from artimodel.kinematics.joint_optimisation import _optimise
    from artimodel.kinematics.moving_points import SRC_NORMAL_K
    from artimodel.kinematics.registration import _Frame, _normals, _orient

    states_deg = np.linspace(0.0, 50.0, 8)
    clouds, states, truth, eye = _thick_door_frames(seed=3, thick=0.02, states_deg=states_deg)
    voxel = 0.008
    frames = []
    for c in clouds:
        p, _ = voxel_downsample(c, voxel)
        frames.append(_Frame(p, _normals(p), cKDTree(p)))
    eyes = np.tile(eye, (len(clouds), 1))
    rng = np.random.default_rng(0)

    def points(k, n):
        p = frames[k].pts[rng.choice(len(frames[k].pts), n, replace=False)]
        near = np.linalg.norm(np.cross(p - truth.origin, truth.axis), axis=1) > 0.03  # no post
        p = p[near]
        return p, _orient(_normals(p, SRC_NORMAL_K, clouds[k]), p, eye)

    src, nrm = points(0, 600)
    r2 = len(clouds) - 1
    second = (r2, *points(r2, 300))
    e = rotation_about_axis([0.0, 1.0, 0.0], math.radians(1.0))
    a0 = e @ truth.axis
    o0 = truth.origin + np.array([-0.015, 0.0, 0.0])  # along the closed door's normal
    s0 = states + math.radians(1.0) * np.r_[0.0, np.ones(len(states) - 1)]
    radii = [4 * voxel, 3 * voxel, 2 * voxel, 1.5 * voxel, 1.5 * voxel]
    a, o, s, rms, _inl, _t = _optimise(
        JointType.REVOLUTE, a0, o0, s0, src, frames, 0, voxel, radii, nrm, eyes, 0.0, second
    )
    assert math.degrees(axis_angle_error(a, truth.axis)) < 0.2
    assert line_to_line_distance(a, o, truth.axis, truth.origin) < 0.002
    assert s[0] == s0[0]
    assert np.max(np.abs(np.degrees(s - states))) < 0.3  # the second frame's state included
    assert rms < 0.003


# ----------------------------------------------------------------------------------------------
# what the frames' depth images show (views), the trials' subsamples


def _lever_views(seed, **kw):
    from _kinsynth import LEVER_INTRINSICS, lever_on_box_frames

    from artimodel.kinematics import DepthView

    clouds, depths, T, states, axis, origin, labels = lever_on_box_frames(seed, **kw)
    views = [DepthView(d, LEVER_INTRINSICS, T) for d in depths]
    truth = Joint(JointType.REVOLUTE, axis, origin, 0.0, float(states[-1]))
    return clouds, views, T[:3, 3], states, truth, labels


def _voxel_frames(clouds, voxel):
    from scipy.spatial import cKDTree

    from artimodel.geometry import voxel_downsample
    from artimodel.kinematics.registration import _Frame, _normals

    out = []
    for c in clouds:
        p, _ = voxel_downsample(c, voxel)
        out.append(_Frame(p, _normals(p), cKDTree(p)))
    return out


@pytest.mark.parametrize("arm, drop", [(True, False), (False, True), (True, True)])
def test_views_keep_a_hidden_or_dropped_body_out_of_the_moving_points(arm, drop):
    """A lever on a box; in the frames that differ most from the first an arm-like plate hides
    most of the box's front (``arm``), or the segmentation drops the part of it that it sees
    (``drop``). From the clouds alone those box points look moved; with the frames' depth images
    (``views``) they are no evidence of motion, and the moving points are the lever's, in both
    of the refinement's tests (stage 1, and the re-choice with a joint)."""
    from scipy.spatial import cKDTree

    from artimodel.kinematics.moving_points import _moving_mask_free, _moving_mask_joint

    clouds, views, _eye, states, truth, labels = _lever_views(0, arm=arm, drop=drop)
    voxel = 0.004
    frames = _voxel_frames(clouds, voxel)
    ref_pts = frames[0].pts
    lab = labels[0][cKDTree(clouds[0]).query(ref_pts)[1]]
    lever = lab == 11
    free = [_moving_mask_free(ref_pts, frames, 0, 3 * voxel, v) for v in (None, views)]
    joint = [
        _moving_mask_joint(
            JointType.REVOLUTE, truth.axis, truth.origin, states, ref_pts, frames, 0, voxel, views=v
        )
        for v in (None, views)
    ]
    # measured on seeds 0-2 (one-off /tmp/lead9/t/masks.py): box points of stage 1 643-880 -> 0-2,
    # of the re-choice 21-22 -> 2-3;
    # the lever's 51-60 of 72 kept
    for (without, with_views), n_box in ((free, 500), (joint, 15)):
        assert (without & ~lever).sum() > n_box
        assert (with_views & ~lever).sum() <= 5
        assert (with_views & lever).sum() >= 0.9 * (without & lever).sum() > 40


def test_views_must_match_the_clouds():
    clouds, views, _eye, _s, _t, _l = _lever_views(0, n_frames=4)
    with pytest.raises(KinematicsError, match=r"Expected views as a list of 4 DepthView"):
        refine_joints_from_clouds([], clouds, views=views[:3])
    with pytest.raises(KinematicsError, match=r"Expected views\[1\] to be a DepthView or None"):
        refine_joints_from_clouds([], clouds, views=[views[0], np.zeros((150, 200)), None, None])
    with pytest.raises(KinematicsError, match=r"Expected point_share in \(0, 1\]"):
        refine_joints_from_clouds([], clouds, point_share=0.0)
    with pytest.raises(KinematicsError, match=r"Expected trial_share in \(0, 1\], got 1.5"):
        refine_joints_from_clouds([], clouds, trial_share=1.5)


def test_trials_after_the_first_use_a_share_of_the_moving_points(monkeypatch):
    import artimodel.kinematics.refine as refine_mod

    clouds, _states, _truth = _tilted_door_frames(seed=2, n_frames=4)
    shares = []

    def fake(joints, cl, fs=None, *, random_state=None, point_share=1.0, **kw):
        shares.append(point_share)
        j = Joint(JointType.REVOLUTE, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.0, 1.0)
        return [j], np.zeros((len(cl), 1)), refine_mod.RefineInfo(refined=True)

    monkeypatch.setattr(refine_mod, "refine_joints_from_clouds", fake)
    refine_mod._trials([], clouds, None, 3, 5.0, True, {}, 0)
    assert shares == [1.0, 1.0, 1.0]  # the default: every trial on all of a small link's points
    shares.clear()
    refine_mod._trials([], clouds, None, 3, 5.0, True, {}, 0, refine_mod.TRIAL_SHARE)
    assert shares == [1.0, refine_mod.TRIAL_SHARE, refine_mod.TRIAL_SHARE]


def test_agreeing_trials_give_their_mean_axis():
    """Three trials' axes 1 degree about z (one of them given the other way round): the joint
    has their mean, z, through the mean of their origins at the medoid's reference point's
    height; states and limits stay the medoid's."""
    from artimodel.kinematics.refine import _mean_joint

    tilt = math.radians(1.0)
    dirs = [(math.cos(p), math.sin(p)) for p in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)]
    axes = [np.array([math.sin(tilt) * c, math.sin(tilt) * s, math.cos(tilt)]) for c, s in dirs]
    axes[2] = -axes[2]
    origins = [np.array([0.5 + 0.002 * i, 0.2, 0.1 * i]) for i in range(3)]
    trials = [
        Joint(JointType.REVOLUTE, a, o, -0.1, 1.2, "lever", reference_point=[0.6, 0.2, 0.3])
        for a, o in zip(axes, origins, strict=True)
    ]
    out = _mean_joint(trials[0], trials)
    np.testing.assert_allclose(out.axis, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(out.origin, [0.502, 0.2, 0.3], atol=1e-12)
    assert (out.lower, out.upper, out.name) == (-0.1, 1.2, "lever")
    slides = [dataclasses.replace(t, type=JointType.PRISMATIC) for t in trials]
    out = _mean_joint(slides[1], slides)
    np.testing.assert_allclose(out.axis, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(out.origin, slides[1].origin)


def test_trials_that_agree_return_their_mean_axis(monkeypatch):
    """_trials hands the agreeing trials to _mean_joint: trials 1 degree about z (by random
    state) give z, not the medoid's axis."""
    import artimodel.kinematics.refine as refine_mod

    clouds, _states, _truth = _tilted_door_frames(seed=2, n_frames=4)
    tilt = math.radians(1.0)

    def fake(joints, cl, fs=None, *, random_state=None, point_share=1.0, **kw):
        p = 2 * math.pi * random_state / 3
        a = [math.sin(tilt) * math.cos(p), math.sin(tilt) * math.sin(p), math.cos(tilt)]
        j = Joint(JointType.REVOLUTE, a, [0.0, 0.0, 0.0], 0.0, 1.0, reference_point=[1, 0, 0])
        return [j], np.zeros((len(cl), 1)), refine_mod.RefineInfo(refined=True)

    monkeypatch.setattr(refine_mod, "refine_joints_from_clouds", fake)
    js, _fs, info = refine_mod._trials([], clouds, None, 3, 5.0, True, {}, 0)
    assert info.refined
    np.testing.assert_allclose(js[0].axis, [0.0, 0.0, 1.0], atol=1e-12)
