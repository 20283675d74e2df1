"""Seeded synthetic ground truth for the kinematics tests (handle arcs, drawer tracks, node traces
of
a two-link chain, clouds of a rotating plate)."""

from __future__ import annotations

import numpy as np

from artimodel.geometry import rotate_about_line, rotation_about_axis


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


__all__ = [
    "unit",
    "door_arc",
    "drawer_track",
    "two_link_traces",
    "plate_cloud",
    "rotation_about_axis",
]
