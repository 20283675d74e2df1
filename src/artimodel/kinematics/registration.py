"""Point-cloud registration primitives of the joint refinement (:mod:`.refine`).

Downsampled frames with their normals and k-d tree (:class:`_Frame`), PCA normals, rigid and
translation-only point-to-plane ICP (Huber weights, a small point-to-point term), the
Levenberg-Marquardt solver on Huber-weighted least squares of the joint optimisation, a joint's
motion of points, the symmetric point-to-plane directions and the symmetric trimmed distance
that judges a motion. Pure array functions; no input checks (the inner loops).

Shapes where the functions' docstrings do not give them: ``_skew(v)``, v shape (3,), returns
(3, 3); ``_perp_basis(a)``, a unit shape (3,), returns two unit vectors shape (3,) completing
it to an orthonormal basis; ``_apply(T, pts)``, T shape (4, 4), pts shape (n, 3), returns
(n, 3); ``_icp(src, frame_pts, frame_nrm, tree, T0, ...)``, src shape (n, 3), frame points and
normals shape (m, 3), T0 and the returned pose shape (4, 4); ``_irls(resid, jac, x0, ...)``,
x0 shape (n_par,), ``resid(x)`` shape (n_res,), ``jac(x, r)`` shape (n_res, n_par);
``_rodrigues(a, angle)``, a unit shape (3,), returns (3, 3); ``_move(jtype, a, o, s, pts)``,
axis a and point o shape (3,), pts shape (n, 3), returns (n, 3); ``_orient(nrm, pts, eye)``,
nrm and pts shape (n, 3), eye shape (3,) or None, returns (n, 3); ``_trim_cost(p, tree, ...)``,
p shape (n, 3); ``_icp_translation(src, frame, t0, ...)``, src shape (n, 3), t0 shape (3,).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..types import JointType

#: The joint optimisation measures each residual along the unit sum of the moved reference normal
#: and the frame's normal at the correspondence (symmetric point-to-plane,
#: :func:`_symmetric_normals`) where the two lie within this many degrees of each other; the
#: reference's alone elsewhere. Each normal carries its own cloud's errors, and errors that
#: differ over the link bias the axis (a uniform tilt does not): on the CabinetTall_46236 door
#: (a 0.18 x 0.3 m face seen at 50 degrees of incidence) the reference normals lie 7 degrees
#: (rms) off the door's plane, 10 degrees along its top edge, which the cabinet's top plate
#: adjoins in the reference frame (the closed door); the frames' normals 13 degrees, other
#: errors in other frames. Started from the true joint, the optimum along the reference normals
#: lay 0.65 to 1.2 degrees off (4 runs; 0.2 along the door plane's normal), the refined axis 0.06
#: to 3.0 degrees (9 runs: seeds 0-2, random states 0-2); with the sum, 0.06 to 1.2 (the test
#: with normals tilted along one edge: 0.30-0.92 -> 0.06-0.48). Where they disagree by more,
#: one straddles two faces (a narrow strip, a 3 cm beam: the frames' 10 downsampled neighbours
#: span 2 voxels); the sum everywhere moved the synthetic phone arm's distal axis point by 3 to
#: 7 mm (the test's seeds 1 and 5: 0.4 / 2.7 -> 7.5 / 5.2 mm; 3.1 / 0.9 mm with this limit).
#: Revolute joints only: a slide's direction is seen only through the few faces not parallel to
#: it (the CabinetTall_46236 drawer's 4 cm front strip), and the sum took that drawer's seed 0
#: from 0.3-0.5 to 1.7-1.8 degrees (random states 0-2). The plates' weakly observed axis
#: position (:mod:`.refine` docstring) moved with it (measured before ``SECOND_REF_SHARE``,
#: which took the cabinet door to 2.1 mm), 9 runs each, median (max) mm: cabinet door 7.6
#: (21.5) -> 11.6 (33.3), car door 1.0 (7.2) -> 3.6 (5.3), dishwasher 3.8 (7.3) -> 1.8 (2.6),
#: Microwave_7236 8.0 (46.9) -> 7.6 (31.5); the axes' medians within 0.08 degrees.
SYM_AGREE_DEG = 60.0


def _normals(
    pts: NDArray, k: int = 10, cloud: NDArray | None = None, tree: cKDTree | None = None
) -> NDArray:
    """Unit normals at ``pts`` by PCA of their k nearest neighbours in ``cloud`` (default
    ``pts`` itself; ``tree``: its k-d tree, when already built), shape (n_points, 3)."""
    cloud = pts if cloud is None else cloud
    k = min(k, len(cloud))
    if k < 3:
        return np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    _, idx = (tree if tree is not None else cKDTree(cloud)).query(pts, k=k)
    nb = cloud[idx] - cloud[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vec = np.linalg.eigh(cov)
    return vec[:, :, 0]


def _skew(v: NDArray) -> NDArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _perp_basis(a: NDArray) -> tuple[NDArray, NDArray]:
    t = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, t)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _apply(T: NDArray, pts: NDArray) -> NDArray:
    return pts @ T[:3, :3].T + T[:3, 3]


@dataclass
class _Frame:
    pts: NDArray  # downsampled cloud, (n, 3)
    nrm: NDArray  # its normals, (n, 3)
    tree: cKDTree


def _icp(
    src: NDArray,
    frame_pts: NDArray,
    frame_nrm: NDArray,
    tree: cKDTree,
    T0: NDArray,
    radii: list[float],
    huber: float,
    w_point: float = 0.1,
) -> tuple[NDArray, float]:
    """Rigid point-to-plane ICP (with a small point-to-point term so that a plate does not slide
    within its plane). Returns the pose and the inlier fraction at the last radius."""
    T = T0.copy()
    frac = 0.0
    for rad in radii:
        for _ in range(3):
            p = _apply(T, src)
            d, j = tree.query(p, k=1, distance_upper_bound=rad)
            ok = np.isfinite(d)
            frac = float(ok.mean())
            if ok.sum() < 6:
                return T, frac
            p, q, n = p[ok], frame_pts[j[ok]], frame_nrm[j[ok]]
            r_pl = np.einsum("ij,ij->i", n, p - q)
            w = np.minimum(1.0, huber / np.maximum(np.abs(r_pl), 1e-12))
            A = np.hstack([np.cross(p, n), n])  # d r / d (omega, t)
            H = (A * w[:, None]).T @ A
            g = (A * w[:, None]).T @ r_pl
            # point-to-point term (weight w_point): r = p - q, J = [-[p]x, I]
            dq = p - q
            Hp = np.zeros((6, 6))
            gp = np.zeros(6)
            S = np.einsum("ni,nj->ij", p, p)
            sp = p.sum(axis=0)
            m = len(p)
            # sum over points of J^T J and J^T r with J = [-[p]x, I]
            Hp[:3, :3] = np.trace(S) * np.eye(3) - S
            Hp[:3, 3:] = _skew(sp)
            Hp[3:, :3] = -_skew(sp)
            Hp[3:, 3:] = m * np.eye(3)
            gp[:3] = np.cross(p, dq).sum(axis=0)
            gp[3:] = dq.sum(axis=0)
            H = H + w_point * Hp + 1e-9 * np.eye(6)
            g = g + w_point * gp
            x = -np.linalg.solve(H, g)
            dT = np.eye(4)
            dT[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
            dT[:3, 3] = x[3:]
            T = dT @ T
            if np.linalg.norm(x[:3]) < 1e-5 and np.linalg.norm(x[3:]) < 1e-5:
                break
    return T, frac


def _irls(resid, jac, x0: NDArray, scale: float, n_iter: int = 12) -> tuple[NDArray, NDArray]:
    """Levenberg-Marquardt on Huber-weighted (iteratively reweighted) least squares.

    Returns the parameters and the residuals there. The normal equations are tiny (a few axis
    parameters plus one state per frame), so this costs about one residual evaluation per step
    (``scipy.optimize.least_squares`` spends most of its time in an SVD of the tall Jacobian).
    ``jac(x, r)`` gets the residuals at ``x`` as well (for its finite differences).
    """

    def huber_cost(r: NDArray) -> float:
        a = np.abs(r)
        return float(np.sum(np.where(a <= scale, 0.5 * r**2, scale * (a - 0.5 * scale))))

    x = x0.copy()
    r = resid(x)
    cost = huber_cost(r)
    lam = 1e-3
    for _ in range(n_iter):
        J = jac(x, r)
        w = np.minimum(1.0, scale / np.maximum(np.abs(r), 1e-12))
        Jw = J * w[:, None]
        H = Jw.T @ J
        g = Jw.T @ r
        improved = False
        for _try in range(6):
            dx = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            xn = x + dx
            rn = resid(xn)
            cn = huber_cost(rn)
            if cn < cost:
                x, r, cost = xn, rn, cn
                lam = max(lam / 3.0, 1e-7)
                improved = True
                break
            lam *= 10.0
        if not improved or np.max(np.abs(dx)) < 1e-7:
            break
    return x, r


def _rodrigues(a: NDArray, angle: float) -> NDArray:
    """Rotation matrix about unit ``a`` (no input checks: the inner loop)."""
    K = _skew(a)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _move(jtype: JointType, a: NDArray, o: NDArray, s: float, pts: NDArray) -> NDArray:
    if jtype is JointType.REVOLUTE:
        return (pts - o) @ _rodrigues(a, s).T + o
    return pts + s * a


def _symmetric_normals(n_src: NDArray, n_frame: NDArray) -> NDArray:
    """The point-to-plane directions of the joint optimisation, shape (n, 3): the unit sum of
    the moved reference normals ``n_src`` and the frame's normals at the correspondences
    ``n_frame`` (turned to the reference's side: PCA normals have no sign), the symmetric
    objective of Rusinkiewicz (2019, "A symmetric objective function for ICP"); the reference's
    alone where the two lie more than ``SYM_AGREE_DEG`` apart (one of them straddles two faces:
    an edge, a narrow strip)."""
    dot = np.einsum("ij,ij->i", n_src, n_frame)
    m = n_src + np.where(dot < 0.0, -1.0, 1.0)[:, None] * n_frame
    m /= np.linalg.norm(m, axis=1, keepdims=True)  # two unit vectors within 90 deg: >= sqrt(2)
    agree = np.abs(dot) >= math.cos(math.radians(SYM_AGREE_DEG))
    return np.where(agree[:, None], m, n_src)


def _orient(nrm: NDArray, pts: NDArray, eye: NDArray | None) -> NDArray:
    """Normals turned towards ``eye`` (unchanged without one)."""
    if eye is None:
        return nrm
    sign = np.sign(np.einsum("ij,ij->i", nrm, eye - pts))
    return nrm * np.where(sign == 0, 1.0, sign)[:, None]


def _trim_cost(p: NDArray, tree: cKDTree, tau: float, keep: float = 0.7) -> float:
    """Symmetric trimmed distance between moved points ``p`` and a target (its tree): the mean of
    the smallest ``keep`` share of the nearest-neighbour distances (capped at tau) both ways, so
    that a state which leaves much of the target unexplained costs as much as one that leaves
    the moved points unmatched."""

    def trim(d: NDArray) -> float:
        d = np.minimum(d, tau)
        m = max(1, int(keep * len(d)))
        return float(np.mean(np.partition(d, m - 1)[:m]))

    d1 = tree.query(p, k=1, distance_upper_bound=tau)[0]
    tgt = tree.data
    if len(tgt) > 2 * len(p):
        tgt = tgt[:: len(tgt) // len(p)]
    d2 = cKDTree(p).query(tgt, k=1, distance_upper_bound=tau)[0]
    return 0.5 * (trim(d1) + trim(d2))


def _icp_translation(
    src: NDArray, frame: _Frame, t0: NDArray, radii: list[float], huber: float, w_point: float = 0.1
) -> NDArray:
    """Translation-only ICP (point-to-plane, Huber weights, the small point-to-point term of
    :func:`_icp`), from ``t0``; returns the translation, shape (3,)."""
    t = np.asarray(t0, dtype=np.float64).copy()
    for rad in radii:
        for _ in range(5):
            p = src + t
            d, j = frame.tree.query(p, k=1, distance_upper_bound=rad)
            ok = np.isfinite(d)
            if ok.sum() < 6:
                return t
            p, q, n = p[ok], frame.pts[j[ok]], frame.nrm[j[ok]]
            r = np.einsum("ij,ij->i", n, p - q)
            w = np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-12))
            H = (n * w[:, None]).T @ n + (w_point * len(p) + 1e-9) * np.eye(3)
            g = (n * w[:, None]).T @ r + w_point * (p - q).sum(axis=0)
            dt = -np.linalg.solve(H, g)
            t = t + dt
            if np.linalg.norm(dt) < 1e-5:
                break
    return t
