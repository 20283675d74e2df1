"""Optional numba kernels of the robot self-filter (:mod:`artimodel.vision.robot_filter`).

Imports numba: imported lazily by :func:`artimodel.vision.robot_filter.get_robot_kernels` (None
when numba is missing or ``ARTIMODEL_NO_NUMBA=1`` is set: the filter runs its numpy code), so
that ``import artimodel`` does not import numba. The kernels return what the numpy code returns,
bit for bit (tests/vision/test_vision_robot_numba.py runs both on the same inputs): the same
floating-point operations in the same order, no ``fastmath``. Two details make that hold:

- the 3-term dot products are summed as numpy's ``einsum("ij,ij->i")`` sums them on this numpy,
  ``(x0 y0 + x2 y2) + x1 y1`` (checked by the tests);
- the rotations into the link frames stay numpy matmuls (BLAS, whose results depend on the
  kernel it picks): :func:`gather_boxes` collects every link's box points and their offsets
  from the link origin, the caller multiplies each link's rows by its rotation, and
  :func:`robot_test` / :func:`best_over_links` do the rest of the per-link work in one call.

``error_model="numpy"``: a zero tolerance divides by zero into nan/inf (the test fails), as in
numpy, instead of raising.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._numba_shared import (
    _argsort_stable,
    _eig_sym3,
    _keep_nearest,
    _scatter3,
    _search_left,
    _sorted_copy,
    _widest_axis,
)

__all__ = [
    "best_over_links",
    "gather_boxes",
    "hypothesis_candidates",
    "in_box",
    "object_plane",
    "prelude",
    "robot_test",
]


@njit(cache=True)
def _npmax(x, y):
    # np.maximum: nan when either is nan
    if x != x:
        return x
    if y != y:
        return y
    return x if x >= y else y


@njit(cache=True)
def _fmin(x, y):
    # np.fmin: the other when one is nan
    if x != x:
        return y
    if y != y:
        return x
    return x if x <= y else y


@njit(cache=True)
def gather_boxes(sub, rays, box_lo, box_hi, t):
    """The points of ``sub`` (n, 3) in each link's padded world box ``box_lo/hi`` (L, 3), link
    by link (ascending index within a link): their indices ``pidx`` (M,), the link segments
    ``seg`` (L + 1,), ``D = sub[pidx] - t[link]`` (M, 3) and their rays (M, 3; (0, 3) when
    ``rays`` is empty)."""
    n = sub.shape[0]
    L = box_lo.shape[0]
    has_rays = rays.shape[0] > 0
    inbox = np.zeros((L, n), dtype=np.bool_)
    seg = np.zeros(L + 1, dtype=np.int64)
    for k in range(L):
        lo0, lo1, lo2 = box_lo[k, 0], box_lo[k, 1], box_lo[k, 2]
        hi0, hi1, hi2 = box_hi[k, 0], box_hi[k, 1], box_hi[k, 2]
        cnt = 0
        for i in range(n):
            x = sub[i, 0]
            if x >= lo0 and x <= hi0:
                y = sub[i, 1]
                z = sub[i, 2]
                if y >= lo1 and y <= hi1 and z >= lo2 and z <= hi2:
                    inbox[k, i] = True
                    cnt += 1
        seg[k + 1] = seg[k] + cnt
    M = seg[L]
    pidx = np.empty(M, dtype=np.int64)
    D = np.empty((M, 3))
    R = np.empty((M if has_rays else 0, 3))
    for k in range(L):
        r = seg[k]
        t0, t1, t2 = t[k, 0], t[k, 1], t[k, 2]
        for i in range(n):
            if inbox[k, i]:
                pidx[r] = i
                D[r, 0] = sub[i, 0] - t0
                D[r, 1] = sub[i, 1] - t1
                D[r, 2] = sub[i, 2] - t2
                if has_rays:
                    R[r, 0] = rays[i, 0]
                    R[r, 1] = rays[i, 1]
                    R[r, 2] = rays[i, 2]
                r += 1
    return pidx, seg, D, R


@njit(cache=True)
def _cell_flat(local, r, k, origin, inv_cell, dims):
    """Flat grid cell of row ``r`` in link ``k``'s grid, or -1 outside the tested cells."""
    c0 = np.int64((local[r, 0] - origin[k, 0]) * inv_cell[k])
    c1 = np.int64((local[r, 1] - origin[k, 1]) * inv_cell[k])
    c2 = np.int64((local[r, 2] - origin[k, 2]) * inv_cell[k])
    d0, d1, d2 = dims[k, 0], dims[k, 1], dims[k, 2]
    if c0 < 1 or c0 > d0 - 2 or c1 < 1 or c1 > d1 - 2 or c2 < 1 or c2 > d2 - 2:
        return -1
    return c0 * (d1 * d2) + c1 * d2 + c2


@njit(cache=True, error_model="numpy")
def _sample_test(local, rays, r, has_rays, s, pn, a, lat, t_pad):
    """(q, d2, wn) of row ``r`` against sample ``s`` (the numpy ``_test_link.test``)."""
    x0 = local[r, 0] - pn[s, 0]
    x1 = local[r, 1] - pn[s, 1]
    x2 = local[r, 2] - pn[s, 2]
    n0, n1, n2 = pn[s, 3], pn[s, 4], pn[s, 5]
    h = (x0 * n0 + x2 * n2) + x1 * n1
    d2 = (x0 * x0 + x2 * x2) + x1 * x1
    if has_rays:
        c = (rays[r, 0] * n0 + rays[r, 2] * n2) + rays[r, 1] * n1
        c2 = c * c
        wn = np.sqrt(a * a * c2 + lat * lat * (1.0 - c2))
    else:
        wn = a
    excess = _npmax(np.sqrt(_npmax(d2 - h * h, 0.0)) - t_pad, 0.0)
    u = h / wn
    v = excess / lat
    return u * u + v * v, d2, wn


@njit(cache=True, error_model="numpy")
def _neighbour_q(local, rays, r, has_rays, base, flat, strides, k, nearest, pn, a, lat, t_pad):
    """Least q over the samples of the cell and its 6 face neighbours (np.fmin order)."""
    s0 = strides[k, 0]
    s1 = strides[k, 1]
    q = np.nan
    for o in range(7):
        if o == 0:
            off = 0
        elif o == 1:
            off = s0
        elif o == 2:
            off = -s0
        elif o == 3:
            off = s1
        elif o == 4:
            off = -s1
        elif o == 5:
            off = 1
        else:
            off = -1
        s = nearest[base + flat + off]
        qo, _, _ = _sample_test(local, rays, r, has_rays, s, pn, a, lat, t_pad)
        q = qo if o == 0 else _fmin(q, qo)
    return q


@njit(cache=True, error_model="numpy")
def robot_test(
    n,
    local,
    rays,
    pidx,
    seg,
    order,
    a_all,
    lat_all,
    origin,
    inv_cell,
    cell,
    dims,
    strides,
    near_off,
    nearest,
    pn,
    t_pad,
    reach_out,
):
    """Passes 1 and 2 of the robot test (``robot_filter._mask``): ``hit`` (n,) bool, ``score``
    (n,) (the first passing q, inf elsewhere) and ``close`` (n,) bool (inside a link's grid and
    within ``reach_out`` of its cell's sample, while not yet hit)."""
    has_rays = rays.shape[0] > 0
    hit = np.zeros(n, dtype=np.bool_)
    score = np.full(n, np.inf)
    close = np.zeros(n, dtype=np.bool_)
    L = len(order)
    M = len(pidx)
    todo = np.empty(M, dtype=np.int64)  # rows, link after link in pass-1 order
    todo_flat = np.empty(M, dtype=np.int64)
    todo_seg = np.zeros(L + 1, dtype=np.int64)
    ro2 = reach_out * reach_out
    nt = 0
    for kk in range(L):
        k = order[kk]
        base = near_off[k]
        c18 = 1.8 * cell[k]
        for r in range(seg[k], seg[k + 1]):
            i = pidx[r]
            if hit[i]:
                continue
            flat = _cell_flat(local, r, k, origin, inv_cell, dims)
            if flat < 0:
                continue
            a = a_all[i]
            lat = lat_all[i]
            q, d2, wn = _sample_test(
                local, rays, r, has_rays, nearest[base + flat], pn, a, lat, t_pad
            )
            if q <= 1.0:
                hit[i] = True
                score[i] = q
            if d2 <= ro2:
                close[i] = True
            if not q <= 1.0:
                m = _npmax(wn, a)
                e = lat + t_pad
                reach = np.sqrt(m * m + e * e) + c18
                if d2 <= reach * reach:
                    todo[nt] = r
                    todo_flat[nt] = flat
                    nt += 1
        todo_seg[kk + 1] = nt
    for kk in range(L):
        k = order[kk]
        base = near_off[k]
        for u in range(todo_seg[kk], todo_seg[kk + 1]):
            r = todo[u]
            i = pidx[r]
            if hit[i]:
                continue
            q = _neighbour_q(
                local,
                rays,
                r,
                has_rays,
                base,
                todo_flat[u],
                strides,
                k,
                nearest,
                pn,
                a_all[i],
                lat_all[i],
                t_pad,
            )
            if q <= 1.0:
                hit[i] = True
                score[i] = q
    return hit, score, close


@njit(cache=True, error_model="numpy")
def best_over_links(
    cand,
    n,
    local,
    rays,
    pidx,
    seg,
    a_all,
    lat_all,
    origin,
    inv_cell,
    dims,
    strides,
    near_off,
    nearest,
    pn,
    t_pad,
):
    """The robot's best (least) q of the points ``cand`` over every link's candidate samples
    (cell and 6 neighbours, links in model order; inf where no link's grid holds the point)."""
    has_rays = rays.shape[0] > 0
    pos = np.full(n, -1, dtype=np.int64)
    for u in range(len(cand)):
        pos[cand[u]] = u
    best = np.full(len(cand), np.inf)
    L = len(seg) - 1
    for k in range(L):
        base = near_off[k]
        for r in range(seg[k], seg[k + 1]):
            i = pidx[r]
            u = pos[i]
            if u < 0:
                continue
            flat = _cell_flat(local, r, k, origin, inv_cell, dims)
            if flat < 0:
                continue
            q = _neighbour_q(
                local,
                rays,
                r,
                has_rays,
                base,
                flat,
                strides,
                k,
                nearest,
                pn,
                a_all[i],
                lat_all[i],
                t_pad,
            )
            best[u] = _fmin(best[u], q)
    return best


@njit(cache=True)
def hypothesis_candidates(sub, hit, close, lo, cell, min_nb):
    """The kept points ``flatnonzero(close & ~hit)`` and the robot points whose cell (of size
    ``cell``) has at least ``min_nb`` kept points in its 27 cells (``_object_hypothesis``'s cell
    prefilter; empty ``cand`` where it returns early), both ascending."""
    n = sub.shape[0]
    n_kept = 0
    any_hit = False
    for i in range(n):
        if close[i] and not hit[i]:
            n_kept += 1
        if hit[i]:
            any_hit = True
    kept = np.empty(n_kept, dtype=np.int64)
    u = 0
    for i in range(n):
        if close[i] and not hit[i]:
            kept[u] = i
            u += 1
    none = np.zeros(0, dtype=np.int64)
    if n_kept < min_nb or not any_hit:
        return kept, none
    b0 = np.int64(np.floor(lo[0] / cell)) - 1
    b1 = np.int64(np.floor(lo[1] / cell)) - 1
    b2 = np.int64(np.floor(lo[2] / cell)) - 1
    kc = np.empty((n_kept, 3), dtype=np.int64)
    mx = np.int64(-(2**62))
    for u in range(n_kept):
        i = kept[u]
        kc[u, 0] = np.int64(np.floor(sub[i, 0] / cell)) - b0
        kc[u, 1] = np.int64(np.floor(sub[i, 1] / cell)) - b1
        kc[u, 2] = np.int64(np.floor(sub[i, 2] / cell)) - b2
        for d in range(3):
            if kc[u, d] > mx:
                mx = kc[u, d]
    m = mx + 2
    kkey = np.empty(n_kept, dtype=np.int64)
    for u in range(n_kept):
        kkey[u] = (kc[u, 0] * m + kc[u, 1]) * m + kc[u, 2]
    kkey = _sorted_copy(kkey)
    # the kept cells and their counts (np.unique), spread over their 27 cells and summed per
    # cell (np.bincount over np.unique of the spread keys)
    ukey = np.empty(n_kept, dtype=np.int64)
    ucnt = np.empty(n_kept, dtype=np.int64)
    nu = 0
    s = 0
    while s < n_kept:
        t = s
        while t < n_kept and kkey[t] == kkey[s]:
            t += 1
        ukey[nu] = kkey[s]
        ucnt[nu] = t - s
        nu += 1
        s = t
    ext = np.empty(27 * nu, dtype=np.int64)
    w = np.empty(27 * nu, dtype=np.int64)
    e = 0
    for u in range(nu):
        for a in range(-1, 2):
            for b in range(-1, 2):
                for c in range(-1, 2):
                    ext[e] = ukey[u] + (a * m + b) * m + c
                    w[e] = ucnt[u]
                    e += 1
    srt = _argsort_stable(ext)
    keys = np.empty(len(ext), dtype=np.int64)
    nk = 0
    s = 0
    while s < len(ext):
        t = s
        tot = 0
        while t < len(ext) and ext[srt[t]] == ext[srt[s]]:
            tot += w[srt[t]]
            t += 1
        if tot >= min_nb:
            keys[nk] = ext[srt[s]]
            nk += 1
        s = t
    if nk == 0:
        return kept, none
    keys = keys[:nk]
    xmin = ymin = zmin = np.int64(2**62)
    xmax = ymax = zmax = np.int64(-(2**62))
    for v in range(nk):
        kz = keys[v] % m
        kxy = keys[v] // m
        ky = kxy % m
        kx = kxy // m
        xmin, xmax = min(xmin, kx), max(xmax, kx)
        ymin, ymax = min(ymin, ky), max(ymax, ky)
        zmin, zmax = min(zmin, kz), max(zmax, kz)
    lo0, hi0 = np.float64(xmin + b0) * cell, np.float64(xmax + b0 + 1) * cell
    lo1, hi1 = np.float64(ymin + b1) * cell, np.float64(ymax + b1 + 1) * cell
    lo2, hi2 = np.float64(zmin + b2) * cell, np.float64(zmax + b2 + 1) * cell
    out = np.empty(n, dtype=np.int64)
    nc = 0
    for i in range(n):
        if not hit[i]:
            continue
        x, y, z = sub[i, 0], sub[i, 1], sub[i, 2]
        if x >= lo0 and x < hi0 and y >= lo1 and y < hi1 and z >= lo2 and z < hi2:
            r0 = np.int64(np.floor(x / cell)) - b0
            r1 = np.int64(np.floor(y / cell)) - b1
            r2 = np.int64(np.floor(z / cell)) - b2
            rkey = (r0 * m + r1) * m + r2
            p = _search_left(keys, rkey)
            if p > nk - 1:
                p = nk - 1
            if keys[p] == rkey:
                out[nc] = i
                nc += 1
    return kept, out[:nc]


@njit(cache=True)
def in_box(pts, lo, hi):
    """Indices of the points of ``pts`` (n, 3) in the box ``lo <= p <= hi``, ascending."""
    n = pts.shape[0]
    out = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        x = pts[i, 0]
        if x >= lo[0] and x <= hi[0]:
            y = pts[i, 1]
            if y >= lo[1] and y <= hi[1]:
                z = pts[i, 2]
                if z >= lo[2] and z <= hi[2]:
                    out[m] = i
                    m += 1
    return out[:m]


@njit(cache=True)
def prelude(pts, lo, hi, vp, ax_sig, s0, s2, z0, lat_per_m, model_error):
    """The points of ``pts`` in the box ``lo <= p <= hi`` (``near``, ascending) and
    ``sub = pts[near]``; with a view point (``vp`` of shape (3,), else (0,)) their unit rays
    (``rel / max(|rel|, 1e-9)``) and the sensor tolerances of ``SelfFilterParams.tolerances``
    (``a = ax_sig (s0 + s2 (r - z0)^2) + e``, ``lat = lat_per_m r + e``, ``lat_per_m`` the
    product ``lateral_px * pixel_angle_rad``) and the widest of them (0 without)."""
    near = in_box(pts, lo, hi)
    m = len(near)
    sub = np.empty((m, 3))
    for u in range(m):
        i = near[u]
        sub[u, 0] = pts[i, 0]
        sub[u, 1] = pts[i, 1]
        sub[u, 2] = pts[i, 2]
    if vp.shape[0] == 0:
        return near, sub, np.zeros((0, 3)), np.zeros(0), np.zeros(0), 0.0
    rays = np.empty((m, 3))
    a = np.empty(m)
    lat = np.empty(m)
    widest = -np.inf
    for u in range(m):
        r0 = sub[u, 0] - vp[0]
        r1 = sub[u, 1] - vp[1]
        r2 = sub[u, 2] - vp[2]
        rng = np.sqrt((r0 * r0 + r2 * r2) + r1 * r1)
        d = _npmax(rng, 1e-9)
        rays[u, 0] = r0 / d
        rays[u, 1] = r1 / d
        rays[u, 2] = r2 / d
        x = rng - z0
        a[u] = ax_sig * (s0 + s2 * (x * x)) + model_error
        lat[u] = lat_per_m * rng + model_error
        w = _npmax(a[u], lat[u])
        widest = _npmax(widest, w) if u > 0 else w
    return near, sub, rays, a, lat, widest


@njit(cache=True)
def object_plane(sub, kept, cand, ax_tol, lat_tol, rays_w, model_error_m, radius, k, min_nb):
    """:func:`artimodel.vision.robot_filter._object_plane` after its inputs: for every robot
    point ``cand`` the ``k`` nearest kept points ``kept`` within ``radius`` (a sweep along the
    axis of largest range; the KD-tree query's set), kept when at least ``min_nb``; their local
    plane (3 x 3 Jacobi: the least-variance direction, LAPACK's values, not its bits) and the
    squared normalised offset ``h^2 / w^2`` of the point from it, for the candidates whose
    neighbours spread in two directions. Returns (cand, d2) (only decisions against the robot
    score are taken from d2)."""
    nk = kept.shape[0]
    m = cand.shape[0]
    ax = _widest_axis(sub, kept, nk)
    key = np.empty(nk)
    for u in range(nk):
        key[u] = sub[kept[u], ax]
    order = _argsort_stable(key)
    xs = np.empty(nk)
    for u in range(nk):
        xs[u] = key[order[u]]
    r2 = radius * radius
    out_c = np.empty(m, dtype=np.int64)
    out_d = np.empty(m)
    bd = np.empty(k)
    bj = np.empty(k, dtype=np.int64)
    A = np.empty((3, 3))
    V = np.empty((3, 3))
    lam = np.empty(3)
    vec = np.empty((3, 3))
    n_out = 0
    for t in range(m):
        i = cand[t]
        px, py, pz = sub[i, 0], sub[i, 1], sub[i, 2]
        x = sub[i, ax]
        right = _search_left(xs, x)  # the first kept point at or after x along the sweep axis
        left = right - 1
        cnt = 0
        while left >= 0 or right < nk:
            if right < nk and (left < 0 or xs[right] - x <= x - xs[left]):
                qq = right
                right += 1
            else:
                qq = left
                left -= 1
            dx = xs[qq] - x
            lim = bd[k - 1] if cnt == k else r2
            if dx * dx > lim:
                break
            j = kept[order[qq]]
            ex = sub[j, 0] - px
            ey = sub[j, 1] - py
            ez = sub[j, 2] - pz
            dd = ex * ex + ey * ey + ez * ez
            if dd >= r2 or (cnt == k and dd >= bd[k - 1]):
                continue
            cnt = _keep_nearest(bd, bj, cnt, k, dd, j)
        if cnt < min_nb:
            continue
        mx, my, mz, a00, a01, a02, a11, a12, a22 = _scatter3(sub, bj, cnt)
        _eig_sym3(a00, a01, a02, a11, a12, a22, cnt, A, V, lam, vec)
        d0, d1, d2 = lam[0], lam[1], lam[2]
        if not d1 >= d2 / 16.0:  # a line of points: the plane is free to turn
            continue
        n0, n1, n2 = vec[0, 0], vec[1, 0], vec[2, 0]
        h = (px - mx) * n0 + (py - my) * n1 + (pz - mz) * n2
        a_t = ax_tol[i] - model_error_m
        l_t = lat_tol[i] - model_error_m
        c = rays_w[i, 0] * n0 + rays_w[i, 1] * n1 + rays_w[i, 2] * n2
        c2 = c * c
        w2 = a_t * a_t * c2 + l_t * l_t * (1.0 - c2) + 9.0 * d0
        out_c[n_out] = i
        out_d[n_out] = h * h / w2
        n_out += 1
    return out_c[:n_out].copy(), out_d[:n_out].copy()
