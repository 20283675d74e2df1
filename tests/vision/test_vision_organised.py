"""The organised-image segmentation (object_cloud_from_depth(method="image")) against the
voxel-grid path on every pixel (method="points"), which it must reproduce."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import InputError, VisionError
from artimodel.geometry import points_from_depth
from artimodel.vision import extract_skeleton, object_cloud_from_depth
from artimodel.vision import synthetic as sy
from artimodel.vision.organised import _grid_clusters, sample_stride

CAM = sy.look_at([0.3, -1.4, 1.3], [0.0, 0.0, 0.5])


def _jaccard(a, b):
    return np.count_nonzero(a & b) / max(np.count_nonzero(a | b), 1)


@pytest.fixture(scope="module")
def scene():
    shape = sy.l_shape(elbow=(0.0, 0.0, 0.6))
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.006)
    intr = sy.kinect_intrinsics()
    _, depth = sy.synthetic_cloud(shape, CAM, intr, np.random.default_rng(1), background=bg)
    return shape, depth, intr


def test_stride_is_half_a_voxel_at_1_5_m():
    intr = sy.kinect_intrinsics()  # f = 525 px: 1 cm at 1.5 m is 3.5 px
    assert sample_stride(0.01, intr) == 2
    assert sample_stride(0.002, intr) == 1
    assert sample_stride(0.03, intr) == 5


def test_image_path_reproduces_the_points_path(scene):
    shape, depth, intr = scene
    a = object_cloud_from_depth(depth, intr, CAM, method="image")
    b = object_cloud_from_depth(depth, intr, CAM, method="points")
    assert a.input_mask.shape == b.input_mask.shape
    assert _jaccard(a.input_mask, b.input_mask) >= 0.99
    # same rows of the same back-projection
    pts, _ = points_from_depth(depth, intr, CAM)
    assert np.allclose(a.points, pts[a.input_mask], atol=1e-9)
    assert [p.removed for p in a.planes][:2] == [True, True]
    assert a.base_normal is not None and a.base_normal[2] > 0.99
    ska = extract_skeleton(a.points, base_normal=a.base_normal).skeleton
    skb = extract_skeleton(b.points, base_normal=b.base_normal).skeleton
    assert (len(ska.lines), ska.n_roots, ska.n_links) == (len(skb.lines), skb.n_roots, skb.n_links)
    assert {"voxels", "robot_filter", "planes", "clusters", "full_resolution", "total"} <= set(
        a.timings
    )


def test_image_size_not_a_multiple_of_the_stride():
    from artimodel.types import Intrinsics

    k = sy.kinect_intrinsics()
    intr = Intrinsics(639, 479, k.fx, k.fy, k.cx, k.cy)
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.006)
    _, depth = sy.synthetic_cloud(
        sy.l_shape(elbow=(0.0, 0.0, 0.6)), CAM, intr, np.random.default_rng(2), background=bg
    )
    a = object_cloud_from_depth(depth, intr, CAM, method="image")
    b = object_cloud_from_depth(depth, intr, CAM, method="points")
    assert _jaccard(a.input_mask, b.input_mask) >= 0.99


def test_image_path_keeps_voxel_resolution_off(scene):
    from artimodel.vision import SegmentationParams

    _, depth, intr = scene
    a = object_cloud_from_depth(
        depth, intr, CAM, params=SegmentationParams(full_resolution=False), method="image"
    )
    full = object_cloud_from_depth(depth, intr, CAM, method="image")
    assert 0 < len(a.points) < len(full.points)


def test_image_path_errors(scene):
    _, depth, intr = scene
    with pytest.raises(InputError, match="method 'image' or 'points'"):
        object_cloud_from_depth(depth, intr, CAM, method="voxels")
    with pytest.raises(InputError, match="480 x 640"):
        object_cloud_from_depth(depth[:100], intr, CAM)
    with pytest.raises(VisionError, match="no valid depth"):
        object_cloud_from_depth(np.zeros_like(depth), intr, CAM)
    with pytest.raises(InputError, match="RobotPose"):
        object_cloud_from_depth(depth, intr, CAM, robot="iiwa")
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.006)
    planes_only = sy.render_depth(bg, intr, CAM)
    with pytest.raises(VisionError, match="No points left|No object found"):
        object_cloud_from_depth(planes_only, intr, CAM)


def test_grid_clusters_join_across_dropped_pixels_only_when_close():
    """Two patches 3 samples apart in the image: joined through their border samples when 1.5
    cm apart in 3-D, not when 5 cm apart."""
    r, c = np.mgrid[0:10, 0:20]
    left, right = c < 8, c > 10
    keep = left | right
    r, c = r[keep], c[keep]
    for gap, joined in ((0.015, True), (0.05, False)):
        x = np.where(c[:] < 8, c * 0.005, 7 * 0.005 + gap + (c - 11) * 0.005)
        pts = np.column_stack([x, r * 0.005, np.zeros(len(r))])
        lab = _grid_clusters(r, c, pts, (10, 20), 0.02)
        assert (len(np.unique(lab)) == 1) == joined
        assert len(np.unique(lab[c < 8])) == 1 and len(np.unique(lab[c > 10])) == 1


def test_grid_clusters_split_at_a_depth_step():
    """Image neighbours 5 cm apart in depth are different clusters (the object in front of the
    wall), 1 cm apart the same."""
    r, c = np.mgrid[0:10, 0:10]
    r, c = r.reshape(-1), c.reshape(-1)
    for step, n in ((0.05, 2), (0.01, 1)):
        z = np.where(c < 5, 1.0, 1.0 + step)
        pts = np.column_stack([c * 0.004, r * 0.004, z])
        assert len(np.unique(_grid_clusters(r, c, pts, (10, 10), 0.02))) == n


pytest.importorskip("pybullet")


@pytest.fixture(scope="module", params=[("phone_arm", (0.3, 0.3)), ("car_door", (0.1,))])
def sim_frame(request):
    name, states = request.param
    try:
        from artimodel.sim import render_frame

        depth, intr, T, mask, q = render_frame(name, list(states), seed=1)
    except Exception as exc:  # the simulator is someone else's module: skip, do not fail here
        pytest.skip(f"simulator could not render {name}: {type(exc).__name__}: {exc}")
    from artimodel.vision import RobotPose

    robot = RobotPose.from_meta({"urdf": "kuka_iiwa/model.urdf"}, q)
    _, pix = points_from_depth(depth, intr, T)
    labels = mask[pix[:, 0], pix[:, 1]]
    return depth, intr, T, robot, labels


def test_image_path_on_simulated_frames_with_the_arm(sim_frame):
    depth, intr, T, robot, labels = sim_frame
    a = object_cloud_from_depth(depth, intr, T, robot=robot, method="image")
    b = object_cloud_from_depth(depth, intr, T, robot=robot, method="points")
    assert _jaccard(a.input_mask, b.input_mask) >= 0.98
    rob, obj = labels == 1, labels >= 10
    assert a.robot_mask[rob].mean() >= 0.99  # >= 99 % of the arm removed
    assert a.robot_mask[obj].mean() <= 0.01  # <= 1 % of the object lost to it
    assert (labels[a.input_mask] >= 10).mean() >= 0.99  # the output is the object
    # the robot mask is exact where it decides object points: the same as the points path
    near = a.input_mask | b.input_mask
    assert np.array_equal(a.robot_mask[near], b.robot_mask[near])
