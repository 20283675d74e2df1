"""Execution: drive an object through the arm with a force given as a function of the joint state,
so that a learned force policy can be checked end to end.

The arm grasps the handle (point-to-point constraint) and runs in torque mode:

    tau = ID_arm(q, qd, qdd_task + qdd_null) + J_e^T f

``ID_arm`` compensates gravity and carries the arm's own inertia along with the handle (the
handle's acceleration predicted from the object's model and ``f``), so the force that reaches the
object is ``f`` (the wrist sensor's reading is returned to check it). The object's physics are the
simulator's: inertia, gravity, damping, Coulomb friction, detents and joint limits
(see ``artimodel.sim.objects`` for each object's parameters).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SimulationError
from ..progress import report
from .teaching import ArmController
from .world import World

__all__ = ["execute", "ExecutionTrace", "Controller"]

Controller = Callable[[float, NDArray, NDArray, NDArray], ArrayLike]


@dataclass
class ExecutionTrace:
    """Result of :func:`execute`, one row per 1 kHz step.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
        Time [s].
    states, velocities : ndarray, shape (n_samples, n_joints)
        Object joint states [rad or m] and velocities (PyBullet's, opening positive).
    forces : ndarray, shape (n_samples, 3)
        Force the controller asked for, on the handle, world frame [N].
    measured_forces : ndarray, shape (n_samples, 3)
        Force on the object from the wrist sensor (noise-free), world frame [N].
    handle_positions : ndarray, shape (n_samples, 3)
        Grasp point, world frame [m].
    lower, upper : ndarray, shape (n_joints,)
        Joint limits.
    stopped_early : bool
        True when ``stop`` ended the run.
    """

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    velocities: NDArray[np.float64]
    forces: NDArray[np.float64]
    measured_forces: NDArray[np.float64]
    handle_positions: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    stopped_early: bool = False


def _predict_sdd(world: World, s: NDArray, sd: NDArray, f: NDArray, J_o: NDArray) -> NDArray:
    """Joint accelerations the object's model predicts under handle force ``f`` (friction may hold
    it; a joint at its limit pushed outwards does not move)."""
    n = world.n_joints
    h = world.object_inverse_dynamics(s, sd, np.zeros(n))
    M = np.column_stack([world.object_inverse_dynamics(s, sd, np.eye(n)[k]) - h for k in range(n)])
    damping = np.array([jp.damping for jp in world.spec.joints])
    friction = np.array([jp.friction for jp in world.spec.joints])
    tau = J_o.T @ f - h - damping * sd + world.mechanism_forces(s)
    moving = np.abs(sd) > 1e-3
    tau_f = np.where(moving, -friction * np.sign(sd), -np.clip(tau, -friction, friction))
    sdd = np.linalg.solve(M, tau + tau_f)
    lo, hi = world.state_limits()
    sdd = np.where((s >= hi - 1e-4) & (sdd > 0) & (sd >= -1e-3), 0.0, sdd)
    sdd = np.where((s <= lo + 1e-4) & (sdd < 0) & (sd <= 1e-3), 0.0, sdd)
    return sdd


def execute(
    object_name: str | None,
    initial_state: ArrayLike | float,
    controller: Controller,
    duration_s: float,
    stop: Callable[[float, NDArray, NDArray], bool] | None = None,
    seed: int = 0,
    urdf: str | os.PathLike[str] | None = None,
    joint: str | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> ExecutionTrace:
    """Run a force controller on an object through the arm, at 1 kHz.

    Parameters
    ----------
    object_name : str or None
        Built-in object, or a name for ``urdf``.
    initial_state : float or array-like, shape (n_joints,)
        Joint state(s) the object starts at (at rest), within its limits.
    controller : callable (t, state, velocity, handle_position) -> force
        ``state``, ``velocity`` shape (n_joints,), ``handle_position`` shape (3,) world frame;
        returns the force (3,) to put on the handle [N], world frame.
    duration_s : float
        Maximum duration [s].
    stop : callable (t, state, velocity) -> bool, optional
        Ends the run when it returns True.
    seed : int
        Kept for API symmetry (the execution itself is deterministic).

    Returns
    -------
    ExecutionTrace
    """
    from .recorder import _grasp, _initial_states, make_world

    if not (isinstance(duration_s, (int, float)) and np.isfinite(duration_s) and duration_s > 0):
        raise SimulationError(f"Expected a positive duration in seconds, got {duration_s!r}")
    world = make_world(object_name, urdf, joint)
    try:
        s0 = (
            _initial_states(world, initial_state, leave_room=False)
            if initial_state is not None
            else None
        )
        if s0 is None:
            s0 = np.zeros(world.n_joints)
        world.set_object_state(s0)
        _grasp(world, 0.0)
        arm = ArmController(world)
        pb = world.pb
        n = int(round(duration_s / world.dt))
        nj = world.n_joints
        t_out = np.empty(n)
        st = np.empty((n, nj))
        vel = np.empty((n, nj))
        fc = np.empty((n, 3))
        fm = np.empty((n, 3))
        hp = np.empty((n, 3))
        stopped = False
        m = n
        s, sd = world.object_state()
        for i in range(n):
            t = i * world.dt
            h = world.handle_world(0.0)
            f = np.asarray(controller(t, s.copy(), sd.copy(), h.copy()), dtype=float).reshape(-1)
            if f.shape != (3,) or not np.all(np.isfinite(f)):
                raise SimulationError(
                    f"Expected the controller to return a finite force of shape (3,), got {f!r} at "
                    f"t = {t:.3f} s"
                )
            J_o = world.object_jacobian(s, world.grasp_link)
            sdd = _predict_sdd(world, s, sd, f, J_o)
            eps = 1e-4
            Jdot_sd = (world.object_jacobian(s + eps * sd, world.grasp_link) - J_o) @ sd / eps
            arm.apply(f, J_o @ sdd + Jdot_sd)
            world.apply_mechanism_forces(s)
            pb.stepSimulation()
            s, sd = world.object_state()
            t_out[i] = t + world.dt
            st[i], vel[i], fc[i] = s, sd, f
            fm[i] = world.wrist_force()
            hp[i] = world.handle_world(0.0)
            if progress is not None and i % 500 == 0:
                report(progress, "executing", i / n)
            if stop is not None and stop(t_out[i], s.copy(), sd.copy()):
                stopped = True
                m = i + 1
                break
        report(progress, "executing", 1.0)
        lo, hi = world.state_limits()
        return ExecutionTrace(t_out[:m], st[:m], vel[:m], fc[:m], fm[:m], hp[:m], lo, hi, stopped)
    finally:
        world.close()
