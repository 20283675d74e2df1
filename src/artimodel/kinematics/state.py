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

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize, minimize_scalar
from scipy.spatial import cKDTree

from ..errors import KinematicsError
from ..geometry import move_along_joint, voxel_downsample
from ..types import Joint, JointType
from ..validation import check_points

__all__ = ["estimate_joint_state", "make_state_reference", "pose_points", "states_at_times"]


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
    max_points: int = 800,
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
        Reference and observed clouds are randomly subsampled to this many points.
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
    if len(ref) > max_points:
        keep = rng.choice(len(ref), max_points, replace=False)
        ref, lab = ref[keep], lab[keep]
    if len(obs) > max_points:
        obs = obs[rng.choice(len(obs), max_points, replace=False)]
    moving = lab >= 0
    if not moving.any():
        raise KinematicsError(
            "Expected some reference points on a moving link (reference_link >= 0), got none; "
            "rebuild the reference with make_state_reference"
        )
    tree_obs = cKDTree(obs)
    movable = [j for j in range(n_j) if joints[j].type is not JointType.RIGID]
    static_pts = ref[~moving]
    # Point spacing of the reference; distances are truncated at ``tau`` (robust to occlusion and
    # clutter without discarding a fixed share of the points, which could be the whole moving
    # part when it is small next to the static base).
    spacing = float(np.median(cKDTree(ref).query(ref, k=2)[0][:, 1]))
    tau = max(4.0 * spacing, 1e-4)
    # observed points the static part explains carry no information on the state
    if len(static_pts):
        d_static = cKDTree(static_pts).query(obs, k=1)[0]
        obs_moving = obs[d_static > 1.5 * spacing]
    else:
        obs_moving = obs
    if len(obs_moving) < 3:
        obs_moving = obs

    def cost(s: NDArray) -> float:
        moved = pose_points(joints, ref[moving], lab[moving], rs, s)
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
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Build the reference for :func:`estimate_joint_state` from object clouds of several frames.

    The reference frame (default: the frame with the most points) is voxel-downsampled; every
    reference point is labelled with the hypothesis that explains the other frames best: moved to
    each test frame's states as static (-1) or as carried by joint k, the label whose moved point
    lies nearest to that frame's cloud (median over ``n_test_frames`` frames whose states differ
    most from the reference's). Points that no motion distinguishes (on an axis) stay static.

    With ``accumulate``, the moving links are then completed from every other frame: a link seen
    edge-on or half occluded in the reference frame (a tap's lever: 18 of 744 points) is seen
    better in others. A point of frame i farther than 1.5 voxels from the static reference is
    moved back to the reference states through the joint hypothesis that brings it nearest to
    that link's points (within 3 voxels); it is kept when a point of another frame lies within 1.5
    voxels of it (a one-frame point is noise, a robot remnant or a mislabel). Links grow from their
    reference points, pass after pass, until no voxel is added.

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
    # test frames: those whose states differ most from the reference (scaled per joint)
    span = np.array([max(j.upper - j.lower, 1e-9) for j in joints])
    diff = np.where(np.isfinite(fs), np.abs(fs - rs) / span, 0.0)
    others = [i for i in range(len(cl)) if usable[i] and i != reference_frame]
    if not others:
        return ref, lab, rs
    # pick frames maximising each joint's change in turn
    picks: list[int] = []
    for r in range(n_test_frames):
        j = r % n_j
        order = sorted(others, key=lambda i: -diff[i, j])
        for i in order:
            if i not in picks:
                picks.append(i)
                break
    trees = {i: cKDTree(cl[i]) for i in picks}
    hyps = [-1] + [k for k in range(n_j) if joints[k].type is not JointType.RIGID]
    errs = np.zeros((len(hyps), len(picks), len(ref)))
    for hi, h in enumerate(hyps):
        for pi, i in enumerate(picks):
            moved = ref if h < 0 else pose_points(joints, ref, np.full(len(ref), h), rs, fs[i])
            errs[hi, pi] = trees[i].query(moved, k=1)[0]
    med = np.median(errs, axis=1)  # (n_hyps, n_ref)
    best = np.argmin(med, axis=0)
    # static unless a moving hypothesis is clearly better (by half a voxel)
    static_err = med[0]
    best_err = med[best, np.arange(len(ref))]
    lab = np.where(static_err - best_err > 0.5 * vox, np.asarray(hyps)[best], -1).astype(np.int64)
    if accumulate:
        ref, lab = _accumulate_moving_links(cl, fs, joints, ref, lab, rs, usable, vox, max_points)
    return ref, lab, rs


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
        frame_of.append(np.full(len(cand), i))
    if not frame_of:
        return ref, lab
    Fr = np.concatenate(frame_of)
    B, support = {}, {}
    for k in links:
        B[k] = np.concatenate(back[k])
        # supported: a point of another frame lies within 1.5 voxels (among the 8 nearest)
        d, j = cKDTree(B[k]).query(B[k], k=min(8, len(B[k])), distance_upper_bound=1.5 * vox)
        d, j = d.reshape(len(B[k]), -1), j.reshape(len(B[k]), -1)
        other = np.isfinite(d) & (Fr[np.minimum(j, len(Fr) - 1)] != Fr[:, None])
        support[k] = other.any(axis=1)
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
