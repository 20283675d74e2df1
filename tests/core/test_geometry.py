"""Geometry: reprojection, transforms, fitting, voxel grid, joint-state geometry."""

import numpy as np
import pytest

from artimodel.errors import InputError
from artimodel.geometry import (
    axis_angle_error,
    depth_from_points,
    fit_line,
    fit_plane,
    invert_transform,
    joint_state_from_points,
    line_to_line_distance,
    move_along_joint,
    points_from_depth,
    rotation_about_axis,
    transform_points,
    voxel_downsample,
)
from artimodel.types import Intrinsics, Joint

INTR = Intrinsics(80, 60, 70.0, 72.0, 40.0, 29.0)


def random_transform(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = q, rng.normal(size=3)
    return T


def test_depth_round_trip_through_points():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.8, 2.0, size=(60, 80))
    depth[rng.random((60, 80)) < 0.1] = 0.0
    T = random_transform(rng)
    pts, pix = points_from_depth(depth, INTR, T)
    assert len(pts) == np.count_nonzero(depth)
    cam = transform_points(pts, invert_transform(T))
    assert np.allclose(cam[:, 2], depth[pix[:, 0], pix[:, 1]])
    back = depth_from_points(cam, INTR)
    assert np.allclose(back, depth, atol=1e-12)


def test_points_from_depth_checks_size():
    with pytest.raises(InputError, match="Expected a depth image of 60 x 80"):
        points_from_depth(np.ones((10, 10)), INTR)


def test_fit_plane_and_line_recover_ground_truth():
    rng = np.random.default_rng(1)
    n = np.array([1.0, 2.0, 2.0]) / 3
    basis = np.linalg.svd(np.eye(3) - np.outer(n, n))[0][:, :2]
    pts = rng.uniform(-1, 1, (500, 2)) @ basis.T + 0.0005 * rng.normal(size=(500, 3)) + 0.3
    normal, c = fit_plane(pts)
    assert axis_angle_error(normal, n) < np.deg2rad(0.2)
    d = np.array([0.0, 0.6, 0.8])
    line_pts = np.outer(rng.uniform(-1, 1, 300), d) + 0.001 * rng.normal(size=(300, 3))
    direction, _ = fit_line(line_pts)
    assert axis_angle_error(direction, d) < np.deg2rad(0.3)


def test_voxel_downsample_centroids():
    pts = np.array([[0.01, 0.01, 0.01], [0.02, 0.02, 0.02], [0.55, 0.0, 0.0]])
    cent, inv = voxel_downsample(pts, 0.1)
    assert len(cent) == 2
    assert np.allclose(cent[inv[0]], [0.015, 0.015, 0.015])


def test_voxel_downsample_matches_row_unique_reference():
    pts = np.random.default_rng(0).uniform(-1, 1, size=(5000, 3))
    for size in (0.01, 0.1):
        cent, inv, counts = voxel_downsample(pts, size, return_counts=True)
        keys = np.floor((pts - pts.min(axis=0)) / size).astype(np.int64)
        _, ref_inv, ref_counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        assert np.array_equal(inv, ref_inv.reshape(-1))
        assert np.array_equal(counts, ref_counts) and np.array_equal(counts, np.bincount(inv))
        for v in (0, 17, len(cent) - 1):
            assert np.allclose(cent[v], pts[inv == v].mean(axis=0))


def test_line_distances():
    assert line_to_line_distance([1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 2]) == pytest.approx(2.0)
    assert line_to_line_distance([1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 3, 4]) == pytest.approx(5.0)
    assert axis_angle_error([0, 0, 1], [0, 0, -1]) == pytest.approx(0.0)


def test_joint_state_geometry_inverts_motion():
    rng = np.random.default_rng(2)
    axis = rng.normal(size=3)
    j = Joint("revolute", axis, [0.3, -0.2, 1.0], 0, 2, reference_point=[1.0, 0.5, 0.2])
    angles = np.linspace(-0.5, 2.5, 7)
    moved = np.vstack([move_along_joint(j, j.reference_point[None], a) for a in angles])
    assert np.allclose(joint_state_from_points(j, moved), angles, atol=1e-12)
    p = Joint("prismatic", [0, 1, 0], [0, 0, 0], 0, 0.4, reference_point=[0, 0, 0])
    assert np.allclose(joint_state_from_points(p, [[0, 0.25, 0.1]]), [0.25])
    with pytest.raises(InputError, match="reference_point"):
        joint_state_from_points(Joint("revolute", [0, 0, 1], [0, 0, 0]), [[1, 0, 0]])


def test_rotation_is_proper():
    R = rotation_about_axis([1, 1, 0], 0.7)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
