"""Joint axis from demonstrations whose hand slides along the handle.

A person guiding the arm does not hold the handle at one point: the grasp slides along it during
a demonstration (the simulator draws a slide of up to a quarter of the handle's half length; real
demonstrations do the same). The grasp point then leaves the circle (or line) the handle itself
follows:

* a door's vertical handle: the hand drifts along the hinge axis, and the path becomes a
  stretched helix. A plane fitted to it tilts, by up to 4.7 degrees on one simulated
  demonstration of the CabinetTall door (20 mm of drift over an 80 degree arc);
* a lever: the hand drifts along the lever, and the radius changes;
* a drawer's horizontal handle: the hand drifts across the slide, and a fitted line tilts.

The drift is slow and smooth in time while the joint state goes out and back (every
demonstration opens and closes). So the joint is refitted with a drift per demonstration that is
linear in time: for a revolute joint a radius ``r_d(tau)`` and a height along the axis
``h_d(tau)``; for a prismatic joint an offset across the slide ``o_d(tau)``. With ``tau`` the
demonstration's normalised time, a straight drift cannot mimic the out-and-back pattern that
a tilted axis leaves in the residuals (a height ``~ sin(theta - theta_0)``, an offset
``~ s(tau)``), so the axis stays identifiable. The drift parameters enter linearly and are
eliminated in closed form (variable projection); the axis direction and position (four
parameters) are found by ``scipy.optimize.least_squares`` from the stacked fit.

A demonstration that only opens (or only closes) makes the state nearly linear in time, so that
drift and tilt cannot be told apart; such demonstrations are not used, and the joint is returned
unchanged when none is left.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from ..geometry import joint_state_from_points
from ..types import Joint, JointType

__all__ = ["refit_for_hand_slip"]

#: Samples of each demonstration used by the fit (evenly spread).
MAX_SAMPLES_PER_DEMO = 400

#: A demonstration is used when its state returns by at least this fraction of its excursion
#: (it opens and closes).
MIN_RETURN_FRACTION = 0.5


def _basis(a: NDArray) -> tuple[NDArray, NDArray]:
    """Two unit vectors perpendicular to ``a`` and to each other."""
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _detrend(values: NDArray, design: list[NDArray]) -> NDArray:
    """Residuals of ``values`` (n,) or (n, k) after a least-squares line in time per demonstration
    (``design`` holds each demonstration's (n_d, 2) matrix [1, tau], in order)."""
    out, i = [], 0
    for A in design:
        v = values[i : i + len(A)]
        coef = np.linalg.lstsq(A, v, rcond=None)[0]
        out.append(v - A @ coef)
        i += len(A)
    return np.concatenate(out)


def _usable(joint: Joint, demo: NDArray) -> bool:
    """Does the demonstration (n, 3) open and close: its state return from its farthest excursion
    by at least ``MIN_RETURN_FRACTION`` of it?"""
    s = joint_state_from_points(joint, demo)
    peak = int(np.argmax(np.abs(s - s[0])))
    excursion = abs(s[peak] - s[0])
    return bool(excursion > 0 and abs(s[peak] - s[-1]) >= MIN_RETURN_FRACTION * excursion)


def refit_for_hand_slip(joint: Joint, demos: list[ArrayLike]) -> tuple[Joint, dict[str, float]]:
    """Refit a revolute or prismatic joint's axis with a hand drift per demonstration (see the
    module docstring).

    Parameters
    ----------
    joint : Joint
        The joint fitted to the stacked demonstrations (initial guess); its type is kept.
    demos : list of array-like, each shape (n_samples_k, 3)
        Grasp positions of each demonstration, in time order (uniform sampling).

    Returns
    -------
    joint : Joint
        A new joint: axis and origin refitted, reference point the first sample projected onto
        the joint's path, limits the demonstrated state range (the axis sign makes the motion
        mostly positive, as ``fit_joint``). The input joint itself when it is rigid or no
        demonstration opens and closes.
    info : dict
        ``rms_before_m`` / ``rms_after_m`` (residual RMS of the drift model at the initial and
        refitted axis), ``axis_change_deg``, ``n_demos_used``.
    """
    if joint.type not in (JointType.REVOLUTE, JointType.PRISMATIC):
        return joint, {"n_demos_used": 0}
    pts = [np.asarray(d, dtype=np.float64).reshape(-1, 3) for d in demos]
    used = [d for d in pts if len(d) >= 10 and _usable(joint, d)]
    if not used:
        return joint, {"n_demos_used": 0}
    sub, design = [], []
    for d in used:
        idx = np.unique(np.linspace(0, len(d) - 1, min(len(d), MAX_SAMPLES_PER_DEMO)).astype(int))
        tau = idx / max(len(d) - 1, 1)
        sub.append(d[idx])
        design.append(np.column_stack([np.ones(len(idx)), tau]))
    P = np.vstack(sub)
    a0 = np.asarray(joint.axis, dtype=np.float64) / np.linalg.norm(joint.axis)
    c0 = np.asarray(joint.origin, dtype=np.float64)
    e1, e2 = _basis(a0)
    revolute = joint.type is JointType.REVOLUTE
    scale = float(np.linalg.norm(np.ptp(P, axis=0))) or 1.0

    def unpack(x: NDArray) -> tuple[NDArray, NDArray]:
        a = a0 + x[0] * e1 + x[1] * e2
        a = a / np.linalg.norm(a)
        c = c0 + scale * (x[2] * e1 + x[3] * e2) if revolute else c0
        return a, c

    def residuals(x: NDArray) -> NDArray:
        a, c = unpack(x)
        rel = P - c
        h = rel @ a
        if revolute:
            rho = np.linalg.norm(rel - h[:, None] * a, axis=1)
            return np.concatenate([_detrend(rho, design), _detrend(h, design)])
        perp = rel - h[:, None] * a
        return _detrend(perp, design).ravel()

    n_par = 4 if revolute else 2
    x0 = np.zeros(n_par)
    r0 = residuals(x0)
    sol = least_squares(residuals, x0, x_scale=0.01, method="lm" if len(r0) > n_par else "trf")
    a, c = unpack(sol.x)
    if revolute:
        # the origin: the axis point nearest the old origin
        c = c + ((c0 - c) @ a) * a
    new = _joint_from_axis(joint, a, c, pts)
    info = {
        "rms_before_m": float(np.sqrt(np.mean(r0**2))),
        "rms_after_m": float(np.sqrt(np.mean(sol.fun**2))),
        "axis_change_deg": float(np.degrees(np.arccos(np.clip(abs(a @ a0), -1.0, 1.0)))),
        "n_demos_used": len(used),
    }
    return new, info


def _joint_from_axis(joint: Joint, a: NDArray, c: NDArray, demos: list[NDArray]) -> Joint:
    """The joint with axis ``a`` through ``c``: reference point and axis sign as ``fit_joint``
    sets them; limits the range of every demonstration's states."""
    p0 = demos[0][0]
    rel = p0 - c
    if joint.type is JointType.REVOLUTE:
        radial = rel - (rel @ a) * a
        ref = c + radial if np.linalg.norm(radial) > 1e-12 else p0
        origin = c
    else:
        ref = c + (rel @ a) * a
        origin = ref
    new = Joint(
        joint.type, a, origin, 0.0, 0.0, name=joint.name, parent=joint.parent, reference_point=ref
    )
    states = np.concatenate([joint_state_from_points(new, d) for d in demos])
    if np.median(states) < 0:
        new.axis = -new.axis
        states = -states
    new.lower, new.upper = float(np.min(states)), float(np.max(states))
    return new
