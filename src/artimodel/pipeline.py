"""The two verbs users call: :func:`build_model` (a recording -> an :class:`ArticulatedModel`) and
:func:`plan` (a model + one new frame -> the current joint state and the force profile of a task),
plus :func:`observe` (one frame -> object cloud and skeleton) that both use.

Data flow (DESIGN.md), left to right::

    frames -> object clouds (robot filtered) -> skeletons -> node traces -> joint count, chains
    demos  -> joint from the end-effector trajectories (single joint) -> joint state of every sample
           -> phases -> DTW / GMM / GMR force policy
    frames + joints -> state reference (reference cloud labelled by the joint that moves it)

For a single-joint object the joint comes from the demonstrations' end-effector trajectories (the
paper's section 2.2: "given the positional trajectories of the end-effector"), which are far less
noisy than skeleton node traces; the node traces decide the joint count (eq. 3) and, for a chain,
give every joint. The joint-state zero is the first demonstration sample (the handle at rest), so
the force policy, the state reference and the state estimate share one convention.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import __version__
from .errors import KinematicsError, VisionError
from .progress import ProgressFn, report
from .types import ArticulatedModel, Joint, JointType, Skeleton

__all__ = [
    "BuildParams",
    "BuildReport",
    "FrameObservation",
    "PlanResult",
    "observe",
    "robot_pose_for_frame",
    "build_model",
    "estimate_state",
    "plan",
]

#: Random subsamples of the moving points on which a vision-only joint is refined on the object
#: clouds (a single trace joint, or one sought on the clouds alone); they must agree
#: (``kinematics.refine_joints_from_clouds``'s ``n_trials``).
CLOUD_TRIALS = 3


@dataclass
class BuildParams:
    """Parameters of :func:`build_model`.

    Attributes
    ----------
    segmentation : artimodel.vision.SegmentationParams or None
    skeleton : artimodel.vision.SkeletonParams or None
    joint_method : {"bic", "paper"}
        Joint characterisation (``kinematics.joints.fit_joint``).
    max_frames : int or None
        Use at most this many frames, evenly spread (None: all).
    learn_force : bool
        Learn the force policy from the demonstrations (when there are at least two).
    force_velocity_input : bool
        Learn the force as a function of the joint state and velocity (default), not of the state
        alone as the paper does (``haptics.policy``): demonstrations move at different speeds and
        a door's damping and inertia make the force depend on it.
    force_acceleration_input : bool
        With ``force_velocity_input``, also condition on the joint acceleration (default): the
        force a rigid link needs is linear in its acceleration (inertia), and demonstrations that
        turn at different states cross in (state, velocity) with different accelerations (the car
        door's closing phase: 7.4 % of the peak with f(s, v), 1.7 % with f(s, v, a); issue 4).
        Queries without an acceleration use the mixture's exact marginal.
    refine_trace_joints : bool
        Refine the joints found on the skeleton node traces on the object clouds themselves
        (``kinematics.refine``: the moving link is rigid, while skeleton nodes slide along it),
        and seek a moving part on the clouds alone when the traces show none. They are the
        model's joints when there are no demonstrations.
    hand_slip : bool
        Refit the demonstrated joint's axis with a hand drift per demonstration that is linear
        in time (``kinematics.slip``): a grasp sliding along a door's handle tilts a plane fitted
        to the handle path by up to a few degrees.
    max_path_score : float
        One joint "explains" the demonstrations when the RMS deviation of all their handle samples
        from it is at most this fraction of the travel; then node traces that suggest several
        moving links are overruled (a skeleton node sliding along a door is no second joint).
        Measured on simulated demonstrations (3 demos, seeds 0, 1, 2, 5): car door, cabinet door,
        dishwasher, drawer 0.006 to 0.015; tap 0.034 to 0.061 (the hand slides along a 16 cm
        lever); phone arm (two joints) 0.10 to 0.17.
    random_state : int
    """

    segmentation: Any = None
    skeleton: Any = None
    joint_method: str = "bic"
    max_frames: int | None = None
    learn_force: bool = True
    force_velocity_input: bool = True
    force_acceleration_input: bool = True
    refine_trace_joints: bool = True
    hand_slip: bool = True
    max_path_score: float = 0.08
    random_state: int = 0


@dataclass
class FrameObservation:
    """What one frame shows: the object's cloud and its skeleton.

    Attributes
    ----------
    object_cloud : artimodel.vision.ObjectCloud or None
        None when no object was found in the frame (``error`` says why).
    skeleton_result : artimodel.vision.SkeletonResult or None
        None when no skeleton could be extracted (``error`` says why).
    error : str
    seconds : float
    """

    object_cloud: Any
    skeleton_result: Any
    error: str = ""
    seconds: float = 0.0

    @property
    def points(self) -> NDArray[np.float64]:
        """The object's points, shape (n_points, 3) (none when no object was found)."""
        return np.zeros((0, 3)) if self.object_cloud is None else self.object_cloud.points

    @property
    def skeleton(self) -> Skeleton | None:
        return None if self.skeleton_result is None else self.skeleton_result.skeleton


@dataclass
class BuildReport:
    """Everything :func:`build_model` measured on the way (figures, evaluation, notes).

    Attributes
    ----------
    timings : dict of str to float
        Seconds per stage.
    observations : list of FrameObservation
    frame_indices : ndarray, shape (n_used,)
    traces : ndarray, shape (n_seen, n_tracks, 3)
        Node traces over the used frames that are not rest frames (``frame_indices`` without
        the frames taken before the demonstration started).
    trace_analysis : artimodel.kinematics.TraceAnalysis or None
    vision_joint_count : int or None
        Joint count from vision alone, before the demonstrations are consulted: the skeleton
        node traces' (``kinematics.analyse_traces``, eq. 3; ``trace_analysis.count`` keeps it),
        unless the object clouds overrule them (``_refine_trace_joints``: one rigidly moving
        part where the traces put a chain, a chain joint that does not move), or the clouds
        alone show a moving part where the traces show none (notes say so); None without
        either.
    trace_joints : list of Joint
        The vision-only joints: fitted to the skeleton node traces and refined on the object
        clouds, or, when the traces show no moving link or the clouds do not confirm the
        traces' joints, found on the object clouds alone (``refine_joints_from_clouds``
        without a coarse joint); empty when the clouds refuse a single trace joint and show no
        moving part of their own (notes say so).
    demo_fit : artimodel.kinematics.JointFit or None
        Joint fitted to the demonstrations' end-effector trajectories.
    demo_path_score : float
        RMS deviation of the demonstrated handle path from that one joint, relative to its travel
        (``kinematics.path_score``); NaN without demonstrations.
    frame_states : ndarray, shape (n_used, n_joints)
        Joint state of every used frame in the model's convention.
    demo_states : list of ndarray
        Joint state of every demonstration sample.
    notes : list of str
    """

    timings: dict[str, float] = field(default_factory=dict)
    observations: list[FrameObservation] = field(default_factory=list)
    frame_indices: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    traces: NDArray[np.float64] | None = None
    trace_analysis: Any = None
    vision_joint_count: int | None = None
    trace_joints: list[Joint] = field(default_factory=list)
    demo_fit: Any = None
    demo_path_score: float = math.nan
    frame_states: NDArray[np.float64] | None = None
    demo_states: list[NDArray[np.float64]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def robot_pose_for_frame(recording, i: int):
    """The arm's pose in frame ``i`` for the self-filter, or None when the recording has none."""
    if not recording.meta.robot or recording.robot_positions is None:
        return None
    from .vision import RobotPose

    return RobotPose.from_meta(recording.meta.robot, recording.robot_positions[i])


def observe(
    points_world: ArrayLike,
    robot=None,
    params: BuildParams | None = None,
    view_point: ArrayLike | None = None,
) -> FrameObservation:
    """Object cloud and skeleton of one frame (paper sections 2.1.1-2.1.3).

    Parameters
    ----------
    points_world : array-like, shape (n_points, 3)
        The frame's points in the world frame (``Recording.points(i)``).
    robot : artimodel.vision.RobotPose, optional
        The arm in this frame, filtered out.
    params : BuildParams, optional
    view_point : array-like, shape (3,), optional
        Camera position in the world (``T_cam2world[:3, 3]``): lets the skeleton of a tube seen
        from one side sit on its axis rather than on its visible surface.

    Returns
    -------
    FrameObservation
        ``skeleton_result`` is None (and ``error`` set) when the cloud yields no skeleton; a cloud
        that holds no object at all raises.

    Raises
    ------
    VisionError
        No object in the frame.
    """
    from .vision import extract_skeleton, object_cloud_from_points

    params = params or BuildParams()
    t0 = time.perf_counter()
    cloud = object_cloud_from_points(
        points_world, params.segmentation, robot=robot, view_point=view_point
    )
    try:
        result = extract_skeleton(
            cloud.points, params.skeleton, base_normal=cloud.base_normal, view_point=view_point
        )
        error = ""
    except VisionError as exc:
        result, error = None, str(exc)
    return FrameObservation(cloud, result, error, time.perf_counter() - t0)


def _clock_demo(recording, frame_t: NDArray):
    """The demonstration the frames share a clock with: the first whose time span ends after the
    last frame and holds at least one frame; None when no frame falls inside any."""
    for demo in recording.demos:
        if demo.n_samples >= 2 and demo.t[0] <= frame_t.max() <= demo.t[-1]:
            return demo
    return None


def _frame_states_from_demo(recording, joint: Joint, frame_t: NDArray) -> NDArray | None:
    """States of frames recorded during a demonstration (same clock, :func:`_clock_demo`), else
    None.

    Frames taken before that demonstration starts (the object at rest before the arm reaches it,
    as the simulator's rest frames) get the state of its first sample: nothing moves the object
    until the robot grasps it.

    Returns
    -------
    states : ndarray, shape (n_frames, 1) or None
    """
    from .kinematics import states_at_times

    demo = _clock_demo(recording, frame_t)
    if demo is None:
        return None
    t_q = np.maximum(frame_t, demo.t[0])  # before the demonstration: its start state
    return states_at_times(joint, demo.t, demo.position, t_q)[:, None]


def _rest_frames(recording, frame_t: NDArray) -> NDArray[np.bool_]:
    """Which frames were taken before the demonstration they share a clock with started (see
    :func:`_clock_demo`), shape (n_frames,); none without such a demonstration."""
    demo = _clock_demo(recording, frame_t)
    return np.zeros(len(frame_t), dtype=bool) if demo is None else frame_t < demo.t[0]


def _grasp_points(joints: list[Joint], demos: list, state: NDArray) -> dict[int, NDArray] | None:
    """Where the hand held the moving link, moved to the joint ``state`` (single joint with
    demonstrations; else None): the first sample of every demonstration is a point on the link
    (``make_state_reference``'s ``link_points``), which tells the link apart where the camera
    never sees it move (the arm hides it in every frame)."""
    if len(joints) != 1 or not demos or joints[0].type is JointType.RIGID:
        return None
    from .geometry import joint_state_from_points
    from .kinematics import pose_points

    p = np.array([d.position[0] for d in demos])
    s = joint_state_from_points(joints[0], p)
    out = np.array(
        [pose_points(joints, q[None], [0], [si], state)[0] for q, si in zip(p, s, strict=True)]
    )
    return {0: out}


def _depth_views(recording, frames: NDArray[np.int64]) -> list:
    """The whole depth images of the recording's ``frames`` (frame indices) with the camera pose,
    as ``kinematics.refine_joints_from_clouds``'s ``views``: what each frame's camera sees, so
    that object points the arm hides, or that the segmentation drops, are not taken for moving
    ones."""
    from .kinematics import DepthView

    T = recording.meta.T_cam2world
    return [
        DepthView(recording.depth(int(i)).astype(np.float32), recording.intrinsics, T)
        for i in frames
    ]


def _joint_from_clouds(
    rep: BuildReport,
    seen: NDArray[np.int64],
    eye: NDArray[np.float64],
    params: BuildParams,
    why: str = "the node traces show no moving link",
    recording=None,
    rest: NDArray[np.int64] | None = None,
) -> tuple[list[Joint], NDArray[np.float64] | None]:
    """The vision-only joint from the object clouds alone, for when the skeleton node traces show
    none, or joints that the clouds do not confirm (``why`` begins the notes):
    ``kinematics.refine_joints_from_clouds`` without a coarse joint, on ``CLOUD_TRIALS`` random
    subsamples of the moving points that must agree. Returns the joints and the states of the
    ``seen`` frames, shape (n_seen, n_joints); ([], None) with a note in ``rep`` when the clouds
    show no consistent moving part.

    When they show none and the ``recording`` is given, the search is made once more with what
    the frames' depth images show (``views``, :func:`_depth_views`: the arm hides the small link's
    body, or the segmentation drops a piece of it, and those points are no moving ones), with the
    ``rest`` frames (positions in ``rep.observations``: the link without the arm on it) and with
    trials on 70 % of a small link's moving points (``kinematics.refine.TRIAL_SHARE``, or they
    repeat one computation). Only as a second search: used in every search (the trace joints'
    refinement too), the depth images moved joints found without them (standard evaluation's
    recordings: CabinetTall_46236 door seed 0 0.06 -> 1.00 deg, its drawer seeds 0-1 found ->
    refused, Microwave_7236 seed 2 0.41 -> 0.65 deg, car door seed 2 0.04 -> 0.41 deg). As the
    second search: Faucet_148 seeds 0-2 refused -> 0.80, 1.22, 1.94 deg (axis position 0.7, 2.4,
    0.5 mm) with the trials' medoid, 0.56, 1.05, 1.76 deg (1.0, 1.3, 0.8 mm) with their mean axis
    (standard evaluation); the tap's seeds stay refused (one-off ``/tmp/lead9/abl.py``).
    """
    from .kinematics import refine_joints_from_clouds
    from .kinematics.refine import TRIAL_SHARE

    def search(use: NDArray[np.int64], views: list | None, share: float):
        clouds = [rep.observations[k].points for k in use]
        if sum(len(c) > 0 for c in clouds) < 3:
            return [], None, "fewer than 3 frames with an object cloud"
        try:
            joints, states, info = refine_joints_from_clouds(
                [],
                clouds,
                None,
                view_point=eye,
                random_state=params.random_state,
                return_info=True,
                n_trials=CLOUD_TRIALS,
                views=views,
                trial_share=share,
            )
        except KinematicsError as exc:
            return [], None, str(exc)
        if not info.refined:
            return [], None, info.reason
        kept = np.asarray(states)[np.isin(use, seen)]
        return joints, kept, f"within {info.axis_spread_deg:.1f} deg"

    seen = np.asarray(seen, dtype=np.int64)
    joints, states, said = search(seen, None, 1.0)
    how = ""
    if not joints and recording is not None:
        use = seen
        if rest is not None and len(rest):
            use = np.sort(np.concatenate([np.asarray(rest, dtype=np.int64), seen]))
        first = said
        joints, states, said = search(
            use, _depth_views(recording, rep.frame_indices[use]), TRIAL_SHARE
        )
        how = (
            f" (the clouds alone showed none: {first}; with what the depth images show"
            f"{' and the rest frames' if len(use) > len(seen) else ''})"
        )
    if not joints:
        rep.notes.append(f"{why}, nor do the object clouds show one moving part: {said}")
        return [], None
    rep.notes.append(
        f"{why}; the object clouds show one moving part{how}: a {joints[0].type.value} joint "
        f"(three random subsamples agree {said})"
    )
    return joints, states


#: A refined chain joint does not move when a revolute one sweeps less than this (below it the
#: refinement types no revolute joint) ...
STILL_SWEEP_DEG = 10.0
#: ... or a slide travels less than this (``fit_joint``'s rigid threshold).
STILL_TRAVEL_M = 0.005


def _still_joints(joints: list[Joint]) -> list[int]:
    """Indices of the joints whose range shows no motion (``STILL_SWEEP_DEG``,
    ``STILL_TRAVEL_M``)."""
    out = []
    for i, j in enumerate(joints):
        span = float(j.upper - j.lower)
        if (j.type is JointType.REVOLUTE and math.degrees(span) < STILL_SWEEP_DEG) or (
            j.type is JointType.PRISMATIC and span < STILL_TRAVEL_M
        ):
            out.append(i)
    return out


def _without_joints(
    joints: list[Joint], states: NDArray[np.float64], drop: list[int]
) -> tuple[list[Joint], NDArray[np.float64]]:
    """A chain without the joints ``drop`` (indices): each kept joint's parent becomes its
    nearest kept ancestor (-1: the base); ``states`` shape (n_frames, n_joints) loses their
    columns."""
    keep = [i for i in range(len(joints)) if i not in set(drop)]
    new_index = {old: new for new, old in enumerate(keep)}
    out = []
    for i in keep:
        p = joints[i].parent
        while p >= 0 and p not in new_index:
            p = joints[p].parent
        out.append(replace(joints[i], parent=new_index.get(p, -1)))
    return out, np.asarray(states)[:, keep]


def _refine_trace_joints(
    rep: BuildReport,
    seen: NDArray[np.int64],
    eye: NDArray[np.float64],
    params: BuildParams,
    recording=None,
    rest: NDArray[np.int64] | None = None,
) -> bool:
    """Refine the node traces' joints on the object clouds of the ``seen`` frames
    (``kinematics.refine_joints_from_clouds``), in place: ``rep.trace_joints``, its
    ``trace_analysis`` (joints, frame_states), ``vision_joint_count`` and notes. Returns whether
    the joint was also sought on the clouds alone (:func:`_joint_from_clouds`).

    A single joint is refined on ``CLOUD_TRIALS`` random subsamples that must agree (the joint
    has the mean of their axes: ``kinematics.refine._mean_joint``); measured on
    the standard evaluation's recordings, the joints they refused were 26 to 82 deg off (tap,
    Faucet_148: the hand hides the lever), those they kept 0.01 to 0.39 deg off with the trials
    within 0.5 deg of each other. A chain is refined once. The clouds overrule the traces where
    they do not confirm them: when the trials of a single joint disagree or the chain
    refinement re-decides a joint type or finds no chain (``rinfo.chain_failed``: one rigidly
    moving part), one moving part is sought on the clouds alone; when none is consistent, a
    single joint is dropped (no vision-only joint), and so is a chain the clouds do not show
    (the vision-only joint count is then 1), while a chain they show with other types is kept
    as the traces gave it. A refined chain's joints that do not move (:func:`_still_joints`) are
    dropped. Measured once: Microwave_7236 seed 2, whose two-node skeleton gave two joints 60 deg
    off, 0.2-0.4 deg as one joint; the noise-free cabinet door, whose chain refinement kept a
    child sweeping 0.7 deg about an axis 1.2 km away. The chain refinement's own fallback, one
    joint refined once when it finds no chain, is not used: unchecked by agreeing trials it gave
    the CabinetTall_46236 door, seen by the near camera (``simulate --camera near``), seed 0 a
    slide 85 deg off (now refused: the trials find no moving part).

    ``recording`` and ``rest`` are passed on to :func:`_joint_from_clouds`.
    """
    from .kinematics import refine_joints_from_clouds

    n_trace = len(rep.trace_joints)
    try:
        refined, refined_states, rinfo = refine_joints_from_clouds(
            rep.trace_joints,
            [rep.observations[k].points for k in seen],
            rep.trace_analysis.frame_states,
            view_point=eye,
            random_state=params.random_state,
            return_info=True,
            n_trials=CLOUD_TRIALS if n_trace == 1 else 1,
        )
    except KinematicsError as exc:
        rep.notes.append(f"trace joints not refined on the object clouds: {exc}")
        return False
    unconfirmed = ""
    if n_trace == 1 and not rinfo.refined and rinfo.trials:
        unconfirmed = f"the object clouds do not confirm the node traces' joint ({rinfo.reason})"
    elif n_trace > 1 and rinfo.type_changed:
        unconfirmed = (
            "the chain refinement re-decided a type of the node traces' "
            f"{[j.type.value for j in rep.trace_joints]} joints"
        )
    elif n_trace > 1 and rinfo.refined and rinfo.chain_failed:
        # the clouds show one rigidly moving part where the node traces put a chain (a skeleton
        # line that flips across the object as a door opens): its joint is sought as a single
        # trace joint's is, on random subsamples that must agree (the chain's fallback refines
        # it once)
        unconfirmed = (
            f"node traces suggest {n_trace} moving links, but the object clouds show no chain "
            f"({rinfo.chain_failed})"
        )
    elif rinfo.refined and len(refined) > 1 and (still := _still_joints(refined)):
        names = [refined[i].name or str(i) for i in still]
        refined, refined_states = _without_joints(refined, refined_states, still)
        rep.notes.append(
            f"the chain refinement leaves joint(s) {names} that do not move (a revolute joint "
            f"under {STILL_SWEEP_DEG:g} deg, a slide under {1e3 * STILL_TRAVEL_M:g} mm): "
            f"dropped, vision-only joint count {len(refined)}"
        )
    if unconfirmed:
        found, found_states = _joint_from_clouds(
            rep, seen, eye, params, why=unconfirmed, recording=recording, rest=rest
        )
        if not found:
            if n_trace == 1 or rinfo.chain_failed:
                rep.trace_joints = []
                rep.trace_analysis.joints = []
                rep.notes.append(
                    "no vision-only joint: the node traces' "
                    + ("joint is" if n_trace == 1 else "joints are")
                    + " dropped"
                )
            if rinfo.chain_failed:
                rep.vision_joint_count = 1  # one moving part, its joint not confirmed
            return True  # else the coarse chain stays (the note says why)
        refined, refined_states = found, found_states
    elif not rinfo.refined:
        rep.notes.append(f"trace joints not refined on the object clouds: {rinfo.reason}")
        return False
    if len(refined) != n_trace:
        rep.vision_joint_count = len(refined)
    rep.trace_joints = refined
    rep.trace_analysis.joints = refined
    rep.trace_analysis.frame_states = refined_states
    return bool(unconfirmed)


def build_model(
    recording,
    name: str | None = None,
    params: BuildParams | None = None,
    progress: ProgressFn | None = None,
) -> tuple[ArticulatedModel, BuildReport]:
    """Build the model Obj = (S, J, f) of eq. (1) from a recording.

    Parameters
    ----------
    recording : artimodel.io.Recording
    name : str, optional
        Model name (default: the recording's object name).
    params : BuildParams, optional
    progress : callable (stage, fraction), optional

    Returns
    -------
    model : ArticulatedModel
    report : BuildReport

    Raises
    ------
    VisionError, KinematicsError, HapticsError
        When the recording holds too little to model the object (messages say what).
    """
    from .kinematics import (
        analyse_traces,
        fit_joint_from_demos,
        make_state_reference,
        path_score,
        refit_for_hand_slip,
        track_nodes,
    )

    params = params or BuildParams()
    rep = BuildReport()
    n = recording.n_frames
    if n < 2:
        raise VisionError(
            f"Expected at least 2 depth frames in {recording.path} to see the object move, got {n}"
        )
    idx = np.arange(n)
    if params.max_frames is not None and n > params.max_frames:
        idx = np.unique(np.round(np.linspace(0, n - 1, params.max_frames)).astype(np.int64))
    rep.frame_indices = idx

    # --- vision: one frame at a time -------------------------------------------------------
    t0 = time.perf_counter()
    eye = recording.meta.T_cam2world[:3, 3]
    for k, i in enumerate(idx):
        pts = recording.points(int(i))
        try:
            obs = observe(pts, robot_pose_for_frame(recording, int(i)), params, view_point=eye)
        except VisionError as exc:  # no object in this frame: the others may still do
            obs = FrameObservation(None, None, f"no object: {exc}")
        rep.observations.append(obs)
        report(progress, "skeletons", (k + 1) / len(idx))
    rep.timings["vision"] = time.perf_counter() - t0
    failed = [int(i) for i, o in zip(idx, rep.observations, strict=True) if o.skeleton is None]
    if failed:
        first = next(o.error for o in rep.observations if o.skeleton is None)
        rep.notes.append(f"no skeleton in frames {failed} (first: {first})")
    demos = [d for d in recording.demos if d.n_samples >= 3]
    n_good = sum(o.skeleton is not None for o in rep.observations)
    if n_good < 2 and not demos:
        raise VisionError(
            f"Expected a skeleton in at least 2 frames of {recording.path} (or demonstrations), "
            f"got {n_good}: {rep.observations[0].error if rep.observations else ''}"
        )

    # --- kinematics: traces, joint count, joints ---------------------------------------------
    t0 = time.perf_counter()
    # frames of the object at rest before the demonstration (arm parked, nothing moves) serve
    # the state reference, not the vision-only joint (node traces, refinement on the clouds):
    # the arm appearing between them and the first frame of the demonstration would read as
    # motion, and the parts it hides in every later frame as a moving link
    at_rest = _rest_frames(recording, recording.timestamps[idx])
    seen = np.flatnonzero(~at_rest)  # the frames of the vision-only joint
    node_sets = [
        o.skeleton.nodes if o.skeleton is not None else np.zeros((0, 3))
        for o in (rep.observations[k] for k in seen)
    ]
    if demos:
        rep.demo_fit = fit_joint_from_demos(
            [d.position for d in demos],
            method=params.joint_method,
            random_state=params.random_state,
        )
        rep.demo_path_score = path_score(
            rep.demo_fit, np.concatenate([d.position for d in demos]), keep=1.0
        )
    single_explains = rep.demo_fit is not None and rep.demo_path_score <= params.max_path_score
    n_joints = 1 if demos else 0
    n_seen = sum(len(n) > 0 for n in node_sets)
    clouds_alone = False  # the vision-only joint was sought on the object clouds alone
    if n_seen >= 2:
        rep.traces = track_nodes(node_sets)
        try:
            rep.trace_analysis = analyse_traces(rep.traces, method=params.joint_method)
            rep.vision_joint_count = int(rep.trace_analysis.count.n_joints)
            if rep.vision_joint_count == 1 and rep.demo_fit is not None and not single_explains:
                # the traces' one-joint test merged links that the demonstrations show are not
                # one joint: the handle path leaves every single joint's path
                apart = analyse_traces(rep.traces, method=params.joint_method, one_joint_test=False)
                if apart.count.n_joints > 1:
                    rep.notes.append(
                        "one joint moves every skeleton node, but it explains the demonstrated "
                        f"handle path only to {100 * rep.demo_path_score:.1f}% of its travel: the "
                        f"traces' {apart.count.n_joints} links are kept apart"
                    )
                    rep.trace_analysis = apart
            rep.trace_joints = list(rep.trace_analysis.joints)
            n_joints = int(rep.trace_analysis.count.n_joints)
        except KinematicsError as exc:
            rep.notes.append(f"node traces gave no joint: {exc}")
        if rep.trace_joints and params.refine_trace_joints:
            t_ref = time.perf_counter()
            clouds_alone = _refine_trace_joints(
                rep, seen, eye, params, recording, np.flatnonzero(at_rest)
            )
            rep.timings["refine"] = time.perf_counter() - t_ref
            n_joints = max(len(rep.trace_joints), 1 if demos else 0)
    else:
        rep.notes.append(
            f"skeletons in {n_seen} frame(s) only (rest frames aside): no node traces, no joint "
            "count from vision"
        )
    vision_states = None if rep.trace_analysis is None else rep.trace_analysis.frame_states
    if not rep.trace_joints and params.refine_trace_joints and not clouds_alone:
        # the skeleton does not move where a part of the object does (a drawer below a tall
        # cabinet's body line): the moving part sought on the object clouds alone
        t_ref = time.perf_counter()
        found, vision_states = _joint_from_clouds(
            rep, seen, eye, params, recording=recording, rest=np.flatnonzero(at_rest)
        )
        rep.timings["refine"] = time.perf_counter() - t_ref
        if found:
            rep.trace_joints = found
            rep.vision_joint_count = len(found)
    if not rep.trace_joints and demos:
        rep.notes.append("no joint from vision: the joint comes from the demonstrations alone")
    report(progress, "joints", 0.5)
    joints: list[Joint]
    if n_joints > 1 and single_explains:
        rep.notes.append(
            f"node traces suggest {n_joints} moving links, but one joint explains the "
            f"demonstrated handle path (RMS deviation {100 * rep.demo_path_score:.1f}% of its "
            "travel): modelled as a single joint"
        )
        n_joints = 1
    if n_joints <= 1 and rep.demo_fit is not None:
        if not single_explains:
            rep.notes.append(
                f"one joint explains the demonstrations only to {100 * rep.demo_path_score:.1f}% "
                "of their travel, but the node traces show no second moving link"
            )
        joints = [rep.demo_fit.joint]
        if params.hand_slip:
            joints[0], slip = refit_for_hand_slip(joints[0], [d.position for d in demos])
            if slip["n_demos_used"]:
                rep.notes.append(
                    f"axis refitted for the hand sliding along the handle ({slip['n_demos_used']} "
                    f"demonstrations): turned by {slip['axis_change_deg']:.2f} deg, residual "
                    f"{1e3 * slip['rms_before_m']:.2f} -> {1e3 * slip['rms_after_m']:.2f} mm"
                )
        if not joints[0].name:
            joints[0].name = "joint_0"
    elif rep.trace_joints:
        joints = rep.trace_joints
    else:
        raise KinematicsError(
            f"No joint found in {recording.path}: the skeleton nodes do not move, or the object "
            "clouds do not confirm their motion, and there are no demonstrations; record frames "
            "while the object moves, or demonstrations"
        )
    rep.timings["kinematics"] = time.perf_counter() - t0
    report(progress, "joints", 1.0)

    # --- joint state of every frame in the model's convention --------------------------------
    t_frames = recording.timestamps[idx]
    frame_states = None
    if len(joints) == 1 and demos and joints[0].type is not JointType.RIGID:
        frame_states = _frame_states_from_demo(recording, joints[0], t_frames)
    if frame_states is None and vision_states is not None and rep.trace_joints:
        fs_seen = np.asarray(vision_states, dtype=float).reshape(len(seen), -1)
        frame_states = np.full((len(idx), fs_seen.shape[1]), np.nan)
        frame_states[seen] = fs_seen  # rest frames: unknown from the traces
        if frame_states.shape[1] != len(joints):
            frame_states = None
    rep.frame_states = frame_states

    # --- haptics -----------------------------------------------------------------------------
    t0 = time.perf_counter()
    policy = None
    if params.learn_force and len(joints) == 1 and len(demos) >= 2:
        from .haptics import demonstration_states, fit_force_policy

        rep.demo_states = demonstration_states(joints[0], demos)
        policy = fit_force_policy(
            joints[0],
            demos,
            velocity_input=params.force_velocity_input,
            acceleration_input=params.force_velocity_input and params.force_acceleration_input,
            random_state=params.random_state,
        )
    elif params.learn_force and len(joints) > 1:
        rep.notes.append("force policy not learned: learned for single-joint objects only")
    rep.timings["haptics"] = time.perf_counter() - t0
    report(progress, "force policy", 1.0)

    # --- state reference and reference skeleton ----------------------------------------------
    t0 = time.perf_counter()
    ref_points = ref_link = ref_state = None
    # the reference frame: the frame with the most object points among those with a known
    # state (a rest frame, when there is one: it shows what the arm hides in the others). The
    # model's skeleton (seen at reference_state) comes from a frame with the arm on the handle,
    # as the frames the model will be asked about: the one nearest to the reference in state
    # (a rest frame's own skeleton, of the object without the arm, recognised the new frames
    # less well: dishwasher 90 -> 60 %, tap 100 -> 54 % top-1 in the standard evaluation)
    with_skeleton = [k for k, o in enumerate(rep.observations) if o.skeleton is not None]
    skeleton_frame = with_skeleton[0] if with_skeleton else None
    usable = []
    if frame_states is not None:
        usable = [
            k
            for k, o in enumerate(rep.observations)
            if len(o.points) >= 10 and np.all(np.isfinite(frame_states[k]))
        ]
    if usable:

        def largest(frames: list[int]) -> list[int]:
            return [max(frames, key=lambda k: len(rep.observations[k].points))] if frames else []

        # the largest frame, else (no point labelled moving) the largest with the arm on the
        # handle; a frame with over 1.5 times the points of the largest rest frame (the object
        # without the arm: about the most it can show) holds something else and is passed over
        # (measured once: cabinet door seed 2, 83k points against 35k at rest, left the
        # reference with no moving point and the state estimate 41 deg off)
        rest = [len(rep.observations[k].points) for k in usable if at_rest[k]]
        cap = 1.5 * max(rest) if rest else np.inf
        plausible = [k for k in usable if len(rep.observations[k].points) <= cap]
        held = [k for k in plausible if not at_rest[k]]
        tries = dict.fromkeys(largest(plausible) + largest(held))
        for k_try in tries:
            ref_points, ref_link, ref_state = make_state_reference(
                [rep.observations[k].points for k in usable],
                frame_states[usable],
                joints,
                reference_frame=usable.index(k_try),
                link_points=_grasp_points(joints, demos, frame_states[k_try]),
            )
            if not joints or np.any(ref_link >= 0):
                break
            rep.notes.append(f"state reference on frame {int(idx[k_try])}: no moving point")
        if joints and not np.any(ref_link >= 0):
            ref_points = ref_link = ref_state = None
        skel = [k for k in usable if rep.observations[k].skeleton is not None]
        skel_held = [k for k in skel if not at_rest[k]] or skel
        if skel_held and ref_state is not None:
            gap = [float(np.max(np.abs(frame_states[k] - ref_state))) for k in skel_held]
            skeleton_frame = skel_held[int(np.argmin(gap))]
    else:
        rep.notes.append("no state reference: the frames' joint states are unknown")
    rep.timings["reference"] = time.perf_counter() - t0
    report(progress, "reference", 1.0)

    model = ArticulatedModel(
        name=name or recording.meta.object,
        skeleton=None if skeleton_frame is None else rep.observations[skeleton_frame].skeleton,
        joints=joints,
        force_policy=policy,
        reference_points=ref_points,
        reference_link=ref_link,
        reference_state=ref_state,
        provenance={
            "source": str(recording.path),
            "object": recording.meta.object,
            "artimodel_version": __version__,
            "seed": (recording.meta.extra.get("simulator") or {}).get(
                "seed", recording.meta.extra.get("seed")
            ),
            "joint_method": params.joint_method,
            "n_frames": int(len(idx)),
            "n_demos": len(demos),
            "joint_source": "demonstrations" if rep.demo_fit is not None else "node traces",
        },
    )
    return model, rep


def estimate_state(model: ArticulatedModel, object_points: ArrayLike) -> NDArray[np.float64]:
    """Current joint state(s) of the modelled object from its cloud in one frame.

    Parameters
    ----------
    model : ArticulatedModel
        Needs ``reference_points`` (built by :func:`build_model`).
    object_points : array-like, shape (n_points, 3)

    Returns
    -------
    states : ndarray, shape (n_joints,)
    """
    from .kinematics import estimate_joint_state

    if model.reference_points is None or model.reference_state is None:
        raise KinematicsError(
            f"Model {model.name!r} has no state reference; rebuild it with `artimodel model` from "
            "a recording whose frames show the object moving"
        )
    return estimate_joint_state(
        model.joints,
        model.reference_points,
        model.reference_link,
        model.reference_state,
        object_points,
    )


@dataclass
class PlanResult:
    """Result of :func:`plan`.

    Attributes
    ----------
    state : ndarray, shape (n_joints,)
        Estimated current joint state(s).
    profile : artimodel.haptics.Profile
        States and forces from the current state to the goal.
    observation : FrameObservation
    """

    state: NDArray[np.float64]
    profile: Any
    observation: FrameObservation


def plan(
    model: ArticulatedModel,
    points_world: ArrayLike,
    goal: str = "open-close",
    robot=None,
    params: BuildParams | None = None,
    n_points: int = 200,
    view_point: ArrayLike | None = None,
) -> PlanResult:
    """Estimate the current state from one frame and generate the force profile of a task.

    Parameters
    ----------
    model : ArticulatedModel
        With a force policy.
    points_world : array-like, shape (n_points, 3)
    goal : {"open-close", "open", "close"}
    robot : artimodel.vision.RobotPose, optional
    params : BuildParams, optional
    n_points : int
    view_point : array-like, shape (3,), optional
        Camera position in the world (see :func:`observe`).

    Returns
    -------
    PlanResult
    """
    from .errors import HapticsError

    if model.force_policy is None:
        raise HapticsError(
            f"Model {model.name!r} has no force policy (it was built without demonstrations); "
            "rebuild it from a recording with at least two demonstrations"
        )
    obs = observe(points_world, robot, params, view_point=view_point)
    state = estimate_state(model, obs.points)
    joint = model.joints[model.force_policy.joint]
    s = float(state[model.force_policy.joint])
    profile = model.force_policy.profile(
        s,
        goal,
        n_points=n_points,
        open_state=joint.upper if joint.upper > joint.lower else None,
        closed_state=joint.lower if joint.upper > joint.lower else None,
    )
    return PlanResult(state=state, profile=profile, observation=obs)
