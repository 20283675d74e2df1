"""Ground truth vs rendering: the ground-truth joints move the rendered links exactly as PyBullet
draws them, for every built-in object (noise-free frames, the arm holding the handle).

Two checks per object, on frames rendered at a small and a large joint state:

1. visibility-free: the observed moving-link points, pulled back to the zero configuration by the
   ground-truth joint chain, lie on the link's URDF boxes (distance to the surface of the union of
   its visual boxes);
2. the cloud-to-cloud check (state-0 points moved by the ground-truth joint vs the observed points)
   at a small state, where the camera sees the same faces in both frames.

Why check 2 is not run at large states: a thin panel seen by a camera on one side at state 0 shows
its other face once the panel's plane has swept past the camera (dishwasher beyond about 24 deg,
cabinet door beyond about 61 deg). The moved state-0 front face then lies one panel thickness
(50 mm / 20 mm) from the observed back face, although the joint is exact; check 1 is the one that
holds at every state.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pytest.importorskip("pybullet")

from scipy.spatial import cKDTree

from artimodel.geometry import move_along_joint, points_from_depth, rotation_about_axis
from artimodel.sim import BUILTIN_OBJECTS, make_world, render_frame

SMALL, LARGE = 0.2, 0.8  # fractions of the demonstrated range
# noise-free float depth: the pulled-back points lie on the boxes to about 1 um; the tolerances
# leave room for the renderer's float32 depth buffer and nothing else
SURFACE_MEDIAN_M, SURFACE_P99_M = 0.2e-3, 1e-3
CLOUD_MEDIAN_M = 3e-3


def _zero_config(name):
    """Ground-truth joints, demonstrated upper states, and per mask label the URDF boxes of its
    links with each link's world frame at the zero configuration."""
    world = make_world(name)
    try:
        joints = world.ground_truth_joints()
        lo, hi = world.state_limits()
        top = lo + np.array([jp.demo_fraction for jp in world.spec.joints]) * (hi - lo)
        world.set_object_state(np.zeros(world.n_joints))
        root = ET.parse(world.spec.urdf_path).getroot()
        urdf_links = {el.get("name"): el for el in root.iter("link")}
        names = {v: k for k, v in world.link_index.items()}
        by_label: dict[int, list] = {}
        for link, lab in world.link_labels().items():
            if lab < 11:
                continue
            _, _, p, R = world._link_com_frame(world.obj, link)
            for vis in urdf_links[names[link]].iter("visual"):
                c = np.array([float(x) for x in vis.find("origin").get("xyz").split()])
                size = vis.find("geometry/box").get("size").split()
                half = np.array([float(x) for x in size]) / 2
                by_label.setdefault(lab, []).append((p, R, c, half))
        return joints, top, by_label
    finally:
        world.close()


def _chain(joints, k):
    """Joint indices from the root down to joint k."""
    out = [k]
    while joints[out[-1]].parent >= 0:
        out.append(joints[out[-1]].parent)
    return out[::-1]


def _move(joints, k, pts, states, sign):
    """Move points of the link carried by joint k from the zero configuration to ``states``
    (sign +1) or back (sign -1): x(s) = M_root(s_root) ... M_k(s_k) x0, axes at zero config."""
    chain = _chain(joints, k)
    order = chain[::-1] if sign > 0 else chain
    for m in order:
        pts = move_along_joint(joints[m], pts, sign * float(states[m]))
    return pts


def _surface_distance(pts, boxes):
    """Unsigned distance of world points (zero configuration) to the union of a label's boxes."""
    best = np.full(len(pts), np.inf)
    for p, R, c, half in boxes:
        q = np.abs((pts - p) @ R - c) - half
        sdf = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
        best = np.minimum(best, np.abs(sdf))
    return best


def _on_surface(d) -> bool:
    return bool(np.median(d) < SURFACE_MEDIAN_M and np.quantile(d, 0.99) < SURFACE_P99_M)


def _tilted(joint, deg=2.0):
    """The joint with its axis tilted by ``deg`` about a direction perpendicular to it."""
    a = joint.axis
    perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    axis = rotation_about_axis(perp / np.linalg.norm(perp), np.radians(deg)) @ a
    return dataclasses.replace(joint, axis=axis)


def _labelled_points(name, states):
    depth, intr, T, mask, _ = render_frame(name, states, seed=0, noise="none")
    pts, pix = points_from_depth(depth, intr, T)
    return pts, mask[pix[:, 0], pix[:, 1]].astype(int)


@pytest.mark.parametrize("name", sorted(BUILTIN_OBJECTS))
def test_ground_truth_joints_move_the_rendered_links(name):
    joints, top, by_label = _zero_config(name)
    frames = {f: (f * top, *_labelled_points(name, f * top)) for f in (SMALL, LARGE)}
    caught: dict[int, list] = {}
    for states, pts, lab in frames.values():
        for label, boxes in by_label.items():
            k = label - 11
            obs = pts[lab == label]
            assert len(obs) > 50, f"{name}: label {label} barely visible at {states}"
            back = _move(joints, k, obs, states, -1)
            d = _surface_distance(back, boxes)
            assert _on_surface(d), (name, states, label, np.median(d), np.quantile(d, 0.99))
            # the check can fail: a state 2 deg (1 cm for a slide) off, or the axis tilted by
            # 2 deg, moves the points off the surface beyond the tolerance
            wrong = np.array(states, dtype=float)
            wrong[k] += 0.01 if joints[k].type.value == "prismatic" else np.radians(2.0)
            d_wrong = _surface_distance(_move(joints, k, obs, wrong, -1), boxes)
            tilted = [_tilted(j) for j in joints]
            d_tilt = _surface_distance(_move(tilted, k, obs, states, -1), boxes)
            caught.setdefault(label, []).append((not _on_surface(d_wrong), not _on_surface(d_tilt)))
    # each wrong joint is caught in one frame at least (the tap lever's top face, all the
    # camera sees of it when open, hides a wrong state: it rotates within its own plane)
    for label, flags in caught.items():
        assert np.any(flags, axis=0).all(), (name, label, flags)
    # the cloud-to-cloud check (state-0 points moved by the joint vs the observed ones) at the
    # small state only: see the module docstring for why it does not hold at every state
    pts0, lab0 = _labelled_points(name, np.zeros(len(joints)))
    states, pts, lab = frames[SMALL]
    for label in by_label:
        moved = _move(joints, label - 11, pts0[lab0 == label], states, +1)
        d, _ = cKDTree(moved).query(pts[lab == label])
        assert np.median(d) < CLOUD_MEDIAN_M, (name, label, np.median(d))
