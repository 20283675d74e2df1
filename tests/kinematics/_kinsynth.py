"""Seeded synthetic ground truth for the kinematics tests (handle arcs, drawer tracks, node traces
of
a two-link chain, clouds of a rotating plate)."""

from __future__ import annotations

import numpy as np

from artimodel.geometry import rotate_about_line, rotation_about_axis
from artimodel.types import Intrinsics


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def random_axis(rng):
    return unit(rng.normal(size=3))


def perpendicular(a, rng):
    v = rng.normal(size=3)
    v -= (v @ a) * a
    return unit(v)


def door_arc(
    rng,
    n=300,
    radius=0.6,
    sweep_deg=80.0,
    noise_m=0.003,
    outliers=0.0,
    axis=None,
    origin=None,
    start_deg=0.0,
):
    """Handle arc about a known axis; returns (points, axis, origin, angles)."""
    a = random_axis(rng) if axis is None else unit(axis)
    o = rng.uniform(-1, 1, 3) if origin is None else np.asarray(origin, float)
    e1 = perpendicular(a, rng)
    h = rng.uniform(-0.3, 0.3)
    start = o + h * a + radius * e1
    ang = np.radians(start_deg + sweep_deg * 0.5 * (1 - np.cos(np.linspace(0, np.pi, n))))
    pts = np.array([rotate_about_line(start[None], a, o, t)[0] for t in ang])
    pts += rng.normal(scale=noise_m, size=pts.shape)
    if outliers:
        k = rng.choice(n, int(outliers * n), replace=False)
        pts[k] += rng.normal(scale=0.1, size=(len(k), 3))
    return pts, a, o, ang


def drawer_track(rng, n=250, travel=0.45, noise_m=0.002, sagitta_m=0.003, drift_m=0.002):
    """Slide with a slight bow (sagitta) and slow drift; returns (points, direction)."""
    d = random_axis(rng)
    side = perpendicular(d, rng)
    s = travel * 0.5 * (1 - np.cos(np.linspace(0, np.pi, n)))
    start = rng.uniform(-1, 1, 3)
    u = s / travel
    bow = 4 * sagitta_m * u * (1 - u)
    walk = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    walk = np.apply_along_axis(lambda c: np.convolve(c, np.ones(25) / 25, mode="same"), 0, walk)
    walk -= walk[0]
    walk *= drift_m / max(np.abs(walk).max(), 1e-12)
    pts = start + np.outer(s, d) + np.outer(bow, side) + walk
    pts += rng.normal(scale=noise_m, size=pts.shape)
    return pts, d


def two_link_traces(rng, n_frames=40, noise_m=0.002):
    """Node traces of a planar-ish two-link arm: joint 0 moves first, then joint 1 (as Fig. 4).

    Returns (traces (n_frames, 5, 3), [(axis0, origin0), (axis1, origin1)], states (n_frames, 2)).
    Nodes: 0 base (on axis 0), 1 elbow (on axis 1, link 1), 2 mid link 1, 3 mid link 2, 4 tip.
    """
    a0 = unit([0.0, 0.1, 1.0])
    o0 = np.array([0.2, -0.1, 0.5])
    e = perpendicular(a0, rng)
    elbow = o0 + 0.4 * e
    a1 = unit(np.cross(e, a0) + 0.2 * a0)  # elbow axis perpendicular to link 1
    f = unit(np.cross(a1, e))
    tip = elbow + 0.35 * e + 0.05 * f
    nodes0 = np.array([o0, elbow, o0 + 0.2 * e + 0.02 * f, elbow + 0.18 * e, tip])
    half = n_frames // 2
    s0 = np.r_[np.linspace(0, np.radians(50), half), np.full(n_frames - half, np.radians(50))]
    s1 = np.r_[np.zeros(half), np.linspace(0, np.radians(60), n_frames - half)]
    traces = np.zeros((n_frames, 5, 3))
    for t in range(n_frames):
        p = nodes0.copy()
        p[3:] = rotate_about_line(p[3:], a1, elbow, s1[t])
        p[1:] = rotate_about_line(p[1:], a0, o0, s0[t])
        traces[t] = p
    traces += rng.normal(scale=noise_m, size=traces.shape)
    return traces, [(a0, o0), (a1, elbow)], np.column_stack([s0, s1])


def plate_cloud(rng, angle, axis, origin, n=1500, noise_m=0.002, with_frame=True):
    """Points of a 0.6 x 0.8 m plate hinged on ``axis`` through ``origin``, rotated by ``angle``,
    plus
    a static frame beside it. Returns (points, link) with link 0 for the plate, -1 static."""
    a = unit(axis)
    e = perpendicular(a, np.random.default_rng(7))
    u = rng.uniform(0.02, 0.6, n)
    v = rng.uniform(-0.4, 0.4, n)
    plate = origin + np.outer(u, e) + np.outer(v, a)
    plate = rotate_about_line(plate, a, origin, angle)
    parts = [plate]
    link = [np.zeros(n, dtype=int)]
    if with_frame:
        m = n // 3
        w = rng.uniform(-0.05, 0.0, m)
        v2 = rng.uniform(-0.45, 0.45, m)
        g = np.cross(a, e)
        frame = origin + np.outer(w, e) + np.outer(v2, a) + np.outer(rng.uniform(-0.3, 0.0, m), g)
        parts.append(frame)
        link.append(np.full(m, -1))
    pts = np.concatenate(parts)
    pts += rng.normal(scale=noise_m, size=pts.shape)
    return pts, np.concatenate(link)


# ----------------------------------------------------------------------------------------------
# a small lever on a box seen by a depth camera (z-buffer of sampled surfaces)

LEVER_INTRINSICS = Intrinsics(200, 150, 160.0, 160.0, 99.5, 74.5)


def _camera_tilted(eye, tilt_deg=35.0):
    """Camera at ``eye`` looking along world +x, tilted down by ``tilt_deg``; T_cam2world."""
    t = np.radians(tilt_deg)
    z = np.array([np.cos(t), 0.0, -np.sin(t)])
    x = np.array([0.0, -1.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


def box_surface(lo, hi, step):
    """Points on the six faces of an axis-aligned box, spacing ``step``, shape (n, 3)."""
    out = []
    for ax in range(3):
        others = [i for i in range(3) if i != ax]
        g = np.meshgrid(*[np.arange(lo[i], hi[i] + 1e-9, step) for i in others], indexing="ij")
        for val in (lo[ax], hi[ax]):
            p = np.zeros((g[0].size, 3))
            p[:, ax] = val
            p[:, others[0]] = g[0].ravel()
            p[:, others[1]] = g[1].ravel()
            out.append(p)
    return np.vstack(out)


def render_points(pts, labels, T, intr, rng, noise_m):
    """z-buffer of sampled surface points: the depth image, shape (height, width) (0: nothing),
    and per pixel hit the visible point at its noisy depth and its label."""
    pc = (pts - T[:3, 3]) @ T[:3, :3]
    z = pc[:, 2]
    zs = np.where(z > 0.1, z, 1.0)
    u = np.round(intr.fx * pc[:, 0] / zs + intr.cx).astype(int)
    v = np.round(intr.fy * pc[:, 1] / zs + intr.cy).astype(int)
    ok = np.flatnonzero((z > 0.1) & (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height))
    pix = v[ok] * intr.width + u[ok]
    order = np.lexsort((z[ok], pix))
    first = np.r_[True, pix[order][1:] != pix[order][:-1]]
    win = ok[order][first]
    zn = z[win] + rng.normal(0.0, noise_m, len(win))
    depth = np.zeros(intr.height * intr.width)
    depth[v[win] * intr.width + u[win]] = zn
    seen = T[:3, 3] + (pts[win] - T[:3, 3]) * (zn / z[win])[:, None]
    return depth.reshape(intr.height, intr.width), seen, labels[win]


def lever_on_box_frames(seed=0, n_frames=12, arm=True, drop=True, noise_m=0.001):
    """A 14 x 2 x 2 cm lever on a static 30 cm box, turning 0 -> 80 deg about a vertical axis,
    seen from above and in front. In the second half of the frames (those that differ most from
    the first) an arm-like plate in front of the box hides most of its front (``arm``; the
    object cloud then lacks those points, the depth image holds the plate), and the
    segmentation drops the lower front it still sees (``drop``; the depth image holds it).

    Returns
    -------
    clouds : list of ndarray, each shape (n_f, 3)
        The object's visible points, world frame.
    depths : list of ndarray, each shape (150, 200)
    T_cam2world : ndarray, shape (4, 4)
    states : ndarray, shape (n_frames,)
    axis, origin : ndarray, shape (3,)
    labels : list of ndarray, each shape (n_f,)
        10 for the box's points, 11 for the lever's.
    """
    rng = np.random.default_rng(seed)
    T = _camera_tilted(np.array([0.3, 0.0, 1.6]))
    axis, origin = np.array([0.0, 0.0, 1.0]), np.array([1.35, 0.05, 0.8])
    body = box_surface(np.array([1.2, -0.15, 0.5]), np.array([1.5, 0.15, 0.8]), 0.004)
    lever0 = box_surface(np.array([1.34, -0.08, 0.8]), np.array([1.36, 0.06, 0.82]), 0.003)
    plate = box_surface(np.array([0.95, -0.3, 0.3]), np.array([0.96, 0.3, 0.98]), 0.004)
    states = np.radians(np.linspace(0.0, 80.0, n_frames))
    clouds, depths, cloud_labels = [], [], []
    for k, s in enumerate(states):
        late = k >= n_frames // 2
        parts = [body, rotate_about_line(lever0, axis, origin, s)]
        labels = [np.full(len(body), 10), np.full(len(lever0), 11)]
        if arm and late:
            parts.append(plate)
            labels.append(np.full(len(plate), 1))
        depth, seen, lab = render_points(
            np.vstack(parts), np.concatenate(labels), T, LEVER_INTRINSICS, rng, noise_m
        )
        keep = lab >= 10
        if drop and late:
            keep &= ~((lab == 10) & (seen[:, 0] < 1.21) & (seen[:, 2] < 0.7))
        clouds.append(seen[keep])
        cloud_labels.append(lab[keep])
        depths.append(depth)
    return clouds, depths, T, states, axis, origin, cloud_labels


__all__ = [
    "unit",
    "door_arc",
    "drawer_track",
    "two_link_traces",
    "plate_cloud",
    "box_surface",
    "render_points",
    "lever_on_box_frames",
    "LEVER_INTRINSICS",
    "rotation_about_axis",
]
