"""Current joint state(s) of an object from one observed frame, given its model.

The model keeps a reference cloud (``reference_points``) at known joint states
(``reference_state``) and labels every point with the joint whose child link carries it
(``reference_link``; -1 static). A point on link ``k`` moves with joint ``k`` and all its ancestors
(``Joint.parent``); each joint's geometry is expressed with its ancestors at state 0, so a candidate
state vector ``s`` moves a reference point ``x`` to

    x(s) = M_root(s_root) ... M_k(s_k) M_k(-r_k) ... M_root(-r_root) x      (r: reference_state)

:func:`estimate_joint_state` searches the ``s`` that best aligns the moved reference with the
observed cloud: a symmetric nearest-neighbour (chamfer) distance with ``scipy.spatial.cKDTree``,
each distance truncated at 4 reference point spacings (occlusion, clutter), from the moved moving
points to the observation and from the observed points the static part does not explain to the
moved moving points; a coarse grid over the joint limits (plus a margin; a full grid for two
joints), then a bounded refinement (Brent for one joint, coordinate descent then Powell for
several).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize, minimize_scalar
from scipy.spatial import cKDTree

from ..errors import KinematicsError
from ..geometry import move_along_joint, voxel_downsample
from ..types import Joint, JointType
from ..validation import check_points

__all__ = ["estimate_joint_state", "make_state_reference", "pose_points", "states_at_times"]

#: A link grows over unlabelled reference points within this many voxels of it, and starts
#: from those within ``_SEED_VOX`` voxels of a known link point (see make_state_reference).
_GROW_VOX = 2.0
_SEED_VOX = 3.0
#: Observed points within this many reference spacings of the static reference are explained
#: by it and left out of the observation-to-model term (see estimate_joint_state).
_STATIC_GAP = 1.5
#: Share of the informative frames that must see a point moved when the median does not (its
#: surface seen from behind in the others; see _label_by_support).
_ONE_SIDE_SHARE = 1.0 / 3.0


def _chain(joints: list[Joint], k: int) -> list[int]:
    out = []
    seen = set()
    while k != -1:
        if k in seen or not (0 <= k < len(joints)):
            raise KinematicsError(f"Joint parents do not form a tree (joint {k} reached twice)")
        seen.add(k)
        out.append(k)
        k = joints[k].parent
    return out[::-1]  # root first


def pose_points(
    joints: list[Joint],
    points: ArrayLike,
    link: ArrayLike,
    from_state: ArrayLike,
    to_state: ArrayLike,
) -> NDArray[np.float64]:
    """Move points labelled by link from one joint configuration to another.

    Parameters
    ----------
    joints : list of Joint, length n_joints
    points : array-like, shape (n_points, 3)
    link : array-like, shape (n_points,), int
        -1 static, k: on the child link of joint k.
    from_state, to_state : array-like, shape (n_joints,)

    Returns
    -------
    moved : ndarray, shape (n_points, 3)
    """
    pts = check_points(points)
    lab = np.asarray(link, dtype=np.int64).reshape(-1)
    s0 = np.asarray(from_state, dtype=np.float64).reshape(-1)
    s1 = np.asarray(to_state, dtype=np.float64).reshape(-1)
    out = pts.copy()
    for k in np.unique(lab):
        if k < 0:
            continue
        sel = lab == k
        q = pts[sel]
        chain = _chain(joints, int(k))
        for j in chain:  # to the zero configuration, root first
            q = move_along_joint(joints[j], q, -s0[j])
        for j in reversed(chain):  # to the target, leaf first
            q = move_along_joint(joints[j], q, s1[j])
        out[sel] = q
    return out


def _trimmed(d: NDArray, trim: float) -> float:
    if len(d) == 0:
        return math.inf
    k = max(1, int(math.ceil(trim * len(d))))
    return float(np.mean(np.partition(d, k - 1)[:k]))


def _bounds(joint: Joint, margin: float) -> tuple[float, float]:
    lo, hi = joint.lower, joint.upper
    span = hi - lo
    pad = max(margin * span, math.radians(5.0) if joint.type is JointType.REVOLUTE else 0.01)
    return lo - pad, hi + pad


def estimate_joint_state(
    joints: list[Joint],
    reference_points: ArrayLike,
    reference_link: ArrayLike,
    reference_state: ArrayLike,
    observed_points: ArrayLike,
    *,
    max_points: int = 2000,
    grid: int = 41,
    margin: float = 0.15,
    trim: float = 0.95,
    random_state: int | None = 0,
) -> NDArray[np.float64]:
    """Joint states that best align the model's moved reference cloud with an observed cloud.

    Parameters
    ----------
    joints : list of Joint, length n_joints
    reference_points : array-like, shape (n_ref, 3)
    reference_link : array-like, shape (n_ref,), int
        -1 static, k: moved by joint k (and its ancestors).
    reference_state : array-like, shape (n_joints,)
    observed_points : array-like, shape (n_obs, 3)
        The object's points in the new frame (world frame).
    max_points : int
        The reference's moving points and the observed cloud are each randomly subsampled to
        this many points (the static reference is used whole: it only tells which observed
        points it explains).
    grid : int
        Grid values per joint in the coarse search.
    margin : float
        The search covers the joint limits widened by this fraction of their span (at least 5
        degrees / 1 cm).
    trim : float
        Fraction of (truncated) nearest-neighbour distances kept in each direction.
    random_state : int or None

    Returns
    -------
    states : ndarray, shape (n_joints,)
    """
    n_j = len(joints)
    ref = check_points(reference_points, "reference points", min_points=3)
    lab = np.asarray(reference_link, dtype=np.int64).reshape(-1)
    if lab.shape != (len(ref),):
        raise KinematicsError(
            f"Expected one reference_link per reference point ({len(ref)}), got shape {lab.shape}"
        )
    rs = np.asarray(reference_state, dtype=np.float64).reshape(-1)
    if rs.shape != (n_j,):
        raise KinematicsError(f"Expected reference_state with shape ({n_j},), got {rs.shape}")
    obs = check_points(observed_points, "observed points", min_points=3)
    if n_j == 0:
        return np.zeros(0)
    if lab.max(initial=-1) >= n_j:
        raise KinematicsError(f"reference_link refers to joint {lab.max()} of only {n_j} joints")
    rng = np.random.default_rng(random_state)
    moving = lab >= 0
    if not moving.any():
        raise KinematicsError(
            "Expected some reference points on a moving link (reference_link >= 0), got none; "
            "rebuild the reference with make_state_reference"
        )
    # Point spacing of the reference (all of it); distances are truncated at ``tau`` (robust to
    # occlusion and clutter without discarding a fixed share of the points, which could be the
    # whole moving part when it is small next to the static base).
    spacing = float(np.median(cKDTree(ref).query(ref, k=2)[0][:, 1]))
    tau = max(4.0 * spacing, 1e-4)
    static_pts = ref[~moving]
    # the moving links carry the state: subsampled on their own (a small lever next to a large
    # static base keeps all its points)
    mov_pts, mov_lab = ref[moving], lab[moving]
    if len(mov_pts) > max_points:
        keep = np.sort(rng.choice(len(mov_pts), max_points, replace=False))
        mov_pts, mov_lab = mov_pts[keep], mov_lab[keep]
    if len(obs) > max_points:
        obs = obs[rng.choice(len(obs), max_points, replace=False)]
    tree_obs = cKDTree(obs)
    movable = [j for j in range(n_j) if joints[j].type is not JointType.RIGID]
    # observed points the static part explains carry no information on the state
    if len(static_pts):
        d_static = cKDTree(static_pts).query(obs, k=1)[0]
        obs_moving = obs[d_static > _STATIC_GAP * spacing]
    else:
        obs_moving = obs
    if len(obs_moving) < 3:
        obs_moving = obs

    def cost(s: NDArray) -> float:
        moved = pose_points(joints, mov_pts, mov_lab, rs, s)
        d1 = np.minimum(tree_obs.query(moved, k=1)[0], tau)
        d2 = np.minimum(cKDTree(moved).query(obs_moving, k=1)[0], tau)
        return 0.5 * (_trimmed(d1, trim) + _trimmed(d2, trim))

    s = rs.copy()
    bounds = {j: _bounds(joints[j], margin) for j in movable}
    if len(movable) == 2:
        # two joints: a full coarse grid first (coordinate descent alone can stop in a valley where
        # one link's error compensates the other's)
        j0, j1 = movable
        g0 = np.linspace(*bounds[j0], 15)
        g1 = np.linspace(*bounds[j1], 15)
        best = (math.inf, s[j0], s[j1])
        for v0 in g0:
            for v1 in g1:
                s2 = s.copy()
                s2[j0], s2[j1] = v0, v1
                c = cost(s2)
                if c < best[0]:
                    best = (c, v0, v1)
        s[j0], s[j1] = best[1], best[2]
    # grid per joint (coordinate descent around the current estimate), two sweeps for chains
    for _sweep in range(1 if len(movable) == 1 else 2):
        for j in movable:
            lo, hi = bounds[j]
            vals = np.linspace(lo, hi, grid)
            costs = []
            for v in vals:
                s2 = s.copy()
                s2[j] = v
                costs.append(cost(s2))
            s[j] = vals[int(np.argmin(costs))]
    step = {j: (bounds[j][1] - bounds[j][0]) / (grid - 1) for j in movable}
    if len(movable) == 1:
        j = movable[0]
        lo = max(bounds[j][0], s[j] - 1.5 * step[j])
        hi = min(bounds[j][1], s[j] + 1.5 * step[j])

        def c1(v: float) -> float:
            s2 = s.copy()
            s2[j] = v
            return cost(s2)

        res = minimize_scalar(
            c1, bounds=(lo, hi), method="bounded", options={"xatol": step[j] * 1e-3}
        )
        if res.fun <= c1(s[j]):
            s[j] = res.x
    elif movable:
        x0 = s[movable]
        bnd = [
            (max(bounds[j][0], s[j] - 2 * step[j]), min(bounds[j][1], s[j] + 2 * step[j]))
            for j in movable
        ]

        def cn(x: NDArray) -> float:
            s2 = s.copy()
            s2[movable] = x
            return cost(s2)

        res = minimize(
            cn,
            x0,
            method="Powell",
            bounds=bnd,
            options={"xtol": 1e-3 * min(step.values()), "maxfev": 400},
        )
        if res.fun <= cn(x0):
            s[movable] = res.x
    return s


def make_state_reference(
    clouds: list[ArrayLike],
    frame_states: ArrayLike,
    joints: list[Joint],
    *,
    reference_frame: int | None = None,
    max_points: int = 3000,
    voxel_m: float | None = None,
    n_test_frames: int = 4,
    accumulate: bool = True,
    link_points: dict[int, ArrayLike] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Build the reference for :func:`estimate_joint_state` from object clouds of several frames.

    The reference frame (default: the frame with the most points; in a simulated recording the
    frame of the object at rest with the arm parked clear) is voxel-downsampled, and every
    reference point is labelled static (-1) or carried by joint k from how the other frames see
    it. For each hypothesis the point is moved to every other frame's states; the frames in which
    that moves it by more than 2 voxels are the informative ones, and over them the median
    nearest-neighbour distance to the frame's cloud is taken at the point's place (static) and at
    its moved place. The point is on link k when its moved place is seen (median within the
    "seen" tolerance) and nearer than its place by half a voxel; medians over all the informative
    frames, not a few extreme ones, so that an arm hiding part of the object in a minority of
    frames, or a static part that looks like itself turned by the frames' states (a square post
    turned by ~90 degrees), does not make a static point moving. A point is also on link k when
    at least a third of the informative frames see its moved place and three times as many as
    see its place: a door turns edge-on to the camera once in its sweep and the frames on the
    far side show its other face, a door's thickness away (the dishwasher's door came out 94 %
    static on the medians alone). The "seen" tolerance is 1.5 voxels, or the sensor's noise
    when larger (measured on the frame nearest in state).

    A point seen neither in place nor moved in (nearly: < 20 %) any informative frame moved
    behind an occluder: the arm that holds a tap's lever hides it in every frame of the opening.
    Such points join a moving link they touch (within 2 voxels, pass after pass), starting from
    the link's seen points or from ``link_points`` (where the hand held the link). Finally,
    moving points that every state of their joint maps back onto the reference (within a voxel:
    a hub's face turning about its own centre) are relabelled static: they tell no state apart.

    With ``accumulate``, the moving links are then completed from every other frame: a link seen
    edge-on or half occluded in the reference frame is seen better in others. A point of frame i
    farther than 1.5 voxels from the static reference is moved back to the reference states
    through the joint hypothesis that brings it nearest to that link's points (within 3 voxels);
    it is kept when more other frames see it there, moved with the link, than see it in place (a
    static part the reference frame does not show) and at least one does (a one-frame point is
    noise, a robot remnant or a mislabel). Links grow from their reference points, pass after
    pass, until no voxel is added.

    Parameters
    ----------
    clouds : list of array-like, each shape (n_points_f, 3)
        Object points per frame (world frame).
    frame_states : array-like, shape (n_frames, n_joints)
        Joint states per frame (from the fitted joints, e.g. ``TraceAnalysis.frame_states``).
    joints : list of Joint, length n_joints
    reference_frame : int, optional
    max_points : int
    voxel_m : float, optional
        Voxel size; default 1/100 of the reference cloud's diagonal.
    n_test_frames : int
        A point is labelled from at least this many informative frames (or all the other
        frames when there are fewer); with fewer it stays static.
    accumulate : bool
    link_points : dict of int to array-like, each shape (n_k, 3), optional
        Points known to lie on the child link of joint k at the reference state (the grasped
        handle: ``pipeline`` passes the demonstrations' first handle positions moved to it).

    Returns
    -------
    reference_points : ndarray, shape (n_ref, 3)
    reference_link : ndarray, shape (n_ref,), int
    reference_state : ndarray, shape (n_joints,)
    """
    if not isinstance(clouds, (list, tuple)) or len(clouds) == 0:
        raise KinematicsError("Expected a non-empty list of object clouds, one per frame")
    n_j = len(joints)
    fs = (
        np.asarray(frame_states, dtype=np.float64).reshape(len(clouds), -1)
        if n_j
        else np.zeros((len(clouds), 0))
    )
    if fs.shape != (len(clouds), n_j):
        raise KinematicsError(
            f"Expected frame_states with shape ({len(clouds)}, {n_j}), got {np.shape(frame_states)}"
        )
    cl = [check_points(c, f"object cloud of frame {i}") for i, c in enumerate(clouds)]
    usable = np.array([len(c) >= 3 and np.all(np.isfinite(fs[i])) for i, c in enumerate(cl)])
    if not usable.any():
        raise KinematicsError("Expected at least one frame with >= 3 points and finite states")
    if reference_frame is None:
        sizes = np.array([len(c) if usable[i] else -1 for i, c in enumerate(cl)])
        reference_frame = int(np.argmax(sizes))
    ref_cloud = cl[reference_frame]
    rs = fs[reference_frame].copy()
    diag = float(np.linalg.norm(np.ptp(ref_cloud, axis=0)))
    vox = voxel_m if voxel_m is not None else max(diag / 100.0, 1e-4)
    ref, _ = voxel_downsample(ref_cloud, vox)
    if len(ref) > max_points:
        ref = ref[np.random.default_rng(0).choice(len(ref), max_points, replace=False)]
    lab = np.full(len(ref), -1, dtype=np.int64)
    if n_j == 0:
        return ref, lab, rs
    others = [i for i in range(len(cl)) if usable[i] and i != reference_frame]
    if not others:
        return ref, lab, rs
    seeds = {}
    for k, p in (link_points or {}).items():
        if not (0 <= int(k) < n_j):
            raise KinematicsError(f"Expected link_points keyed by joint index < {n_j}, got {k!r}")
        seeds[int(k)] = check_points(p, f"link_points[{k}]", min_points=1)
    trees = {i: cKDTree(cl[i]) for i in others}
    near = _seen_tolerance(trees, fs, joints, ref, rs, vox)
    lab = _label_by_support(trees, fs, joints, ref, rs, vox, n_test_frames, seeds, near)
    if accumulate:
        ref, lab = _accumulate_moving_links(cl, fs, joints, ref, lab, rs, usable, vox, max_points)
    lab = _invariant_to_static(joints, ref, lab, rs, vox)
    return ref, lab, rs


def _invariant_to_static(
    joints: list[Joint],
    ref: NDArray[np.float64],
    lab: NDArray[np.int64],
    rs: NDArray[np.float64],
    vox: float,
    n_states: int = 9,
) -> NDArray[np.int64]:
    """Relabel static the moving points whose surface looks the same in every state: moved by
    their joint to ``n_states`` states over its limits, they stay within a voxel of the reference
    (a hub's top face turning about its own centre, a rod sliding along itself). They tell no
    state apart and, left on the link, pull the estimate towards the reference state wherever
    the observation shows that surface."""
    out = lab.copy()
    tree = cKDTree(ref)
    for k in np.unique(lab[lab >= 0]):
        sel = np.flatnonzero(lab == k)
        j = joints[int(k)]
        worst = np.zeros(len(sel))
        for v in np.linspace(j.lower, j.upper, n_states):
            st = rs.copy()
            st[int(k)] = v
            moved = pose_points(joints, ref[sel], lab[sel], rs, st)
            worst = np.maximum(worst, tree.query(moved, k=1)[0])
        out[sel[worst <= vox]] = -1
    return out


def _seen_tolerance(
    trees: dict[int, cKDTree],
    fs: NDArray[np.float64],
    joints: list[Joint],
    ref: NDArray[np.float64],
    rs: NDArray[np.float64],
    vox: float,
) -> float:
    """Distance within which a frame "sees" a reference point: 1.5 voxels, or the sensor's
    noise when larger, measured on the other frame nearest in state when nothing moves between
    the two by more than a voxel (the upper quartile of the reference points' nearest-neighbour
    distances to it: a Kinect at 1.7 m puts a third of a static surface farther than 1.5 voxels
    from the same surface in the next frame). ``trees``: a k-d tree of each other frame's
    cloud, keyed by frame index."""
    base = 1.5 * vox
    others = list(trees)
    if not others or not len(joints):
        return base
    span = np.array([max(j.upper - j.lower, 1e-9) for j in joints])
    i = min(others, key=lambda f: float(np.max(np.abs(fs[f] - rs) / span)))
    moved = pose_points(
        joints,
        ref,
        np.zeros(len(ref), dtype=np.int64)
        if len(joints) == 1
        else np.full(len(ref), len(joints) - 1),
        rs,
        fs[i],
    )
    if np.max(np.linalg.norm(moved - ref, axis=1)) > vox:
        return base
    d = trees[i].query(ref, k=1)[0]
    return max(base, float(np.percentile(d, 75)))


def _label_by_support(
    trees: dict[int, cKDTree],
    fs: NDArray[np.float64],
    joints: list[Joint],
    ref: NDArray[np.float64],
    rs: NDArray[np.float64],
    vox: float,
    min_frames: int,
    seeds: dict[int, NDArray[np.float64]],
    near: float,
) -> NDArray[np.int64]:
    """Label every reference point static (-1) or moved by joint k by how often each hypothesis
    is seen in the other frames (``trees``: a k-d tree of each one's cloud, keyed by frame
    index; see :func:`make_state_reference`). Returns labels, shape (n_ref,)."""
    n_ref = len(ref)
    hyps = [k for k in range(len(joints)) if joints[k].type is not JointType.RIGID]
    others = list(trees)
    d_static = np.stack([trees[i].query(ref, k=1)[0] for i in others])  # (n_others, n_ref)
    best_gain = np.full(n_ref, -np.inf)
    best_hyp = np.full(n_ref, -1, dtype=np.int64)
    best_moved = np.full(n_ref, np.inf)
    # share of the informative frames that see the point in place / where its motion puts it
    seen_in_place = np.ones(n_ref)
    seen_moved = np.ones(n_ref)
    informed = np.zeros(n_ref, dtype=bool)
    for h in hyps:
        d_h = np.empty_like(d_static)
        info = np.zeros(d_static.shape, dtype=bool)
        for fi, i in enumerate(others):
            moved = pose_points(joints, ref, np.full(n_ref, h), rs, fs[i])
            info[fi] = np.linalg.norm(moved - ref, axis=1) > 2.0 * vox
            d_h[fi] = trees[i].query(moved, k=1)[0]
        ok = info.sum(axis=0) >= min(min_frames, len(others))
        if not ok.any():
            continue
        # medians over the frames in which the motion moves the point by more than 2 voxels:
        # robust to the point being hidden in a minority of them
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: not ``ok``
            m_h = np.nanmedian(np.where(info, d_h, np.nan), axis=0)
            m_s = np.nanmedian(np.where(info, d_static, np.nan), axis=0)
        n_info = np.maximum(info.sum(axis=0), 1)
        f_s = ((d_static <= near) & info).sum(axis=0) / n_info
        f_h = ((d_h <= near) & info).sum(axis=0) / n_info
        gain = np.where(ok, m_s - m_h, -np.inf)
        better = gain > best_gain
        best_gain[better], best_hyp[better], best_moved[better] = gain[better], h, m_h[better]
        seen_in_place[better], seen_moved[better] = f_s[better], f_h[better]
        informed |= ok
    lab = np.full(n_ref, -1, dtype=np.int64)
    # moving: seen where the motion puts it (median within the "seen" tolerance), clearly
    # nearer than where it was (by half a voxel)
    # -- or seen moved in at least a third of them and three times as often as in place: a
    # plate turns edge-on to the camera once in its sweep, and past that the camera sees its
    # other face (a dishwasher door's, 4.5 cm behind), so a point is seen moved on one side
    # only (and the medians of both distances come from the other face's frames)
    one_side = (seen_moved >= _ONE_SIDE_SHARE) & (seen_moved >= 3.0 * seen_in_place)
    moving = informed & (((best_gain > 0.5 * vox) & (best_moved <= near)) | one_side)
    lab[moving] = best_hyp[moving]
    # neither seen in place nor seen moved in (nearly) any frame that would tell (moved behind an
    # occluder, e.g. the arm holding it): joins a moving link it touches, grown from the link's
    # seen points or from a known link point. A static point the arm hides in most frames is
    # still seen in place in some.
    unknown = informed & ~moving & (seen_in_place < 0.2) & (seen_moved < 0.2)
    tree = cKDTree(ref)
    # points known to be on a link (the grasped handle) start it when it was never seen moving
    for k, p in seeds.items():
        if len(p) == 0:
            continue
        on = unknown & (cKDTree(p).query(ref, k=1)[0] <= _SEED_VOX * vox)
        lab[on], unknown[on] = k, False
    if unknown.any() and np.any(lab >= 0):
        for _ in range(100):
            idx = np.flatnonzero(unknown)
            if len(idx) == 0:
                break
            nb = tree.query_ball_point(ref[idx], r=_GROW_VOX * vox)
            grown = False
            for p, js in zip(idx, nb, strict=True):
                ks = [lab[j] for j in js if lab[j] >= 0]
                if ks:
                    lab[p] = int(np.bincount(ks).argmax())
                    unknown[p] = False
                    grown = True
            if not grown:
                break
    return lab


def _accumulate_moving_links(
    clouds: list[NDArray[np.float64]],
    fs: NDArray[np.float64],
    joints: list[Joint],
    ref: NDArray[np.float64],
    lab: NDArray[np.int64],
    rs: NDArray[np.float64],
    usable: NDArray[np.bool_],
    vox: float,
    max_points: int,
    max_passes: int = 30,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Complete the reference's moving links with the other frames' points (see
    :func:`make_state_reference`), growing each link from its reference points, at most 3 voxels
    per pass. Returns the new reference points and labels."""
    links = [k for k in range(len(joints)) if np.any(lab == k)]
    static = ref[lab < 0]
    if not links or len(ref) >= max_points:  # nothing to add, or no room for it
        return ref, lab
    tree_static = cKDTree(static) if len(static) else None
    # every frame's non-static points (one per voxel), moved back to the reference states by each
    # link's joints
    back: dict[int, list[NDArray[np.float64]]] = {k: [] for k in links}
    frame_of: list[NDArray[np.int64]] = []
    world_pts: list[NDArray[np.float64]] = []
    for i, c in enumerate(clouds):
        if not usable[i] or np.allclose(fs[i], rs):
            continue
        cand = voxel_downsample(c, vox)[0]
        if tree_static is not None:
            cand = cand[tree_static.query(cand, k=1)[0] > 1.5 * vox]
        if len(cand) == 0:
            continue
        for k in links:
            back[k].append(pose_points(joints, cand, np.full(len(cand), k), fs[i], rs))
        world_pts.append(cand)
        frame_of.append(np.full(len(cand), i))
    if not frame_of:
        return ref, lab
    Fr = np.concatenate(frame_of)

    def n_other_frames(P: NDArray) -> NDArray:
        # other frames with a point within 1.5 voxels (among the 8 nearest)
        d, j = cKDTree(P).query(P, k=min(8, len(P)), distance_upper_bound=1.5 * vox)
        d, j = d.reshape(len(P), -1), j.reshape(len(P), -1)
        fr = np.where(np.isfinite(d), Fr[np.minimum(j, len(Fr) - 1)], -1)
        fr = np.where(fr == Fr[:, None], -1, fr)
        fr.sort(axis=1)
        return np.sum((fr >= 0) & np.diff(fr, axis=1, prepend=-1).astype(bool), axis=1)

    # a point seen in place by more frames than moved with the link is static (a part the
    # reference frame does not show, e.g. hidden there by the link itself)
    n_static = n_other_frames(np.concatenate(world_pts))
    B, support = {}, {}
    for k in links:
        B[k] = np.concatenate(back[k])
        n_move = n_other_frames(B[k])
        support[k] = (n_move >= 1) & (n_move > n_static)
    known = {k: ref[lab == k] for k in links}
    free = np.ones(len(Fr), dtype=bool)  # not yet added to a link
    for _ in range(max_passes):
        best_d = np.full(len(Fr), np.inf)
        best_k = np.full(len(Fr), -1)
        for k in links:
            d = np.full(len(Fr), np.inf)
            d[free] = cKDTree(known[k]).query(B[k][free], k=1)[0]
            better = d < best_d
            best_d[better], best_k[better] = d[better], k
        grown = False
        for k in links:
            m = (best_k == k) & (best_d <= 3.0 * vox) & support[k]
            if not m.any():
                continue
            free &= ~m
            cent, _ = voxel_downsample(B[k][m], vox)
            new = cent[cKDTree(known[k]).query(cent, k=1)[0] > vox]
            if len(new):
                known[k] = np.vstack([known[k], new])
                grown = True
        if not grown:
            break
    # the reference frame's own points stay (the others carry their frame's state error): only
    # what the reference frame does not show (farther than 2 voxels from its points) is added
    added_p, added_l = [], []
    for k in links:
        orig = ref[lab == k]
        grown = known[k][len(orig) :]
        q = voxel_downsample(grown, vox)[0] if len(grown) else grown
        if len(q):
            q = q[cKDTree(orig).query(q, k=1)[0] > 2.0 * vox]
        added_p.append(q)
        added_l.append(np.full(len(q), k, dtype=np.int64))
    ap, al = np.vstack(added_p), np.concatenate(added_l)
    room = max(0, max_points - len(ref))
    if len(ap) > room:
        idx = np.sort(np.random.default_rng(0).choice(len(ap), room, replace=False))
        ap, al = ap[idx], al[idx]
    pts = np.vstack([ref, ap])
    labs = np.concatenate([lab, al])
    return pts, labs


def states_at_times(
    joint: Joint, t: ArrayLike, positions: ArrayLike, query_times: ArrayLike
) -> NDArray[np.float64]:
    """Joint state at given times from a timed trajectory of a point on the moving link (e.g. the
    depth frames' states from the demonstration they were taken during).

    Parameters
    ----------
    joint : Joint
        With a ``reference_point``.
    t : array-like, shape (n_samples,)
        Sample times [s], increasing.
    positions : array-like, shape (n_samples, 3)
    query_times : array-like, shape (n_queries,)

    Returns
    -------
    states : ndarray, shape (n_queries,)
        Linear interpolation of the samples' states; NaN outside ``[t[0], t[-1]]``.
    """
    tt = np.asarray(t, dtype=np.float64).reshape(-1)
    pts = check_points(positions, "trajectory")
    if len(tt) != len(pts) or len(tt) < 2:
        raise KinematicsError(
            f"Expected one time per position (at least 2), got {len(tt)} times and {len(pts)} "
            "positions"
        )
    from ..geometry import joint_state_from_points

    s = joint_state_from_points(joint, pts)
    q = np.asarray(query_times, dtype=np.float64).reshape(-1)
    out = np.interp(q, tt, s)
    out[(q < tt[0]) | (q > tt[-1])] = np.nan
    return out
