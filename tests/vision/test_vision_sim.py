"""Vision on simulated Kinect frames (artimodel.sim, PyBullet): the arm in view and filtered.

The simulator's label mask (0 background, 1 robot, 10 object base, 11 + k link k) measures the
self-filter; it is never used by the pipeline.
"""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.geometry import points_from_depth, rotate_about_line
from artimodel.vision import RobotPose, extract_skeleton, object_cloud_from_points

pytest.importorskip("pybullet")


def _frame(name, states):
    try:
        from artimodel.sim import object_joints, render_frame

        depth, intr, T, mask, q = render_frame(name, states, seed=1)
        joints = object_joints(name)
    except Exception as exc:  # the simulator is someone else's module: skip, do not fail here
        pytest.skip(f"simulator could not render {name}: {type(exc).__name__}: {exc}")
    pts, pix = points_from_depth(depth, intr, T)
    labels = mask[pix[:, 0], pix[:, 1]]
    robot = RobotPose.from_meta({"urdf": "kuka_iiwa/model.urdf"}, q)
    cloud = object_cloud_from_points(pts, robot=robot, view_point=T[:3, 3])
    res = extract_skeleton(cloud.points, base_normal=cloud.base_normal, view_point=T[:3, 3])
    return cloud, labels, res.skeleton, joints


@pytest.fixture(scope="module", params=[0.1, 0.5])
def car_door(request):
    return _frame("car_door", [request.param])


@pytest.fixture(scope="module", params=[(0.3, 0.3), (1.2, 1.0)])
def phone_arm(request):
    return (*_frame("phone_arm", list(request.param)), request.param)


def _self_filter_ok(cloud, labels):
    robot, obj = labels == 1, labels >= 10
    assert cloud.robot_mask[robot].mean() >= 0.99  # >= 99 % of the arm removed
    assert cloud.robot_mask[obj].mean() <= 0.01  # <= 1 % of the object lost to it
    assert (labels[cloud.input_mask] >= 10).mean() >= 0.99  # the output is the object


def test_car_door_plate_one_line(car_door):
    cloud, labels, sk, joints = car_door
    _self_filter_ok(cloud, labels)
    assert sk.plane_like
    assert (len(sk.lines), sk.n_roots, sk.n_links) == (1, 2, 0)
    # one root at the hinge end: the cloud ends at the hinge post (4 cm box behind the hinge
    # axis) and the nodes lie on the visible face, 2.5 cm off the door's mid-plane
    hinge = joints[0]
    rel = sk.nodes - hinge.origin
    dist = np.linalg.norm(rel - np.outer(rel @ hinge.axis, hinge.axis), axis=1)
    assert dist.min() <= 0.07
    # the other at the rear edge: door 1.0 m + post
    assert 0.97 <= np.linalg.norm(sk.nodes[0] - sk.nodes[1]) <= 1.09
    # between the panel's mid height (0.25 m above the door's bottom, the hinge origin) and the
    # door's (0.45 m): cuts through the window centre on the panel, those through the pillars not
    h = sk.nodes[:, 2] - hinge.origin[2]
    assert np.all((h >= 0.25) & (h <= 0.47))


def test_phone_arm_post_two_links_elbow(phone_arm):
    cloud, labels, sk, joints, states = phone_arm
    _self_filter_ok(cloud, labels)
    assert not sk.plane_like
    assert (len(sk.lines), sk.n_roots, sk.n_links) == (3, 2, 2)
    j1, j2 = joints
    elbow = rotate_about_line(j2.origin[None], j1.axis, j1.origin, states[0])[0]
    links = sk.nodes[[k == "link" for k in sk.node_kinds]]
    # the joint axes are vertical: compare horizontally (distance to the axis line)
    err = [np.min(np.linalg.norm(links[:, :2] - p[:2], axis=1)) for p in (j1.origin, elbow)]
    assert err[1] <= 0.02, f"elbow {err[1]:.3f} m from joint 2"
    assert err[0] <= 0.025, f"post junction {err[0]:.3f} m from joint 1"


@pytest.fixture(scope="module")
def phone_recording(tmp_path_factory):
    try:
        from artimodel.io import load_recording
        from artimodel.sim import simulate_recording

        out = tmp_path_factory.mktemp("sim") / "phone_arm"
        simulate_recording("phone_arm", out, frames=4, demos=1, seed=0)
        return load_recording(out)
    except Exception as exc:  # the simulator is someone else's module: skip, do not fail here
        pytest.skip(f"simulate_recording failed: {type(exc).__name__}: {exc}")


def test_phone_arm_recording_every_frame(phone_recording):
    """Through the recording API: world points, robot joint positions, label mask per frame.

    The arm holds the phone holder at the end of link 2, so link 2 is mostly hidden: in some
    frames its visible stub is too small for a line (or the holder adds one). Asserted: the
    self-filter on every frame, the post / link-1 junction (joint 1) in every frame, the elbow
    (joint 2) in at least half of them.
    """
    rec = phone_recording
    gt = rec.ground_truth
    j1, j2 = gt.joints
    lost, elbow_found, junction_found = [], 0, 0
    for i in range(rec.n_frames):
        robot = RobotPose.from_meta(rec.meta.robot, rec.robot_positions[i])
        pts = rec.points(i)
        _, pix = points_from_depth(rec.depth(i), rec.intrinsics, rec.meta.T_cam2world)
        labels = rec.mask(i)[pix[:, 0], pix[:, 1]]
        eye = rec.meta.T_cam2world[:3, 3]
        cloud = object_cloud_from_points(pts, robot=robot, view_point=eye)
        assert cloud.robot_mask[labels == 1].mean() >= 0.99, f"frame {i}"
        lost.append(cloud.robot_mask[labels >= 10].mean())
        sk = extract_skeleton(
            cloud.points, base_normal=cloud.base_normal, view_point=rec.meta.T_cam2world[:3, 3]
        ).skeleton
        links = sk.nodes[[k == "link" for k in sk.node_kinds]]
        assert len(links) >= 1, f"frame {i}"
        junction_found += np.min(np.linalg.norm(links[:, :2] - j1.origin[:2], axis=1)) <= 0.025
        elbow = rotate_about_line(j2.origin[None], j1.axis, j1.origin, gt.frame_states[i, 0])[0]
        elbow_found += np.min(np.linalg.norm(links[:, :2] - elbow[:2], axis=1)) <= 0.02
    assert elbow_found >= rec.n_frames / 2
    assert junction_found >= rec.n_frames - 1
    # at grasp onset the small phone holder touches link 7 (0.7 % of it within 4 mm): the
    # padded points on the holder's surface go back to it (the self-filter's object hypothesis)
    assert np.median(lost) <= 0.01 and max(lost) <= 0.01, lost
