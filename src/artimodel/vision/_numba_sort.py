"""Sorting and searching for the numba kernels of the vision pipeline, without numba's own.

numba builds ``np.sort`` / ``np.argsort`` / ``np.partition`` / ``np.searchsorted`` from factory
closures that share one qualified name; their cached machine code carries symbols numbered by a
per-process counter, so two cache files written by different processes can define the same
symbol for different code, and the one loaded first wins (numba issue #10486): the self-filter's
kernels gave wrong masks after another module's cached kernel using ``np.partition`` was loaded.
The kernels of :mod:`._numba_kernels` and :mod:`._numba_robot` use these plain functions instead
(tests/vision/test_vision_scale_plane_kernels.py checks them against numpy).

Imports numba: imported only by those kernel modules.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["_argsort_stable", "_search_left", "_sorted_copy"]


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
