"""Depth frame to object cloud (paper section 2.1.1, first paragraph).

    points (world) -> voxel grid -> robot self-filter -> RANSAC background planes -> Euclidean
    clustering -> object cloud

Background planes (floor, wall, table) are found by RANSAC one after the other; a plane is
*background* when

- its largest connected patch is wider than ``background_extent_m`` (2 m: the object is smaller
  than that);
- or it is a horizontal supporting plane: more than 90 % of the other points left lie above it
  (when it holds every point left, more than 90 % of the frame's points off it: the floor left
  alone once the wall is gone, which used to become the object in the points path while the
  image path found none);
- or it is a *backdrop*: not horizontal, its patch wider than ``backdrop_extent_m`` (1.2 m), and
  more than 90 % of the frame's points off its plane (every voxel / sample of the frame, the
  planes removed before and the robot included; weighted as the supporting-plane rule weighs)
  lie on the camera's side of it. It needs the camera position: the image path always has it,
  the points path only with ``view_point`` (the pipeline passes it; without it the rule is
  skipped).

A plane that is none of these (the car door itself) is kept and excluded from the next RANSAC
rounds.

*Why the backdrop rule.* How much of a wall the camera sees depends on the view: a camera low and
to the side of the simulated tap (1.0 m high, 0.8 m from it, the wall 0.35 m behind it) sees a
sliver of wall along the floor 1.54 to 1.98 m wide (63 frames of three recordings; the width
jumps with whether its thin end connects), so the width rule kept the wall and the object cloud
was 71-86k wall points, with no error; with the rule it is the tap (9.5-10.6k points, >= 99.7 %
of them the tap's in every frame, both paths). A wall is a backdrop: nothing is seen behind it
(share in front 1.000 for all 126 of those walls, both paths). An object's panel is not: the
wall and floor are seen around it, behind its plane (share in front at most 0.61 over the 732
planes whose inliers are mostly the object, 0.54 for the 47 of them wider than 1.2 m: both paths
on the 360 cached frames of /tmp/eval_vision_sim, frames 0/10/20 of the 36 standard recordings
and nine tap recordings). The share is taken over the whole frame because among the points
*left* once the wall is gone a closed car door has little but its handle in front of it (0.07
to 1.00 of the points left on the camera's side: that share cannot tell it from a wall). The
width guard: the objects' panels are at most 1.0 m wide (the car door; the cabinet door 0.5 x
0.7 m, the dishwasher door 0.6 m, the PartNet-Mobility objects scaled to 0.8 m), so a narrower
plane is never a backdrop, and 1.2 m lies 0.34 m under the narrowest wall sliver measured; the
car door's planes measure up to 1.37 m with the strips of floor and wall they cut, and are kept
by the share. The rule also removes 15 of the 63 second layers of an already removed wall seen
(share >= 0.90; the others, with that wall behind them, stay kept as before), which changes
none of the 360 frames' object pixels (``benchmarks/bench_skeleton.py --agreement
/tmp/eval_vision_sim --reference PICKLE``: 360/360 bit for bit) nor the object point count of
any of 180 frames of the standard recordings in either path. Not caught: a wall seen narrower
than 1.2 m (a door hiding most of it at close range) is kept as before.
(tests/vision/test_vision_backdrop.py: a synthetic side view of a tube before a wall, a 1.4 m
door with only its handle in front once the wall is gone, a door hiding most of the wall.)

The robot self-filter (:mod:`artimodel.vision.robot_filter`) decides point by point (not voxel by
voxel: a 1 cm voxel at the grasp holds arm and object points); a voxel counts as the robot's for
planes and clustering when most of its points are, and the object keeps its own points of any
voxel of its cluster. Pass ``view_point`` (the camera position) so that the robot is padded by the
sensor's noise (tight across the ray) rather than by ``margin_m`` all round.

A depth image goes by default through the organised path (:mod:`artimodel.vision.organised`,
``object_cloud_from_depth(..., method="image")``): the same stages decided on a strided sample
of the image (the image grid gives the clustering's neighbours) and carried back to every pixel,
~2x faster than back-projecting the 300k pixels and voxelising them, with the same object pixels
within a Jaccard index of 0.98 in 206 of 226 simulated frames (median 0.9995; ``python
benchmarks/bench_skeleton.py --agreement /tmp/eval_vision_sim``).

Speed of the points path (one core, a 300k-point Kinect frame; ``benchmarks/bench_skeleton.py
--frames-only``): the
voxel grid sorts int32 keys once (:func:`artimodel.geometry.voxel_downsample`); the live voxels
are compacted as background planes go, so later RANSAC rounds see a fraction of the cloud; RANSAC
refits on an even spread of at most 10k inliers (:func:`artimodel.geometry.fit_plane`, from the
3 x 3 scatter matrix) and counts all inliers once; a plane's patch width is measured on a 2-D
grid in the plane (``scipy.ndimage.label``) instead of a KD-tree over coarse voxels (the organised
path's reach across empty cells is a dilation by shifted ORs, :func:`_dilate_square`: the output
of ``binary_dilation``, ~0.5 ms less per plane).

With numba (:mod:`artimodel.vision._numba_kernels`, unless ``ARTIMODEL_NO_NUMBA=1``): a plane's
patch width runs as one compiled pass over its in-plane coordinates (grid, dilation, 8-connected
components by union-find numbered as ``scipy.ndimage.label`` numbers them, centroids, and the
2 x 2 principal axis in closed form, which the numpy path computes the same way), and RANSAC's
draws by weight, hypotheses, refit sets and inliers are compiled too (the fits and the scoring's
float32 products stay numpy's: the chosen hypothesis and the fitted normals are the same bits).
The inlier decisions are taken from distances summed in plain order, not BLAS's (the same
decisions unless a point lies within an ulp of ``plane_distance_m``). Per frame ~2-3 ms less in
the plane loop; the 360 cached frames' results unchanged bit for bit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import label
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InputError, VisionError
from ..geometry import fit_plane, points_from_depth, voxel_downsample
from ..types import Intrinsics
from ..validation import check_points, check_transform
from ._threads import single_blas_thread
from .organised import object_cloud_organised
from .robot_filter import SelfFilterParams, check_view_point, robot_point_mask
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
    backdrop_extent_m : float
        A non-horizontal plane whose largest connected patch is wider than this is background
        when more than 90 % of the frame's points off it lie on the camera's side of it (a
        backdrop: the wall behind the object, however little of it the camera sees; see the
        module docstring) [m]. Needs the camera position (``view_point``; the image path always
        has it). A value >= ``background_extent_m`` turns the rule off.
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
    backdrop_extent_m: float = 1.2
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
        for name in (
            "voxel_m",
            "plane_distance_m",
            "background_extent_m",
            "backdrop_extent_m",
            "cluster_tolerance_m",
        ):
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
        Voxels the self-filter gave to the robot (most of their points are robot).
    base_normal : ndarray, shape (3,) or None
        Normal of the supporting plane (pointing up), for the vector field's sign convention.
    timings : dict of str to float
        CPU seconds of each stage (voxels, robot_filter, planes, clusters, total; the image path
        also full_resolution, and full.* for its parts; its "voxels" is the image sampling).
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
    timings: dict[str, float] = field(default_factory=dict)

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


def _fit_plane(pts: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`artimodel.geometry.fit_plane` of a checked C-contiguous (n, 3) float64 array (the
    same operations, so the same bits, without its input check: RANSAC calls it on its own
    inliers twice per plane)."""
    n = len(pts)
    c = (np.ones(n) @ pts) / n
    S = pts.T @ pts - n * np.outer(c, c)
    _, v = np.linalg.eigh(S)
    return v[:, 0], c


def ransac_plane(
    points: NDArray[np.float64],
    distance_m: float,
    n_iterations: int,
    rng: np.random.Generator,
    max_score_points: int = 2000,
    max_fit_points: int = 10000,
    weights: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], float, NDArray[np.bool_]]:
    """RANSAC plane with least-squares refinement.

    Hypotheses are scored in one batch on a random subset of at most ``max_score_points``; the
    best one is refitted twice on its inliers among all the points (on an even spread of at most
    ``max_fit_points`` of them).

    Parameters
    ----------
    points : ndarray, shape (n_points, 3), n_points >= 3
    weights : ndarray, shape (n_points,), optional
        What each point stands for (the organised path's samples: the voxels of their
        footprint). Triples and the scoring subset are then drawn by weight, and hypotheses are
        scored by summed weight (in float32: residuals of a few cm against 2 cm, exact enough and
        1.7x faster).

    Returns
    -------
    normal : ndarray, shape (3,)
    offset : float
        d in n . x + d = 0.
    inliers : ndarray, shape (n_points,), bool
    """
    n = len(points)
    sw = None
    kern = _kernels()
    # (the numba kernels' gathers and inlier passes need C-ordered float64 points)
    fast = kern is not None and points.flags.c_contiguous and points.dtype == np.float64
    if weights is None:
        sub = (
            points
            if n <= max_score_points
            else points[rng.choice(n, max_score_points, replace=False)]
        )
        tri = points[rng.integers(0, n, size=(n_iterations, 3))]
    else:
        cw = np.cumsum(weights)
        total = float(cw[-1])
        # (the numba kernel: the searches and gathers of the numpy lines, the same rows)
        if n <= max_score_points:
            sub, sw = points, weights
        else:
            # sorted keys: searchsorted is faster, and the order of the scoring points is moot
            keys = np.sort(rng.random(max_score_points))
            if fast:
                sub = kern.weighted_rows(points, cw, keys, total)
            else:
                sub = np.take(points, np.minimum(np.searchsorted(cw, keys * total), n - 1), axis=0)
        u = rng.random((n_iterations, 3))
        if fast:
            tri = kern.weighted_rows(points, cw, u.reshape(-1), total).reshape(n_iterations, 3, 3)
        else:
            tri = np.take(points, np.minimum(np.searchsorted(cw, u * total), n - 1), axis=0)
    if kern is not None:  # the lines below in one compiled pass (the same operations)
        nrm, d = kern.plane_hypotheses(np.ascontiguousarray(tri, dtype=np.float64))
    else:
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ln = np.linalg.norm(nrm, axis=1)
        ok = ln > 1e-12
        nrm, tri = nrm[ok] / ln[ok, None], tri[ok]
        d = -np.einsum("ij,ij->i", nrm, tri[:, 0])
    if len(nrm) == 0:
        return np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(n, dtype=bool)
    if weights is None:
        res = sub @ nrm.T  # (n_score, n_hyp) point-to-plane offsets, in place
        res += d
        np.abs(res, out=res)
        # (bool .sum(axis=0) is 3x slower than count_nonzero)
        score = np.count_nonzero(res <= distance_m, axis=0)
    else:
        res = sub.astype(np.float32) @ nrm.T.astype(np.float32)
        if kern is not None:  # the offset, |.| and the test in one pass (the same float32 ops)
            d32, thr = d.astype(np.float32), np.float32(distance_m)
            if sw is None:
                score = kern.inlier_counts32(res, d32, thr)
            else:
                score = sw.astype(np.float32) @ kern.inlier_indicator32(res, d32, thr)
        else:
            res += d.astype(np.float32)
            np.abs(res, out=res)
            inl = res <= np.float32(distance_m)
            score = np.count_nonzero(inl, axis=0) if sw is None else sw.astype(np.float32) @ inl
    best = int(np.argmax(score))
    normal, off = nrm[best], d[best]
    # refine on an even spread of the points (at most max_fit_points inliers are fitted anyway);
    # the inliers among all the points are counted once, with the final plane
    step = max(1, n // (4 * max_fit_points))
    if fast:
        # the lines below with the inlier decisions and the gathers in compiled passes (the
        # fits are numpy's, on the same points)
        for _ in range(2):
            fit = kern.plane_inlier_points(
                points, step, *normal.tolist(), float(off), float(distance_m), max_fit_points
            )
            if len(fit) < 3:
                break
            normal, c = _fit_plane(fit)
            off = -float(normal @ c)
        return (
            normal,
            float(off),
            kern.plane_inliers(points, *normal.tolist(), float(off), float(distance_m)),
        )
    spread = points[::step] if step > 1 else points
    for _ in range(2):  # least-squares refinement on the inliers
        sel = np.flatnonzero(np.abs(spread @ normal + off) <= distance_m)
        if len(sel) < 3:
            break
        if len(sel) > max_fit_points:  # the fit's noise is ~1/sqrt(n)
            sel = sel[:: -(-len(sel) // max_fit_points)]
        normal, c = _fit_plane(np.take(spread, sel, axis=0))
        off = -float(normal @ c)
    return normal, float(off), np.abs(points @ normal + off) <= distance_m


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
    tree = cKDTree(points, balanced_tree=False, compact_nodes=False)  # 2x faster to build
    pairs = tree.query_pairs(tolerance_m, output_type="ndarray")
    g = csr_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    sizes = np.bincount(lab)
    rank = np.empty_like(sizes)
    rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
    return rank[lab].astype(np.int64)


def _dilate_square(occ: NDArray[np.bool_], size: int) -> NDArray[np.bool_]:
    """``scipy.ndimage.binary_dilation(occ, structure=np.ones((size, size)))`` (the same output,
    its origin included: offsets -(size // 2) .. size - 1 - size // 2) as shifted ORs, separable
    by axis: ~40x faster than binary_dilation on the 2-D grids of ``_patch_extent``."""
    lo = -(size // 2)
    H, W = occ.shape
    rows = np.zeros_like(occ)
    for k in range(lo, lo + size):
        if abs(k) >= H:
            continue
        if k >= 0:
            rows[k:] |= occ[: H - k]
        else:
            rows[:k] |= occ[-k:]
    out = np.zeros_like(occ)
    for k in range(lo, lo + size):
        if abs(k) >= W:
            continue
        if k >= 0:
            out[:, k:] |= rows[:, : W - k]
        else:
            out[:, :k] |= rows[:, -k:]
    return out


def _label_reach(occ: NDArray[np.bool_], reach: int) -> tuple[NDArray[np.int64], int]:
    """8-connected components of occupied cells, also across gaps of ``reach - 1`` empty cells
    (labels on ``occ``)."""
    grown = _dilate_square(occ, reach)
    lab, n = label(grown, structure=np.ones((3, 3), dtype=bool))
    return np.where(occ, lab, 0), n


def _patch_extent(
    points: NDArray[np.float64],
    cell: float,
    normal: NDArray[np.float64] | None = None,
    reach: int = 1,
) -> float:
    """Width (largest principal extent) of the largest connected patch of a plane's points.

    The points are projected into the plane (``normal``; fitted when omitted) and put on a 2-D
    grid of ``cell``; the patches are the 8-connected components of the occupied cells (cells
    whose centres are within sqrt(2) cells, the 2-D form of linking coarse voxels closer than
    1.75 cells), the width is measured on the cells' centroids of the largest one. ``reach``
    links cells up to that many cells apart (the organised path's samples, ``s`` pixels apart,
    are ``s^2`` times sparser than the pixels: ``reach=s`` keeps a sparse patch, such as a
    wall's noise fringe, in one piece as the pixels do).
    """
    if len(points) < 3:
        return 0.0
    c0 = (np.ones(len(points)) @ points) / len(points)
    if normal is None:
        normal, _ = fit_plane(points)
    n = normal / np.linalg.norm(normal)
    # n x e_x or n x e_y, and n x u, written out (np.cross costs ~30 us a call)
    u = np.array([0.0, n[2], -n[1]]) if abs(n[0]) < 0.9 else np.array([-n[2], 0.0, n[0]])
    u /= np.linalg.norm(u)
    v = np.array([n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]])
    Bt = np.vstack([u, v])
    # (2, n): in-plane coordinates about c0 (rows: reductions along contiguous memory)
    uv = Bt @ points.T
    uv -= (Bt @ c0)[:, None]
    kern = _kernels()
    if kern is not None:  # the grid, its patches and their centroids in one compiled pass
        lo_u, lo_v = uv.min(axis=1).tolist()
        return float(kern.patch_width(uv, lo_u, lo_v, float(cell), max(1, int(reach))))
    uv0 = uv - uv.min(axis=1)[:, None]
    uv0 /= cell
    ij = uv0.astype(np.int64)  # non-negative: truncation is the floor
    dims = ij.max(axis=1) + 1
    flat = ij[0] * dims[1] + ij[1]
    occ = np.zeros(int(dims[0] * dims[1]), dtype=bool)
    occ[flat] = True
    if reach > 1:
        lab, n_lab = _label_reach(occ.reshape(dims), int(reach))
    else:
        lab, n_lab = label(occ.reshape(dims), structure=np.ones((3, 3), dtype=bool))
    if n_lab == 0:
        return 0.0
    lab = lab.reshape(-1)
    cnt = np.bincount(flat, minlength=len(occ))
    cells = np.flatnonzero(occ)
    sizes = np.bincount(lab[cells], minlength=n_lab + 1)
    sizes[0] = 0
    big = cells[lab[cells] == int(np.argmax(sizes))]
    if len(big) < 3:
        return 0.0
    # centroids of the patch's cells
    w = cnt[big]
    cu = np.bincount(flat, weights=uv[0], minlength=len(occ))[big] / w
    cv = np.bincount(flat, weights=uv[1], minlength=len(occ))[big] / w
    return _cells_width(cu, cv, cell)


def _cells_width(cu: NDArray[np.float64], cv: NDArray[np.float64], cell: float) -> float:
    """Largest principal extent of a patch's cell centroids (u, v) plus one cell [m]: the
    2 x 2 scatter's principal axis in closed form (``0.5 atan2(2 s_uv, s_uu - s_vv)``), with
    sums in order and libm's atan2 / cos / sin, the operations of the numba kernel
    ``cells_width`` (the same bits)."""
    m = len(cu)
    x, y = cu - sum(cu.tolist()) / m, cv - sum(cv.tolist()) / m
    a, b, c = sum((x * x).tolist()), sum((x * y).tolist()), sum((y * y).tolist())
    th = 0.5 * math.atan2(2.0 * b, a - c)
    t = x * math.cos(th) + y * math.sin(th)
    return float(t.max() - t.min() + cell)


def _kernels():
    """The numba kernels (:func:`artimodel.vision.organised.get_kernels`) unless switched off
    (``organised.USE_NUMBA``, ``ARTIMODEL_NO_NUMBA=1``)."""
    from . import organised as _org

    return _org.get_kernels() if _org.USE_NUMBA else None


#: Share of the points (by weight) that must lie on one side of a plane: above a supporting
#: plane (of the points left), on the camera's side of a backdrop (of the whole frame).
SIDE_FRACTION = 0.9


@single_blas_thread
def _background_reason(
    extent: float,
    horizontal: bool,
    on_plane: NDArray[np.bool_],
    signed: NDArray[np.float64],
    up_component: float,
    params: SegmentationParams,
    weights: NDArray[np.float64] | None = None,
    plane: tuple[NDArray[np.float64], float] | None = None,
    view_point: NDArray[np.float64] | None = None,
    scene: NDArray[np.float64] | None = None,
    scene_weights: NDArray[np.float64] | None = None,
) -> str:
    """Why a fitted plane is background ("" when it is kept).

    Its patch is wider than ``background_extent_m`` (floor, wall); or it is horizontal with more
    than ``SIDE_FRACTION`` (90 %) of the other points left (by ``weights`` when given) above it
    (the supporting table top; when it holds every point left, of the frame's points off it:
    the floor left alone once the wall is gone is not the object); or it is a *backdrop*: not
    horizontal, its patch wider than ``backdrop_extent_m`` and more than 90 % of the frame's
    points off it (all of ``scene``, by ``scene_weights``: also the planes removed before and
    the robot) on the camera's side of it (see the module docstring). The backdrop rule needs
    ``plane``, ``view_point`` and ``scene`` (it is skipped without them, and when the camera
    is within ``plane_distance_m`` of the plane).

    Parameters
    ----------
    on_plane : ndarray, shape (n,), bool
    signed : ndarray, shape (n,)
        Signed distances of the points left to the plane.
    up_component : float
        The plane normal's component along ``up``.
    weights : ndarray, shape (n,), optional
    plane : (ndarray, shape (3,), float), optional
        The plane's unit normal and offset (n . x + d = 0; the convention of ``signed``).
    view_point : ndarray, shape (3,), optional
        Camera position [m].
    scene : ndarray, shape (n_all, 3), optional
        Every point (voxel, sample) of the frame.
    scene_weights : ndarray, shape (n_all,), optional
    """
    if extent > params.background_extent_m:
        return f"patch {extent:.2f} m wide > background_extent_m"
    have_scene = plane is not None and scene is not None and len(scene) > 0
    if horizontal:
        if not on_plane.all():
            off_plane = ~on_plane
            sg = np.compress(off_plane, signed)
            above = (sg if up_component > 0 else -sg) > 0
            w = None if weights is None else np.compress(off_plane, weights)
            if np.average(above, weights=w) > SIDE_FRACTION:
                return "horizontal supporting plane"
        elif have_scene:  # nothing else left: the frame decides (the planes removed before)
            share = _side_share(scene, scene_weights, *plane, up_component, params)
            if share is not None and share > SIDE_FRACTION:
                return "horizontal supporting plane (nothing else left)"
        return ""
    if not have_scene or view_point is None or extent <= params.backdrop_extent_m:
        return ""
    normal, off = plane
    cam = float(np.dot(view_point, normal) + off)
    if abs(cam) <= params.plane_distance_m:
        return ""
    share = _side_share(scene, scene_weights, normal, off, cam, params)
    if share is not None and share > SIDE_FRACTION:
        return (
            f"backdrop: patch {extent:.2f} m wide > backdrop_extent_m, {100 * share:.1f} % of "
            "the frame in front of it"
        )
    return ""


def _side_share(
    points: NDArray[np.float64],
    weights: NDArray[np.float64] | None,
    normal: NDArray[np.float64],
    offset: float,
    side: float,
    params: SegmentationParams,
) -> float | None:
    """Share (by ``weights``) of the points farther than ``plane_distance_m`` from the plane
    n . x + d = 0 that lie on the side of the sign of ``side``; None when there are none.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    weights : ndarray, shape (n,), optional
    """
    sd = points @ normal
    sd += offset
    if side < 0:
        sd = -sd
    off_plane = np.abs(sd) > params.plane_distance_m
    if not off_plane.any():
        return None
    w = None if weights is None else np.compress(off_plane, weights)
    return float(np.average(np.compress(off_plane, sd) > 0, weights=w))


def _join_occluded_pieces(
    points: NDArray[np.float64],
    labels: NDArray[np.int64],
    best: int,
    candidates: list[int],
    gap_m: float,
    rounds: int = 5,
) -> set[int]:
    """The clusters kept with cluster ``best``: every candidate cluster that comes within
    ``gap_m`` of a kept one (an occluder, such as the arm, splits the object into pieces), pass
    after pass until none is added (at most ``rounds``).

    Parameters
    ----------
    points : ndarray, shape (n, 3)
    labels : ndarray, shape (n,), int
        Cluster of each point.
    """
    chosen = {best}
    if not candidates or gap_m <= 0:
        return chosen
    for _ in range(rounds):
        tree = cKDTree(points[np.isin(labels, list(chosen))])
        added = False
        for k in candidates:
            if k in chosen:
                continue
            d, _ = tree.query(
                points[labels == k], k=1, distance_upper_bound=gap_m * 1.0001, workers=1
            )
            if d.size and d.min() <= gap_m:
                chosen.add(k)
                added = True
        if not added:
            break
    return chosen


def object_cloud_from_points(
    points_world: ArrayLike,
    params: SegmentationParams | None = None,
    robot: RobotPose | None = None,
    view_point: ArrayLike | None = None,
) -> ObjectCloud:
    """Extract the object's points from a scene cloud.

    Parameters
    ----------
    points_world : array-like, shape (n_input, 3)
        Scene points in the world frame [m] (``Recording.points(i)``).
    params : SegmentationParams, optional
    robot : RobotPose, optional
        The arm at this frame's joint positions; its points are removed first.
    view_point : array-like, shape (3,), optional
        Camera position in the world (``T_cam2world[:3, 3]``): the self-filter then pads the
        robot by the depth noise along each ray and the pixel size across it (much tighter at
        the grasp) instead of ``params.robot.margin_m`` all round.

    Returns
    -------
    ObjectCloud
        ``timings`` holds the seconds of each stage.

    Raises
    ------
    VisionError
        Empty input, nothing left after the robot / plane removal, or no cluster large enough.
    """
    params = params or SegmentationParams()
    t0 = time.process_time()
    timings: dict[str, float] = {}
    pts = check_points(points_world, "scene points")
    if len(pts) == 0:
        raise VisionError("Expected a scene cloud with points, got none (the depth frame is empty)")
    vp = check_view_point(view_point)
    rng = np.random.default_rng(params.random_state)
    vox, inverse, counts = voxel_downsample(pts, params.voxel_m, return_counts=True)
    n_vox = len(vox)
    t1 = time.process_time()
    timings["voxels"] = t1 - t0
    alive = np.ones(n_vox, dtype=bool)
    robot_vox = np.zeros(n_vox, dtype=bool)
    robot_pt = np.zeros(len(pts), dtype=bool)
    if robot is not None:
        robot_pt = robot_point_mask(pts, robot, params.robot, vp)
        # a voxel is the robot's when most of its points are (the others stay object points)
        frac = np.bincount(inverse[robot_pt], minlength=n_vox) / counts
        robot_vox = frac > 0.5
        alive &= ~robot_vox
    t2 = time.process_time()
    timings["robot_filter"] = t2 - t1
    if alive.sum() == 0:
        raise VisionError(
            f"No points left after the robot self-filter ({n_vox} voxels, all within "
            f"{params.robot.margin_m} m of the robot); check the joint positions and T_base2world"
        )
    up = np.asarray(params.up, dtype=float)
    up = up / np.linalg.norm(up)
    cos_up = np.cos(np.radians(params.up_angle_deg))
    planes: list[PlaneInfo] = []
    base_normal = None
    # the live voxels, compacted as background planes go (later rounds see fewer voxels)
    cur = np.flatnonzero(alive)
    V = vox[cur]
    searchable = np.ones(len(cur), dtype=bool)
    robot_idx = np.flatnonzero(robot_vox)
    RV = vox[robot_idx]
    bridge_ok = np.ones(len(robot_idx), dtype=bool)  # robot voxels not on a background plane
    for _ in range(params.max_planes):
        idx = np.flatnonzero(searchable)
        need = max(params.min_plane_points, int(params.min_plane_fraction * len(cur)))
        if len(idx) < need:
            break
        normal, off, inl = ransac_plane(
            V if len(idx) == len(V) else V[idx],
            params.plane_distance_m,
            params.ransac_iterations,
            rng,
        )
        n_in = int(inl.sum())
        if n_in < need:
            break
        # every live voxel on the plane (also ones hidden from the search), for the patch extent
        signed = V @ normal + off
        on_plane = np.abs(signed) <= params.plane_distance_m
        on_idx = np.flatnonzero(on_plane)
        if len(on_idx) > 15000:  # the width of a patch needs coverage, not every voxel
            on_idx = on_idx[rng.choice(len(on_idx), 15000, replace=False)]
        extent = _patch_extent(V[on_idx], max(0.05, 2 * params.cluster_tolerance_m), normal)
        horizontal = abs(float(normal @ up)) >= cos_up
        reason = _background_reason(
            extent,
            horizontal,
            on_plane,
            signed,
            normal @ up,
            params,
            plane=(normal, off),
            view_point=vp,
            scene=vox,
        )
        removed = bool(reason)
        if removed:
            keep_c = ~on_plane
            cur, V, searchable = cur[keep_c], V[keep_c], searchable[keep_c]
            if len(RV):
                bridge_ok &= np.abs(RV @ normal + off) > params.plane_distance_m
            if horizontal and base_normal is None:
                base_normal = normal if normal @ up > 0 else -normal
        else:
            searchable[idx[inl]] = False
            reason = f"kept: patch {extent:.2f} m wide, not supporting"
        planes.append(PlaneInfo(normal, off, n_in, extent, removed, reason))
    alive = np.zeros(n_vox, dtype=bool)
    alive[cur] = True
    t3 = time.process_time()
    timings["planes"] = t3 - t2
    if not alive.any():
        raise VisionError(
            f"No points left after removing {sum(p.removed for p in planes)} background plane(s); "
            "the object may lie in a background plane: raise background_extent_m (and "
            "backdrop_extent_m) or lower plane_distance_m"
        )
    # Euclidean clustering of the voxels (on a grid of cluster_tolerance_m / 2). The robot's
    # voxels take part as bridges (the arm in front of the object cuts it into pieces) and are
    # dropped afterwards.
    bridge = np.zeros(n_vox, dtype=bool)
    bridge[robot_idx[bridge_ok]] = True
    members = np.flatnonzero(alive | bridge)
    cell = params.cluster_tolerance_m / 2.0
    if abs(cell - params.voxel_m) <= 1e-9:  # the scene grid is the clustering grid
        coarse, cinv = vox[members], np.arange(len(members))
    else:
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
    cobj = np.bincount(cinv[is_obj], minlength=len(coarse)) > 0
    min_piece = max(params.min_cluster_points, int(params.min_piece_fraction * sizes[best]))
    candidates = [int(k) for k in np.flatnonzero(sizes >= min_piece) if k != best]
    chosen = _join_occluded_pieces(
        coarse[cobj], clab[cobj], best, candidates, params.occlusion_gap_m
    )
    # the object: the non-robot points of the chosen clusters' voxels (a voxel the robot holds
    # for the most part still gives its object points)
    keep = np.zeros(n_vox, dtype=bool)
    keep[members[np.isin(lab, list(chosen))]] = True
    input_mask = keep[inverse] & ~robot_pt
    timings["clusters"] = time.process_time() - t3
    obj_points = pts[input_mask] if params.full_resolution else vox[keep & alive]
    timings["total"] = time.process_time() - t0
    return ObjectCloud(
        points=obj_points,
        input_mask=input_mask,
        robot_mask=robot_pt,
        planes=planes,
        cluster_sizes=[int(v) for v in order],
        n_input=len(pts),
        n_voxels=n_vox,
        n_robot_removed=int(robot_vox.sum()),
        base_normal=base_normal,
        timings=timings,
    )


@single_blas_thread
def object_cloud_from_depth(
    depth_m: ArrayLike,
    intrinsics: Intrinsics,
    T_cam2world: ArrayLike,
    robot: RobotPose | None = None,
    params: SegmentationParams | None = None,
    method: str = "image",
) -> ObjectCloud:
    """Depth image to object cloud.

    ``method="image"`` (default) decides on a strided sample of the organised image and carries
    the decisions back to every pixel (:mod:`artimodel.vision.organised`: the same stages, 5-10x
    faster, the same object points within a Jaccard index of 0.98 on simulated frames);
    ``method="points"`` back-projects every pixel and calls :func:`object_cloud_from_points`.

    Parameters
    ----------
    depth_m : array-like, shape (height, width)
        Metric depth [m], 0 or NaN = no return.
    intrinsics : Intrinsics
    T_cam2world : array-like, shape (4, 4)
    robot : RobotPose, optional
    params : SegmentationParams, optional
    method : {"image", "points"}

    Returns
    -------
    ObjectCloud
        ``input_mask`` / ``robot_mask`` index the valid pixels in row-major order.
    """
    if method not in ("image", "points"):
        raise InputError(f"Expected method 'image' or 'points', got {method!r}")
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
    if method == "image":
        if depth.shape != (intrinsics.height, intrinsics.width):
            points_from_depth(depth[:0, :0], intrinsics)  # raises the size mismatch
        T = check_transform(T_cam2world, "T_cam2world")
        if robot is not None and not isinstance(robot, RobotPose):
            raise InputError(f"Expected robot as a RobotPose, got {type(robot).__name__}")
        return object_cloud_organised(
            depth, valid, intrinsics, T, robot, params or SegmentationParams()
        )
    pts, _ = points_from_depth(depth, intrinsics, T_cam2world)
    T = np.asarray(T_cam2world, dtype=np.float64)
    return object_cloud_from_points(pts, params=params, robot=robot, view_point=T[:3, 3])
