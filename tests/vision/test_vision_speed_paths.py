"""Speed paths of the vision pipeline (issue 3) against the computations they replace: the object
scale's principal frame on a capped subset (``SkeletonParams.max_frame_points``, None: every
point), the prefix-sum skeletal points of a plate, the shifted-OR square dilation of the plane
patch widths (``scipy.ndimage.binary_dilation``), the in-place back-projection of the organised
path (the plain formula, bit for bit) and a plate's per-point field and normals computed on first
access (the eager computation's values)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial import cKDTree

from artimodel.errors import InputError
from artimodel.vision import extract_skeleton
from artimodel.vision import synthetic as sy
from artimodel.vision.skeleton import SkeletonParams, _capped, _skeletal_points

CAM = sy.look_at([0.3, -1.4, 1.3], [0.0, 0.0, 0.5])


@pytest.fixture(scope="module")
def l_cloud():
    """A dense L of 2 cm tubes (about 4x the 5k cap), elbow at (0, 0, 0.6)."""
    shape = sy.l_shape(elbow=(0.0, 0.0, 0.6))
    k = sy.kinect_intrinsics()
    f = 2.0
    intr = sy.Intrinsics(
        int(k.width * f), int(k.height * f), k.fx * f, k.fy * f, k.cx * f, k.cy * f
    )
    pts, _ = sy.synthetic_cloud(shape, CAM, intr, np.random.default_rng(3))
    return pts


def test_capped_cloud_is_a_seeded_subset_that_moves_rigidly(l_cloud):
    p = SkeletonParams()
    assert len(l_cloud) > 2 * p.max_frame_points
    a = _capped(l_cloud, p)
    assert a.shape == (p.max_frame_points, 3)
    # distinct rows of the input, in its order
    d, idx = cKDTree(l_cloud).query(a)
    assert np.all(d == 0.0) and np.all(np.diff(idx) > 0)
    # the same indices for a moved copy
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    b = _capped(l_cloud @ R.T + [0.3, -0.2, 0.1], p)
    np.testing.assert_allclose(b, a @ R.T + [0.3, -0.2, 0.1], atol=1e-12)
    # None: every point
    assert _capped(l_cloud, SkeletonParams(max_frame_points=None)) is l_cloud


def test_capped_skeleton_matches_the_full_cloud(l_cloud):
    full = extract_skeleton(l_cloud, SkeletonParams(max_frame_points=None)).skeleton
    cap = extract_skeleton(l_cloud).skeleton
    assert (len(cap.lines), cap.n_roots, cap.n_links) == (2, 2, 1)
    assert (len(full.lines), full.n_roots, full.n_links) == (2, 2, 1)
    d = np.linalg.norm(cap.nodes[:, None] - full.nodes[None], axis=2)
    assert d.min(axis=1).max() <= 0.01  # every node within 1 cm of the full cloud's
    link = cap.nodes[[k == "link" for k in cap.node_kinds]][0]
    assert np.linalg.norm(link - [0.0, 0.0, 0.6]) <= 0.015
    # the extent still comes from every point
    np.testing.assert_allclose(cap.extent, full.extent, rtol=1e-12)


@pytest.mark.parametrize("bad", [0, 99, 5000.0, "5k"])
def test_max_frame_points_is_checked(bad):
    with pytest.raises(InputError, match="max_frame_points"):
        SkeletonParams(max_frame_points=bad)


def test_plate_skeletal_points_prefix_sums_match_the_dense_test():
    pts, _ = sy.synthetic_cloud(
        sy.door_plate(),
        sy.look_at([0.4, -1.8, 1.3], [0.0, 0.0, 0.75]),
        rng=np.random.default_rng(5),
    )
    res = extract_skeleton(pts)
    vf = res.field
    assert vf.scale.plane_like
    fast = _skeletal_points(vf, SkeletonParams(), None)
    # a field that is not one direction takes the dense path; tilt one row by 1e-5 rad (its
    # own cut moves, every other row's is the same)
    v = vf.smoothed.copy()
    v[-1] = v[-1] + [0.0, 0.0, 1e-5]
    v[-1] /= np.linalg.norm(v[-1])
    assert not np.all(np.abs(v @ v[0]) >= 1.0 - 1e-12)  # (the fast path's test)
    dense = _skeletal_points(dataclasses.replace(vf, smoothed=v), SkeletonParams(), None)
    assert np.isfinite(fast).all()
    np.testing.assert_allclose(fast[:-1], dense[:-1], atol=1e-12)


@pytest.mark.parametrize("size", [1, 2, 3, 4, 5])
def test_square_dilation_is_binary_dilation(size):
    from scipy.ndimage import binary_dilation

    from artimodel.vision.segmentation import _dilate_square

    rng = np.random.default_rng(size)
    for shape in [(1, 1), (1, 7), (6, 1), (3, 4), (17, 23), (40, 31)]:
        for fill in (0.02, 0.2, 0.7):
            occ = rng.random(shape) < fill
            want = binary_dilation(occ, structure=np.ones((size, size), dtype=bool))
            np.testing.assert_array_equal(_dilate_square(occ, size), want)


def test_back_projection_in_place_is_the_plain_formula():
    from artimodel.vision.organised import _back_project

    intr = sy.kinect_intrinsics()
    rng = np.random.default_rng(2)
    T = CAM
    rows, cols = rng.integers(0, intr.height, 500), rng.integers(0, intr.width, 500)
    z = rng.uniform(0.5, 4.0, 500)
    x = (cols - intr.cx) * (z / intr.fx)
    y = (rows - intr.cy) * (z / intr.fy)
    want = np.column_stack([T[k, 0] * x + T[k, 1] * y + T[k, 2] * z + T[k, 3] for k in range(3)])
    np.testing.assert_array_equal(_back_project(rows, cols, z, intr, T), want)  # same bits


def test_plate_field_and_normals_are_computed_on_first_access():
    import pickle

    from artimodel.vision.vector_field import (
        FieldParams,
        _Deferred,
        _plate_field,
        _sign_reference,
        compute_vector_field,
        estimate_normals,
        orient,
    )

    pts, _ = sy.synthetic_cloud(
        sy.door_plate(),
        sy.look_at([0.4, -1.8, 1.3], [0.0, 0.0, 0.75]),
        rng=np.random.default_rng(5),
    )
    base = np.array([0.0, 0.0, 1.0])
    vf = compute_vector_field(pts, base_normal=base)
    assert vf.scale.plane_like
    assert type(object.__getattribute__(vf, "directions")) is _Deferred
    assert type(object.__getattribute__(vf, "normals")) is _Deferred
    # a pickled copy evaluates them (its state holds arrays only)
    copy = pickle.loads(pickle.dumps(vf))
    assert isinstance(object.__getattribute__(copy, "directions"), np.ndarray)
    p = FieldParams()
    W = vf.support
    v, _, d_c = _plate_field(W, vf.scale, p, np.random.default_rng(p.random_state))
    ref, alt = _sign_reference(vf.scale, base)
    np.testing.assert_array_equal(vf.directions, orient(v, ref, alt))
    assert vf.cut_m == d_c and vf.ball_m == float("inf")
    np.testing.assert_array_equal(vf.normals, estimate_normals(W, cKDTree(W), p.normal_neighbours))
    assert isinstance(object.__getattribute__(vf, "directions"), np.ndarray)  # stored
    np.testing.assert_array_equal(copy.directions, vf.directions)
    np.testing.assert_array_equal(copy.normals, vf.normals)
    # ROSA needs the normals: computed at once
    rosa = compute_vector_field(pts, FieldParams(method="rosa"), base_normal=base)
    assert isinstance(object.__getattribute__(rosa, "normals"), np.ndarray)
