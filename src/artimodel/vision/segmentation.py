"""Depth frame to object cloud (paper section 2.1.1, first paragraph).

    points (world) -> voxel grid -> robot self-filter -> RANSAC background planes -> Euclidean
    clustering -> object cloud

Background planes (floor, wall, table) are found by RANSAC one after the other; a plane is
*background* when its largest connected patch is wider than ``background_extent_m`` (the object is
smaller than that) or when it is a horizontal supporting plane under the rest of the cloud. A large
plane that is neither (the car door itself) is kept and excluded from the next RANSAC rounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InputError, VisionError
from ..geometry import fit_plane, points_from_depth, voxel_downsample
from ..types import Intrinsics
from ..validation import check_points
from ._threads import single_blas_thread
from .robot_filter import SelfFilterParams, robot_point_mask
from .robot_model import RobotPose

__all__ = [
    "SegmentationParams",
    "PlaneInfo",
    "ObjectCloud",
    "object_cloud_from_points",
    "object_cloud_from_depth",
    "ransac_plane",
    "euclidean_clusters",
]


@dataclass(frozen=True)
class SegmentationParams:
    """Parameters of the object extraction, in metres.

    Attributes
    ----------
    voxel_m : float
        Voxel-grid edge [m] of the scene (self-filter, RANSAC, clustering run on voxels).
    full_resolution : bool
        Return the object's input points (True: the skeleton picks its own resolution from the
        object's scale; a 1.5 cm tube needs finer samples than the scene voxel) or its voxels.
    plane_distance_m : float
        RANSAC inlier distance of a background plane [m] (covers Kinect noise up to ~3 m).
    min_plane_fraction : float
        A plane must hold at least this fraction of the (remaining) cloud to be considered.
    min_plane_points : int
        ... and at least this many points.
    background_extent_m : float
        A plane whose largest connected patch is wider than this is background [m].
    up : tuple of 3 floats
        World "up" (gravity opposite); a plane with normal within ``up_angle_deg`` of it that lies
        below most remaining points is a supporting plane (floor, table) and removed.
    up_angle_deg : float
    max_planes : int
        RANSAC rounds at most.
    ransac_iterations : int
        Hypotheses per round.
    cluster_tolerance_m : float
        Euclidean clustering link distance [m].
    min_cluster_points : int
        The object cluster must have at least this many voxels.
    occlusion_gap_m : float
        Clusters closer than this to the object join it [m]: the arm in front of the object cuts
        its cloud into pieces (0 turns this off).
    min_piece_fraction : float
        ... if they hold at least this fraction of the largest cluster's voxels.
    robot : SelfFilterParams
        Self-filter parameters (margin).
    random_state : int
        Seed of RANSAC.
    """

    voxel_m: float = 0.01
    full_resolution: bool = True
    plane_distance_m: float = 0.02
    min_plane_fraction: float = 0.05
    min_plane_points: int = 200
    background_extent_m: float = 2.0
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    up_angle_deg: float = 15.0
    max_planes: int = 6
    ransac_iterations: int = 120
    cluster_tolerance_m: float = 0.02
    min_cluster_points: int = 30
    occlusion_gap_m: float = 0.12
    min_piece_fraction: float = 0.02
    robot: SelfFilterParams = field(default_factory=SelfFilterParams)
    random_state: int = 0

    def __post_init__(self) -> None:
        for name in ("voxel_m", "plane_distance_m", "background_extent_m", "cluster_tolerance_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise InputError(f"Expected a positive {name} [m], got {v!r}")
        if not 0 < self.min_plane_fraction < 1:
            raise InputError(
                f"Expected min_plane_fraction in (0, 1), got {self.min_plane_fraction!r}"
            )


@dataclass
class PlaneInfo:
    """One RANSAC plane: n . x + d = 0.

    Attributes
    ----------
    normal : ndarray, shape (3,)
    offset : float
        d [m].
    n_inliers : int
    extent_m : float
        Width of its largest connected patch [m].
    removed : bool
        True for a background plane (removed), False for a plane kept as part of the scene.
    reason : str
    """

    normal: NDArray[np.float64]
    offset: float
    n_inliers: int
    extent_m: float
    removed: bool
    reason: str


@dataclass(eq=False)
class ObjectCloud:
    """The object's points and how they were found.

    Attributes
    ----------
    points : ndarray, shape (n_obj, 3)
        Object points, world frame [m]: the input points of the object's voxels
        (``full_resolution``) or the voxel centroids.
    input_mask : ndarray, shape (n_input,), bool
        Which input points belong to the object (their voxel was kept).
    robot_mask : ndarray, shape (n_input,), bool
        Which input points the self-filter removed as robot.
    planes : list of PlaneInfo
    cluster_sizes : list of int
        Non-robot voxel count of every cluster left after plane removal, largest first.
    n_input : int
    n_voxels : int
    n_robot_removed : int
        Voxels removed by the self-filter.
    base_normal : ndarray, shape (3,) or None
        Normal of the supporting plane (pointing up), for the vector field's sign convention.
    """

    points: NDArray[np.float64]
    input_mask: NDArray[np.bool_]
    robot_mask: NDArray[np.bool_]
    planes: list[PlaneInfo]
    cluster_sizes: list[int]
    n_input: int
    n_voxels: int
    n_robot_removed: int
    base_normal: NDArray[np.float64] | None = None

    def summary(self) -> dict:
        return {
            "n_input": self.n_input,
            "n_voxels": self.n_voxels,
            "n_object": len(self.points),
            "n_robot_removed": self.n_robot_removed,
            "planes": [
                {
                    "normal": p.normal.tolist(),
                    "offset": p.offset,
                    "n_inliers": p.n_inliers,
                    "extent_m": p.extent_m,
                    "removed": p.removed,
                    "reason": p.reason,
                }
                for p in self.planes
            ],
            "cluster_sizes": list(self.cluster_sizes),
        }


def ransac_plane(
    points: NDArray[np.float64],
    distance_m: float,
    n_iterations: int,
    rng: np.random.Generator,
    max_score_points: int = 2000,
) -> tuple[NDArray[np.float64], float, NDArray[np.bool_]]:
    """RANSAC plane with least-squares refinement.

    Hypotheses are scored in one batch on a random subset of at most ``max_score_points``.

    Parameters
    ----------
    points : ndarray, shape (n_points, 3), n_points >= 3

    Returns
    -------
    normal : ndarray, shape (3,)
    offset : float
        d in n . x + d = 0.
    inliers : ndarray, shape (n_points,), bool
    """
    n = len(points)
    sub = (
        points if n <= max_score_points else points[rng.choice(n, max_score_points, replace=False)]
    )
    tri = points[rng.integers(0, n, size=(n_iterations, 3))]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1)
    ok = ln > 1e-12
    nrm, tri = nrm[ok] / ln[ok, None], tri[ok]
    if len(nrm) == 0:
        return np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(n, dtype=bool)
    d = -np.einsum("ij,ij->i", nrm, tri[:, 0])
    score = (np.abs(sub @ nrm.T + d) <= distance_m).sum(axis=0)
    best = int(np.argmax(score))
    normal, off = nrm[best], d[best]
    inl = np.abs(points @ normal + off) <= distance_m
    for _ in range(2):  # least-squares refinement on the inliers
        if inl.sum() < 3:
            break
        normal, c = fit_plane(points[inl])
        off = -float(normal @ c)
        inl = np.abs(points @ normal + off) <= distance_m
    return normal, float(off), inl


def euclidean_clusters(points: NDArray[np.float64], tolerance_m: float) -> NDArray[np.int64]:
    """Euclidean clustering (PCL's EuclideanClusterExtraction): connected components of the graph
    linking points closer than ``tolerance_m``.

    Parameters
    ----------
    points : ndarray, shape (n_points, 3)

    Returns
    -------
    labels : ndarray, shape (n_points,), int
        Cluster index, 0 for the largest cluster, 1 for the next, ...
    """
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(tolerance_m, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    sizes = np.bincount(lab)
    rank = np.empty_like(sizes)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
    return rank[lab].astype(np.int64)


def _patch_extent(points: NDArray[np.float64], cell: float) -> float:
    """Width (largest principal extent) of the largest connected patch, on a coarse grid."""
    if len(points) < 3:
        return 0.0
    coarse, _ = voxel_downsample(points, cell)
    lab = euclidean_clusters(coarse, cell * 1.75)
    patch = coarse[lab == 0]
    if len(patch) < 3:
        return 0.0
    c = patch - patch.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    proj = c @ vt[0]
    return float(proj.max() - proj.min() + cell)


@single_blas_thread
def object_cloud_from_points(
    points_world: ArrayLike,
    params: SegmentationParams | None = None,
    robot: RobotPose | None = None,
) -> ObjectCloud:
    """Extract the object's points from a scene cloud.

    Parameters
    ----------
    points_world : array-like, shape (n_input, 3)
        Scene points in the world frame [m] (``Recording.points(i)``).
    params : SegmentationParams, optional
    robot : RobotPose, optional
        The arm at this frame's joint positions; its points are removed first.

    Returns
    -------
    ObjectCloud

    Raises
    ------
    VisionError
        Empty input, nothing left after the robot / plane removal, or no cluster large enough.
    """
    params = params or SegmentationParams()
    pts = check_points(points_world, "scene points")
    if len(pts) == 0:
        raise VisionError("Expected a scene cloud with points, got none (the depth frame is empty)")
    rng = np.random.default_rng(params.random_state)
    vox, inverse = voxel_downsample(pts, params.voxel_m)
    n_vox = len(vox)
    alive = np.ones(n_vox, dtype=bool)
    robot_vox = np.zeros(n_vox, dtype=bool)
    if robot is not None:
        robot_vox = robot_point_mask(vox, robot, params.robot)
        alive &= ~robot_vox
    if alive.sum() == 0:
        raise VisionError(
            f"No points left after the robot self-filter ({n_vox} voxels, all within "
            f"{params.robot.margin_m} m of the robot); check the joint positions and T_base2world"
        )
    up = np.asarray(params.up, dtype=float)
    up = up / np.linalg.norm(up)
    cos_up = np.cos(np.radians(params.up_angle_deg))
    searchable = alive.copy()
    planes: list[PlaneInfo] = []
    base_normal = None
    for _ in range(params.max_planes):
        idx = np.flatnonzero(searchable)
        need = max(params.min_plane_points, int(params.min_plane_fraction * alive.sum()))
        if len(idx) < need:
            break
        normal, off, inl = ransac_plane(
            vox[idx], params.plane_distance_m, params.ransac_iterations, rng
        )
        n_in = int(inl.sum())
        if n_in < need:
            break
        # every live voxel on the plane (also ones hidden from the search), for the patch extent
        on_plane = alive & (np.abs(vox @ normal + off) <= params.plane_distance_m)
        plane_pts = vox[on_plane]
        if len(plane_pts) > 15000:  # the width of a patch needs coverage, not every voxel
            plane_pts = plane_pts[rng.choice(len(plane_pts), 15000, replace=False)]
        extent = _patch_extent(plane_pts, max(0.05, 2 * params.cluster_tolerance_m))
        rest = alive & ~on_plane
        horizontal = abs(float(normal @ up)) >= cos_up
        reason = ""
        if extent > params.background_extent_m:
            reason = f"patch {extent:.2f} m wide > background_extent_m"
        elif horizontal and rest.any():
            n_up = normal if normal @ up > 0 else -normal
            above = (vox[rest] @ n_up + (off if normal @ up > 0 else -off)) > 0
            if above.mean() > 0.9:
                reason = "horizontal supporting plane"
        removed = bool(reason)
        if removed:
            alive &= ~on_plane
            searchable &= ~on_plane
            if horizontal and base_normal is None:
                base_normal = normal if normal @ up > 0 else -normal
        else:
            searchable[idx[inl]] = False
            reason = f"kept: patch {extent:.2f} m wide, not supporting"
        planes.append(PlaneInfo(normal, off, n_in, extent, removed, reason))
    idx = np.flatnonzero(alive)
    if len(idx) == 0:
        raise VisionError(
            f"No points left after removing {sum(p.removed for p in planes)} background plane(s); "
            "the object may lie in a background plane: raise background_extent_m or lower "
            "plane_distance_m"
        )
    # Euclidean clustering on a grid of cluster_tolerance_m / 2. The robot's voxels take part as
    # bridges (the arm in front of the object cuts it into pieces) and are dropped afterwards.
    on_background = np.zeros(n_vox, dtype=bool)
    for p in planes:
        if p.removed:
            on_background |= np.abs(vox @ p.normal + p.offset) <= params.plane_distance_m
    bridge = robot_vox & ~on_background
    members = np.flatnonzero(alive | bridge)
    cell = params.cluster_tolerance_m / 2.0
    coarse, cinv = voxel_downsample(vox[members], cell)
    clab = euclidean_clusters(coarse, params.cluster_tolerance_m)
    lab = clab[cinv]
    is_obj = alive[members]
    sizes = np.bincount(lab[is_obj], minlength=int(clab.max()) + 1)
    best = int(np.argmax(sizes))
    order = np.sort(sizes[sizes > 0])[::-1]
    if sizes[best] < params.min_cluster_points:
        raise VisionError(
            f"No object found: the largest cluster left after plane removal has {int(sizes[best])} "
            f"voxels, fewer than min_cluster_points={params.min_cluster_points}; the object may be "
            "out of view or part of a removed plane"
        )
    # pieces cut off by the arm's occlusion: merge clusters near the object (within
    # occlusion_gap_m) that are large enough, until none is added
    chosen = {best}
    coarse_obj = np.zeros(len(coarse), dtype=bool)
    cobj = np.bincount(cinv[is_obj], minlength=len(coarse)) > 0
    min_piece = max(params.min_cluster_points, int(params.min_piece_fraction * sizes[best]))
    candidates = [int(k) for k in np.flatnonzero(sizes >= min_piece) if k != best]
    if candidates and params.occlusion_gap_m > 0:
        for _ in range(5):
            tree = cKDTree(coarse[np.isin(clab, list(chosen)) & cobj])
            added = False
            for k in candidates:
                if k in chosen:
                    continue
                d, _ = tree.query(coarse[(clab == k) & cobj], k=1, workers=1)
                if d.size and d.min() <= params.occlusion_gap_m:
                    chosen.add(k)
                    added = True
            if not added:
                break
    del coarse_obj
    keep = np.zeros(n_vox, dtype=bool)
    keep[members[np.isin(lab, list(chosen)) & is_obj]] = True
    input_mask = keep[inverse]
    return ObjectCloud(
        points=pts[input_mask] if params.full_resolution else vox[keep],
        input_mask=input_mask,
        robot_mask=robot_vox[inverse],
        planes=planes,
        cluster_sizes=[int(v) for v in order],
        n_input=len(pts),
        n_voxels=n_vox,
        n_robot_removed=int(robot_vox.sum()),
        base_normal=base_normal,
    )


@single_blas_thread
def object_cloud_from_depth(
    depth_m: ArrayLike,
    intrinsics: Intrinsics,
    T_cam2world: ArrayLike,
    robot: RobotPose | None = None,
    params: SegmentationParams | None = None,
) -> ObjectCloud:
    """Depth image to object cloud: back-projection then :func:`object_cloud_from_points`.

    Parameters
    ----------
    depth_m : array-like, shape (height, width)
        Metric depth [m], 0 or NaN = no return.
    intrinsics : Intrinsics
    T_cam2world : array-like, shape (4, 4)
    robot : RobotPose, optional
    params : SegmentationParams, optional

    Returns
    -------
    ObjectCloud
        ``input_mask`` / ``robot_mask`` index the valid pixels in row-major order.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2:
        raise InputError(
            f"Expected a depth image with shape (height, width), got shape {depth.shape}"
        )
    valid = np.isfinite(depth) & (depth > 0)
    if not valid.any() and depth.shape == (intrinsics.height, intrinsics.width):
        raise VisionError(
            f"The depth image holds no valid depth ({depth.size} pixels, all 0 or NaN); "
            "check the depth_scale and that the camera sees the scene"
        )
    pts, _ = points_from_depth(depth, intrinsics, T_cam2world)
    return object_cloud_from_points(pts, params=params, robot=robot)
