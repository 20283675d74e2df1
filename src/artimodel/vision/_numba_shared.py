"""Small numba helpers shared by the vision pipeline's kernel modules: sorting and searching
without numba's own, and a 3 x 3 symmetric eigen-decomposition.

numba builds ``np.sort`` / ``np.argsort`` / ``np.partition`` / ``np.searchsorted`` from factory
closures that share one qualified name; their cached machine code carries symbols numbered by a
per-process counter, so two cache files written by different processes can define the same
symbol for different code, and the one loaded first wins (numba issue #10486): the self-filter's
kernels gave wrong masks after another module's cached kernel using ``np.partition`` was loaded.
The kernels of :mod:`._numba_kernels` and :mod:`._numba_robot` use these plain functions instead
(tests/vision/test_vision_scale_plane_kernels.py checks them against numpy). ``_jacobi3``
(cyclic Jacobi rotations) replaces LAPACK's ``eigh`` where a kernel needs the eigenvectors of a
3 x 3 covariance (the same values to ~1e-15 relative, not the same bits).

Imports numba: imported only by those kernel modules. numba's cache does not see a change to a
function called from another file: after editing this module, delete the kernel modules' cache
files (``src/artimodel/vision/__pycache__/_numba_*.nb?``); an install writes every file anew.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "_argsort_stable",
    "_jacobi3",
    "_keep_nearest",
    "_scatter3",
    "_search_left",
    "_sorted_copy",
    "_sorted_eig3",
]


@njit(cache=True)
def _argsort_stable(a):
    """Stable ascending argsort of a 1-D array (bottom-up merge sort), int64 indices."""
    n = a.shape[0]
    idx = np.arange(n)
    tmp = np.empty(n, dtype=np.int64)
    width = 1
    while width < n:
        for lo in range(0, n, 2 * width):
            mid = min(lo + width, n)
            hi = min(lo + 2 * width, n)
            i, j, k = lo, mid, lo
            while i < mid and j < hi:
                if a[idx[j]] < a[idx[i]]:
                    tmp[k] = idx[j]
                    j += 1
                else:
                    tmp[k] = idx[i]
                    i += 1
                k += 1
            while i < mid:
                tmp[k] = idx[i]
                i += 1
                k += 1
            while j < hi:
                tmp[k] = idx[j]
                j += 1
                k += 1
        idx, tmp = tmp, idx
        width *= 2
    return idx


@njit(cache=True)
def _sorted_copy(a):
    """Ascending sorted copy of a 1-D array."""
    idx = _argsort_stable(a)
    out = np.empty_like(a)
    for i in range(a.shape[0]):
        out[i] = a[idx[i]]
    return out


@njit(cache=True)
def _search_left(a, v):
    """``np.searchsorted(a, v)`` (side "left") of a sorted 1-D array."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _jacobi3(A, V):
    """Eigen-decomposition of the symmetric 3 x 3 ``A`` in place (cyclic Jacobi rotations):
    on return ``A``'s diagonal holds the eigenvalues and ``V``'s columns the eigenvectors."""
    for i in range(3):
        for j in range(3):
            V[i, j] = 1.0 if i == j else 0.0
    for _ in range(50):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        scale = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if off <= 1e-36 * scale or off == 0.0:
            break
        for p in range(2):
            for q in range(p + 1, 3):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):  # A <- J^T A J
                    akp = A[k, p]
                    akq = A[k, q]
                    A[k, p] = c * akp - s * akq
                    A[k, q] = s * akp + c * akq
                for k in range(3):
                    apk = A[p, k]
                    aqk = A[q, k]
                    A[p, k] = c * apk - s * aqk
                    A[q, k] = s * apk + c * aqk
                for k in range(3):
                    vkp = V[k, p]
                    vkq = V[k, q]
                    V[k, p] = c * vkp - s * vkq
                    V[k, q] = s * vkp + c * vkq


@njit(cache=True)
def _sorted_eig3(A, V, lam, vec):
    """Eigenvalues ``lam`` (3,) ascending and the matching eigenvectors as the columns of
    ``vec`` (3, 3) of the symmetric ``A`` (destroyed; ``V`` scratch)."""
    _jacobi3(A, V)
    o0, o1, o2 = 0, 1, 2
    d0, d1, d2 = A[0, 0], A[1, 1], A[2, 2]
    if d1 < d0:
        o0, o1 = o1, o0
        d0, d1 = d1, d0
    if d2 < d1:
        o1, o2 = o2, o1
        d1, d2 = d2, d1
    if d1 < d0:
        o0, o1 = o1, o0
        d0, d1 = d1, d0
    lam[0], lam[1], lam[2] = d0, d1, d2
    for k in range(3):
        vec[k, 0] = V[k, o0]
        vec[k, 1] = V[k, o1]
        vec[k, 2] = V[k, o2]


@njit(cache=True)
def _eig_sym3(a00, a01, a02, a11, a12, a22, s, A, V, lam, vec):
    """:func:`_sorted_eig3` of the symmetric matrix of the upper entries ``a..`` divided by
    ``s`` (a scatter and its count or weight; 1.0 for none), written into ``A`` first."""
    A[0, 0], A[0, 1], A[0, 2] = a00 / s, a01 / s, a02 / s
    A[1, 0], A[1, 1], A[1, 2] = a01 / s, a11 / s, a12 / s
    A[2, 0], A[2, 1], A[2, 2] = a02 / s, a12 / s, a22 / s
    _sorted_eig3(A, V, lam, vec)


@njit(cache=True)
def _widest_axis(pts, idx, m):
    """The coordinate (0, 1, 2) along which the points ``pts[idx[:m]]`` spread furthest (the
    first on a tie): the sweep axis of the brute-force neighbour searches."""
    ax = 0
    best = -1.0
    for a in range(3):
        lo = np.inf
        hi = -np.inf
        for u in range(m):
            v = pts[idx[u], a]
            lo = min(lo, v)
            hi = max(hi, v)
        if hi - lo > best:
            best = hi - lo
            ax = a
    return ax


@njit(cache=True)
def _scatter3(pts, idx, m):
    """Mean and scatter matrix (sums of the centred products, not divided) of the points
    ``pts[idx[:m]]`` (pts (n, 3)): ``(mx, my, mz, a00, a01, a02, a11, a12, a22)``; the mean of
    no point is 0."""
    sx = sy = sz = 0.0
    for t in range(m):
        p = idx[t]
        sx += pts[p, 0]
        sy += pts[p, 1]
        sz += pts[p, 2]
    c = max(m, 1)
    mx, my, mz = sx / c, sy / c, sz / c
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    for t in range(m):
        p = idx[t]
        ex = pts[p, 0] - mx
        ey = pts[p, 1] - my
        ez = pts[p, 2] - mz
        a00 += ex * ex
        a01 += ex * ey
        a02 += ex * ez
        a11 += ey * ey
        a12 += ey * ez
        a22 += ez * ez
    return mx, my, mz, a00, a01, a02, a11, a12, a22


@njit(cache=True)
def _keep_nearest(best_d, best_j, m, k, dd, j):
    """Insert the candidate ``j`` at distance ``dd`` into the ascending k-nearest lists
    ``best_d`` / ``best_j`` that hold ``m`` entries (the last one drops out when they are full;
    the caller has already rejected a candidate no nearer than the k-th); returns the new count."""
    q = m if m < k else k - 1
    while q > 0 and best_d[q - 1] > dd:
        if q < k:
            best_d[q] = best_d[q - 1]
            best_j[q] = best_j[q - 1]
        q -= 1
    best_d[q] = dd
    best_j[q] = j
    return m + 1 if m < k else m
