"""Simulated recordings: depth frames at 30 Hz during kinesthetic demonstrations, demonstrations at
1 kHz and the simulator's ground truth, written with :class:`artimodel.io.RecordingWriter`.

As a real recording would, the camera sees the object at rest before the arm reaches it: the
``rest_frames`` depth frames (default 1) that come first are taken about a second before the
first demonstration starts, with the object in the state that demonstration starts from and the
arm parked clear of the camera's view of the object (:func:`clear_arm_pose`); the frames'
ground-truth state and robot pose are recorded as for every frame. They come in addition to the
``frames`` that span the first demonstration's opening, with the arm holding the handle (it hides
part of a small link such as a tap's lever in all of them), and their noise is drawn from a stream
of their own: everything else in the recording is the same bytes with and without them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SimulationError
from ..io.recording import Demonstration, DemoTruth, RecordingMeta, RecordingWriter
from ..progress import report
from ..types import Intrinsics, JointType
from .camera import KinectCamera, apply_kinect_noise
from .ground_truth import demo_truth_force
from .objects import ObjectSpec, object_spec
from .teaching import FORCE_NOISE_N, POSITION_NOISE_M, DemoPlan, make_plan, teach
from .world import LABEL_BACKGROUND, LABEL_ROBOT, ROBOT_URDF, World

__all__ = [
    "simulate_recording",
    "render_frame",
    "make_world",
    "object_joints",
    "place_camera",
    "label_mask",
    "FRAME_RATE",
    "FORCE_RATE",
    "DEFAULT_FRAMES",
    "DEFAULT_DEMOS",
    "DEFAULT_DEMO_S",
    "DEFAULT_REST_FRAMES",
    "clear_arm_pose",
]

FRAME_RATE = 30.0
FORCE_RATE = 1000.0
DEFAULT_FRAMES = 30
DEFAULT_DEMOS = 3
DEFAULT_DEMO_S = 7.0
DEFAULT_REST_FRAMES = 1
#: Rest frames are taken this long [s] (at least) before the first demonstration starts.
REST_LEAD_S = 1.0
#: Second entry of the rest frames' noise seed sequence ([seed, REST_STREAM]).
REST_STREAM = 0x5E57
#: Parking candidates: the arm's rest posture turned about its base joint by these angles [deg]
#: away from the direction of the object (0: the rest posture itself, reaching towards it).
PARK_YAWS_DEG = (90.0, -90.0, 135.0, -135.0, 0.0)
NOISES = ("kinect", "none")


def _check_int(value: Any, name: str, flag: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise SimulationError(
            f"Expected {name} to be an integer >= {minimum}, got {value!r}; pass {flag} N with "
            f"N >= {minimum}"
        )
    return int(value)


def _check_out(out: str | os.PathLike[str]) -> Path:
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise SimulationError(
            f"Cannot write the recording to {path}: a file of that name exists; "
            "choose another --out"
        )
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise SimulationError(
            f"Cannot write the recording to {path}: its folder {parent} does not "
            "exist; create it first or choose another --out"
        )
    if not os.access(parent, os.W_OK):
        raise SimulationError(
            f"Cannot write the recording to {path}: folder {parent} is not "
            "writable; choose another --out"
        )
    return path


def make_world(
    object_name: str | None = None,
    urdf: str | os.PathLike[str] | None = None,
    joint: str | None = None,
    spec: ObjectSpec | None = None,
) -> World:
    """Build the simulated world (robot, object, floor, wall) for a built-in object or a URDF."""
    if spec is None:
        spec = object_spec(object_name, urdf, joint)
    return World(spec)


def _in_view(cam: KinectCamera, world_corners: NDArray, min_depth_m: float) -> bool:
    """Every corner in ``cam``'s view with a 3 % margin and at least ``min_depth_m`` deep."""
    T = cam.T_cam2world
    pc = (world_corners - T[:3, 3]) @ T[:3, :3]
    if not np.all(pc[:, 2] > min_depth_m):
        return False
    u = cam.intrinsics.fx * pc[:, 0] / pc[:, 2] + cam.intrinsics.cx
    v = cam.intrinsics.fy * pc[:, 1] / pc[:, 2] + cam.intrinsics.cy
    W, H = cam.intrinsics.width, cam.intrinsics.height
    return bool(
        u.min() > 0.03 * W and u.max() < 0.97 * W and v.min() > 0.03 * H and v.max() < 0.97 * H
    )


def _frame_camera(world_corners: NDArray, target: NDArray, start: NDArray, back: NDArray):
    """Move the eye back (and up) from ``start`` along ``back`` until every corner is in view
    with a 3 % margin; the last candidate when none fits."""
    cam = None
    for extra in np.arange(0.0, 3.0, 0.05):
        eye = start + back * (0.35 + extra) + np.array([0, 0, 0.2 * extra])
        cam = KinectCamera.looking_at(eye, target)
        if _in_view(cam, world_corners, 0.6):
            return cam
    return cam


def _approach(
    cam: KinectCamera, world_corners: NDArray, target: NDArray, arm_points: NDArray
) -> KinectCamera:
    """Move ``cam``'s eye towards ``target`` along its line of sight, in ``APPROACH_STEP_M``
    steps, while every corner stays in view (3 % margin) at least ``MIN_RANGE_M`` deep and the
    eye stays ``ARM_CLEARANCE_M`` from every point of the arm (``arm_points``, shape (n, 3)): a
    small object then fills more of the view, and both the Kinect's noise (it grows with the
    square of the depth) and the object's pixels (they fall with it) gain. The input camera
    when no step is possible."""
    eye = cam.T_cam2world[:3, 3]
    ray = eye - target
    dist = float(np.linalg.norm(ray))
    ray = ray / dist
    best = cam
    for d in np.arange(dist - APPROACH_STEP_M, 0.0, -APPROACH_STEP_M):
        e = target + d * ray
        if len(arm_points) and np.linalg.norm(arm_points - e, axis=1).min() < ARM_CLEARANCE_M:
            break
        c = KinectCamera.looking_at(e, target)
        if not _in_view(c, world_corners, MIN_RANGE_M):
            break
        best = c
    return best


# Camera candidates: azimuth of the "behind the robot" direction [deg] and eye height [m]. The
# first is the plain "straight behind" mount; the others swing it sideways and up so that the arm
# and an edge-on panel (a car door opening towards the robot) do not hide the moving links.
CAMERA_AZIMUTHS_DEG = (0.0, -25.0, 25.0, -50.0, 50.0)
CAMERA_HEIGHTS_M = (1.8, 2.2)
CAMERA_SCORE_FRACTIONS = (0.0, 0.5, 1.0)
#: ``camera="near"`` (:func:`_approach`): the step [m], the swept volume's least depth [m] (the
#: Kinect v1's near limit in its default mode is 0.8 m) and the eye's least distance [m] to the
#: arm's link frames and the segments between them (its links are up to 0.1 m thick, the sensor
#: 0.07 m).
APPROACH_STEP_M = 0.05
MIN_RANGE_M = 0.8
ARM_CLEARANCE_M = 0.3
#: The camera placements (:func:`place_camera`).
CAMERAS = ("framed", "near")
_SCORE_W, _SCORE_H = 320, 240


def _score_render(world: World, cam: KinectCamera) -> tuple[NDArray, NDArray]:
    """Low-resolution render (``_SCORE_W`` x ``_SCORE_H``) from ``cam`` for scoring views:
    the z-buffer and the label mask (:func:`label_mask`), both shape (H, W)."""
    from .camera import FAR, FOV_V_DEG, NEAR

    pb = world.pb
    T = cam.T_cam2world
    eye = T[:3, 3]
    view = pb.computeViewMatrix(eye.tolist(), (eye + T[:3, 2]).tolist(), (-T[:3, 1]).tolist())
    proj = pb.computeProjectionMatrixFOV(FOV_V_DEG, _SCORE_W / _SCORE_H, NEAR, FAR)
    _, _, _, buf, seg = pb.getCameraImage(
        _SCORE_W,
        _SCORE_H,
        view,
        proj,
        renderer=pb.ER_TINY_RENDERER,
        flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
    )
    zbuf = np.asarray(buf, dtype=np.float64).reshape(_SCORE_H, _SCORE_W)
    lab = label_mask(world, np.asarray(seg, dtype=np.int64).reshape(_SCORE_H, _SCORE_W))
    return zbuf, lab


def _visible_link_pixels(world: World, cam: KinectCamera, n_links: int) -> NDArray:
    """Expected pixels of each moving link (labels 11 + k) that return depth, in a
    low-resolution render, shape (n_links,): each pixel weighted by the probability that the
    Kinect model keeps it at its incidence angle (a panel seen edge-on returns almost nothing).
    """
    from .camera import FAR, FOV_V_DEG, NEAR, _normals_cos

    zbuf, lab = _score_render(world, cam)
    depth = FAR * NEAR / (FAR - (FAR - NEAR) * zbuf)
    depth[zbuf >= 1.0 - 1e-7] = 0.0
    f = (_SCORE_H / 2) / math.tan(math.radians(FOV_V_DEG) / 2)
    intr = Intrinsics(_SCORE_W, _SCORE_H, f, f, _SCORE_W / 2, _SCORE_H / 2 - 0.5, 1000.0)
    ang = np.degrees(np.arccos(np.clip(_normals_cos(depth, intr), 0.0, 1.0)))
    keep = 1.0 - np.clip((ang - 70.0) / 12.0, 0.0, 1.0)  # camera._grazing_drop
    return np.array([float(keep[lab == 11 + k].sum()) for k in range(n_links)])


def _object_pixels(world: World, cam: KinectCamera) -> int:
    """Pixels of the object (base and every link) in a low-resolution render from ``cam``."""
    return int(np.sum(_score_render(world, cam)[1] >= 10))


def clear_arm_pose(world: World, cam: KinectCamera) -> NDArray[np.float64]:
    """An arm posture out of the camera's view of the object (where the robot waits before it
    reaches for the handle), shape (7,).

    The arm's rest posture (``world.ARM_REST``) turned about the base joint away from the object
    by each of ``PARK_YAWS_DEG``; the candidate under which the camera sees the most object pixels
    (low-resolution render, object at its current state) wins, the first on a tie. Deterministic;
    the arm is left where it was.
    """
    from .world import ARM_REST

    saved = world.arm_state()[0]
    swept = world.swept_points()
    c = 0.5 * (swept.min(axis=0) + swept.max(axis=0))
    toward = math.atan2(float(c[1]), float(c[0]))  # base at the world origin
    best_q, best_n = None, -1
    try:
        for yaw in PARK_YAWS_DEG:
            q = ARM_REST.copy()
            a = toward + math.radians(yaw)
            q[0] = float(np.clip(math.atan2(math.sin(a), math.cos(a)), -2.9, 2.9))
            world.set_arm(q)
            n = _object_pixels(world, cam)
            if n > best_n:
                best_q, best_n = q, n
    finally:
        world.set_arm(saved)
    return best_q


def place_camera(world: World, camera: str = "framed") -> KinectCamera:
    """The Kinect above and behind the robot, looking at the object, far enough back that the
    object's whole swept volume is in view (with a 3 % margin).

    Among a few mounts behind the robot (``CAMERA_AZIMUTHS_DEG`` x ``CAMERA_HEIGHTS_M``), the one
    that best sees the moving links while the arm holds the handle is chosen: the score is the
    fewest pixels any moving link covers over a few joint states (``CAMERA_SCORE_FRACTIONS`` of
    the range, arm on the handle by IK) in a low-resolution render. A car door opening towards
    the robot turns edge-on to a camera straight behind it and the arm then hides what is left;
    the chosen mount sees the panel through the whole opening. Deterministic (no noise, no
    seed); the object and arm states are restored.

    ``camera="near"``: every mount is first brought towards the object along its line of sight
    (:func:`_approach`) while the swept volume stays in view at least ``MIN_RANGE_M`` deep and the
    eye ``ARM_CLEARANCE_M`` from the arm on the handle at those states; then scored. A small
    object spans a seventh of the image's width from the framed mount (the tap: 2.0 m away,
    Kinect noise 6 mm and depth steps 11 mm there) and is seen from 1 m instead (1.9 and
    2.9 mm). Not
    the default: in the standard evaluation it helped some vision-only joints and broke others
    (docs/simulator.md).
    """
    if camera not in CAMERAS:
        raise SimulationError(
            f"Expected camera one of {list(CAMERAS)}, got {camera!r}; use --camera framed "
            "(the default) or near"
        )
    near = camera == "near"
    corners = world.swept_points()
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    target = 0.5 * (lo + hi)
    dxy = target[:2] / max(float(np.linalg.norm(target[:2])), 1e-9)
    base_az = math.atan2(-dxy[1], -dxy[0])
    n = world.n_joints
    saved_obj = world.object_state()[0]
    saved_arm = world.arm_state()[0]
    s_lo, s_hi = world.state_limits()
    # the recorded frames span the first demonstration's opening: up to demo_fraction of the range
    s_hi = s_lo + np.array([jp.demo_fraction for jp in world.spec.joints]) * (s_hi - s_lo)
    try:
        # the arm on the handle at a few states (None: unreachable, scored without the arm)
        poses, q_arm = [], None
        for f in CAMERA_SCORE_FRACTIONS if n else ():
            world.set_object_state(s_lo + f * (s_hi - s_lo))
            try:
                q_arm = world.ik_to_handle(0.0, q_arm)
            except Exception:  # noqa: BLE001 - an unreachable state scores without the arm
                poses.append(None)
                continue
            world.set_arm(q_arm)
            poses.append(q_arm)
        arm_points = np.concatenate(
            [_arm_points(world, q) for q in poses if q is not None and near] or [np.zeros((0, 3))]
        )
        cams = []
        for h in CAMERA_HEIGHTS_M:
            for az in CAMERA_AZIMUTHS_DEG:
                a = base_az + math.radians(az)
                back = np.array([math.cos(a), math.sin(a), 0.0])
                cam = _frame_camera(corners, target, np.array([0.0, 0.0, h]), back)
                cams.append(_approach(cam, corners, target, arm_points) if near else cam)
        if n == 0 or len(cams) == 1:
            return cams[0]
        scores = np.full(len(cams), np.inf)
        q_arm = saved_arm
        for f, q in zip(CAMERA_SCORE_FRACTIONS, poses, strict=True):
            world.set_object_state(s_lo + f * (s_hi - s_lo))
            q_arm = q_arm if q is None else q  # unreachable: the last pose reached
            world.set_arm(q_arm)
            for c, cam in enumerate(cams):
                scores[c] = min(scores[c], float(_visible_link_pixels(world, cam, n).min()))
    finally:
        world.set_object_state(saved_obj)
        world.set_arm(saved_arm)
    # prefer the plain mount unless another sees clearly more (10 %)
    best = int(np.argmax(scores))
    if scores[best] <= 1.1 * scores[0]:
        best = 0
    return cams[best]


def _arm_points(world: World, q: NDArray) -> NDArray[np.float64]:
    """Points along the arm at joint positions ``q`` (its base, link frames and the segments
    between them every 2 cm), shape (n, 3). The arm is left at ``q``."""
    pb = world.pb
    world.set_arm(q)
    knots = [np.asarray(pb.getBasePositionAndOrientation(world.robot)[0], dtype=float)]
    for j in range(pb.getNumJoints(world.robot)):
        knots.append(np.asarray(pb.getLinkState(world.robot, j)[4], dtype=float))
    pts = [knots[0]]
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        k = max(int(np.ceil(np.linalg.norm(b - a) / 0.02)), 1)
        pts.extend(a + (b - a) * t for t in np.linspace(0.0, 1.0, k + 1)[1:])
    return np.array(pts)


def label_mask(world: World, seg: NDArray) -> NDArray[np.uint16]:
    """Per-pixel labels from PyBullet's segmentation buffer, shape (height, width): 0 background
    (floor, wall, nothing), 1 robot, 10 object base, 11 + k object link moved by joint k."""
    seg = np.asarray(seg, dtype=np.int64)
    uid = np.where(seg >= 0, seg & ((1 << 24) - 1), -1)
    link = np.where(seg >= 0, (seg >> 24) - 1, -2)
    out = np.full(seg.shape, LABEL_BACKGROUND, dtype=np.uint16)
    out[uid == world.robot] = LABEL_ROBOT
    for lk, lab in world.link_labels().items():
        out[(uid == world.obj) & (link == lk)] = lab
    return out


def _noisy(depth: NDArray, intr: Intrinsics, noise: str, rng: np.random.Generator) -> NDArray:
    if noise == "kinect":
        return apply_kinect_noise(depth, intr, rng)
    d = depth.copy()
    d[(d < 0.5) | (d > 4.5)] = 0.0
    return d


def _initial_states(
    world: World, initial_state: ArrayLike | None, leave_room: bool = True
) -> NDArray:
    lo, hi = world.state_limits()
    if initial_state is None:
        return np.clip(np.zeros(world.n_joints), lo, hi)
    s = np.atleast_1d(np.asarray(initial_state, dtype=float)).reshape(-1)
    if s.size == 1 and world.n_joints > 1:
        s = np.r_[s, np.zeros(world.n_joints - 1)]
    if s.size != world.n_joints or not np.all(np.isfinite(s)):
        raise SimulationError(
            f"Expected an initial state with {world.n_joints} value(s), got {initial_state!r}"
        )
    unit = "rad" if world.joints[0].type is JointType.REVOLUTE else "m"
    top = hi - 0.05 * (hi - lo) if leave_room else hi
    if np.any(s < lo - 1e-9) or np.any(s > top + 1e-9):
        why = " (the joint range, leaving room to open)" if leave_room else " (the joint range)"
        raise SimulationError(
            f"Expected the initial state within [{lo.round(4).tolist()}, "
            f"{top.round(4).tolist()}] {unit}{why}, got {s.tolist()}; pass --initial-state X "
            "in that range"
        )
    return np.clip(s, lo, hi)


def _check_noise(noise: str) -> str:
    if noise not in NOISES:
        raise SimulationError(f"Expected noise one of {list(NOISES)}, got {noise!r}")
    return noise


def _handle_half_length(world: World) -> float:
    return 0.05


def _grasp(world: World, offset: float, q_arm: NDArray | None = None) -> NDArray:
    q = world.ik_to_handle(offset, q_arm)
    world.set_arm(q)
    err = float(np.linalg.norm(world.ee_world() - world.handle_world(offset)))
    if err > 5e-3:
        raise SimulationError(
            f"The robot cannot reach the handle of {world.spec.name!r} (IK error {err * 1000:.0f} "
            "mm); the object is placed out of reach"
        )
    world.grasp(offset)
    return q


@dataclass
class _FrameSchedule:
    steps: dict[int, int]  # step index -> frame index


def _frame_schedule(plan: DemoPlan, frames: int, dt: float) -> _FrameSchedule:
    """Frames on the 30 Hz grid, spread evenly over the opening part of the plan."""
    n_grid = int(math.floor(plan.opening_duration * FRAME_RATE + 1e-9))
    if frames > n_grid:
        raise SimulationError(f"internal: {frames} frames need a longer opening ({n_grid} slots)")
    idx = (
        np.unique(np.rint(np.linspace(1, n_grid, frames)).astype(int))
        if frames
        else np.zeros(0, int)
    )
    steps = {int(round(k / FRAME_RATE / dt)) - 1: f for f, k in enumerate(idx)}
    return _FrameSchedule(steps)


def simulate_recording(
    object_name: str | None,
    out: str | os.PathLike[str],
    frames: int = DEFAULT_FRAMES,
    demos: int = DEFAULT_DEMOS,
    seed: int = 0,
    noise: str = "kinect",
    initial_state: ArrayLike | None = None,
    urdf: str | os.PathLike[str] | None = None,
    joint: str | None = None,
    progress: Callable[[str, float], None] | None = None,
    demo_duration_s: float = DEFAULT_DEMO_S,
    rest_frames: int = DEFAULT_REST_FRAMES,
    camera: str = "framed",
) -> Path:
    """Simulate kinesthetic teaching of an object and write a recording directory.

    Depth frames on the 30 Hz grid: first ``rest_frames`` of the object at rest before the first
    demonstration (arm parked clear, :func:`clear_arm_pose`; times about one second before the
    demonstration's clock starts, i.e. negative), then ``frames`` during the opening of the first
    demonstration, with the arm in view; then ``demos``
    demonstrations (the first is the one seen by the camera) are written at 1 kHz with the wrist
    sensor's force, and the ground truth (every frame's state and arm pose).

    Parameters
    ----------
    object_name : str or None
        Built-in object (``artimodel.sim.BUILTIN_OBJECTS``), or a name for the URDF object.
    out : path
        Recording directory (written atomically; replaced if it exists).
    frames, demos : int
        Number of depth frames during the first demonstration's opening and of demonstrations
        (>= 0).
    seed : int
        Same seed, same bytes.
    noise : {"kinect", "none"}
    initial_state : float or array-like, shape (n_joints,), optional
        Joint state(s) the object starts in (default: closed, 0).
    urdf, joint : optional
        Any URDF and the name of the joint to model.
    progress : callable (stage, fraction), optional
    demo_duration_s : float
        Mean duration of a demonstration [s] (varied by +-15 %).
    rest_frames : int
        Frames of the object at rest, arm clear, before the first demonstration (>= 0; none when
        ``frames`` is 0). The recording has ``frames + rest_frames`` depth frames; the rest
        frames' noise has its own random stream, so the other frames, the demonstrations and the
        ground truth are the same bytes as with ``rest_frames=0``.
    camera : {"framed", "near"}
        The camera placement (:func:`place_camera`; stored in the recording's meta).

    Returns
    -------
    path : Path
    """
    frames = _check_int(frames, "the number of frames", "--frames")
    rest_frames = _check_int(rest_frames, "the number of rest frames", "--rest-frames")
    rest_frames = rest_frames if frames else 0
    demos = _check_int(demos, "the number of demonstrations", "--demos")
    noise = _check_noise(noise)
    if not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)):
        raise SimulationError(f"Expected an integer seed, got {seed!r}")
    out = _check_out(out)
    if frames == 0 and demos == 0:
        raise SimulationError("Nothing to simulate: pass --frames N or --demos K with N, K > 0")
    rng = np.random.default_rng(int(seed))
    world = make_world(object_name, urdf, joint)
    try:
        return _simulate(
            world,
            out,
            frames,
            demos,
            int(seed),
            noise,
            initial_state,
            rng,
            progress,
            float(demo_duration_s),
            rest_frames,
            camera,
        )
    finally:
        world.close()


def _simulate(
    world,
    out,
    frames,
    demos,
    seed,
    noise,
    initial_state,
    rng,
    progress,
    demo_s,
    n_rest=0,
    camera="framed",
) -> Path:
    spec = world.spec
    start = _initial_states(world, initial_state)
    lo, hi = world.state_limits()
    cam = place_camera(world, camera)
    intr = cam.intrinsics
    fractions = [jp.demo_fraction for jp in spec.joints]
    plans = []
    for _ in range(max(demos, 1)):
        plan = make_plan(
            lo, hi, start, rng, fractions, spec.phased, demo_s, _handle_half_length(world)
        )
        plans.append(plan)
    # the first demonstration is the one the camera records: long enough for the frames
    need = (frames + 1) / FRAME_RATE
    if plans[0].opening_duration < need:
        plans[0].durations = plans[0].durations * (need / plans[0].opening_duration)
    robot_meta = {
        "urdf": ROBOT_URDF,
        "T_base2world": np.eye(4).tolist(),
        "joint_names": [world.pb.getJointInfo(world.robot, j)[1].decode() for j in range(7)],
    }
    meta = RecordingMeta(
        object=spec.name,
        intrinsics=intr,
        T_cam2world=cam.T_cam2world,
        frame_rate=FRAME_RATE,
        force_rate=FORCE_RATE,
        robot=robot_meta,
        extra={
            "simulator": {
                "engine": "pybullet",
                "seed": seed,
                "noise": noise,
                "object": spec.description,
                "force_noise_N": FORCE_NOISE_N,
                "position_noise_m": POSITION_NOISE_M,
            }
        },
    )
    gt_joints = world.ground_truth_joints()
    frame_states: list[NDArray] = []
    total = sum(p.duration for p in plans[: max(demos, 1)])
    done = [0.0]
    with RecordingWriter(out, meta) as writer:
        q_arm = None
        for k, plan in enumerate(plans):
            world.set_object_state(plan.waypoints[0])
            if k == 0 and n_rest:
                # the object at rest before the arm reaches it: arm parked out of view, on the
                # 30 Hz grid about REST_LEAD_S before the demonstration's clock starts
                # (noise from a stream of its own, the arm put back: the rest of the recording
                # is the same with and without rest frames)
                q_park = clear_arm_pose(world, cam)
                q_before, qd_before = world.arm_state()
                rest_rng = np.random.default_rng(np.random.SeedSequence([seed, REST_STREAM]))
                world.set_arm(q_park)
                lead = int(math.ceil(REST_LEAD_S * FRAME_RATE))
                for r in range(n_rest):
                    depth, seg = cam.render(world.pb)
                    t_rest = (r - n_rest - lead + 1) / FRAME_RATE
                    writer.add_frame(
                        _noisy(depth, intr, noise, rest_rng), t_rest, q_park, label_mask(world, seg)
                    )
                    frame_states.append(world.object_state()[0])
                world.set_arm(q_before, qd_before)
            q_arm = _grasp(world, plan.slide(0.0), q_arm)
            schedule = _frame_schedule(plan, frames, world.dt) if k == 0 else _FrameSchedule({})

            def on_step(i: int, t: float, schedule=schedule) -> None:
                f = schedule.steps.get(i)
                if f is None:
                    return
                depth, seg = cam.render(world.pb)
                mask = label_mask(world, seg)
                q, _ = world.arm_state()
                writer.add_frame(_noisy(depth, intr, noise, rng), t, q, mask)
                frame_states.append(world.object_state()[0])

            def prog(x: float, plan=plan) -> None:
                report(progress, "simulating", (done[0] + x * plan.duration) / total)

            trace = teach(world, plan, on_step=on_step, progress=prog)
            done[0] += plan.duration
            if k < demos:
                n = len(trace.t)
                pos = trace.position + rng.normal(0.0, POSITION_NOISE_M, (n, 3))
                force = trace.force_sensor + rng.normal(0.0, FORCE_NOISE_N, (n, 3))
                req = demo_truth_force(world, trace)
                writer.add_demo(
                    Demonstration(t=trace.t, position=pos, force=force),
                    DemoTruth(t=trace.t, state=trace.state, required_force=req),
                )
        extra = {
            "object": spec.name,
            "description": spec.description,
            "handle_link": spec.handle_link,
            "handle_point_link": [float(x) for x in spec.handle_point],
            "handle_dir_link": [float(x) for x in spec.handle_dir],
            "links": world.object_link_names(),
            "link_labels": {str(k): v for k, v in world.link_labels().items()},
            "object_pose": {
                "position": [float(x) for x in spec.position],
                "yaw_rad": float(spec.yaw_rad),
                "scale": float(spec.scale),
            },
            "urdf": str(spec.urdf_path),
            "joint_params": [
                {"name": jp.name, "friction": jp.friction, "damping": jp.damping}
                for jp in spec.joints
            ],
            "demo_grasp_offsets_m": [list(p.slide_m) for p in plans[:demos]],
        }
        writer.set_ground_truth(
            gt_joints, np.array(frame_states).reshape(-1, world.n_joints), extra
        )
    report(progress, "simulating", 1.0)
    return Path(out)


def render_frame(
    object_name: str | None,
    states: ArrayLike,
    seed: int = 0,
    noise: str = "kinect",
    robot_q: ArrayLike | None = None,
    urdf: str | os.PathLike[str] | None = None,
    joint: str | None = None,
    grasp: bool = True,
    camera: str = "framed",
) -> tuple[NDArray, Intrinsics, NDArray, NDArray, NDArray]:
    """Render one depth frame of an object at given joint state(s).

    The robot holds the handle (IK) unless ``robot_q`` is given (or ``grasp=False``: arm parked
    out of the camera's view of the object, :func:`clear_arm_pose`, as the robot waits before it
    reaches for the handle). The camera is placed as in :func:`simulate_recording` for the same
    object and ``camera`` (:func:`place_camera`).

    Returns
    -------
    depth_m : ndarray, shape (480, 640)
    intrinsics : Intrinsics
    T_cam2world : ndarray, shape (4, 4)
    mask : ndarray, shape (480, 640), uint16 labels
    robot_q : ndarray, shape (7,)
    """
    noise = _check_noise(noise)
    rng = np.random.default_rng(int(seed))
    world = make_world(object_name, urdf, joint)
    try:
        cam = place_camera(world, camera)
        s = np.atleast_1d(np.asarray(states, dtype=float)).reshape(-1)
        lo, hi = world.state_limits()
        if s.size != world.n_joints or np.any(s < lo - 1e-9) or np.any(s > hi + 1e-9):
            raise SimulationError(
                f"Expected {world.n_joints} joint state(s) within [{lo.tolist()}, {hi.tolist()}], "
                f"got {s.tolist()}"
            )
        world.set_object_state(s)
        if robot_q is not None:
            q = np.asarray(robot_q, dtype=float).reshape(7)
        elif grasp:
            q = world.ik_to_handle(0.0)
        else:
            q = clear_arm_pose(world, cam)
        world.set_arm(q)
        depth, seg = cam.render(world.pb)
        mask = label_mask(world, seg)
        return _noisy(depth, cam.intrinsics, noise, rng), cam.intrinsics, cam.T_cam2world, mask, q
    finally:
        world.close()


def object_joints(
    object_name: str | None, urdf: str | os.PathLike[str] | None = None, joint: str | None = None
) -> list:
    """The ground-truth joints (world frame, as in ground_truth.json) of an object, without
    simulating a recording."""
    world = make_world(object_name, urdf, joint)
    try:
        return world.ground_truth_joints()
    finally:
        world.close()
