"""Vector field of local rotational symmetry (paper 2.1.1) and its Gaussian smoothing (eq. 2).

For each point x_i the field direction v_i is the normal of the *cutting plane* through x_i that
cuts the fewest neighbouring object points within ``d_c`` (a tube is cut by its thinnest
cross-section: the plane perpendicular to its axis; a plate by its shortest chord: the field runs
along its long medial axis).

Two facts make this work on Kinect data (issue 3's "known trap"):

- The neighbourhood is a ball of a few *radii* (``ball_factor`` x the local radius), not the k
  nearest points: a 30-point patch of a 2 cm tube is flat and every cut through it looks alike.
- Candidate normals are drawn in the local tangent plane (the axis of a tube and the medial axis of
  a plate lie there), so T_c = 18 candidates plus a refinement resolve the direction to ~1 degree.
  The paper's literal variant (T_c normals uniform on the sphere) is ``candidates="sphere"``.

Everything is scaled by one length found in the cloud: the tube radius for pipe-like objects
(least-squares meeting point of the surface normals, as ROSA), half the short side for plate-like
ones (all normals parallel). Plates use the whole plate as the neighbourhood, counted exactly with
a sort per candidate direction.

Speed: the ball neighbourhoods are flat (seed, neighbour) pair lists from one
``sparse_distance_matrix`` (:class:`Neighbours`), the scale's multi-scale PCA finds its nearest
points once by brute force, and hot paths use np.take / np.compress (fancy and boolean indexing of
(n, 3) arrays are 4-5x slower with this numpy): about 20 ms for a 5k-point frame on one core,
results unchanged from the padded k-nearest version (``bench_skeleton.py --agreement CACHE
--reference PICKLE``). A plate's per-point field (``VectorField.directions``, shown in the Fig. 3
panels; the plate's line follows its axis) and its PCA normals are computed on first access, not
in :func:`compute_vector_field`: ~4 ms less per car-door frame, the same values when read.

Later (issue 3's 33 ms goal, results unchanged bit for bit): the working cloud ranks its voxel
keys by a prefix count over their dense range instead of ``np.unique``'s sort, the interval
counts and the smoothed count's minimum run as numba kernels around numpy's ``arctan2``, and
the neighbour pairs' k-th distance is found by a partition instead of a sort.

Third round (issue 3's goal with margin; the 360 cached frames' nodes unchanged bit for bit,
with and without numba): numba kernels for the scale's brute-force PCA normals (its plane
fraction) and each rho of the multiscale radius, the pipes' PCA normals from the ball pairs (the
KD-tree query's k nearest are among them; the eigenvectors stay LAPACK's, whose sign convention
the cutting planes' tie-breaking depends on), the tangent coordinates of the pairs fused with
the interval counts' split, the tensor smoothing (eq. 2), the working cloud's dense voxel grid
and the multiscale radius's distance matrix after its BLAS product. Where a kernel replaces
LAPACK (3 x 3 cyclic Jacobi: the radius statistic, the plane fraction's normals, the smoothed
field) its values agree to ~1e-14, not bit for bit; what is taken from them downstream are
medians and thresholds (r moves by an ulp, the voxel grids, balls and cut counts built from it
do not) and the smoothed field's in-plane tests, so the nodes come out the same. Ties in the k
nearest (quantised depth makes exact ties) are broken by pair order here and by the KD-tree in
the numpy path. Per pipe frame ~4-5 ms less (scale 3.7 -> 2.3, field 9.6 -> 6.5 ms on the phone
arm).

``method="rosa"`` is the alternative estimator (Tagliasacchi et al. 2009): the least-represented
direction of the neighbours' surface normals. It is fast and exact on tubes but undefined on a
plate (all normals are parallel), which is why the paper's cutting plane exists.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..errors import InputError, VisionError
from ..validation import check_points
from ._threads import single_blas_thread

__all__ = [
    "FieldParams",
    "VectorField",
    "ObjectScale",
    "Neighbours",
    "estimate_normals",
    "estimate_scale",
    "working_cloud",
    "cutting_plane_field",
    "rosa_field",
    "smooth_field",
    "compute_vector_field",
]

METHODS = ("cutting_plane", "rosa")
CANDIDATES = ("tangent", "sphere")


@dataclass(frozen=True)
class FieldParams:
    """Parameters of the vector field, as multiples of the object's scale r (tube radius, or half
    the short side of a plate) unless they end in ``_m``.

    Attributes
    ----------
    method : {"cutting_plane", "rosa"}
        Paper's min-inlier cutting plane, or ROSA's least-represented normal direction.
    candidates : {"tangent", "sphere"}
        Where candidate normals come from (tangent plane, or T_c uniform on the sphere).
    n_candidates : int
        T_c: candidate normals per point ("tangent": a grid over 180 degrees, every candidate
        counted exactly at O(1) cost each; "sphere": random unit vectors, brute force).
    n_refine : int
        Half-width in grid bins of the triangular smoothing of the count before its minimum is
        taken (and refined by a parabola); "tangent" only.
    ball_factor : float
        Neighbourhood ball radius / r (pipes). 3 covers a cross-section and a length of 6 r
        (the 30 nearest points of a 2 cm tube, about 0.6 r, give a flat patch and ~45 degree
        errors: the known trap).
    cut_distance_factor : float
        d_c / r: inlier distance to the cutting plane (pipes).
    plate_cut_fraction : float
        d_c / r for plates.
    sigma_factor : float
        Gaussian sigma of eq. (2) / r for pipes (the paper's sigma = 1 is in its own units).
    plate_sigma_factor : float
        sigma / r for plates: 2 r (0.9 m on a car door, close to the paper's sigma = 1 read in
        metres) makes the field follow the plate's long medial axis instead of the corner
        branches of its medial axis, where the shortest chord is diagonal.
    smooth_radius_factor : float
        d_s / sigma: smoothing neighbourhood.
    spacing_factor : float
        Working-cloud voxel / r (pipes): 0.55 r puts ~100 points in the ball of 3 r.
    seed_spacing_factor : float
        Voxel of the seeds / r (pipes): the field is evaluated on this coarser subset of the
        working cloud (half the cost; ~50 seeds per smoothing ball still).
    plate_spacing_fraction : float
        Working-cloud voxel / r for plates.
    max_points : int
        Cap on the working cloud (the voxel grows until it fits): the real-time budget.
    max_neighbours : int
        Cap on the points per ball.
    normal_neighbours : int
        k of the PCA surface normals.
    smoothing : {"tensor", "vector"}
        Eq. (2) on orientation tensors (default) or on sign-aligned vectors (as printed).
    radius_m : float or None
        Force the scale r [m] instead of estimating it.
    plane_like : bool or None
        Force the object class (None: decide from the normals).
    compact_fraction : float
        A cloud whose scale r is at least this fraction of its longest extent is a box or blob
        (a drawer), treated as plate-like: one line along its long axis.
    box_axis : {"front", "long"}
        A box's line: along its second principal axis (a drawer's front, across its motion: both
        ends move with the drawer and do not depend on how much of the static rails shows) or
        its first (largest second moment).
    box : bool or None
        Force the box handling (one line along the ``box_axis`` principal axis of the evenly
        spaced working cloud, coherence 1, as for a compact box) whatever r is; None: decide
        from the scale (``compact_fraction``). ``extract_skeleton`` falls back to ``box=True,
        box_axis="long"`` for a fat bar whose tube field finds no coherent line (a tall cabinet
        seen closed: its 0.2 m cross-section leaves ~70 seeds, too few for the field).
    random_state : int
    """

    method: str = "cutting_plane"
    candidates: str = "tangent"
    n_candidates: int = 90
    n_refine: int = 3
    ball_factor: float = 3.0
    cut_distance_factor: float = 0.3
    plate_cut_fraction: float = 0.06
    sigma_factor: float = 1.5
    plate_sigma_factor: float = 2.0
    smooth_radius_factor: float = 2.0
    spacing_factor: float = 0.55
    seed_spacing_factor: float = 0.65
    plate_spacing_fraction: float = 0.1
    max_points: int = 1500
    max_neighbours: int = 112
    normal_neighbours: int = 12
    smoothing: str = "tensor"
    radius_m: float | None = None
    plane_like: bool | None = None
    compact_fraction: float = 0.25
    box_axis: str = "front"
    box: bool | None = None
    random_state: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InputError(f"Expected field method in {METHODS}, got {self.method!r}")
        if self.smoothing not in ("tensor", "vector"):
            raise InputError(f"Expected smoothing 'tensor' or 'vector', got {self.smoothing!r}")
        if self.box_axis not in ("front", "long"):
            raise InputError(f"Expected box_axis 'front' or 'long', got {self.box_axis!r}")
        if self.box is not None and not isinstance(self.box, (bool, np.bool_)):
            raise InputError(f"Expected box to be None, True or False, got {self.box!r}")
        if self.candidates not in CANDIDATES:
            raise InputError(f"Expected candidates in {CANDIDATES}, got {self.candidates!r}")
        for name in (
            "ball_factor",
            "cut_distance_factor",
            "plate_cut_fraction",
            "sigma_factor",
            "plate_sigma_factor",
            "smooth_radius_factor",
            "spacing_factor",
            "plate_spacing_fraction",
            "compact_fraction",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise InputError(f"Expected a positive {name}, got {v!r}")
        if self.n_candidates < 2 or self.max_points < 10 or self.max_neighbours < 8:
            raise InputError(
                "Expected n_candidates >= 2, max_points >= 10 and max_neighbours >= 8, got "
                f"{self.n_candidates}, {self.max_points}, {self.max_neighbours}"
            )
        if self.radius_m is not None and not self.radius_m > 0:
            raise InputError(f"Expected a positive radius_m [m] or None, got {self.radius_m!r}")


@dataclass
class ObjectScale:
    """The length that sets every neighbourhood, and the object class.

    Attributes
    ----------
    radius_m : float
        Tube radius (pipes) or half the short side (plates) [m].
    plane_like : bool
    plane_fraction : float
        Fraction of normals within 20 degrees of the cloud's smallest principal axis.
    frame : ndarray, shape (3, 3)
        Principal axes of the cloud as rows, largest spread first.
    extent : ndarray, shape (3,)
        Ranges (0.5 to 99.5 percentile) along the principal axes [m], largest first.
    compact : bool
        A box or blob (r >= ``FieldParams.compact_fraction`` x the longest extent), handled as a
        plate whose line is its principal axis of largest second moment.
    """

    radius_m: float
    plane_like: bool
    plane_fraction: float
    frame: NDArray[np.float64]
    extent: NDArray[np.float64]
    compact: bool = False


@dataclass(eq=False)
class VectorField:
    """Vector field over the working cloud.

    Attributes
    ----------
    points : ndarray, shape (n_points, 3)
        Seeds where the field is evaluated (voxel-grid subsample of the object) [m].
    normals : ndarray, shape (n_points, 3)
        PCA surface normals (plates: computed on first access; the plate's field does not use
        them).
    directions : ndarray, shape (n_points, 3)
        Raw field v_i (cutting-plane normals), unit (plates: the paper's per-point cut, computed
        on first access; the skeleton follows the plate's axis, ``smoothed``).
    smoothed : ndarray, shape (n_points, 3)
        Field after eq. (2), unit, sign fixed by the base-plane convention.
    coherence : ndarray, shape (n_points,)
        |sum w v| / sum w of the smoothing (1: all neighbours agree; ~0.6 at an elbow).
    scale : ObjectScale
    spacing_m : float
        Voxel of the seeds [m].
    ball_m, cut_m, sigma_m, smooth_m : float
        Neighbourhood radius, d_c, sigma and d_s actually used [m].
    neighbours : Neighbours or None
        Ball neighbourhoods of the seeds in the support cloud (pipes).
    support : ndarray, shape (n_support, 3)
        The working cloud the cutting planes count and the skeletal points average [m].
    support_spacing_m : float
    timings : dict of str to float
        Seconds per step.
    tree : cKDTree or None
        KD-tree of ``points`` (built for the field, reused by the skeleton).
    """

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    directions: NDArray[np.float64]
    smoothed: NDArray[np.float64]
    coherence: NDArray[np.float64]
    scale: ObjectScale
    spacing_m: float
    ball_m: float
    cut_m: float
    sigma_m: float
    smooth_m: float
    neighbours: Neighbours | None = None
    support: NDArray[np.float64] | None = None
    support_spacing_m: float = 0.0
    timings: dict = field(default_factory=dict)
    tree: cKDTree | None = field(default=None, repr=False)

    def __getattribute__(self, name: str):
        # ``normals`` / ``directions`` may be deferred (plates: shown, never used by the
        # skeleton): computed on first access, then stored
        value = object.__getattribute__(self, name)
        if type(value) is _Deferred:
            value = value.fn(*value.args)
            object.__setattr__(self, name, value)
        return value

    def __getstate__(self) -> dict:
        return {k: getattr(self, k) for k in vars(self)}  # deferred fields evaluated


@dataclass(frozen=True)
class _Deferred:
    """A :class:`VectorField` array computed on first access: ``fn(*args)``."""

    fn: object
    args: tuple


def _plate_directions(
    points: NDArray[np.float64],
    scale: ObjectScale,
    params: FieldParams,
    ref: NDArray[np.float64],
    alt: NDArray[np.float64],
) -> NDArray[np.float64]:
    """A plate's raw field (:func:`_plate_field`, the paper's per-point cut), oriented: what
    ``VectorField.directions`` shows for a plate (the skeleton uses the plate's axis only)."""
    v, _, _ = _plate_field(points, scale, params, np.random.default_rng(params.random_state))
    return orient(v, ref, alt)


# ---------------------------------------------------------------------------------------------


def _kernels():
    """The numba kernels (:func:`artimodel.vision.organised.get_kernels`) unless switched off
    (``organised.USE_NUMBA``, ``ARTIMODEL_NO_NUMBA=1``)."""
    from . import organised as _org

    return _org.get_kernels() if _org.USE_NUMBA else None


def estimate_normals(points: NDArray[np.float64], tree: cKDTree, k: int) -> NDArray[np.float64]:
    """PCA surface normals from the k nearest neighbours (in the cloud ``tree`` indexes, by
    default ``points`` itself), shape (n_points, 3) (sign arbitrary)."""
    data = np.asarray(tree.data)
    k = min(k, len(data))
    _, idx = tree.query(points, k=k, workers=1)
    nb = np.take(data, idx, axis=0)
    nb = nb - nb.sum(axis=1, keepdims=True) / k
    _, vec = np.linalg.eigh(np.matmul(nb.transpose(0, 2, 1), nb))
    return vec[:, :, 0]


def _mean0(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Column means of an (n, 3) array (a matrix product: ``mean(axis=0)`` of a C-ordered (n, 3)
    array is ~15x slower)."""
    return (np.ones(len(points)) @ points) / len(points)


def _principal(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    c = points - _mean0(points)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    # robust ranges (0.5 - 99.5 %): one flying pixel must not make a plate look thick (on the
    # transposed projection: percentiles along contiguous rows are twice as fast)
    proj_t = vt @ c.T
    lo, hi = np.percentile(proj_t, [0.5, 99.5], axis=1)
    return vt, hi - lo


def estimate_scale(
    points: NDArray[np.float64],
    params: FieldParams | None = None,
    frame_points: NDArray[np.float64] | None = None,
) -> ObjectScale:
    """The object's scale r and class from a cloud.

    r is the half-width of the object's cross-section, found as a fixed point of a multi-scale
    PCA: in a ball of radius rho around a point, the second principal variance lambda_2 of a tube
    seen from one side saturates at r^2 / 3 once rho exceeds ~2 r (the camera samples the visible
    half-tube uniformly across its projected width 2 r), while on a surface patch smaller than the
    object it keeps growing (sqrt(3 lambda_2) ~ 0.87 rho). Iterating rho <- 3 median(sqrt(3
    lambda_2)) therefore converges to 3 r for a tube of radius r and to the half short side of a
    plate. This uses no surface normals, so depth noise and the Kinect's disparity steps (several
    mm at 1.5 m) barely bias it.

    Plate-like when at least 12 % of the PCA normals lie within 20 degrees of the cloud's smallest
    principal axis, the cloud is thin (third extent <= 25 % of the second) and r is at least 20 %
    of the second extent (an L of tubes in a plane is thin too, but narrow); also when the cloud
    is not thin and r is at least ``compact_fraction`` of the longest extent (a box such as a
    drawer: no tube neighbourhood fits, and the whole cloud is one cross-section family as on a
    plate).

    Parameters
    ----------
    points : ndarray, shape (n_points, 3)
    params : FieldParams, optional
    frame_points : ndarray, shape (n_frame, 3), optional
        A subset of ``points`` for the principal frame and the robust extents (an SVD and
        percentiles of every point cost ~2.5 ms on a 30k-point cloud; a 5k random subset gives
        the long extents to ~2 %, the thickness to ~10 %); default ``points``. The random draws
        of r and of the normals still come from ``points``.

    Returns
    -------
    ObjectScale
    """
    params = params or FieldParams()
    frame, extent = _principal(points if frame_points is None else frame_points)
    n = len(points)
    rng = np.random.default_rng(params.random_state)
    sub = points if n <= 400 else np.take(points, rng.choice(n, 400, replace=False), axis=0)
    kern = _kernels()
    if kern is not None:  # brute force and a 3 x 3 Jacobi solver (~6x faster; the same values)
        normals = kern.knn_normals(
            np.ascontiguousarray(sub, dtype=np.float64), params.normal_neighbours
        )
    else:
        normals = estimate_normals(sub, cKDTree(sub), params.normal_neighbours)
    plane_fraction = float(np.mean(np.abs(normals @ frame[2]) >= np.cos(np.radians(20.0))))
    thin = extent[2] <= 0.25 * max(extent[1], 1e-9)
    r = (
        float(params.radius_m)
        if params.radius_m is not None
        else _multiscale_radius(points, extent, rng)
    )
    # a plate's cross-section spans the object (r ~ half the second extent); an L or T of tubes
    # lying in a plane is thin as well but its r is a small fraction of its extent
    wide = r >= 0.2 * max(extent[1], 1e-9)
    if params.radius_m is None and params.plane_like is None and thin and not wide:
        # A plate seen at a grazing angle: the Kinect drops most of its panel's pixels while its
        # thin frame bars stay dense, so the image-uniform sample the statistic relies on sees
        # tubes. Redo it on a cloud evened out in 3D (a tube's r grows by ~20 % there: still
        # narrow; a plate's comes back to its half short side).
        even, _ = working_cloud(points, max(float(extent[1]), 1e-6) / 60.0, 3000)
        if len(even) >= 50:
            r_even = _multiscale_radius(even, extent, np.random.default_rng(params.random_state))
            if r_even >= 0.2 * max(extent[1], 1e-9):
                # the grazing panel's normals are noise at 12 neighbours of a sparse random
                # sample; on the evened cloud they are fitted over a wider patch
                sub_e = even[:: max(1, len(even) // 600)]
                nrm_e = estimate_normals(sub_e, cKDTree(even), 3 * params.normal_neighbours)
                pf_even = float(np.mean(np.abs(nrm_e @ frame[2]) >= np.cos(np.radians(20.0))))
                plane_fraction = max(plane_fraction, pf_even)
                r, wide = r_even, True
    # a box or blob (a drawer): the cross-section is as wide as the object is long, so no tube
    # neighbourhood of a few r fits in it; like a plate, its whole cloud is one cross-section
    # family and its line runs along its long axis
    compact = not thin and r >= params.compact_fraction * max(extent[0], 1e-9)
    if params.box is not None:
        compact = bool(params.box)
    plane_like = (
        params.plane_like
        if params.plane_like is not None
        else bool((plane_fraction >= 0.12 and thin and wide) or compact)
    )
    if params.box:
        plane_like = True
    if not (np.isfinite(r) and r > 0):
        raise VisionError(
            f"Cannot find the object's scale: the cloud of {n} points has principal extents "
            f"{np.round(extent, 4).tolist()} m; it may be a single point or a line of points"
        )
    return ObjectScale(r, plane_like, plane_fraction, frame, extent, bool(compact and plane_like))


def _nearest_sorted(
    seeds: NDArray[np.float64], cloud: NDArray[np.float64], k: int
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The k nearest points of ``cloud`` to every seed, sorted by distance, by brute force.

    For a few dozen seeds a dense (n_seeds, n_cloud) distance matrix and one ``argpartition``
    cost less than a KD-tree (its construction and its k-heaps); the result is the KD-tree's
    ``query(seeds, k)``.

    Returns
    -------
    dist : ndarray, shape (n_seeds, min(k, n_cloud))
    idx : ndarray, shape (n_seeds, min(k, n_cloud)), int
    """
    c = _mean0(cloud)  # centred: |a|^2 + |b|^2 - 2 a.b keeps ~1e-12 relative accuracy
    a, b = seeds - c, cloud - c
    kern = _kernels()
    if kern is not None:  # the lines below after the BLAS product in one pass (the same bits)
        d = kern.centred_distances(
            np.einsum("ij,ij->i", a, a), np.einsum("ij,ij->i", b, b), a @ b.T
        )
    else:
        d2 = np.einsum("ij,ij->i", a, a)[:, None] + np.einsum("ij,ij->i", b, b)[None, :]
        d2 -= 2.0 * (a @ b.T)
        d = np.sqrt(np.maximum(d2, 0.0))
    k = min(k, d.shape[1])
    if k < d.shape[1]:
        idx = np.argpartition(d, k - 1, axis=1)[:, :k]
        d = np.take_along_axis(d, idx, axis=1)
    else:
        idx = np.broadcast_to(np.arange(d.shape[1]), d.shape)
    order = np.argsort(d, axis=1, kind="stable")
    return np.take_along_axis(d, order, axis=1), np.take_along_axis(idx, order, axis=1)


def _median(x: NDArray[np.float64]) -> float:
    """``np.median`` of a short 1-D array (the same value, without its ~30 us of overhead)."""
    xs = np.sort(x)
    m = len(xs) // 2
    return float(xs[m]) if len(xs) % 2 else float((xs[m - 1] + xs[m]) / 2.0)


def _multiscale_radius(
    points: NDArray[np.float64],
    extent: NDArray[np.float64],
    rng,
    n_seeds: int = 48,
    n_sub: int = 1000,
    k_max: int = 100,
) -> float:
    """Fixed point of rho <- 3 median sqrt(3 lambda_2(rho)) (see :func:`estimate_scale`).

    Runs on a uniform random subsample of ``n_sub`` points (depth pixels are uniform in the image,
    so this keeps the sampling the statistic relies on). The ``k_max`` nearest points of each
    seed are found once per subsample (sorted, brute force); each rho takes the prefix of them
    within rho (what a KD-tree query bounded by rho returns), so an iteration costs no search."""
    n = len(points)
    sub = points if n <= n_sub else np.take(points, rng.choice(n, n_sub, replace=False), axis=0)
    seeds = np.take(sub, rng.choice(len(sub), min(n_seeds, len(sub)), replace=False), axis=0)
    diag = float(np.linalg.norm(extent))
    k = min(k_max, len(sub))
    near_d, near_i = _nearest_sorted(seeds, sub, k)
    nn1 = near_d[:, 1] if near_d.shape[1] > 1 else np.full(len(seeds), np.inf)
    rho = max(6.0 * _median(nn1), diag / 500.0, 1e-4)
    r = rho
    kern = _kernels()
    for _ in range(20):
        if kern is not None:
            # the lines below in one compiled pass (a 3 x 3 Jacobi solver for LAPACK's: the
            # same r to ~1e-15)
            sat, n_ok, r_new = kern.multiscale_step(sub, near_d, near_i, float(rho), k)
            if sat > 0.1 and len(sub) > k + 10:
                sub = np.take(sub, rng.choice(len(sub), len(sub) // 3, replace=False), axis=0)
                near_d, near_i = _nearest_sorted(seeds, sub, k)
                continue
            if n_ok == 0:
                break
        else:
            r_new = _multiscale_numpy(sub, near_d, near_i, rho, k)
            if r_new is None:
                sub = np.take(sub, rng.choice(len(sub), len(sub) // 3, replace=False), axis=0)
                near_d, near_i = _nearest_sorted(seeds, sub, k)
                continue
            if r_new is False:
                break
        rho_new = 3.0 * r_new
        if abs(rho_new - rho) <= 0.03 * rho:
            return r_new
        r = r_new
        if rho >= diag:
            break
        rho = min(rho_new, diag)
    return r


def _multiscale_numpy(sub, near_d, near_i, rho: float, k: int):
    """One rho of :func:`_multiscale_radius` (numpy): None when the balls are saturated (the
    caller thins the cloud), False when no ball holds 6 points, else the median of sqrt(3
    lambda_2)."""
    valid = near_d < rho
    cnt = valid.sum(axis=1)
    if np.mean(cnt >= k) > 0.1 and len(sub) > k + 10:
        # balls saturated: thin the cloud at random (keeps the statistic) and redo this rho
        return None
    ok = cnt >= 6
    if not ok.any():
        return False
    if ok.all():
        vk, ik, ck = valid, near_i, cnt
    else:
        vk, ik, ck = valid[ok], near_i[ok], cnt[ok]
    w = vk.astype(float)
    q = np.take(sub, np.where(vk, ik, 0), axis=0)
    mean = np.matmul(w[:, None, :], q)[:, 0, :] / ck[:, None]
    q = (q - mean[:, None]) * w[..., None]
    cov = np.matmul(q.transpose(0, 2, 1), q) / ck[:, None, None]
    lam = np.linalg.eigvalsh(cov)
    return _median(np.sqrt(3.0 * np.clip(lam[:, 1], 0, None)))


#: working_cloud ranks its voxel keys by a prefix count over the key range when the range holds
#: at most this many keys per point (plus 4096), else by np.unique's sort (the same result).
_DENSE_KEYS_PER_POINT = 4


def working_cloud(
    points: NDArray[np.float64], spacing_m: float, max_points: int
) -> tuple[NDArray[np.float64], float]:
    """Voxel-grid subsample at ``spacing_m``, coarsened until it holds at most ``max_points``.

    The grid is laid in the cloud's principal frame with a voxel corner at the centroid, so it
    moves with the object: a rigid motion of the input moves the subsample rigidly (an
    axis-aligned grid puts a plate aligned with it in one voxel layer and a tilted one in three).

    Returns
    -------
    cloud : ndarray, shape (n_points, 3)
        Voxel centroids (of the input points), world frame.
    spacing_m : float
        The voxel actually used.
    """
    h = float(spacing_m)
    if len(points) > 8 * max_points:
        # thin at random first (cheap); the voxel grid then evens the density out
        rng = np.random.default_rng(0)
        points = np.take(points, rng.choice(len(points), 8 * max_points, replace=False), axis=0)
    c = _mean0(points)
    sub = points[:: max(1, len(points) // 2000)] - c
    _, _, vt = np.linalg.svd(sub, full_matrices=False)
    q = (points - c) @ vt.T
    w = points
    kern = _kernels()
    for _ in range(20):
        if kern is not None:
            # the dense-key branch below in one compiled pass (the same operations; np.unique
            # of a sparse key range stays numpy's)
            status, n_vox, cen = kern.voxel_means(
                q,
                np.ascontiguousarray(points, dtype=np.float64),
                h,
                max_points,
                _DENSE_KEYS_PER_POINT,
            )
            if status == 0:
                return cen, h
            if status == 1:
                h *= max(1.1, (n_vox / max_points) ** 0.5 * 0.98)
                continue
        keys3 = np.floor(q / h).astype(np.int64)
        keys3 -= keys3.min(axis=0)
        dims = keys3.max(axis=0) + 1
        key = (keys3[:, 0] * dims[1] + keys3[:, 1]) * dims[2] + keys3[:, 2]
        n_keys = int(dims[0]) * int(dims[1]) * int(dims[2])
        if n_keys <= _DENSE_KEYS_PER_POINT * len(key) + 4096:
            # a dense key range (the usual case: a voxel grid over the object): the occupied
            # keys' ranks by a prefix count instead of np.unique's sort; the same inverse and
            # counts
            occ = np.zeros(n_keys, dtype=bool)
            occ[key] = True
            inverse = np.take(np.cumsum(occ) - 1, key)
            counts = np.bincount(inverse)
        else:
            _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
        if len(counts) <= max_points:
            inverse = inverse.reshape(-1)
            w = (
                np.column_stack(
                    [
                        np.bincount(inverse, weights=points[:, k], minlength=len(counts))
                        for k in range(3)
                    ]
                )
                / counts[:, None]
            )
            return w, h
        h *= max(1.1, (len(counts) / max_points) ** 0.5 * 0.98)
    return w, h


def _tangent_basis(normals: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    ref = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, ref)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


@dataclass(eq=False)
class Neighbours:
    """Ball neighbourhoods of every seed in a support cloud, shared by the normals, the cutting
    planes, the smoothing and the skeletal points, as flat pair lists grouped by seed.

    Every seed keeps the ``k`` nearest support points within the radius (all of them when fewer),
    the set a KD-tree ``query(seeds, k, distance_upper_bound=radius)`` returns; the pairs come
    from one ``sparse_distance_matrix`` (no k-heaps: ~6x cheaper than that query) and only the
    seeds with more than ``k`` neighbours are cut to their nearest ``k``.

    Attributes
    ----------
    rows : ndarray, shape (n_pairs,), int
        Seed of each pair, non-decreasing.
    cols : ndarray, shape (n_pairs,), int
        Support point of each pair.
    dist : ndarray, shape (n_pairs,)
        Distances [m].
    offsets : ndarray, shape (n_pairs, 3)
        x_j - x_i (support point minus seed).
    counts : ndarray, shape (n_seeds,), int
        Pairs per seed.
    radius_m : float
    tree : cKDTree
        The support cloud's tree.
    seeds : ndarray, shape (n_seeds, 3)
    """

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    dist: NDArray[np.float64]
    offsets: NDArray[np.float64]
    counts: NDArray[np.int64]
    radius_m: float
    tree: cKDTree
    seeds: NDArray[np.float64]

    @property
    def n_seeds(self) -> int:
        return len(self.counts)

    @classmethod
    def query(
        cls,
        tree: cKDTree,
        points: NDArray[np.float64],
        radius: float,
        k: int,
        seeds: NDArray[np.float64] | None = None,
        seed_tree: cKDTree | None = None,
    ) -> Neighbours:
        """Neighbours in ``points`` (indexed by ``tree``) of every seed (default: every point);
        ``seed_tree`` is the seeds' KD-tree when already built."""
        same = seeds is None
        seeds = points if seeds is None else seeds
        n = len(seeds)
        k = min(k, len(points))
        if seed_tree is None:
            seed_tree = tree if same else cKDTree(seeds)
        rec = seed_tree.sparse_distance_matrix(tree, radius, output_type="ndarray")
        kern = _kernels()
        if kern is not None:
            rows, cols, dist, counts, offsets = kern.group_pairs(
                np.ascontiguousarray(rec["i"], dtype=np.int64),
                np.ascontiguousarray(rec["j"], dtype=np.int64),
                np.ascontiguousarray(rec["v"], dtype=np.float64),
                n,
                k,
                np.ascontiguousarray(points, dtype=np.float64),
                np.ascontiguousarray(seeds, dtype=np.float64),
            )
            return cls(rows, cols, dist, offsets, counts, float(radius), tree, seeds)
        # group by seed: a stable radix sort on 16-bit keys (linear time)
        # (np.take: fancy indexing of records or rows is ~5x slower here)
        rows = np.ascontiguousarray(rec["i"], dtype=np.intp)
        order = np.argsort(rows.astype(np.int16 if n < 32767 else np.intp), kind="stable")
        rows = np.take(rows, order)
        cols = np.take(np.ascontiguousarray(rec["j"], dtype=np.intp), order)
        dist = np.take(np.ascontiguousarray(rec["v"]), order)
        counts = np.bincount(rows, minlength=n)
        over = np.flatnonzero(counts > k)
        if len(over):
            # seeds with more than k neighbours keep their k nearest
            start = np.cumsum(counts) - counts
            slot = np.full(n, -1, dtype=np.intp)
            slot[over] = np.arange(len(over))
            in_over = slot[rows] >= 0
            pos = np.arange(len(rows)) - start[rows]
            pad = np.full((len(over), int(counts[over].max())), np.inf)
            pad[slot[rows[in_over]], pos[in_over]] = dist[in_over]
            kth = np.partition(pad, k - 1, axis=1)[:, k - 1]
            keep = ~in_over
            keep[in_over] = dist[in_over] <= kth[slot[rows[in_over]]]
            rows, cols, dist = rows[keep], cols[keep], dist[keep]
            counts = np.bincount(rows, minlength=n)
        offsets = np.take(points, cols, axis=0) - np.take(seeds, rows, axis=0)
        return cls(rows, cols, dist, offsets, counts, float(radius), tree, seeds)

    def row_sum(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sum of per-pair values over each seed's pairs, shape (n_seeds,) + x.shape[1:]."""
        if x.ndim == 1:
            return np.bincount(self.rows, weights=x, minlength=self.n_seeds)
        out = np.zeros((self.n_seeds,) + x.shape[1:])
        nz = self.counts > 0
        if nz.any():
            starts = (np.cumsum(self.counts) - self.counts)[nz]
            out[nz] = np.add.reduceat(x, starts, axis=0)
        return out

    def normals(self, k: int) -> NDArray[np.float64]:
        """PCA normals from the k nearest neighbours within the radius, shape (n_seeds, 3)."""
        data = np.asarray(self.tree.data)
        k = min(k, len(data))
        kern = _kernels()
        if kern is not None and self.counts.max(initial=0) >= k:
            # the scatter matrices from the ball pairs (each seed's nearest points within the
            # radius: the query's k nearest are among them), without the KD-tree query
            M = kern.neighbour_scatter(
                np.ascontiguousarray(self.counts, dtype=np.int64), self.dist, self.offsets, k
            )
            return np.linalg.eigh(M)[1][:, :, 0]
        dist, idx = self.tree.query(self.seeds, k=k, distance_upper_bound=self.radius_m, workers=1)
        valid = np.isfinite(np.atleast_2d(dist.T).T)
        idx = np.where(valid, np.atleast_2d(idx.T).T, 0)
        D = np.take(data, idx, axis=0) - self.seeds[:, None, :]
        w = valid.astype(np.float64)[..., None]
        cnt = np.maximum(w.sum(axis=1), 1.0)
        D = (D - (D * w).sum(axis=1, keepdims=True) / cnt[:, None]) * w
        _, vec = np.linalg.eigh(np.matmul(D.transpose(0, 2, 1), D))
        return vec[:, :, 0]


def _tensor_sum(nb: Neighbours, w: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray:
    """sum_j w_j v_j v_j^T over each seed's pairs, shape (n_seeds, 3, 3); v shape (n_pairs, 3)."""
    iu, ju = np.triu_indices(3)
    wv = v * w[:, None]
    # (n_seeds, 6): one segmented sum (np.take of the columns: fancy indexing costs ~3x more)
    sums = nb.row_sum(np.take(wv, iu, axis=1) * np.take(v, ju, axis=1))
    M = np.empty((nb.n_seeds, 3, 3))
    M[:, iu, ju] = sums
    M[:, ju, iu] = sums
    return M


def cutting_plane_field(
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    scale: ObjectScale,
    params: FieldParams,
    tree: cKDTree | None = None,
    nb: Neighbours | None = None,
) -> tuple[NDArray[np.float64], float, float]:
    """Min-inlier cutting plane normal at every point (paper section 2.1.1).

    Parameters
    ----------
    points, normals : ndarray, shape (n_points, 3)
    scale : ObjectScale
    params : FieldParams

    Returns
    -------
    directions : ndarray, shape (n_points, 3)
    ball_m, cut_m : float
        Neighbourhood radius and d_c used [m].
    """
    r = scale.radius_m
    rng = np.random.default_rng(params.random_state)
    if scale.plane_like:
        return _plate_field(points, scale, params, rng)
    R = params.ball_factor * r
    d_c = params.cut_distance_factor * r
    if nb is None:
        nb = Neighbours.query(tree or cKDTree(points), points, R, params.max_neighbours)
    D = nb.offsets
    if params.candidates == "sphere":
        T = params.n_candidates
        v = rng.normal(size=(T, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        cnt = nb.row_sum((np.abs(D @ v.T) <= d_c).astype(np.float32))  # (n, T), exact counts
        return v[np.argmin(cnt, axis=1)], R, d_c
    t1, t2 = _tangent_basis(normals)
    kern = _kernels()
    if kern is not None:
        # the tangent coordinates and the split of _interval_counts in one compiled pass
        split = kern.tangent_split_pairs(
            np.ascontiguousarray(D, dtype=np.float64),
            np.ascontiguousarray(nb.rows, dtype=np.int64),
            np.ascontiguousarray(t1),
            np.ascontiguousarray(t2),
            d_c * d_c,
        )
        count = _interval_counts(None, None, nb.rows, nb.n_seeds, d_c, params.n_candidates, split)
    else:
        a = np.einsum("ij,ij->i", D, np.take(t1, nb.rows, axis=0))
        b = np.einsum("ij,ij->i", D, np.take(t2, nb.rows, axis=0))
        count = _interval_counts(a, b, nb.rows, nb.n_seeds, d_c, params.n_candidates)
    th = _argmin_circular(count, params.n_refine)
    v = np.cos(th)[:, None] * t1 + np.sin(th)[:, None] * t2
    return v, R, d_c


def _interval_counts(
    a, b, rows, n: int, d_c: float, n_bins: int, split: tuple | None = None
) -> NDArray[np.float64]:
    """Exact inlier counts of the cutting planes through each point for normals
    v(theta) = cos(theta) t1 + sin(theta) t2, theta on a grid of ``n_bins`` over [0, pi).

    Neighbour j at tangent coordinates (a_j, b_j) = rho_j (cos phi_j, sin phi_j) is within d_c of
    the plane iff |rho_j cos(theta - phi_j)| <= d_c, i.e. theta lies within asin(d_c / rho_j) of
    phi_j + pi/2 (mod pi): one interval per neighbour, accumulated with a difference array, so the
    cost is O(n k + n n_bins) instead of O(n k n_bins).

    Parameters
    ----------
    a, b : ndarray, shape (n_pairs,)
        Tangent coordinates of each (point, neighbour) pair.
    rows : ndarray, shape (n_pairs,), int
        The point of each pair.
    n : int
        Number of points.

    split : tuple, optional
        The numba kernels' split of the pairs (``split_pairs`` / ``tangent_split_pairs``),
        when already computed (``a`` and ``b`` are then not used).

    Returns
    -------
    count : ndarray, shape (n, n_bins)
    """
    T = int(n_bins)
    step = np.pi / T
    # (np.hypot, np.arcsin and boolean indexing cost several times more than sqrt, arctan2 and
    # np.compress; the results are the same to the last bits)
    kern = _kernels()
    if kern is not None:
        # the lines below but the two arctan2 (numpy's own, vectorised) in two compiled passes
        if split is None:
            split = kern.split_pairs(
                np.ascontiguousarray(a, dtype=np.float64),
                np.ascontiguousarray(b, dtype=np.float64),
                np.ascontiguousarray(rows, dtype=np.int64),
                d_c * d_c,
            )
        a_p, b_p, rows_p, s_p, rows_full = split
        return kern.interval_counts_from_angles(
            np.arctan2(b_p, a_p), np.arctan2(d_c, s_p), rows_p, rows_full, n, T, step
        )
    rho2 = a * a + b * b
    full = rho2 <= d_c * d_c  # within d_c of every plane through the point
    part = ~full
    a, b, rows_p = np.compress(part, a), np.compress(part, b), np.compress(part, rows)
    centre = np.arctan2(b, a)
    centre += np.pi / 2  # in [-pi/2, 3 pi/2]: mod pi by one shift (exact, as np.mod; 5x cheaper)
    centre -= np.pi * (centre >= np.pi)
    centre += np.pi * (centre < 0.0)
    # arcsin(d_c / rho) = arctan2(d_c, sqrt(rho^2 - d_c^2))
    half = np.arctan2(d_c, np.sqrt(np.compress(part, rho2) - d_c * d_c))
    # bin b covers [b step, (b + 1) step); it counts the neighbour when its centre theta_b =
    # (b + 0.5) step lies in [centre - half, centre + half]
    lo = np.ceil((centre - half) / step - 0.5).astype(np.int64)
    hi = np.floor((centre + half) / step - 0.5).astype(np.int64)
    ok = hi >= lo
    rows_ok = np.compress(ok, rows_p)
    lo, hi = np.compress(ok, lo), np.compress(ok, hi)
    lo_neg, hi_over = lo < 0, hi >= T
    wrap = lo_neg | hi_over
    # lo >= -T and hi < 2 T: mod T by one shift
    lo_m, hi_m = lo + T * lo_neg, hi - T * hi_over
    width = T + 1
    diff = np.bincount(rows_ok * width + lo_m, minlength=n * width).astype(np.float64)
    diff -= np.bincount(rows_ok * width + hi_m + 1, minlength=n * width)
    diff = diff.reshape(n, width)
    base = np.bincount(np.compress(full, rows), minlength=n).astype(np.float64)
    base += np.bincount(np.compress(wrap, rows_ok), minlength=n)
    count = np.cumsum(diff[:, :T], axis=1) + base[:, None]
    return count


def _argmin_circular(count: NDArray[np.float64], smooth_bins: int) -> NDArray[np.float64]:
    """Angle [rad] of the minimum of each row of a count over [0, pi) (circular), after a
    triangular smoothing of half-width ``smooth_bins`` bins, refined by a parabola."""
    n, T = count.shape
    step = np.pi / T
    f = count
    if smooth_bins > 0:
        w = np.concatenate([np.arange(1, smooth_bins + 2), np.arange(smooth_bins, 0, -1)]).astype(
            float
        )
        w /= w.sum()
        kern = _kernels()
        if kern is not None:
            return kern.argmin_circular(np.ascontiguousarray(count, dtype=np.float64), w, step)
        pad = np.concatenate(
            [count[:, -smooth_bins - 1 :], count, count[:, : smooth_bins + 1]], axis=1
        )
        f = np.zeros_like(count)
        for i, wi in enumerate(w):
            f += wi * pad[:, i : i + T]
    j = np.argmin(f, axis=1)
    rows = np.arange(n)
    fm, f0, fp = f[rows, (j - 1) % T], f[rows, j], f[rows, (j + 1) % T]
    den = fm - 2 * f0 + fp
    delta = np.where(den > 1e-12, 0.5 * (fm - fp) / np.where(den > 1e-12, den, 1.0), 0.0)
    return (j + 0.5 + np.clip(delta, -0.5, 0.5)) * step


def _plate_field(
    points, scale: ObjectScale, params: FieldParams, rng
) -> tuple[NDArray[np.float64], float, float]:
    """Plates: the neighbourhood is the whole plate; counts are exact (one sort per candidate).

    Returns the per-point cutting-plane normals through each x_i (the paper's literal field: on a
    rectangle it follows the medial axis, corner branches included).
    """
    r = scale.radius_m
    d_c = params.plate_cut_fraction * r
    v = _plate_candidates(scale, params, rng, 36)  # 5 degree steps: this field is only shown
    s = v @ (points - _mean0(points)).T  # (T, n)
    # every candidate's sorted offsets in one array, candidate t shifted by t * gap so that one
    # searchsorted counts the band of every (candidate, point)
    gap = 2.0 * float(np.abs(s).max()) + 4.0 * d_c + 1.0
    s += (gap * np.arange(len(v)))[:, None]
    order = np.argsort(s, axis=1)
    srt = np.take_along_axis(s, order, axis=1).reshape(-1)
    # sorted queries (searchsorted is several times faster on them), scattered back
    cnt_sorted = np.searchsorted(srt, srt + d_c, "right") - np.searchsorted(srt, srt - d_c, "left")
    cnt = np.empty(s.shape, dtype=np.int64)
    np.put_along_axis(cnt, order, cnt_sorted.reshape(s.shape), axis=1)
    return v[np.argmin(cnt, axis=0)], float("inf"), d_c


def _plate_candidates(
    scale: ObjectScale, params: FieldParams, rng, n: int | None = None
) -> NDArray[np.float64]:
    T = n or max(params.n_candidates, 36)
    if params.candidates == "sphere":
        v = rng.normal(size=(T, 3))
        return v / np.linalg.norm(v, axis=1, keepdims=True)
    th = (np.arange(T) + 0.5) * np.pi / T
    return np.cos(th)[:, None] * scale.frame[0] + np.sin(th)[:, None] * scale.frame[1]


def plate_axis(
    points: NDArray[np.float64],
    scale: ObjectScale,
    params: FieldParams,
    tree: cKDTree | None = None,
) -> NDArray[np.float64]:
    """A plate's field direction: the normal of the min-inlier cutting plane through the plate's
    centre, the neighbourhood being the whole plate (the thinnest cross-section through the
    medial point: the plate's long medial axis).

    Through the centre the short chord wins by the plate's aspect ratio (0.9 vs 1.0 m on a car
    door) and a window only shortens the short chord further; through a point near a corner the
    paper's per-point cut picks a diagonal (the corner branches of the medial axis), so the
    per-point field is not used to place a plate's line.

    Returns
    -------
    axis : ndarray, shape (3,)
    """
    # the band must hold several voxel rows or the count aliases with the voxel grid
    tree = tree if tree is not None else cKDTree(points)  # (``points``' KD-tree, when built)
    nn, _ = tree.query(points[:: max(1, len(points) // 200)], k=2, workers=1)
    d_c = max(params.plate_cut_fraction * scale.radius_m, 2.5 * float(np.median(nn[:, 1])))
    rng = np.random.default_rng(params.random_state)
    v = _plate_candidates(scale, params, rng)
    c = points.mean(axis=0)
    if params.candidates == "sphere":
        cnt = (np.abs((points - c) @ v.T) <= d_c).sum(axis=0)
        return v[int(np.argmin(cnt))]
    # soft (Epanechnikov) count: the minimum is flat (the chord grows as 1 / cos of the tilt),
    # so the centre of a least-squares parabola over +-20 degrees locates it
    dist = ((points - c) @ v.T) / d_c
    cnt = np.clip(1.0 - dist * dist, 0.0, None).sum(axis=0)
    T = len(v)
    step = np.pi / T
    j = int(np.argmin(cnt))
    half = max(2, int(round(np.radians(20.0) / step)))
    offs = np.arange(-half, half + 1)
    y = cnt[(j + offs) % T]
    a2, a1, _ = np.polyfit(offs.astype(float), y, 2)
    delta = float(np.clip(-a1 / (2 * a2), -half, half)) if a2 > 0 else 0.0
    th = (j + 0.5 + delta) * step
    cut = np.cos(th) * scale.frame[0] + np.sin(th) * scale.frame[1]
    # The minimum is flat (a 5 degree tilt lengthens the chord by 0.4 %) and a window moves it by
    # a few degrees. Where it agrees (within 30 degrees) with the long side of the plate's
    # minimum-area bounding rectangle, that side (exact for a rectangular plate, blind to holes
    # and to the camera's uneven sampling) pins it down.
    rect = _min_area_rectangle_axis(points, scale.frame)
    if rect is not None and abs(float(cut @ rect)) >= np.cos(np.radians(30.0)):
        return rect
    return cut


def level_axis(
    axis: NDArray[np.float64], base_normal: NDArray[np.float64], max_angle_deg: float = 35.0
) -> NDArray[np.float64]:
    """Project an axis onto the supporting plane when it is within ``max_angle_deg`` of it (a
    box's principal axes tilt by a few degrees with what part of it is seen)."""
    b = base_normal / max(np.linalg.norm(base_normal), 1e-12)
    flat = axis - float(axis @ b) * b
    nf = float(np.linalg.norm(flat))
    if nf >= np.cos(np.radians(max_angle_deg)):
        return flat / nf
    return axis


def align_plate_axis(
    axis: NDArray[np.float64],
    plate_normal: NDArray[np.float64],
    base_normal: NDArray[np.float64],
    max_angle_deg: float = 35.0,
    min_tilt_deg: float = 30.0,
) -> NDArray[np.float64]:
    """Snap a plate's axis onto the plate's level direction (parallel to the supporting plane)
    or onto its steepest direction, whichever is within ``max_angle_deg``.

    A door panel seen past the arm, at a grazing angle, loses part of its outline, and its
    min-inlier cut (or bounding rectangle) tilts by up to ~25 degrees from frame to frame; the
    node traces then wobble on the panel. Doors, lids and drawer fronts are built level with the
    floor, so the level and steepest in-plate directions are the plate's medial axes. Plates
    within ``min_tilt_deg`` of the supporting plane (a table top: every in-plate direction is
    level) keep their axis.

    Parameters
    ----------
    axis, plate_normal, base_normal : ndarray, shape (3,)

    Returns
    -------
    axis : ndarray, shape (3,)
    """
    n = plate_normal / np.linalg.norm(plate_normal)
    b = base_normal / max(np.linalg.norm(base_normal), 1e-12)
    level = np.cross(n, b)
    s = float(np.linalg.norm(level))
    if s < np.sin(np.radians(min_tilt_deg)):
        return axis
    level /= s
    steep = np.cross(level, n)
    best = max((level, steep), key=lambda e: abs(float(e @ axis)))
    if abs(float(best @ axis)) >= np.cos(np.radians(max_angle_deg)):
        return best * (1.0 if float(best @ axis) >= 0 else -1.0)
    return axis


def _min_area_rectangle_axis(
    points: NDArray[np.float64], frame: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """Long side of the minimum-area rectangle around the points seen in the plane of
    frame[0], frame[1] (rotating calipers over the convex hull's edges), or None when the
    rectangle is nearly square (aspect < 1.03)."""
    uv = points @ frame[:2].T
    try:
        hull = uv[ConvexHull(uv).vertices]
    except (QhullError, ValueError):
        return None
    edges = np.roll(hull, -1, axis=0) - hull
    ang = np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2)
    c, s = np.cos(ang), np.sin(ang)
    x = hull[:, 0][None, :] * c[:, None] + hull[:, 1][None, :] * s[:, None]
    y = -hull[:, 0][None, :] * s[:, None] + hull[:, 1][None, :] * c[:, None]
    wx, wy = x.max(axis=1) - x.min(axis=1), y.max(axis=1) - y.min(axis=1)
    k = int(np.argmin(wx * wy))
    if max(wx[k], wy[k]) < 1.03 * min(wx[k], wy[k]):
        return None
    a = ang[k] if wx[k] >= wy[k] else ang[k] + np.pi / 2
    return np.cos(a) * frame[0] + np.sin(a) * frame[1]


def rosa_field(
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    scale: ObjectScale,
    params: FieldParams,
    tree: cKDTree | None = None,
    nb: Neighbours | None = None,
) -> tuple[NDArray[np.float64], float, float]:
    """ROSA direction: the least-represented direction of the ball neighbours' normals (the
    eigenvector of the smallest eigenvalue of sum n n^T). Undefined on plates."""
    R = params.ball_factor * scale.radius_m
    if nb is None:
        nb = Neighbours.query(tree or cKDTree(points), points, R, params.max_neighbours)
    M = _tensor_sum(nb, np.ones(len(nb.rows)), np.take(normals, nb.cols, axis=0))
    _, vec = np.linalg.eigh(M)
    return vec[:, :, 0], nb.radius_m, 0.0


def _sign_reference(
    scale: ObjectScale, base_normal: NDArray[np.float64] | None
) -> tuple[NDArray, NDArray]:
    ref = scale.frame[0] if base_normal is None else np.asarray(base_normal, float)
    alt = scale.frame[0] if base_normal is not None else scale.frame[1]
    return ref / np.linalg.norm(ref), alt


def orient(
    directions: NDArray[np.float64], ref: NDArray[np.float64], alt: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Flip directions so that v . ref >= 0 (v . alt where v is nearly perpendicular to ref):
    the paper's "directions reorganised based on the base plane coefficients"."""
    d = directions @ ref
    d2 = directions @ alt
    s = np.where(np.abs(d) > 0.1, np.sign(d), np.sign(d2))
    s[s == 0] = 1.0
    return directions * s[:, None]


def smooth_field(
    points: NDArray[np.float64],
    directions: NDArray[np.float64],
    sigma_m: float,
    radius_m: float,
    tree: cKDTree | None = None,
    max_neighbours: int = 64,
    random_state: int = 0,
    mode: str = "tensor",
    nb: Neighbours | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gaussian-weighted smoothing, eq. (2): v_i,new = sum w_j v_j / sum w_j over neighbours within
    d_s, w_j = exp(-|x_j - x_i|^2 / (2 sigma^2)) (the 1/sqrt(2 pi sigma^2) factor cancels).
    The field is an orientation, not a vector (v and -v are the same cutting plane):
    ``mode="vector"`` flips each v_j onto v_i's side and averages (eq. 2 as printed);
    ``mode="tensor"`` (default) averages the orientation tensors w_j v_j v_j^T and takes the
    principal eigenvector, which equals the vector mean where the field is coherent and lets the
    majority win where it is not (a plate's corner branches, an elbow). Coherence is
    |mean| (vector) or lambda_1 - lambda_2 of the mean tensor (1: all agree, 0: isotropic).

    When d_s holds many more than ``max_neighbours`` points on average (plates), the sum runs over
    a uniform random subset of sources instead of the nearest ones (an unbiased estimate of the
    same weighted mean, not a smaller neighbourhood).

    Parameters
    ----------
    points, directions : ndarray, shape (n_points, 3)
    sigma_m, radius_m : float
        sigma and d_s [m].

    Returns
    -------
    smoothed : ndarray, shape (n_points, 3)
    coherence : ndarray, shape (n_points,)
    """
    n = len(points)
    if nb is not None and nb.radius_m >= radius_m:
        # reuse the field's ball neighbourhoods (they contain the d_s ball)
        kern = _kernels()
        if kern is not None and mode == "tensor":
            # the lines below in one compiled pass (3 x 3 Jacobi for LAPACK: the same values)
            return kern.smooth_tensor(
                np.ascontiguousarray(nb.counts, dtype=np.int64),
                np.ascontiguousarray(nb.cols, dtype=np.int64),
                nb.dist,
                np.ascontiguousarray(directions, dtype=np.float64),
                float(sigma_m),
                float(radius_m),
            )
        w = np.exp(-0.5 * (nb.dist / sigma_m) ** 2)
        w[nb.dist > radius_m] = 0.0
        vj = np.take(directions, nb.cols, axis=0)
        wsum = np.maximum(nb.row_sum(w), 1e-12)
        if mode == "tensor":
            lam, vec = np.linalg.eigh(_tensor_sum(nb, w, vj) / wsum[:, None, None])
            return vec[:, :, 2], np.clip(lam[:, 2] - lam[:, 1], 0.0, 1.0)
        sgn = np.sign(np.einsum("ij,ij->i", vj, np.take(directions, nb.rows, axis=0)))
        sgn[sgn == 0] = 1.0
        acc = nb.row_sum(vj * (w * sgn)[:, None])
        norm = np.linalg.norm(acc, axis=1)
        return acc / np.maximum(norm, 1e-12)[:, None], norm / wsum
    tree = tree or cKDTree(points)
    probe = points[:: max(1, n // 50)]
    typical = float(np.mean([len(g) for g in tree.query_ball_point(probe, radius_m, workers=1)]))
    if typical > 2 * max_neighbours:
        rng = np.random.default_rng(random_state)
        m = max(8, int(n * max_neighbours / typical))
        src = rng.choice(n, min(n, 4 * m), replace=False)
        diff = points[:, None, :] - points[src][None, :, :]
        d2 = np.einsum("nki,nki->nk", diff, diff)
        w = np.where(d2 <= radius_m**2, np.exp(-0.5 * d2 / sigma_m**2), 0.0)
        vj = directions[src][None, :, :]
        sgn = np.sign(directions @ directions[src].T)
    else:
        k = min(max_neighbours, n)
        dist, idx = tree.query(points, k=k, distance_upper_bound=radius_m, workers=1)
        valid = np.isfinite(dist)
        idx = np.where(valid, idx, 0)
        w = np.where(valid, np.exp(-0.5 * (np.where(valid, dist, 0.0) / sigma_m) ** 2), 0.0)
        vj = directions[idx]
        sgn = np.sign(np.einsum("nki,ni->nk", vj, directions))
    return _weighted_orientation(w, np.broadcast_to(vj, (n, w.shape[1], 3)), sgn, mode)


def _weighted_orientation(w, vj, sgn, mode: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    wsum = np.maximum(w.sum(axis=1), 1e-12)
    if mode == "tensor":
        wv = vj * w[..., None]
        M = np.matmul(wv.transpose(0, 2, 1), vj) / wsum[:, None, None]
        lam, vec = np.linalg.eigh(M)
        out = vec[:, :, 2]
        coherence = np.clip(lam[:, 2] - lam[:, 1], 0.0, 1.0)
        return out, coherence
    sgn = np.where(sgn == 0, 1.0, sgn)
    acc = np.matmul((w * sgn)[:, None, :], vj)[:, 0, :]
    norm = np.linalg.norm(acc, axis=1)
    coherence = norm / wsum
    out = acc / np.maximum(norm, 1e-12)[:, None]
    return out, coherence


@single_blas_thread
def compute_vector_field(
    object_points: ArrayLike,
    params: FieldParams | None = None,
    base_normal: ArrayLike | None = None,
    frame_points: ArrayLike | None = None,
) -> VectorField:
    """Scale, working cloud, normals, raw field, smoothed field.

    Parameters
    ----------
    object_points : array-like, shape (n_points, 3)
        The object cloud [m] (``ObjectCloud.points``).
    params : FieldParams, optional
    base_normal : array-like, shape (3,), optional
        Supporting-plane normal (``ObjectCloud.base_normal``) for the sign convention.
    frame_points : array-like, shape (n_frame, 3), optional
        Subset of the cloud for the scale's principal frame and extents (``estimate_scale``).

    Returns
    -------
    VectorField
    """
    params = params or FieldParams()
    pts = check_points(object_points, "object points")
    if len(pts) < 20:
        raise VisionError(
            f"Expected an object cloud of at least 20 points to build the vector field, got "
            f"{len(pts)}; the object is too small or too far for this depth resolution"
        )
    import time

    tm: dict[str, float] = {}
    t0 = time.perf_counter()
    fp = None if frame_points is None else check_points(frame_points, "frame points", min_points=3)
    scale = estimate_scale(pts, params, fp)
    r = scale.radius_m
    t1 = time.perf_counter()
    tm["scale"] = t1 - t0
    spacing = (params.plate_spacing_fraction if scale.plane_like else params.spacing_factor) * r
    W, spacing = working_cloud(pts, spacing, params.max_points)
    if not scale.plane_like and params.plane_like is None and len(W) < 100:
        # r is so large for a pipe that its neighbourhoods hold the whole cloud: a box seen
        # from one side (a drawer mostly hidden by the arm). Handle it as a box.
        scale.plane_like, scale.compact = True, True
        spacing = params.plate_spacing_fraction * r
        W, spacing = working_cloud(pts, spacing, params.max_points)
    if len(W) < 10:
        raise VisionError(f"The working cloud has only {len(W)} points; the object is too small")
    tree = cKDTree(W)
    if scale.plane_like:
        S, seed_spacing, tree_s = W, spacing, tree
    else:
        # seeds: a coarser subset where the field is evaluated; W is the support that is counted
        S, seed_spacing = working_cloud(W, params.seed_spacing_factor * r, params.max_points)
        tree_s = cKDTree(S)
    t2 = time.perf_counter()
    tm["working_cloud"] = t2 - t1
    nb = None
    if scale.plane_like:
        # principal axes of the evenly spaced working cloud (the raw cloud is denser where the
        # camera is closer, which tilts its axes)
        scale.frame, scale.extent = _principal(W)
        if params.method == "rosa":
            normals = estimate_normals(W, tree, params.normal_neighbours)
        else:  # shown only (the plate's field does not use them): computed on first access
            normals = _Deferred(estimate_normals, (W, tree, params.normal_neighbours))
    else:
        nb = Neighbours.query(
            tree, W, params.ball_factor * r, params.max_neighbours, seeds=S, seed_tree=tree_s
        )
        normals = nb.normals(params.normal_neighbours)
    t3 = time.perf_counter()
    tm["neighbours_normals"] = t3 - t2
    if params.method == "rosa":
        if nb is None:
            v, R, d_c = rosa_field(W, normals, scale, params, tree, nb)
        else:
            nrm_w = estimate_normals(W, tree, params.normal_neighbours)
            v, R, d_c = rosa_field(W, nrm_w, scale, params, tree, nb)
    elif scale.plane_like:
        # the per-point field of a plate is shown, never used (the skeleton follows the plate's
        # axis, below): computed on first access of VectorField.directions, from a copy of the
        # scale as it is now (the same values as computing it here)
        ref, alt = _sign_reference(
            scale, None if base_normal is None else np.asarray(base_normal, float)
        )
        frozen = replace(scale, frame=scale.frame.copy(), extent=scale.extent.copy())
        v = _Deferred(_plate_directions, (S, frozen, params, ref, alt))
        R, d_c = float("inf"), params.plate_cut_fraction * r  # what _plate_field returns
    else:
        v, R, d_c = cutting_plane_field(S, normals, scale, params, tree, nb)
    t4 = time.perf_counter()
    tm["cutting_planes"] = t4 - t3
    sigma = (params.plate_sigma_factor if scale.plane_like else params.sigma_factor) * r
    d_s = params.smooth_radius_factor * sigma
    if scale.compact:
        # a box (drawer): near-square faces make the min-inlier cut flip between its sides from
        # frame to frame; its axis of largest second moment (of the evenly spaced working cloud)
        # is stable and runs along its long side
        axis = scale.frame[1 if params.box_axis == "front" else 0]
        if base_normal is not None:
            axis = level_axis(axis, np.asarray(base_normal, float))
        sm = np.broadcast_to(axis, W.shape).copy()
        coh = np.ones(len(W))
    elif scale.plane_like and params.method == "cutting_plane":
        axis = plate_axis(W, scale, params, tree)
        if base_normal is not None:
            axis = align_plate_axis(axis, scale.frame[2], np.asarray(base_normal, float))
        sm = np.broadcast_to(axis, W.shape).copy()
        coh = np.ones(len(W))
    else:
        nb_s = (
            None
            if nb is None
            else Neighbours.query(tree_s, S, d_s, params.max_neighbours // 2, seed_tree=tree_s)
        )
        sm, coh = smooth_field(
            S,
            v,
            sigma,
            d_s,
            tree_s,
            random_state=params.random_state,
            mode=params.smoothing,
            nb=nb_s,
        )
    tm["smoothing"] = time.perf_counter() - t4
    ref, alt = _sign_reference(
        scale, None if base_normal is None else np.asarray(base_normal, float)
    )
    return VectorField(
        points=S,
        normals=normals,
        directions=v if type(v) is _Deferred else orient(v, ref, alt),
        smoothed=orient(sm, ref, alt),
        coherence=coh,
        scale=scale,
        spacing_m=seed_spacing,
        ball_m=R,
        cut_m=d_c,
        sigma_m=sigma,
        smooth_m=d_s,
        support=W,
        support_spacing_m=spacing,
        neighbours=nb,
        timings=tm,
        tree=tree_s,
    )
