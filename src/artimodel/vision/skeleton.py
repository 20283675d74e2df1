"""Line skeleton and topology of an object cloud (paper sections 2.1.2 and 2.1.3).

    object cloud -> vector field (vector_field.py) -> clusters of the smoothed field (position and
    direction) -> skeletal points (centroid of the raw points in each cutting plane) -> best line
    per cluster -> line growth until the cloud ends (root node) or another line is met (link
    node) -> nodes merged by Euclidean clustering -> Skeleton (nodes, kinds, edges, lines)

Pipe-like objects: the centroid of a cut through a tube seen from one side lies 2 r / pi in front
of the axis (only half the ring is visible); each line is therefore moved onto the axis by a circle
fit of its cluster's points seen along the line (``circle_refine``). Plate-like objects keep the
paper's centroid (a circle fit is meaningless there).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InputError, VisionError
from ..geometry import component_labels
from ..types import Skeleton
from ..validation import check_points
from ._threads import single_blas_thread
from .vector_field import FieldParams, Neighbours, VectorField, compute_vector_field

__all__ = ["SkeletonParams", "SkeletonLine", "SkeletonResult", "extract_skeleton"]


@dataclass(frozen=True)
class SkeletonParams:
    """Parameters of the line skeleton, as multiples of the object's scale r (tube radius or half
    the short side of a plate, ``FieldParams``) or of the working-cloud spacing h.

    Attributes
    ----------
    field : FieldParams
        Vector-field parameters.
    cluster_angle_deg : float
        Two neighbouring field points join a cluster when their directions differ by less.
    cluster_link_factor : float
        ... and they are closer than this many h.
    min_coherence : float
        Points where the smoothed field is less coherent (elbows, ends) join no cluster.
    min_cluster_fraction : float
        Clusters with fewer than this fraction of the points (and ``min_cluster_points``) are
        dropped.
    min_cluster_points : int
    skeletal_cut_factor : float
        Distance to the cutting plane within which raw points enter a skeletal point's
        centroid, / r (pipes; plates use ``FieldParams.plate_cut_fraction``).
    merge_angle_deg, merge_distance_factor : float
        Two lines closer than merge_distance_factor r and within merge_angle_deg are one line.
    grow_radius_factor : float
        Line growth: cloud points within this many r of the line support it (pipes).
    plate_grow_fraction : float
        ... within this many r for plates.
    grow_gap_factor : float
        Growth stops at a gap of more than this many h along the line (the cloud's edge).
    meet_distance_factor : float
        Two grown lines closer than this many r meet (a link node).
    node_merge_factor : float
        Nodes closer than this many r are merged (Euclidean clustering).
    plate_node_merge_factor : float
        ... for plates (r is half the short side there).
    circle_refine : bool
        Move pipe lines onto the tube axis by a circle fit (see module docstring).
    bar_fraction : float
        A pipe cloud whose field finds no coherent line is redone as a box along its long axis
        (``FieldParams.box``) when it is one fat bar: not thin (third extent > 25 % of the
        second) and r at least this fraction of its second extent (the whole cross-section is
        at most two bar widths, 4 r, wide: not an L or T of thinner tubes, whose r is 13 to 21 %
        of it on the tap). A tall cabinet seen closed (0.8 x 0.22 x 0.18 m, r ~ 0.09 m, 23 to
        41 %): its tube voxels of 0.55 r leave ~70 seeds over four faces, whose cutting planes
        scatter (median coherence ~0.25). None: no fallback (raise).
    max_frame_points : int or None
        The object scale's principal frame and robust extents (an SVD and percentiles) come
        from a seeded random subset of at most this many object points (5k give the two long
        extents to ~2 % and the thickness to ~10 % on a car-door frame; ~2.5 ms less on its 32k
        points). Its random draws (r, normals) and the voxel working cloud still sample every
        point: r, and with it every neighbourhood, stays what the whole cloud gives (a capped
        cloud's r is another random draw, and on a 1.0 x 0.9 m plate one draw in ~20 flips the
        line to the short axis). ``Skeleton.extent`` uses every point. None: every point
        everywhere.
    """

    field: FieldParams = field(default_factory=FieldParams)
    cluster_angle_deg: float = 12.0
    cluster_link_factor: float = 2.0
    min_coherence: float = 0.6
    min_cluster_fraction: float = 0.03
    min_cluster_points: int = 10
    skeletal_cut_factor: float = 0.3
    merge_angle_deg: float = 12.0
    merge_distance_factor: float = 1.0
    grow_radius_factor: float = 1.5
    plate_grow_fraction: float = 0.3
    grow_gap_factor: float = 3.0
    meet_distance_factor: float = 3.0
    node_merge_factor: float = 2.0
    plate_node_merge_factor: float = 0.3
    circle_refine: bool = True
    bar_fraction: float | None = 0.25
    max_frame_points: int | None = 5000

    def __post_init__(self) -> None:
        if self.max_frame_points is not None and not (
            isinstance(self.max_frame_points, (int, np.integer)) and self.max_frame_points >= 100
        ):
            raise InputError(
                f"Expected max_frame_points to be None or an integer >= 100, got "
                f"{self.max_frame_points!r}"
            )
        for name in (
            "cluster_angle_deg",
            "cluster_link_factor",
            "skeletal_cut_factor",
            "merge_angle_deg",
            "merge_distance_factor",
            "grow_radius_factor",
            "plate_grow_fraction",
            "grow_gap_factor",
            "meet_distance_factor",
            "node_merge_factor",
            "plate_node_merge_factor",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise InputError(f"Expected a positive skeleton parameter {name}, got {v!r}")
        if self.bar_fraction is not None and not (
            isinstance(self.bar_fraction, (int, float)) and self.bar_fraction > 0
        ):
            raise InputError(
                f"Expected bar_fraction to be None or a positive number, got {self.bar_fraction!r}"
            )
        if not 0 <= self.min_coherence <= 1:
            raise InputError(f"Expected min_coherence in [0, 1], got {self.min_coherence!r}")


@dataclass
class SkeletonLine:
    """One skeleton line.

    Attributes
    ----------
    direction : ndarray, shape (3,)
    point : ndarray, shape (3,)
        A point on the line (centre of its skeletal points).
    segment : ndarray, shape (2, 3)
        Grown extent (start, end) [m], ends snapped to link nodes.
    members : ndarray, shape (n_members,), int
        Working-cloud indices of the cluster.
    """

    direction: NDArray[np.float64]
    point: NDArray[np.float64]
    segment: NDArray[np.float64]
    members: NDArray[np.int64]


@dataclass(eq=False)
class SkeletonResult:
    """The skeleton and the intermediates the paper's Fig. 3 / Fig. 5 panels show.

    Attributes
    ----------
    skeleton : Skeleton
    field : VectorField
        Working cloud, raw and smoothed field (panels b, c).
    skeletal_points : ndarray, shape (n_points, 3)
        Centroid of each working point's cut (NaN where undefined).
    labels : ndarray, shape (n_points,), int
        Cluster (line) index of each working point, -1 for none.
    lines : list of SkeletonLine
        Panel d.
    timings : dict of str to float
        Seconds per stage.
    """

    skeleton: Skeleton
    field: VectorField
    skeletal_points: NDArray[np.float64]
    labels: NDArray[np.int64]
    lines: list[SkeletonLine]
    timings: dict[str, float]

    @property
    def nodes(self) -> NDArray[np.float64]:
        return self.skeleton.nodes


# ---------------------------------------------------------------------------------------------


def _skeletal_points(vf: VectorField, params: SkeletonParams, tree: cKDTree) -> NDArray[np.float64]:
    """Centroid of the raw (working-cloud) points within the cut distance of each cutting plane,
    inside the neighbourhood ball (pipes) or anywhere on the plate."""
    W, v = vf.points, vf.smoothed
    r = vf.scale.radius_m
    n = len(W)
    if vf.scale.plane_like:
        d = max(vf.cut_m, 1.5 * vf.spacing_m)
        # every k-th point in the working cloud's order (its voxel order in the object's own
        # principal frame, so the subset moves with the object)
        src = W[:: max(1, int(np.ceil(n / 600)))]
        a = v[0]
        if np.all(np.abs(v @ a) >= 1.0 - 1e-12):
            # one direction (up to sign) for the whole plate (vector_field.plate_axis): the cut
            # of W_n holds the src_m with |src_m . a - W_n . a| <= d, a window of src sorted by
            # src . a: counts and sums from prefix sums (the dense (n, n_src) test below, without
            # its (n, n_src) arrays; the same centroids to rounding)
            sa = src @ a
            order = np.argsort(sa, kind="stable")
            ss = np.take(sa, order)
            csum = np.zeros((len(src) + 1, 3))
            np.cumsum(np.take(src, order, axis=0), axis=0, out=csum[1:])
            wa = W @ a
            lo = np.searchsorted(ss, wa - d, side="left")
            hi = np.searchsorted(ss, wa + d, side="right")
            cnt = (hi - lo).astype(np.float64)
            out = (np.take(csum, hi, axis=0) - np.take(csum, lo, axis=0)) / np.maximum(cnt, 1)[
                :, None
            ]
            out[cnt == 0] = np.nan
            return out
        # |(src_m - W_n) . v_n| = |src_m . v_n - W_n . v_n|
        dist = np.abs(v @ src.T - np.einsum("ij,ij->i", W, v)[:, None])
        m = (dist <= d).astype(np.float64)
        cnt = m.sum(axis=1)
        out = (m @ src) / np.maximum(cnt, 1)[:, None]
        out[cnt == 0] = np.nan
        return out
    d = params.skeletal_cut_factor * r
    nb = vf.neighbours
    if nb is None:
        sup = vf.support if vf.support is not None else W
        nb = Neighbours.query(cKDTree(sup), sup, vf.ball_m, 128, seeds=W)
    D = nb.offsets  # seeds -> support (working cloud), one row per pair
    inside = np.abs(np.einsum("ij,ij->i", D, np.take(v, nb.rows, axis=0))) <= d
    # offsets and count of the in-plane pairs: [D, 1] * inside, built in place
    X = np.empty((len(D), 4))
    np.multiply(D, inside[:, None], out=X[:, :3])
    X[:, 3] = inside
    sums = nb.row_sum(X)
    return W + sums[:, :3] / np.maximum(sums[:, 3], 1)[:, None]


def _cluster_field(vf: VectorField, params: SkeletonParams, tree: cKDTree) -> NDArray[np.int64]:
    W, v, coh = vf.points, vf.smoothed, vf.coherence
    n = len(W)
    link = params.cluster_link_factor * vf.spacing_m
    pairs = tree.query_pairs(link, output_type="ndarray")
    ok = coh >= params.min_coherence
    if len(pairs):
        # (np.take / np.compress: fancy and boolean indexing cost several times more)
        p0, p1 = pairs[:, 0], pairs[:, 1]
        cos = np.abs(np.einsum("ij,ij->i", np.take(v, p0, axis=0), np.take(v, p1, axis=0)))
        keep = (
            (cos >= np.cos(np.radians(params.cluster_angle_deg)))
            & np.take(ok, p0)
            & np.take(ok, p1)
        )
        pairs = np.compress(keep, pairs, axis=0)
    from .organised import USE_NUMBA, get_kernels

    kern = get_kernels() if USE_NUMBA else None
    if kern is not None:  # union-find: the same labels, without building a sparse matrix
        lab = kern.components(
            n,
            np.ascontiguousarray(pairs[:, 0], dtype=np.int64),
            np.ascontiguousarray(pairs[:, 1], dtype=np.int64),
        )
    else:
        g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, lab = connected_components(g, directed=False)
    lab = np.where(ok, lab, -1)
    if not ok.any():
        return lab.astype(np.int64)
    sizes = np.bincount(lab[lab >= 0], minlength=lab.max() + 1)
    min_size = max(params.min_cluster_points, int(params.min_cluster_fraction * n))
    big = np.flatnonzero(sizes >= min_size)
    big = big[np.argsort(-sizes[big], kind="stable")]
    remap = np.full(len(sizes), -1, dtype=np.int64)
    remap[big] = np.arange(len(big))
    return np.where(lab >= 0, remap[np.maximum(lab, 0)], -1)


def _fit_line(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares line with one trimming pass (drops points beyond 3 x the median residual)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    d = vt[0]
    rel = points - c
    res = np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)
    keep = res <= 3 * max(np.median(res), 1e-9)
    if keep.sum() >= 3 and not keep.all():
        c = points[keep].mean(axis=0)
        _, _, vt = np.linalg.svd(points[keep] - c, full_matrices=False)
        d = vt[0]
    return d, c


def _circle_centre(
    points: NDArray[np.float64], d: NDArray[np.float64], c: NDArray[np.float64], r: float
) -> NDArray[np.float64] | None:
    """Axis point of a tube from its surface points seen along d (Kasa circle fit), or None when
    the fitted radius is implausible (not a tube)."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(d, ref)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    rel = points - c
    x, y = rel @ e1, rel @ e2
    A = np.column_stack([x, y, np.ones_like(x)])
    b = -(x * x + y * y)
    try:
        sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    except np.linalg.LinAlgError:  # pragma: no cover
        return None
    cx, cy = -sol[0] / 2, -sol[1] / 2
    rad2 = cx * cx + cy * cy - sol[2]
    if not rad2 > 0:
        return None
    rad = float(np.sqrt(rad2))
    if not 0.6 * r <= rad <= 1.6 * r or np.hypot(cx, cy) > 2.0 * r:
        return None
    return c + cx * e1 + cy * e2


def _axis_behind_surface(
    points: NDArray[np.float64],
    d: NDArray[np.float64],
    c: NDArray[np.float64],
    view_point: NDArray[np.float64],
) -> NDArray[np.float64] | None:
    """Axis point of a bar seen from ``view_point``: half its apparent width behind its nearest
    surface, laterally at the middle of its silhouette (exact for a round tube, and for a square
    bar seen face-on; a box seen on its edge puts it ~0.4 half-widths too deep).

    Parameters
    ----------
    points : ndarray, shape (n_points, 3)
        Surface points of the line's cluster.
    d, c : ndarray, shape (3,)
        Line direction and a point on it.
    """
    e_v = c - view_point
    e_v = e_v - (e_v @ d) * d
    n = np.linalg.norm(e_v)
    if n < 1e-9 or len(points) < 10:
        return None
    e_v /= n
    e_w = np.cross(d, e_v)
    rel = points - c
    depth, lateral = rel @ e_v, rel @ e_w
    lo, hi = np.percentile(lateral, [2.5, 97.5])
    half = 0.5 * (hi - lo)
    front = float(np.percentile(depth, 5.0))
    return c + (front + half) * e_v + 0.5 * (lo + hi) * e_w


def _segment_closest(p0, p1, q0, q1) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Closest points between segments [p0, p1] and [q0, q1], and their distance."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c, b = d1 @ r, d1 @ d2
    den = a * e - b * b
    s = np.clip((b * f - c * e) / den, 0, 1) if den > 1e-12 else 0.0
    t = (b * s + f) / e if e > 1e-12 else 0.0
    if t < 0:
        t, s = 0.0, np.clip(-c / a, 0, 1) if a > 1e-12 else 0.0
    elif t > 1:
        t, s = 1.0, np.clip((b - c) / a, 0, 1) if a > 1e-12 else 0.0
    cp, cq = p0 + s * d1, q0 + t * d2
    return cp, cq, float(np.linalg.norm(cp - cq))


def _grow(
    W: NDArray[np.float64], d, c, t_range: tuple[float, float], radius: float, gap: float
) -> tuple[float, float]:
    """Grow a line both ways over the cloud points within ``radius`` of it until a gap > ``gap``."""
    rel = W - c
    t = rel @ d
    perp = np.linalg.norm(rel - np.outer(t, d), axis=1)
    ts = np.sort(t[perp <= radius])
    if len(ts) == 0:
        return t_range
    lo_i = int(np.searchsorted(ts, t_range[0]))
    hi_i = int(np.searchsorted(ts, t_range[1], side="right")) - 1
    lo_i = min(max(lo_i, 0), len(ts) - 1)
    hi_i = max(min(hi_i, len(ts) - 1), lo_i)
    gaps = np.diff(ts) > gap  # gaps[i]: between ts[i] and ts[i + 1]
    # last index >= hi_i before a gap, first index <= lo_i after a gap
    after = np.flatnonzero(gaps[hi_i:])
    hi = ts[hi_i + after[0]] if len(after) else ts[-1]
    before = np.flatnonzero(gaps[:lo_i])
    lo = ts[before[-1] + 1] if len(before) else ts[0]
    return float(min(lo, t_range[0])), float(max(hi, t_range[1]))


@single_blas_thread
def extract_skeleton(
    object_points: ArrayLike,
    params: SkeletonParams | None = None,
    base_normal: ArrayLike | None = None,
    view_point: ArrayLike | None = None,
) -> SkeletonResult:
    """Line skeleton and topology of one object cloud (paper sections 2.1.1-2.1.3).

    Parameters
    ----------
    object_points : array-like, shape (n_points, 3)
        The object's points, world frame [m] (``ObjectCloud.points``).
    params : SkeletonParams, optional
    base_normal : array-like, shape (3,), optional
        Supporting-plane normal for the field's sign convention (``ObjectCloud.base_normal``).
    view_point : array-like, shape (3,), optional
        Camera centre (``T_cam2world[:3, 3]``): lets a pipe line whose cross-section is not
        round (no circle fits) move from the visible surface onto the axis.

    Returns
    -------
    SkeletonResult
        ``.skeleton`` is the :class:`artimodel.types.Skeleton`.

    Raises
    ------
    VisionError
        Too few points, or no coherent line found.
    """
    params = params or SkeletonParams()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    pts = check_points(object_points, "object points")
    vf = compute_vector_field(pts, params.field, base_normal, frame_points=_capped(pts, params))
    t1 = time.perf_counter()
    timings.update({f"field.{k}": v for k, v in vf.timings.items()})
    timings["vector_field"] = t1 - t0
    W = vf.points
    r = vf.scale.radius_m
    h = vf.spacing_m
    plate = vf.scale.plane_like
    tree = vf.tree if vf.tree is not None else cKDTree(W)  # (the field's tree of W)
    skel = _skeletal_points(vf, params, tree)
    labels = _cluster_field(vf, params, tree)
    t2 = time.perf_counter()
    timings["clusters_skeletal_points"] = t2 - t1
    if plate and labels.max() >= 0:
        # a plate is one cross-section family: its field is one direction (vector_field.plate_axis)
        labels = np.where(labels >= 0, 0, -1)
    n_clusters = int(labels.max()) + 1
    if n_clusters == 0 and not plate and _is_fat_bar(vf, params):
        # one fat bar (a box such as a closed tall cabinet): its few tube seeds give no coherent
        # field; as a box its line runs along its long axis
        return extract_skeleton(
            pts,
            replace(params, field=replace(params.field, box=True, box_axis="long")),
            base_normal,
            view_point,
        )
    if n_clusters == 0:
        raise VisionError(
            f"No line found: no coherent cluster of at least {params.min_cluster_points} points in "
            f"the vector field of {len(W)} points (scale r = {r:.3f} m); the cloud may be noise or "
            "hold no elongated part"
        )
    # best line per cluster, then merge near-collinear lines
    groups = [np.flatnonzero(labels == k) for k in range(n_clusters)]
    fits = []
    for g in groups:
        sp = skel[g]
        sp = sp[np.all(np.isfinite(sp), axis=1)]
        if len(sp) < 3:
            sp = W[g]
        d, c = _fit_line(sp)
        if plate:
            d = vf.smoothed[g[0]]
        fits.append((d, c))
    merged = True
    while merged and len(groups) > 1:
        merged = False
        for i in range(len(groups)):
            for j in range(i + 1, len(groups)):
                (di, ci), (dj, cj) = fits[i], fits[j]
                ang = np.degrees(np.arccos(min(1.0, abs(float(di @ dj)))))
                rel_ij = cj - ci
                dist_j = np.linalg.norm(rel_ij - (rel_ij @ di) * di)
                dist_i = np.linalg.norm(-rel_ij - (-rel_ij @ dj) * dj)
                if (
                    ang <= params.merge_angle_deg
                    and max(dist_i, dist_j) <= params.merge_distance_factor * r
                ):
                    g = np.concatenate([groups[i], groups[j]])
                    sp = skel[g]
                    sp = sp[np.all(np.isfinite(sp), axis=1)]
                    groups[i] = g
                    fits[i] = _fit_line(sp if len(sp) >= 3 else W[g])
                    del groups[j], fits[j]
                    merged = True
                    break
            if merged:
                break
    labels = np.full(len(W), -1, dtype=np.int64)
    for k, g in enumerate(groups):
        labels[g] = k
    if not plate and params.circle_refine:
        vp = None if view_point is None else np.asarray(view_point, dtype=np.float64).reshape(3)
        for k, g in enumerate(groups):
            d, c = fits[k]
            cc = None
            if vp is not None:
                cc = _axis_behind_surface(W[g], d, c, vp)
            if cc is None:
                cc = _circle_centre(W[g], d, c, r)
            if cc is not None:
                fits[k] = (d, cc)
    t3 = time.perf_counter()
    timings["lines"] = t3 - t2
    # growth
    radius = (params.plate_grow_fraction if plate else params.grow_radius_factor) * r
    support = vf.support if vf.support is not None else W
    gap = params.grow_gap_factor * (vf.support_spacing_m or h)
    segs = []
    for k, g in enumerate(groups):
        d, c = fits[k]
        tm = (skel[g] - c) @ d
        tm = tm[np.isfinite(tm)]
        t_rng = (float(tm.min()), float(tm.max())) if len(tm) else (0.0, 0.0)
        lo, hi = _grow(support, d, c, t_rng, radius, gap)
        segs.append([c + lo * d, c + hi * d])
    # meetings -> link nodes; ends -> root nodes
    meet = params.meet_distance_factor * r
    end_tol = radius + meet
    entries: list[tuple[NDArray[np.float64], str, int, float]] = []  # (pos, kind, line, t)
    end_kind = [["root", "root"] for _ in segs]
    end_pos = [[s[0].copy(), s[1].copy()] for s in segs]
    interior: list[list[tuple[NDArray[np.float64], float]]] = [[] for _ in segs]
    for i in range(len(segs)):
        for j in range(i + 1, len(segs)):
            cp, cq, dist = _segment_closest(segs[i][0], segs[i][1], segs[j][0], segs[j][1])
            if dist > meet:
                continue
            J = 0.5 * (cp + cq)
            for li in (i, j):
                d, c = fits[li]
                tJ = float((J - c) @ d)
                t_ends = [float((segs[li][0] - c) @ d), float((segs[li][1] - c) @ d)]
                de = [abs(tJ - t_ends[0]), abs(tJ - t_ends[1])]
                e = int(np.argmin(de))
                if de[e] <= end_tol:
                    end_kind[li][e] = "link"
                    end_pos[li][e] = J
                else:
                    interior[li].append((J, tJ))
    for li in range(len(segs)):
        d, c = fits[li]
        for e in (0, 1):
            entries.append((end_pos[li][e], end_kind[li][e], li, float((end_pos[li][e] - c) @ d)))
        for J, tJ in interior[li]:
            entries.append((J, "link", li, tJ))
    pos = np.array([e[0] for e in entries])
    kinds = [e[1] for e in entries]
    # a plate's r is half its short side: 2 r would merge the two ends of a near-square plate's
    # line into one node (its single line has no other line's nodes to merge with)
    merge_r = (params.plate_node_merge_factor if plate else params.node_merge_factor) * r
    node_lab = _merge_nodes(pos, merge_r, kinds)
    n_nodes = int(node_lab.max()) + 1
    nodes = np.zeros((n_nodes, 3))
    node_kinds = []
    for k in range(n_nodes):
        mem = np.flatnonzero(node_lab == k)
        links = [m for m in mem if kinds[m] == "link"]
        use = links if links else list(mem)
        nodes[k] = pos[use].mean(axis=0)
        node_kinds.append("link" if links else "root")
    edges = set()
    for li in range(len(segs)):
        mine = sorted((e[3], node_lab[m]) for m, e in enumerate(entries) if e[2] == li)
        seq = [nid for _, nid in mine]
        for a, b in zip(seq[:-1], seq[1:], strict=True):
            if a != b:
                edges.add((min(a, b), max(a, b)))
    lines = []
    for li, g in enumerate(groups):
        d, c = fits[li]
        ends = [nodes[node_lab[m]] for m, e in enumerate(entries) if e[2] == li]
        ts = [float((p - c) @ d) for p in ends]
        seg = np.array([c + min(ts) * d, c + max(ts) * d])
        lines.append(SkeletonLine(direction=d, point=c, segment=seg, members=g))
    skeleton = Skeleton(
        nodes=nodes,
        node_kinds=node_kinds,
        edges=np.array(sorted(edges), dtype=np.int64).reshape(-1, 2),
        lines=np.array([ln.segment for ln in lines]).reshape(-1, 2, 3),
        plane_like=plate,
        extent=_principal_extents(pts),
    )
    timings["topology"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    return SkeletonResult(skeleton, vf, skel, labels, lines, timings)


def _is_fat_bar(vf: VectorField, params: SkeletonParams) -> bool:
    """Whether a pipe cloud is one bar as wide as its cross-section (``bar_fraction``), when
    no box handling was asked for or ruled out (``FieldParams.box`` / ``plane_like``)."""
    fp = params.field
    if params.bar_fraction is None or fp.box is not None or fp.plane_like is not None:
        return False
    if fp.radius_m is not None:
        return False
    e = vf.scale.extent
    thin = e[2] <= 0.25 * max(e[1], 1e-9)
    return bool(not thin and vf.scale.radius_m >= params.bar_fraction * max(e[1], 1e-9))


def _capped(points: NDArray[np.float64], params: SkeletonParams) -> NDArray[np.float64]:
    """At most ``params.max_frame_points`` of the points: a seeded uniform random subset in the
    input's order (the same indices for a rigidly moved copy of the cloud, so the skeleton moves
    with it), shape (min(n_points, max_frame_points), 3)."""
    m, n = params.max_frame_points, len(points)
    if m is None or n <= m:
        return points
    rng = np.random.default_rng(params.field.random_state)
    idx = np.sort(rng.choice(n, m, replace=False))
    return np.take(points, idx, axis=0)


def _principal_extents(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`artimodel.recognition.principal_extents` (sqrt(12 lambda_i) of the covariance,
    largest first) with the mean and the scatter as matrix products: the same values to ~1e-15,
    4x faster on a 30k-point cloud (numpy's ``mean(axis=0)`` and ``np.cov`` of (n, 3) arrays)."""
    n = len(points)
    X = points - (np.ones(n) @ points) / n
    lam = np.clip(np.linalg.eigvalsh((X.T @ X) / n), 0.0, None)[::-1]
    return np.sqrt(12.0 * lam)


def _merge_nodes(pos: NDArray[np.float64], dist: float, kinds: list[str]) -> NDArray[np.int64]:
    """Euclidean clustering of node candidates; labels in order of first appearance."""
    n = len(pos)
    pairs = (
        cKDTree(pos).query_pairs(dist, output_type="ndarray") if n > 1 else np.zeros((0, 2), int)
    )
    return component_labels(n, pairs.tolist())
