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

Measured on simulated phone_arm frames (the arm grasps the small holder; numbers in
the report of issue 3): the points the former filter (2 cm on 1 cm voxels) took from the holder
lie 2-9 mm from link 7's surface, 90 % of them beside its silhouette (normal across the ray), none
is a mixed pixel. With the sensor's ellipsoid the loss at the grasp falls from 2-7 % to 1.3-2 %
(object surface within 4 mm of the arm, touching it, is ~0.7 %: the floor), elsewhere <= 1 %.

The candidate samples of a point are found without a KD-tree: each link carries a grid (cells of
the sample spacing, padded by ``GRID_PAD_M``) holding the nearest sample of every cell (an exact
Euclidean distance transform, built once per model); a point is tested against the nearest
samples of its cell and of the cell's 6 face neighbours. That is a few array lookups per point
near the robot, ~10x cheaper than a KD-tree query.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..validation import check_points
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
    """

    margin_m: float = 0.01
    model_error_m: float = 0.002
    axial_sigmas: float = 3.0
    sigma_z: tuple[float, float, float] = (1.2e-3, 1.9e-3, 0.4)
    lateral_px: float = 1.0
    pixel_angle_rad: float = 1.0 / 580.0

    def __post_init__(self) -> None:
        if not self.margin_m > 0:
            raise InputError(f"Expected a positive self-filter margin_m [m], got {self.margin_m!r}")
        for name in ("model_error_m", "axial_sigmas", "lateral_px", "pixel_angle_rad"):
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
) -> NDArray[np.bool_]:
    """Robot test of points in the link frame, shape (n,) bool.

    Candidate samples: the nearest sample of the point's grid cell, then (for the points it
    neither accepts nor clearly rejects) those of the cell's 6 face neighbours; the point is
    robot when one of them passes (see the module docstring).
    """
    out = np.zeros(len(local), dtype=bool)
    # (np.take and per-column tests: fancy indexing of (n, 3) arrays and axis-1 reductions of
    # (n, 3) masks are several times slower on this numpy)
    c = np.floor((local - link.origin) / link.cell).astype(np.int64)
    hi_c = link.dims - 2
    ok = (c[:, 0] >= 1) & (c[:, 0] <= hi_c[0])
    ok &= (c[:, 1] >= 1) & (c[:, 1] <= hi_c[1])
    ok &= (c[:, 2] >= 1) & (c[:, 2] <= hi_c[2])
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return out
    strides = np.array([link.dims[1] * link.dims[2], link.dims[2], 1])
    flat = np.take(c, idx, axis=0) @ strides
    L = np.take(local, idx, axis=0)
    r = np.take(rays, idx, axis=0) if rays is not None else None
    ai = a if np.isscalar(a) else np.take(a, idx)
    li = lat if np.isscalar(lat) else np.take(lat, idx)

    def test(j, L, r, ai, li):
        diff = L - np.take(link.points, j, axis=0)
        nrm = np.take(link.normals, j, axis=0)
        h = np.einsum("ij,ij->i", diff, nrm)
        d2 = np.einsum("ij,ij->i", diff, diff)
        if r is None:
            wn = ai
        else:
            c2 = np.einsum("ij,ij->i", r, nrm) ** 2
            wn = np.sqrt(ai * ai * c2 + li * li * (1.0 - c2))
        # beyond the sample's own patch (t_pad) the point may slide sideways by the lateral
        # tolerance only: an ellipse in (normal offset, tangential excess)
        excess = np.maximum(np.sqrt(np.maximum(d2 - h * h, 0.0)) - t_pad, 0.0)
        ok = (h / wn) ** 2 + (excess / li) ** 2 <= 1.0
        return ok, d2, wn, li + t_pad

    hit, d2, wn, wt = test(link.nearest[flat], L, r, ai, li)
    # the cell's nearest sample is within ~1.8 cells of the point's nearest: beyond the largest
    # tolerance by more than that, no sample can pass
    reach = np.sqrt(np.maximum(wn, ai) ** 2 + wt**2) + 1.8 * link.cell
    rest = np.flatnonzero(~hit & (d2 <= reach * reach))
    if len(rest):
        Lr, fr = np.take(L, rest, axis=0), np.take(flat, rest)
        rr = np.take(r, rest, axis=0) if r is not None else None
        ar = ai if np.isscalar(ai) else ai[rest]
        lr = li if np.isscalar(li) else li[rest]
        got = np.zeros(len(rest), dtype=bool)
        for off in _NEIGHBOURS[1:] @ strides:
            got |= test(link.nearest[fr + off], Lr, rr, ar, lr)[0]
        hit[rest[got]] = True
    out[idx] = hit
    return out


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
    Ts, boxes = pose_boxes(robot, links)
    pad = GRID_PAD_M
    glo = np.min([b[0] for b in boxes], axis=0) - pad
    ghi = np.max([b[1] for b in boxes], axis=0) + pad
    cols = [pts[:, k] for k in range(3)]
    m = (cols[0] >= glo[0]) & (cols[0] <= ghi[0])
    m &= (cols[1] >= glo[1]) & (cols[1] <= ghi[1])
    m &= (cols[2] >= glo[2]) & (cols[2] <= ghi[2])
    near = np.flatnonzero(m)
    if len(near) == 0:
        return is_robot
    sub = np.take(pts, near, axis=0)
    t_pad = 0.6 * robot.model.sample_spacing
    if view_point is not None:
        rel = sub - view_point
        rng_m = np.sqrt(np.einsum("ij,ij->i", rel, rel))
        rays_w = rel / np.maximum(rng_m, 1e-9)[:, None]
        a_all, lat_all = params.tolerances(rng_m)
    hit = np.zeros(len(sub), dtype=bool)
    for link, (blo, bhi) in zip(links, boxes, strict=True):
        blo, bhi = blo - pad, bhi + pad
        cand = np.flatnonzero(
            ~hit
            & (sub[:, 0] >= blo[0])
            & (sub[:, 0] <= bhi[0])
            & (sub[:, 1] >= blo[1])
            & (sub[:, 1] <= bhi[1])
            & (sub[:, 2] >= blo[2])
            & (sub[:, 2] <= bhi[2])
        )
        if len(cand) == 0:
            continue
        T = Ts[link.name]
        R, t = T[:3, :3], T[:3, 3]
        local = (np.take(sub, cand, axis=0) - t) @ R  # world -> link: R^T (p - t)
        if view_point is None:
            ins = _test_link(local, None, params.margin_m, params.margin_m, link, t_pad)
        else:
            rays_c = np.take(rays_w, cand, axis=0) @ R
            ins = _test_link(
                local, rays_c, np.take(a_all, cand), np.take(lat_all, cand), link, t_pad
            )
        hit[cand[ins]] = True
    is_robot[near[hit]] = True
    return is_robot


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


def _world_boxes(
    links: list[_Link], Ts: dict[str, NDArray[np.float64]]
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """World axis-aligned box of every link's samples, unpadded."""
    out = []
    for link in links:
        T = Ts[link.name]
        corners = np.array(
            [
                [x, y, z]
                for x in (link.lo[0], link.hi[0])
                for y in (link.lo[1], link.hi[1])
                for z in (link.lo[2], link.hi[2])
            ]
        )
        wc = corners @ T[:3, :3].T + T[:3, 3]
        out.append((wc.min(axis=0), wc.max(axis=0)))
    return out
