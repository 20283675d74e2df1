"""Optional numba kernels of the organised path (:mod:`artimodel.vision.organised`).

Imports numba: imported lazily by :func:`artimodel.vision.organised.get_kernels` (None when
numba is missing or the environment variable ``ARTIMODEL_NO_NUMBA=1`` is set: the callers use
their numpy code), so that ``import artimodel`` does not import numba (~0.6 s). Every kernel returns
what the numpy code returns, bit for bit (tests/vision/test_vision_numba.py runs both on the
same inputs): the same floating-point operations in the same order, no ``fastmath``.

Compiled with ``cache=True``: the first call on a fresh machine compiles (about a second, see
the report of issue 3), later processes load the machine code from ``__pycache__``.

Besides the organised path: the PNG filters of :mod:`artimodel.io.depth_png`
(``png_unfilter16``), and for :mod:`artimodel.vision.vector_field` / ``skeleton`` the grouping
of the neighbour pairs, the cutting planes' interval counts (``split_pairs``,
``interval_counts_from_angles``: every step but numpy's vectorised ``arctan2``), the smoothed
count's circular minimum (``argmin_circular``) and the field clusters' components
(``components``, union-find). What numba cannot reproduce bit for bit stays numpy's: BLAS
products (their FMA order is the CPU kernel's), LAPACK eigen-solvers, KD-tree queries (their
pair order feeds ordered sums), numpy's SIMD transcendental functions and ``np.add.reduceat``
(neither sequential nor plain pairwise).

Exceptions, where a kernel gives numpy's values but not its bits and only decisions are taken
from them (each says so): the plane loop's signed distances and RANSAC's refit sets and inliers
(plain-order sums for BLAS's), and the 3 x 3 Jacobi eigen-solver for LAPACK's (the object
scale's radius statistic and plane fraction, the tensor smoothing). None changed an object
pixel or a skeleton node of the 360 cached frames.

No kernel calls numba's ``np.sort`` / ``np.argsort`` / ``np.partition`` / ``np.searchsorted``
(numba issue #10486, cached code colliding across cache files): :mod:`._numba_shared` has the
kernels' own (here and in :mod:`artimodel.vision._numba_robot`).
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
    "argmin_circular",
    "back_project",
    "candidate_points",
    "cells_width",
    "centred_distances",
    "components",
    "fragment_border",
    "grid_fragments",
    "group_pairs",
    "inlier_counts32",
    "inlier_indicator32",
    "interval_counts",
    "interval_counts_from_angles",
    "join_fragments",
    "knn_normals",
    "multiscale_step",
    "nearest_sample_pixels",
    "neighbour_scatter",
    "output_masks",
    "patch_width",
    "plane_compress",
    "plane_hypotheses",
    "plane_inlier_points",
    "plane_inliers",
    "plane_residuals",
    "plane_split",
    "plane_split_points",
    "plane_start",
    "png_unfilter16",
    "samples",
    "searchable_points",
    "smooth_tensor",
    "split_pairs",
    "tangent_split_pairs",
    "voxel_means",
    "weighted_rows",
]


@njit(cache=True)
def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def _union(parent, a, b):
    """Join the sets of a and b (the smaller root becomes the root)."""
    ra, rb = _find(parent, a), _find(parent, b)
    if ra != rb:
        if ra < rb:
            parent[rb] = ra
        else:
            parent[ra] = rb


@njit(cache=True)
def _root_labels(parent):
    """Union-find roots relabelled 0, 1, ... in the order of their first member: labels, shape
    (n,) int64, and the number of components."""
    n = parent.shape[0]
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
                _union(parent, i, b)
    return _root_labels(parent)


@njit(cache=True)
def back_project(rows, cols, z, fx, fy, cx, cy, T):
    """:func:`artimodel.vision.organised._back_project`: world points of pixels (rows, cols)
    with depth z, shape (n, 3) (the same operations in the same order)."""
    return _project(rows, cols, z, fx, fy, cx, cy, T)


@njit(cache=True)
def _project(rows, cols, z, fx, fy, cx, cy, T):
    """:func:`back_project` as simple loops that LLVM vectorises (the same operations)."""
    n = z.shape[0]
    x = np.empty(n)
    y = np.empty(n)
    for q in range(n):
        x[q] = (cols[q] - cx) * (z[q] / fx)
    for q in range(n):
        y[q] = (rows[q] - cy) * (z[q] / fy)
    P = np.empty((n, 3))
    t00, t01, t02, t03 = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    t10, t11, t12, t13 = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    t20, t21, t22, t23 = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    for q in range(n):
        xq = x[q]
        yq = y[q]
        zq = z[q]
        a = xq * t00
        a += yq * t01
        a += zq * t02
        a += t03
        b = xq * t10
        b += yq * t11
        b += zq * t12
        b += t13
        c = xq * t20
        c += yq * t21
        c += zq * t22
        c += t23
        P[q, 0] = a
        P[q, 1] = b
        P[q, 2] = c
    return P


@njit(cache=True)
def _project_weigh(sr, sc, z, nb, fx, fy, cx, cy, T, fv, vpf):
    """:func:`_project` of the samples and their weights (see :func:`samples`)."""
    n = z.shape[0]
    w = np.empty(n)
    for q in range(n):
        t = z[q] / fv
        w[q] = nb[q] * min(1.0, vpf * (t * t))
    return _project(sr, sc, z, fx, fy, cx, cy, T), w


@njit(cache=True)
def samples(valid, depth, s, Hc, Wc, fx, fy, cx, cy, T, fv, vpf):
    """The samples stage of :func:`artimodel.vision.organised.object_cloud_organised` in one
    call: per cell of s x s pixels (row-major) its first pixel with depth (raster order) and its
    number of pixels with depth, then what the numpy code derives from them with the same
    floating-point operations: the cells' rows and columns, the samples' depths and world
    points (:func:`back_project`), their weights ``nb min(1, vpf (z / fv)^2)``, the grid of
    sample indices (-1: none) and the grid of sample depths (0: none), both flat (Hc Wc,).
    (Simple loops over contiguous arrays, so that LLVM vectorises the divisions.)

    Returns
    -------
    cell, rc, cc, sr, sc, nb, z, P, w, idx_img, zc
    """
    H, W = valid.shape
    m = Hc * Wc
    cell = np.empty(m, dtype=np.int64)
    rc = np.empty(m, dtype=np.int64)
    cc = np.empty(m, dtype=np.int64)
    sr = np.empty(m, dtype=np.int64)
    sc = np.empty(m, dtype=np.int64)
    nb = np.empty(m, dtype=np.int64)
    z = np.empty(m)
    idx_img = np.full(m, -1, dtype=np.int64)
    zc = np.zeros(m)
    cnt = np.zeros(Wc, dtype=np.int64)
    fr = np.empty(Wc, dtype=np.int64)
    fc = np.empty(Wc, dtype=np.int64)
    vu = valid.view(np.uint8)  # (bytes: numba's bool loads of a row are much slower)
    n = 0
    for i in range(Hc):
        if s == 2 and 2 * i + 1 < H and 2 * Wc == W:
            # (the Kinect's stride: each cell's 4 pixels read at once and its first pixel
            # picked without branches, ~5x faster than the loops below; the same samples)
            va = vu[2 * i]
            vb = vu[2 * i + 1]
            for j in range(Wc):
                v0 = np.int64(va[2 * j])
                v1 = np.int64(va[2 * j + 1])
                v2 = np.int64(vb[2 * j])
                v3 = np.int64(vb[2 * j + 1])
                cnt[j] = v0 + v1 + v2 + v3
                p = 0 if v0 else (1 if v1 else (2 if v2 else 3))
                fr[j] = 2 * i + (p >> 1)
                fc[j] = 2 * j + (p & 1)
        else:
            _first_pixels(valid, s, i, Wc, cnt, fr, fc)
        for j in range(Wc):
            if cnt[j] > 0:
                k = i * Wc + j
                zi = depth[fr[j], fc[j]]
                cell[n] = k
                rc[n] = i
                cc[n] = j
                sr[n] = fr[j]
                sc[n] = fc[j]
                nb[n] = cnt[j]
                z[n] = zi
                idx_img[k] = n
                zc[k] = zi
                n += 1
    cell = cell[:n].copy()
    rc = rc[:n].copy()
    cc = cc[:n].copy()
    sr = sr[:n].copy()
    sc = sc[:n].copy()
    nb = nb[:n].copy()
    z = z[:n].copy()
    P, w = _project_weigh(sr, sc, z, nb, fx, fy, cx, cy, T, fv, vpf)
    return cell, rc, cc, sr, sc, nb, z, P, w, idx_img, zc


@njit(cache=True)
def _first_pixels(valid, s, i, Wc, cnt, fr, fc):
    """Per cell of the cell row ``i`` (s x s pixels) its number of pixels with depth
    (``cnt``) and its first one in raster order (``fr``, ``fc``; set where cnt > 0)."""
    H, W = valid.shape
    cnt[:] = 0
    for a in range(s):
        r = i * s + a
        if r >= H:
            break
        for j in range(Wc):
            c0 = j * s
            for b in range(s):
                c = c0 + b
                if c >= W:
                    break
                if valid[r, c]:
                    if cnt[j] == 0:
                        fr[j] = r
                        fc[j] = c
                    cnt[j] += 1


@njit(cache=True)
def candidate_points(cand_cells, valid, depth, s, fx, fy, cx, cy, T):
    """The pixels with depth whose cell (``//s``) is in ``cand_cells`` (flat indices
    increasing), their cells' rows and columns and their world points (:func:`back_project`).
    Returns (pix, i0, j0, PP)."""
    H, W = valid.shape
    Wc = cand_cells.shape[1]
    pix = np.empty(H * W, dtype=np.int64)
    pr = np.empty(H * W, dtype=np.int64)
    pc = np.empty(H * W, dtype=np.int64)
    i0 = np.empty(H * W, dtype=np.int64)
    j0 = np.empty(H * W, dtype=np.int64)
    z = np.empty(H * W)
    n = 0
    for r in range(H):
        i = r // s
        for j in range(Wc):
            if not cand_cells[i, j]:
                continue
            for c in range(j * s, min(j * s + s, W)):
                if valid[r, c]:
                    pix[n] = r * W + c
                    pr[n] = r
                    pc[n] = c
                    i0[n] = i  # (the cell: no division per pixel)
                    j0[n] = j
                    z[n] = depth[r, c]
                    n += 1
    pix = pix[:n].copy()
    pr = pr[:n].copy()
    pc = pc[:n].copy()
    i0 = i0[:n].copy()
    j0 = j0[:n].copy()
    z = z[:n].copy()
    return pix, i0, j0, _project(pr, pc, z, fx, fy, cx, cy, T)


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
    (seed ``ri``, point ``cj``, distance ``dv``) grouped by seed (stable: as the numpy code's
    stable radix argsort), each seed cut to the pairs within its k-th smallest distance, and
    the offsets ``points[cols] - seeds[rows]``. Returns (rows, cols, dist, counts, offsets).

    Only the seeds with more than k pairs have their distances gathered (for their k-th
    smallest, a quickselect in place); every kept pair is then written once, in input order
    per seed."""
    m = ri.shape[0]
    cnt = np.zeros(n, dtype=np.int64)
    for p in range(m):
        cnt[ri[p]] += 1
    # the over-k seeds' distances, grouped
    ostart = np.full(n, -1, dtype=np.int64)
    n_over = 0
    for i in range(n):
        if cnt[i] > k:
            ostart[i] = n_over
            n_over += cnt[i]
    kth = np.full(n, np.inf)
    if n_over > 0:
        buf = np.empty(n_over)
        fill = np.zeros(n, dtype=np.int64)
        for p in range(m):
            i = ri[p]
            if ostart[i] >= 0:
                buf[ostart[i] + fill[i]] = dv[p]
                fill[i] += 1
        for i in range(n):
            if ostart[i] >= 0:
                # (the k-th smallest value: a quickselect finds the value a sort would)
                kth[i] = _kth_in_place(buf, ostart[i], ostart[i] + cnt[i] - 1, ostart[i] + k - 1)
    counts = np.zeros(n, dtype=np.int64)
    n_keep = 0
    for p in range(m):
        i = ri[p]
        if cnt[i] <= k or dv[p] <= kth[i]:
            counts[i] += 1
            n_keep += 1
    pos = np.empty(n, dtype=np.int64)
    acc = 0
    for i in range(n):
        pos[i] = acc
        acc += counts[i]
    rows = np.empty(n_keep, dtype=np.int64)
    cols = np.empty(n_keep, dtype=np.int64)
    dist = np.empty(n_keep)
    off = np.empty((n_keep, 3))
    for p in range(m):
        i = ri[p]
        if cnt[i] <= k or dv[p] <= kth[i]:
            q = pos[i]
            pos[i] = q + 1
            j = cj[p]
            rows[q] = i
            cols[q] = j
            dist[q] = dv[p]
            off[q, 0] = points[j, 0] - seeds[i, 0]
            off[q, 1] = points[j, 1] - seeds[i, 1]
            off[q, 2] = points[j, 2] - seeds[i, 2]
    return rows, cols, dist, counts, off


@njit(cache=True)
def _kth_in_place(b, lo, hi, k):
    """The value at index k (lo <= k <= hi) of ``b[lo:hi + 1]`` sorted: a quickselect that
    reorders that slice in place."""
    while lo < hi:
        pivot = b[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while b[i] < pivot:
                i += 1
            while b[j] > pivot:
                j -= 1
            if i <= j:
                b[i], b[j] = b[j], b[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return b[k]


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
    Wc = robot_img.shape[1]
    inp = np.zeros(n_valid, dtype=np.bool_)
    rob = np.empty(n_valid, dtype=np.bool_)
    j = 0
    q = 0
    m = pix.shape[0]
    nxt = pix[0] if m > 0 else -1
    for r in range(H):
        i = r // s
        for jc in range(Wc):
            rb = robot_img[i, jc]
            for c in range(jc * s, min(jc * s + s, W)):
                if not valid[r, c]:
                    continue
                if r * W + c == nxt:
                    inp[j] = obj_pix[q]
                    rob[j] = rob_pix[q] if tested[q] else rb
                    q += 1
                    nxt = pix[q] if q < m else -1
                else:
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


@njit(cache=True)
def png_unfilter16(raw, H, W):
    """Pixels of a non-interlaced 16-bit greyscale PNG from its inflated image data ``raw``
    (uint8, ``H (1 + 2 W)`` bytes: per row a filter byte, then the big-endian samples): the
    PNG filters (none, sub, up, average, Paeth; 2 bytes per pixel) undone row by row, in place
    in a copy of ``raw``. Returns (pixels, ok): uint16 (H, W), and False on a filter byte
    above 4 (a damaged file)."""
    stride = 1 + 2 * W
    n = 2 * W
    buf = raw.copy()
    out = np.empty((H, W), dtype=np.uint16)
    zero = np.zeros(stride, dtype=np.uint8)
    for y in range(H):
        cur = buf[y * stride + 1 : (y + 1) * stride]
        prev = buf[(y - 1) * stride + 1 : y * stride] if y > 0 else zero[1:]
        f = buf[y * stride]
        if f == 1:
            for x in range(2, n):
                cur[x] = cur[x] + cur[x - 2]
        elif f == 2:
            for x in range(n):
                cur[x] = cur[x] + prev[x]
        elif f == 3:
            for x in range(min(2, n)):
                cur[x] = cur[x] + (prev[x] >> 1)
            for x in range(2, n):
                cur[x] = cur[x] + ((np.int32(cur[x - 2]) + np.int32(prev[x])) >> 1)
        elif f == 4:
            for x in range(min(2, n)):
                cur[x] = cur[x] + prev[x]  # a = c = 0: the predictor is b
            for x in range(2, n):
                a = np.int32(cur[x - 2])
                b = np.int32(prev[x])
                c = np.int32(prev[x - 2])
                pa = abs(b - c)
                pb = abs(a - c)
                pc = abs(a + b - c - c)
                if pa <= pb and pa <= pc:
                    pr = a
                elif pb <= pc:
                    pr = b
                else:
                    pr = c
                cur[x] = cur[x] + pr
        elif f != 0:
            return out, False
        for x in range(W):
            out[y, x] = (np.uint16(cur[2 * x]) << 8) | cur[2 * x + 1]
    return out, True


@njit(cache=True)
def join_fragments(pts, frag, n_frag, tol2, window):
    """The joins of :func:`artimodel.vision.organised._join_fragments`: the fragments ``frag``
    of border samples ``pts`` (m, 3) closer than tol (squared: ``tol2``, the test of scipy's
    ``cKDTree.query_pairs``: ``(dx^2 + dy^2) + dz^2 <= r^2``), found by a sweep along x within
    ``window`` (tol and a little: every such pair is inside), merged by union-find; returns the
    component of every fragment labelled in the order of its first fragment (as scipy's
    ``connected_components``)."""
    m = pts.shape[0]
    order = _argsort_stable(pts[:, 0].copy())
    xs = np.empty(m)
    for a in range(m):
        xs[a] = pts[order[a], 0]
    parent = np.arange(n_frag)
    for a in range(m):
        i = order[a]
        fi = frag[i]
        for b in range(a + 1, m):
            if xs[b] - xs[a] > window:
                break
            j = order[b]
            fj = frag[j]
            if fi == fj:
                continue
            d0 = pts[i, 0] - pts[j, 0]
            d1 = pts[i, 1] - pts[j, 1]
            d2 = pts[i, 2] - pts[j, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 <= tol2:
                _union(parent, fi, fj)
    return _root_labels(parent)[0]


@njit(cache=True)
def components(n, a, b):
    """Connected components of the undirected graph on n nodes with edges (a[e], b[e]), labelled
    in the order of their first node (as scipy's ``connected_components``), shape (n,) int64."""
    parent = np.arange(n)
    for e in range(a.shape[0]):
        _union(parent, a[e], b[e])
    return _root_labels(parent)[0]


@njit(cache=True)
def plane_start(robot_s, P, w, rc, cc):
    """The start of the plane loop of the organised path: the samples not on the robot
    (``cur``), their points, weights and whether they lie on the even sub-grid (rows and
    columns even). Returns (cur, V, Wt, sub)."""
    n = robot_s.shape[0]
    m = 0
    for i in range(n):
        if not robot_s[i]:
            m += 1
    cur = np.empty(m, dtype=np.int64)
    V = np.empty((m, 3))
    Wt = np.empty(m)
    sub = np.empty(m, dtype=np.bool_)
    j = 0
    for i in range(n):
        if not robot_s[i]:
            cur[j] = i
            V[j, 0] = P[i, 0]
            V[j, 1] = P[i, 1]
            V[j, 2] = P[i, 2]
            Wt[j] = w[i]
            sub[j] = ((rc[i] | cc[i]) & 1) == 0
            j += 1
    return cur, V, Wt, sub


@njit(cache=True)
def plane_split(signed, dist, max_on):
    """The points of a plane: ``on = |signed| <= dist`` and the indices of ``on``, every
    ``ceil(count / max_on)``-th when there are more than ``max_on`` (numpy's
    ``flatnonzero(on)[::step]``). Returns (on, on_idx)."""
    n = signed.shape[0]
    on = np.empty(n, dtype=np.bool_)
    cnt = 0
    for i in range(n):
        b = abs(signed[i]) <= dist
        on[i] = b
        if b:
            cnt += 1
    step = 1
    if cnt > max_on:
        step = -(-cnt // max_on)
    out = np.empty(-(-cnt // step), dtype=np.int64)
    q = 0
    k = 0
    for i in range(n):
        if on[i]:
            if q % step == 0:
                out[k] = i
                k += 1
            q += 1
    return on, out


@njit(cache=True)
def plane_compress(on, cur, Wt, V, searchable, sub):
    """The plane loop's arrays without the points ``on`` a removed plane. Returns (cur, Wt, V,
    searchable, sub)."""
    n = on.shape[0]
    m = 0
    for i in range(n):
        if not on[i]:
            m += 1
    c2 = np.empty(m, dtype=np.int64)
    w2 = np.empty(m)
    v2 = np.empty((m, 3))
    s2 = np.empty(m, dtype=np.bool_)
    u2 = np.empty(m, dtype=np.bool_)
    j = 0
    for i in range(n):
        if not on[i]:
            c2[j] = cur[i]
            w2[j] = Wt[i]
            v2[j, 0] = V[i, 0]
            v2[j, 1] = V[i, 1]
            v2[j, 2] = V[i, 2]
            s2[j] = searchable[i]
            u2[j] = sub[i]
            j += 1
    return c2, w2, v2, s2, u2


@njit(cache=True)
def argmin_circular(count, w, step):
    """:func:`artimodel.vision.vector_field._argmin_circular` with smoothing: each row of
    ``count`` (n, T) smoothed circularly by the weights ``w`` (2 b + 1, centred), its first
    minimum refined by a parabola; angles ``(j + 0.5 + delta) step`` (the same operations)."""
    n, T = count.shape
    m = w.shape[0]
    sb = (m - 1) // 2
    out = np.empty(n)
    f = np.empty(T)
    for r in range(n):
        for t in range(T):
            acc = 0.0
            for i in range(m):
                # pad[t + i] of the numpy code: count[(t + i - sb - 1) mod T]
                k = t + i - sb - 1
                if k < 0:
                    k += T
                elif k >= T:
                    k -= T
                acc += w[i] * count[r, k]
            f[t] = acc
        j = 0
        for t in range(1, T):
            if f[t] < f[j]:
                j = t
        fm = f[j - 1] if j > 0 else f[T - 1]
        f0 = f[j]
        fp = f[j + 1] if j + 1 < T else f[0]
        den = fm - 2 * f0 + fp
        delta = 0.5 * (fm - fp) / den if den > 1e-12 else 0.0
        delta = min(max(delta, -0.5), 0.5)
        out[r] = (j + 0.5 + delta) * step
    return out


@njit(cache=True)
def split_pairs(a, b, rows, dc2):
    """The first lines of :func:`artimodel.vision.vector_field._interval_counts`: pairs with
    ``a^2 + b^2 <= dc2`` (within d_c of every plane) and the others' ``a``, ``b``, rows and
    ``sqrt(a^2 + b^2 - dc2)``. Returns (a_p, b_p, rows_p, s_p, rows_full)."""
    m = a.shape[0]
    rho2 = np.empty(m)
    n_full = 0
    for p in range(m):
        r2 = a[p] * a[p] + b[p] * b[p]
        rho2[p] = r2
        if r2 <= dc2:
            n_full += 1
    k = m - n_full
    a_p = np.empty(k)
    b_p = np.empty(k)
    rows_p = np.empty(k, dtype=np.int64)
    s_p = np.empty(k)
    rows_full = np.empty(n_full, dtype=np.int64)
    i = 0
    j = 0
    for p in range(m):
        if rho2[p] <= dc2:
            rows_full[j] = rows[p]
            j += 1
        else:
            a_p[i] = a[p]
            b_p[i] = b[p]
            rows_p[i] = rows[p]
            s_p[i] = np.sqrt(rho2[p] - dc2)
            i += 1
    return a_p, b_p, rows_p, s_p, rows_full


@njit(cache=True)
def interval_counts_from_angles(centre, half, rows_p, rows_full, n, T, step):
    """:func:`interval_counts` from each pair's interval centre (``arctan2(b, a)``) and
    half-width: the centre moved by pi / 2 into [0, pi) and the bins ``lo = ceil((centre -
    half) / step - 0.5)``, ``hi = floor((centre + half) / step - 0.5)`` as the numpy code
    computes them."""
    m = centre.shape[0]
    lo = np.empty(m, dtype=np.int64)
    hi = np.empty(m, dtype=np.int64)
    pi = np.pi
    hp = np.pi / 2
    for p in range(m):
        c = centre[p] + hp
        c = c - pi * (1.0 if c >= pi else 0.0)
        c = c + pi * (1.0 if c < 0.0 else 0.0)
        lo[p] = np.int64(np.ceil((c - half[p]) / step - 0.5))
        hi[p] = np.int64(np.floor((c + half[p]) / step - 0.5))
    return interval_counts(rows_p, lo, hi, rows_full, n, T)


@njit(cache=True)
def patch_width(uv, lo_u, lo_v, cell, reach):
    """The grid part of :func:`artimodel.vision.segmentation._patch_extent`: the in-plane
    coordinates ``uv`` (2, n) on cells of ``cell`` from their minimum (``lo_u``, ``lo_v``:
    numpy's ``uv.min(axis=1)``, exact and vectorised), the occupied cells linked
    8-connected across gaps of ``reach - 1`` empty cells (the labels of ``scipy.ndimage.label``
    on the occupied grid dilated by ``_dilate_square``: components numbered by their first
    cell in raster order, the largest by occupied cells, the first of equals), that patch's
    cells' centroids (sums over the points in input order, as ``np.bincount``) and their width
    (:func:`artimodel.vision.segmentation._cells_width`). Returns the width [m], 0.0 when the
    patch has fewer than 3 cells."""
    n = uv.shape[1]
    u = uv[0]
    v = uv[1]
    i0 = np.empty(n, dtype=np.int64)
    i1 = np.empty(n, dtype=np.int64)
    for i in range(n):  # (simple loops: LLVM vectorises the divisions)
        i0[i] = np.int64((u[i] - lo_u) / cell)
    for i in range(n):
        i1[i] = np.int64((v[i] - lo_v) / cell)
    H = i0.max() + 1
    W = i1.max() + 1
    occ = np.zeros(H * W, dtype=np.bool_)
    cnt = np.zeros(H * W, dtype=np.int64)
    su = np.zeros(H * W)
    sv = np.zeros(H * W)
    for i in range(n):
        f = i0[i] * W + i1[i]
        occ[f] = True
        cnt[f] += 1
        su[f] += u[i]
        sv[f] += v[i]
    # the dilation of _dilate_square(occ, reach): occ at (r, c) grows (r - a, c - b) for a, b
    # in [-(lo + reach - 1), -lo], lo = -(reach // 2)
    lo = -(reach // 2)
    if reach <= 1:
        grown = occ
    else:
        grown = np.zeros(H * W, dtype=np.bool_)
        for r in range(H):
            for c in range(W):
                if not occ[r * W + c]:
                    continue
                for rr in range(max(r + lo, 0), min(r + lo + reach, H)):
                    for cc in range(max(c + lo, 0), min(c + lo + reach, W)):
                        grown[rr * W + cc] = True
    # 8-connected components of grown by union-find in raster order (a root is its
    # component's first cell)
    parent = np.arange(H * W)
    for r in range(H):
        for c in range(W):
            p = r * W + c
            if not grown[p]:
                continue
            if c > 0 and grown[p - 1]:
                _union(parent, p, p - 1)
            if r > 0:
                q = p - W
                if c > 0 and grown[q - 1]:
                    _union(parent, p, q - 1)
                if grown[q]:
                    _union(parent, p, q)
                if c + 1 < W and grown[q + 1]:
                    _union(parent, p, q + 1)
    size = np.zeros(H * W, dtype=np.int64)
    for p in range(H * W):
        if occ[p]:
            size[_find(parent, p)] += 1
    best = -1
    for p in range(H * W):  # roots in raster order: the first of equal sizes
        if grown[p] and parent[p] == p and (best < 0 or size[p] > size[best]):
            best = p
    m = size[best] if best >= 0 else 0
    if m < 3:
        return 0.0
    cu = np.empty(m)
    cv = np.empty(m)
    k = 0
    for p in range(H * W):
        if occ[p] and _find(parent, p) == best:
            cu[k] = su[p] / cnt[p]
            cv[k] = sv[p] / cnt[p]
            k += 1
    return cells_width(cu, cv, cell)


@njit(cache=True)
def cells_width(cu, cv, cell):
    """:func:`artimodel.vision.segmentation._cells_width` (the same operations)."""
    m = cu.shape[0]
    mu = 0.0
    mv = 0.0
    for k in range(m):
        mu += cu[k]
    for k in range(m):
        mv += cv[k]
    mu /= m
    mv /= m
    a = 0.0
    b = 0.0
    c = 0.0
    for k in range(m):
        x = cu[k] - mu
        y = cv[k] - mv
        a += x * x
        b += x * y
        c += y * y
    th = 0.5 * np.arctan2(2.0 * b, a - c)
    e0 = np.cos(th)
    e1 = np.sin(th)
    lo = np.inf
    hi = -np.inf
    for k in range(m):
        t = (cu[k] - mu) * e0 + (cv[k] - mv) * e1
        lo = min(lo, t)
        hi = max(hi, t)
    return hi - lo + cell


@njit(cache=True)
def plane_residuals(V, n0, n1, n2, off):
    """Signed distances ``V @ (n0, n1, n2) + off`` of the points V (n, 3), shape (n,).

    The products in plain order (``(v0 n0 + v1 n1) + v2 n2``), not BLAS's: the values may
    differ from numpy's ``V @ normal`` in the last bit, so only decisions against a distance
    threshold (never the values) are taken from them (a point would have to lie within an ulp
    of the threshold to be decided otherwise)."""
    n = V.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = V[i, 0] * n0 + V[i, 1] * n1 + V[i, 2] * n2 + off
    return out


@njit(cache=True)
def plane_split_points(V, n0, n1, n2, off, dist, max_on):
    """The plane's points in one pass: the signed distances (:func:`plane_residuals`), ``on =
    |signed| <= dist``, the indices of ``on`` (every ``ceil(count / max_on)``-th when there
    are more than ``max_on``, as :func:`plane_split`) and their points. Returns (signed, on,
    on_idx, on_points)."""
    signed = plane_residuals(V, n0, n1, n2, off)
    on, idx = plane_split(signed, dist, max_on)
    pts = np.empty((idx.shape[0], 3))
    for k in range(idx.shape[0]):
        i = idx[k]
        pts[k, 0] = V[i, 0]
        pts[k, 1] = V[i, 1]
        pts[k, 2] = V[i, 2]
    return signed, on, idx, pts


@njit(cache=True)
def plane_inlier_points(points, step, n0, n1, n2, off, dist, max_fit):
    """RANSAC's refit set: the points of ``points[::step]`` within ``dist`` of the plane
    (decided on :func:`plane_residuals`), every ``ceil(count / max_fit)``-th when there are more
    than ``max_fit``, shape (m, 3) (C-contiguous, for the plane fit)."""
    n = points.shape[0]
    m = -(-n // step)
    on = np.empty(m, dtype=np.bool_)
    cnt = 0
    for k in range(m):
        i = k * step
        b = abs(points[i, 0] * n0 + points[i, 1] * n1 + points[i, 2] * n2 + off) <= dist
        on[k] = b
        if b:
            cnt += 1
    st = 1
    if cnt > max_fit:
        st = -(-cnt // max_fit)
    out = np.empty((-(-cnt // st), 3))
    q = 0
    j = 0
    for k in range(m):
        if on[k]:
            if q % st == 0:
                i = k * step
                out[j, 0] = points[i, 0]
                out[j, 1] = points[i, 1]
                out[j, 2] = points[i, 2]
                j += 1
            q += 1
    return out


@njit(cache=True)
def plane_inliers(points, n0, n1, n2, off, dist):
    """``|points @ normal + off| <= dist`` (decided on :func:`plane_residuals`), shape (n,)."""
    n = points.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        out[i] = abs(points[i, 0] * n0 + points[i, 1] * n1 + points[i, 2] * n2 + off) <= dist
    return out


@njit(cache=True)
def searchable_points(searchable, V, Wt):
    """The plane loop's RANSAC input: the indices of ``searchable``, their points and weights
    (copies). Returns (idx, points, weights)."""
    n = searchable.shape[0]
    m = 0
    for i in range(n):
        if searchable[i]:
            m += 1
    idx = np.empty(m, dtype=np.int64)
    P = np.empty((m, 3))
    w = np.empty(m)
    j = 0
    for i in range(n):
        if searchable[i]:
            idx[j] = i
            P[j, 0] = V[i, 0]
            P[j, 1] = V[i, 1]
            P[j, 2] = V[i, 2]
            w[j] = Wt[i]
            j += 1
    return idx, P, w


# --- the object scale (vector_field.estimate_scale) ------------------------------------------
# LAPACK's 3 x 3 eigen-solvers cost ~3 us a matrix through numpy; these kernels use a cyclic
# Jacobi iteration instead (the same eigenvalues and vectors to ~1e-15 relative, not the same
# bits: the decisions taken from them, a normal within 20 degrees of an axis, a ball's second
# principal variance, are thresholds and medians).


@njit(cache=True)
def knn_normals(points, k):
    """PCA normals of ``points`` (n, 3) from their k nearest points (themselves included), by
    brute force (the set ``cKDTree(points).query(points, k)`` returns): the eigenvector of the
    smallest eigenvalue of the neighbours' scatter about their mean, shape (n, 3), sign
    arbitrary (:func:`artimodel.vision.vector_field.estimate_normals`' values, not its bits)."""
    n = points.shape[0]
    k = min(k, n)
    out = np.empty((n, 3))
    best_d = np.empty(k)
    best_j = np.empty(k, dtype=np.int64)
    A = np.empty((3, 3))
    V = np.empty((3, 3))
    lam = np.empty(3)
    vec = np.empty((3, 3))
    # a sweep along the coordinate of largest range: from each point outwards in that order
    # until the gap along it alone exceeds the k-th distance so far
    ax = _widest_axis(points, np.arange(n), n)
    b1 = (ax + 1) % 3
    b2 = (ax + 2) % 3
    order = _argsort_stable(points[:, ax].copy())
    xs = points[order, ax].copy()
    for pos in range(n):
        i = order[pos]
        x, y, z = points[i, ax], points[i, b1], points[i, b2]
        m = 0  # the k nearest so far, ascending (insertion into a short sorted list)
        lo = pos - 1
        hi = pos
        while lo >= 0 or hi < n:
            # the side whose next point is closer in x
            if hi < n and (lo < 0 or xs[hi] - x <= x - xs[lo]):
                qq = hi
                hi += 1
            else:
                qq = lo
                lo -= 1
            dx = xs[qq] - x
            if m == k and dx * dx > best_d[k - 1]:
                break
            j = order[qq]
            dy = points[j, b1] - y
            dz = points[j, b2] - z
            dd = dx * dx + dy * dy + dz * dz
            if m == k and dd >= best_d[k - 1]:
                continue
            m = _keep_nearest(best_d, best_j, m, k, dd, j)
        _mx, _my, _mz, a00, a01, a02, a11, a12, a22 = _scatter3(points, best_j, m)
        _eig_sym3(a00, a01, a02, a11, a12, a22, 1.0, A, V, lam, vec)
        out[i, 0], out[i, 1], out[i, 2] = vec[0, 0], vec[1, 0], vec[2, 0]
    return out


@njit(cache=True)
def multiscale_step(sub, near_d, near_i, rho, k):
    """One rho of :func:`artimodel.vision.vector_field._multiscale_radius`: each seed's ball is
    the prefix of its sorted nearest points closer than ``rho``; returns the fraction of seeds
    whose ball holds ``k`` or more, the number of seeds with at least 6, and the median over
    those of sqrt(3 lambda_2) (lambda_2: the ball's second principal variance; 0.0 when none)."""
    S = near_d.shape[0]
    K = near_d.shape[1]
    vals = np.empty(S)
    n_ok = 0
    n_sat = 0
    A = np.empty((3, 3))
    V = np.empty((3, 3))
    lam = np.empty(3)
    vec = np.empty((3, 3))
    for i in range(S):
        c = 0
        while c < K and near_d[i, c] < rho:
            c += 1
        if c >= k:
            n_sat += 1
        if c < 6:
            continue
        _mx, _my, _mz, a00, a01, a02, a11, a12, a22 = _scatter3(sub, near_i[i], c)
        _eig_sym3(a00, a01, a02, a11, a12, a22, c, A, V, lam, vec)
        vals[n_ok] = np.sqrt(3.0 * max(lam[1], 0.0))
        n_ok += 1
    med = 0.0
    if n_ok > 0:
        xs = _sorted_copy(vals[:n_ok])
        m = n_ok // 2
        med = xs[m] if n_ok % 2 else (xs[m - 1] + xs[m]) / 2.0
    return n_sat / S, n_ok, med


@njit(cache=True)
def neighbour_scatter(counts, dist, offsets, k):
    """The scatter matrices of :meth:`artimodel.vision.vector_field.Neighbours.normals` from the
    ball pairs (grouped by seed: ``counts``, ``dist``, ``offsets`` of a :class:`Neighbours`,
    which holds each seed's nearest points within the radius, so the KD-tree query's k nearest
    are among them): each seed's k nearest pairs' offsets about their mean, sum of outer
    products, shape (n_seeds, 3, 3) (the eigenvectors stay LAPACK's: their signs are its
    convention, and the cutting planes' count breaks ties by the basis they span)."""
    n = counts.shape[0]
    out = np.zeros((n, 3, 3))
    best_d = np.empty(max(k, 1))
    best_j = np.empty(max(k, 1), dtype=np.int64)
    start = 0
    for i in range(n):
        m = 0
        for p in range(start, start + counts[i]):
            dd = dist[p]
            if m == k and dd >= best_d[k - 1]:
                continue
            m = _keep_nearest(best_d, best_j, m, k, dd, p)
        start += counts[i]
        _mx, _my, _mz, a00, a01, a02, a11, a12, a22 = _scatter3(offsets, best_j, m)
        out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = a00, a01, a02
        out[i, 1, 0], out[i, 1, 1], out[i, 1, 2] = a01, a11, a12
        out[i, 2, 0], out[i, 2, 1], out[i, 2, 2] = a02, a12, a22
    return out


@njit(cache=True)
def smooth_tensor(counts, cols, dist, directions, sigma, radius):
    """The tensor smoothing (eq. 2) of :func:`artimodel.vision.vector_field.smooth_field` on
    ball pairs grouped by seed: M_i = sum_j w_j v_j v_j^T / sum_j w_j, w_j = exp(-d^2 / (2
    sigma^2)) for d <= radius; returns M's principal eigenvector (n, 3) and the coherence
    clip(lambda_1 - lambda_2, 0, 1) (n,) (3 x 3 Jacobi: LAPACK's values, not its bits)."""
    n = counts.shape[0]
    out = np.empty((n, 3))
    coh = np.empty(n)
    A = np.empty((3, 3))
    V = np.empty((3, 3))
    lam = np.empty(3)
    vec = np.empty((3, 3))
    start = 0
    for i in range(n):
        ws = 0.0
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for p in range(start, start + counts[i]):
            d = dist[p]
            if d > radius:
                continue
            x = d / sigma
            w = np.exp(-0.5 * (x * x))
            j = cols[p]
            v0, v1, v2 = directions[j, 0], directions[j, 1], directions[j, 2]
            ws += w
            a00 += w * v0 * v0
            a01 += w * v0 * v1
            a02 += w * v0 * v2
            a11 += w * v1 * v1
            a12 += w * v1 * v2
            a22 += w * v2 * v2
        start += counts[i]
        ws = max(ws, 1e-12)
        _eig_sym3(a00, a01, a02, a11, a12, a22, ws, A, V, lam, vec)
        out[i, 0], out[i, 1], out[i, 2] = vec[0, 2], vec[1, 2], vec[2, 2]
        coh[i] = min(max(lam[2] - lam[1], 0.0), 1.0)
    return out, coh


@njit(cache=True)
def tangent_split_pairs(D, rows, t1, t2, dc2):
    """:func:`split_pairs` of the pairs' tangent coordinates ``a = D . t1[rows]``, ``b = D .
    t2[rows]`` (numpy's ``einsum("ij,ij->i", D, take(t1, rows))``, whose sum is ``(x0 y0 + x2
    y2) + x1 y1`` on this numpy: the same bits), without the gathered bases. Returns (a_p,
    b_p, rows_p, s_p, rows_full)."""
    m = D.shape[0]
    a = np.empty(m)
    b = np.empty(m)
    for p in range(m):
        r = rows[p]
        # (einsum's order on this numpy: (x0 y0 + x2 y2) + x1 y1)
        a[p] = (D[p, 0] * t1[r, 0] + D[p, 2] * t1[r, 2]) + D[p, 1] * t1[r, 1]
        b[p] = (D[p, 0] * t2[r, 0] + D[p, 2] * t2[r, 2]) + D[p, 1] * t2[r, 1]
    return split_pairs(a, b, rows, dc2)


@njit(cache=True)
def plane_hypotheses(tri):
    """RANSAC's plane hypotheses of :func:`artimodel.vision.segmentation.ransac_plane` from the
    point triples ``tri`` (m, 3, 3): the unit normals of ``cross(p1 - p0, p2 - p0)`` (numpy's
    ``np.cross`` and ``np.linalg.norm`` operations, in their order) of the triples whose cross
    product is longer than 1e-12, and their offsets ``-n . p0`` (``einsum``'s sum on this
    numpy: ``(x0 y0 + x2 y2) + x1 y1``). Returns (normals (h, 3), offsets (h,))."""
    m = tri.shape[0]
    cr = np.empty((m, 3))
    ln = np.empty(m)
    h = 0
    for t in range(m):
        a0 = tri[t, 1, 0] - tri[t, 0, 0]
        a1 = tri[t, 1, 1] - tri[t, 0, 1]
        a2 = tri[t, 1, 2] - tri[t, 0, 2]
        b0 = tri[t, 2, 0] - tri[t, 0, 0]
        b1 = tri[t, 2, 1] - tri[t, 0, 1]
        b2 = tri[t, 2, 2] - tri[t, 0, 2]
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        cr[t, 0] = c0
        cr[t, 1] = c1
        cr[t, 2] = c2
        ln[t] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        if ln[t] > 1e-12:
            h += 1
    nrm = np.empty((h, 3))
    d = np.empty(h)
    j = 0
    for t in range(m):
        if ln[t] > 1e-12:
            n0 = cr[t, 0] / ln[t]
            n1 = cr[t, 1] / ln[t]
            n2 = cr[t, 2] / ln[t]
            nrm[j, 0] = n0
            nrm[j, 1] = n1
            nrm[j, 2] = n2
            d[j] = -((n0 * tri[t, 0, 0] + n2 * tri[t, 0, 2]) + n1 * tri[t, 0, 1])
            j += 1
    return nrm, d


@njit(cache=True)
def voxel_means(q, points, h, max_points, dense_per_point):
    """One voxel size of :func:`artimodel.vision.vector_field.working_cloud`: the voxel keys
    ``floor(q / h)`` (q: the points in the grid's frame) from their minimum, ranked by a prefix
    count over the dense key range, and when at most ``max_points`` voxels are occupied, the
    voxels' centroids of ``points`` (sums in point order, as ``np.bincount``; voxels in key
    order). Returns (status, n_voxels, centroids): status 0 done, 1 too many voxels, 2 the key
    range is not dense (``n_keys > dense_per_point n + 4096``: the caller uses np.unique)."""
    n = q.shape[0]
    k = np.empty((n, 3), dtype=np.int64)
    for a in range(3):
        for i in range(n):
            k[i, a] = np.int64(np.floor(q[i, a] / h))
    lo = np.empty(3, dtype=np.int64)
    dims = np.empty(3, dtype=np.int64)
    for a in range(3):
        mn = k[0, a]
        mx = k[0, a]
        for i in range(1, n):
            v = k[i, a]
            if v < mn:
                mn = v
            if v > mx:
                mx = v
        lo[a] = mn
        dims[a] = mx - mn + 1
    n_keys = dims[0] * dims[1] * dims[2]
    empty = np.zeros((0, 3))
    if n_keys > dense_per_point * n + 4096:
        return 2, 0, empty
    key = np.empty(n, dtype=np.int64)
    occ = np.zeros(n_keys, dtype=np.bool_)
    for i in range(n):
        kk = ((k[i, 0] - lo[0]) * dims[1] + (k[i, 1] - lo[1])) * dims[2] + (k[i, 2] - lo[2])
        key[i] = kk
        occ[kk] = True
    rank = np.empty(n_keys, dtype=np.int64)
    r = -1
    for j in range(n_keys):
        if occ[j]:
            r += 1
        rank[j] = r
    m = r + 1
    if m > max_points:
        return 1, m, empty
    cnt = np.zeros(m, dtype=np.int64)
    s = np.zeros((m, 3))
    for a in range(3):
        for i in range(n):
            s[rank[key[i]], a] += points[i, a]
    for i in range(n):
        cnt[rank[key[i]]] += 1
    for v in range(m):
        for a in range(3):
            s[v, a] = s[v, a] / cnt[v]
    return 0, m, s


@njit(cache=True)
def weighted_rows(points, cw, u, total):
    """RANSAC's draws by weight: the rows ``points[min(searchsorted(cw, u * total), n - 1)]``
    for the uniform draws ``u`` (flat), shape (len(u), 3) (numpy's operations)."""
    n = points.shape[0]
    m = u.shape[0]
    out = np.empty((m, 3))
    for t in range(m):
        i = min(_search_left(cw, u[t] * total), n - 1)
        out[t, 0] = points[i, 0]
        out[t, 1] = points[i, 1]
        out[t, 2] = points[i, 2]
    return out


@njit(cache=True)
def centred_distances(aa, bb, G):
    """``sqrt(maximum(aa[:, None] + bb[None, :] - 2 G, 0))`` in one pass (the operations of
    :func:`artimodel.vision.vector_field._nearest_sorted`, in its order: the same bits), shape
    G.shape."""
    S, n = G.shape
    d = np.empty((S, n))
    for i in range(S):
        a = aa[i]
        for j in range(n):
            t = a + bb[j]
            t -= 2.0 * G[i, j]
            d[i, j] = np.sqrt(t if t > 0.0 else 0.0)
    return d


@njit(cache=True)
def inlier_indicator32(res, d, thr):
    """RANSAC's weighted scoring after its float32 product ``res = sub @ nrm.T`` (BLAS, kept):
    ``|res + d| <= thr`` in float32 (numpy's operations: the same decisions bit for bit) as a
    float32 0 / 1 matrix, the operand numpy's ``weights @ inliers`` converts the boolean to."""
    m, h = res.shape
    out = np.empty((m, h), dtype=np.float32)
    for i in range(m):
        for j in range(h):
            out[i, j] = np.float32(1.0) if abs(res[i, j] + d[j]) <= thr else np.float32(0.0)
    return out


@njit(cache=True)
def inlier_counts32(res, d, thr):
    """:func:`inlier_indicator32` summed per hypothesis (column): the inlier counts, int64
    (``np.count_nonzero(inliers, axis=0)``)."""
    m, h = res.shape
    out = np.zeros(h, dtype=np.int64)
    for i in range(m):
        for j in range(h):
            if abs(res[i, j] + d[j]) <= thr:
                out[j] += 1
    return out
