"""A manipulation episode in the simulator: the paper's generalisation task end to end.

The object starts at some joint state; the robot sees one depth frame (arm in view, filtered out),
recognises nothing here (see :mod:`artimodel.recognition`) but estimates the joint state with the
model, generates the force profile of the goal (open fully, then close) and executes it through the
arm with :class:`artimodel.haptics.PolicyController`. The controller knows only what a real robot
knows: its own end-effector position, from which it computes the joint state through the *model's*
joint (never the simulator's). Success is judged against the simulator's ground truth.

Needs the simulator (``pip install 'artimodel[sim]'``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .geometry import joint_state_from_points, points_from_depth
from .types import ArticulatedModel, JointType

__all__ = [
    "EpisodeResult",
    "ModelStateController",
    "robot_meta",
    "observe_sim_frame",
    "run_episode",
]

#: Success tolerances: reach within this of the open limit and then of the closed limit.
GOAL_TOL = {JointType.REVOLUTE: math.radians(2.0), JointType.PRISMATIC: 0.01}


def robot_meta() -> dict[str, Any]:
    """The simulator's robot description, as in a simulated recording's ``meta.robot``."""
    from .sim.recorder import ROBOT_URDF

    return {"urdf": ROBOT_URDF, "T_base2world": np.eye(4).tolist()}


def observe_sim_frame(
    object_name: str | None,
    states,
    seed: int,
    noise: str = "kinect",
    urdf: str | os.PathLike[str] | None = None,
    joint: str | None = None,
    grasp: bool = True,
    camera: str = "framed",
):
    """Render one simulated frame and return its world points and the arm's pose for the filter.

    The arm holds the handle, or with ``grasp=False`` waits parked out of the camera's view of
    the object (:func:`artimodel.sim.render_frame`); ``camera`` is the recording's placement
    (:func:`artimodel.sim.place_camera`).

    Returns
    -------
    points : ndarray, shape (n_points, 3)
    robot : artimodel.vision.RobotPose
    depth_m : ndarray, shape (height, width)
    intrinsics : Intrinsics
    T_cam2world : ndarray, shape (4, 4)
    """
    from .sim import render_frame
    from .vision import RobotPose

    depth, intr, T, _mask, q = render_frame(
        object_name,
        states,
        seed=seed,
        noise=noise,
        urdf=urdf,
        joint=joint,
        grasp=grasp,
        camera=camera,
    )
    pts, _ = points_from_depth(depth, intr, T)
    return pts, RobotPose.from_meta(robot_meta(), q), depth, intr, T


class ModelStateController:
    """Wrap a :class:`PolicyController` so that it sees the joint state computed from the handle
    position through the model's joint (what the robot knows), not the simulator's state.

    Velocity is the finite difference of that state, low-pass filtered (time constant ``tau_s``).
    """

    def __init__(self, inner, joint, tau_s: float = 0.01) -> None:
        self.inner = inner
        self.joint = joint
        self.tau_s = float(tau_s)
        self._prev: tuple[float, float] | None = None
        self._v = 0.0

    def model_state(self, handle_position) -> float:
        return float(joint_state_from_points(self.joint, np.asarray(handle_position)[None])[0])

    def __call__(self, t, state, velocity, handle_position) -> NDArray[np.float64]:
        s = self.model_state(handle_position)
        if self._prev is not None:
            dt = float(t) - self._prev[0]
            if dt > 0:
                a = dt / (self.tau_s + dt)
                self._v += a * ((s - self._prev[1]) / dt - self._v)
        self._prev = (float(t), s)
        return self.inner(t, np.array([s]), np.array([self._v]), handle_position)

    def stop(self, t, state, velocity) -> bool:
        return bool(self.inner.done)


@dataclass
class EpisodeResult:
    """Outcome of :func:`run_episode`.

    Attributes
    ----------
    true_state, estimated_state : float
        Initial joint state [rad or m]: ground truth and the estimate from one frame.
    profile : artimodel.haptics.Profile
    t, states : ndarray, shape (n_samples,)
        Executed trajectory (ground-truth joint state).
    forces : ndarray, shape (n_samples, 3)
        Commanded handle force [N].
    open_target, closed_target : float
        Ground-truth limits the task must reach.
    max_open_error, final_close_error : float
        Closest approach to the open limit during the run, and distance to the closed limit after
        the open limit was reached [rad or m].
    reached_open, reached_closed : bool
    tolerance : float
    unit : str
    seconds : dict of str to float
    """

    true_state: float
    estimated_state: float
    profile: Any
    t: NDArray[np.float64]
    states: NDArray[np.float64]
    forces: NDArray[np.float64]
    open_target: float
    closed_target: float
    max_open_error: float
    final_close_error: float
    reached_open: bool
    reached_closed: bool
    tolerance: float
    unit: str
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.reached_open and self.reached_closed

    def summary(self) -> dict[str, Any]:
        return {
            "true_state": self.true_state,
            "estimated_state": self.estimated_state,
            "state_error": abs(self.estimated_state - self.true_state),
            "unit": self.unit,
            "open_target": self.open_target,
            "closed_target": self.closed_target,
            "max_open_error": self.max_open_error,
            "final_close_error": self.final_close_error,
            "tolerance": self.tolerance,
            "reached_open": self.reached_open,
            "reached_closed": self.reached_closed,
            "success": self.success,
            "duration_s": float(self.t[-1]) if len(self.t) else 0.0,
            "seconds": self.seconds,
        }


def run_episode(
    model: ArticulatedModel,
    object_name: str | None,
    initial_state: float,
    seed: int = 0,
    goal: str = "open-close",
    noise: str = "kinect",
    urdf: str | os.PathLike[str] | None = None,
    joint: str | None = None,
    duration_s: float = 25.0,
    feedback: bool = True,
    closed_target: float | None = None,
) -> EpisodeResult:
    """See one frame, estimate the state, plan ``goal`` and execute it through the arm.

    Parameters
    ----------
    model : ArticulatedModel
        A single-joint model with a force policy.
    object_name : str or None
        The simulated object (``urdf``/``joint`` for any URDF).
    initial_state : float
        True initial joint state [rad or m].
    seed : int
        Camera noise seed.
    goal : {"open-close", "open", "close"}
    duration_s : float
        Time limit of the execution [s].
    feedback : bool
        Passed to :class:`PolicyController` (False: the paper's pure feed-forward).
    closed_target : float, optional
        True state the task must close to [rad or m]; default the joint's lower limit (where every
        built-in object is closed). A lever whose range extends both ways (PartNet's Faucet/148,
        -90 to +90 deg, demonstrated from 0) closes where its demonstrations start.

    Returns
    -------
    EpisodeResult
    """
    import time

    from .haptics import PolicyController
    from .pipeline import plan
    from .sim import execute, object_joints

    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    pts, robot, _depth, _intr, T = observe_sim_frame(
        object_name, [initial_state], seed, noise, urdf, joint
    )
    secs["render"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = plan(model, pts, goal=goal, robot=robot, view_point=T[:3, 3])
    secs["plan"] = time.perf_counter() - t0
    mj = model.joints[model.force_policy.joint]
    inner = PolicyController(model.force_policy, mj, goal=goal, feedback=feedback)
    controller = ModelStateController(inner, mj)
    t0 = time.perf_counter()
    trace = execute(
        object_name,
        [initial_state],
        controller,
        duration_s,
        stop=controller.stop,
        seed=seed,
        urdf=urdf,
        joint=joint,
    )
    secs["execute"] = time.perf_counter() - t0
    gt = object_joints(object_name, urdf, joint)[0]
    s = trace.states[:, 0]
    tol = GOAL_TOL.get(gt.type, math.radians(2.0))
    open_err = np.abs(s - gt.upper)
    closed = float(gt.lower if closed_target is None else closed_target)
    reached_open = bool(open_err.min() <= tol) if goal != "close" else True
    k_open = int(np.argmax(open_err <= tol)) if reached_open and goal != "close" else 0
    close_err = float(abs(s[-1] - closed))
    after = s[k_open:]
    reached_closed = bool(np.any(np.abs(after - closed) <= tol)) if goal != "open" else True
    return EpisodeResult(
        true_state=float(initial_state),
        estimated_state=float(result.state[model.force_policy.joint]),
        profile=result.profile,
        t=trace.t,
        states=s,
        forces=trace.forces,
        open_target=float(gt.upper),
        closed_target=closed,
        max_open_error=float(open_err.min()),
        final_close_error=close_err,
        reached_open=reached_open,
        reached_closed=reached_closed,
        tolerance=tol,
        unit=gt.unit,
        seconds=secs,
    )
