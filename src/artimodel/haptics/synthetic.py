"""Synthetic one-joint mechanisms with known dynamics: demonstrations with ground-truth required
force, and a 1-DoF integrator to run a force controller against. Used by the tests and benchmarks of
``artimodel.haptics`` (no simulator needed); the PyBullet simulator (``artimodel.sim``) is the
full-fidelity counterpart.

Dynamics of the joint state ``s`` (angle [rad] or opening [m]) under a generalised force ``tau``
that the hand applies (torque about the axis, or force along it):

    tau = inertia * s'' + damping * s' + friction * tanh(s' / v_eps)
          + gravity * sin(s + gravity_phase)
          + sum_k detent_k * (s - c_k) / w_k * exp(-(s - c_k)^2 / (2 w_k^2))

The hand's force on the handle is ``F = tau * t(s) / |t(s)|^2`` with ``t(s) = d p_handle / d s``
(for a revolute joint ``axis x (p - origin)``, of length the handle radius), i.e. the least force
that produces ``tau``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..io.recording import Demonstration, DemoTruth
from ..types import Joint, JointType

__all__ = [
    "Mechanism",
    "door_mechanism",
    "drawer_mechanism",
    "open_close_trajectory",
    "synthetic_demonstrations",
    "simulate_controller",
]


@dataclass
class Mechanism:
    """A one-joint mechanism with known dynamics (module docstring).

    Attributes
    ----------
    joint : Joint
        With ``reference_point`` (the handle at state 0) and limits [lower, upper].
    inertia, damping, friction, gravity, gravity_phase : float
    detents : list of (center, width, amplitude)
    v_eps : float
        Velocity scale of the smoothed Coulomb friction [state unit / s].
    """

    joint: Joint
    inertia: float = 2.0
    damping: float = 4.0
    friction: float = 1.5
    gravity: float = 0.0
    gravity_phase: float = 0.0
    detents: list[tuple[float, float, float]] = field(default_factory=list)
    v_eps: float = 0.01

    def handle(self, s: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """Handle position(s) at state(s) s, shape (3,) or (n, 3)."""
        s_arr = np.atleast_1d(np.asarray(s, dtype=np.float64))[:, None]
        j = self.joint
        if j.type is JointType.PRISMATIC:
            out = j.reference_point + s_arr * j.axis
        else:  # Rodrigues, vectorised over states
            r = j.reference_point - j.origin
            a = j.axis
            out = (
                j.origin
                + r * np.cos(s_arr)
                + np.cross(a, r) * np.sin(s_arr)
                + a * (a @ r) * (1.0 - np.cos(s_arr))
            )
        return out[0] if np.ndim(s) == 0 else out

    def tangent(self, s: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """d p_handle / d s, shape (3,) or (n, 3)."""
        p = self.handle(s)
        if self.joint.type is JointType.PRISMATIC:
            return np.broadcast_to(self.joint.axis, np.shape(p)).copy()
        return np.cross(self.joint.axis, p - self.joint.origin)

    def passive_torque(self, s: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        """Generalised force the mechanism resists with (everything but inertia)."""
        s = np.asarray(s, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        tau = self.damping * v + self.friction * np.tanh(v / self.v_eps)
        tau = tau + self.gravity * np.sin(s + self.gravity_phase)
        for c, w, a in self.detents:
            tau = tau + a * (s - c) / w * np.exp(-((s - c) ** 2) / (2 * w * w))
        return tau

    def force_from_torque(
        self, s: NDArray[np.float64], tau: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Least handle force producing generalised force tau, shape (n, 3)."""
        t = np.atleast_2d(self.tangent(np.atleast_1d(s)))
        return (
            np.asarray(tau, dtype=np.float64).reshape(-1, 1)
            * t
            / (t * t).sum(axis=1, keepdims=True)
        )

    def torque_from_force(self, s: float, force: NDArray[np.float64]) -> float:
        """Generalised force of a handle force (its projection on the tangent)."""
        return float(np.asarray(force, dtype=np.float64) @ self.tangent(float(s)))


def door_mechanism(
    radius_m: float = 0.8, upper_rad: float = np.deg2rad(70.0), **dynamics: float
) -> Mechanism:
    """A car-door-like revolute mechanism: vertical axis at the origin, handle at ``radius_m``."""
    joint = Joint(
        type="revolute",
        axis=[0.0, 0.0, 1.0],
        origin=[0.0, 0.0, 0.0],
        lower=0.0,
        upper=float(upper_rad),
        reference_point=[radius_m, 0.0, 0.9],
    )
    params = {
        "inertia": 1.5,
        "damping": 6.0,
        "friction": 2.0,
        "gravity": 3.0,
        "gravity_phase": 0.3,
        "detents": [(0.45, 0.04, 2.0), (0.9, 0.05, 2.5)],
        "v_eps": 0.02,
    }
    params.update(dynamics)
    return Mechanism(joint=joint, **params)


def drawer_mechanism(upper_m: float = 0.4, **dynamics: float) -> Mechanism:
    """A drawer-like prismatic mechanism sliding along -y."""
    joint = Joint(
        type="prismatic",
        axis=[0.0, -1.0, 0.0],
        origin=[0.3, 0.2, 0.5],
        lower=0.0,
        upper=float(upper_m),
        reference_point=[0.3, 0.2, 0.5],
    )
    params = {
        "inertia": 3.0,
        "damping": 20.0,
        "friction": 4.0,
        "gravity": 0.0,
        "detents": [(0.15, 0.02, 3.0)],
        "v_eps": 0.01,
    }
    params.update(dynamics)
    return Mechanism(joint=joint, **params)


def _min_jerk(
    u: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    u = np.clip(u, 0.0, 1.0)
    x = 10 * u**3 - 15 * u**4 + 6 * u**5
    dx = 30 * u**2 - 60 * u**3 + 30 * u**4
    ddx = 60 * u - 180 * u**2 + 120 * u**3
    return x, dx, ddx


def open_close_trajectory(
    amplitude: float,
    t_open: float,
    t_close: float,
    rate_hz: float = 1000.0,
    start: float = 0.0,
    rest_s: float = 0.2,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A minimum-jerk open-then-close state trajectory with rest before and after.

    Returns
    -------
    t, s, ds, dds : ndarray, each shape (n_samples,)
    """
    dt = 1.0 / rate_hz
    T = rest_s + t_open + t_close + rest_s
    t = np.arange(0.0, T, dt)
    s = np.full_like(t, start)
    ds = np.zeros_like(t)
    dds = np.zeros_like(t)
    a = (t >= rest_s) & (t < rest_s + t_open)
    x, dx, ddx = _min_jerk((t[a] - rest_s) / t_open)
    s[a] = start + amplitude * x
    ds[a] = amplitude * dx / t_open
    dds[a] = amplitude * ddx / t_open**2
    b = (t >= rest_s + t_open) & (t < rest_s + t_open + t_close)
    x, dx, ddx = _min_jerk((t[b] - rest_s - t_open) / t_close)
    s[b] = start + amplitude * (1 - x)
    ds[b] = -amplitude * dx / t_close
    dds[b] = -amplitude * ddx / t_close**2
    return t, s, ds, dds


def synthetic_demonstrations(
    mechanism: Mechanism,
    n_demos: int = 3,
    seed: int = 0,
    position_noise_m: float = 0.0005,
    force_noise_n: float = 0.3,
    rate_hz: float = 1000.0,
    speeds: tuple[float, ...] | None = None,
    amplitude_jitter: float = 0.03,
) -> tuple[list[Demonstration], list[DemoTruth]]:
    """Open-close demonstrations of a mechanism with different speeds and amplitudes.

    Parameters
    ----------
    mechanism : Mechanism
    n_demos : int
    seed : int
    position_noise_m, force_noise_n : float
        Standard deviations of the white noise on the handle position and the measured force.
    rate_hz : float
    speeds : tuple of float, optional
        Duration factor of each demonstration (default spread over 0.8..1.3).
    amplitude_jitter : float
        Each demonstration opens to ``(1 - amplitude_jitter * u) * range``, u uniform in [0, 1].

    Returns
    -------
    demos : list of Demonstration
        Noisy measured position and force.
    truths : list of DemoTruth
        True state and required force at every sample.
    """
    rng = np.random.default_rng(seed)
    j = mechanism.joint
    span = j.upper - j.lower
    demos, truths = [], []
    for k in range(n_demos):
        f = speeds[k] if speeds is not None else 0.8 + 0.5 * k / max(n_demos - 1, 1)
        amp = span * (1.0 - amplitude_jitter * rng.random())
        t, s, ds, dds = open_close_trajectory(
            amp, 1.6 * f, 1.8 * f, rate_hz, start=j.lower, rest_s=0.15
        )
        tau = mechanism.inertia * dds + mechanism.passive_torque(s, ds)
        req = mechanism.force_from_torque(s, tau)
        pos = mechanism.handle(s) + rng.normal(0.0, position_noise_m, (len(t), 3))
        meas = req + rng.normal(0.0, force_noise_n, req.shape)
        demos.append(Demonstration(t=t, position=pos, force=meas))
        truths.append(DemoTruth(t=t, state=s[:, None], required_force=req))
    return demos, truths


def simulate_controller(
    mechanism: Mechanism,
    controller: Callable[[float, float, float, NDArray[np.float64]], NDArray[np.float64]],
    initial_state: float,
    duration_s: float,
    dt: float = 1e-3,
    stop: Callable[[float, float, float], bool] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Integrate the mechanism under a handle-force controller (semi-implicit Euler, hard limits).

    Parameters
    ----------
    controller : callable (t, state, velocity, handle_position) -> force, shape (3,)
    initial_state : float
    duration_s, dt : float
    stop : callable (t, state, velocity) -> bool, optional

    Returns
    -------
    t, states, velocities : ndarray, each shape (n_steps,)
    """
    j = mechanism.joint
    s, v = float(initial_state), 0.0
    ts, ss, vs = [], [], []
    n = int(round(duration_s / dt))
    for i in range(n):
        t = i * dt
        ts.append(t)
        ss.append(s)
        vs.append(v)
        if stop is not None and stop(t, s, v):
            break
        F = np.asarray(controller(t, s, v, mechanism.handle(s)), dtype=np.float64)
        tau = mechanism.torque_from_force(s, F)
        # static friction: stays at rest while the net drive is below the friction level
        drive = tau - mechanism.gravity * np.sin(s + mechanism.gravity_phase)
        for c, w, a in mechanism.detents:
            drive -= a * (s - c) / w * np.exp(-((s - c) ** 2) / (2 * w * w))
        if abs(v) < 1e-4 and abs(drive) <= mechanism.friction:
            v = 0.0
        else:
            acc = (tau - float(mechanism.passive_torque(s, v))) / mechanism.inertia
            v += acc * dt
        s += v * dt
        if s <= j.lower:
            s, v = j.lower, max(v, 0.0)
        if s >= j.upper:
            s, v = j.upper, min(v, 0.0)
    return np.asarray(ts), np.asarray(ss), np.asarray(vs)
