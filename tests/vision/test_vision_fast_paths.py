"""The vision pipeline's fast array paths give what the plain computations they replace give.

Each fast path (pair lists from one ``sparse_distance_matrix``, brute-force nearest neighbours,
one-searchsorted band counts, interval counts of the cutting planes, matrix-product means) is
checked against the straightforward computation (KD-tree queries, per-candidate loops, brute-force
counts, ``recognition.principal_extents``) on seeded clouds.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from artimodel.recognition import principal_extents
from artimodel.vision import synthetic as sy
from artimodel.vision.skeleton import _principal_extents
from artimodel.vision.vector_field import (
    FieldParams,
    Neighbours,
    _interval_counts,
    _median,
    _nearest_sorted,
    _plate_field,
    _tangent_basis,
    estimate_scale,
)

CAM = sy.look_at([0.3, -1.3, 1.2], [0.0, 0.0, 0.55])


@pytest.fixture(scope="module")
def tube():
    shape = sy.tube(0.6, 0.02, center=(0.0, 0.0, 0.55), direction=(1.0, 0.3, 0.2))
    pts, _ = sy.synthetic_cloud(shape, CAM, rng=np.random.default_rng(7))
    return pts


@pytest.mark.parametrize("k", [8, 40, 10_000])
def test_neighbours_are_the_bounded_knn_sets(tube, k):
    rng = np.random.default_rng(0)
    W = tube[rng.choice(len(tube), 700, replace=False)]
    S = W[::3] + rng.normal(0, 0.002, (len(W[::3]), 3))
    tree = cKDTree(W)
    radius = 0.05
    nb = Neighbours.query(tree, W, radius, k, seeds=S)
    assert np.all(np.diff(nb.rows) >= 0)
    d, i = tree.query(S, k=min(k, len(W)), distance_upper_bound=radius)
    for s in range(len(S)):
        want = set(i[s][np.isfinite(d[s])].tolist())
        got = nb.cols[nb.rows == s]
        assert set(got.tolist()) == want
        assert len(got) == len(want)
    np.testing.assert_allclose(nb.offsets, W[nb.cols] - S[nb.rows], atol=1e-15)
    np.testing.assert_allclose(nb.dist, np.linalg.norm(nb.offsets, axis=1), atol=1e-12)
    # per-seed sums
    x = rng.normal(size=(len(nb.rows), 2))
    want_sum = np.zeros((len(S), 2))
    np.add.at(want_sum, nb.rows, x)
    np.testing.assert_allclose(nb.row_sum(x), want_sum, atol=1e-12)
    np.testing.assert_allclose(nb.row_sum(x[:, 0]), want_sum[:, 0], atol=1e-12)


def test_neighbour_normals_use_the_k_nearest_in_the_ball(tube):
    W = tube[::4]
    tree = cKDTree(W)
    nb = Neighbours.query(tree, W, 0.04, 100, seeds=W[::5])
    nrm = nb.normals(12)
    _, idx = tree.query(W[::5], k=12, distance_upper_bound=0.04)
    for s in (0, 7, len(idx) - 1):
        ok = idx[s] < len(W)
        P = W[idx[s][ok]] - W[idx[s][ok]].mean(axis=0)
        n_ref = np.linalg.eigh(P.T @ P)[1][:, 0]
        assert abs(float(n_ref @ nrm[s])) == pytest.approx(1.0, abs=1e-9)


def test_nearest_sorted_is_the_kdtree_query():
    rng = np.random.default_rng(1)
    cloud = rng.random((600, 3)) + [1.0, -2.0, 0.5]
    seeds = cloud[rng.choice(600, 30, replace=False)]
    d, i = _nearest_sorted(seeds, cloud, 50)
    d0, i0 = cKDTree(cloud).query(seeds, k=50)
    # |a|^2 + |b|^2 - 2 a.b: ~1e-16 m^2 absolute in d^2, so 1e-8 m at d = 0 (a seed to itself)
    np.testing.assert_allclose(d, d0, atol=2e-8)
    np.testing.assert_array_equal(i, i0)
    d_all, _ = _nearest_sorted(seeds, cloud[:20], 50)
    assert d_all.shape == (30, 20)
    assert np.all(np.diff(d_all, axis=1) >= 0)


def test_interval_counts_equal_brute_force_counts():
    rng = np.random.default_rng(2)
    n, k, T, d_c = 12, 60, 90, 0.01
    a, b = rng.normal(0, 0.03, (2, n * k))
    a[:5] = 0.001  # some neighbours within d_c of every plane
    rows = np.repeat(np.arange(n), k)
    got = _interval_counts(a, b, rows, n, d_c, T)
    th = (np.arange(T) + 0.5) * np.pi / T
    dist = np.abs(a[:, None] * np.cos(th) + b[:, None] * np.sin(th))
    want = np.zeros((n, T))
    np.add.at(want, rows, (dist <= d_c).astype(float))
    np.testing.assert_array_equal(got, want)


def test_plate_field_counts_match_per_candidate_sort():
    pts, _ = sy.synthetic_cloud(
        sy.door_plate(),
        sy.look_at([0.4, -1.8, 1.3], [0.0, 0.0, 0.75]),
        rng=np.random.default_rng(5),
    )
    pts = pts[::20]
    params = FieldParams()
    scale = estimate_scale(pts, params)
    v_fast, _, d_c = _plate_field(pts, scale, params, np.random.default_rng(0))
    # the loop it replaces: one sort per candidate
    from artimodel.vision.vector_field import _plate_candidates

    v = _plate_candidates(scale, params, np.random.default_rng(0), 36)
    s = pts @ v.T
    cnt = np.empty_like(s)
    for t in range(len(v)):
        srt = np.sort(s[:, t])
        cnt[:, t] = np.searchsorted(srt, s[:, t] + d_c, "right") - np.searchsorted(
            srt, s[:, t] - d_c, "left"
        )
    v_ref = v[np.argmin(cnt, axis=1)]
    assert np.mean(np.all(v_fast == v_ref, axis=1)) >= 0.995


def test_small_helpers_equal_numpy():
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 48):
        x = rng.random(n)
        assert _median(x) == float(np.median(x))
    pts = rng.normal(size=(5000, 3)) * [0.5, 0.2, 0.01] + [1.0, 2.0, 3.0]
    np.testing.assert_allclose(_principal_extents(pts), principal_extents(pts), rtol=1e-10)
    t1, t2 = _tangent_basis(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]))
    assert np.allclose(np.einsum("ij,ij->i", t1, t2), 0.0)


@pytest.mark.parametrize("case", ["tube", "plate", "sparse"])
def test_working_cloud_prefix_count_equals_unique(case, monkeypatch):
    """The voxel keys ranked by a prefix count over a dense key range give np.unique's voxels
    (a sparse, wide cloud takes np.unique itself)."""
    from artimodel.vision import vector_field
    from artimodel.vision.vector_field import working_cloud

    def unique_only(pts, spacing, cap):
        with monkeypatch.context() as m:
            m.setattr(vector_field, "_DENSE_KEYS_PER_POINT", -(10**9))  # never dense
            return working_cloud(pts, spacing, cap)

    rng = np.random.default_rng(7)
    if case == "tube":
        pts = sy.synthetic_cloud(sy.tube(0.6, 0.02), CAM, rng=rng)[0]
        args = [(0.011, 1500), (0.013, 300), (0.002, 1500)]
    elif case == "plate":
        pts = sy.synthetic_cloud(
            sy.door_plate(), sy.look_at([0.4, -1.8, 1.3], [0, 0, 0.75]), rng=rng
        )[0]
        args = [(0.045, 1500), (0.01, 1500)]
    else:
        pts = rng.normal(size=(300, 3)) * 5.0
        args = [(0.001, 1500)]
    for spacing, cap in args:
        got, h = working_cloud(pts, spacing, cap)
        want, h_ref = unique_only(pts, spacing, cap)
        assert h == h_ref
        np.testing.assert_array_equal(got, want)
