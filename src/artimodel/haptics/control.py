"""Execute a force policy: a handle-force controller for a new task (paper section 3, Fig. 8).

The paper's generalisation applies the learned force as a function of the joint state: phase "open"
until the open limit, then phase "close" back to the closed state. :class:`PolicyController` does
exactly that (feed-forward ``f(s)`` from :meth:`ForcePolicy.predict`) and adds, by default, a modest
feedback term along the joint's direction of motion, because pure feed-forward stalls where the
demonstrations do not transfer: starting at rest mid-way (8 degrees, the paper's case) with no
momentum, in detents and at static friction, and beyond the demonstrated range (a demonstration
seldom reaches the mechanical limit; there the clamped policy is the demonstrator's braking force).

Feedback (generalised force along the joint, converted to the least handle force that produces it):

    s_ref  advances from the current state toward the phase goal at the demonstrated speed v_nom
           (kept within ``lead`` of the state, so it cannot wind up while the joint is blocked)
    tau_fb = tau_c * clip(kp * (s_ref - s) / span + kd * (v_des - v) / v_nom, -fb_max, fb_max)

where ``tau_c`` is the largest generalised force of the policy's open-close profile (so the gains
are dimensionless and the same for a door in N m and a drawer in N), ``span`` the joint range and
``v_des = dir * v_nom``. The handle force is ``F = f(s) + tau_fb * t / |t|^2`` with
``t = d p / d s`` (``axis x (p - origin)`` for a revolute joint, ``axis`` for a prismatic one).

The phase switches to "close" when the state is within ``switch_tol`` of the open target (the
joint's open limit), or when the joint has stalled for ``stall_s`` within ``3 * switch_tol`` of it;
the task is done when the state is within ``switch_tol`` of the closed target in the close phase.
With ``seek_limit`` (default) the opening goes on past the open target until the joint stalls
against its mechanical limit: a joint fitted to demonstrations only knows the range they covered
(a person seldom opens a door to its stop), while "fully open" is the mechanical limit.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import HapticsError
from .policy import ForcePolicy

__all__ = ["PolicyController", "motion_direction"]


def motion_direction(joint, handle_position: ArrayLike) -> NDArray[np.float64]:
    """d p / d s of the handle for a joint: ``axis x (p - origin)`` (revolute) or ``axis``.

    Parameters
    ----------
    joint : Joint
    handle_position : array-like, shape (3,)

    Returns
    -------
    tangent : ndarray, shape (3,)
        [m / rad] or dimensionless.
    """
    from ..types import JointType

    if joint.type is JointType.PRISMATIC:
        return np.asarray(joint.axis, dtype=np.float64).copy()
    if joint.type is JointType.REVOLUTE:
        p = np.asarray(handle_position, dtype=np.float64).reshape(3)
        return np.cross(joint.axis, p - joint.origin)
    raise HapticsError(
        "Expected a revolute or prismatic joint to execute a force policy, got a rigid one"
    )


class PolicyController:
    """Handle-force controller executing a force policy (module docstring).

    Call it as ``controller(t, state, velocity, handle_position) -> force``, the shape the
    simulator's execution API (``artimodel.sim``) expects; ``controller.stop(t, state, velocity)``
    tells when the task is done.

    Parameters
    ----------
    policy : ForcePolicy
    joint : Joint
        The joint the policy belongs to (direction of motion and limits).
    goal : {"open-close", "open", "close"}
    open_state, closed_state : float, optional
        Targets; default the joint's limits (upper / lower, swapped when the policy opens towards
        negative states), or the demonstrated range when the joint has no range.
    feedback : bool
        Add the feedback term (False: the paper's pure feed-forward).
    kp, kd : float
        Dimensionless gains of the feedback term.
    fb_max : float
        Largest feedback, as a fraction of ``tau_c``.
    speed : float, optional
        Nominal speed v_nom [rad/s or m/s]; default the demonstrated median speed stored in the
        policy (``info["open_speed"]``, ``info["close_speed"]``), else span / 2 s.
    lead : float, optional
        Largest distance of the reference ahead of the state [rad or m]; default 10% of the span.
    switch_tol : float, optional
        [rad or m]; default 1% of the span (0.65 deg for a 65 deg door).
    stall_s : float
        Stall time that also ends the open phase near the open target [s].
    seek_limit : bool
        Keep opening past the open target until the joint stalls (its mechanical limit).
    """

    def __init__(
        self,
        policy: ForcePolicy,
        joint: Any,
        goal: str = "open-close",
        open_state: float | None = None,
        closed_state: float | None = None,
        feedback: bool = True,
        kp: float = 4.0,
        kd: float = 0.3,
        fb_max: float = 1.0,
        speed: float | None = None,
        lead: float | None = None,
        switch_tol: float | None = None,
        stall_s: float = 0.3,
        seek_limit: bool = True,
    ) -> None:
        if not isinstance(policy, ForcePolicy):
            raise HapticsError(f"Expected a ForcePolicy, got {type(policy).__name__}")
        if goal not in ("open-close", "open", "close"):
            raise HapticsError(f"Expected goal 'open-close', 'open' or 'close', got {goal!r}")
        self.policy = policy
        self.joint = joint
        self.goal = goal
        sign = policy.open_sign
        has_range = float(joint.upper) > float(joint.lower)
        if open_state is None:
            open_state = (
                (joint.upper if sign > 0 else joint.lower) if has_range else policy.open_state
            )
        if closed_state is None:
            closed_state = (
                (joint.lower if sign > 0 else joint.upper) if has_range else policy.closed_state
            )
        self.open_state = float(open_state)
        self.closed_state = float(closed_state)
        self.span = abs(self.open_state - self.closed_state)
        if not self.span > 0:
            raise HapticsError(
                f"Expected distinct open and closed states, got {self.open_state} and "
                f"{self.closed_state}"
            )
        self.feedback = bool(feedback)
        self.kp, self.kd, self.fb_max = float(kp), float(kd), float(fb_max)
        self.lead = 0.1 * self.span if lead is None else float(lead)
        self.switch_tol = 0.01 * self.span if switch_tol is None else float(switch_tol)
        self.stall_s = float(stall_s)
        self.seek_limit = bool(seek_limit)
        info = policy.info or {}
        default_speed = self.span / 2.0
        self.speeds = {
            ph: float(speed if speed is not None else info.get(f"{ph}_speed", default_speed))
            for ph in ("open", "close")
        }
        # characteristic generalised force: largest |f . t| / ... over the demonstrated profile
        self.tau_c = self._characteristic_torque()
        self.reset()

    def _characteristic_torque(self) -> float:
        from ..geometry import move_along_joint

        prof = self.policy.profile(self.policy.closed_state, "open-close", n_points=60)
        ref = self.joint.reference_point
        taus = []
        for s, f in zip(prof.states, prof.forces, strict=False):
            if ref is None:
                t = np.asarray(self.joint.axis, dtype=float)
            else:
                p = move_along_joint(self.joint, ref[None], float(s))[0]
                t = motion_direction(self.joint, p)
            taus.append(abs(float(f @ t)))
        tau_c = float(np.max(taus)) if taus else 0.0
        return tau_c if tau_c > 0 else 1.0

    def reset(self) -> None:
        """Forget the run so far (phase back to the goal's first phase)."""
        self.phase = "close" if self.goal == "close" else "open"
        self.done = False
        self.switch_time: float | None = None
        self._s_ref: float | None = None
        self._t_prev: float | None = None
        self._stall_since: float | None = None
        self._start_state = self.closed_state if self.phase == "open" else self.open_state
        self.log: list[tuple[float, float, str]] = []

    # -- phase logic ----------------------------------------------------------------------------
    def _target(self) -> float:
        return self.open_state if self.phase == "open" else self.closed_state

    def _seeking(self) -> bool:
        return self.seek_limit and self.phase == "open"

    def _update_phase(self, t: float, s: float, v: float) -> None:
        if self.done:
            return
        target = self._target()
        dist = abs(target - s)
        toward = 1.0 if target >= self._start_state else -1.0
        if self._seeking():
            near = toward * (s - target) >= -3 * self.switch_tol  # at or past the open target
        else:
            near = dist <= 3 * self.switch_tol
        if near and abs(v) < 0.02 * self.speeds[self.phase]:
            self._stall_since = t if self._stall_since is None else self._stall_since
        else:
            self._stall_since = None
        stalled = self._stall_since is not None and t - self._stall_since >= self.stall_s
        reached = dist <= self.switch_tol and not self._seeking()
        if reached or stalled:
            if self.phase == "open" and self.goal == "open-close":
                self.phase = "close"
                self.switch_time = t
                self._s_ref = s
                self._stall_since = None
                self._start_state = self.open_state
            else:
                self.done = True

    def stop(self, t: float, state: Any, velocity: Any = 0.0) -> bool:
        """True once the goal is reached (for the simulator's ``stop=`` argument)."""
        return self.done

    # -- control --------------------------------------------------------------------------------
    def _scalar(self, x: Any) -> float:
        arr = np.asarray(x, dtype=np.float64).reshape(-1)
        if arr.size == 1:
            return float(arr[0])
        if self.policy.joint < arr.size:
            return float(arr[self.policy.joint])
        raise HapticsError(
            f"Expected the state of joint {self.policy.joint}, got {arr.size} joint states"
        )

    def __call__(
        self, t: float, state: Any, velocity: Any, handle_position: ArrayLike
    ) -> NDArray[np.float64]:
        """Handle force for the current joint state.

        Parameters
        ----------
        t : float
            Time since the start [s].
        state, velocity : float (or ndarray, shape (n_joints,))
            Joint state [rad or m] and velocity.
        handle_position : array-like, shape (3,)
            Current grasp point, world frame [m].

        Returns
        -------
        force : ndarray, shape (3,)
            Force to apply on the handle, world frame [N].
        """
        s, v = self._scalar(state), self._scalar(velocity)
        if not (math.isfinite(s) and math.isfinite(v)):
            raise HapticsError(f"Expected a finite joint state and velocity, got {s}, {v}")
        self._update_phase(float(t), s, v)
        if self.done:
            return np.zeros(3)
        self.log.append((float(t), s, self.phase))
        # the force of the state (averaged over the demonstrated speeds): a velocity-conditioned
        # policy fed the measured velocity would push harder the faster the object moves
        f_ff, _ = self.policy.predict(s, self.phase)
        if not self.feedback:
            self._t_prev = float(t)
            return f_ff
        target = self._target()
        if self._seeking():  # past the open target, on to the mechanical limit
            direction = 1.0 if self.open_state >= self.closed_state else -1.0
            target = self.open_state + direction * self.span
        direction = 1.0 if target >= s else -1.0
        v_nom = max(self.speeds[self.phase], 1e-6)
        dt = 0.0 if self._t_prev is None else max(float(t) - self._t_prev, 0.0)
        self._t_prev = float(t)
        if self._s_ref is None:
            self._s_ref = s
        # advance the reference toward the target, never more than `lead` ahead of the state
        s_ref = self._s_ref + direction * v_nom * dt
        s_ref = min(s_ref, target) if direction > 0 else max(s_ref, target)
        s_ref = float(np.clip(s_ref, s - self.lead, s + self.lead))
        self._s_ref = s_ref
        u = self.kp * (s_ref - s) / self.span + self.kd * (direction * v_nom - v) / v_nom
        tau_fb = self.tau_c * float(np.clip(u, -self.fb_max, self.fb_max))
        tangent = motion_direction(self.joint, handle_position)
        nt = float(tangent @ tangent)
        if nt < 1e-12:
            return f_ff
        return f_ff + tau_fb * tangent / nt
