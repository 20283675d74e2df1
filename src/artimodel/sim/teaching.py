"""Kinesthetic teaching with the KUKA iiwa: the arm grasps the handle through a point-to-point
constraint, runs in torque mode with gravity compensation, and a simulated person guides it.

The person follows a minimum-jerk trajectory in joint-state space (open to near the limit and close
again, no stop in between). What the person does is expressed as joint torques of the arm:

    tau = ID_arm(q, qd, qdd_task + qdd_null) + J_e^T f_person

* ``ID_arm`` is PyBullet's inverse dynamics of the arm, i.e. gravity compensation plus the effort
  that carries the arm's own inertia along with the handle (``qdd_task`` is the task-space part of
  the arm's acceleration measured over the last step; ``qdd_null`` damps the null space). This is
  what the person's hand and the robot's gravity compensation do together in a real kinesthetic
  demonstration; it keeps the arm's inertia out of the force that reaches the object.
* ``f_person`` is the force the person means to put on the handle: the minimal-norm force whose
  generalised force is ``ID_obj(s, sd, sdd_cmd) + damping sd + friction tanh(sd_des/eps) -
  mechanism(s)``, with ``sdd_cmd = sdd_des + kp (s_des - s) + kd (sd_des - sd)`` (a person who has
  learnt the object's feel and corrects errors).

What is recorded is not what the person meant but what the wrist force/torque sensor reads (the
reaction of joint 7, rotated to the world, tool weight removed), plus sensor noise.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .world import N_ARM, World

__all__ = [
    "DemoPlan",
    "min_jerk",
    "make_plan",
    "teach",
    "TeachTrace",
    "FORCE_NOISE_N",
    "POSITION_NOISE_M",
]

#: Wrist F/T sensor noise, standard deviation per axis [N] (a 6-axis sensor such as an ATI
#: Gamma reads about 0.1 to 0.25 N rms).
FORCE_NOISE_N = 0.15
#: End-effector position noise (joint encoders through forward kinematics) [m].
POSITION_NOISE_M = 1e-4


def min_jerk(tau: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its first two derivatives
    (with respect to tau), for tau in [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    ds = 30 * t**2 - 60 * t**3 + 30 * t**4
    dds = 60 * t - 180 * t**2 + 120 * t**3
    return s, ds, dds


@dataclass
class DemoPlan:
    """A demonstration: joint-state waypoints joined by minimum-jerk segments.

    Attributes
    ----------
    waypoints : ndarray, shape (n_waypoints, n_joints)
    durations : ndarray, shape (n_waypoints - 1,)
        Duration of each segment [s].
    n_opening : int
        Number of segments that open the object (frames are taken during them).
    slide_m : tuple of 2 float
        Grasp offset along the handle at the start and at the end [m] (the hand slides).
    """

    waypoints: NDArray[np.float64]
    durations: NDArray[np.float64]
    n_opening: int = 1
    slide_m: tuple[float, float] = (0.0, 0.0)

    @property
    def duration(self) -> float:
        return float(np.sum(self.durations))

    @property
    def opening_duration(self) -> float:
        return float(np.sum(self.durations[: self.n_opening]))

    def sample(self, t: float) -> tuple[NDArray, NDArray, NDArray]:
        """Desired state, velocity and acceleration at time ``t`` [s], shape (n_joints,) each."""
        ends = np.cumsum(self.durations)
        k = int(np.searchsorted(ends, t, side="right"))
        if k >= len(self.durations):
            return (
                self.waypoints[-1].copy(),
                np.zeros(self.waypoints.shape[1]),
                np.zeros(self.waypoints.shape[1]),
            )
        t0 = ends[k] - self.durations[k]
        T = self.durations[k]
        s, ds, dds = min_jerk(np.array((t - t0) / T))
        a, b = self.waypoints[k], self.waypoints[k + 1]
        return a + s * (b - a), ds / T * (b - a), dds / T**2 * (b - a)

    def slide(self, t: float) -> float:
        s, _, _ = min_jerk(np.array(t / max(self.duration, 1e-9)))
        return float(self.slide_m[0] + s * (self.slide_m[1] - self.slide_m[0]))


def make_plan(
    lower: NDArray,
    upper: NDArray,
    start: NDArray,
    rng: np.random.Generator,
    fractions: list[float],
    phased: bool,
    duration_s: float,
    handle_half_length: float,
) -> DemoPlan:
    """A demonstration that opens each joint to near its limit and closes again, with random speed,
    amplitude and slide of the hand (as the paper's demonstrations differ).

    Single joint: start -> open -> start. Several joints with ``phased``: joint 1 opens, then
    joint 2 (and so on), then all close together (the paper's Fig. 4 phone arm frames).
    """
    n = len(lower)
    span = upper - lower
    amp = np.array(fractions) * rng.uniform(0.92, 1.0, n)
    target = np.maximum(start, lower + amp * span)
    T = duration_s * rng.uniform(0.85, 1.15)
    slide = rng.uniform(-1.0, 1.0, 2) * 0.25 * handle_half_length
    if phased and n > 1:
        wps = [start.copy()]
        cur = start.copy()
        for k in range(n):
            cur = cur.copy()
            cur[k] = target[k]
            wps.append(cur)
        wps.append(start.copy())
        share = rng.uniform(0.9, 1.1, n + 1)
        share[-1] *= 1.3
        durs = T * share / share.sum()
        return DemoPlan(
            np.array(wps), durs, n_opening=n, slide_m=(float(slide[0]), float(slide[1]))
        )
    split = rng.uniform(0.42, 0.55)
    return DemoPlan(
        np.array([start, target, start]),
        np.array([T * split, T * (1 - split)]),
        n_opening=1,
        slide_m=(float(slide[0]), float(slide[1])),
    )


@dataclass
class TeachTrace:
    """What one demonstration produced, one row per 1 kHz sample.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
    position : ndarray, shape (n_samples, 3)
        Grasp point (noise-free), world frame [m].
    force_sensor : ndarray, shape (n_samples, 3)
        Wrist F/T force on the object (noise-free), world frame [N].
    force_constraint : ndarray, shape (n_samples, 3)
        Grasp constraint force on the object [N] (the sensor's reference).
    state, velocity : ndarray, shape (n_samples, n_joints)
        Object joint states and velocities (PyBullet's).
    grasp_local : ndarray, shape (n_samples, 3)
        Grasp point in the handle link's URDF frame.
    """

    t: NDArray
    position: NDArray
    force_sensor: NDArray
    force_constraint: NDArray
    state: NDArray
    velocity: NDArray
    grasp_local: NDArray


class ArmController:
    """Torque-mode arm that transmits a task-space force to the handle it grasps:
    ``tau = ID_arm(q, qd, qdd_task + qdd_null) + J_e^T f`` (see the module docstring)."""

    def __init__(self, world: World, null_damping: float = 20.0) -> None:
        self.world = world
        self.kn = null_damping
        self.qd_prev: NDArray | None = None

    def reset(self) -> None:
        self.qd_prev = None

    def torques(self, f: NDArray, a_handle: NDArray | None = None) -> NDArray:
        """Joint torques that carry the arm along with the handle and put ``f`` (3,) on it.

        ``a_handle`` (3,) is the handle's expected acceleration (world frame); without it the
        arm's task-space acceleration measured over the last step is used."""
        w = self.world
        pb = w.pb
        q, qd = w.arm_state()
        J = w.arm_jacobian(q)
        Jpinv = J.T @ np.linalg.inv(J @ J.T + 1e-8 * np.eye(3))
        if a_handle is None:
            qdd_meas = np.zeros(N_ARM) if self.qd_prev is None else (qd - self.qd_prev) / w.dt
            task = Jpinv @ (J @ qdd_meas)
        else:
            eps = 1e-4
            Jdot_qd = (w.arm_jacobian(q + eps * qd) - J) @ qd / eps
            task = Jpinv @ (a_handle - Jdot_qd)
        self.qd_prev = qd
        null = -self.kn * (qd - Jpinv @ (J @ qd))
        qdd = task + null
        tau = np.asarray(
            pb.calculateInverseDynamics(w.robot, q.tolist(), qd.tolist(), qdd.tolist()), float
        )
        return tau + J.T @ f

    def apply(self, f: NDArray, a_handle: NDArray | None = None) -> None:
        w = self.world
        tau = self.torques(f, a_handle)
        w.pb.setJointMotorControlArray(
            w.robot, list(range(N_ARM)), w.pb.TORQUE_CONTROL, forces=tau.tolist()
        )


def required_generalised_force(
    world: World, s: NDArray, sd: NDArray, sdd: NDArray, vel_eps: float = 0.01
) -> NDArray:
    """Generalised force the object's model demands, shape (n_joints,): rigid-body inverse
    dynamics (inertia, Coriolis, gravity) + viscous damping + Coulomb friction (smoothed sign)
    - mechanism forces (detents, springs)."""
    tau = world.object_inverse_dynamics(s, sd, sdd)
    for k, jp in enumerate(world.spec.joints):
        tau[k] += jp.damping * sd[k] + jp.friction * np.tanh(sd[k] / vel_eps)
    return tau - world.mechanism_forces(s)


def force_from_generalised(J: NDArray, tau: NDArray) -> NDArray:
    """Minimal-norm handle force with generalised force ``tau``: f = J (J^T J)^-1 tau.

    Parameters
    ----------
    J : ndarray, shape (3, n_joints)
    tau : ndarray, shape (n_joints,)
    """
    if J.shape[1] == 1:
        return J[:, 0] * (float(tau[0]) / (float(J[:, 0] @ J[:, 0]) + 1e-12))
    return J @ np.linalg.solve(J.T @ J + 1e-12 * np.eye(J.shape[1]), tau)


def teach(
    world: World,
    plan: DemoPlan,
    on_step: Callable[[int, float], None] | None = None,
    kp: float = 400.0,
    kd: float = 40.0,
    settle_s: float = 0.3,
    progress: Callable[[float], None] | None = None,
) -> TeachTrace:
    """Run one demonstration. The arm must already grasp the handle (``world.grasp``) at the plan's
    start state.

    Parameters
    ----------
    on_step : callable (step, t) -> None, optional
        Called after every recorded step (the recorder renders depth frames from it).
    """
    pb = world.pb
    arm = ArmController(world)
    n = int(round(plan.duration / world.dt))
    n_settle = int(round(settle_s / world.dt))
    n_j = world.n_joints
    out_t = np.empty(n)
    pos = np.empty((n, 3))
    f_s = np.empty((n, 3))
    f_c = np.empty((n, 3))
    st = np.empty((n, n_j))
    vel = np.empty((n, n_j))
    loc = np.empty((n, 3))
    eps = 0.01
    for i in range(-n_settle, n):
        t = max(i, 0) * world.dt
        s_des, sd_des, sdd_des = plan.sample(t + world.dt)
        if i >= 0:
            world.slide_grasp(plan.slide(t + world.dt))
        s, sd = world.object_state()
        sdd_cmd = sdd_des + kp * (s_des - s) + kd * (sd_des - sd)
        tau = world.object_inverse_dynamics(s, sd, sdd_cmd)
        for k, jp in enumerate(world.spec.joints):
            tau[k] += jp.damping * sd[k] + jp.friction * np.tanh(sd_des[k] / eps)
        tau -= world.mechanism_forces(s)
        J_o = world.object_jacobian(s, world.grasp_link)
        f = force_from_generalised(J_o, tau)
        eps = 1e-4
        Jdot_sd = (world.object_jacobian(s + eps * sd, world.grasp_link) - J_o) @ sd / eps
        arm.apply(f, J_o @ sdd_cmd + Jdot_sd)
        world.apply_mechanism_forces(s)
        pb.stepSimulation()
        if i < 0:
            continue
        out_t[i] = (i + 1) * world.dt
        s, sd = world.object_state()
        st[i], vel[i] = s, sd
        pos[i] = world.handle_world(world.grasp_offset)
        f_s[i] = world.wrist_force()
        f_c[i] = world.constraint_force()
        loc[i] = world.grasp_link
        if on_step is not None:
            on_step(i, out_t[i])
        if progress is not None and i % 500 == 0:
            progress(i / n)
    return TeachTrace(out_t, pos, f_s, f_c, st, vel, loc)


def demo_truth_force(world: World, trace: TeachTrace) -> NDArray:
    """Ground-truth required handle force of a trace, shape (n_samples, 3), world frame: from the
    object's model (inertia, damping, friction, detents, gravity), with the joint accelerations
    differentiated from PyBullet's joint velocities."""
    sdd = np.gradient(trace.velocity, trace.t, axis=0)
    out = np.empty((len(trace.t), 3))
    for i in range(len(trace.t)):
        tau = required_generalised_force(world, trace.state[i], trace.velocity[i], sdd[i])
        J = world.object_jacobian(trace.state[i], trace.grasp_local[i])
        out[i] = force_from_generalised(J, tau)
    return out
