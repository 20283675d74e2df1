"""Synthetic depth frames with analytic ground truth, independent of the simulator.

Shapes (tubes, L / T shapes of cylinders, plates with a window) are sampled densely on their
surface and rendered with a pinhole camera (nearest point wins, as a z-buffer), then degraded with
a Kinect noise model:

- axial noise sigma_z(z) = 1.2 mm + 1.9 mm (z - 0.4 m)^2 (Nguyen et al. 2012),
- lateral noise of ``lateral_px`` pixels (each pixel takes the depth of a jittered neighbour),
- disparity quantisation: 1/z rounded to steps of 2.85e-3 1/m (depth steps of 2.85e-3 z^2).

Used by the vision tests and benchmarks; handy for anyone who needs a frame with known geometry.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..geometry import depth_from_points, invert_transform, points_from_depth, transform_points
from ..types import Intrinsics

__all__ = [
    "SyntheticShape",
    "look_at",
    "kinect_intrinsics",
    "cylinder_surface",
    "sphere_surface",
    "plate_surface",
    "tube",
    "l_shape",
    "t_shape",
    "door_plate",
    "floor_and_wall",
    "render_depth",
    "kinect_noise",
    "synthetic_cloud",
]


@dataclass
class SyntheticShape:
    """A shape's dense surface samples and its ground-truth skeleton.

    Attributes
    ----------
    surface : ndarray, shape (n_samples, 3)
    roots : ndarray, shape (n_roots, 3)
        Line ends at the object's edge.
    links : ndarray, shape (n_links, 3)
        Where lines meet.
    axes : list of (ndarray (3,), ndarray (3,))
        Ground-truth skeleton segments (start, end).
    radius : float
        Tube radius [m] (plates: half their short side).
    """

    surface: NDArray[np.float64]
    roots: NDArray[np.float64]
    links: NDArray[np.float64]
    axes: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = field(default_factory=list)
    radius: float = 0.0


def look_at(
    eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)
) -> NDArray[np.float64]:
    """Camera-to-world transform (optical frame: x right, y down, z forward), shape (4, 4)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def kinect_intrinsics() -> Intrinsics:
    """640 x 480 Kinect v1 intrinsics (fx = fy = 525 px)."""
    return Intrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)


def _frame(axis: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a = axis / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, ref)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def cylinder_surface(
    p0: ArrayLike, p1: ArrayLike, radius: float, spacing: float = 0.001, caps: bool = True
) -> NDArray[np.float64]:
    """Surface samples of a capped cylinder from p0 to p1, shape (n_samples, 3)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    axis = p1 - p0
    L = float(np.linalg.norm(axis))
    u, w = _frame(axis)
    n_c = max(16, int(np.ceil(2 * np.pi * radius / spacing)))
    n_l = max(2, int(np.ceil(L / spacing)) + 1)
    th = np.linspace(0, 2 * np.pi, n_c, endpoint=False)
    t = np.linspace(0, 1, n_l)
    ring = radius * (np.outer(np.cos(th), u) + np.outer(np.sin(th), w))
    side = (p0 + np.outer(t, axis))[:, None, :] + ring[None]
    pts = [side.reshape(-1, 3)]
    if caps:
        rr = np.arange(0, radius, spacing)
        for c in (p0, p1):
            disc = [c + r * (np.outer(np.cos(th), u) + np.outer(np.sin(th), w)) for r in rr]
            pts.append(np.vstack(disc))
    return np.vstack(pts)


def sphere_surface(center: ArrayLike, radius: float, spacing: float = 0.001) -> NDArray[np.float64]:
    """Fibonacci-sphere surface samples, shape (n_samples, 3)."""
    n = max(50, int(4 * np.pi * radius**2 / spacing**2))
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    v = np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])
    return np.asarray(center, float) + radius * v


def plate_surface(
    center: ArrayLike,
    u_axis: ArrayLike,
    v_axis: ArrayLike,
    width: float,
    height: float,
    holes: tuple = (),
    thickness: float = 0.0,
    spacing: float = 0.0015,
) -> NDArray[np.float64]:
    """Samples of a rectangular plate (front and back face, optional rim) with rectangular holes.

    Parameters
    ----------
    u_axis, v_axis : array-like, shape (3,)
        In-plane unit axes; the plate spans [-width/2, width/2] x [-height/2, height/2].
    holes : sequence of (u0, u1, v0, v1)
        Rectangles cut out, in plate coordinates [m].
    thickness : float
        Distance between the two faces [m] (0: one face).
    """
    c = np.asarray(center, float)
    u = np.asarray(u_axis, float)
    v = np.asarray(v_axis, float)
    u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
    n = np.cross(u, v)
    us = np.arange(-width / 2, width / 2 + 1e-9, spacing)
    vs = np.arange(-height / 2, height / 2 + 1e-9, spacing)
    U, V = np.meshgrid(us, vs, indexing="ij")
    U, V = U.ravel(), V.ravel()
    keep = np.ones(len(U), dtype=bool)
    for u0, u1, v0, v1 in holes:
        keep &= ~((u0 < U) & (u1 > U) & (v0 < V) & (v1 > V))
    U, V = U[keep], V[keep]
    faces = [
        c + np.outer(U, u) + np.outer(V, v) + s * n * thickness / 2
        for s in ((-1.0, 1.0) if thickness > 0 else (0.0,))
    ]
    return np.vstack(faces)


def tube(
    length: float = 0.6,
    radius: float = 0.02,
    center: ArrayLike = (0.0, 0.0, 0.5),
    direction: ArrayLike = (1.0, 0.0, 0.0),
) -> SyntheticShape:
    """A straight capped tube."""
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    c = np.asarray(center, float)
    p0, p1 = c - d * length / 2, c + d * length / 2
    return SyntheticShape(
        cylinder_surface(p0, p1, radius), np.array([p0, p1]), np.zeros((0, 3)), [(p0, p1)], radius
    )


def l_shape(
    a: float = 0.5,
    b: float = 0.4,
    radius: float = 0.02,
    elbow: ArrayLike = (0.0, 0.0, 0.5),
    dir_a: ArrayLike = (-1.0, 0.0, 0.0),
    dir_b: ArrayLike = (0.0, 0.0, 1.0),
) -> SyntheticShape:
    """Two cylinders meeting at a right-angled elbow (a sphere fills the joint)."""
    e = np.asarray(elbow, float)
    da = np.asarray(dir_a, float) / np.linalg.norm(dir_a)
    db = np.asarray(dir_b, float) / np.linalg.norm(dir_b)
    ra, rb = e + a * da, e + b * db
    surf = np.vstack(
        [
            cylinder_surface(e, ra, radius),
            cylinder_surface(e, rb, radius),
            sphere_surface(e, radius),
        ]
    )
    return SyntheticShape(surf, np.array([ra, rb]), e[None], [(e, ra), (e, rb)], radius)


def t_shape(
    bar: float = 0.7,
    stem: float = 0.4,
    radius: float = 0.02,
    junction: ArrayLike = (0.0, 0.0, 0.6),
    bar_dir: ArrayLike = (1.0, 0.0, 0.0),
    stem_dir: ArrayLike = (0.0, 0.0, -1.0),
) -> SyntheticShape:
    """A bar with a stem joining it in the middle at a right angle."""
    j = np.asarray(junction, float)
    bd = np.asarray(bar_dir, float) / np.linalg.norm(bar_dir)
    sd = np.asarray(stem_dir, float) / np.linalg.norm(stem_dir)
    b0, b1, s1 = j - bd * bar / 2, j + bd * bar / 2, j + sd * stem
    surf = np.vstack([cylinder_surface(b0, b1, radius), cylinder_surface(j, s1, radius, caps=True)])
    return SyntheticShape(
        surf, np.array([b0, b1, s1]), j[None], [(b0, j), (j, b1), (j, s1)], radius
    )


def door_plate(
    width: float = 1.0,
    height: float = 0.9,
    center: ArrayLike = (0.0, 0.0, 0.75),
    u_axis: ArrayLike = (1.0, 0.0, 0.0),
    v_axis: ArrayLike = (0.0, 0.0, 1.0),
    window: bool = True,
    thickness: float = 0.04,
) -> SyntheticShape:
    """A car-door-like plate: width x height, with a window opening in its upper part.

    Ground truth: the long medial axis (along ``u_axis`` through the centre of the lower, solid
    panel's height band is not used; the axis runs along u at the plate's mid height).
    """
    holes = ((-0.4 * width, 0.4 * width, 0.08 * height, 0.4 * height),) if window else ()
    c = np.asarray(center, float)
    u = np.asarray(u_axis, float) / np.linalg.norm(u_axis)
    surf = plate_surface(c, u_axis, v_axis, width, height, holes, thickness)
    ends = np.array([c - u * width / 2, c + u * width / 2])
    return SyntheticShape(surf, ends, np.zeros((0, 3)), [(ends[0], ends[1])], height / 2)


def floor_and_wall(
    floor_z: float = 0.0, wall_y: float = 1.2, half: float = 2.5, spacing: float = 0.006
) -> NDArray[np.float64]:
    """A floor (z = floor_z) and a wall (y = wall_y) behind the object, shape (n_samples, 3)."""
    g = np.arange(-half, half, spacing)
    X, Y = np.meshgrid(g, g, indexing="ij")
    floor = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, floor_z)])
    zs = np.arange(floor_z, floor_z + 2.5, spacing)
    X2, Z2 = np.meshgrid(g, zs, indexing="ij")
    wall = np.column_stack([X2.ravel(), np.full(X2.size, wall_y), Z2.ravel()])
    return np.vstack([floor, wall])


def render_depth(
    points_world: ArrayLike, intrinsics: Intrinsics, T_cam2world: ArrayLike
) -> NDArray[np.float64]:
    """Z-buffer render of dense surface samples, shape (height, width) [m], 0 = no return."""
    return depth_from_points(
        transform_points(points_world, invert_transform(T_cam2world)), intrinsics
    )


def kinect_noise(
    depth_m: ArrayLike, rng: np.random.Generator, lateral_px: float = 0.8, quantise: bool = True
) -> NDArray[np.float64]:
    """Kinect v1 noise on a depth image (see module docstring), shape (height, width) [m]."""
    d = np.asarray(depth_m, dtype=float)
    h, w = d.shape
    if lateral_px > 0:
        r = np.clip(
            np.round(np.arange(h)[:, None] + rng.normal(0, lateral_px, (h, w))), 0, h - 1
        ).astype(int)
        c = np.clip(
            np.round(np.arange(w)[None, :] + rng.normal(0, lateral_px, (h, w))), 0, w - 1
        ).astype(int)
        d = d[r, c]
    valid = d > 0
    z = d[valid]
    z = z + rng.normal(size=z.shape) * (0.0012 + 0.0019 * (z - 0.4) ** 2)
    if quantise:
        step = 2.85e-3
        z = 1.0 / (np.round((1.0 / z) / step) * step)
    out = np.zeros_like(d)
    out[valid] = z
    return out


def synthetic_cloud(
    shape: SyntheticShape,
    T_cam2world: ArrayLike,
    intrinsics: Intrinsics | None = None,
    rng: np.random.Generator | None = None,
    noise: bool = True,
    background: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Render a shape (and optional background samples) and back-project it.

    Returns
    -------
    points_world : ndarray, shape (n_points, 3)
    depth_m : ndarray, shape (height, width)
    """
    intr = intrinsics or kinect_intrinsics()
    rng = rng or np.random.default_rng(0)
    surf = shape.surface if background is None else np.vstack([shape.surface, background])
    depth = render_depth(surf, intr, T_cam2world)
    if noise:
        depth = kinect_noise(depth, rng)
    pts, _ = points_from_depth(depth, intr, T_cam2world)
    return pts, depth
