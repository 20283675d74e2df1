"""Robot self-filter (as ROS's robot_self_filter / realtime_urdf_filter): remove the points that lie
on the robot's own geometry at its known configuration, padded by the sensor's noise.

Each link's surface samples and their normals (from the URDF, :mod:`artimodel.vision.robot_model`)
are kept in the link frame. For a frame, the points are moved into each link's frame by the
forward kinematics, cut to the link's padded bounding box, and tested against their nearest
surface samples s (normal n):

    h = n . (p - s) (offset along the normal), |(p - s) - h n| (tangential offset)

The tolerances come from the depth sensor when the camera position is known (``view_point``): a
depth camera errs along its ray (axial sigma_z(z), Kinect v1: 1.2 mm + 1.9 mm (z - 0.4 m)^2) far
more than across it (lateral: a pixel or so, ``z / f``). Padding the robot isotropically by the
axial error (what a fixed ``margin_m`` does) makes it fat sideways, where it touches the grasped
object. Here the padding is the sensor's error ellipsoid (half-axes ``a = k sigma_z(z) + e`` along
the ray, ``l = lateral_px z theta_px + e`` across, ``e`` the model error) measured along the
surface normal:

    w_n = sqrt(a^2 cos^2 t + l^2 sin^2 t)      (t: angle between the normal and the ray)

combined with the tangential offset beyond the sample's own patch (its coverage radius
``0.6 * sample_spacing``), which may only be as large as the lateral tolerance:
(h / w_n)^2 + (max(|tangential| - 0.6 spacing, 0) / l)^2 <= 1 (a sharp edge is padded by l);

so a surface facing the camera is padded by the axial noise and the silhouette (grazing surface)
by the lateral noise only. Without a view point the padding is isotropic: w_n = margin_m.

**Two hypotheses for the padded points that touch the object.** Where the arm grasps, the
object's surface lies within the padding of the arm (phone_arm at the grasp onset: the holder
against link 7, 2.3 % of its visible surface within 9 mm of the arm, 0.7 % within 4 mm; the
padding alone took 1.5 % of it, points 2-9 mm off link 7 beside its silhouette, none a mixed
pixel). The padding only says that such a point *may* be robot. A padded point with at least
``OBJECT_MIN_NEIGHBOURS`` kept points within ``object_radius_m`` (2 cm) may as well lie on the
surface those continue: their local plane (nearest ``OBJECT_NEIGHBOURS``, least-variance
direction; not when they form a line). Its offset h_o from that plane is normalised as the
robot's, by the sensor's ellipsoid along the plane's normal (without the model error e: object
and point come from the same sensor) widened by 3 standard deviations of the neighbours about
the plane (noise, curvature), and the point goes to the nearer hypothesis in these noise units:
object when (h_o / w_o)^2 < the robot test's value above (its least over every link's
candidate samples), the likelihood ratio of the two Gaussians when their spreads are alike.
Points deep in the arm have no kept neighbours and are not weighed. Without a view point there
is no noise model to weigh them by, and the padding alone decides (the isotropic fallback is
unchanged).

Measured against the simulator's mask (Kinect noise, seeds 0-4, every point of the frame; the
report of issue 3): phone_arm at the grasp onset loses 0.4-0.6 % of the holder (1.4-1.5 % with
the padding alone; through ``object_cloud_from_depth``'s image path 0.7 % at most), opened
0.1 %; car_door, drawer, tap, cabinet_door and dishwasher at their grasp onset <= 0.03 %; the
arm removed >= 99.5 % everywhere (the points given away are mostly the arm's base where it
stands on the floor, and the floor's own points). The robot test alone is ~20 % faster than
before (two passes, small links first); with the hypothesis the filter takes about what it did.

The candidate samples of a point are found without a KD-tree: each link carries a grid (cells of
the sample spacing, padded by ``GRID_PAD_M``) holding the nearest sample of every cell (an exact
Euclidean distance transform, built once per model); a point is tested against the nearest
samples of its cell and of the cell's 6 face neighbours. That is a few array lookups per point
near the robot, ~10x cheaper than a KD-tree query. Every link's cell sample is tried first and
the 6 neighbour cells only for the points no link took (in one batch per link); the object
hypothesis's KD-tree holds only the kept points near the arm and is asked only for the robot
points in cells with enough of them around.

**numba.** With numba importable (and ``USE_NUMBA`` True, ``ARTIMODEL_NO_NUMBA`` unset) the same
steps run in a few compiled calls (:mod:`artimodel.vision._numba_robot`) instead of ~15 numpy
calls per link and pass: the points in the robot's box with their rays and tolerances; every
link's box points moved into its frame (still numpy matmuls, one per link); both passes of the
robot test; the object hypothesis's cell prefilter; the best over every link. The masks are
bit-identical to the numpy code's (the same floating-point operations in the same order; checked
by tests/vision/test_vision_robot_numba.py and on the cached simulated recordings of issue 3);
the object hypothesis's plane fit runs as one kernel too (``object_plane``: the k nearest kept
points by a sweep instead of the KD-tree, their plane by a 3 x 3 Jacobi solver instead of
LAPACK: its offsets agree to ~1e-12 and only their comparison with the robot score is used, so
the masks are the same; ~1 ms less per arm frame). Per-pose constants (the
stacked boxes, link origins and rotations, the pass-1 order) are cached with the pose, per-model
ones (the stacked grids) with the links. On the image path's three calls per frame (car_door,
phone_arm grasp frames, ~100-1800 points each) the filter takes ~0.3-0.5 ms per call instead of
~1.6 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..validation import check_points
from ._numba_modules import numba_module
from ._threads import single_blas_thread
from .robot_model import RobotModel, RobotPose

__all__ = ["SelfFilterParams", "robot_point_mask"]


@dataclass(frozen=True)
class SelfFilterParams:
    """Parameters of the robot self-filter.

    Attributes
    ----------
    margin_m : float
        Isotropic padding [m] around the robot's surface, used when the camera position is not
        given (``view_point=None``). 1 cm: covers 3 sigma of Kinect depth noise up to ~1.6 m
        (the former default, 2 cm on 1 cm voxels, lost up to 7 % of a grasped object).
        Any tolerance is capped at ``GRID_PAD_M`` (5 cm), the reach of the lookup grids.
    model_error_m : float
        Error of the robot model itself [m] (mesh vs. real arm, joint encoders, base and camera
        calibration), added to both sensor tolerances. 2 mm (exact in simulation; a real
        arm-camera calibration needs its own figure here).
    axial_sigmas : float
        Axial tolerance in standard deviations of the depth noise (``sigma_z``).
    sigma_z : tuple of 3 floats
        (s0 [m], s2 [1/m], z0 [m]) of the axial noise model sigma_z(z) = s0 + s2 (z - z0)^2
        (Kinect v1, Nguyen et al. 2012: 1.2e-3, 1.9e-3, 0.4).
    lateral_px : float
        Lateral tolerance [pixels]. The Kinect reads a pixel's depth from up to a pixel or two
        away (lateral sigma ~0.8 px): a point stays on its own ray but may carry the depth of
        its neighbour, i.e. it lies up to ~1 pixel footprint (``z / f``) beside the surface it
        came from at the robot's silhouette. 1 px covers the one-pixel mix (94 % of reads per
        axis); on simulated frames it removes >= 99.7 % of the arm.
    pixel_angle_rad : float
        Angle of one pixel [rad] (1 / focal length in pixels; Kinect v1: 1 / 580).
    object_radius_m : float
        Radius [m] of the neighbourhood whose kept points give a padded point its object
        hypothesis (their local plane; see the module docstring). It must reach past the
        padding across the contact (5-14 mm at 1.6 m) by a patch: 2 cm (the phone_arm grasp
        onset loses 1.5 % of the holder without, max 1.2 / 0.8 / 0.6 / 0.6 % with 1 / 1.5 / 2 /
        3 cm). Only with a view point (the hypotheses are weighed by the sensor's noise); 0
        switches it off (the padding alone decides).
    """

    margin_m: float = 0.01
    model_error_m: float = 0.002
    axial_sigmas: float = 3.0
    sigma_z: tuple[float, float, float] = (1.2e-3, 1.9e-3, 0.4)
    lateral_px: float = 1.0
    pixel_angle_rad: float = 1.0 / 580.0
    object_radius_m: float = 0.02

    def __post_init__(self) -> None:
        if not self.margin_m > 0:
            raise InputError(f"Expected a positive self-filter margin_m [m], got {self.margin_m!r}")
        for name in (
            "model_error_m",
            "axial_sigmas",
            "lateral_px",
            "pixel_angle_rad",
            "object_radius_m",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise InputError(f"Expected a non-negative self-filter {name}, got {v!r}")

    def tolerances(self, rng_m: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """Axial and lateral tolerance [m] at camera ranges ``rng_m``, shape (n,) each."""
        s0, s2, z0 = self.sigma_z
        a = self.axial_sigmas * (s0 + s2 * (rng_m - z0) ** 2) + self.model_error_m
        lat = self.lateral_px * self.pixel_angle_rad * rng_m + self.model_error_m
        return a, lat


@dataclass(eq=False)
class _Link:
    """One link's samples and a nearest-sample lookup grid in the link frame.

    ``nearest[cell]`` is the sample nearest to the cell (the representative, the sample closest
    to its cell's centre, of the nearest occupied cell: an exact Euclidean distance transform on
    the grid), so a point's candidate surface sample costs one array lookup instead of a KD-tree
    query. Points outside the grid (farther than ``pad`` from the link's samples) are not robot.
    """

    name: str
    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    lo: NDArray[np.float64]  # samples' box
    hi: NDArray[np.float64]
    origin: NDArray[np.float64]  # grid corner
    cell: float
    dims: NDArray[np.int64]
    nearest: NDArray[np.int32]  # (prod(dims),)
    pn: NDArray[np.float64] | None = None  # (n, 6): points and normals side by side

    def __post_init__(self) -> None:
        if self.pn is None:  # one np.take fetches a candidate's sample and normal
            self.pn = np.ascontiguousarray(np.hstack([self.points, self.normals]))


#: Padding of the lookup grids [m]: the largest tolerance the filter can apply (3 sigma of Kinect
#: depth noise reaches it at ~3.2 m).
GRID_PAD_M = 0.05

_LINKS: dict[int, tuple[RobotModel, list[_Link]]] = {}


def _build_link(name: str, p: NDArray, n: NDArray, cell: float) -> _Link:
    from scipy.ndimage import distance_transform_edt

    lo, hi = p.min(axis=0), p.max(axis=0)
    origin = lo - GRID_PAD_M
    dims = np.ceil((hi + GRID_PAD_M - origin) / cell).astype(np.int64) + 1
    c = np.floor((p - origin) / cell).astype(np.int64)
    flat = np.ravel_multi_index(c.T, dims)
    centre = origin + (c + 0.5) * cell
    d2 = np.einsum("ij,ij->i", p - centre, p - centre)
    order = np.lexsort((d2, flat))
    first = np.ones(len(order), dtype=bool)
    first[1:] = flat[order][1:] != flat[order][:-1]
    rep = np.full(int(np.prod(dims)), -1, dtype=np.int64)
    rep[flat[order][first]] = order[first]
    free = np.ones(tuple(dims), dtype=bool)
    free.reshape(-1)[flat] = False
    ind = distance_transform_edt(free, return_distances=False, return_indices=True)
    near_flat = np.ravel_multi_index(tuple(ind.reshape(3, -1)), dims)
    return _Link(name, p, n, lo, hi, origin, cell, dims, rep[near_flat].astype(np.int32))


def _links(model: RobotModel) -> list[_Link]:
    key = id(model)
    hit = _LINKS.get(key)
    if hit is None or hit[0] is not model:
        out = []
        cell = max(float(model.sample_spacing), 0.002)
        for name, p in model.link_points.items():
            n = model.link_normals.get(name)
            if n is None or len(n) != len(p):  # a model built by hand, without normals
                n = np.zeros_like(p)
            out.append(_build_link(name, p, n, cell))
        _LINKS[key] = hit = (model, out)
    return hit[1]


#: Whether the numba kernels (:mod:`artimodel.vision._numba_robot`) are used when numba is
#: importable (False: the numpy code; ``ARTIMODEL_NO_NUMBA=1`` does the same).
USE_NUMBA = True


def get_robot_kernels():
    """The numba kernels of the self-filter (the module :mod:`artimodel.vision._numba_robot`,
    imported on the first call), or None when numba is missing, ``ARTIMODEL_NO_NUMBA=1`` is set
    or ``USE_NUMBA`` is False."""
    return numba_module("_numba_robot") if USE_NUMBA else None


_STACKED: dict[int, tuple[list[_Link], dict]] = {}


def _stacked(links: list[_Link]) -> dict:
    """Every link's grid constants side by side (the numba kernels' inputs), built once per
    link list (i.e. per model)."""
    key = id(links)
    hit = _STACKED.get(key)
    if hit is None or hit[0] is not links:
        sizes = np.array([len(link.nearest) for link in links], dtype=np.int64)
        n_s = np.array([len(link.pn) for link in links], dtype=np.int64)
        s_off = np.concatenate([[0], np.cumsum(n_s)[:-1]]).astype(np.int64)
        dims = np.array([link.dims for link in links], dtype=np.int64).reshape(-1, 3)
        st = {
            "origin": np.array([link.origin for link in links], dtype=np.float64).reshape(-1, 3),
            "inv_cell": np.array([1.0 / link.cell for link in links], dtype=np.float64),
            "cell": np.array([link.cell for link in links], dtype=np.float64),
            "dims": dims,
            "strides": np.stack([dims[:, 1] * dims[:, 2], dims[:, 2], np.ones_like(dims[:, 2])], 1),
            "near_off": np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
            # sample indices into the stacked pn
            "nearest": np.concatenate(
                [link.nearest.astype(np.int64) + o for link, o in zip(links, s_off, strict=True)]
                or [np.zeros(0, dtype=np.int64)]
            ),
            "pn": np.ascontiguousarray(
                np.vstack([link.pn for link in links]) if links else np.zeros((0, 6))
            ),
        }
        st["grid"] = tuple(
            st[k]
            for k in ("origin", "inv_cell", "cell", "dims", "strides", "near_off", "nearest", "pn")
        )
        if len(_STACKED) >= 4:
            _STACKED.clear()
        _STACKED[key] = hit = (links, st)
    return hit[1]


_NEIGHBOURS = np.array(
    [[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
)


def _test_link(
    local: NDArray[np.float64],
    rays: NDArray[np.float64] | None,
    a: NDArray[np.float64] | float,
    lat: NDArray[np.float64] | float,
    link: _Link,
    t_pad: float,
    neighbours: bool = False,
) -> tuple[NDArray[np.int64], NDArray[np.bool_], NDArray, NDArray, NDArray[np.bool_]]:
    """Robot test of points in the link frame against their candidate samples.

    The candidates of a point: the nearest sample of its grid cell and, with ``neighbours``,
    those of the cell's 6 face neighbours; the point is robot when one of them passes (see the
    module docstring). Points outside the grid (farther than ``GRID_PAD_M`` from the link's
    samples) are not tested.

    Returns
    -------
    idx : ndarray, shape (m,), int
        The points inside the grid (indices into ``local``); the arrays below are theirs.
    hit : ndarray, shape (m,), bool
    score : ndarray, shape (m,)
        Least squared normalised distance (h / w_n)^2 + (excess / l)^2 over the candidates
        tested (nan for zero tolerances): <= 1 where ``hit``.
    near_d2 : ndarray, shape (m,)
        Squared distance to the cell's nearest sample: within ~1.8 cells of the distance to
        the link's surface.
    maybe : ndarray, shape (m,), bool
        Not hit, but near enough that a neighbour cell's sample may pass (always False with
        ``neighbours``).
    """
    # (np.take and per-column tests: fancy indexing of (n, 3) arrays and axis-1 reductions of
    # (n, 3) masks are several times slower on this numpy)
    # (truncation is the floor for the cells >= 1 that are tested; the others are outside)
    c = ((local - link.origin) * (1.0 / link.cell)).astype(np.int64)
    c0, c1, c2 = c[:, 0], c[:, 1], c[:, 2]
    hi_c = link.dims - 2
    ok = (c0 >= 1) & (c0 <= hi_c[0])
    ok &= (c1 >= 1) & (c1 <= hi_c[1])
    ok &= (c2 >= 1) & (c2 <= hi_c[2])
    idx = np.flatnonzero(ok)
    strides = np.array([link.dims[1] * link.dims[2], link.dims[2], 1])
    flat = c0 * strides[0] + c1 * strides[1] + c2
    if len(idx) < len(local):
        flat = np.take(flat, idx)
        local = np.take(local, idx, axis=0)
        rays = np.take(rays, idx, axis=0) if rays is not None else None
        a = a if np.isscalar(a) else np.take(a, idx)
        lat = lat if np.isscalar(lat) else np.take(lat, idx)

    def test(j, local, rays, a, lat):
        pn = np.take(link.pn, j, axis=0)
        diff = local - pn[:, :3]
        nrm = pn[:, 3:]
        h = np.einsum("ij,ij->i", diff, nrm)
        d2 = np.einsum("ij,ij->i", diff, diff)
        if rays is None:
            wn = a
        else:
            c2 = np.einsum("ij,ij->i", rays, nrm) ** 2
            wn = np.sqrt(a * a * c2 + lat * lat * (1.0 - c2))
        # beyond the sample's own patch (t_pad) the point may slide sideways by the lateral
        # tolerance only: an ellipse in (normal offset, tangential excess)
        excess = np.maximum(np.sqrt(np.maximum(d2 - h * h, 0.0)) - t_pad, 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):  # zero tolerances: nan, fails
            q = (h / wn) ** 2 + (excess / lat) ** 2
        return q, d2, wn

    if neighbours:  # all 7 candidates in one batch (few points: the call overhead dominates)
        k = len(_NEIGHBOURS)
        j = link.nearest[(flat[:, None] + (_NEIGHBOURS @ strides)[None, :]).reshape(-1)]

        def rep(x):
            return x if x is None or np.isscalar(x) else np.repeat(x, k, axis=0)

        q, d2, _ = test(j, rep(local), rep(rays), rep(a), rep(lat))
        q = np.fmin.reduce(q.reshape(-1, k), axis=1)
        d2 = d2[::k]
        hit = q <= 1.0
        maybe = np.zeros(len(idx), dtype=bool)
    else:
        q, d2, wn = test(link.nearest[flat], local, rays, a, lat)
        hit = q <= 1.0
        # the cell's nearest sample is within ~1.8 cells of the point's nearest: beyond the
        # largest tolerance by more than that, no sample can pass
        reach = np.sqrt(np.maximum(wn, a) ** 2 + (lat + t_pad) ** 2) + 1.8 * link.cell
        maybe = ~hit & (d2 <= reach * reach)
    return idx, hit, q, d2, maybe


#: Kept neighbours of a padded point that make its object hypothesis's plane (the nearest,
#: within ``SelfFilterParams.object_radius_m``), and the fewest that make one.
OBJECT_NEIGHBOURS = 24
OBJECT_MIN_NEIGHBOURS = 6


def _object_hypothesis(
    sub: NDArray[np.float64],
    hit: NDArray[np.bool_],
    kept: NDArray[np.bool_],
    tol: tuple[NDArray[np.float64], NDArray[np.float64]],
    rays_w: NDArray[np.float64],
    model_error_m: float,
    radius: float,
    lo: NDArray[np.float64],
    cols: tuple[NDArray[np.float64], ...],
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The object hypothesis of the robot points that have kept neighbours.

    A point within the robot's padding that has at least ``OBJECT_MIN_NEIGHBOURS`` kept (not
    robot) points within ``radius`` is ambiguous: on the robot, off by the sensor's
    error, or on the surface its kept neighbours continue. That surface is their local plane
    (the least-variance direction of the nearest ``OBJECT_NEIGHBOURS``, when they spread in
    two directions: a line of points leaves the plane free to turn); the point's offset ``h``
    from it is normalised by the sensor's error ellipsoid along the plane's normal (as the
    robot's padding, without the model error ``e``: object and point are seen by the same
    sensor) widened by the plane's spread (3 standard deviations of the neighbours about it:
    their noise and curvature).

    Parameters
    ----------
    sub : ndarray, shape (n, 3)
    hit : ndarray, shape (n,), bool
        Robot test of ``sub``.
    kept : ndarray, shape (n,), bool
        The points that may neighbour a robot point (not robot, near the robot).
    tol : (ndarray, ndarray), shape (n,) each
        Axial and lateral tolerance of every point (``SelfFilterParams.tolerances``).
    rays_w : ndarray, shape (n, 3)
        Unit viewing ray of every point.
    model_error_m : float
    radius : float
        ``SelfFilterParams.object_radius_m``.
    lo : ndarray, shape (3,)
        A lower corner of ``sub`` (for the cell keys).
    cols : tuple of 3 ndarrays, shape (n,)
        The coordinates of ``sub``, each contiguous.

    Returns
    -------
    cand : ndarray, shape (m,), int
        Robot points (indices into ``sub``) with an object hypothesis.
    d2_obj : ndarray, shape (m,)
        Their squared normalised offset ``(h / w_obj)^2`` from the object's surface.
    """

    none = (np.zeros(0, dtype=np.int64), np.zeros(0))
    kept = np.flatnonzero(kept & ~hit)
    if len(kept) < OBJECT_MIN_NEIGHBOURS or not hit.any():
        return none
    # robot points with at least OBJECT_MIN_NEIGHBOURS kept points in the 27 cells around
    # theirs (cells of the radius: a superset of those with as many within the radius)
    cell = radius
    base = np.floor(lo / cell).astype(np.int64) - 1
    kc = np.floor(np.take(sub, kept, axis=0) / cell).astype(np.int64) - base
    # cells per axis: the kept cells and their neighbours (the robot points are cut to their
    # box below, so that no key aliases)
    m = int(kc.max()) + 2
    kkey, kcnt = np.unique((kc[:, 0] * m + kc[:, 1]) * m + kc[:, 2], return_counts=True)
    off = np.array(
        [(i * m + j) * m + k for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]
    )
    keys, inv = np.unique((kkey[:, None] + off[None, :]).reshape(-1), return_inverse=True)
    keys = keys[np.bincount(inv.reshape(-1), np.repeat(kcnt, len(off))) >= OBJECT_MIN_NEIGHBOURS]
    if len(keys) == 0:
        return none
    # the robot points in the box of those cells, then their cells
    kz, kxy = keys % m, keys // m
    ky, kx = kxy % m, kxy // m
    blo = (np.array([kx.min(), ky.min(), kz.min()]) + base) * cell
    bhi = (np.array([kx.max(), ky.max(), kz.max()]) + base + 1) * cell
    inb = hit.copy()
    for k in range(3):
        inb &= (cols[k] >= blo[k]) & (cols[k] < bhi[k])
    robot = np.flatnonzero(inb)
    if len(robot) == 0:
        return none
    rc = np.floor(np.take(sub, robot, axis=0) / cell).astype(np.int64) - base
    rkey = (rc[:, 0] * m + rc[:, 1]) * m + rc[:, 2]
    pos = np.minimum(np.searchsorted(keys, rkey), len(keys) - 1)
    cand = np.compress(keys[pos] == rkey, robot)
    if len(cand) == 0:
        return none
    return _object_plane(sub, kept, cand, tol, rays_w, model_error_m, radius)


def _object_plane(sub, kept, cand, tol, rays_w, model_error_m, radius):
    """``_object_hypothesis`` after its cell prefilter: the kept points ``kept``' local plane
    around the robot points ``cand`` (indices into ``sub``) and their normalised offsets."""
    from scipy.spatial import cKDTree

    none = (np.zeros(0, dtype=np.int64), np.zeros(0))
    K = np.take(sub, kept, axis=0)
    tree = cKDTree(K, balanced_tree=False, compact_nodes=False)  # (faster to build)
    P = np.take(sub, cand, axis=0)
    d, j = tree.query(P, k=OBJECT_NEIGHBOURS, distance_upper_bound=radius)
    valid = np.isfinite(d)
    cnt = valid.sum(axis=1)
    ok = np.flatnonzero(cnt >= OBJECT_MIN_NEIGHBOURS)
    if len(ok) == 0:
        return none
    if len(ok) < len(cand):
        cand, P, j, valid, cnt = cand[ok], P[ok], j[ok], valid[ok], cnt[ok]
    nb = np.take(K, np.where(valid, j, 0), axis=0)  # (m, k, 3)
    w = valid.astype(np.float64)
    mu = np.einsum("mk,mkd->md", w, nb) / cnt[:, None]
    dev = (nb - mu[:, None, :]) * w[:, :, None]
    cov = np.einsum("mki,mkj->mij", dev, dev) / cnt[:, None, None]
    lam, vec = np.linalg.eigh(cov)  # ascending
    nrm = vec[:, :, 0]
    h = np.einsum("md,md->m", P - mu, nrm)
    ax = np.take(tol[0], cand) - model_error_m
    lt = np.take(tol[1], cand) - model_error_m
    c2 = np.einsum("md,md->m", np.take(rays_w, cand, axis=0), nrm) ** 2
    w2 = ax * ax * c2 + lt * lt * (1.0 - c2) + 9.0 * lam[:, 0]
    surface = lam[:, 1] >= lam[:, 2] / 16.0
    cand, h, w2 = cand[surface], h[surface], w2[surface]
    with np.errstate(divide="ignore", invalid="ignore"):
        return cand, h * h / w2


def _mask(
    pts: NDArray[np.float64],
    robot: RobotPose,
    params: SelfFilterParams,
    view_point: NDArray[np.float64] | None,
) -> NDArray[np.bool_]:
    """The robot test of every point (see the module docstring), shape (n,) bool."""
    n = len(pts)
    is_robot = np.zeros(n, dtype=bool)
    links = _links(robot.model)
    if n == 0 or not links:
        return is_robot
    kern = get_robot_kernels()
    if kern is not None:
        return _mask_numba(kern, pts, robot, links, params, view_point)
    Ts, boxes = pose_boxes(robot, links)
    glo = np.min([b[0] for b in boxes], axis=0) - GRID_PAD_M
    ghi = np.max([b[1] for b in boxes], axis=0) + GRID_PAD_M
    # one coordinate at a time on the survivors (most points fail the first test)
    col = pts[:, 0]
    near = np.flatnonzero((col >= glo[0]) & (col <= ghi[0]))
    for k in (1, 2):
        col = np.take(pts[:, k], near)
        near = np.compress((col >= glo[k]) & (col <= ghi[k]), near)
    if len(near) == 0:
        return is_robot
    sub = np.take(pts, near, axis=0)
    sx, sy, sz = (np.ascontiguousarray(sub[:, k]) for k in range(3))
    t_pad = 0.6 * robot.model.sample_spacing
    rays_w, tol = None, None
    if view_point is not None:
        rel = sub - view_point
        rng_m = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        rays_w = rel / np.maximum(rng_m, 1e-9)[:, None]
        a_all, lat_all = tol = params.tolerances(rng_m)
    # a robot point lies within sqrt(w^2 + (l + t_pad)^2) of a sample (w, l: the largest
    # tolerances): the link boxes are padded by that (at most the grids' GRID_PAD_M). The
    # kept points that may neighbour one (the object hypothesis) are sought among the points
    # those boxes hold, within object_radius_m more of a sample (the cell's sample: it
    # overestimates the distance by up to ~1.8 cells)
    widest = params.margin_m if tol is None else float(np.max(np.maximum(a_all, lat_all)))
    pad = min(float(np.hypot(widest, widest + t_pad)), GRID_PAD_M)
    hypothesis = tol is not None and params.object_radius_m > 0
    reach = pad + params.object_radius_m + 1.8 * links[0].cell
    hit = np.zeros(len(sub), dtype=bool)
    score = np.full(len(sub), np.inf)
    close = np.zeros(len(sub), dtype=bool)
    todo = []  # per link: points whose cell sample fails but a neighbour cell's may pass

    def run(link, cand, neighbours):
        T = Ts[link.name]
        R, t = T[:3, :3], T[:3, 3]
        local = (np.take(sub, cand, axis=0) - t) @ R  # world -> link: R^T (p - t)
        if view_point is None:
            m = params.margin_m
            return _test_link(local, None, m, m, link, t_pad, neighbours)
        rays_c = np.take(rays_w, cand, axis=0) @ R
        a, lat = np.take(a_all, cand), np.take(lat_all, cand)
        return _test_link(local, rays_c, a, lat, link, t_pad, neighbours)

    # pass 1: every link, the cell's sample only (most robot points pass there, so that the
    # 6 neighbour cells are tried only for the points that no link's cell sample takes); the
    # small links first: their boxes lie in those of the long links they hang on, whose own
    # points seldom lie in theirs
    vol = [float(np.prod(bhi - blo)) for blo, bhi in boxes]
    for k in np.argsort(vol, kind="stable"):
        link, (blo, bhi) = links[k], boxes[k]
        blo, bhi = blo - pad, bhi + pad
        # one coordinate on all, the others on the survivors
        cand = np.flatnonzero((sx >= blo[0]) & (sx <= bhi[0]) & ~hit)
        y, z = np.take(sy, cand), np.take(sz, cand)
        cand = np.compress((y >= blo[1]) & (y <= bhi[1]) & (z >= blo[2]) & (z <= bhi[2]), cand)
        if len(cand) == 0:
            continue
        idx, ins, q, d2, maybe = run(link, cand, False)
        cand = np.take(cand, idx)
        got = np.compress(ins, cand)
        hit[got] = True
        score[got] = np.compress(ins, q)
        close[np.compress(d2 <= reach * reach, cand)] = True
        todo.append((link, np.compress(maybe, cand)))
    # pass 2: the neighbour cells' samples
    for link, cand in todo:
        cand = np.compress(~np.take(hit, cand), cand)
        if len(cand) == 0:
            continue
        idx, ins, q, _, _ = run(link, cand, True)
        got = np.compress(ins, np.take(cand, idx))
        hit[got] = True
        score[got] = np.compress(ins, q)
    if hypothesis:  # (it needs the sensor's noise model: a view point)
        cand, d2_obj = _object_hypothesis(
            sub,
            hit,
            close,
            tol,
            rays_w,
            params.model_error_m,
            params.object_radius_m,
            glo,
            (sx, sy, sz),
        )
        # the nearer hypothesis in noise units: object where it is nearer than the (first
        # passing) robot sample, then against the robot's best sample over every link
        win = np.take(score, cand) > d2_obj
        cand, d2_obj = cand[win], d2_obj[win]
        if len(cand):
            best = np.full(len(cand), np.inf)
            P = np.take(sub, cand, axis=0)
            for link, (blo, bhi) in zip(links, boxes, strict=True):
                inb = np.flatnonzero(np.all((blo - pad <= P) & (bhi + pad >= P), axis=1))
                if len(inb):
                    idx, _, q, _, _ = run(link, np.take(cand, inb), True)
                    best[inb[idx]] = np.fmin(best[inb[idx]], q)
            hit[cand[best > d2_obj]] = False
    is_robot[near[hit]] = True
    return is_robot


def _mask_numba(
    kern,
    pts: NDArray[np.float64],
    robot: RobotPose,
    links: list,
    params: SelfFilterParams,
    view_point: NDArray[np.float64] | None,
) -> NDArray[np.bool_]:
    """:func:`_mask` with the numba kernels (:mod:`artimodel.vision._numba_robot`) for ``pts``
    (at least one) and the robot's ``links`` (at least one): the same steps, the same
    floating-point operations (bit-identical masks), in a few compiled calls."""
    n = len(pts)
    is_robot = np.zeros(n, dtype=bool)
    Ts, pa = _pose_arrays(robot, links)
    glo, ghi = pa["glo"], pa["ghi"]
    # the points in the robot's box, their rays and tolerances (SelfFilterParams.tolerances)
    s0, s2, z0 = (float(v) for v in params.sigma_z)
    near, sub, rays_w, a_all, lat_all, widest = kern.prelude(
        pts,
        glo,
        ghi,
        _NO_VP if view_point is None else view_point,
        float(params.axial_sigmas),
        s0,
        s2,
        z0,
        float(params.lateral_px * params.pixel_angle_rad),
        float(params.model_error_m),
    )
    if len(near) == 0:
        return is_robot
    t_pad = 0.6 * robot.model.sample_spacing
    rays_w, tol = (None, None) if view_point is None else (rays_w, (a_all, lat_all))
    widest = params.margin_m if tol is None else float(widest)
    pad = min(float(np.hypot(widest, widest + t_pad)), GRID_PAD_M)
    hypothesis = tol is not None and params.object_radius_m > 0
    reach = pad + params.object_radius_m + 1.8 * links[0].cell
    # every link's box points in its frame (numpy matmuls, as the numpy path's)
    pidx, seg, D, Rg = kern.gather_boxes(
        sub, _NO_RAYS if rays_w is None else rays_w, pa["lo"] - pad, pa["hi"] + pad, pa["t"]
    )
    local = np.empty_like(D)
    rays_l = np.empty_like(Rg)
    for k, R in enumerate(pa["R"]):
        s0, s1 = seg[k], seg[k + 1]
        if s1 > s0:
            np.matmul(D[s0:s1], R, out=local[s0:s1])  # world -> link: R^T (p - t)
            if rays_w is not None:
                np.matmul(Rg[s0:s1], R, out=rays_l[s0:s1])
    if tol is None:
        a = lat = np.full(len(sub), float(params.margin_m))
    else:
        a, lat = a_all, lat_all
    st = _stacked(links)
    rows = (local, rays_l, pidx, seg)
    hit, score, close = kern.robot_test(
        len(sub), *rows, pa["order"], a, lat, *st["grid"], t_pad, reach
    )
    if hypothesis:
        kept, cand = kern.hypothesis_candidates(
            sub, hit, close, glo, params.object_radius_m, OBJECT_MIN_NEIGHBOURS
        )
        if len(cand):
            # the kept points' local planes: brute-force sweep and 3 x 3 Jacobi in one
            # compiled pass (no KD-tree; the same decisions, see the kernel)
            cand, d2_obj = kern.object_plane(
                sub,
                kept,
                cand,
                tol[0],
                tol[1],
                rays_w,
                float(params.model_error_m),
                float(params.object_radius_m),
                OBJECT_NEIGHBOURS,
                OBJECT_MIN_NEIGHBOURS,
            )
            win = np.take(score, cand) > d2_obj
            cand, d2_obj = cand[win], d2_obj[win]
            if len(cand):
                g = st["grid"]
                best = kern.best_over_links(
                    cand, len(sub), *rows, a, lat, g[0], g[1], *g[3:], t_pad
                )
                hit[cand[best > d2_obj]] = False
    is_robot[near[hit]] = True
    return is_robot


_NO_RAYS = np.zeros((0, 3))
_NO_VP = np.zeros(0)


@single_blas_thread
def robot_point_mask(
    points_world: ArrayLike,
    robot: RobotPose,
    params: SelfFilterParams | None = None,
    view_point: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """Which points lie on the robot (see the module docstring for the test).

    Parameters
    ----------
    points_world : array-like, shape (n_points, 3)
    robot : RobotPose
        Model, joint positions and base pose of this frame.
    params : SelfFilterParams, optional
    view_point : array-like, shape (3,), optional
        Camera position in the world (``T_cam2world[:3, 3]``): the padding follows the depth
        sensor's noise at each point's range and viewing angle. Without it, ``margin_m`` all
        round.

    Returns
    -------
    is_robot : ndarray, shape (n_points,), bool
    """
    params = params or SelfFilterParams()
    pts = check_points(points_world, "points")
    if not isinstance(robot, RobotPose):
        raise InputError(f"Expected robot as a RobotPose, got {type(robot).__name__}")
    vp = check_view_point(view_point)
    return _mask(pts, robot, params, vp)


def check_view_point(view_point: ArrayLike | None) -> NDArray[np.float64] | None:
    """The camera position as an ndarray, shape (3,), or None; InputError when malformed."""
    if view_point is None:
        return None
    vp = np.asarray(view_point, dtype=np.float64).reshape(-1)
    if vp.shape != (3,) or not np.all(np.isfinite(vp)):
        raise InputError(
            f"Expected view_point as 3 finite coordinates (the camera position, "
            f"T_cam2world[:3, 3]), got {np.asarray(view_point).tolist()!r}"
        )
    return vp


_POSES: dict[tuple, tuple] = {}


def pose_boxes(robot: RobotPose, links: list[_Link]) -> tuple[dict, list]:
    """Link transforms and world boxes of a robot pose (forward kinematics, ~0.4 ms), cached
    for the last few poses: one frame tests its samples and then its pixels at the same pose.

    Returns
    -------
    Ts : dict of str to ndarray, shape (4, 4)
    boxes : list of (lo, hi) ndarrays, shape (3,)
    """
    key = (id(robot.model), robot.joint_positions.tobytes(), robot.T_base2world.tobytes())
    hit = _POSES.get(key)
    if hit is None or hit[0] is not robot.model or hit[1] is not links:
        Ts = robot.model.link_transforms(robot.joint_positions, robot.T_base2world)
        hit = (robot.model, links, Ts, _world_boxes(links, Ts))
        if len(_POSES) >= 8:
            _POSES.clear()
        _POSES[key] = hit
    return hit[2], hit[3]


def _pose_arrays(robot: RobotPose, links: list[_Link]) -> tuple[dict, dict]:
    """:func:`pose_boxes` and what the kernels need of the pose (cached with it): the boxes
    stacked (``lo``, ``hi``: (L, 3)), their union padded by ``GRID_PAD_M`` (``glo``, ``ghi``),
    the link origins ``t`` (L, 3) and rotations ``R`` (list of (3, 3) views, as the numpy
    path's) and the links in the order of pass 1 (``order``: by box volume, stable)."""
    Ts, boxes = pose_boxes(robot, links)
    key = (id(robot.model), robot.joint_positions.tobytes(), robot.T_base2world.tobytes())
    hit = _POSES[key]
    if len(hit) < 5:
        vol = [float(np.prod(bhi - blo)) for blo, bhi in boxes]
        pa = {
            "glo": np.min([b[0] for b in boxes], axis=0) - GRID_PAD_M,
            "ghi": np.max([b[1] for b in boxes], axis=0) + GRID_PAD_M,
            "lo": np.array([b[0] for b in boxes]).reshape(-1, 3),
            "hi": np.array([b[1] for b in boxes]).reshape(-1, 3),
            "t": np.array([Ts[link.name][:3, 3] for link in links]).reshape(-1, 3),
            "R": [Ts[link.name][:3, :3] for link in links],
            "order": np.argsort(vol, kind="stable").astype(np.int64),
        }
        _POSES[key] = hit = (*hit, pa)
    return Ts, hit[4]


#: The corners of every link's sample box (link frame, (8, 3)), by id of the link.
_CORNERS: dict[int, tuple[_Link, NDArray[np.float64]]] = {}


def _world_boxes(
    links: list[_Link], Ts: dict[str, NDArray[np.float64]]
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """World axis-aligned box of every link's samples, unpadded."""
    out = []
    for link in links:
        T = Ts[link.name]
        corners = _CORNERS.get(id(link))
        if corners is None or corners[0] is not link:
            c = np.array(
                [
                    [x, y, z]
                    for x in (link.lo[0], link.hi[0])
                    for y in (link.lo[1], link.hi[1])
                    for z in (link.lo[2], link.hi[2])
                ]
            )
            if len(_CORNERS) >= 64:
                _CORNERS.clear()
            _CORNERS[id(link)] = corners = (link, c)
        wc = corners[1] @ T[:3, :3].T + T[:3, 3]
        out.append((wc.min(axis=0), wc.max(axis=0)))
    return out
