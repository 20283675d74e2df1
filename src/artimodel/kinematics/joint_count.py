"""Kinematic joint number (paper 2.1.4, eq. (3)) and the hierarchical analysis of node traces.

Eq. (3): with ``E_i^j = ||S_base^j - S_i^j||`` the distance of node ``i`` to the base node in
frame ``j``,

    DIF_j = sum_i |E_i^j - E_i^(j-1)| / E_i^(j-1)

:func:`dif_cost` computes it exactly. The paper reads the number of joints off a jump of DIF. That
reading depends on which node is the base (a base on the axis of a single hinge sees constant
distances, one beside it does not), on the speed of the motion (DIF is a per-frame difference)
and on the noise (relative noise of every node adds up in the sum): on a two-link chain with
1.5 mm noise and 60 frames the jump drowns. The DIF is kept for the figures (Fig. 4 / 5(d));
:func:`estimate_joint_count` decides with a rule that uses only ratios, so nothing depends on the
object's size:

1. Tracks seen in fewer than ``min_presence`` of the frames are ignored.
2. A track is *static* when three frames in four keep it within ``rel_tol / 2`` of the object's
   extent (bounding-box diagonal) of its median position (the base, or a node on an axis).
3. Joints are peeled one at a time (:func:`analyse_traces`): the moving track whose motion, relative
   to the base or to a joint already found, one joint explains best (RMS residual of 80 % of its
   samples / its travel, at most ``max_rel_residual``; the track must travel at least ``rel_tol``
   of the extent) gives the next joint; every remaining track that becomes static once that joint
   and its ancestors are undone belongs to the same link. Skeleton nodes slide along their link
   from frame to frame (several cm), so a track is also put on the link of a joint found earlier
   when that joint explains its motion (same type and axis, same axis line, states that agree in
   time: :func:`motion_agreement`), and a track on a found revolute axis line goes to the parent
   link (see :func:`analyse_traces`).
4. The number of joints is the number of links peeled: 1 is single-joint, more is multi-joint (the
   paper's "future work"), 0 means nothing moves.

:func:`analyse_traces` also returns each joint (type, axis, origin, limits, parent) fitted to the
motion of its link relative to its parent link, with the axis refined on all tracks of the link
and the states averaged over them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from ..errors import KinematicsError
from ..geometry import (
    axis_angle_error,
    joint_state_from_points,
    line_to_line_distance,
    move_along_joint,
)
from ..types import Joint, JointType
from .joints import JointFit, fit_joint

__all__ = [
    "dif_cost",
    "JointCountResult",
    "estimate_joint_count",
    "TraceAnalysis",
    "analyse_traces",
    "path_score",
    "motion_agreement",
]


def _check_traces(traces: ArrayLike) -> NDArray[np.float64]:
    t = np.asarray(traces, dtype=np.float64)
    if t.ndim != 3 or t.shape[2] != 3:
        raise KinematicsError(
            f"Expected node traces with shape (n_frames, n_tracks, 3), got shape {t.shape}; build "
            "them with artimodel.kinematics.track_nodes"
        )
    if t.shape[0] < 2:
        raise KinematicsError(f"Expected traces of at least 2 frames, got {t.shape[0]}")
    return t


def dif_cost(traces: ArrayLike, base: int = 0) -> NDArray[np.float64]:
    """Difference cost DIF_j of eq. (3) for every frame.

    Parameters
    ----------
    traces : array-like, shape (n_frames, n_tracks, 3)
        NaN where a track has no node in a frame; such terms are left out of the sum.
    base : int
        Index of the base node S_0.

    Returns
    -------
    dif : ndarray, shape (n_frames,)
        ``dif[0] = 0`` (no previous frame); ``dif[j] = sum_i |E_i^j - E_i^(j-1)| / E_i^(j-1)`` over
       the
        nodes ``i != base`` seen in frames j-1 and j.
    """
    t = _check_traces(traces)
    n_tracks = t.shape[1]
    if not (0 <= base < n_tracks):
        raise KinematicsError(f"Expected a base node index in [0, {n_tracks}), got {base}")
    E = np.linalg.norm(
        t - t[:, base : base + 1, :], axis=2
    )  # (n_frames, n_tracks), NaN-propagating
    E[:, base] = np.nan
    prev, cur = E[:-1], E[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        term = np.abs(cur - prev) / prev
    term[~np.isfinite(term)] = 0.0
    return np.concatenate([[0.0], term.sum(axis=1)])


@dataclass(eq=False)
class JointCountResult:
    """Number of joints from node traces.

    Attributes
    ----------
    n_joints : int
        Number of moving rigid links (0: nothing moves).
    dif : ndarray, shape (n_frames,)
        Eq. (3) with ``base`` as the base node (for Fig. 4 / 5(d)).
    base : int
        Base track used for ``dif`` (the most static well-observed track).
    groups : list of ndarray of int
        Track indices of each moving link, in peeling order (= ``TraceAnalysis.links``).
    static : ndarray of int
        Tracks that do not move (base, or on an axis).
    ignored : ndarray of int
        Tracks seen in too few frames.
    pair_variation : ndarray, shape (n_tracks, n_tracks)
        Relative variation of the distance of every pair of tracks over the frames,
        ``(P90 - P10)(d_ab) / max(median(d_ab), extent / 4)``: small within a rigid link (NaN for
        ignored tracks). Diagnostic.
    motion : ndarray, shape (n_tracks,)
        Motion of every track (75th percentile of its distance to its median position) relative
        to the extent.
    extent_m : float
    rel_tol : float
    dif_jump : float
        ``max(dif) / median(dif of moving frames)``: the paper's "DIF increased significantly".
    """

    n_joints: int
    dif: NDArray[np.float64]
    base: int
    groups: list[NDArray[np.int64]]
    static: NDArray[np.int64]
    ignored: NDArray[np.int64]
    pair_variation: NDArray[np.float64]
    motion: NDArray[np.float64]
    extent_m: float
    rel_tol: float
    dif_jump: float = math.nan

    @property
    def multi_joint(self) -> bool:
        return self.n_joints > 1


def _track_stats(t: NDArray, min_presence: float):
    seen = np.all(np.isfinite(t), axis=2)
    valid = seen.mean(axis=0) >= min_presence
    if t.shape[1] == 0 or not valid.any():
        raise KinematicsError(
            f"Expected at least one track seen in {min_presence:.0%} of the {t.shape[0]} frames, "
            f"got none of {t.shape[1]}; check the skeleton extraction or lower min_presence"
        )
    idx = np.nonzero(valid)[0]
    pts = t[:, idx]
    extent = float(np.linalg.norm(np.nanmax(pts, axis=(0, 1)) - np.nanmin(pts, axis=(0, 1))))
    extent = max(extent, 1e-9)
    motion = np.full(t.shape[1], np.nan)
    motion[idx] = [_motion(t[:, k]) / extent for k in idx]
    m = len(idx)
    var = np.full((t.shape[1], t.shape[1]), np.nan)
    for a in range(m):
        var[idx[a], idx[a]] = 0.0
        for b in range(a + 1, m):
            both = seen[:, idx[a]] & seen[:, idx[b]]
            v = 0.0
            if both.sum() >= 3:
                d = np.linalg.norm(pts[both, a] - pts[both, b], axis=1)
                v = float(
                    (np.percentile(d, 90) - np.percentile(d, 10)) / max(np.median(d), extent / 4)
                )
            var[idx[a], idx[b]] = var[idx[b], idx[a]] = v
    return seen, valid, idx, extent, motion, var


def _motion(p: NDArray) -> float:
    """75th percentile of a track's distance to its median position [m] (NaN frames skipped): a
    node that stays put in three frames out of four is static even if the skeleton put it
    elsewhere in the others."""
    ok = np.all(np.isfinite(p), axis=1)
    if ok.sum() < 2:
        return 0.0
    q = p[ok]
    return float(np.percentile(np.linalg.norm(q - np.median(q, axis=0), axis=1), 75))


def estimate_joint_count(
    traces: ArrayLike, rel_tol: float = 0.1, min_presence: float = 0.5, **kwargs: Any
) -> JointCountResult:
    """Number of joints from node traces (single vs multi joint), see the module docstring.

    Parameters
    ----------
    traces : array-like, shape (n_frames, n_tracks, 3)
    rel_tol : float
        Twice the motion (relative to the object's extent) below which a track counts as static,
        alone or once its link's joints are undone.
    min_presence : float
        Fraction of frames a track must be seen in.
    **kwargs
        Passed to :func:`analyse_traces`.

    Returns
    -------
    JointCountResult
    """
    return analyse_traces(traces, rel_tol=rel_tol, min_presence=min_presence, **kwargs).count


# --------------------------------------------------------------------------------------------
# hierarchical joint fitting


@dataclass(eq=False)
class TraceAnalysis:
    """Joints of an object from its node traces.

    Attributes
    ----------
    count : JointCountResult
    joints : list of Joint, length n_joints
        In tree order (a parent before its children); ``parent`` = chain index, -1 for the base.
    fits : list of JointFit
        The fit of each joint on its link's representative track, relative to the parent link.
    links : list of ndarray of int
        Track indices of each joint's child link (the representative first).
    frame_states : ndarray, shape (n_frames, n_joints)
        Joint states of every frame, averaged over the link's tracks.
    unexplained : ndarray of int
        Moving tracks that no joint explains (after ``max_joints``).
    """

    count: JointCountResult
    joints: list[Joint]
    fits: list[JointFit]
    links: list[NDArray[np.int64]]
    frame_states: NDArray[np.float64]
    unexplained: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def _ancestors(parents: list[int], k: int) -> list[int]:
    chain = []
    while k != -1:
        chain.append(k)
        k = parents[k]
    return chain[::-1]  # root first


def _undo(points: NDArray, joints: list[Joint], states: NDArray, chain: list[int]) -> NDArray:
    """Undo the motion of the joints ``chain`` (root first) on per-frame points (n_frames, 3):
    root first, so that each joint acts in the configuration its geometry was fitted in."""
    out = points.copy()
    for k in chain:
        s = states[:, k]
        for f in range(len(out)):
            if np.all(np.isfinite(out[f])) and np.isfinite(s[f]):
                out[f] = move_along_joint(joints[k], out[f : f + 1], -s[f])[0]
            else:
                out[f] = np.nan
    return out


def _fit_track(points: NDArray, method: str, **kw) -> tuple[JointFit | None, NDArray]:
    ok = np.all(np.isfinite(points), axis=1)
    if ok.sum() < 3:
        return None, ok
    return fit_joint(points[ok], method=method, **kw), ok


def _model_distance(joint: Joint, radius: float, pts: NDArray) -> NDArray:
    """3-D distance of points to a fitted joint's path (circle or line)."""
    if joint.type is JointType.REVOLUTE:
        rel = pts - joint.origin
        h = rel @ joint.axis
        h0 = (joint.reference_point - joint.origin) @ joint.axis  # the circle's plane
        rad = np.linalg.norm(rel - np.outer(h, joint.axis), axis=1)
        return np.sqrt((h - h0) ** 2 + (rad - radius) ** 2)
    if joint.type is JointType.PRISMATIC:
        rel = pts - joint.reference_point
        return np.linalg.norm(rel - np.outer(rel @ joint.axis, joint.axis), axis=1)
    return np.linalg.norm(pts - joint.origin, axis=1)


def path_score(fit: JointFit | None, pts: NDArray, keep: float = 0.8) -> float:
    """How well one joint explains a track: RMS distance of the closest ``keep`` fraction of *all*
    samples to the fitted path (a fit that calls half the samples outliers must not look good;
    a few frames where the skeleton node jumped elsewhere may), relative to the track's travel.
    Dimensionless, so it does not depend on the object's size."""
    if fit is None or fit.joint.type is JointType.RIGID:
        return math.inf
    d = np.sort(_model_distance(fit.joint, fit.radius, pts))
    d = d[: max(3, int(math.ceil(keep * len(d))))]
    return float(np.sqrt(np.mean(d**2))) / max(fit.travel_m, 1e-12)


def _track_states(joint: Joint, p: NDArray) -> tuple[NDArray, float]:
    """States of one track (n_frames, 3) from its first seen sample, and its weight."""
    n = len(p)
    s = np.full(n, np.nan)
    ok = np.all(np.isfinite(p), axis=1)
    if ok.sum() < 2:
        return s, 0.0
    q = p[ok]
    w = 1.0
    if joint.type is JointType.REVOLUTE:
        rel = q - joint.origin
        r = np.linalg.norm(rel - np.outer(rel @ joint.axis, joint.axis), axis=1)
        if np.median(r) < 1e-6:
            return s, 0.0
        w = float(np.median(r)) ** 2  # angle noise ~ 1 / radius
    tmp = Joint(joint.type, joint.axis, joint.origin, reference_point=q[0])
    s[ok] = joint_state_from_points(tmp, q)
    return s, w


def _fill_nan(s: NDArray) -> NDArray:
    """Linear interpolation over NaN (held constant beyond the ends); all-NaN stays NaN."""
    good = np.isfinite(s)
    if good.sum() < 2:
        return s.copy()
    x = np.arange(len(s))
    return np.interp(x, x[good], s[good])


def motion_agreement(s_a: ArrayLike, s_b: ArrayLike) -> float:
    """Agreement of two joint-state sequences in time: cosine similarity of their displacements
    over a lag of a third of the shared frames, in [-1, 1].

    Two tracks on one link move when the link moves and rest when it rests, so their
    displacement profiles are proportional (cosine 1) up to what node-sliding noise adds frame
    to frame: over a lag of ``n / 3`` frames the motion outweighs that noise (frame-to-frame
    increments would not: nodes jump by more than the link moves between two frames). Two joints
    moved one after the other have nearly disjoint profiles (cosine ~0.1). Dimensionless and
    independent of the amplitude (a node that slides along its link may show a scaled travel).
    Frames missing in either sequence are interpolated; NaN when fewer than 4 frames are shared
    or one sequence does not move.
    """
    a, b = np.asarray(s_a, dtype=np.float64), np.asarray(s_b, dtype=np.float64)
    both = np.isfinite(a) & np.isfinite(b)
    if both.sum() < 4:
        return math.nan
    lo, hi = np.nonzero(both)[0][[0, -1]]
    a, b = _fill_nan(a)[lo : hi + 1], _fill_nan(b)[lo : hi + 1]
    lag = max(1, len(a) // 3)
    da, db = a[lag:] - a[:-lag], b[lag:] - b[:-lag]
    na, nb = float(np.linalg.norm(da)), float(np.linalg.norm(db))
    if na < 1e-15 or nb < 1e-15:
        return math.nan
    return float(da @ db) / (na * nb)


def _on_axis(joint: Joint, pts: NDArray, tol: float, span: float) -> bool:
    """A track on a revolute joint's axis line: 75 % of its samples within ``tol`` of the line,
    and the joint's observed range ``span`` [rad] moves them by less than ``tol`` (they would not
    count as moved by it). Its motion along the line is a node sliding along the link (a link
    cannot slide along a revolute axis)."""
    if joint.type is not JointType.REVOLUTE:
        return False
    q = pts[np.all(np.isfinite(pts), axis=1)]
    if len(q) < 2:
        return False
    rel = q - joint.origin
    r = float(
        np.percentile(np.linalg.norm(rel - np.outer(rel @ joint.axis, joint.axis), axis=1), 75)
    )
    return r < tol and r * max(span, 1.0) < tol


def _same_joint(
    fit: JointFit,
    pts: NDArray,
    joint: Joint,
    joint_states: NDArray,
    extent: float,
    max_angle_deg: float,
    max_line_rel: float,
    min_agreement: float,
    max_state_rel: float = 0.2,
) -> bool:
    """Is a track's motion (``pts``, relative to ``joint``'s parent; ``fit`` its own joint fit)
    the motion of the already-found ``joint``? Same type, axes within ``max_angle_deg``, for a
    revolute joint the same axis line (within ``max_line_rel`` of the extent; for a prismatic
    joint, if the track's own fit differs, the slide direction carrying at least 80 % of the
    track's displacement variance), and the track's
    states along ``joint`` agree in time with the joint's states (:func:`motion_agreement` at
    least ``min_agreement``); for a revolute joint, moreover, the track's angle differs from the
    joint's state by at most ``max_state_rel`` of its range in 80 % of the frames (the relative
    residual a joint must leave to explain a track, ``max_rel_residual`` of
    :func:`analyse_traces`)."""
    fj = fit.joint
    if joint.type is JointType.RIGID:
        return False
    same_fit = fj.type is joint.type and (
        math.degrees(axis_angle_error(fj.axis, joint.axis)) <= max_angle_deg
    )
    if not same_fit:
        if joint.type is not JointType.PRISMATIC:
            return False
        # a node sliding along a drawer can bend its own track (its fit then differs): accept it
        # when the slide direction still carries most of its displacement (R^2 >= 0.8)
        q = pts[np.all(np.isfinite(pts), axis=1)]
        if len(q) < 3:
            return False
        c = q - q.mean(axis=0)
        tot = float(np.einsum("ij,ij->", c, c))
        if tot <= 0.0 or float(np.sum((c @ joint.axis) ** 2)) / tot < 0.8:
            return False
    if (
        same_fit
        and fj.type is JointType.REVOLUTE
        and (
            line_to_line_distance(fj.axis, fj.origin, joint.axis, joint.origin)
            > max_line_rel * extent
        )
    ):
        return False
    s, w = _track_states(joint, pts)
    if w == 0.0:
        return False
    agree = motion_agreement(s, joint_states)
    if not (np.isfinite(agree) and agree >= min_agreement):
        return False
    if joint.type is JointType.REVOLUTE:
        # a node of the link turns by the joint's angle itself (sliding along a radial link does
        # not change it): a node of a child link, carried along and then turned about another
        # parallel axis, does not
        both = np.isfinite(s) & np.isfinite(joint_states)
        d = s[both] - joint_states[both]
        d = np.abs(d - np.median(d))
        span = float(np.ptp(joint_states[both]))
        if span <= 0.0 or float(np.percentile(d, 80)) > max_state_rel * span:
            return False
    return True


def _follows_joint(
    pts: NDArray,
    joint: Joint,
    joint_states: NDArray,
    extent: float,
    min_agreement: float,
    max_state_rel: float,
    min_overlap: float = 0.5,
) -> bool:
    """Does a track (``pts``, relative to ``joint``'s parent) move with ``joint``'s link, judged
    under the joint itself rather than the track's own fit?

    A node of the link follows the joint's state: its angle about the joint's axis line
    (revolute) or its position along the slide (prismatic) equals the joint's state up to a
    constant offset, whatever the node does along the link (a node sliding radially or along a
    hinge keeps its angle; one sliding across a drawer keeps its slide position). The track's own
    fit is not used: a node that slides along its link (a line end snapping from the middle of a
    door to its edge) gives a poor circle, and the rule must not depend on it. Required:

    * the frames the track shares with the joint cover at least ``min_overlap`` of the joint's
      observed range (a track seen only while the joint rests says nothing about it);
    * the track's states along the joint agree with the joint's in time
      (:func:`motion_agreement` >= ``min_agreement``) and differ from them, after the median
      offset, by at most ``max_state_rel`` of the shared range in 80 % of the shared frames (a
      node of a child link, carried along and then moved by its own joint, departs from the
      parent joint's state by the child joint's motion);
    * for a revolute joint the node is far enough from the axis for its angle to mean something:
      the shared range moves it by at least ``max_state_rel`` of the object's extent.

    All tolerances are relative (to the joint's range, to the extent): scale-free.
    """
    s, w = _track_states(joint, pts)
    if w == 0.0:
        return False
    js = np.asarray(joint_states, dtype=np.float64)
    both = np.isfinite(s) & np.isfinite(js)
    if both.sum() < 4:
        return False
    full = float(np.nanmax(js) - np.nanmin(js))
    span = float(np.ptp(js[both]))
    if full <= 0.0 or span < min_overlap * full:
        return False
    if joint.type is JointType.REVOLUTE and math.sqrt(w) * span < max_state_rel * extent:
        return False
    agree = motion_agreement(s, js)
    if not (np.isfinite(agree) and agree >= min_agreement):
        return False
    d = s[both] - js[both]
    d = np.abs(d - np.median(d))
    return float(np.percentile(d, 80)) <= max_state_rel * span


def _one_joint_explains(
    t: NDArray,
    joints: list[Joint],
    fits: list[JointFit],
    links: list[NDArray],
    parents: list[int],
    extent: float,
    min_agreement: float,
    max_state_rel: float,
    combine_tracks: bool,
) -> tuple[Joint, NDArray, NDArray, JointFit] | None:
    """The single-joint hypothesis a second joint must fail.

    Peeling judges one track at a time, each against its own fit; a node that slides along its
    link (several cm from frame to frame, or a line end that snaps from the middle of a door to
    its edge) gives a poor fit of its own, and a joint fitted on a short track has an axis a few
    degrees off, under which another node of the same link at the far end of the axis appears to
    turn differently. So before more than one joint is accepted, the whole node set is tested:
    starting from each root joint found, one joint (same type) is refitted on the tracks of
    *every* link (one axis line shared by all, :func:`_refine_multi`), its states taken as the
    weighted average over the tracks (:func:`_link_states`), and every track is checked to follow
    it (:func:`_follows_joint`: the track's angle or slide position equals the joint's state up to
    an offset, within ``max_state_rel`` of the range in 80 % of the frames, and agrees with it in
    time). Sliding along the link does not change a node's angle about a hinge (radial or axial
    slide) nor its position along a drawer's slide (slide across it), so a single joint passes;
    a node of a second link departs from the first joint's state by the second joint's motion,
    so a real chain fails. Returns ``(joint, states, members, fit)`` when one joint explains
    every track, else None. Tolerances are relative, as everywhere here.
    """
    members = np.unique(np.concatenate(links)).astype(np.int64)
    tracks = [t[:, m] for m in members]
    for k, jk in enumerate(joints):
        if parents[k] != -1 or jk.type is JointType.RIGID:
            continue
        cand = replace(jk, parent=-1)
        if combine_tracks:
            cand = _refine_multi(cand, tracks, fits[k].noise_m)
            cand.name, cand.parent = jk.name, -1
        order = [int(np.flatnonzero(members == links[k][0])[0])]
        order += [i for i in range(len(members)) if i != order[0]]
        s = _link_states(cand, [tracks[i] for i in order])
        if not np.isfinite(s).any():
            continue
        s = _finish_states(cand, s)
        # the joint refitted on every track must still explain the track that gave the root
        # joint as a joint does in peeling (a compromise axis between the two axes of a chain
        # makes every node's angle follow one state, but not the nodes' circles)
        if _path_score_under(cand, tracks[order[0]], fits[k].travel_m) > max_state_rel:
            continue
        if all(
            _follows_joint(p, cand, s, extent, min_agreement, max_state_rel, min_overlap=0.25)
            for p in tracks
        ):
            rep = members[order[0]]
            return cand, s, np.r_[rep, np.delete(members, order[0])].astype(np.int64), fits[k]
    return None


def _path_score_under(joint: Joint, pts: NDArray, travel_m: float, keep: float = 0.8) -> float:
    """:func:`path_score` of a track under a given joint axis (its own circle about the axis line,
    radius and height the medians of the track's, or its own line along the slide)."""
    q = pts[np.all(np.isfinite(pts), axis=1)]
    if len(q) < 3 or travel_m <= 0.0:
        return math.inf
    if joint.type is JointType.REVOLUTE:
        rel = q - joint.origin
        h = rel @ joint.axis
        rad = np.linalg.norm(rel - np.outer(h, joint.axis), axis=1)
        d = np.sqrt((h - np.median(h)) ** 2 + (rad - np.median(rad)) ** 2)
    else:
        rel = q - np.median(q, axis=0)
        d = np.linalg.norm(rel - np.outer(rel @ joint.axis, joint.axis), axis=1)
    d = np.sort(d)[: max(3, int(math.ceil(keep * len(d))))]
    return float(np.sqrt(np.mean(d**2))) / travel_m


def _link_states(joint: Joint, tracks: list[NDArray]) -> NDArray:
    """Joint state per frame, weighted average over the link's tracks (``tracks[0]`` the
    representative, which fixes the zero; each other track offset to agree with it)."""
    ref_s, _ = _track_states(joint, tracks[0])
    S, W = [ref_s], [1.0]
    w0 = _track_states(joint, tracks[0])[1]
    W[0] = w0
    for p in tracks[1:]:
        s, w = _track_states(joint, p)
        both = np.isfinite(s) & np.isfinite(ref_s)
        if w == 0.0 or both.sum() < 2:
            continue
        S.append(s - np.median(s[both] - ref_s[both]))
        W.append(w)
    S = np.array(S)
    Wm = np.array(W)[:, None] * np.isfinite(S)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (np.nan_to_num(S) * Wm).sum(axis=0) / Wm.sum(axis=0)
    return out


def _refine_multi(joint: Joint, tracks: list[NDArray], noise_m: float) -> Joint:
    """Refine a joint's axis on every track of its link: one axis line shared by all tracks, each
    with its own circle (radius, height) or line (offset). tracks: list of (n_frames, 3)."""
    qs = [p[np.all(np.isfinite(p), axis=1)] for p in tracks]
    qs = [q for q in qs if len(q) >= 3]
    if len(qs) < 2 or joint.type is JointType.RIGID:
        return joint
    a0 = joint.axis
    if joint.type is JointType.PRISMATIC:
        # pooled scatter of the centred tracks: its principal direction is the shared slide axis
        M = sum(((q - q.mean(0)).T @ (q - q.mean(0))) for q in qs)
        a = np.linalg.eigh(M)[1][:, -1]
        a = a if a @ a0 >= 0 else -a
        return Joint(
            joint.type,
            a,
            joint.origin,
            joint.lower,
            joint.upper,
            name=joint.name,
            parent=joint.parent,
            reference_point=joint.reference_point,
        )
    o0 = joint.origin
    hs, rs = [], []
    for q in qs:
        rel = q - o0
        h = rel @ a0
        hs.append(float(np.median(h)))
        rs.append(float(np.median(np.linalg.norm(rel - np.outer(h, a0), axis=1))))
    keep = [i for i, r in enumerate(rs) if r > 1e-3 * max(rs)]
    qs = [qs[i] for i in keep]
    hs = [hs[i] for i in keep]
    rs = [rs[i] for i in keep]
    m = len(qs)
    sizes = [len(q) for q in qs]
    allq = np.concatenate(qs)
    tid = np.repeat(np.arange(m), sizes)
    scale = max(float(np.linalg.norm(np.ptp(allq, axis=0))), 1e-9)

    def residual(x: NDArray) -> NDArray:
        o, mv = x[:3], x[3:6]
        n = mv / max(np.linalg.norm(mv), 1e-300)
        rel = allq - o
        h = rel @ n
        rho = np.sqrt(np.maximum(np.einsum("ij,ij->i", rel, rel) - h**2, 0.0))
        # keep the origin from sliding along the axis (gauge): a weak tie to its start
        return (
            np.concatenate([h - x[6 + tid], rho - x[6 + m + tid], [1e-3 * ((o - o0) @ a0)]]) / scale
        )

    x0 = np.r_[o0, a0, hs, rs]
    try:
        sol = least_squares(
            residual,
            x0,
            loss="soft_l1",
            f_scale=max(3.0 * noise_m, 1e-6) / scale,
            max_nfev=200,
            x_scale="jac",
        )
    except (ValueError, np.linalg.LinAlgError):
        return joint
    o = sol.x[:3]
    a = sol.x[3:6] / np.linalg.norm(sol.x[3:6])
    a = a if a @ a0 >= 0 else -a
    # origin: the point of the new axis closest to the old origin
    o = o + ((o0 - o) @ a) * a
    return Joint(
        joint.type,
        a,
        o,
        joint.lower,
        joint.upper,
        name=joint.name,
        parent=joint.parent,
        reference_point=joint.reference_point,
    )


def _finish_states(joint: Joint, s: NDArray) -> NDArray:
    """Mostly positive states (flipping the axis if needed), gaps filled so that children can be
    undone in every frame, and the joint's limits set to their range. Modifies ``joint``."""
    from .joints import _limits

    if np.median(s[np.isfinite(s)]) < 0:
        joint.axis = -joint.axis
        s = -s
    good = np.isfinite(s)
    if good.sum() >= 2 and not good.all():
        s = s.copy()
        s[~good] = np.interp(np.nonzero(~good)[0], np.nonzero(good)[0], s[good])
    joint.lower, joint.upper = _limits(s, np.isfinite(s))
    return s


def analyse_traces(
    traces: ArrayLike,
    method: str = "bic",
    rel_tol: float = 0.1,
    min_presence: float = 0.5,
    max_joints: int = 4,
    combine_tracks: bool = True,
    max_rel_residual: float = 0.1,
    merge_angle_deg: float = 10.0,
    merge_line_rel: float = 0.1,
    merge_agreement: float = 0.6,
    one_joint_test: bool = True,
    **fit_kwargs: Any,
) -> TraceAnalysis:
    """Count, order and fit the joints of an object from its node traces (hierarchical analysis).

    Peeling, one joint at a time: among the moving tracks not yet explained, and every candidate
    parent (the base or a joint found so far), the track whose motion relative to that parent is
    best explained by a single joint (lowest RMS residual of 80 % of its samples relative to its
    travel; among near-ties, the one that travels most over the most frames) gives the next
    joint. A candidate must travel at least ``rel_tol`` of the object's extent and leave a
    relative residual of at most ``max_rel_residual``; when none does, peeling stops (remaining
    tracks: ``unexplained``). When several parents explain the track equally (the parent rested
    while the child moved), the one whose link passes nearest to the new revolute axis is taken.
    The joint's link is that track plus every remaining track that becomes static once the new
    joint and its ancestors are undone. The joint's axis is then refined on all tracks of its
    link (one shared axis line) and its states averaged over them. The number of joints is the
    number of links peeled.

    Skeleton nodes are not fixed on the object: from frame to frame they slide along their link
    (by several cm), so a second track of a link rarely becomes static once the joint is undone.
    Two more rules keep such tracks from getting a joint of their own:

    * **Same joint.** Before the chosen track gives a new joint, its motion relative to the parent
      of every joint already found (when one joint explains it there, by the criteria above) is
      compared with that joint: same type and axes within ``merge_angle_deg`` (for a prismatic
      joint, when the track's own fit differs, the slide direction carrying at least 80 % of the
      track's displacement variance instead), for a revolute joint axis lines within
      ``merge_line_rel`` of the extent and the track's angle equal to the joint's state up to
      ``max_rel_residual`` of its range in 80 % of the frames; and the track's states along the
      joint agree in time with the joint's states (:func:`motion_agreement`, the cosine of their
      displacement profiles, at least ``merge_agreement``: sliding noise and a scaled travel
      leave it near 1, a joint moved at another time gives ~0). If so the track joins that
      joint's link and the joint (if it has no child yet) is refined on all its tracks. Two
      joints of a chain with parallel axes differ in their axis lines, and a child-link node's
      angle about the parent joint departs from the parent's state once the child turns, so
      they stay two.
    * **On an axis.** A track that stays on the axis line of a revolute joint found so far (75 %
      of its samples within ``rel_tol`` of the extent, the travel a joint must at least give,
      and moved by less than that by the joint's observed range) is not moved by it; its motion
      along the line is sliding (a link cannot slide along a revolute axis). It goes to the
      joint's parent link (``static`` for the base).

    The parent of a new joint is, for the chosen track, the candidate parent under which one joint
    leaves the smallest residual in metres (ties within a factor 1.5 as above).

    Parameters
    ----------
    traces : array-like, shape (n_frames, n_tracks, 3)
    method : {"bic", "paper"}
        Joint characterisation (:func:`artimodel.kinematics.joints.fit_joint`).
    rel_tol : float
        A track whose motion is below ``rel_tol / 2`` of the object's extent is static.
    min_presence : float
        Fraction of frames a track must be seen in.
    max_joints : int
    combine_tracks : bool
        Refine each joint on all tracks of its link (else only the representative track).
    max_rel_residual : float
        Largest residual / travel of a track accepted as moved by one joint.
    merge_angle_deg : float
        Largest angle [deg] between a track's axis and a found joint's axis for the track to be
        explained by that joint.
    merge_line_rel : float
        Largest distance between the axis lines (revolute), relative to the extent, for that.
    merge_agreement : float
        Smallest :func:`motion_agreement` of the track's states with the joint's states for that.
    one_joint_test : bool
        Before more than one joint is returned, test whether one joint moves every track of the
        links found (:func:`_one_joint_explains`); if so, that one joint is returned.
    **fit_kwargs
        Passed to ``fit_joint``.

    Returns
    -------
    TraceAnalysis
    """
    t = _check_traces(traces)
    n_frames, n_tracks, _ = t.shape
    seen, valid, idx, extent, motion, var = _track_stats(t, min_presence)
    static_tol = rel_tol / 2.0 * extent
    static = np.array([k for k in idx if motion[k] * extent < static_tol], dtype=np.int64)
    remaining = [int(k) for k in idx if k not in set(static.tolist())]
    joints: list[Joint] = []
    fits: list[JointFit] = []
    links: list[NDArray[np.int64]] = []
    parents: list[int] = []
    states = np.zeros((n_frames, 0))
    static_list = static.tolist()
    merged = False
    while remaining and (len(joints) < max_joints or merged):
        merged = False
        # tracks on the axis line of a revolute joint found so far belong to its parent link
        for other in list(remaining):
            for k, jk in enumerate(joints):
                pk = parents[k]
                q = _undo(t[:, other], joints, states, _ancestors(parents, pk) if pk >= 0 else [])
                if _on_axis(
                    jk,
                    q,
                    2.0 * static_tol,
                    float(np.nanmax(states[:, k]) - np.nanmin(states[:, k])),
                ):
                    remaining.remove(other)
                    if pk < 0:
                        static_list.append(other)
                    else:
                        links[pk] = np.append(links[pk], other).astype(np.int64)
                    break
        if not remaining:
            break
        cands = []
        for tr in remaining:
            for parent in [-1, *range(len(joints))]:
                chain = _ancestors(parents, parent) if parent >= 0 else []
                pts = _undo(t[:, tr], joints, states, chain)
                if _motion(pts) < static_tol:
                    continue
                fit, ok = _fit_track(pts, method, **fit_kwargs)
                sc = path_score(fit, pts[ok]) if fit is not None else math.inf
                if math.isfinite(sc):
                    cands.append((sc, fit.travel_m, tr, parent, fit, ok, pts, chain))
        # a joint must move its track by a significant part of the object and explain it well
        cands = [c for c in cands if c[1] >= rel_tol * extent and c[0] <= max_rel_residual]
        by_pair = {(c[2], c[3]): c for c in cands}
        if not cands:
            break
        best_sc = min(c[0] for c in cands)
        near = [c for c in cands if c[0] <= 1.5 * best_sc + 1e-12]
        # among near-ties, the track that travels most over the most frames (a link seen only
        # late, while its parent rests, must not be peeled before that parent)
        sc, _, tr, parent, fit, ok, pts, chain = max(near, key=lambda c: c[1] * c[5].mean())
        # Which parent? For one track, the parent under which one joint leaves the smallest
        # residual in metres (the relative score above compares tracks; here the points are the
        # same, and a child link seen relative to the base has a longer, worse-explained path).
        # When the parent link rests while the child moves (sequential motion), every candidate
        # parent explains the child equally well; a revolute joint sits on its parent link, so
        # take the parent whose link passes nearest to the child's axis.
        same = [c for c in cands if c[2] == tr]
        best_abs = min(c[0] * c[1] for c in same)
        same = [c for c in same if c[0] * c[1] <= 1.5 * best_abs + 1e-15]
        if len(same) == 1:
            sc, _, tr, parent, fit, ok, pts, chain = same[0]
        if len(same) > 1 and fit.joint.type is JointType.REVOLUTE:

            def _gap(c: tuple, joints=joints, states=states, links=links) -> float:
                par, jf, ch = c[3], c[4].joint, c[7]
                tracks_par = static_list if par < 0 else links[par].tolist()
                best_d = math.inf
                for m in tracks_par:
                    q = _undo(t[:, m], joints, states, ch)
                    q = q[np.all(np.isfinite(q), axis=1)]
                    if len(q):
                        x = np.median(q, axis=0) - jf.origin
                        best_d = min(best_d, float(np.linalg.norm(x - (x @ jf.axis) * jf.axis)))
                return best_d

            sc, _, tr, parent, fit, ok, pts, chain = min(same, key=_gap)
        # is the track's motion that of a joint already found (another track of its link)?
        hit = None
        for k, jk in enumerate(joints):
            c = by_pair.get((tr, parents[k]))
            if c is not None and _same_joint(
                c[4],
                c[6],
                jk,
                states[:, k],
                extent,
                merge_angle_deg,
                merge_line_rel,
                merge_agreement,
                max_rel_residual,
            ):
                hit = k
                break
        if hit is not None:
            k = hit
            remaining.remove(tr)
            links[k] = np.append(links[k], tr).astype(np.int64)
            if not any(pp == k for pp in parents):  # refine a joint that has no child yet
                ch = _ancestors(parents, parents[k]) if parents[k] >= 0 else []
                mpts = [_undo(t[:, m], joints, states, ch) for m in links[k]]
                jk = joints[k]
                if combine_tracks:
                    jk = _refine_multi(jk, mpts, fits[k].noise_m)
                    jk.name, jk.parent = joints[k].name, parents[k]
                sk = _link_states(jk, mpts)
                sk = _finish_states(jk, sk)
                joints[k] = jk
                states[:, k] = sk
            merged = True
            continue
        if len(joints) >= max_joints:
            break
        joint = fit.joint
        joint.parent = parent
        joint.name = joint.name or f"joint_{len(joints)}"
        k_new = len(joints)
        trial_joints = [*joints, joint]
        s_rep = np.full(n_frames, np.nan)
        s_rep[ok] = joint_state_from_points(joint, pts[ok])
        trial_states = np.column_stack([states, s_rep])
        new_chain = [*chain, k_new]
        members = [tr]
        for other in remaining:
            if other == tr:
                continue
            p2 = _undo(t[:, other], trial_joints, trial_states, new_chain)
            if _motion(p2) < static_tol:
                members.append(other)
        member_pts = [pts] + [_undo(t[:, m], joints, states, chain) for m in members[1:]]
        if combine_tracks and len(members) > 1:
            joint = _refine_multi(joint, member_pts, fit.noise_m)
            joint.name = joint.name or f"joint_{k_new}"
            joint.parent = parent
        s = _link_states(joint, member_pts) if joint.type is not JointType.RIGID else s_rep
        s = _finish_states(joint, s)
        joints.append(joint)
        fits.append(fit)
        links.append(np.asarray(members, dtype=np.int64))
        parents.append(parent)
        states = np.column_stack([states, s])
        remaining = [k for k in remaining if k not in members]
    # one joint for every moving track? (the test a second joint must fail)
    single_joint_test = None
    if len(joints) > 1 and one_joint_test:
        single_joint_test = _one_joint_explains(
            t,
            joints,
            fits,
            links,
            parents,
            extent,
            merge_agreement,
            max_rel_residual,
            combine_tracks,
        )
        if single_joint_test is not None:
            joint, s, members, fit = single_joint_test
            joints, fits, links, parents = [joint], [fit], [members], [-1]
            states = s[:, None]
    # eq. (3) with the most static well-observed track as the base (the paper's node near the base)
    base = int(idx[np.nanargmin(motion[idx])])
    dif = dif_cost(t, base=base)
    moving_frames = dif[1:][dif[1:] > 0]
    jump = float(dif.max() / np.median(moving_frames)) if len(moving_frames) else math.nan
    count = JointCountResult(
        n_joints=len(joints),
        dif=dif,
        base=base,
        groups=links,
        static=np.asarray(static_list, dtype=np.int64),
        ignored=np.nonzero(~valid)[0],
        pair_variation=var,
        motion=motion,
        extent_m=extent,
        rel_tol=rel_tol,
        dif_jump=jump,
    )
    return TraceAnalysis(
        count=count,
        joints=joints,
        fits=fits,
        links=links,
        frame_states=states,
        unexplained=np.asarray(remaining, dtype=np.int64),
    )
