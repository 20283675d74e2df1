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
    a = object_cloud_from_depth(depth, intr, CAM)
    b = object_cloud_from_points(pts)
    assert np.array_equal(a.points, b.points)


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
