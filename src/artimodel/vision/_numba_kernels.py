"""Optional numba kernels of the organised path (:mod:`artimodel.vision.organised`).

Imports numba: imported lazily by :func:`artimodel.vision.organised.get_kernels` (None when
numba is missing or the environment variable ``ARTIMODEL_NO_NUMBA=1`` is set: the callers use
their numpy code), so that ``import artimodel`` does not import numba (~0.6 s). Every kernel returns
what the numpy code returns, bit for bit (tests/vision/test_vision_numba.py runs both on the
same inputs): the same floating-point operations in the same order, no ``fastmath``.

Compiled with ``cache=True``: the first call on a fresh machine compiles (about a second, see
the report of issue 3), later processes load the machine code from ``__pycache__``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "back_project",
    "candidate_pixels",
    "first_samples",
    "fragment_border",
    "grid_fragments",
    "interval_counts",
    "group_pairs",
    "nearest_sample_pixels",
    "output_masks",
]


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def grid_fragments(
    img,
    base,
    W2,
    pts,
    tol2,
    use_between,
    msr,
    msc,
    half,
    H,
    W,
    depth_flat,
    valid_flat,
    fx,
    fy,
    cx,
    cy,
    T,
):
    """Fragments of :func:`artimodel.vision.organised._grid_clusters`: the samples linked to
    their 4 forward grid neighbours (0, 1), (1, -1), (1, 0), (1, 1) when closer than tol
    (squared: ``tol2``), or, with ``use_between``, when both lie within tol of the
    full-resolution pixel between them; connected components labelled in the order of
    their first sample (as scipy's ``connected_components``). Returns (labels, count)."""
    n = base.shape[0]
    parent = np.arange(n)
    for i in range(n):
        for o in range(4):
            if o == 0:
                dr, dc = 0, 1
            elif o == 1:
                dr, dc = 1, -1
            elif o == 2:
                dr, dc = 1, 0
            else:
                dr, dc = 1, 1
            b = img[base[i] + dr * W2 + dc]
            if b < 0:
                continue
            e0 = pts[i, 0] - pts[b, 0]
            e1 = pts[i, 1] - pts[b, 1]
            e2 = pts[i, 2] - pts[b, 2]
            close = e0 * e0 + e1 * e1 + e2 * e2 <= tol2
            if not close and use_between:
                r = min(msr[i] + dr * half, H - 1)
                c = min(max(msc[i] + dc * half, 0), W - 1)
                fl = r * W + c
                if valid_flat[fl]:
                    z = depth_flat[fl]
                    x = (c - cx) * (z / fx)
                    y = (r - cy) * (z / fy)
                    a1 = 0.0
                    a2 = 0.0
                    for k in range(3):
                        acc = x * T[k, 0]
                        acc += y * T[k, 1]
                        acc += z * T[k, 2]
                        acc += T[k, 3]
                        u = acc - pts[i, k]
                        v = acc - pts[b, k]
                        a1 += u * u
                        a2 += v * v
                    close = a1 <= tol2 and a2 <= tol2
            if close:
                ra, rb = _find(parent, i), _find(parent, b)
                if ra != rb:
                    if ra < rb:
                        parent[rb] = ra
                    else:
                        parent[ra] = rb
    lab = np.empty(n, dtype=np.int64)
    root_lab = np.full(n, -1, dtype=np.int64)
    k = 0
    for i in range(n):
        r = _find(parent, i)
        if root_lab[r] < 0:
            root_lab[r] = k
            k += 1
        lab[i] = root_lab[r]
    return lab, k


@njit(cache=True)
def back_project(rows, cols, z, fx, fy, cx, cy, T):
    """:func:`artimodel.vision.organised._back_project`: world points of pixels (rows, cols)
    with depth z, shape (n, 3) (the same operations in the same order)."""
    n = z.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        zi = z[i]
        x = (cols[i] - cx) * (zi / fx)
        y = (rows[i] - cy) * (zi / fy)
        for k in range(3):
            acc = x * T[k, 0]
            acc += y * T[k, 1]
            acc += zi * T[k, 2]
            acc += T[k, 3]
            out[i, k] = acc
    return out


@njit(cache=True)
def first_samples(valid, s, Hc, Wc):
    """The samples of the organised path: per cell of s x s pixels (row-major) its first pixel
    with depth (raster order) and its number of pixels with depth. Returns (cell, sr, sc, nb):
    the flat indices of the cells holding a sample (increasing), the sample's pixel, the
    count."""
    H, W = valid.shape
    m = Hc * Wc
    cell = np.empty(m, dtype=np.int64)
    sr = np.empty(m, dtype=np.int64)
    sc = np.empty(m, dtype=np.int64)
    nb = np.empty(m, dtype=np.int64)
    n = 0
    for i in range(Hc):
        for j in range(Wc):
            cnt = 0
            fr = -1
            fc = -1
            for a in range(s):
                r = i * s + a
                if r >= H:
                    break
                for b in range(s):
                    c = j * s + b
                    if c >= W:
                        break
                    if valid[r, c]:
                        if cnt == 0:
                            fr = r
                            fc = c
                        cnt += 1
            if cnt > 0:
                cell[n] = i * Wc + j
                sr[n] = fr
                sc[n] = fc
                nb[n] = cnt
                n += 1
    return cell[:n].copy(), sr[:n].copy(), sc[:n].copy(), nb[:n].copy()


@njit(cache=True)
def candidate_pixels(cand_cells, valid, s):
    """The pixels with depth whose cell (``//s``) is in ``cand_cells``, flat indices increasing."""
    H, W = valid.shape
    out = np.empty(H * W, dtype=np.int64)
    n = 0
    for r in range(H):
        i = r // s
        for c in range(W):
            if valid[r, c] and cand_cells[i, c // s]:
                out[n] = r * W + c
                n += 1
    return out[:n].copy()


@njit(cache=True)
def nearest_sample_pixels(PP, i0, j0, full_flat, idx_flat, P, keep_s, tol2, Hc, Wc, offsets):
    """The full-resolution decision of the organised path (``obj_pix`` before the robot test):
    a pixel in a cell whose 4 samples are kept is kept within tol of the cell's first sample;
    otherwise the nearest of the 4 samples around it (else of the 12 around those, the first
    nearest in the numpy code's order) decides when within tol. ``offsets``, shape (16, 2):
    the 4 cell offsets, then the 12 of the ring."""
    n = PP.shape[0]
    obj = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        ci = i0[p]
        cj = j0[p]
        cf = ci * Wc + cj
        if full_flat[cf]:
            k = idx_flat[cf]
            e0 = PP[p, 0] - P[k, 0]
            e1 = PP[p, 1] - P[k, 1]
            e2 = PP[p, 2] - P[k, 2]
            if e0 * e0 + e1 * e1 + e2 * e2 <= tol2:
                obj[p] = True
                continue
        bd = np.inf
        bk = -1
        for o in range(offsets.shape[0]):
            if o == 4 and bd <= tol2:
                break
            di = offsets[o, 0]
            dj = offsets[o, 1]
            ii = min(max(ci + di, 0), Hc - 1)
            jj = min(max(cj + dj, 0), Wc - 1)
            k = idx_flat[ii * Wc + jj]
            if k < 0:
                continue
            e0 = PP[p, 0] - P[k, 0]
            e1 = PP[p, 1] - P[k, 1]
            e2 = PP[p, 2] - P[k, 2]
            d2 = e0 * e0 + e1 * e1 + e2 * e2
            if d2 < bd:
                bd = d2
                bk = k
        if bk >= 0 and bd <= tol2 and keep_s[bk]:
            obj[p] = True
    return obj


@njit(cache=True)
def group_pairs(ri, cj, dv, n, k, points, seeds):
    """:meth:`artimodel.vision.vector_field.Neighbours.query` after the KD-tree: the pairs
    (seed ``ri``, point ``cj``, distance ``dv``) grouped by seed (a stable counting sort, as the
    numpy code's stable radix argsort), each seed cut to the pairs within its k-th smallest
    distance, and the offsets ``points[cols] - seeds[rows]``. Returns (rows, cols, dist,
    counts, offsets)."""
    m = ri.shape[0]
    counts = np.zeros(n, dtype=np.int64)
    for p in range(m):
        counts[ri[p]] += 1
    start = np.empty(n + 1, dtype=np.int64)
    start[0] = 0
    for i in range(n):
        start[i + 1] = start[i] + counts[i]
    pos = start[:n].copy()
    rows = np.empty(m, dtype=np.int64)
    cols = np.empty(m, dtype=np.int64)
    dist = np.empty(m, dtype=np.float64)
    for p in range(m):
        i = ri[p]
        q = pos[i]
        rows[q] = i
        cols[q] = cj[p]
        dist[q] = dv[p]
        pos[i] = q + 1
    keep = np.ones(m, dtype=np.bool_)
    n_keep = m
    for i in range(n):
        c = counts[i]
        if c > k:
            kth = np.sort(dist[start[i] : start[i + 1]])[k - 1]
            for q in range(start[i], start[i + 1]):
                if not dist[q] <= kth:
                    keep[q] = False
                    n_keep -= 1
    if n_keep < m:
        r2 = np.empty(n_keep, dtype=np.int64)
        c2 = np.empty(n_keep, dtype=np.int64)
        d2 = np.empty(n_keep, dtype=np.float64)
        counts[:] = 0
        j = 0
        for q in range(m):
            if keep[q]:
                r2[j] = rows[q]
                c2[j] = cols[q]
                d2[j] = dist[q]
                counts[rows[q]] += 1
                j += 1
        rows, cols, dist = r2, c2, d2
    off = np.empty((rows.shape[0], 3))
    for q in range(rows.shape[0]):
        for a in range(3):
            off[q, a] = points[cols[q], a] - seeds[rows[q], a]
    return rows, cols, dist, counts, off


@njit(cache=True)
def interval_counts(rows_p, lo, hi, rows_full, n, T):
    """The accumulation of :func:`artimodel.vision.vector_field._interval_counts`: neighbour
    intervals [lo, hi] of bins (mod T, lo >= -T, hi < 2 T; empty when hi < lo) of each pair's
    point ``rows_p``, plus one on every bin for the pairs ``rows_full``; counts (n, T) float64
    (integers: exact in any order)."""
    diff = np.zeros((n, T + 1))
    base = np.zeros(n)
    for p in range(rows_p.shape[0]):
        lw = lo[p]
        hg = hi[p]
        if hg < lw:
            continue
        r = rows_p[p]
        wrap = False
        if lw < 0:
            lw += T
            wrap = True
        if hg >= T:
            hg -= T
            wrap = True
        diff[r, lw] += 1.0
        diff[r, hg + 1] -= 1.0
        if wrap:
            base[r] += 1.0
    for q in range(rows_full.shape[0]):
        base[rows_full[q]] += 1.0
    count = np.empty((n, T))
    for r in range(n):
        acc = 0.0
        for t in range(T):
            acc += diff[r, t]
            count[r, t] = acc + base[r]
    return count


@njit(cache=True)
def output_masks(valid, pix, obj_pix, tested, rob_pix, robot_img, s, n_valid):
    """``input_mask`` and ``robot_mask`` of the organised path over the valid pixels (row-major):
    the candidate pixels ``pix`` (flat, increasing, valid) carry ``obj_pix`` and, where
    ``tested``, their robot decision ``rob_pix``; every other pixel is not object and takes its
    cell's robot sample ``robot_img[r // s, c // s]``."""
    H, W = valid.shape
    inp = np.zeros(n_valid, dtype=np.bool_)
    rob = np.zeros(n_valid, dtype=np.bool_)
    j = 0
    q = 0
    m = pix.shape[0]
    for r in range(H):
        i = r // s
        for c in range(W):
            if not valid[r, c]:
                continue
            rb = robot_img[i, c // s]
            if q < m and pix[q] == r * W + c:
                inp[j] = obj_pix[q]
                if tested[q]:
                    rb = rob_pix[q]
                q += 1
            rob[j] = rb
            j += 1
    return inp, rob


@njit(cache=True)
def fragment_border(img, base, W2, frag):
    """The border samples of :func:`artimodel.vision.organised._join_fragments` (a grid
    neighbour missing or in another fragment), increasing indices."""
    n = base.shape[0]
    out = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        f = frag[i]
        for o in range(8):
            if o == 0:
                d = 1
            elif o == 1:
                d = W2 - 1
            elif o == 2:
                d = W2
            elif o == 3:
                d = W2 + 1
            elif o == 4:
                d = -1
            elif o == 5:
                d = -W2 + 1
            elif o == 6:
                d = -W2
            else:
                d = -W2 - 1
            b = img[base[i] + d]
            if b < 0 or frag[b] != f:
                out[m] = i
                m += 1
                break
    return out[:m].copy()
