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
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "argmin_circular",
    "back_project",
    "candidate_points",
    "components",
    "fragment_border",
    "grid_fragments",
    "interval_counts",
    "interval_counts_from_angles",
    "split_pairs",
    "join_fragments",
    "group_pairs",
    "nearest_sample_pixels",
    "output_masks",
    "plane_compress",
    "plane_split",
    "plane_start",
    "png_unfilter16",
    "samples",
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
    n = 0
    for i in range(Hc):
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
def candidate_points(cand_cells, valid, depth, s, fx, fy, cx, cy, T):
    """The pixels with depth whose cell (``//s``) is in ``cand_cells`` (flat indices
    increasing), their cells' rows and columns and their world points (:func:`back_project`).
    Returns (pix, i0, j0, PP)."""
    H, W = valid.shape
    Wc = cand_cells.shape[1]
    pix = np.empty(H * W, dtype=np.int64)
    pr = np.empty(H * W, dtype=np.int64)
    pc = np.empty(H * W, dtype=np.int64)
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
                    z[n] = depth[r, c]
                    n += 1
    pix = pix[:n].copy()
    pr = pr[:n].copy()
    pc = pc[:n].copy()
    z = z[:n].copy()
    i0 = np.empty(n, dtype=np.int64)
    j0 = np.empty(n, dtype=np.int64)
    for q in range(n):
        i0[q] = pr[q] // s
        j0[q] = pc[q] // s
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
            # (the k-th smallest value: a partition finds the value a sort would, in less time)
            kth = np.partition(dist[start[i] : start[i + 1]], k - 1)[k - 1]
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
    order = np.argsort(pts[:, 0])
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
