"""The numba kernels of the plane loop (patch widths, RANSAC's refit sets and inliers), the object
scale (brute-force normals, the multiscale radius step, 3 x 3 Jacobi) and the pipe field (normals
from the ball pairs, tensor smoothing, tangent coordinates) agree with the numpy path on seeded
input: bit for bit where the kernel does numpy's operations in numpy's order, to ~1e-12 where it
replaces LAPACK or BLAS (the decisions taken from those values are thresholds and medians)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import artimodel.vision.organised as org
from artimodel.vision import segmentation as seg
from artimodel.vision import vector_field as vfm
from artimodel.vision.synthetic import l_shape, look_at, synthetic_cloud

kern = org.get_kernels()
needs_numba = pytest.mark.skipif(
    kern is None, reason="numba not importable or ARTIMODEL_NO_NUMBA=1"
)


def _both(monkeypatch, fn):
    out = {}
    for flag in (False, True):
        monkeypatch.setattr(org, "USE_NUMBA", flag)
        out[flag] = fn()
    return out[False], out[True]


def _patches(rng, n):
    """Points of a tilted plane in three clumps (the largest one wins), with noise."""
    a = rng.uniform(-1.0, 1.0, size=(n, 2)) * (1.5, 0.8)
    a[: n // 4] = a[: n // 4] * 0.2 + (4.0, 0.0)  # a small patch far away
    a[n // 4 : n // 3] = a[n // 4 : n // 3] * 0.1 + (0.0, 3.0)
    u, v = np.array([1.0, 0.0, 0.2]), np.array([0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    pts = a[:, :1] * u + a[:, 1:] * v + rng.normal(scale=0.004, size=(n, 3))
    return pts, np.cross(u, v)


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("cell", "reach"), [(0.05, 1), (0.05, 2), (0.2, 3), (0.1, 4)])
def test_patch_extent_numba_equals_numpy(monkeypatch, seed, cell, reach):
    pts, normal = _patches(np.random.default_rng(seed), 4000)
    ref, got = _both(monkeypatch, lambda: seg._patch_extent(pts, cell, normal, reach=reach))
    assert got == pytest.approx(ref, rel=1e-12)
    # the largest patch is the 3 x 1.6 m panel: its width is its long side (+ one cell)
    assert 2.8 < ref < 3.0 + 2 * cell


@needs_numba
def test_patch_extent_picks_first_of_equal_patches(monkeypatch):
    # two patches of the same number of cells: scipy's first label (raster order) wins
    g = np.stack(np.meshgrid(np.arange(10), np.arange(3)), axis=-1).reshape(-1, 2) * 0.05 + 0.01
    h = np.stack(np.meshgrid(np.arange(3), np.arange(10)), axis=-1).reshape(-1, 2) * 0.05 + 0.01
    a = np.vstack([g, h + (2.0, 2.0)])
    pts = np.column_stack([a, np.zeros(len(a))])
    ref, got = _both(monkeypatch, lambda: seg._patch_extent(pts, 0.05, np.array([0, 0, 1.0])))
    assert got == pytest.approx(ref, rel=1e-12)
    assert ref == pytest.approx(0.5, abs=1e-9)  # 10 cells of 5 cm
    few, few_nb = _both(
        monkeypatch, lambda: seg._patch_extent(pts[:2] + [[0, 0, 0], [1, 1, 0]], 0.05)
    )
    assert few == few_nb == 0.0


@needs_numba
def test_plane_loop_point_kernels_equal_numpy():
    rng = np.random.default_rng(7)
    V = rng.normal(size=(30000, 3))
    normal = np.array([0.6, 0.0, 0.8])
    signed = V @ normal + 0.1
    for max_on in (15000, 1000, 7):
        sg, on, idx, pts = kern.plane_split_points(V, *normal.tolist(), 0.1, 0.5, max_on)
        want = np.flatnonzero(np.abs(signed) <= 0.5)
        if len(want) > max_on:
            want = want[:: -(-len(want) // max_on)]
        np.testing.assert_array_equal(on, np.abs(signed) <= 0.5)
        np.testing.assert_array_equal(idx, want)
        np.testing.assert_array_equal(pts, V[want])
        np.testing.assert_allclose(sg, signed, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(
        kern.plane_inliers(V, *normal.tolist(), 0.1, 0.3), np.abs(signed) <= 0.3
    )
    for step, max_fit in ((1, 10000), (3, 500)):
        spread = V[::step]
        sel = np.flatnonzero(np.abs(spread @ normal + 0.1) <= 0.3)
        if len(sel) > max_fit:
            sel = sel[:: -(-len(sel) // max_fit)]
        got = kern.plane_inlier_points(V, step, *normal.tolist(), 0.1, 0.3, max_fit)
        np.testing.assert_array_equal(got, spread[sel])
    searchable = rng.random(len(V)) < 0.4
    Wt = rng.random(len(V))
    idx, P, w = kern.searchable_points(searchable, V, Wt)
    np.testing.assert_array_equal(idx, np.flatnonzero(searchable))
    np.testing.assert_array_equal(P, V[searchable])
    np.testing.assert_array_equal(w, Wt[searchable])


@needs_numba
@pytest.mark.parametrize("weighted", [False, True])
def test_ransac_plane_numba_equals_numpy(monkeypatch, weighted):
    rng = np.random.default_rng(3)
    floor = np.column_stack([rng.uniform(-2, 2, (6000, 2)), rng.normal(0, 0.005, 6000)])
    clutter = rng.uniform(-1, 1, (3000, 3))
    pts = np.vstack([floor, clutter])
    w = rng.uniform(0.3, 4.0, len(pts)) if weighted else None

    def run():
        return seg.ransac_plane(pts, 0.02, 120, np.random.default_rng(0), weights=w)

    (n0, d0, i0), (n1, d1, i1) = _both(monkeypatch, run)
    np.testing.assert_array_equal(n0, n1)
    assert d0 == d1
    np.testing.assert_array_equal(i0, i1)
    assert abs(n0[2]) > 0.999 and i0[:6000].mean() > 0.99


@needs_numba
def test_jacobi_eigen_matches_lapack():
    from artimodel.vision._numba_shared import _sorted_eig3

    rng = np.random.default_rng(5)
    lam, vec, V = np.empty(3), np.empty((3, 3)), np.empty((3, 3))
    for scales in ([1, 0.5, 0.01], [1, 1, 1e-3], [1, 1e-3, 1e-3], [1, 1, 1]):
        for _ in range(50):
            X = rng.normal(size=(12, 3)) * scales
            M = X.T @ X
            w_ref, v_ref = np.linalg.eigh(M)
            _sorted_eig3(M.copy(), V, lam, vec)
            np.testing.assert_allclose(lam, w_ref, rtol=1e-12, atol=1e-14 * w_ref[-1])
            np.testing.assert_allclose(vec.T @ vec, np.eye(3), atol=1e-12)
            np.testing.assert_allclose(M @ vec, vec * lam, atol=1e-12 * w_ref[-1])
            gap = np.diff(w_ref)
            for j in range(3):  # a well-separated eigenvalue's vector up to its sign
                sep = min(gap[j - 1] if j > 0 else np.inf, gap[j] if j < 2 else np.inf)
                if sep > 1e-6 * w_ref[-1]:
                    assert abs(vec[:, j] @ v_ref[:, j]) == pytest.approx(1.0, abs=1e-9)


def _tube_cloud(seed):
    cam = look_at([0.3, -1.3, 1.2], [0.0, 0.0, 0.55])
    return synthetic_cloud(l_shape(0.5, 0.4), cam, rng=np.random.default_rng(seed))[0]


@needs_numba
@pytest.mark.parametrize("seed", [0, 1])
def test_scale_kernels_agree_with_numpy(monkeypatch, seed):
    pts = _tube_cloud(seed)
    sub = pts[np.random.default_rng(seed).choice(len(pts), 400, replace=False)]
    ref = vfm.estimate_normals(sub, cKDTree(sub), 12)
    got = kern.knn_normals(np.ascontiguousarray(sub), 12)
    assert np.abs(np.abs(np.einsum("ij,ij->i", ref, got)) - 1.0).max() < 1e-9
    ext = vfm.estimate_scale(pts).extent
    r0, r1 = _both(
        monkeypatch, lambda: vfm._multiscale_radius(pts, ext, np.random.default_rng(seed))
    )
    assert r1 == pytest.approx(r0, rel=1e-12)
    assert 0.015 < r0 < 0.03  # the 2 cm tubes
    s0, s1 = _both(monkeypatch, lambda: vfm.estimate_scale(pts))
    assert (s0.plane_like, s0.compact, s0.plane_fraction) == (
        s1.plane_like,
        s1.compact,
        s1.plane_fraction,
    )
    assert s1.radius_m == pytest.approx(s0.radius_m, rel=1e-12)


@needs_numba
@pytest.mark.parametrize("seed", [0, 1])
def test_pipe_field_kernels_agree_with_numpy(monkeypatch, seed):
    pts = _tube_cloud(seed)
    W, _ = vfm.working_cloud(pts, 0.012, 1500)
    S, _ = vfm.working_cloud(W, 0.015, 1500)
    tree = cKDTree(W)
    nb = vfm.Neighbours.query(tree, W, 0.07, 112, seeds=S)
    n0, n1 = _both(monkeypatch, lambda: nb.normals(12))
    assert np.abs(np.abs(np.einsum("ij,ij->i", n0, n1)) - 1.0).max() < 1e-9
    dirs = n0[:, [1, 2, 0]] * (1.0, -1.0, 1.0) + 0.3  # any field
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    nb_s = vfm.Neighbours.query(cKDTree(S), S, 0.07, 56)
    (v0, c0), (v1, c1) = _both(monkeypatch, lambda: vfm.smooth_field(S, dirs, 0.03, 0.06, nb=nb_s))
    assert np.abs(np.abs(np.einsum("ij,ij->i", v0, v1)) - 1.0).max() < 1e-9
    np.testing.assert_allclose(c1, c0, atol=1e-12)
    scale = vfm.estimate_scale(pts)
    (f0, _, _), (f1, _, _) = _both(
        monkeypatch, lambda: vfm.cutting_plane_field(S, n0, scale, vfm.FieldParams(), nb=nb)
    )
    np.testing.assert_array_equal(f0, f1)  # the tangent coordinates: numpy's einsum, bit for bit


@needs_numba
def test_sort_helpers_equal_numpy():
    """The kernels' own sorts (numba's np.sort / argsort / partition are left out: their cached
    code can collide across cache files, numba issue #10486) give numpy's results."""
    from artimodel.vision import _numba_shared as srt

    rng = np.random.default_rng(11)
    for n in (0, 1, 2, 7, 100, 1001):
        a = rng.integers(0, max(n // 3, 1), n).astype(np.int64)  # many ties
        x = rng.normal(size=n)
        np.testing.assert_array_equal(srt._argsort_stable(a), np.argsort(a, kind="stable"))
        np.testing.assert_array_equal(srt._argsort_stable(x), np.argsort(x, kind="stable"))
        np.testing.assert_array_equal(srt._sorted_copy(a), np.sort(a))
        if n:
            s = np.sort(a)
            for v in (s[0] - 1, s[n // 2], s[-1], s[-1] + 1):
                assert srt._search_left(s, v) == np.searchsorted(s, v)


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_object_plane_kernel_agrees_with_numpy(seed):
    """The self-filter's object hypothesis: the kept points' local planes around the robot
    points (numba: a sweep and 3 x 3 Jacobi; numpy: KD-tree and LAPACK) give the same
    candidates and offsets (to ~1e-9), so the same decisions."""
    from artimodel.vision import _numba_robot as rob
    from artimodel.vision import robot_filter as rf

    rng = np.random.default_rng(seed)
    n = 3000
    uv = rng.uniform(-0.1, 0.1, size=(n, 2))
    sub = np.column_stack([uv, 0.002 * rng.normal(size=n)])  # a noisy plate, z ~ 0
    sub[:40, 2] += rng.uniform(0.0, 0.02, 40)  # robot points off it
    sub[40:60, 1] = 0.5 + rng.uniform(0, 0.001, 20)  # a line far away: too few neighbours
    sub[60:80] = np.column_stack([np.linspace(-0.05, 0.05, 20), np.zeros(20), np.zeros(20)])
    kept = np.arange(80, n)
    cand = np.arange(0, 80)
    rays = np.tile([0.0, 0.3, -1.0], (n, 1))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    tol = (rng.uniform(0.004, 0.01, n), rng.uniform(0.003, 0.006, n))
    c0, d0 = rf._object_plane(sub, kept, cand, tol, rays, 0.002, 0.02)
    c1, d1 = rob.object_plane(
        sub, kept, cand, tol[0], tol[1], rays, 0.002, 0.02, rf.OBJECT_NEIGHBOURS, 6
    )
    np.testing.assert_array_equal(c1, c0)
    np.testing.assert_allclose(d1, d0, rtol=1e-9)
    assert 30 <= len(c0) < 80  # the plate's candidates, not the far line


@needs_numba
@pytest.mark.parametrize("seed", [0, 1])
def test_nearest_sorted_and_working_cloud_numba_equal_numpy(monkeypatch, seed):
    """The multiscale radius's nearest points and the voxel grid of the working cloud: the
    numba passes do numpy's operations in its order (bit for bit)."""
    pts = _tube_cloud(seed)
    rng = np.random.default_rng(seed)
    sub = pts[rng.choice(len(pts), 1000, replace=False)]
    seeds = sub[rng.choice(1000, 48, replace=False)]
    for k in (100, 1000):
        (d0, i0), (d1, i1) = _both(monkeypatch, lambda k=k: vfm._nearest_sorted(seeds, sub, k))
        np.testing.assert_array_equal(d0, d1)
        np.testing.assert_array_equal(i0, i1)
    for spacing, cap in ((0.01, 1500), (0.002, 400), (0.05, 50)):
        (w0, h0), (w1, h1) = _both(
            monkeypatch, lambda sp=spacing, c=cap: vfm.working_cloud(pts, sp, c)
        )
        np.testing.assert_array_equal(w0, w1)
        assert h0 == h1 and len(w0) <= cap


@needs_numba
def test_einsum_replacements_bit_for_bit():
    """The kernels that replace ``einsum("ij,ij->i")`` (the RANSAC hypotheses' offsets, the
    pairs' tangent coordinates) give its bits."""
    rng = np.random.default_rng(9)
    tri = rng.normal(size=(500, 3, 3))
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(nrm, axis=1)
    nrm = nrm / ln[:, None]
    n1, d1 = kern.plane_hypotheses(tri)
    np.testing.assert_array_equal(n1, nrm)
    np.testing.assert_array_equal(d1, -np.einsum("ij,ij->i", nrm, tri[:, 0]))
    D = rng.normal(size=(4000, 3))
    rows = np.sort(rng.integers(0, 300, 4000))
    t1, t2 = rng.normal(size=(2, 300, 3))
    a = np.einsum("ij,ij->i", D, np.take(t1, rows, axis=0))
    b = np.einsum("ij,ij->i", D, np.take(t2, rows, axis=0))
    got = kern.tangent_split_pairs(D, rows, t1, t2, 0.5)
    want = kern.split_pairs(a, b, rows, 0.5)
    for x, y in zip(got, want, strict=True):
        np.testing.assert_array_equal(x, y)


@needs_numba
def test_ransac_scoring_kernels_equal_numpy():
    """RANSAC's float32 offset test after the BLAS product: the numba pass gives numpy's
    indicator and counts."""
    rng = np.random.default_rng(12)
    res = rng.normal(scale=0.05, size=(2000, 120)).astype(np.float32)
    d = rng.normal(scale=0.05, size=120).astype(np.float32)
    thr = np.float32(0.02)
    want = np.abs(res + d) <= thr
    np.testing.assert_array_equal(kern.inlier_indicator32(res, d, thr), want.astype(np.float32))
    np.testing.assert_array_equal(kern.inlier_counts32(res, d, thr), np.count_nonzero(want, 0))
    w = rng.uniform(0.2, 4.0, 2000).astype(np.float32)
    np.testing.assert_array_equal(w @ kern.inlier_indicator32(res, d, thr), w @ want)
