"""Tracking the moving points frame after frame, and the screw axis of the tracked poses.

Stage 2 of :mod:`.refine`: the reference frame's moving points registered to every frame by
rigid ICP (:func:`_track`) or by translations alone (:func:`_track_translation`), in time order
outward from the reference (:func:`_outward`) with a constant-velocity prediction; the joint of
the tracked poses (:func:`_screw`); a pose on a provisional joint (:func:`_best_along_screw`);
and every frame's state searched along a joint within a window, frame after frame
(:func:`_local_states`). (Not the skeleton-node traces: :mod:`.tracking`.)

Shapes where the docstrings do not give them: ``poses`` shape (n_frames, 4, 4), ``src`` shape
(n, 3), ``targets`` / ``frames`` a list of :class:`.registration._Frame` or None, length
n_frames; a joint's axis ``a`` and point ``o`` shape (3,), states ``s`` shape (n_frames,);
``_screw`` returns (type, axis shape (3,), point shape (3,), states of ``ks`` shape
(len(ks),)) and ``_best_along_screw`` a pose shape (4, 4).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..geometry import rotation_about_axis
from ..types import JointType
from .link_faces import _as_seen
from .registration import _apply, _Frame, _icp, _icp_translation, _move, _trim_cost

#: Tracked rotations whose axes lie within this many degrees of each other agree on the joint
#: (:func:`_screw`); a frame left out is taken as lost by the tracking (NaN state: followed
#: along the joint from its neighbours).
SCREW_AGREE_DEG = 15.0

#: Tracking a frame, a start other than the constant-velocity prediction wins only when its
#: trimmed cost is below this fraction of the prediction's (continuity: the prediction wins
#: unless clearly worse).
PREDICTION_MARGIN = 0.8


def _screw(
    poses: NDArray,
    ks: list[int],
    ref: int,
    src: NDArray,
    min_sweep_deg: float,
    force: bool = False,
    mode: str = "all",
):
    """Joint (type, axis, point, states of ``ks``) from tracked poses; None when the motion is
    still too small to tell (unless ``force``).

    Frames where the tracking lost the link (a door seen edge-on registered onto what its
    opening reveals, and the frames after it; or the first frames, held back by points that
    vanish without moving) turn about other axes. ``mode`` says which frames' rotations give
    the axis: ``"all"``; ``"sequential"``, in tracking order (outward from the reference, as
    the errors pile up), each big rotation that agrees with the axis of those taken before it
    (within ``SCREW_AGREE_DEG``); ``"consensus"``, the largest set of big rotations that agree
    with one of them. The states of the frames left out are NaN. (Measured: Microwave_7236
    seed 0, frames 12-19 of 20 tracked 75-86 degrees off, the axis of all 77 degrees off;
    seed 2, a drift of 10 to 45 degrees from frame 7 on, where the largest agreeing set is the
    drifted frames'; no rule fits every case, the caller compares the joints they give.)
    """
    ks = [k for k in ks if np.all(np.isfinite(poses[k]))]
    rotvecs = np.array([Rotation.from_matrix(poses[k][:3, :3]).as_rotvec() for k in ks])
    trans = np.array([poses[k][:3, 3] for k in ks])
    angles = np.linalg.norm(rotvecs, axis=1)
    c = src.mean(axis=0)
    big = np.flatnonzero(angles > math.radians(0.5 * min_sweep_deg))
    inl = np.ones(len(ks), bool)
    cos_agree = math.cos(math.radians(SCREW_AGREE_DEG))
    if mode == "sequential":
        acc: list[int] = []
        for i in sorted(big, key=lambda i: (abs(ks[i] - ref), ks[i])):
            if acc:
                a_acc = np.linalg.svd(rotvecs[acc], full_matrices=False)[2][0]
                if abs(rotvecs[i] @ a_acc) < angles[i] * cos_agree:
                    inl[i] = False
                    continue
            acc.append(i)
    elif mode == "consensus" and len(big) >= 2:
        dirs = rotvecs[big] / angles[big, None]
        agree = np.abs(dirs @ dirs.T) >= cos_agree
        inl[big[~agree[int(np.argmax(agree.sum(axis=1) + 1e-3 * angles[big]))]]] = False
    if np.degrees(angles[inl].max()) >= min_sweep_deg:
        a = np.linalg.svd(rotvecs[inl], full_matrices=False)[2][0]
        if rotvecs[inl][np.argmax(angles[inl])] @ a < 0:
            a = -a
        big = [
            i for i in range(len(ks)) if inl[i] and angles[i] > math.radians(0.5 * min_sweep_deg)
        ]
        A = [np.eye(3) - poses[ks[i]][:3, :3] for i in big] + [a[None, :]]
        b = [trans[i] for i in big] + [np.array([a @ c])]
        o = np.linalg.lstsq(np.vstack(A), np.concatenate(b), rcond=None)[0]
        return JointType.REVOLUTE, a, o, np.where(inl, rotvecs @ a, np.nan)
    # displacement of the moving points' centroid (a small rotation adds to it)
    disp = np.array([poses[k][:3, :3] @ c + poses[k][:3, 3] - c for k in ks])
    if not force and np.linalg.norm(disp, axis=1).max() < 1e-3:
        return None
    a = np.linalg.svd(disp, full_matrices=False)[2][0]
    if disp[np.argmax(np.abs(disp @ a))] @ a < 0:
        a = -a
    return JointType.PRISMATIC, a, c, disp @ a


def _best_along_screw(
    screw, src: NDArray, tree: cKDTree, T0: NDArray, voxel: float, tau: float
) -> NDArray:
    """The pose on the provisional joint (grid of states around the prediction ``T0``) whose
    moved points lie nearest the target: a 1-D search that survives frames where tracking lost
    the link."""
    jtype, a, o, st = screw
    c = src.mean(axis=0)
    if jtype is JointType.REVOLUTE:
        s_pred = Rotation.from_matrix(T0[:3, :3]).as_rotvec() @ a
        grid = s_pred + np.radians(np.arange(-40.0, 40.1, 2.0))
    else:
        s_pred = (T0[:3, :3] @ c + T0[:3, 3] - c) @ a
        span = max(float(np.nanmax(st) - np.nanmin(st)), 10 * voxel)
        grid = s_pred + np.linspace(-0.5 * span, 0.5 * span, 41)
    sub = src[:: max(1, len(src) // 200)]
    costs = [_trim_cost(_move(jtype, a, o, g, sub), tree, tau) for g in grid]
    g = grid[int(np.argmin(costs))]
    T = np.eye(4)
    if jtype is JointType.REVOLUTE:
        R = rotation_about_axis(a, g)
        T[:3, :3], T[:3, 3] = R, o - R @ o
    else:
        T[:3, 3] = g * a
    return T


def _local_states(
    jtype,
    a,
    o,
    s,
    src,
    frames,
    ref,
    voxel,
    tau,
    orders,
    window,
    predict: frozenset = frozenset(),
    sight: tuple | None = None,
) -> NDArray:
    """Search every frame's state on a 1-D grid within ``window`` of a centre, frame after frame
    in time order outward from the reference: the centre is the frame's current state, or for
    the frames in ``predict`` (and unknown ones) the previous frame's state plus its last step.
    A local window, not a global grid: a frame that shows little of the link (a door seen edge-on)
    matches many states, and only continuity in time tells them apart. ``sight``: (normals of
    ``src``, per-frame eyes, thickness) for :func:`.link_faces._as_seen`, or None."""
    s = s.copy()
    step = math.radians(0.5) if jtype is JointType.REVOLUTE else voxel / 4
    sub = src[:: max(1, len(src) // 150)]
    nsub, eyes, thick = (None, None, 0.0) if sight is None else sight
    if nsub is not None:
        nsub = nsub[:: max(1, len(src) // 150)]
    for order in orders:
        hist = [ref]
        for k in order:
            f = frames[k]
            if f is None:
                continue
            if k in predict or not np.isfinite(s[k]):
                vel = s[hist[-1]] - s[hist[-2]] if len(hist) >= 2 else 0.0
                centre = s[hist[-1]] + vel
            else:
                centre = s[k]

            eye = None if eyes is None else eyes[k]

            def cost(g: float, f=f, eye=eye) -> float:
                m = _as_seen(jtype, a, o, g - s[ref], sub, nsub, eye, thick)[0]
                return _trim_cost(m, f.tree, tau) if len(m) else tau

            coarse = centre + np.arange(-window, window + step, 4 * step)
            c = np.array([cost(g) for g in coarse])
            g0 = coarse[int(np.argmin(c))]
            fine = g0 + np.arange(-4 * step, 4.5 * step, step)
            c = np.array([cost(g) for g in fine])
            s[k] = fine[int(np.argmin(c))]
            hist.append(k)
    return s


def _outward(usable: list[int], ref: int, small: set[int]):
    """The frames to track one after the other: the ``usable`` ones not in ``small``, in time
    order outward from ``ref`` on each side, each with ``hist``, the frames tracked before it on
    its side (``ref`` first; the frame is appended once the caller has tracked it)."""
    pos = usable.index(ref)
    for order in (usable[pos + 1 :], usable[:pos][::-1]):
        hist = [ref]
        for k in order:
            if k not in small:
                yield k, hist
                hist.append(k)


def _track(
    poses: NDArray,
    src: NDArray,
    targets: list[_Frame | None],
    usable: list[int],
    ref: int,
    small: set[int],
    voxel: float,
    tau: float,
    min_sweep_deg: float,
    radii_track: list[float],
) -> None:
    """Stage 2: register ``src`` (reference frame) to every usable frame not in ``small`` by
    rigid ICP, frame after frame in time order outward from ``ref`` with a constant-velocity
    prediction (and a pose on the provisional screw axis as a further start). Fills ``poses``
    (shape (n_frames, 4, 4)) in place; ``poses[ref]`` must be the identity."""
    for k, hist in _outward(usable, ref, small):
        prev = poses[hist[-1]]
        if len(hist) >= 2:  # constant velocity per frame index
            prev2 = poses[hist[-2]]
            step = prev @ np.linalg.inv(prev2)
            n_step = abs(k - hist[-1]) / max(abs(hist[-1] - hist[-2]), 1)
            rv = Rotation.from_matrix(step[:3, :3]).as_rotvec() * n_step
            dT = np.eye(4)
            dT[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
            dT[:3, 3] = step[:3, 3] * n_step
            T0 = dT @ prev
        else:
            T0 = prev
        screw = _screw(poses, hist, ref, src, min_sweep_deg) if len(hist) >= 3 else None
        inits = [T0, prev]
        if screw is not None:
            inits.append(_best_along_screw(screw, src, targets[k].tree, T0, voxel, tau))
        best = None
        for i_init, init in enumerate(inits):
            T, _frac = _icp(
                src,
                targets[k].pts,
                targets[k].nrm,
                targets[k].tree,
                init,
                radii_track,
                huber=voxel,
            )
            cost = _trim_cost(_apply(T, src), targets[k].tree, tau)
            if i_init > 0:
                cost = cost / PREDICTION_MARGIN
            if best is None or cost < best[1]:
                best = (T, cost)
        poses[k] = best[0]


def _track_translation(
    poses: NDArray,
    src: NDArray,
    targets: list[_Frame | None],
    usable: list[int],
    ref: int,
    small: set[int],
    voxel: float,
    tau: float,
    radii_track: list[float],
) -> None:
    """Stage 2 for a link that slides: as :func:`_track`, with translations only (from the
    constant-velocity prediction and from the previous frame's; the lower symmetric trimmed
    cost wins, the prediction unless clearly worse). Fills ``poses`` in place."""
    for k, hist in _outward(usable, ref, small):
        prev = poses[hist[-1]][:3, 3]
        inits = [prev]
        if len(hist) >= 2:
            n_step = abs(k - hist[-1]) / max(abs(hist[-1] - hist[-2]), 1)
            inits.insert(0, prev + (prev - poses[hist[-2]][:3, 3]) * n_step)
        best = None
        for i_init, t0 in enumerate(inits):
            t = _icp_translation(src, targets[k], t0, radii_track, huber=voxel)
            cost = _trim_cost(src + t, targets[k].tree, tau)
            if i_init > 0:
                cost = cost / PREDICTION_MARGIN
            if best is None or cost < best[1]:
                best = (t, cost)
        poses[k] = np.eye(4)
        poses[k][:3, 3] = best[0]
