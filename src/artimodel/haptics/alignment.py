"""Time alignment of demonstrations by Dynamic Time Warping (paper section 2.3) and resampling in
joint-state space.

The speed of the demonstrator varies from trial to trial, so the paper time-aligns the
demonstrations by DTW before learning. :func:`dtw_path` runs dtaidistance's C implementation
(``use_c=True``; its default pure-Python path is about 30 times slower) of the exact
multi-dimensional DTW; :func:`dtw_reference` is a numpy dynamic programme (vectorised along
anti-diagonals) used by the tests to check it.

Cost convention (dtaidistance's): the local cost of matching samples ``a_i`` and ``b_j`` is the
squared Euclidean distance, the path cost is the sum of local costs along the warping path, and the
returned distance is its square root.

:func:`resample_on_state_grid` re-expresses one (aligned) phase on a uniform grid of joint states,
so that a slow demonstration (many samples per degree) does not weigh more in the mixture than a
fast one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import HapticsError

__all__ = [
    "dtw_path",
    "dtw_reference",
    "path_cost",
    "check_warping_path",
    "AlignedPhase",
    "align_to_reference",
    "resample_on_state_grid",
]


def _as_series(x: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or len(arr) == 0:
        raise HapticsError(
            f"Expected {name} with shape (n_samples, n_dims), got shape {np.shape(x)}"
        )
    if not np.all(np.isfinite(arr)):
        raise HapticsError(f"Expected finite {name}, got NaN/Inf values; interpolate them first")
    return np.ascontiguousarray(arr)


def _pair(a: ArrayLike, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    A, B = _as_series(a, "series a"), _as_series(b, "series b")
    if A.shape[1] != B.shape[1]:
        raise HapticsError(
            f"Expected two series with the same number of dimensions, got {A.shape[1]} and "
            f"{B.shape[1]}"
        )
    return A, B


def dtw_path(
    a: ArrayLike, b: ArrayLike, window: int | None = None
) -> tuple[NDArray[np.int64], float]:
    """Exact multi-dimensional DTW with dtaidistance's C implementation.

    Parameters
    ----------
    a : array-like, shape (n_a,) or (n_a, n_dims)
    b : array-like, shape (n_b,) or (n_b, n_dims)
    window : int, optional
        Sakoe-Chiba band half-width in samples (None: unconstrained).

    Returns
    -------
    path : ndarray, shape (n_path, 2), int
        Matched index pairs (i into a, j into b), from (0, 0) to (n_a - 1, n_b - 1).
    distance : float
        Square root of the summed squared Euclidean costs along the path.
    """
    from dtaidistance import dtw, dtw_ndim

    A, B = _pair(a, b)
    kwargs = {} if window is None else {"window": int(window)}
    if A.shape[1] == 1:  # the C ndim kernel wants 2-D series with more than one column
        path, dist = dtw.warping_path(
            np.ascontiguousarray(A[:, 0]),
            np.ascontiguousarray(B[:, 0]),
            use_c=True,
            include_distance=True,
            **kwargs,
        )
    else:
        path, dist = dtw_ndim.warping_path(A, B, use_c=True, include_distance=True, **kwargs)
    return np.asarray(path, dtype=np.int64).reshape(-1, 2), float(dist)


def dtw_reference(a: ArrayLike, b: ArrayLike) -> tuple[NDArray[np.int64], float]:
    """Exact DTW by a numpy dynamic programme (reference for the tests; O(n_a n_b) memory).

    Parameters
    ----------
    a : array-like, shape (n_a,) or (n_a, n_dims)
    b : array-like, shape (n_b,) or (n_b, n_dims)

    Returns
    -------
    path : ndarray, shape (n_path, 2), int
    distance : float
        As :func:`dtw_path`.
    """
    A, B = _pair(a, b)
    n, m = len(A), len(B)
    C = ((A[:, None, :] - B[None, :, :]) ** 2).sum(axis=2)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    # anti-diagonals k = i + j (1-based cells), each depends on the two previous ones only
    for k in range(2, n + m + 1):
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = np.minimum(np.minimum(D[i - 1, j - 1], D[i - 1, j]), D[i, j - 1])
        D[i, j] = C[i - 1, j - 1] + best
    # backtrack
    i, j = n, m
    path = [(n - 1, m - 1)]
    while (i, j) != (1, 1):
        cands = ((D[i - 1, j - 1], i - 1, j - 1), (D[i - 1, j], i - 1, j), (D[i, j - 1], i, j - 1))
        _, i, j = min(cands, key=lambda c: c[0])
        path.append((i - 1, j - 1))
    return np.asarray(path[::-1], dtype=np.int64), float(np.sqrt(D[n, m]))


def path_cost(a: ArrayLike, b: ArrayLike, path: ArrayLike) -> float:
    """Distance of a given warping path: sqrt of the summed squared Euclidean costs."""
    A, B = _pair(a, b)
    P = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    return float(np.sqrt(((A[P[:, 0]] - B[P[:, 1]]) ** 2).sum()))


def check_warping_path(path: ArrayLike, n_a: int, n_b: int) -> NDArray[np.int64]:
    """Check a warping path: from (0, 0) to (n_a - 1, n_b - 1), steps (1,0), (0,1), (1,1).

    Returns
    -------
    path : ndarray, shape (n_path, 2), int

    Raises
    ------
    HapticsError
        Naming the first invalid step.
    """
    P = np.asarray(path, dtype=np.int64).reshape(-1, 2)
    if len(P) == 0 or tuple(P[0]) != (0, 0) or tuple(P[-1]) != (n_a - 1, n_b - 1):
        raise HapticsError(
            f"Expected a warping path from (0, 0) to ({n_a - 1}, {n_b - 1}), got "
            f"{tuple(P[0]) if len(P) else None} to {tuple(P[-1]) if len(P) else None}"
        )
    steps = np.diff(P, axis=0)
    ok = np.all((steps >= 0) & (steps <= 1), axis=1) & (steps.sum(axis=1) >= 1)
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        raise HapticsError(
            f"Expected steps (1,0), (0,1) or (1,1), got {steps[k].tolist()} at step {k}"
        )
    return P


@dataclass(eq=False)
class AlignedPhase:
    """Demonstrations of one phase warped onto a reference demonstration's time base.

    Attributes
    ----------
    states : ndarray, shape (n_demos, n_ref)
    forces : ndarray, shape (n_demos, n_ref, n_out)
    reference : int
        Index of the reference demonstration (the DTW medoid).
    distances : ndarray, shape (n_demos,)
        DTW distance of each demonstration to the reference (standardised features).
    paths : list of ndarray, each shape (n_path, 2)
        Warping paths (index into the demonstration, index into the reference).
    """

    states: NDArray[np.float64]
    forces: NDArray[np.float64]
    reference: int
    distances: NDArray[np.float64]
    paths: list[NDArray[np.int64]]


def _decimate(n: int, max_len: int) -> NDArray[np.int64]:
    if n <= max_len:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_len).round().astype(np.int64))


def align_to_reference(
    states_list: list[ArrayLike],
    forces_list: list[ArrayLike],
    reference: int | None = None,
    max_len: int = 1000,
    window: int | None = None,
) -> AlignedPhase:
    """DTW-align the demonstrations of one phase to a reference demonstration.

    The features are the joint state and the force, each standardised over all demonstrations.
    The reference is the medoid (the demonstration with the smallest summed DTW distance to the
    others) unless given. Every demonstration is then warped onto the reference's samples: each
    reference sample gets the mean of the demonstration samples matched to it.

    Parameters
    ----------
    states_list : list of array-like, each shape (n_samples_k,)
    forces_list : list of array-like, each shape (n_samples_k, n_out)
    reference : int, optional
    max_len : int
        Longer demonstrations are decimated (evenly) to at most this many samples first.
    window : int, optional
        Sakoe-Chiba band half-width, in decimated samples.

    Returns
    -------
    AlignedPhase
    """
    if len(states_list) != len(forces_list) or not states_list:
        raise HapticsError(
            f"Expected as many force series as state series (at least one), got "
            f"{len(states_list)} and {len(forces_list)}"
        )
    S, F = [], []
    for k, (s, f) in enumerate(zip(states_list, forces_list, strict=False)):
        s = np.asarray(s, dtype=np.float64).reshape(-1)
        f = np.asarray(f, dtype=np.float64)
        f = f[:, None] if f.ndim == 1 else f
        if len(f) != len(s):
            raise HapticsError(f"Expected {len(s)} force rows in demonstration {k}, got {len(f)}")
        idx = _decimate(len(s), max_len)
        S.append(s[idx])
        F.append(f[idx])
    allz = np.concatenate([np.column_stack([s, f]) for s, f in zip(S, F, strict=False)])
    loc, scale = allz.mean(axis=0), allz.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    Z = [(np.column_stack([s, f]) - loc) / scale for s, f in zip(S, F, strict=False)]
    n = len(Z)
    if reference is None:
        if n <= 2:
            reference = int(np.argmax([len(z) for z in Z])) if n == 2 else 0
        else:
            Dm = np.zeros((n, n))
            for i in range(n):
                for j in range(i + 1, n):
                    Dm[i, j] = Dm[j, i] = dtw_path(Z[i], Z[j], window)[1]
            reference = int(np.argmin(Dm.sum(axis=1)))
    if not 0 <= reference < n:
        raise HapticsError(f"Expected a reference index in [0, {n}), got {reference}")
    n_ref = len(Z[reference])
    states = np.empty((n, n_ref))
    forces = np.empty((n, n_ref, F[0].shape[1]))
    dists = np.zeros(n)
    paths = []
    for k in range(n):
        if k == reference:
            path = np.column_stack([np.arange(n_ref), np.arange(n_ref)])
            d = 0.0
        else:
            path, d = dtw_path(Z[k], Z[reference], window)
        paths.append(path)
        dists[k] = d
        cnt = np.bincount(path[:, 1], minlength=n_ref).astype(np.float64)
        states[k] = np.bincount(path[:, 1], weights=S[k][path[:, 0]], minlength=n_ref) / cnt
        for c in range(F[k].shape[1]):
            forces[k, :, c] = (
                np.bincount(path[:, 1], weights=F[k][path[:, 0], c], minlength=n_ref) / cnt
            )
    return AlignedPhase(
        states=states, forces=forces, reference=reference, distances=dists, paths=paths
    )


def resample_on_state_grid(
    states: ArrayLike, forces: ArrayLike, grid: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Express one phase of one demonstration on a uniform grid of joint states.

    Samples are averaged in bins centred on the grid points (one bin per grid spacing); grid points
    inside the demonstration's state coverage whose bin is empty get the force interpolated
    linearly in state; grid points outside its coverage are dropped.

    Parameters
    ----------
    states : array-like, shape (n_samples,)
    forces : array-like, shape (n_samples, n_out)
    grid : array-like, shape (n_grid,)
        Increasing, uniformly spaced states.

    Returns
    -------
    grid_states : ndarray, shape (n_kept,)
    grid_forces : ndarray, shape (n_kept, n_out)
    """
    s = np.asarray(states, dtype=np.float64).reshape(-1)
    f = np.asarray(forces, dtype=np.float64)
    f = f[:, None] if f.ndim == 1 else f
    g = np.asarray(grid, dtype=np.float64).reshape(-1)
    if len(f) != len(s):
        raise HapticsError(f"Expected {len(s)} force rows for {len(s)} states, got {len(f)}")
    if len(g) < 2 or np.any(np.diff(g) <= 0):
        raise HapticsError(
            f"Expected an increasing state grid of at least 2 points, got {len(g)} points"
        )
    if len(s) == 0:
        return np.zeros(0), np.zeros((0, f.shape[1]))
    step = float(g[1] - g[0])
    b = np.floor((s - g[0]) / step + 0.5).astype(np.int64)
    inside = (b >= 0) & (b < len(g))
    b, s_in, f_in = b[inside], s[inside], f[inside]
    cnt = np.bincount(b, minlength=len(g)).astype(np.float64)
    full = cnt > 0
    if full.sum() == 0:
        return np.zeros(0), np.zeros((0, f.shape[1]))
    s_mean = np.bincount(b, weights=s_in, minlength=len(g))[full] / cnt[full]
    f_mean = np.column_stack(
        [
            np.bincount(b, weights=f_in[:, c], minlength=len(g))[full] / cnt[full]
            for c in range(f.shape[1])
        ]
    )
    order = np.argsort(s_mean)
    s_mean, f_mean = s_mean[order], f_mean[order]
    keep = (g >= s.min() - 1e-12) & (g <= s.max() + 1e-12)
    gk = g[keep]
    out = np.column_stack([np.interp(gk, s_mean, f_mean[:, c]) for c in range(f.shape[1])])
    if len(s_mean) >= 2:  # the end bins are half full: extrapolate linearly to the grid ends
        for ends, (i0, i1) in (((gk < s_mean[0]), (0, 1)), ((gk > s_mean[-1]), (-2, -1))):
            if ends.any() and s_mean[i1] > s_mean[i0]:
                slope = (f_mean[i1] - f_mean[i0]) / (s_mean[i1] - s_mean[i0])
                out[ends] = f_mean[i0] + (gk[ends, None] - s_mean[i0]) * slope
    return gk, out
