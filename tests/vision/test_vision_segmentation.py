"""Object extraction: voxel grid, RANSAC background planes, Euclidean clustering."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import InputError, VisionError
from artimodel.vision import SegmentationParams, object_cloud_from_depth, object_cloud_from_points
from artimodel.vision import synthetic as sy

CAM = sy.look_at([0.3, -1.4, 1.3], [0.0, 0.0, 0.5])


@pytest.fixture(scope="module")
def scene():
    """An L of tubes standing 10 cm above a floor, a wall behind, Kinect noise."""
    shape = sy.l_shape(elbow=(0.0, 0.0, 0.6))
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.006)
    intr = sy.kinect_intrinsics()
    pts_obj, _ = sy.synthetic_cloud(shape, CAM, intr, np.random.default_rng(0), noise=False)
    pts, depth = sy.synthetic_cloud(shape, CAM, intr, np.random.default_rng(1), background=bg)
    return shape, pts, depth, intr


def test_object_extracted_from_floor_and_wall(scene):
    shape, pts, _, _ = scene
    oc = object_cloud_from_points(pts)
    # ground truth: distance to the shape's axes (tube radius 2 cm + noise)
    d = np.min(
        [
            np.linalg.norm(np.cross(oc.points - a, b - a), axis=1) / np.linalg.norm(b - a)
            for a, b in shape.axes
        ],
        axis=0,
    )
    assert np.mean(d <= 0.04) >= 0.99  # what was kept is the object
    on_obj = (
        np.min(
            [
                np.linalg.norm(np.cross(pts - a, b - a), axis=1) / np.linalg.norm(b - a)
                for a, b in shape.axes
            ],
            axis=0,
        )
        <= 0.03
    )
    assert oc.input_mask[on_obj].mean() >= 0.95  # and most of the object was kept
    removed = [p for p in oc.planes if p.removed]
    assert len(removed) >= 2
    assert oc.base_normal is not None and oc.base_normal[2] > 0.99


def test_object_cloud_from_depth_same_as_points(scene):
    _, pts, depth, intr = scene
    a = object_cloud_from_depth(depth, intr, CAM, method="points")
    b = object_cloud_from_points(pts)
    assert a.points.shape == b.points.shape
    assert np.allclose(a.points, b.points, atol=1e-12)


def test_bad_input_errors(scene):
    _, _, depth, intr = scene
    with pytest.raises(VisionError, match="no valid depth"):
        object_cloud_from_depth(np.full(depth.shape, np.nan), intr, CAM)
    with pytest.raises(InputError, match="480 x 640"):
        object_cloud_from_depth(depth[:100], intr, CAM)
    with pytest.raises(VisionError, match="got none"):
        object_cloud_from_points(np.zeros((0, 3)))
    with pytest.raises(InputError, match="positive voxel_m"):
        SegmentationParams(voxel_m=-1.0)


def test_only_planes_no_object():
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.006)
    depth = sy.render_depth(bg, sy.kinect_intrinsics(), CAM)
    from artimodel.geometry import points_from_depth

    pts, _ = points_from_depth(depth, sy.kinect_intrinsics(), CAM)
    with pytest.raises(VisionError, match="No points left|No object found"):
        object_cloud_from_points(pts)


def test_ransac_plane_recovers_a_noisy_plane():
    from artimodel.vision import ransac_plane

    rng = np.random.default_rng(3)
    n_true = np.array([0.2, -0.3, 0.93])
    n_true /= np.linalg.norm(n_true)
    u = np.cross(n_true, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n_true, u)
    st = rng.uniform(-1, 1, (30000, 2))
    plane = st[:, :1] * u + st[:, 1:] * v + 0.4 * n_true + rng.normal(0, 0.004, (30000, 1)) * n_true
    clutter = rng.uniform(-1, 1, (10000, 3))
    n, d, inl = ransac_plane(np.vstack([plane, clutter]), 0.02, 120, rng)
    assert np.degrees(np.arccos(abs(n @ n_true))) < 0.5
    assert abs(abs(d) - 0.4) < 0.002
    assert inl[:30000].mean() > 0.99


def test_stage_timings_and_view_point(scene):
    _, pts, _, _ = scene
    oc = object_cloud_from_points(pts, view_point=CAM[:3, 3])
    assert {"voxels", "robot_filter", "planes", "clusters", "total"} <= set(oc.timings)
    assert oc.timings["total"] >= oc.timings["planes"] >= 0
    with pytest.raises(InputError, match="view_point as 3 finite"):
        object_cloud_from_points(pts, robot=None, view_point=[np.nan, 0.0, 1.0])
