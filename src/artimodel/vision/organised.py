"""Depth image to object cloud on the organised image (the fast path of
:func:`artimodel.vision.object_cloud_from_depth`).

The same stages as :func:`artimodel.vision.object_cloud_from_points` (robot self-filter, RANSAC
background planes, Euclidean clustering with the robot as a bridge, occlusion pieces), decided on
a strided sample of the image instead of a voxel grid of every pixel, and then carried back to
full resolution:

1. **Samples.** One pixel per cell of ``s`` x ``s`` pixels (its first pixel with depth, so that
   sparse returns keep their samples as they keep their voxels), ``s`` the stride whose footprint
   at ``Z_REF_M`` (1.5 m) is half a voxel (2 for a Kinect at 1 cm voxels: 5 mm apart at 1.5 m,
   twice as fine as the voxel grid, so thin parts survive). A sample stands for
   ``n min(1, 3 (z / (f voxel_m))^2)`` voxels (``n`` pixels with depth in its cell, each filling
   the voxels of its footprint, ``VOXELS_PER_FOOTPRINT``, at most one), so that every threshold
   counted in voxels (``min_plane_points``, ``min_plane_fraction``, ``min_cluster_points``,
   ``min_piece_fraction``) and RANSAC's sampling weigh the scene as the voxel grid does (a voxel
   holds ~30 pixels at 1 m, ~1 at 5 m).
2. **Self-filter** on the samples inside the image rectangle and depth range of some link's
   padded box.
3. **Planes**: the loop of the points path; RANSAC draws, scores and refits on every other
   sample (by weight), the removal and the patch widths use all samples.
4. **Clustering**: connected components of the image grid, samples linked to their 8 neighbours
   when closer than ``cluster_tolerance_m`` in 3-D (or through the full-resolution pixel between
   them), then the fragments joined through their border samples closer than
   ``cluster_tolerance_m + voxel_m / 2`` (the distance at which the points path's voxels link;
   :func:`_grid_clusters`); robot samples not on a background plane take part as bridges.
5. **Full resolution**: a pixel near a kept sample joins the sample nearest to it in 3-D among
   the 4 samples around it (else the 12 around those: its voxel) and is kept when that sample is
   kept and it is within ``cluster_tolerance_m`` of it; pixels near the robot's samples are
   tested by the self-filter one by one (the grasp, where object and arm touch, is decided per
   pixel as in the points path).

``ObjectCloud.robot_mask`` is exact (per pixel) near the object and the robot's samples, and the
cell's sample decision elsewhere; ``n_voxels`` / ``n_robot_removed`` count samples.

Measured against the points path (``benchmarks/bench_skeleton.py --agreement
/tmp/eval_vision_sim``, 226 simulated frames of six objects with the arm in view, seeds 0-1):
Jaccard index of the object pixels median 0.9995, minimum 0.94, >= 0.98 in 206 frames; the same
skeleton topology in 201 (the points path with another RANSAC seed: see the report of issue 3).
Speed (``--frames-only``): segmentation about 2x faster (car_door 40 vs 80 ms CPU under load);
with np.take / np.compress in place of fancy and boolean indexing (4-5x slower on (n, 3) arrays
with this numpy) and the robot's forward kinematics cached per pose, 34 vs 45 ms on a quiet
machine (planes 9.5 vs 14.5), every result unchanged (``--agreement CACHE --reference``).
Flat (row-major) indices with np.take instead of 2-D fancy indexing of the sample and pixel
grids, the back-projection in place, the candidate pixels found in row-major order (no sort of
the object's points) and the plane patches' dilation by shifted ORs: samples 5.3 -> 4.0 ms,
full resolution 9.6 -> 7.7 ms on the car_door frame (minimum CPU of 30 interleaved runs on a
loaded machine), every array of every cached frame unchanged bit for bit.

**numba** (optional, :mod:`artimodel.vision._numba_kernels`, used when importable unless
``ARTIMODEL_NO_NUMBA=1`` or ``USE_NUMBA = False``): the samples (first pixel of every cell), the
back-projection, the grid fragments (edges and union-find in one pass, in place of the edge
arrays, a sparse matrix and scipy's connected components) and their border samples, the
candidate pixels, their nearest samples and the output masks run as compiled loops doing the
numpy code's floating-point operations in the same order (and, in
:mod:`artimodel.vision.vector_field`, the grouping of the neighbour pairs and the interval
counts of the cutting planes): every field of the ObjectCloud and of the skeleton of the 360
cached frames of /tmp/eval_vision_sim is the same bit for bit with and without numba. Whole
frame, depth PNG to topology (old and new code alternating in one process, 30 runs, loaded
machine, ms CPU min / median): car_door 49.2 / 51.9 -> 41.3 / 44.7 (samples 3.5 -> 2.3,
clusters 5.7 -> 2.7, full resolution 6.9 -> 4.4), phone_arm 43.9 / 47.4 -> 39.5 / 42.3.
Compiling the kernels costs ~2.3 s once per machine (``cache=True``: later processes load
them in ~0.3 s, numba's import included).

Second numba round (issue 3's 33 ms goal; every array of the 360 cached frames unchanged bit
for bit, ``bench_skeleton.py --agreement /tmp/eval_vision_sim --reference PICKLE``, with and
without numba): the samples, their depths, points, weights and index grids in one pass
(``samples``; its divisions in simple loops that LLVM vectorises: a loop that also gathers and
scatters runs them one by one, 4x slower than numpy), the plane loop's bookkeeping
(``plane_start``, ``plane_split``, ``plane_compress``: the plane's points and the compressed
arrays in one pass each; the products ``V @ normal`` stay numpy's, their bits are BLAS's), the
fragments joined through their border samples by a sweep along x and union-find
(``join_fragments``: scipy's ``query_pairs`` test ``(dx^2 + dy^2) + dz^2 <= r^2`` without its
KD-tree, sparse matrix and components; ~1.5 ms less on a car-door frame), the candidate pixels
with their cells and points (``candidate_points``) and the output masks cell by cell. Whole
frame with the PNG decoder of :mod:`artimodel.io.depth_png` and the vector-field changes, old
and new code alternating in one process (interleaved, 24 runs, loaded 2-core machine,
ms CPU min): car_door 40.4 -> 33.5, phone_arm 39.8 -> 32.5, synthetic L 40.2 -> 33.9.

Third round (issue 3's 33 ms goal with margin; every object pixel, point and skeleton node of
the 360 cached frames unchanged bit for bit, with and without numba): the samples' first pixels
read 2 x 2 at once for the Kinect's stride (~5x faster than the per-pixel loop); the plane
loop's RANSAC input, signed distances, plane points and their subset for the patch width in one
pass each (``searchable_points``, ``plane_split_points``). The signed distances are now summed
in plain order instead of by BLAS (see below): only their decisions against
``plane_distance_m`` and their signs are used, and a point would have to lie within an ulp of
the threshold to be decided otherwise (none of the ~1e8 decisions of the 360 frames was);
the plane normals themselves still come from numpy's fits on the same points. With the
segmentation and vector-field changes, whole frame (old and new code alternating, 20 runs,
ms CPU median, anchor 7.5 ms): car_door 32.4 -> 27.6, phone_arm 33.9 -> 27.5, synthetic L
35.8 -> 28.8 (see the report of issue 3 for the final table).

Tried and not kept: computing ``V @ normal`` in the plane loop with numba bit for bit:
OpenBLAS's dgemv on this CPU (SkylakeX kernel) rounds as ``fma(v2, n2, fma(v0, n0, v1 n1))``
(found by trying every order on 1e5 rows), which numba can reproduce only with an LLVM
intrinsic and only for that kernel: another CPU's BLAS would differ (done since for the
decisions only, above). Giving the pixels deep inside the robot's samples their samples'
decision instead of the per-pixel test. With a reach margin that keeps every decision (the
object hypothesis needs the kept pixels within ``object_radius_m``) it saved no time on the 360
cached frames (the test's cost is mostly per call and per link); on the band alone it saved ~20
% of the test but lost 264 true object pixels (up to 0.8 % of a grasped
cabinet door).
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import VisionError
from ..types import Intrinsics
from ._numba_modules import numba_module
from .robot_filter import GRID_PAD_M, _links, pose_boxes, robot_point_mask
from .robot_model import RobotPose

__all__ = ["Z_REF_M", "sample_stride", "object_cloud_organised"]

#: Whether the numba kernels (:mod:`artimodel.vision._numba_kernels`) are used when numba is
#: importable (False: the numpy code; ``ARTIMODEL_NO_NUMBA=1`` does the same).
USE_NUMBA = True

#: The cell offsets of a pixel's nearest sample: the 4 samples around it, then the 12 around
#: those (the numba kernel's order is the numpy code's).
_NEAR_OFFSETS = np.array(
    [(0, 0), (1, 0), (0, 1), (1, 1)]
    + [(a, b) for a in (-1, 0, 1, 2) for b in (-1, 0, 1, 2) if not (0 <= a <= 1 and 0 <= b <= 1)],
    dtype=np.int64,
)

#: Range [m] at which the sample stride spans half a voxel.
Z_REF_M = 1.5

#: Voxels a noisy surface fills per voxel-area of its footprint (depth noise spreads it over more
#: than one voxel layer, slanted surfaces cross more voxels): 2.5-4 measured on simulated Kinect
#: frames of the six built-in objects at 1.6-2.2 m (object voxels / summed sample footprints).
VOXELS_PER_FOOTPRINT = 3.0


def get_kernels():
    """The numba kernels (the module :mod:`artimodel.vision._numba_kernels`, imported on the
    first call), or None when numba is missing or ``ARTIMODEL_NO_NUMBA=1`` is set."""
    return numba_module("_numba_kernels")


def sample_stride(voxel_m: float, intrinsics: Intrinsics) -> int:
    """Pixel stride of the samples: half a voxel at ``Z_REF_M``, at least 1."""
    f = 0.5 * (intrinsics.fx + intrinsics.fy)
    return max(1, int(round(voxel_m * f / (2.0 * Z_REF_M))))


def _back_project(rows, cols, z, intr: Intrinsics, T: NDArray) -> NDArray[np.float64]:
    """World points of pixels (rows, cols) with depth z, shape (n, 3) (numba kernel when
    available: the same operations)."""
    kern = get_kernels() if USE_NUMBA else None
    if kern is not None:
        return kern.back_project(
            np.asarray(rows, dtype=np.int64),
            np.asarray(cols, dtype=np.int64),
            np.ascontiguousarray(z, dtype=np.float64),
            float(intr.fx),
            float(intr.fy),
            float(intr.cx),
            float(intr.cy),
            np.ascontiguousarray(T, dtype=np.float64),
        )
    x = (cols - intr.cx) * (z / intr.fx)
    y = (rows - intr.cy) * (z / intr.fy)
    n = len(z)
    out = np.empty((n, 3))
    acc, tmp = np.empty(n), np.empty(n)
    for k in range(3):  # T[k, 0] x + T[k, 1] y + T[k, 2] z + T[k, 3], in place (same rounding)
        np.multiply(x, T[k, 0], out=acc)
        np.multiply(y, T[k, 1], out=tmp)
        acc += tmp
        np.multiply(z, T[k, 2], out=tmp)
        acc += tmp
        acc += T[k, 3]
        out[:, k] = acc
    return out


def _first_samples(valid, s, Hc, Wc):
    """The samples (numpy): per cell of s x s pixels its first pixel with depth (raster order).

    Returns
    -------
    cell, rc, cc, sr, sc, nb : ndarray, shape (n_samples,) each
        Flat index (increasing), row and column of the cells holding a sample, the sample's
        pixel row and column, the cell's number of pixels with depth.
    """
    H, W = valid.shape
    vpad = valid
    if (Hc * s, Wc * s) != (H, W):
        vpad = np.zeros((Hc * s, Wc * s), dtype=bool)
        vpad[:H, :W] = valid
    vc = np.zeros((Hc, Wc), dtype=bool)
    first = np.zeros((Hc, Wc), dtype=np.int8 if s * s <= 127 else np.int64)
    nb = np.zeros((Hc, Wc), dtype=np.int8 if s * s <= 127 else np.int64)
    for k in range(s * s - 1, -1, -1):  # the last assignment is the first pixel with depth
        v = vpad[k // s :: s, k % s :: s]
        np.copyto(first, k, where=v)  # (boolean-mask assignment is ~5x slower)
        vc |= v
        nb += v
    # flat (row-major) indices and np.take: 2-D fancy indexing costs ~2x more
    cell = np.flatnonzero(vc)  # the cells with a sample, in the order of np.nonzero
    rc, cc = np.divmod(cell, Wc)
    orow, ocol = np.divmod(np.take(first.reshape(-1), cell).astype(np.int64), s)
    return cell, rc, cc, rc * s + orow, cc * s + ocol, np.take(nb.reshape(-1), cell)


def _robot_candidates(
    robot: RobotPose, T: NDArray, intr: Intrinsics, zc: NDArray[np.float64], s: int
) -> NDArray[np.bool_]:
    """Samples (grid ``zc`` of their depths, 0 = none; stride ``s``) inside the image rectangle
    of some link's padded world box and within its depth range, shape ``zc.shape`` bool (every
    sample when a box reaches behind the camera)."""
    links = _links(robot.model)
    shape = zc.shape
    out = np.zeros(shape, dtype=bool)
    if not links:
        return out
    _, boxes = pose_boxes(robot, links)
    R, t = T[:3, :3], T[:3, 3]
    for blo, bhi in boxes:
        lo, hi = blo - GRID_PAD_M, bhi + GRID_PAD_M
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        cam = (corners - t) @ R  # world -> camera
        if np.any(cam[:, 2] <= 0.05):
            out[:] = True
            return out
        u = cam[:, 0] / cam[:, 2] * intr.fx + intr.cx
        v = cam[:, 1] / cam[:, 2] * intr.fy + intr.cy
        c0, c1 = int(np.floor(u.min())) - 1, int(np.ceil(u.max())) + 1
        r0, r1 = int(np.floor(v.min())) - 1, int(np.ceil(v.max())) + 1
        c0, r0 = max(c0, 0), max(r0, 0)
        if c1 < 0 or r1 < 0:
            continue
        win = (slice(-(-r0 // s), r1 // s + 1), slice(-(-c0 // s), c1 // s + 1))
        zw = zc[win]
        out[win] |= (zw >= cam[:, 2].min()) & (zw <= cam[:, 2].max())
    return out


def _grid_clusters(
    r: NDArray[np.int64],
    c: NDArray[np.int64],
    pts: NDArray[np.float64],
    shape: tuple[int, int],
    tol: float,
    between=None,
    border_tol: float | None = None,
    kernel_args: tuple | None = None,
) -> NDArray[np.int64]:
    """Euclidean clusters of samples on the image grid, shape (n,) labels.

    Fragments: connected components of the samples linked to their 8 neighbours when closer
    than ``tol`` in 3-D, or when both are within ``tol`` of the full-resolution pixel between
    them (``between(dr, dc, i)``: its points for samples ``i`` and offset (dr, dc), NaN where it
    has no depth): a surface seen at a grazing angle is continuous at full resolution while
    its samples are farther apart than ``tol``. Then fragments are joined when samples on
    their borders (a neighbour missing or in another fragment) are closer than ``border_tol``
    (default ``tol``; a KD-tree of the border samples
    only): the Kinect drops pixels at depth edges, so surfaces that touch in 3-D (a drawer's
    front and its side) can be a few pixels apart in the image.

    ``kernel_args``: ``between``'s inputs (``msr, msc, half, H, W, depth_flat, valid_flat,
    intrinsics, T``), for the numba kernel of the fragments
    (:mod:`artimodel.vision._numba_kernels`, the same labels), used when numba is importable
    (and ``ARTIMODEL_NO_NUMBA`` unset) and ``between`` is None or these are given.
    """
    n = len(r)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    H, W = shape
    W2 = W + 2
    # the padded grid of sample indices, flat: np.take of flat indices costs half of 2-D fancy
    # indexing
    img = np.full((H + 2) * W2, -1, dtype=np.int64)
    base = (r + 1) * W2 + (c + 1)
    img[base] = np.arange(n)
    tol2 = tol * tol
    nbs = {}
    kern = get_kernels() if USE_NUMBA else None
    if kern is not None and (between is None or kernel_args is not None):
        if between is None:
            e_i, e_f = np.zeros(1, dtype=np.int64), np.zeros(1)
            args = (e_i, e_i, 0, 1, 1, e_f, np.zeros(1, dtype=bool), 1.0, 1.0, 0.0, 0.0, np.eye(4))
        else:
            msr, msc, half, Hf, Wf, dflat, vflat, intr, T = kernel_args
            args = (msr, msc, half, Hf, Wf, dflat, vflat, float(intr.fx), float(intr.fy))
            args += (float(intr.cx), float(intr.cy), np.ascontiguousarray(T, dtype=np.float64))
        frag, n_frag = kern.grid_fragments(
            img, base, W2, np.ascontiguousarray(pts), tol2, between is not None, *args
        )
    else:
        frag, n_frag = _grid_fragments_numpy(img, base, W2, pts, tol2, between, nbs)
    if n_frag == 1:
        return frag.astype(np.int64)
    return _join_fragments(
        img, base, W2, pts, frag, n_frag, nbs, tol if border_tol is None else border_tol
    )


def _grid_fragments_numpy(img, base, W2, pts, tol2, between, nbs):
    """The fragments of :func:`_grid_clusters` (numpy), (labels, count); ``nbs`` receives
    the neighbour indices of the 4 forward offsets."""
    n = len(base)
    ea, eb = [], []
    for dr, dc in ((0, 1), (1, -1), (1, 0), (1, 1)):
        nb = np.take(img, base + (dr * W2 + dc))
        nbs[(dr, dc)] = nb
        has = np.flatnonzero(nb >= 0)
        b = np.take(nb, has)
        # (np.take / np.compress: fancy and boolean indexing are 4-5x slower on this numpy)
        dd = np.take(pts, has, axis=0) - np.take(pts, b, axis=0)
        close = np.einsum("ij,ij->i", dd, dd) <= tol2
        if between is not None and not close.all():
            far = np.flatnonzero(~close)
            hf, bf = np.take(has, far), np.take(b, far)
            m = between(dr, dc, hf)
            d1, d2 = m - np.take(pts, hf, axis=0), m - np.take(pts, bf, axis=0)
            with np.errstate(invalid="ignore"):
                via = (
                    np.maximum(np.einsum("ij,ij->i", d1, d1), np.einsum("ij,ij->i", d2, d2)) <= tol2
                )
            close[far[via]] = True
        ea.append(np.compress(close, has))
        eb.append(np.compress(close, b))
    ea, eb = np.concatenate(ea), np.concatenate(eb)
    g = csr_matrix((np.ones(len(ea), dtype=np.int8), (ea, eb)), shape=(n, n))
    n_frag, frag = connected_components(g, directed=False)
    return frag, n_frag


def _join_fragments(img, base, W2, pts, frag, n_frag, nbs, border_tol):
    """The clusters of :func:`_grid_clusters`: fragments joined through their border samples
    closer than ``border_tol``, shape (n,) labels (numba: the border samples' pairs by a sweep
    along x instead of a KD-tree, the joins by union-find instead of a sparse graph; the same
    labels)."""
    n = len(base)
    kern = get_kernels() if USE_NUMBA else None
    if kern is not None:
        frag = np.ascontiguousarray(frag, dtype=np.int64)
        bi = kern.fragment_border(img, base, W2, frag)
        comp = kern.join_fragments(
            np.take(pts, bi, axis=0),
            np.take(frag, bi),
            int(n_frag),
            border_tol * border_tol,
            border_tol * (1.0 + 1e-9),
        )
        return np.take(comp, frag)
    border = np.zeros(n, dtype=bool)
    for dr, dc in ((0, 1), (1, -1), (1, 0), (1, 1), (0, -1), (-1, 1), (-1, 0), (-1, -1)):
        nb = nbs.get((dr, dc))
        if nb is None:
            nb = np.take(img, base + (dr * W2 + dc))
        ok = nb >= 0
        border |= ~ok | (np.take(frag, np.where(ok, nb, 0)) != frag)
    bi = np.flatnonzero(border)
    tree = cKDTree(np.take(pts, bi, axis=0), balanced_tree=False, compact_nodes=False)
    pairs = tree.query_pairs(border_tol, output_type="ndarray")
    fa, fb = frag[bi[pairs[:, 0]]], frag[bi[pairs[:, 1]]]
    diff = fa != fb
    g2 = csr_matrix(
        (np.ones(int(diff.sum()), dtype=np.int8), (fa[diff], fb[diff])), shape=(n_frag, n_frag)
    )
    _, comp = connected_components(g2, directed=False)
    return comp[frag].astype(np.int64)


def _robot_samples(cand, rc, cc, P, shape, robot, fparams, vp) -> NDArray[np.bool_]:
    """Self-filter of the candidate samples ``cand``, shape (len(cand),) bool: the samples on the
    even grid (every other one) are tested; the others take the decision of the 4 even samples
    around them when those agree, and are tested where they do not (the robot's silhouette)."""
    out = np.zeros(len(cand), dtype=bool)
    if len(cand) == 0:
        return out
    r, c = rc[cand], cc[cand]
    even = ((r | c) & 1) == 0
    ev = np.flatnonzero(even)
    dec = np.full(shape, -1, dtype=np.int8)  # -1 untested, 0 not robot, 1 robot
    if len(ev):
        out[ev] = robot_point_mask(P[cand[ev]], robot, fparams, vp)
        dec[r[ev], c[ev]] = out[ev]
    od = np.flatnonzero(~even)
    if len(od):
        H, W = shape
        i0, j0 = r[od] - (r[od] & 1), c[od] - (c[od] & 1)
        i1, j1 = np.minimum(i0 + 2, H - 1), np.minimum(j0 + 2, W - 1)
        corners = np.stack([dec[i0, j0], dec[i1, j0], dec[i0, j1], dec[i1, j1]])
        agree = np.all(corners == corners[0], axis=0) & (corners[0] >= 0)
        out[od[agree]] = corners[0, agree] == 1
        test = od[~agree]
        if len(test):
            out[test] = robot_point_mask(P[cand[test]], robot, fparams, vp)
    return out


def _shift_or(img: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """``out[i, j] = img[i, j] | img[i+1, j] | img[i, j+1] | img[i+1, j+1]`` (False outside)."""
    out = img.copy()
    out[:-1] |= img[1:]
    out[:, :-1] |= out[:, 1:].copy()
    return out


def _dilate(img: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """3 x 3 binary dilation."""
    out = img.copy()
    out[1:] |= img[:-1]
    out[:-1] |= img[1:]
    tmp = out.copy()
    out[:, 1:] |= tmp[:, :-1]
    out[:, :-1] |= tmp[:, 1:]
    return out


def object_cloud_organised(
    depth: NDArray[np.float64],
    valid: NDArray[np.bool_],
    intrinsics: Intrinsics,
    T_cam2world: NDArray[np.float64],
    robot: RobotPose | None,
    params,
):
    """The organised path (see the module docstring); arguments checked by the caller.

    Parameters
    ----------
    depth : ndarray, shape (height, width)
        Metric depth [m].
    valid : ndarray, shape (height, width), bool
        Pixels with a return.
    intrinsics : Intrinsics
    T_cam2world : ndarray, shape (4, 4)
    robot : RobotPose or None
    params : SegmentationParams

    Returns
    -------
    ObjectCloud
        ``input_mask`` / ``robot_mask`` index the valid pixels in row-major order.
    """
    from .segmentation import (
        ObjectCloud,
        PlaneInfo,
        _background_reason,
        _join_occluded_pieces,
        _patch_extent,
        ransac_plane,
    )

    t0 = time.process_time()
    timings: dict[str, float] = {}
    T = T_cam2world
    vp = T[:3, 3]
    intr = intrinsics
    H, W = depth.shape
    s = sample_stride(params.voxel_m, intr)
    rng = np.random.default_rng(params.random_state)
    # --- samples ---------------------------------------------------------------------------
    # the sample of a cell (s x s pixels) is its first pixel with depth (raster order), so that
    # sparse returns (a noisy or grazing surface) keep their samples as they keep their voxels
    Hc, Wc = -(-H // s), -(-W // s)
    kern = get_kernels() if USE_NUMBA else None
    depth_flat, valid_flat = depth.reshape(-1), valid.reshape(-1)
    f = 0.5 * (intr.fx + intr.fy)
    zc = None
    if kern is not None:
        # the lines below in one compiled pass (the same operations)
        cell, rc, cc, sr, sc, nb_s, z, P, w, idx_flat, zc = kern.samples(
            valid,
            depth,
            s,
            Hc,
            Wc,
            float(intr.fx),
            float(intr.fy),
            float(intr.cx),
            float(intr.cy),
            np.ascontiguousarray(T, dtype=np.float64),
            f * params.voxel_m,
            VOXELS_PER_FOOTPRINT,
        )
        idx_img = idx_flat.reshape(Hc, Wc)
        n_s = len(P)
    else:
        cell, rc, cc, sr, sc, nb_s = _first_samples(valid, s, Hc, Wc)
        z = np.take(depth_flat, sr * W + sc)
        P = _back_project(sr, sc, z, intr, T)
        n_s = len(P)
        # voxels a sample stands for: its pixels' footprint, at most one voxel per pixel
        w = nb_s * np.minimum(1.0, VOXELS_PER_FOOTPRINT * (z / (f * params.voxel_m)) ** 2)
        idx_img = np.full((Hc, Wc), -1, dtype=np.int64)
        idx_img.reshape(-1)[cell] = np.arange(n_s)
    t1 = time.process_time()
    timings["voxels"] = t1 - t0
    # --- self-filter on the samples ----------------------------------------------------------
    robot_s = np.zeros(n_s, dtype=bool)
    if robot is not None:
        if zc is None:
            zc = np.zeros(Hc * Wc)
            zc[cell] = z
        zc = zc.reshape(Hc, Wc)
        cand = np.flatnonzero(np.take(_robot_candidates(robot, T, intr, zc, s).reshape(-1), cell))
        robot_s[cand] = _robot_samples(cand, rc, cc, P, (Hc, Wc), robot, params.robot, vp)
    t2 = time.process_time()
    timings["robot_filter"] = t2 - t1
    if robot_s.all():
        raise VisionError(
            f"No points left after the robot self-filter ({n_s} samples, all on the robot); "
            "check the joint positions and T_base2world"
        )
    # --- background planes -------------------------------------------------------------------
    up = np.asarray(params.up, dtype=float)
    up = up / np.linalg.norm(up)
    cos_up = np.cos(np.radians(params.up_angle_deg))
    planes: list = []
    base_normal = None
    # RANSAC draws, scores and refits on every other sample (stride 2 s); the removal and the
    # patch widths use all of them
    if kern is not None:  # the numpy lines below in one pass (copies and bit operations)
        cur, V, Wt, sub = kern.plane_start(robot_s, P, w, rc, cc)
    else:
        cur = np.flatnonzero(~robot_s)
        # (np.take / np.compress: numpy's fancy and boolean indexing of (n, 3) arrays is 4-5x
        # slower)
        V, Wt = np.take(P, cur, axis=0), np.take(w, cur)
        sub = ((np.take(rc, cur) | np.take(cc, cur)) & 1) == 0
    searchable = sub.copy()
    robot_idx = np.flatnonzero(robot_s)
    RV = P[robot_idx]
    bridge_ok = np.ones(len(robot_idx), dtype=bool)
    for _ in range(params.max_planes):
        total = float(Wt.sum())
        need = max(params.min_plane_points, int(params.min_plane_fraction * total))
        if kern is not None:
            idx, Vs, Ws = kern.searchable_points(searchable, V, Wt)
        else:
            idx = np.flatnonzero(searchable)
            Ws = np.take(Wt, idx)
        scale = total / max(float(Wt @ sub), 1e-12)
        if Ws.sum() * scale < need:
            break
        normal, off, inl = ransac_plane(
            Vs if kern is not None else np.take(V, idx, axis=0),
            params.plane_distance_m,
            params.ransac_iterations,
            rng,
            weights=Ws,
        )
        n_in = float(Ws @ inl) * scale
        if n_in < need:
            break
        if kern is not None:
            # the signed distances, the plane's points and their subset for the patch width
            # in one pass (the products in plain order, not BLAS's: only their decisions
            # against plane_distance_m and their signs are used)
            signed, on_plane, on_idx, on_pts = kern.plane_split_points(
                V, *normal.tolist(), float(off), params.plane_distance_m, 15000
            )
        else:
            signed = V @ normal + off
            on_plane = np.abs(signed) <= params.plane_distance_m
            on_idx = np.flatnonzero(on_plane)
            if len(on_idx) > 15000:
                on_idx = on_idx[:: -(-len(on_idx) // 15000)]
            on_pts = np.take(V, on_idx, axis=0)
        extent = _patch_extent(on_pts, max(0.05, 2 * params.cluster_tolerance_m), normal, reach=s)
        horizontal = abs(float(normal @ up)) >= cos_up
        reason = _background_reason(
            extent,
            horizontal,
            on_plane,
            signed,
            normal @ up,
            params,
            Wt,
            plane=(normal, off),
            view_point=vp,
            scene=P,
            scene_weights=w,
        )
        removed = bool(reason)
        if removed:
            if kern is not None:
                cur, Wt, V, searchable, sub = kern.plane_compress(
                    on_plane, cur, Wt, V, searchable, sub
                )
            else:
                keep_c = ~on_plane
                cur, Wt = np.compress(keep_c, cur), np.compress(keep_c, Wt)
                V = np.compress(keep_c, V, axis=0)
                searchable, sub = np.compress(keep_c, searchable), np.compress(keep_c, sub)
            if len(RV):
                bridge_ok &= np.abs(RV @ normal + off) > params.plane_distance_m
            if horizontal and base_normal is None:
                base_normal = normal if normal @ up > 0 else -normal
        else:
            searchable[idx[inl]] = False
            reason = f"kept: patch {extent:.2f} m wide, not supporting"
        planes.append(PlaneInfo(normal, off, int(round(n_in)), extent, removed, reason))
    t3 = time.process_time()
    timings["planes"] = t3 - t2
    if len(cur) == 0:
        raise VisionError(
            f"No points left after removing {sum(p.removed for p in planes)} background plane(s); "
            "the object may lie in a background plane: raise background_extent_m (and "
            "backdrop_extent_m) or lower plane_distance_m"
        )
    # --- clustering on the image grid --------------------------------------------------------
    alive = np.zeros(n_s, dtype=bool)
    alive[cur] = True
    is_member = alive.copy()
    is_member[robot_idx[bridge_ok]] = True
    members = np.flatnonzero(is_member)
    MP = np.take(P, members, axis=0)
    tol2 = params.cluster_tolerance_m**2
    mr, mcol = np.take(rc, members), np.take(cc, members)
    half = max(1, s // 2)

    msr, msc = np.take(sr, members), np.take(sc, members)

    def between(dr, dcol, i):
        r = np.minimum(np.take(msr, i) + dr * half, H - 1)
        c = np.clip(np.take(msc, i) + dcol * half, 0, W - 1)
        fl = r * W + c
        zz = np.where(np.take(valid_flat, fl), np.take(depth_flat, fl), np.nan)
        return _back_project(r, c, zz, intr, T)

    lab = _grid_clusters(
        mr,
        mcol,
        MP,
        (Hc, Wc),
        params.cluster_tolerance_m,
        between if s > 1 else None,
        params.cluster_tolerance_m + 0.5 * params.voxel_m,
        (msr, msc, half, H, W, depth_flat, valid_flat, intr, T) if s > 1 else None,
    )
    is_obj = np.take(alive, members)
    obj_m = np.flatnonzero(is_obj)
    lab_obj = np.take(lab, obj_m)
    sizes = np.bincount(
        lab_obj, weights=np.take(w, np.take(members, obj_m)), minlength=int(lab.max()) + 1
    )
    best = int(np.argmax(sizes))
    order = np.sort(sizes[sizes > 0])[::-1]
    if sizes[best] < params.min_cluster_points:
        raise VisionError(
            f"No object found: the largest cluster left after plane removal has "
            f"{int(round(sizes[best]))} voxels, fewer than min_cluster_points="
            f"{params.min_cluster_points}; the object may be out of view or part of a removed plane"
        )
    min_piece = max(params.min_cluster_points, params.min_piece_fraction * sizes[best])
    candidates = [int(k) for k in np.flatnonzero(sizes >= min_piece) if k != best]
    # the pieces' samples on a voxel-sized sub-grid suffice for a 12 cm gap
    chosen = _join_occluded_pieces(
        np.take(MP, obj_m, axis=0), lab_obj, best, candidates, params.occlusion_gap_m
    )
    keep_s = np.zeros(n_s, dtype=bool)
    keep_s[members[np.isin(lab, list(chosen))]] = True
    t4 = time.process_time()
    timings["clusters"] = t4 - t3
    # --- back to full resolution -------------------------------------------------------------
    # a pixel's cell: the s x s pixels from a sample down-right, between samples (i, j),
    # (i+1, j), (i, j+1), (i+1, j+1). Candidates: the pixels of the cells touching a kept
    # sample, and of the ring of cells around them (a pixel whose 4 samples have no depth or
    # lie on another surface may be within cluster_tolerance_m of a sample one cell farther)
    keep_img = np.zeros(Hc * Wc, dtype=bool)
    keep_img[cell] = keep_s
    keep_img = keep_img.reshape(Hc, Wc)
    touch = _shift_or(keep_img)
    cand_cells = _dilate(touch)
    full = np.zeros((Hc, Wc), dtype=bool)  # cells whose 4 samples are all kept
    full[:-1, :-1] = keep_img[:-1, :-1] & keep_img[1:, :-1] & keep_img[:-1, 1:] & keep_img[1:, 1:]
    # the candidates' valid pixels in row-major order (so the object's points come out in the
    # order of input_mask without a sort): the candidate cells blown up to pixels
    if kern is not None:  # the numpy lines below in one call (the same operations)
        pix, i0, j0, PP = kern.candidate_points(
            cand_cells,
            valid,
            depth,
            s,
            float(intr.fx),
            float(intr.fy),
            float(intr.cx),
            float(intr.cy),
            np.ascontiguousarray(T, dtype=np.float64),
        )
    else:
        cand_pix = np.repeat(np.repeat(cand_cells, s, axis=0), s, axis=1)[:H, :W]
        cand_pix &= valid
        pix = np.flatnonzero(cand_pix)  # flat pixel index, increasing
        pr, pc = np.divmod(pix, W)
        i0, j0 = pr // s, pc // s
        PP = _back_project(pr, pc, np.take(depth_flat, pix), intr, T)
    t5 = time.process_time()
    timings["full.candidates"] = t5 - t4
    idx_flat = idx_img.reshape(-1)
    if kern is not None:
        obj_pix = kern.nearest_sample_pixels(
            PP, i0, j0, full.reshape(-1), idx_flat, P, keep_s, tol2, Hc, Wc, _NEAR_OFFSETS
        )
    else:
        # interior (all 4 samples kept): kept when within cluster_tolerance_m of its first sample
        obj_pix = np.zeros(len(pix), dtype=bool)
        inner = np.flatnonzero(np.take(full.reshape(-1), i0 * Wc + j0))
        dd = np.take(PP, inner, axis=0) - np.take(
            P, np.take(idx_flat, np.take(i0, inner) * Wc + np.take(j0, inner)), axis=0
        )
        near = np.einsum("ij,ij->i", dd, dd) <= tol2
        obj_pix[inner[near]] = True
        # the others: the nearest (3-D) of the 4 samples around, else of the 12 around those,
        # decides (the pixel's voxel), when within cluster_tolerance_m
        rest = np.flatnonzero(~obj_pix)
        best_d2 = np.full(len(pix), np.inf)
        best_k = np.full(len(pix), -1, dtype=np.int64)

        def nearest(sel, offsets):
            Ps = np.take(PP, sel, axis=0)
            i0s, j0s = np.take(i0, sel), np.take(j0, sel)
            bd, bk = np.take(best_d2, sel), np.take(best_k, sel)
            for di, dj in offsets:
                ii = np.clip(i0s + di, 0, Hc - 1)
                jj = np.clip(j0s + dj, 0, Wc - 1)
                k = np.take(idx_flat, ii * Wc + jj)
                okk = k >= 0
                dd = Ps - np.take(P, np.where(okk, k, 0), axis=0)
                d2 = np.where(okk, np.einsum("ij,ij->i", dd, dd), np.inf)
                better = d2 < bd
                bd = np.where(better, d2, bd)
                bk = np.where(better, k, bk)
            best_d2[sel] = bd
            best_k[sel] = bk

        nearest(rest, [(0, 0), (1, 0), (0, 1), (1, 1)])
        far = rest[np.take(best_d2, rest) > tol2]
        if len(far):
            ring = [(di, dj) for di in (-1, 0, 1, 2) for dj in (-1, 0, 1, 2)]
            nearest(far, [o for o in ring if not (0 <= o[0] <= 1 and 0 <= o[1] <= 1)])
        bk_rest = np.take(best_k, rest)
        got_i = np.flatnonzero((bk_rest >= 0) & (np.take(best_d2, rest) <= tol2))
        got = np.take(rest, got_i)
        obj_pix[got[np.take(keep_s, np.take(bk_rest, got_i))]] = True
    t6 = time.process_time()
    timings["full.nearest"] = t6 - t5
    # the self-filter per pixel near the robot's samples
    robot_img = np.zeros(Hc * Wc, dtype=bool)
    robot_img[cell] = robot_s
    robot_img = robot_img.reshape(Hc, Wc)
    test = rob_pix = None
    if robot is not None and robot_s.any():
        near_rob = _shift_or(_dilate(robot_img))
        test = np.flatnonzero(np.take(near_rob.reshape(-1), i0 * Wc + j0))
        rob_pix = np.zeros(len(pix), dtype=bool)
        if len(test):
            rob_pix[test] = robot_point_mask(np.take(PP, test, axis=0), robot, params.robot, vp)
        obj_pix &= ~rob_pix
    timings["full.robot"] = time.process_time() - t6
    # the masks over the valid pixels: the object's pixels; the robot's, the decision of the
    # pixel where tested, else of its cell's sample
    obj_sel = np.flatnonzero(obj_pix)
    if kern is not None:
        tested = np.zeros(len(pix), dtype=bool)
        if test is not None:
            tested[test] = True
        input_mask, robot_mask = kern.output_masks(
            valid,
            pix,
            obj_pix,
            tested,
            tested if rob_pix is None else rob_pix,
            robot_img,
            s,
            int(np.count_nonzero(valid_flat)),
        )
    else:
        robot_full = np.repeat(np.repeat(robot_img, s, axis=0), s, axis=1)[:H, :W]
        if test is not None and len(test):
            pr_t, pc_t = np.divmod(np.take(pix, test), W)
            robot_full[pr_t, pc_t] = np.take(rob_pix, test)
        obj_full = np.zeros(H * W, dtype=bool)
        obj_full[np.take(pix, obj_sel)] = True
        input_mask = np.compress(valid_flat, obj_full)
        robot_mask = np.compress(valid_flat, robot_full.reshape(-1))
    # full resolution: in row-major order, as input_mask (pix increases)
    obj_points = np.take(PP, obj_sel, axis=0) if params.full_resolution else P[keep_s & ~robot_s]
    timings["full_resolution"] = time.process_time() - t4
    timings["total"] = time.process_time() - t0
    return ObjectCloud(
        points=obj_points,
        input_mask=input_mask,
        robot_mask=robot_mask,
        planes=planes,
        cluster_sizes=np.rint(order).astype(np.int64).tolist(),  # (round half to even)
        n_input=int(np.count_nonzero(valid_flat)),
        n_voxels=n_s,
        n_robot_removed=int(robot_s.sum()),
        base_normal=base_normal,
        timings=timings,
    )
