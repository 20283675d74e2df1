"""Helpers of the serial-chain refinement of :mod:`.refine` (its ``_refine_chain``).

Whether coarse joints form a serial chain (:func:`_serial_chain`), the longest run of rigid
frame-to-frame steps (:func:`_longest_run`), one frame's state of a joint searched on one
link's points (:func:`_search_state`, cost :func:`_state_cost`), and the frames where a child
link has moved relative to the root's (:func:`_child_moved_frames`). The chain refinement
itself, which refines each level with :func:`.refine.refine_joints_from_clouds`, stays in
:mod:`.refine` (data flows one way).

Shapes where the docstrings do not give them: axis ``a`` and point ``o`` shape (3,), ``pts``
shape (n, 3); ``rigid_step`` shape (n_items,).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..types import Joint, JointType
from .registration import _Frame, _move

#: A frame moves the links of a chain rigidly with the reference frame when the tracked moving
#: points find a frame point within 1.5 voxels at least this share as often as in the frames
#: next to the reference (simulated phone arm: 0.8 to 0.95 of that level while only the root
#: moves, below 0.6 once the distal link has turned by 10 degrees).
CHAIN_RIGID = 0.8

#: ... and when a second rigid motion of the points the first leaves unexplained explains at most
#: this share of all points (phone arm: 0.01 to 0.10 while only the root moves, 0.12 to 0.27 at
#: the distal link's fastest steps; a link turning within its own plane gains little).
CHAIN_SECOND = 0.11


def _serial_chain(joints: list[Joint]) -> bool:
    """True when ``joints`` is a serial chain in order (root first, each the previous's child)."""
    return joints[0].parent == -1 and all(j.parent == i for i, j in enumerate(joints[1:]))


def _state_cost(jtype, a, o, g: float, pts: NDArray, tree: cKDTree, tau: float, keep: float):
    """One-sided trimmed distance of the points moved by ``g`` to a frame (its tree): the
    points of one link only, while the frame also shows the other links."""
    d = np.minimum(tree.query(_move(jtype, a, o, g, pts), k=1, distance_upper_bound=tau)[0], tau)
    m = max(1, int(keep * len(d)))
    return float(np.mean(np.partition(d, m - 1)[:m]))


def _search_state(jtype, a, o, centre, window, pts, frame: _Frame, voxel, tau, keep) -> float:
    """Grid search of one frame's state (relative to the points' frame) then a few Gauss-Newton
    steps on the Huber-weighted point-to-plane distances."""
    rev = jtype is JointType.REVOLUTE
    step = math.radians(0.5) if rev else voxel / 4
    sub = pts[:: max(1, len(pts) // 200)]
    grid = centre + np.arange(-window, window + step, 4 * step)
    g0 = grid[
        int(np.argmin([_state_cost(jtype, a, o, g, sub, frame.tree, tau, keep) for g in grid]))
    ]
    fine = g0 + np.arange(-4 * step, 4.5 * step, step)
    g = fine[
        int(np.argmin([_state_cost(jtype, a, o, x, sub, frame.tree, tau, keep) for x in fine]))
    ]
    for _ in range(6):
        p = _move(jtype, a, o, g, pts)
        d, j = frame.tree.query(p, k=1, distance_upper_bound=2 * voxel)
        ok = np.isfinite(d)
        if ok.sum() < 6:
            break
        p, q, n = p[ok], frame.pts[j[ok]], frame.nrm[j[ok]]
        r = np.einsum("ij,ij->i", n, p - q)
        jac = np.einsum("ij,ij->i", n, np.cross(a, p - o)) if rev else n @ a
        w = np.minimum(1.0, voxel / np.maximum(np.abs(r), 1e-12))
        h = float(np.sum(w * jac * jac))
        if h <= 1e-12:
            break
        dg = -float(np.sum(w * jac * r)) / h
        g += float(np.clip(dg, -step, step))
        if abs(dg) < 1e-6:
            break
    return g


def _longest_run(rigid_step: NDArray[np.bool_]) -> tuple[int, int]:
    """First and last index of the longest run of items joined by rigid steps (``rigid_step[i]``:
    item i - 1 to item i is rigid; the earliest run wins a tie)."""
    runs, start = [], None
    for i in range(len(rigid_step)):
        if i > 0 and rigid_step[i]:
            continue
        if start is not None:
            runs.append((start, i - 1))
        start = i
    runs.append((start, len(rigid_step) - 1))
    return max(runs, key=lambda r: (r[1] - r[0], -r[0]))


def _child_moved_frames(
    t0: JointType,
    a0: NDArray,
    o0: NDArray,
    s0: NDArray,
    targets: list,
    rigid: list[int],
    others: list[int],
    voxel: float,
    max_points: int,
) -> list[int]:
    """The frames of ``others`` where a child link has moved relative to the root's link.

    Each frame's moving candidates are compared with those of the nearest frame of the run
    moved by the root's motion between the two: the share that finds a frame point within 1.5
    voxels is below ``CHAIN_RIGID`` times its median over the run's consecutive frames when a
    child link has moved. (Against the reference frame instead, a root that turned far shows
    other faces of its link, and frames of the root alone looked like frames where a child
    moved.)

    Parameters
    ----------
    t0, a0, o0 : JointType, ndarray shape (3,), ndarray shape (3,)
        The refined root joint (type, unit axis, origin).
    s0 : ndarray, shape (n_frames,)
        Root state of every frame (NaN where unknown).
    targets : list of _Frame or None, length n_frames
        Each frame's moving candidates (static part removed).
    rigid, others : list of int
        The frames where the links move rigidly together (the run, in time order) and the rest.
    voxel : float
    max_points : int
        Moving candidates compared per frame (every n-th).

    Returns
    -------
    list of int
        The frames of ``others`` where a child link has moved; empty when the test is not
        possible or finds none (the caller then keeps ``others``).
    """

    def share(r: int, k: int) -> float:
        p = targets[r].pts
        p = p[:: len(p) // max_points + 1]
        d = targets[k].tree.query(_move(t0, a0, o0, s0[k] - s0[r], p), k=1)[0]
        return float(np.mean(d < 1.5 * voxel))

    ok = [k for k in rigid if np.isfinite(s0[k]) and targets[k] is not None]
    level = [share(r, k) for r, k in zip(ok[:-1], ok[1:], strict=True)]
    if not level:
        return []
    cut = CHAIN_RIGID * float(np.median(level))
    moved = []
    for k in others:
        if not np.isfinite(s0[k]) or targets[k] is None:
            continue
        near = min(ok, key=lambda r, k=k: abs(r - k))
        if share(near, k) < cut:
            moved.append(k)
    return moved
