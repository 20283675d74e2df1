"""Geometry on arrays: depth to points, rigid transforms, rotations, plane / line fitting, voxel
grid, joint-state geometry.

Pure functions; world-frame conventions: ``T_a2b`` maps points in frame a to frame b,
``p_b = T_a2b[:3, :3] @ p_a + T_a2b[:3, 3]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .types import Intrinsics
from .validation import check_points, check_transform, check_unit_vector

__all__ = [
    "points_from_depth",
    "depth_from_points",
    "transform_points",
    "invert_transform",
    "rotation_about_axis",
    "rotate_about_line",
    "fit_plane",
    "fit_line",
    "voxel_downsample",
    "component_labels",
    "axis_angle_error",
    "line_to_line_distance",
    "point_to_line_distance",
    "joint_state_from_points",
    "move_along_joint",
]


def points_from_depth(
    depth_m: ArrayLike, intrinsics: Intrinsics, T_cam2world: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Back-project a metric depth image into 3-D points.

    The camera frame is the optical frame: x right, y down, z forward (along the view ray).

    Parameters
    ----------
    depth_m : array-like, shape (height, width)
        Depth along the optical axis [m]; 0 or non-finite means no return.
    intrinsics : Intrinsics
    T_cam2world : array-like, shape (4, 4), optional
        Camera-to-world transform; points stay in the camera frame when omitted.

    Returns
    -------
    points : ndarray, shape (n_points, 3)
        One point per valid pixel, row-major order.
    pixels : ndarray, shape (n_points, 2), int
        (row, column) of each point.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.shape != (intrinsics.height, intrinsics.width):
        raise InputError(
            f"Expected a depth image of {intrinsics.height} x {intrinsics.width} px (from the "
            f"intrinsics), got shape {depth.shape}; pass the meta.json that belongs to this image"
        )
    valid = np.isfinite(depth) & (depth > 0)
    rows, cols = np.nonzero(valid)
    z = depth[valid]
    # per-column / per-row ray factors, and the rigid transform written out per coordinate:
    # about 3x faster than stacking (x, y, z) and a matrix product on a 640 x 480 frame
    x = ((np.arange(intrinsics.width) - intrinsics.cx) / intrinsics.fx)[cols] * z
    y = ((np.arange(intrinsics.height) - intrinsics.cy) / intrinsics.fy)[rows] * z
    pts = np.empty((len(z), 3))
    if T_cam2world is None:
        pts[:, 0], pts[:, 1], pts[:, 2] = x, y, z
    else:
        T = check_transform(T_cam2world, "T_cam2world")
        for k in range(3):
            pts[:, k] = T[k, 0] * x + T[k, 1] * y + T[k, 2] * z + T[k, 3]
    return pts, np.column_stack([rows, cols]).astype(np.int64)


def depth_from_points(points_cam: ArrayLike, intrinsics: Intrinsics) -> NDArray[np.float64]:
    """Project camera-frame points into a depth image (nearest point wins), 0 where none falls.

    Parameters
    ----------
    points_cam : array-like, shape (n_points, 3)

    Returns
    -------
    depth_m : ndarray, shape (height, width)
    """
    pts = check_points(points_cam)
    depth = np.full((intrinsics.height, intrinsics.width), np.inf)
    front = pts[:, 2] > 0
    pts = pts[front]
    u = np.round(pts[:, 0] * intrinsics.fx / pts[:, 2] + intrinsics.cx).astype(np.int64)
    v = np.round(pts[:, 1] * intrinsics.fy / pts[:, 2] + intrinsics.cy).astype(np.int64)
    inside = (u >= 0) & (u < intrinsics.width) & (v >= 0) & (v < intrinsics.height)
    np.minimum.at(depth, (v[inside], u[inside]), pts[inside, 2])
    depth[~np.isfinite(depth)] = 0.0
    return depth


def transform_points(points: ArrayLike, T_a2b: ArrayLike) -> NDArray[np.float64]:
    """Apply a rigid transform.

    Parameters
    ----------
    points : array-like, shape (n_points, 3)
    T_a2b : array-like, shape (4, 4)

    Returns
    -------
    points_b : ndarray, shape (n_points, 3)
    """
    T = check_transform(T_a2b)
    pts = check_points(points, allow_nan=True)
    return pts @ T[:3, :3].T + T[:3, 3]


def invert_transform(T_a2b: ArrayLike) -> NDArray[np.float64]:
    """Inverse of a rigid transform, shape (4, 4)."""
    T = check_transform(T_a2b)
    inv = np.eye(4)
    inv[:3, :3] = T[:3, :3].T
    inv[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return inv


def rotation_about_axis(axis: ArrayLike, angle_rad: float) -> NDArray[np.float64]:
    """Rotation matrix (Rodrigues), shape (3, 3), rotating by ``angle_rad`` about unit ``axis``."""
    a = check_unit_vector(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def rotate_about_line(
    points: ArrayLike, axis: ArrayLike, origin: ArrayLike, angle_rad: float
) -> NDArray[np.float64]:
    """Rotate points about the line through ``origin`` along ``axis``.

    Parameters
    ----------
    points : array-like, shape (n_points, 3)
    axis, origin : array-like, shape (3,)

    Returns
    -------
    rotated : ndarray, shape (n_points, 3)
    """
    pts = check_points(points)
    o = np.asarray(origin, dtype=np.float64)
    return (pts - o) @ rotation_about_axis(axis, angle_rad).T + o


def fit_plane(points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares plane through points (total least squares).

    The normal is the least eigenvector of the 3 x 3 scatter matrix: two matrix products, where
    an SVD of all the points (or even numpy's ``mean(axis=0)`` of an (n, 3) array) costs more.

    Parameters
    ----------
    points : array-like, shape (n_points, 3), n_points >= 3

    Returns
    -------
    normal : ndarray, shape (3,)
        Unit normal (sign arbitrary).
    centroid : ndarray, shape (3,)
        A point on the plane.
    """
    pts = check_points(points, min_points=3)
    n = len(pts)
    c = (np.ones(n) @ pts) / n
    S = pts.T @ pts - n * np.outer(c, c)
    _, v = np.linalg.eigh(S)
    return v[:, 0], c


def fit_line(points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares 3-D line through points (principal direction).

    Parameters
    ----------
    points : array-like, shape (n_points, 3), n_points >= 2

    Returns
    -------
    direction : ndarray, shape (3,)
        Unit direction (sign arbitrary).
    centroid : ndarray, shape (3,)
        A point on the line.
    """
    pts = check_points(points, min_points=2)
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    return vt[0], c


def voxel_downsample(
    points: ArrayLike, voxel_m: float, return_counts: bool = False
) -> (
    tuple[NDArray[np.float64], NDArray[np.int64]]
    | tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]
):
    """Voxel-grid filter (PCL ``VoxelGrid``): the centroid of the points of each occupied voxel.

    One integer key per voxel (int32 when the grid allows it: faster to sort), one sort, and the
    centroids by ``np.bincount``: about 5 ms for a 300k-point Kinect frame.

    Parameters
    ----------
    points : array-like, shape (n_points, 3)
    voxel_m : float
        Voxel edge length [m].
    return_counts : bool
        Also return the number of points of each voxel.

    Returns
    -------
    centroids : ndarray, shape (n_voxels, 3)
        Deterministic order (sorted by voxel index: x, then y, then z).
    inverse : ndarray, shape (n_points,), int
        Voxel index of every input point.
    counts : ndarray, shape (n_voxels,), int
        Only with ``return_counts``.
    """
    pts = check_points(points)
    if not voxel_m > 0:
        raise InputError(f"Expected a positive voxel size, got {voxel_m!r}")
    n = len(pts)
    if n == 0:
        empty = (pts.copy(), np.zeros(0, dtype=np.int64))
        return (*empty, np.zeros(0, dtype=np.int64)) if return_counts else empty
    cols = [np.ascontiguousarray(pts[:, k]) for k in range(3)]
    lo = [float(c.min()) for c in cols]
    # non-negative values: truncation is the floor
    dims = [int((float(c.max()) - m) / voxel_m) + 1 for c, m in zip(cols, lo, strict=True)]
    size = float(dims[0]) * float(dims[1]) * float(dims[2])
    if size >= 2.0**62:  # pragma: no cover - a scene of more than 2^62 voxels
        keys3 = np.floor((pts - pts.min(axis=0)) / voxel_m).astype(np.int64)
        _, inverse, counts = np.unique(keys3, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
    else:
        it = np.int32 if size < 2.0**31 else np.int64
        ks = [((c - m) / voxel_m).astype(it) for c, m in zip(cols, lo, strict=True)]
        key = (ks[0] * it(dims[1]) + ks[1]) * it(dims[2]) + ks[2]
        order = np.argsort(key)
        sorted_key = key[order]
        first = np.empty(n, dtype=bool)
        first[0] = True
        np.not_equal(sorted_key[1:], sorted_key[:-1], out=first[1:])
        inverse = np.empty(n, dtype=np.int64)
        inverse[order] = np.cumsum(first) - 1
        counts = np.diff(np.append(np.flatnonzero(first), n))
    nv = len(counts)
    sums = np.column_stack([np.bincount(inverse, weights=c, minlength=nv) for c in cols])
    cent = sums / counts[:, None]
    return (cent, inverse, counts) if return_counts else (cent, inverse)


def component_labels(n: int, pairs) -> NDArray[np.int64]:
    """Connected components of ``n`` items joined by ``pairs`` (union-find; for the few items of
    a skeleton's nodes or lines, cheaper than a sparse graph and scipy's components).

    Parameters
    ----------
    n : int
    pairs : iterable of (int, int)

    Returns
    -------
    labels : ndarray, shape (n,), int
        0, 1, ... in the order of each component's first item.
    """
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in pairs:
        ra, rb = find(int(a)), find(int(b))
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    order: dict[int, int] = {}
    return np.array([order.setdefault(find(i), len(order)) for i in range(n)], dtype=np.int64)


def axis_angle_error(a: ArrayLike, b: ArrayLike) -> float:
    """Angle between two axes ignoring sign, arccos|a.b| [rad] (Ditto's metric)."""
    ua, ub = check_unit_vector(a, "axis a"), check_unit_vector(b, "axis b")
    return float(np.arccos(np.clip(abs(float(ua @ ub)), 0.0, 1.0)))


def point_to_line_distance(
    points: ArrayLike, direction: ArrayLike, origin: ArrayLike
) -> NDArray[np.float64]:
    """Distance of each point to an infinite line, shape (n_points,)."""
    pts = check_points(np.atleast_2d(points))
    d = check_unit_vector(direction)
    rel = pts - np.asarray(origin, dtype=np.float64)
    return np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)


def line_to_line_distance(
    dir_a: ArrayLike, origin_a: ArrayLike, dir_b: ArrayLike, origin_b: ArrayLike
) -> float:
    """Shortest distance between two infinite 3-D lines [m] (Ditto's axis position error)."""
    da, db = check_unit_vector(dir_a), check_unit_vector(dir_b)
    w = np.asarray(origin_b, dtype=np.float64) - np.asarray(origin_a, dtype=np.float64)
    n = np.cross(da, db)
    nn = float(np.linalg.norm(n))
    if nn < 1e-9:  # parallel
        return float(np.linalg.norm(w - (w @ da) * da))
    return float(abs(w @ n) / nn)


def joint_state_from_points(joint, points: ArrayLike) -> NDArray[np.float64]:
    """Joint state of a point on the joint's moving link, measured from ``joint.reference_point``.

    Revolute: signed angle [rad] about ``joint.axis`` (right-hand rule) from the reference point's
    direction to the point's direction, both taken perpendicular to the axis through
    ``joint.origin``, unwrapped along the sequence. Prismatic: displacement along ``joint.axis``
    [m]. Rigid: zeros.

    Parameters
    ----------
    joint : Joint
        Needs ``reference_point``.
    points : array-like, shape (n_samples, 3)

    Returns
    -------
    states : ndarray, shape (n_samples,)
    """
    from .types import JointType

    pts = check_points(np.atleast_2d(points))
    if joint.reference_point is None:
        raise InputError(
            "Expected a joint with a reference_point (the moving point at state 0) to measure "
            "states from; fit the joint to a trajectory first"
        )
    if joint.type is JointType.RIGID:
        return np.zeros(len(pts))
    if joint.type is JointType.PRISMATIC:
        return (pts - joint.reference_point) @ joint.axis
    a = joint.axis
    ref = joint.reference_point - joint.origin
    ref = ref - (ref @ a) * a
    if np.linalg.norm(ref) < 1e-9:
        raise InputError("The joint's reference_point lies on its axis; no angle can be measured")
    e1 = ref / np.linalg.norm(ref)
    e2 = np.cross(a, e1)
    rel = pts - joint.origin
    ang = np.arctan2(rel @ e2, rel @ e1)
    return np.unwrap(ang)


def move_along_joint(joint, points: ArrayLike, delta_state: float) -> NDArray[np.float64]:
    """Move points rigidly along a joint by ``delta_state`` (rotation about the axis line [rad], or
    translation along the axis [m]).

    Parameters
    ----------
    joint : Joint
    points : array-like, shape (n_points, 3)

    Returns
    -------
    moved : ndarray, shape (n_points, 3)
    """
    from .types import JointType

    pts = check_points(points)
    if joint.type is JointType.REVOLUTE:
        return rotate_about_line(pts, joint.axis, joint.origin, delta_state)
    if joint.type is JointType.PRISMATIC:
        return pts + delta_state * joint.axis
    return pts.copy()
