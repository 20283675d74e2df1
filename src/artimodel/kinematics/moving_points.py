"""Which reference points move, and each frame's moving candidates (:mod:`.refine`).

The pool of reference points (:func:`_reference_points`), the points that move without a joint
(far from the clouds of the frames that differ most, :func:`_moving_mask_free`) or that a
joint's motion explains better than staying put (:func:`_moving_mask_joint`), corrected by what
the frames' depth images show (:func:`_sighted`, :mod:`.visibility`); the static part at full
density (:func:`_static_points`), each frame's points it does not explain
(:func:`_moving_targets`), and the moving points of a second reference frame
(:func:`_second_reference`).

Shapes where the docstrings do not give them: reference points ``ref_pts`` / ``pool`` /
``ref_all`` shape (n, 3), masks shape (n,) of bool; ``frames`` a list of
:class:`.registration._Frame` or None, length n_frames; joint axis ``a`` and point ``o`` shape
(3,), states ``s`` shape (n_frames,); ``_nanmedian(D)``, D shape (n_frames, n), returns (n,).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .link_faces import _as_seen
from .registration import _Frame, _move, _normals, _orient
from .visibility import DepthView, hidden_mask, in_place_mask

#: Raw reference-cloud neighbours of each moving reference point whose PCA gives its normal. The
#: residuals are point-to-plane along the moved reference normals and the frames' normals
#: together (``SYM_AGREE_DEG``): normals of the downsampled frames (10 neighbours) alone carry the
#: Kinect depth terraces (disparity steps of 15 mm at 2.3 m) and biased the axis by 0.5 to 0.9
#: degrees on the simulated doors (0.2 to 0.5 with these).
SRC_NORMAL_K = 30

#: The pool of reference points that the moving points are drawn from holds at most this many
#: times ``max_points`` (:func:`_reference_points`); when fewer than ``max_points`` of them
#: move, at most ``REF_POOL_MAX`` times. A small link on a large object (the CabinetTall_46236
#: drawer, 5 % of the cloud) kept 140 to 230 moving points of the small pool and came out 2 to
#: 66 degrees off; with all 7400 reference points, 540 to 600 and 0.2 to 4.7 degrees. The large
#: pool for every object moved the dishwasher's axis from 0.1-1.6 to 1.2-3.7 degrees (seeds
#: 0-1, random states 0-1).
REF_POOL = 4

REF_POOL_MAX = 20


def _reference_points(
    frame: _Frame, rng: np.random.Generator, max_points: int, pool: int = REF_POOL
) -> NDArray:
    """The reference frame's (downsampled) points, at most ``pool * max_points`` of them."""
    pts = frame.pts
    if len(pts) > pool * max_points:
        pts = pts[np.sort(rng.choice(len(pts), pool * max_points, replace=False))]
    return pts


def _static_points(ref_all: NDArray, pool: NDArray, moving: NDArray) -> NDArray:
    """The reference frame's points (all of them, ``ref_all``) whose nearest pool point is not
    moving: the static part at full density. (The pool is a subsample, about one voxel in three:
    frame points farther than 1.5 voxels from every static pool point stayed moving candidates,
    and a part that vanished without moving was slid onto the static plates around it.)"""
    if len(pool) == 0:
        return pool
    return ref_all[~moving[cKDTree(pool).query(ref_all, k=1)[1]]]


def _moving_targets(
    frames: list[_Frame | None], ref: int, static: NDArray, voxel: float, empty_none: bool = False
):
    """Each frame's points that the reference's static points do not explain (the moving link's
    candidates): correspondences to the static base would pull the link towards staying put.
    A frame with fewer than 10 candidates gets all its points, or None with ``empty_none`` (it
    shows nothing of the link: with all its points, a part that vanished without moving, slid
    within the static surfaces around it, looked like a slide)."""
    tree = cKDTree(static) if len(static) else None
    out: list[_Frame | None] = []
    for k, f in enumerate(frames):
        if f is None:
            out.append(None)
            continue
        keep = np.ones(len(f.pts), bool)
        if tree is not None:
            keep = tree.query(f.pts, k=1)[0] > 1.5 * voxel
        if keep.sum() < 10 and empty_none and k != ref:
            out.append(None)
            continue
        if keep.sum() < 10:
            keep[:] = True
        out.append(_Frame(f.pts[keep], f.nrm[keep], cKDTree(f.pts[keep])))
    return out


def _sighted(
    d: NDArray, view: DepthView | None, pts: NDArray, frame: _Frame, tol: float
) -> NDArray:
    """Distances ``d`` (shape (n,)) of ``pts`` to a frame's object cloud (``frame``), corrected
    by what the frame's depth image shows at their places (:mod:`.visibility`): NaN where it
    does not see their place (hidden: no evidence); 0 where it shows a surface in their place
    that the object cloud lacks (farther than ``tol`` from it: the segmentation dropped it). A
    surface the object cloud holds is left to ``d``: a thin lever lying on its body would
    otherwise count as in place once it has turned away. ``d`` itself without a view."""
    if view is None:
        return d
    d = d.copy()
    place = np.flatnonzero(in_place_mask(view, pts) & (d > tol))
    if len(place):
        q = view.surface_points(pts[place])
        d[place[frame.tree.query(q, k=1)[0] > tol]] = 0.0
    d[hidden_mask(view, pts)] = np.nan
    return d


def _nanmedian(D: NDArray) -> NDArray:
    """Median over axis 0 of the finite entries, NaN where a column has none."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        return np.nanmedian(D, axis=0)


def _moving_mask_free(
    ref_pts: NDArray,
    frames: list[_Frame | None],
    ref: int,
    tau: float,
    views: list[DepthView | None] | None = None,
) -> NDArray:
    """Reference points far from the clouds of the frames that differ most (median of three).

    With ``views`` (one :class:`.visibility.DepthView` or None per frame) the distances are
    :func:`_sighted`: a point counts in a frame only where its depth image sees the point's
    place empty; a point no frame of the three sees is not moving."""
    D = []
    for k, f in enumerate(frames):
        if f is None or k == ref:
            continue
        d = f.tree.query(ref_pts, k=1)[0]
        D.append(d if views is None else _sighted(d, views[k], ref_pts, f, tau))
    if not D:
        return np.zeros(len(ref_pts), bool)
    D = np.asarray(D)
    diff = (tau < D).mean(axis=1)  # NaN (no evidence) compares False
    far = np.argsort(-diff)[: min(3, len(D))]
    return (np.median(D[far], axis=0) if views is None else _nanmedian(D[far])) > tau


def _moving_mask_joint(
    jtype,
    a,
    o,
    s,
    ref_pts: NDArray,
    frames,
    ref: int,
    voxel: float,
    n_test: int = 4,
    sight: tuple | None = None,
    views: list[DepthView | None] | None = None,
) -> NDArray:
    """Reference points the joint's motion explains better than staying static (median over the
    frames whose states differ most from the reference's), by half a voxel. ``sight``: (normals
    of ``ref_pts``, per-frame eyes, thickness): moved points are placed as
    :func:`.link_faces._as_seen` says (points seen edge-on are not moved). ``views`` (one
    :class:`.visibility.DepthView` or None per frame): the static distances are
    :func:`_sighted`, and a moved point whose place a frame does not see is no evidence in that
    frame; a point without evidence is not moving."""
    cand = [
        k for k in range(len(frames)) if frames[k] is not None and k != ref and np.isfinite(s[k])
    ]
    if not cand:
        return np.zeros(len(ref_pts), bool)
    cand = sorted(cand, key=lambda k: -abs(s[k] - s[ref]))[:n_test]
    d_st, d_mv = [], []
    for k in cand:
        d_st.append(frames[k].tree.query(ref_pts, k=1)[0])
        m = _move(jtype, a, o, s[k] - s[ref], ref_pts)
        if sight is not None:
            seen, _nk, keep, _fl = _as_seen(
                jtype, a, o, s[k] - s[ref], ref_pts, sight[0], sight[1][k], sight[2]
            )
            if keep is not None:
                m[keep] = seen
        d_mv.append(frames[k].tree.query(m, k=1)[0])
        if views is not None and views[k] is not None:
            d_st[-1] = _sighted(d_st[-1], views[k], ref_pts, frames[k], 3.0 * voxel)
            d_mv[-1][hidden_mask(views[k], m)] = np.nan
    med = (lambda D: np.median(D, axis=0)) if views is None else _nanmedian
    return med(np.asarray(d_st)) - med(np.asarray(d_mv)) > 0.5 * voxel


def _second_reference(
    jtype, a, o, s, frames, targets, ref, voxel, raw, eyes, thick, n_max, gen, src, exclude=()
) -> tuple[int, NDArray, NDArray] | None:
    """The second reference frame of the joint optimisation (``SECOND_REF_SHARE``): of the
    frames whose moving candidates (``targets``) hold at least a quarter of the reference's, the
    one whose state lies farthest from the reference's (frames in ``exclude`` left out); its
    points that the joint's motion explains better than staying put (:func:`_moving_mask_joint`,
    as seen from ``eyes``) and that lie within 3 voxels of the reference's moving points ``src``
    (shape (n_src, 3)) moved there, at most ``n_max`` of them (random, ``gen``), with their
    normals (PCA of ``SRC_NORMAL_K`` raw points of that frame, ``raw[r2]``, oriented towards
    ``eyes[r2]``). Returns (r2, points shape (n2, 3), normals shape (n2, 3)), or None (no such
    frame, or fewer than 10 such points)."""
    if targets[ref] is None:
        return None
    n_ref = len(targets[ref].pts)
    cand = [
        k
        for k in range(len(frames))
        if k != ref
        and k not in exclude
        and frames[k] is not None
        and targets[k] is not None
        and np.isfinite(s[k])
        and len(targets[k].pts) >= 0.25 * n_ref
    ]
    if not cand:
        return None
    r2 = max(cand, key=lambda k: abs(s[k] - s[ref]))
    pts = targets[r2].pts
    nrm = _orient(_normals(pts, SRC_NORMAL_K, raw[r2]), pts, eyes[r2])
    mov = _moving_mask_joint(jtype, a, o, s, pts, frames, r2, voxel, sight=(nrm, eyes, thick))
    # ... and near the reference's moving points moved there (the same link: its faces that the
    # reference frame does not see adjoin those it sees; what the opening reveals need not).
    # Without it the last optimisation took the Microwave_7236's axis (seed 1, random state 2)
    # from 5 to 68 mm off
    near = cKDTree(_move(jtype, a, o, s[r2] - s[ref], src)).query(pts, k=1)[0] <= 3.0 * voxel
    idx = np.flatnonzero(mov & near)
    if len(idx) < 10:
        return None
    if len(idx) > n_max:
        idx = np.sort(gen.choice(idx, n_max, replace=False))
    return r2, pts[idx], nrm[idx]
