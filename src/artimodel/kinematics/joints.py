"""Kinematic joint characterisation from trajectories (paper section 2.2, and beyond).

Two methods:

``method="paper"``
    The Boolean rule of eq. (4) on digitised positional components of the displacement
    ``g(n) = p(n) - p(0)``, averaged over time, and the angle ``theta(n) = arctan(g_i(n) / g_j(n))``
    on
    the demo-averaged positions, exactly as written. Its assumptions: the frame's axes are aligned
    with the motion (eq. (4) is 0 only when ``g_x = g_y = 0``, so only a slide along the frame's z
    axis is called prismatic) and, for the angle, the frame's origin lies on the hinge and the hinge
    is a frame axis. Where that does not hold (every real recording), it gives wrong answers; it is
    kept to reproduce the paper and to measure where it breaks.

``method="bic"`` (default)
    Robust fits of the rigid, prismatic and revolute models to the 3-D positions (sample consensus
    on
    point pairs / triples with a truncated loss, then least-squares refinement with a soft-L1 loss),
    each scored with a Gaussian-plus-uniform-outlier likelihood (noise and outlier ratio fitted by
    EM) and compared by BIC, as Sturm, Stachniss and Burgard (2011). Two physical criteria complete
    BIC, both explained where they are applied:

    * **Motion significance.** A trajectory whose robust travel does not exceed ``8 sigma`` (sigma:
      the white-noise level measured from second differences, which slow motion does not inflate)
      and ``min_travel_m`` is ``rigid``: a line or circle fitted to pure noise "explains" one noise
      dimension and would otherwise win.
    * **Minimum sweep for a revolute joint.** Real slide tracks curve and drift by a few mm
      (Sturm's drawers: line residual 2.0-3.7 mm against 1.6-2.8 mm for a circle of radius 4-14 m),
      and with hundreds of correlated samples that small gain beats BIC's penalty. A circle whose
      observed sweep is below ``min_sweep_deg`` (default 15 degrees) deviates from its chord by less
      than ``tan(sweep / 4) / 2`` of the travel (2 % at 15 degrees): slow drift of the grasp
      produces
      as much, so the motion is physically a slide and the simpler prismatic model is kept. The rule
      is scale-free (an angle); on Sturm's 30 tracks the drawers sweep 1.8-6.7 degrees and the doors
      and dishwasher 57-102 degrees.
    * **A bow the noise cannot make.** Skeleton-node traces are noisy (white noise of 1-2 cm from
      frame to frame, nodes sliding along their link) and short (20 frames): a circle with a
      sweep just above ``min_sweep_deg`` can still win BIC on a straight slide. A circle is kept
      only when its sagitta (largest deviation from its chord, ``r (1 - cos(sweep / 2))``) exceeds
      ``SAGITTA_NOISE_RATIO`` (2) times the white noise of one sample: a smaller bow is within
      what noise draws, so the simpler prismatic model is kept. Scale-free (a ratio of lengths);
      every door bows by decimetres against millimetres to centimetres of noise (a 0.6 m door
      sweeping 80 deg: 14 cm), a simulated drawer's node trace by 1.3 cm against 1.5 cm.

Both return a :class:`JointFit` whose ``joint`` is a :class:`artimodel.types.Joint`:
``reference_point`` is the first sample (projected onto the fitted model), the axis sign makes the
observed motion mostly positive and the limits are the observed state range.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from ..errors import KinematicsError
from ..geometry import joint_state_from_points
from ..types import Joint, JointType
from ..validation import check_points

__all__ = [
    "JointFit",
    "fit_joint",
    "fit_joint_from_demos",
    "fit_joints_from_traces",
    "estimate_noise",
    "paper_type_rule",
    "METHODS",
]

METHODS = ("bic", "paper")

#: Samples used for the robust geometric fits (more are subsampled evenly in time).
MAX_FIT_SAMPLES = 1500
#: Samples of the least-squares circle refinement.
MAX_REFINE_SAMPLES = 500

#: A circle must bow from its chord (sagitta ``r (1 - cos(sweep / 2))``) by more than this many
#: times the white noise of one sample to be called revolute (see the module docstring).
SAGITTA_NOISE_RATIO = 2.0

#: Free parameters of each model (the per-sample latent configuration is not counted, as Sturm).
N_PARAMS = {"rigid": 3, "prismatic": 4, "revolute": 6}


@dataclass(eq=False)
class JointFit:
    """Result of fitting one joint to a trajectory.

    Attributes
    ----------
    joint : Joint
        The selected joint (type, axis, origin, limits; reference_point = the first sample on the
        model).
    bic : dict of str to float
        BIC of the ``"rigid"``, ``"prismatic"`` and ``"revolute"`` models (lower is better).
    residual_m : float
        RMS 3-D distance of the inlier samples to the selected model [m].
    radius : float
        Radius of the fitted circle [m] (NaN unless revolute).
    method : str
        ``"bic"`` or ``"paper"``.
    reason : str
        Why this type was chosen (one sentence, for logs and the CLI).
    states : ndarray, shape (n_samples,)
        Joint state of each sample (rad or m) from the reference point.
    inliers : ndarray, shape (n_samples,), bool
        Samples explained by the selected model (not outliers).
    noise_m : float
        White-noise level of the samples (second differences) [m].
    sweep : float
        Observed state range of the revolute fit [rad] (the circle's sweep), NaN if none.
    travel_m : float
        Robust extent of the motion along its principal direction [m].
    models : dict
        Per-model details: ``{"rigid"|"prismatic"|"revolute": {"residual_m", "sigma_m",
        "outlier_ratio", "log_likelihood", ...}}``.
    paper_y : float
        Time average of eq. (4), only for ``method="paper"`` (NaN otherwise).
    """

    joint: Joint
    bic: dict[str, float]
    residual_m: float
    radius: float = math.nan
    method: str = "bic"
    reason: str = ""
    states: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    inliers: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    noise_m: float = math.nan
    sweep: float = math.nan
    travel_m: float = math.nan
    models: dict[str, dict[str, Any]] = field(default_factory=dict)
    paper_y: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """Joint JSON of DESIGN.md plus ``bic``, ``residual_m`` and the fit's diagnostics."""
        d = self.joint.to_dict()
        d["bic"] = {k: float(v) for k, v in self.bic.items()}
        d["residual_m"] = float(self.residual_m)
        d["method"] = self.method
        d["reason"] = self.reason
        if math.isfinite(self.radius):
            d["radius_m"] = float(self.radius)
        if math.isfinite(self.sweep):
            d["sweep_rad"] = float(self.sweep)
        d["travel_m"] = float(self.travel_m) if math.isfinite(self.travel_m) else None
        d["noise_m"] = float(self.noise_m) if math.isfinite(self.noise_m) else None
        d["n_samples"] = int(len(self.states))
        d["n_inliers"] = int(np.count_nonzero(self.inliers))
        if math.isfinite(self.paper_y):
            d["paper_y"] = float(self.paper_y)
        return d


# --------------------------------------------------------------------------------------------
# input checks and noise


def _check_trajectory(trajectory: ArrayLike, name: str = "trajectory") -> NDArray[np.float64]:
    arr = (
        np.asarray(trajectory, dtype=np.float64)
        if not isinstance(trajectory, np.ndarray)
        else (trajectory.astype(np.float64, copy=False))
    )
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise KinematicsError(
            f"Expected a {name} with shape (n_samples, 3), got shape {arr.shape}; pass one "
            "position (x, y, z) per row"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(arr), axis=1)))
        raise KinematicsError(
            f"Expected finite positions in the {name}, got {bad} sample(s) with NaN/Inf of "
            f"{len(arr)}; drop or interpolate them first"
        )
    if len(arr) < 3:
        raise KinematicsError(
            f"Expected at least 3 samples in the {name} to fit a joint, got {len(arr)}; record a "
            "longer motion"
        )
    return check_points(arr, name)


def estimate_noise(trajectory: ArrayLike) -> float:
    """White-noise level of a time-ordered trajectory from its second differences [m].

    ``x[i-1] - 2 x[i] + x[i+1]`` has variance ``6 sigma^2`` per coordinate for white noise, while a
    smooth motion sampled densely contributes little; the median absolute value makes it robust.

    Parameters
    ----------
    trajectory : array-like, shape (n_samples, 3)

    Returns
    -------
    sigma_m : float
        Per-coordinate noise standard deviation (RMS over the three coordinates).
    """
    p = np.asarray(trajectory, dtype=np.float64)
    if len(p) < 3:
        return 0.0
    d2 = p[:-2] - 2.0 * p[1:-1] + p[2:]
    s = 1.4826 * np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) / math.sqrt(6.0)
    return float(np.sqrt(np.mean(s**2)))


# --------------------------------------------------------------------------------------------
# model distances and robust fits


def _dist_point(p: NDArray, c: NDArray) -> NDArray:
    return np.linalg.norm(p - c, axis=1)


def _dist_line(p: NDArray, d: NDArray, c: NDArray) -> NDArray:
    rel = p - c
    return np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)


def _dist_circle(p: NDArray, c: NDArray, n: NDArray, r: float) -> NDArray:
    rel = p - c
    h = rel @ n
    rad = np.linalg.norm(rel - np.outer(h, n), axis=1)
    return np.sqrt(h**2 + (rad - r) ** 2)


def _circles_from_triples(a: NDArray, b: NDArray, c: NDArray):
    """Circumscribed circles of point triples, vectorised. Shapes (m, 3) -> centres (m, 3),
    normals (m, 3), radii (m,), valid (m,)."""
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    nn = np.einsum("ij,ij->i", n, n)
    scale = np.einsum("ij,ij->i", ab, ab) * np.einsum("ij,ij->i", ac, ac)
    valid = nn > 1e-12 * np.maximum(scale, 1e-300)
    nn_safe = np.where(valid, nn, 1.0)
    centre = a + (
        np.cross(n, ab) * np.einsum("ij,ij->i", ac, ac)[:, None]
        + np.cross(ac, n) * np.einsum("ij,ij->i", ab, ab)[:, None]
    ) / (2.0 * nn_safe[:, None])
    normal = n / np.sqrt(nn_safe)[:, None]
    radius = np.linalg.norm(a - centre, axis=1)
    return centre, normal, radius, valid


def _fit_rigid(p: NDArray, tau: float) -> dict[str, Any]:
    c = np.median(p, axis=0)
    for _ in range(3):
        d = _dist_point(p, c)
        inl = d < max(tau, np.percentile(d, 50))
        c = p[inl].mean(axis=0)
    return {"centre": c, "dist": _dist_point(p, c)}


def _fit_prismatic(
    p: NDArray, tau: float, rng: np.random.Generator, n_hyp: int, cons: NDArray | None = None
) -> dict[str, Any]:
    """Line: hypotheses from pairs of ``cons`` (consensus samples, default ``p``) scored on
    ``cons``, then soft-L1 re-weighted total least squares on ``p``."""
    cons = p if cons is None else cons
    n = len(cons)
    i = rng.integers(0, n, n_hyp)
    j = rng.integers(0, n, n_hyp)
    dirs = cons[j] - cons[i]
    norms = np.linalg.norm(dirs, axis=1)
    ok = norms > 1e-12
    best_d, best_c, best_score = None, None, np.inf
    if np.any(ok):
        dirs = dirs[ok] / norms[ok, None]
        cs = cons[i[ok]]
        rel = cons[None, :, :] - cs[:, None, :]
        along = np.einsum("hnk,hk->hn", rel, dirs)
        perp2 = np.einsum("hnk,hnk->hn", rel, rel) - along**2
        score = np.minimum(perp2, tau**2).sum(axis=1)
        h = int(np.argmin(score))
        best_d, best_c, best_score = dirs[h], cs[h], score[h]
    # the total-least-squares line is a hypothesis too (clean data)
    c0 = p.mean(axis=0)
    d0 = np.linalg.svd(p - c0, full_matrices=False)[2][0]
    s0 = np.minimum(_dist_line(cons, d0, c0) ** 2, tau**2).sum()
    if best_d is None or s0 <= best_score:
        best_d, best_c = d0, c0
    d, c = best_d, best_c
    for _ in range(5):  # refine: TLS on inliers, re-weighted
        dist = _dist_line(p, d, c)
        w = 1.0 / np.sqrt(1.0 + (dist / max(tau / 3.0, 1e-12)) ** 2)  # soft-L1 weights
        w[dist > 3.0 * tau] = 0.0
        if w.sum() < 2:
            break
        c = (w[:, None] * p).sum(axis=0) / w.sum()
        q = (p - c) * np.sqrt(w)[:, None]
        d = np.linalg.svd(q, full_matrices=False)[2][0]
    return {"direction": d, "centre": c, "dist": _dist_line(p, d, c)}


def _fit_revolute(
    p: NDArray,
    tau: float,
    rng: np.random.Generator,
    n_hyp: int,
    extent: float,
    cons: NDArray | None = None,
) -> dict[str, Any] | None:
    """Circle: hypotheses from triples of ``cons`` (consensus samples, default ``p``) scored on
    ``cons`` with a truncated loss, then soft-L1 least squares on the inliers of ``p``."""
    full = p
    p = full if cons is None else cons
    n = len(p)
    # triples spread in time: i < j < k with indices drawn in thirds when possible
    idx = np.sort(rng.integers(0, n, (n_hyp, 3)), axis=1)
    thirds = np.stack(
        [
            rng.integers(0, max(n // 3, 1), n_hyp),
            rng.integers(n // 3, max(2 * n // 3, n // 3 + 1), n_hyp),
            rng.integers(2 * n // 3, n, n_hyp),
        ],
        axis=1,
    )
    idx = np.concatenate([idx, np.clip(thirds, 0, n - 1)])
    # plus the deterministic first / middle / last triple
    idx = np.concatenate([idx, [[0, n // 2, n - 1]]])
    cen, nor, rad, valid = _circles_from_triples(p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]])
    valid &= rad < 1e3 * max(extent, 1e-9)
    if not np.any(valid):
        return None
    cen, nor, rad = cen[valid], nor[valid], rad[valid]
    best, best_score = 0, np.inf
    for s in range(0, len(cen), 64):  # chunks keep memory small
        rel = p[None, :, :] - cen[s : s + 64, None, :]
        h = np.einsum("hnk,hk->hn", rel, nor[s : s + 64])
        radial = np.sqrt(np.maximum(np.einsum("hnk,hnk->hn", rel, rel) - h**2, 0.0))
        d2 = h**2 + (radial - rad[s : s + 64, None]) ** 2
        score = np.minimum(d2, tau**2).sum(axis=1)
        k = int(np.argmin(score))
        if score[k] < best_score:
            best, best_score = s + k, score[k]
    c, nrm, r = cen[best], nor[best], rad[best]
    p = full
    dist = _dist_circle(p, c, nrm, r)
    use = dist < 3.0 * tau
    if use.sum() < 3:
        use = np.ones(len(p), dtype=bool)
    q = p[use]
    if len(q) > MAX_REFINE_SAMPLES:  # evenly spaced in time: enough for 7 parameters, and fast
        q = q[np.linspace(0, len(q) - 1, MAX_REFINE_SAMPLES).astype(int)]
    scale = max(extent, 1e-9)

    def residual(x: NDArray) -> NDArray:
        # two residuals per sample, out of the plane and radial: their squares sum to the 3-D
        # distance to the circle squared
        m = x[3:6]
        nv = m / max(np.linalg.norm(m), 1e-300)
        rel = q - x[:3]
        h = rel @ nv
        rho = np.sqrt(np.maximum(np.einsum("ij,ij->i", rel, rel) - h**2, 1e-300))
        return np.concatenate([h, rho - x[6]]) / scale

    def jacobian(x: NDArray) -> NDArray:
        m = x[3:6]
        mn = max(np.linalg.norm(m), 1e-300)
        nv = m / mn
        rel = q - x[:3]
        h = rel @ nv
        perp = rel - np.outer(h, nv)
        rho = np.sqrt(np.maximum(np.einsum("ij,ij->i", perp, perp), 1e-300))
        u = perp / rho[:, None]
        J = np.zeros((2 * len(q), 7))
        J[: len(q), :3] = -nv
        J[: len(q), 3:6] = perp / mn
        J[len(q) :, :3] = -u
        J[len(q) :, 3:6] = -(h / mn)[:, None] * u
        J[len(q) :, 6] = -1.0
        return J / scale

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            sol = least_squares(
                residual,
                np.r_[c, nrm, r],
                jac=jacobian,
                loss="soft_l1",
                f_scale=max(tau / 3.0, 1e-12) / scale,
                max_nfev=100,
                x_scale="jac",
            )
            x = sol.x
            converged = bool(sol.success)
        except (ValueError, np.linalg.LinAlgError):
            x = np.r_[c, nrm, r]
            converged = False
    c = x[:3]
    nrm = x[3:6] / np.linalg.norm(x[3:6])
    r = abs(float(x[6]))
    # a point on the axis closest to the trajectory's centroid is the circle centre itself
    # (not converging within max_nfev happens for near-straight tracks, radius >> travel, where
    # the circle is flat in its radius; the result is then rejected by the sweep rule anyway)
    return {
        "centre": c,
        "normal": nrm,
        "radius": r,
        "dist": _dist_circle(p, c, nrm, r),
        "converged": converged,
    }


def _mixture_loglik(dist: NDArray, volume: float, sigma_floor: float, n_iter: int = 60):
    """Gaussian (3-D, isotropic) + uniform-outlier mixture fitted by EM to model distances.

    Returns (log_likelihood, sigma, outlier_ratio, inlier_weights)."""
    d2 = dist**2
    p_out = 1.0 / volume
    sigma2 = max(float(np.median(d2)) / 2.366, sigma_floor**2)  # median of chi2(3) = 2.366
    gamma = 0.05
    for _ in range(n_iter):
        p_in = (1.0 - gamma) * (2.0 * np.pi * sigma2) ** -1.5 * np.exp(-0.5 * d2 / sigma2)
        w = p_in / (p_in + gamma * p_out + 1e-300)
        sw = w.sum()
        new_sigma2 = max(float((w * d2).sum() / (3.0 * max(sw, 1e-12))), sigma_floor**2)
        new_gamma = float(np.clip(1.0 - sw / len(d2), 1e-4, 0.5))
        done = abs(new_sigma2 - sigma2) < 1e-9 * sigma2 and abs(new_gamma - gamma) < 1e-7
        sigma2, gamma = new_sigma2, new_gamma
        if done:
            break
    p_in = (1.0 - gamma) * (2.0 * np.pi * sigma2) ** -1.5 * np.exp(-0.5 * d2 / sigma2)
    ll = float(np.log(p_in + gamma * p_out + 1e-300).sum())
    w = p_in / (p_in + gamma * p_out + 1e-300)
    return ll, math.sqrt(sigma2), gamma, w


def _smooth(x: NDArray, window: int) -> NDArray:
    if window <= 1 or len(x) < window:
        return x
    pad = window // 2
    xp = np.pad(x, pad, mode="edge")
    return np.convolve(xp, np.ones(window) / window, mode="valid")[: len(x)]


def _limits(states: NDArray, inliers: NDArray) -> tuple[float, float]:
    s = states[inliers] if np.count_nonzero(inliers) >= 2 else states
    s = _smooth(s, int(np.clip(len(s) // 20, 1, 9)))
    lo, hi = float(np.min(s)), float(np.max(s))
    return min(lo, hi), max(lo, hi)


def _motion_subsample(p: NDArray, step: float) -> NDArray:
    """Keep a sample when it lies at least ``step`` from the last kept one (first sample kept)."""
    if step <= 0 or len(p) < 3:
        return p
    keep = [0]
    last = p[0]
    for i in range(1, len(p)):
        if np.linalg.norm(p[i] - last) >= step:
            keep.append(i)
            last = p[i]
    if keep[-1] != len(p) - 1 and np.linalg.norm(p[-1] - p[keep[-1]]) >= 0.5 * step:
        keep.append(len(p) - 1)
    return p[np.asarray(keep)]


def _robust_travel(p: NDArray) -> tuple[float, NDArray]:
    c = np.median(p, axis=0)
    d = np.linalg.svd(p - c, full_matrices=False)[2][0]
    t = (p - c) @ d
    return float(np.percentile(t, 98) - np.percentile(t, 2)), d


# --------------------------------------------------------------------------------------------
# joints from the fitted models


def _revolute_joint(
    rev: dict[str, Any], p: NDArray, inl: NDArray, name: str
) -> tuple[Joint, NDArray]:
    c, nrm, r = rev["centre"], rev["normal"], rev["radius"]
    # reference point: the first sample projected onto the circle
    rel = p[0] - c
    radial = rel - (rel @ nrm) * nrm
    nr = np.linalg.norm(radial)
    ref = c + (radial / nr) * r if nr > 1e-12 else p[0]
    joint = Joint(JointType.REVOLUTE, nrm, c, 0.0, 0.0, name=name, reference_point=ref)
    states = joint_state_from_points(joint, p)
    if np.median(states[inl] if inl.any() else states) < 0:
        joint.axis = -joint.axis
        states = -states
    joint.lower, joint.upper = _limits(states, inl)
    return joint, states


def _prismatic_joint(
    pri: dict[str, Any], p: NDArray, inl: NDArray, name: str
) -> tuple[Joint, NDArray]:
    d, c = pri["direction"], pri["centre"]
    ref = c + ((p[0] - c) @ d) * d
    joint = Joint(JointType.PRISMATIC, d, ref, 0.0, 0.0, name=name, reference_point=ref)
    states = joint_state_from_points(joint, p)
    if np.median(states[inl] if inl.any() else states) < 0:
        joint.axis = -joint.axis
        states = -states
    joint.lower, joint.upper = _limits(states, inl)
    return joint, states


def _rigid_joint(rig: dict[str, Any], name: str) -> Joint:
    c = rig["centre"]
    return Joint(JointType.RIGID, [0.0, 0.0, 1.0], c, 0.0, 0.0, name=name, reference_point=c)


def _fit_bic(
    p: NDArray,
    *,
    noise_m: float | None,
    min_sweep_deg: float,
    min_travel_m: float,
    n_hypotheses: int,
    random_state: int | None,
    name: str,
    noise_p: NDArray | None = None,
) -> JointFit:
    rng = np.random.default_rng(random_state)
    sigma_white = estimate_noise(p if noise_p is None else noise_p) if noise_m is None else noise_m
    travel, _ = _robust_travel(p)
    span = p.max(axis=0) - p.min(axis=0)
    extent = float(np.linalg.norm(span))
    # inlier scale for sample consensus: noise, or 1 % of the extent (drift, skeleton jitter)
    tau = max(4.0 * sigma_white, 0.01 * extent, 1e-6)
    sigma_floor = max(0.25 * sigma_white, 1e-6 * max(extent, 1e-3), 1e-7)
    side = np.maximum(span, tau) + 2.0 * tau
    volume = float(np.prod(side))

    # dense logs (1 kHz demonstrations) are fitted on an evenly spaced subset; distances, BIC,
    # states and limits use every sample
    # Dense logs (1 kHz demonstrations) are fitted on an evenly spaced subset; distances, BIC,
    # states and limits use every sample. Dwell does not weigh the sample consensus: its samples
    # are those at least ``step`` apart along the path (a track resting for half the frames would
    # otherwise let a circle through the resting cluster beat the arc).
    fitp = p
    if len(fitp) > MAX_FIT_SAMPLES:
        fitp = fitp[np.linspace(0, len(fitp) - 1, MAX_FIT_SAMPLES).astype(int)]
    cons = _motion_subsample(fitp, max(2.0 * sigma_white, travel / 300.0))
    if len(cons) < 3:
        cons = fitp
    rig = _fit_rigid(p, tau)
    fits: dict[str, dict[str, Any] | None] = {"rigid": rig}
    moving = travel > max(8.0 * sigma_white, min_travel_m)
    pri = _fit_prismatic(fitp, tau, rng, n_hypotheses, cons)
    pri["dist"] = _dist_line(p, pri["direction"], pri["centre"])
    fits["prismatic"] = pri
    rev = _fit_revolute(fitp, tau, rng, n_hypotheses, extent, cons)
    if rev is not None:
        rev["dist"] = _dist_circle(p, rev["centre"], rev["normal"], rev["radius"])
    fits["revolute"] = rev

    n = len(p)
    bic: dict[str, float] = {}
    models: dict[str, dict[str, Any]] = {}
    weights: dict[str, NDArray] = {}
    for kind in ("rigid", "prismatic", "revolute"):
        f = fits[kind]
        if f is None:
            bic[kind] = math.inf
            continue
        ll, sig, gam, w = _mixture_loglik(f["dist"], volume, sigma_floor)
        bic[kind] = -2.0 * ll + (N_PARAMS[kind] + 2) * math.log(n)
        inl = w > 0.5
        weights[kind] = inl
        models[kind] = {
            "log_likelihood": ll,
            "sigma_m": sig,
            "outlier_ratio": gam,
            "residual_m": float(np.sqrt(np.mean(f["dist"][inl] ** 2))) if inl.any() else math.nan,
        }
        if kind == "revolute":
            models[kind]["radius_m"] = float(f["radius"])

    best = min(bic, key=lambda k: bic[k])
    reason = f"lowest BIC ({best})"
    sweep = math.nan
    rev_joint = rev_states = None
    if fits["revolute"] is not None:
        rev_joint, rev_states = _revolute_joint(fits["revolute"], p, weights["revolute"], name)
        sweep = rev_joint.upper - rev_joint.lower
        models["revolute"]["sweep_rad"] = sweep
    if not moving:
        best = "rigid"
        reason = (
            f"no significant motion: robust travel {travel * 1e3:.2f} mm <= max(8 x noise "
            f"{sigma_white * 1e3:.2f} mm, min_travel_m {min_travel_m * 1e3:.1f} mm)"
        )
    elif best == "rigid":
        # significant motion but the rigid model wins BIC: only with huge outlier ratios; prefer
        # the better of the moving models
        best = "prismatic" if bic["prismatic"] <= bic["revolute"] else "revolute"
        reason = f"motion is significant; {best} has the lower BIC of the moving models"
    sagitta = math.nan
    if fits["revolute"] is not None and np.isfinite(sweep):
        sagitta = float(fits["revolute"]["radius"]) * (1.0 - math.cos(min(sweep, math.pi) / 2.0))
        models["revolute"]["sagitta_m"] = sagitta
    if best == "revolute" and sagitta < SAGITTA_NOISE_RATIO * sigma_white:
        best = "prismatic"
        reason = (
            f"circle wins BIC but bows only {sagitta * 1e3:.1f} mm from its chord, less than "
            f"{SAGITTA_NOISE_RATIO:g} x the noise {sigma_white * 1e3:.1f} mm of one sample: a "
            "curvature the noise can make, so the simpler slide is kept"
        )
    elif best == "revolute" and sweep < math.radians(min_sweep_deg):
        best = "prismatic"
        reason = (
            f"circle wins BIC but sweeps only {math.degrees(sweep):.1f} deg < min_sweep_deg "
            f"{min_sweep_deg:g} (radius {fits['revolute']['radius']:.2f} m over a travel of "
            f"{travel:.3f} m): physically a slide whose track drifts"
        )

    if best == "revolute":
        joint, states = rev_joint, rev_states
        inl = weights["revolute"]
        radius = float(fits["revolute"]["radius"])
    elif best == "prismatic":
        inl = weights["prismatic"]
        joint, states = _prismatic_joint(fits["prismatic"], p, inl, name)
        radius = math.nan
    else:
        inl = weights["rigid"]
        joint = _rigid_joint(rig, name)
        states = np.zeros(n)
        radius = math.nan
    dist = fits[best]["dist"]
    resid = (
        float(np.sqrt(np.mean(dist[inl] ** 2))) if inl.any() else float(np.sqrt(np.mean(dist**2)))
    )
    return JointFit(
        joint=joint,
        bic=bic,
        residual_m=resid,
        radius=radius,
        method="bic",
        reason=reason,
        states=states,
        inliers=inl,
        noise_m=sigma_white,
        sweep=sweep if best == "revolute" else math.nan,
        travel_m=travel,
        models=models,
    )


# --------------------------------------------------------------------------------------------
# the paper's rule, eq. (4)


def paper_type_rule(displacement: ArrayLike, zero_tol_m: float = 0.01) -> tuple[NDArray, float]:
    """Eq. (4) at every time step and its time average.

    ``Y = (g_x + g_y + g_z - g_x g_y g_z) (g_x + g_y - g_x g_y)`` on the digitised components
    (1 where ``|g| > zero_tol_m``, else 0). ``Y = 0`` exactly when ``g_x = g_y = 0``: the rule calls
    a
    motion prismatic only when it runs along the frame's z axis.

    Parameters
    ----------
    displacement : array-like, shape (n_samples, 3)
        ``g(n)``: position of the moving point relative to its start.
    zero_tol_m : float
        Components with ``|g| <= zero_tol_m`` count as zero (the paper's "different than zero" on
        noisy data).

    Returns
    -------
    y : ndarray, shape (n_samples,)
    y_mean : float
        ``Y-bar``; 0 means prismatic, anything else revolute.
    """
    g = np.asarray(displacement, dtype=np.float64)
    b = (np.abs(g) > zero_tol_m).astype(np.float64)
    gx, gy, gz = b[:, 0], b[:, 1], b[:, 2]
    y = (gx + gy + gz - gx * gy * gz) * (gx + gy - gx * gy)
    return y, float(y.mean()) if len(y) else 0.0


def _fit_paper(p: NDArray, *, zero_tol_m: float, name: str, bic_fit: JointFit | None) -> JointFit:
    g = p - p[0]
    _, ybar = paper_type_rule(g, zero_tol_m)
    ranges = np.ptp(g, axis=0)
    bic = bic_fit.bic if bic_fit is not None else {k: math.nan for k in N_PARAMS}
    if not np.any(ranges > zero_tol_m):
        joint = Joint(JointType.RIGID, [0, 0, 1], p.mean(axis=0), name=name, reference_point=p[0])
        return JointFit(
            joint,
            bic,
            float(np.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, 1)))),
            method="paper",
            reason="no component ever differs from zero: rigid",
            states=np.zeros(len(p)),
            inliers=np.ones(len(p), bool),
            paper_y=ybar,
        )
    if ybar == 0.0:
        # prismatic: only g_z moves
        axis = np.array([0.0, 0.0, 1.0])
        states = g @ axis
        if np.median(states) < 0:
            axis, states = -axis, -states
        joint = Joint(
            JointType.PRISMATIC,
            axis,
            p[0],
            float(states.min()),
            float(states.max()),
            name=name,
            reference_point=p[0],
        )
        resid = float(np.sqrt(np.mean(np.sum((g - np.outer(states, axis)) ** 2, 1))))
        return JointFit(
            joint,
            bic,
            resid,
            method="paper",
            reason="eq. (4): Y-bar = 0 (only g_z moves): prismatic",
            states=states,
            inliers=np.ones(len(p), bool),
            paper_y=ybar,
        )
    # revolute: theta(n) = arctan(g_i / g_j) on the two components that move most, positions taken
    # in the given frame (the paper assumes its origin on the hinge, its third axis the hinge axis)
    i, j = np.argsort(ranges)[::-1][:2]
    k = 3 - i - j
    i, j = (i, j) if (i, j) in ((0, 1), (1, 2), (2, 0)) else (j, i)  # e_i x e_j = +e_k
    theta = np.unwrap(np.arctan2(p[:, j], p[:, i]))  # angle of (g_i, g_j) about e_k
    states = theta - theta[0]
    axis = np.zeros(3)
    axis[k] = 1.0
    if np.median(states) < 0:
        axis, states = -axis, -states
    joint = Joint(
        JointType.REVOLUTE,
        axis,
        np.zeros(3),
        float(states.min()),
        float(states.max()),
        name=name,
        reference_point=p[0],
    )
    radius = float(np.median(np.hypot(p[:, i], p[:, j])))
    resid = float(
        np.sqrt(
            np.mean(
                (np.hypot(p[:, i], p[:, j]) - radius) ** 2 + (p[:, k] - np.median(p[:, k])) ** 2
            )
        )
    )
    return JointFit(
        joint,
        bic,
        resid,
        radius=radius,
        method="paper",
        reason=f"eq. (4): Y-bar = {ybar:.3f} != 0: revolute about frame axis {'xyz'[k]}",
        states=states,
        inliers=np.ones(len(p), bool),
        sweep=float(np.ptp(states)),
        paper_y=ybar,
    )


# --------------------------------------------------------------------------------------------
# public API


def fit_joint(
    trajectory: ArrayLike,
    method: str = "bic",
    *,
    noise_m: float | None = None,
    min_sweep_deg: float = 15.0,
    min_travel_m: float = 0.005,
    zero_tol_m: float = 0.01,
    n_hypotheses: int = 300,
    random_state: int | None = 0,
    name: str = "",
) -> JointFit:
    """Fit one joint to the time-ordered trajectory of a point on the moving link.

    Parameters
    ----------
    trajectory : array-like, shape (n_samples, 3)
        Positions [m] in time order (a skeleton node trace, a handle / end-effector track).
    method : {"bic", "paper"}
        Model selection (see the module docstring).
    noise_m : float, optional
        White-noise level of the samples [m]; measured from second differences when omitted.
    min_sweep_deg : float
        Smallest observed sweep for which a circle is accepted as a revolute joint (``bic``).
    min_travel_m : float
        Motion below this (and below 8 x noise) is ``rigid`` (``bic``).
    zero_tol_m : float
        Digitisation threshold of eq. (4) (``paper``).
    n_hypotheses : int
        Sample-consensus hypotheses per model.
    random_state : int or None
        Seed of the sample consensus.
    name : str
        Name given to the joint.

    Returns
    -------
    JointFit

    Raises
    ------
    KinematicsError
        Fewer than 3 samples, NaN / Inf, wrong shape, unknown method.
    """
    p = _check_trajectory(trajectory)
    return _fit(
        p,
        method,
        noise_m=noise_m,
        min_sweep_deg=min_sweep_deg,
        min_travel_m=min_travel_m,
        zero_tol_m=zero_tol_m,
        n_hypotheses=n_hypotheses,
        random_state=random_state,
        name=name,
    )


def _fit(p, method, *, noise_p=None, **kw) -> JointFit:
    if method not in METHODS:
        raise KinematicsError(f"Expected method one of {METHODS}, got {method!r}")
    zero_tol_m = kw.pop("zero_tol_m")
    name = kw["name"]
    bic_fit = _fit_bic(p, noise_p=noise_p, **kw)
    if method == "bic":
        return bic_fit
    return _fit_paper(p, zero_tol_m=zero_tol_m, name=name, bic_fit=bic_fit)


def _resample(p: NDArray, n: int) -> NDArray:
    t = np.linspace(0.0, 1.0, len(p))
    tn = np.linspace(0.0, 1.0, n)
    return np.column_stack([np.interp(tn, t, p[:, k]) for k in range(3)])


def fit_joint_from_demos(
    trajectories: list[ArrayLike],
    method: str = "bic",
    **kwargs: Any,
) -> JointFit:
    """Fit one joint to several demonstrations of the same mechanism.

    ``bic``: the demos are stacked (they trace the same circle / line); noise is measured within
    each demo, the reference point is the first demo's first sample and the limits span every demo.
    ``paper``: the demos are resampled to a common length (normalised time) and averaged,
    ``g-bar(n) = 1/K sum_k g^(k)(n)``, then eq. (4) and ``theta(n)`` are applied to the average, as
    the paper writes.

    Parameters
    ----------
    trajectories : list of array-like, each shape (n_samples_k, 3)
    method : {"bic", "paper"}
    **kwargs
        Passed to :func:`fit_joint`.

    Returns
    -------
    JointFit
        ``states`` holds the states of the stacked samples (``bic``) or of the average (``paper``).
    """
    if not isinstance(trajectories, (list, tuple)) or len(trajectories) == 0:
        raise KinematicsError(
            "Expected a non-empty list of demonstration trajectories (each shape (n_samples, 3)), "
            f"got {type(trajectories).__name__} of length {len(trajectories)}"
        )
    demos = [_check_trajectory(t, f"demonstration {k}") for k, t in enumerate(trajectories)]
    opts = dict(
        noise_m=None,
        min_sweep_deg=15.0,
        min_travel_m=0.005,
        zero_tol_m=0.01,
        n_hypotheses=300,
        random_state=0,
        name="",
    )
    unknown = set(kwargs) - set(opts)
    if unknown:
        raise KinematicsError(f"Unknown options {sorted(unknown)}; expected some of {sorted(opts)}")
    opts.update(kwargs)
    if method == "paper":
        n = int(np.median([len(d) for d in demos]))
        avg = np.mean([_resample(d, n) for d in demos], axis=0)
        return _fit(avg, method, **opts)
    if opts["noise_m"] is None:
        sig = [estimate_noise(d) for d in demos]
        opts["noise_m"] = float(np.median(sig))
    stacked = np.concatenate(demos)
    fit = _fit(stacked, method, **opts)
    if fit.joint.type is not JointType.RIGID:
        # states unwrapped per demo (stacking may jump between the end of one and the next start)
        states = np.concatenate([joint_state_from_points(fit.joint, d) for d in demos])
        fit.states = states
        fit.joint.lower, fit.joint.upper = _limits(states, fit.inliers)
        if fit.joint.type is JointType.REVOLUTE:
            fit.sweep = fit.joint.upper - fit.joint.lower
    return fit


def fit_joints_from_traces(traces: ArrayLike, **kwargs: Any) -> list[Joint]:
    """Joints of an object from its skeleton node traces (single joint or a serial chain).

    Thin wrapper over :func:`artimodel.kinematics.joint_count.analyse_traces`, which groups the
    tracks into rigid links, orders the links along the chain and fits each joint to the motion of
    its link relative to its parent link (hierarchical analysis).

    Parameters
    ----------
    traces : array-like, shape (n_frames, n_tracks, 3)
        NaN where a track has no node in a frame.
    **kwargs
        Passed to ``analyse_traces`` (``method``, ``rel_tol``, ``min_presence``...).

    Returns
    -------
    joints : list of Joint, length n_joints
        ``parent`` is the chain index (-1 for the joint attached to the base).
    """
    from .joint_count import analyse_traces

    return analyse_traces(traces, **kwargs).joints
