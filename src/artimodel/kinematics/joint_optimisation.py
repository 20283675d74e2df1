"""The joint optimisation on the frames' clouds: stage 3 of :mod:`.refine`.

Axis direction, axis point (revolute), every frame's state and, when frames see the link's
other face, its thickness, optimised together by Levenberg-Marquardt on Huber-weighted
point-to-plane distances of the moved reference points to each frame's cloud, correspondences
re-found at a shrinking radius (:func:`_optimise`); revolute states wrapped about the
reference frame's (:func:`_wrap`).

Shapes where the docstrings do not give them: ``a0`` / ``o0`` shape (3,), ``s0`` and ``s``
shape (n_frames,), ``src`` shape (n, 3).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..types import JointType
from .link_faces import MAX_THICKNESS_M, _as_seen
from .registration import _Frame, _irls, _move, _perp_basis, _rodrigues, _symmetric_normals

#: Rounds of correspondences at the last radius that the joint optimisation adds to its radius
#: schedule while the axis still turns by more than ``OPT_SETTLED_DEG`` (or the axis point moves
#: by more than 0.05 voxel) from one round to the next.
OPT_EXTRA_ROUNDS = 8

OPT_SETTLED_DEG = 0.02


def _wrap(jtype: JointType, s: NDArray, ref: int) -> NDArray:
    """Revolute states relative to the reference frame's, wrapped to (-pi, pi]."""
    if jtype is not JointType.REVOLUTE:
        return s
    rel = s - s[ref]
    return s[ref] + (rel + math.pi) % (2 * math.pi) - math.pi


def _optimise(
    jtype: JointType,
    a0: NDArray,
    o0: NDArray,
    s0: NDArray,
    src: NDArray,
    frames: list[_Frame | None],
    ref: int,
    voxel: float,
    radii: list[float],
    src_nrm: NDArray | None = None,
    eyes: NDArray | None = None,
    thick: float | None = 0.0,
    second: tuple[int, NDArray, NDArray] | None = None,
) -> tuple[NDArray, NDArray, NDArray, float, float, float | None]:
    """Axis, origin and states (``s[ref]`` fixed) minimising the robust point-to-plane distance
    of the moved reference points to every frame, along ``src_nrm`` (the reference points'
    normals, moved with them) or else the frame's normals at the correspondences.

    With ``eyes`` (camera position per frame, shape (n_frames, 3)) and ``src_nrm`` (oriented towards
    the reference frame's camera), each frame sees each moved point as :func:`.link_faces._as_seen`
    says: points seen edge-on are left out, and points whose face has turned away are matched to the
    face behind, ``thick`` farther, with ``thick`` optimised with the joint (a door's front face
    registered onto its back face, one thickness away, biased the axis position by 20 to 45 mm);
    with ``thick=None`` they are left out.

    ``second``: (frame index ``r2``, points shape (n2, 3), normals shape (n2, 3) oriented
    towards ``eyes[r2]``), the moving points of a second reference frame (``SECOND_REF_SHARE``),
    moved from ``r2`` to every other frame (the reference frame included) by ``s[k] - s[r2]``
    with the same joint; ``s[r2]`` is then a parameter of both sets of residuals. Returns (axis,
    origin, states, rms, inliers, thickness)."""
    K = len(frames)
    a, o, s = a0.copy(), o0.copy(), s0.copy()
    rev = jtype is JointType.REVOLUTE
    n_geo = 4 if rev else 2
    rms = inl = math.nan
    sighted = eyes is not None and src_nrm is not None
    sources = [(ref, src, src_nrm)]
    if second is not None and sighted and np.isfinite(s0[second[0]]) and second[0] != ref:
        sources.append(second)
    # the radius schedule, then the last radius again until the joint settles: each round
    # re-finds the correspondences once, and a tilted start needs more rounds than the schedule
    # has (CabinetTall_46236 door: 3.9 degrees after the schedule, 1.5 after 4 more rounds)
    sched = list(radii) + [radii[-1]] * OPT_EXTRA_ROUNDS
    for i_rad, rad in enumerate(sched):
        a_prev, o_prev = a.copy(), o.copy()
        e1, e2 = _perp_basis(a)
        # correspondences at the current estimate: (frame k, source frame j, moved points'
        # reference positions, frame points, directions, flipped)
        pairs = []
        n_in = n_all = 0
        for j, pts_j, nrm_j in sources:
            use = [k for k in range(K) if frames[k] is not None and k != j and np.isfinite(s[k])]
            for k in use:
                p, nk, keep, flip = _as_seen(
                    jtype, a, o, s[k] - s[j], pts_j, nrm_j, eyes[k] if sighted else None, thick
                )
                d, jj = frames[k].tree.query(p, k=1, distance_upper_bound=rad)
                ok = np.isfinite(d)
                n_in += int(ok.sum())
                n_all += len(p)
                if ok.sum() >= 3:
                    kidx = np.flatnonzero(keep) if keep is not None else np.arange(len(p))
                    fl_all = flip.astype(np.float64) if flip is not None else np.zeros(len(p))
                    if nrm_j is None:  # the frame's normals
                        nt = frames[k].nrm[jj[ok]]
                    else:  # the reference's, moved with the link (and the frame's: a turn)
                        if nk is None:
                            nk = nrm_j @ _rodrigues(a, s[k] - s[j]).T if rev else nrm_j
                        nt = _symmetric_normals(nk[ok], frames[k].nrm[jj[ok]]) if rev else nk[ok]
                    q, fl = frames[k].pts[jj[ok]], fl_all[ok]
                    pairs.append((k, j, pts_j[kidx[ok]], q, nt, fl))
        inl = n_in / max(n_all, 1)
        if not pairs:
            break
        # one state parameter per frame (relative to the reference's), in order of appearance
        col: dict[int, int] = {}
        for k, j, *_r in pairs:
            for f in (k, j):
                if f != ref and f not in col:
                    col[f] = n_geo + len(col)
        # the thickness is a parameter when enough matched points see the other face
        fit_t = sighted and thick is not None and sum(float(pr[5].sum()) for pr in pairs) >= 20
        n_par = n_geo + len(col) + int(fit_t)
        rows = np.cumsum([0] + [len(pr[2]) for pr in pairs])
        blocks = [(col.get(k, -1), col.get(j, -1), p, q, n, fl) for k, j, p, q, n, fl in pairs]

        def unpack(x: NDArray, a=a, o=o, e1=e1, e2=e2) -> tuple[NDArray, NDArray]:
            ax = a + x[0] * e1 + x[1] * e2
            ax = ax / np.linalg.norm(ax)
            org = o + (x[2] * e1 + x[3] * e2 if rev else 0.0)
            return ax, org

        def state(x: NDArray, c: int) -> float:
            return x[c] if c >= 0 else 0.0  # -1: the reference frame

        def resid(
            x: NDArray, blocks=blocks, unpack=unpack, fit_t=fit_t, th0=thick or 0.0
        ) -> NDArray:
            ax, org = unpack(x)
            th = x[-1] if fit_t else th0
            out = []
            for ck, cj, p, q, n, fl in blocks:
                m = _move(jtype, ax, org, state(x, ck) - state(x, cj), p)
                # a point matched to the face behind lies ``th`` farther along -n
                out.append(np.einsum("ij,ij->i", n, m - q) - th * fl)
            return np.concatenate(out)

        def jac(
            x: NDArray,
            r0: NDArray,
            blocks=blocks,
            unpack=unpack,
            rows=rows,
            e1=e1,
            e2=e2,
            n_par=n_par,
            fit_t=fit_t,
        ) -> NDArray:
            J = np.zeros((rows[-1], n_par))
            for c in (0, 1):  # axis direction: forward differences
                xh = x.copy()
                xh[c] += 1e-6
                J[:, c] = (resid(xh) - r0) / 1e-6
            ax, org = unpack(x)
            for i, (ck, cj, p, _q, n, fl) in enumerate(blocks):
                sl = slice(rows[i], rows[i + 1])
                if fit_t:
                    J[sl, -1] = -fl
                if rev:
                    R = _rodrigues(ax, state(x, ck) - state(x, cj))
                    v = (p - org) @ R.T
                    d_s = np.einsum("ij,ij->i", n, np.cross(ax, v))
                    J[sl, 2] = n @ (e1 - R @ e1)
                    J[sl, 3] = n @ (e2 - R @ e2)
                else:
                    d_s = n @ ax
                if ck >= 0:
                    J[sl, ck] += d_s
                if cj >= 0:
                    J[sl, cj] -= d_s
            return J

        x0 = np.zeros(n_par)
        for f, c in col.items():
            x0[c] = s[f] - s[ref]
        if fit_t:
            x0[-1] = thick
        xs, r = _irls(resid, jac, x0, voxel)
        a, o = unpack(xs)
        for f, c in col.items():
            s[f] = s[ref] + xs[c]
        if fit_t:
            thick = float(np.clip(xs[-1], 0.0, MAX_THICKNESS_M))
        s = _wrap(jtype, s, ref)
        rms = float(np.sqrt(np.mean(r**2))) if len(r) else math.nan
        moved = math.degrees(math.acos(min(1.0, abs(float(a @ a_prev)))))
        shift = float(np.linalg.norm(np.cross(o - o_prev, a))) if rev else 0.0
        if i_rad >= len(radii) - 1 and moved < OPT_SETTLED_DEG and shift < 0.05 * voxel:
            break
    return a, o, s, rms, inl, thick
