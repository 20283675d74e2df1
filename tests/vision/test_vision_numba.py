"""The numba kernels of the organised path give the numpy path's results bit for bit, and the
helpers of the full-resolution robot shortcut (off by default) do what they say."""

from __future__ import annotations

import numpy as np
import pytest

import artimodel.vision.organised as org
from artimodel.types import Intrinsics

numba_kernels = org.get_kernels()
needs_numba = pytest.mark.skipif(
    numba_kernels is None, reason="numba not importable or ARTIMODEL_NO_NUMBA=1"
)


def _grid_case(seed: int, s: int = 2):
    """A noisy depth image with depth steps and holes, its samples (stride s) and the inputs of
    _grid_clusters as object_cloud_organised builds them."""
    rng = np.random.default_rng(seed)
    H, W = 60, 80
    intr = Intrinsics(width=W, height=H, fx=70.0, fy=70.0, cx=40.0, cy=30.0, depth_scale=1000.0)
    depth = 1.5 + 0.002 * rng.standard_normal((H, W))
    depth[:, 40:] += 0.3  # a depth step: two fragments
    depth[20:30, 10:25] -= rng.uniform(0.005, 0.04)  # a small step the between-pixel may bridge
    valid = rng.random((H, W)) > 0.15
    valid[:, 55:58] = False  # a gap of missing pixels
    T = np.eye(4)
    T[:3, :3] = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    T[:3, 3] = (0.1, -0.2, 1.2)
    Hc, Wc = -(-H // s), -(-W // s)
    rows, cols = np.nonzero(valid[::s, ::s])
    sr, sc = rows * s, cols * s
    z = depth[sr, sc]
    P = org._back_project(sr, sc, z, intr, T)
    half = max(1, s // 2)
    depth_flat, valid_flat = depth.reshape(-1), valid.reshape(-1)

    def between(dr, dcol, i):
        r = np.minimum(np.take(sr, i) + dr * half, H - 1)
        c = np.clip(np.take(sc, i) + dcol * half, 0, W - 1)
        fl = r * W + c
        zz = np.where(np.take(valid_flat, fl), np.take(depth_flat, fl), np.nan)
        return org._back_project(r, c, zz, intr, T)

    kargs = (sr, sc, half, H, W, depth_flat, valid_flat, intr, T)
    return rows, cols, P, (Hc, Wc), between, kargs


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("tol", [0.006, 0.012, 0.03])
def test_grid_clusters_numba_equals_numpy(monkeypatch, seed, tol):
    rows, cols, P, shape, between, kargs = _grid_case(seed)
    monkeypatch.setattr(org, "USE_NUMBA", False)
    ref = org._grid_clusters(rows, cols, P, shape, tol, between, tol + 0.005)
    ref_nb = org._grid_clusters(rows, cols, P, shape, tol, None, tol + 0.005)
    monkeypatch.setattr(org, "USE_NUMBA", True)
    got = org._grid_clusters(rows, cols, P, shape, tol, between, tol + 0.005, kargs)
    got_nb = org._grid_clusters(rows, cols, P, shape, tol, None, tol + 0.005)
    assert got.dtype == ref.dtype == np.int64
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(got_nb, ref_nb)
    assert ref.max() >= 1  # the depth step splits the samples: a non-trivial case


@needs_numba
@pytest.mark.parametrize("seed", [0, 1])
def test_fragment_labels_follow_first_sample(seed):
    """The kernel labels components in the order of their first sample, as scipy does."""
    rows, cols, P, shape, between, kargs = _grid_case(seed)
    Hc, Wc = shape
    W2 = Wc + 2
    img = np.full((Hc + 2) * W2, -1, dtype=np.int64)
    base = (rows + 1) * W2 + (cols + 1)
    img[base] = np.arange(len(rows))
    tol2 = 0.004**2
    ref, n_ref = org._grid_fragments_numpy(img, base, W2, P, tol2, None, {})
    e_i, e_f = np.zeros(1, dtype=np.int64), np.zeros(1)
    got, n_got = numba_kernels.grid_fragments(
        img,
        base,
        W2,
        P,
        tol2,
        False,
        e_i,
        e_i,
        0,
        1,
        1,
        e_f,
        np.zeros(1, bool),
        1.0,
        1.0,
        0.0,
        0.0,
        np.eye(4),
    )
    assert n_got == n_ref > 5
    np.testing.assert_array_equal(got, ref)


def test_no_numba_env_falls_back(monkeypatch):
    monkeypatch.setenv("ARTIMODEL_NO_NUMBA", "1")
    assert org.get_kernels() is None
    rows, cols, P, shape, between, kargs = _grid_case(0)
    lab = org._grid_clusters(rows, cols, P, shape, 0.012, between, 0.017, kargs)
    monkeypatch.setattr(org, "USE_NUMBA", False)
    np.testing.assert_array_equal(
        lab, org._grid_clusters(rows, cols, P, shape, 0.012, between, 0.017)
    )


def _fields(c):
    return [
        c.points,
        c.input_mask,
        c.robot_mask,
        c.cluster_sizes,
        c.n_input,
        c.n_voxels,
        c.n_robot_removed,
        None if c.base_normal is None else c.base_normal.tolist(),
        [
            (p.normal.tolist(), p.offset, p.n_inliers, p.extent_m, p.removed, p.reason)
            for p in c.planes
        ],
    ]


def _assert_same_cloud(a, b):
    for x, y in zip(_fields(a), _fields(b), strict=True):
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y


@needs_numba
@pytest.mark.parametrize("size", [(640, 480), (639, 479)])
def test_object_cloud_numba_equals_numpy(monkeypatch, size):
    """Every field of the organised path's ObjectCloud is the same with and without numba
    (samples, back-projection, fragments, candidate pixels, nearest samples)."""
    from artimodel.vision import object_cloud_from_depth
    from artimodel.vision import synthetic as sy

    k = sy.kinect_intrinsics()
    intr = Intrinsics(size[0], size[1], k.fx, k.fy, k.cx, k.cy)
    cam = sy.look_at([0.0, -1.2, 1.3], [0.0, 0.0, 0.45])
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.006)
    _, depth = sy.synthetic_cloud(
        sy.l_shape(elbow=(0.0, 0.0, 0.6)), cam, intr, np.random.default_rng(3), background=bg
    )
    monkeypatch.setattr(org, "USE_NUMBA", False)
    ref = object_cloud_from_depth(depth, intr, cam, method="image")
    monkeypatch.setattr(org, "USE_NUMBA", True)
    got = object_cloud_from_depth(depth, intr, cam, method="image")
    assert len(ref.points) > 1000
    _assert_same_cloud(ref, got)


@needs_numba
@pytest.mark.parametrize("s", [1, 2, 3])
def test_back_projection_kernel_equals_numpy(monkeypatch, s):
    rng = np.random.default_rng(s)
    H, W = 47, 61
    valid = rng.random((H, W)) > 0.4
    valid[10:20, 5:30] = False
    Hc, Wc = -(-H // s), -(-W // s)
    cell, rc, cc, sr, sc, nb = org._first_samples(valid, s, Hc, Wc)
    intr = Intrinsics(W, H, 55.5, 54.3, 30.2, 22.9)
    T = np.eye(4)
    T[:3, :3] = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])
    T[:3, 3] = (0.3, -1.1, 0.7)
    z = rng.uniform(0.5, 4.0, len(sr))
    monkeypatch.setattr(org, "USE_NUMBA", False)
    ref = org._back_project(sr, sc, z, intr, T)
    monkeypatch.setattr(org, "USE_NUMBA", True)
    np.testing.assert_array_equal(org._back_project(sr, sc, z, intr, T), ref)


@pytest.fixture(scope="module")
def arm_frame():
    """phone_arm at the grasp onset, the arm in view (simulated Kinect frame)."""
    try:
        from artimodel.sim import render_frame

        depth, intr, T, mask, q = render_frame("phone_arm", [0.0, 0.0], seed=1)
    except Exception as exc:  # the simulator is someone else's module: skip, do not fail here
        pytest.skip(f"simulator could not render phone_arm: {type(exc).__name__}: {exc}")
    from artimodel.geometry import points_from_depth
    from artimodel.vision import RobotPose

    robot = RobotPose.from_meta({"urdf": "kuka_iiwa/model.urdf"}, q)
    _, pix = points_from_depth(depth, intr, T)
    return depth, intr, T, robot, mask[pix[:, 0], pix[:, 1]]


@needs_numba
def test_object_cloud_with_the_arm_numba_equals_numpy(monkeypatch, arm_frame):
    from artimodel.vision import extract_skeleton, object_cloud_from_depth

    depth, intr, T, robot, labels = arm_frame
    monkeypatch.setattr(org, "USE_NUMBA", False)
    ref = object_cloud_from_depth(depth, intr, T, robot=robot)
    sk_ref = extract_skeleton(ref.points, base_normal=ref.base_normal, view_point=T[:3, 3])
    monkeypatch.setattr(org, "USE_NUMBA", True)
    got = object_cloud_from_depth(depth, intr, T, robot=robot)
    sk = extract_skeleton(got.points, base_normal=got.base_normal, view_point=T[:3, 3])
    assert got.robot_mask.sum() > 1000 and got.input_mask.sum() > 500
    _assert_same_cloud(ref, got)
    np.testing.assert_array_equal(sk.skeleton.nodes, sk_ref.skeleton.nodes)
    # the smoothed field's eigenvectors: a 3 x 3 Jacobi solver with numba, LAPACK without
    # (the same values to ~1e-14, not the same bits; nodes and clusters come out the same)
    np.testing.assert_allclose(sk.field.smoothed, sk_ref.field.smoothed, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sk.labels, sk_ref.labels)


@needs_numba
@pytest.mark.parametrize(("n", "k"), [(1500, 24), (1500, 400), (300, 8)])
def test_neighbours_query_numba_equals_numpy(monkeypatch, n, k):
    from scipy.spatial import cKDTree

    from artimodel.vision.vector_field import Neighbours

    rng = np.random.default_rng(n + k)
    P = rng.normal(size=(n, 3)) * (0.1, 0.02, 0.01)
    tree = cKDTree(P)
    got = {}
    for flag in (False, True):
        monkeypatch.setattr(org, "USE_NUMBA", flag)
        got[flag] = (
            Neighbours.query(tree, P, 0.02, k),
            Neighbours.query(tree, P, 0.02, k, seeds=P[::4] + 0.001),
        )
    for a, b in zip(got[False], got[True], strict=True):
        for f in ("rows", "cols", "dist", "offsets", "counts"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert got[True][0].counts.max() <= k
    assert got[True][0].counts.max() == k or k > 300  # the cut to k was exercised


@needs_numba
@pytest.mark.parametrize("n_bins", [16, 45])
def test_interval_counts_numba_equals_numpy(monkeypatch, n_bins):
    from artimodel.vision.vector_field import _interval_counts

    rng = np.random.default_rng(n_bins)
    n = 200
    rows = np.sort(rng.integers(0, n - 1, 6000))  # the last point has no pair
    a, b = rng.normal(scale=0.03, size=(2, len(rows)))
    a[:50] = 1e-4  # within d_c of every plane
    got = {}
    for flag in (False, True):
        monkeypatch.setattr(org, "USE_NUMBA", flag)
        got[flag] = _interval_counts(a, b, rows, n, 0.004, n_bins)
    np.testing.assert_array_equal(got[True], got[False])
    assert got[False].shape == (n, n_bins) and got[False][-1].max() == 0
    assert 0 < got[False].min(axis=1)[:-1].mean() < got[False].max(axis=1)[:-1].mean()


@needs_numba
@pytest.mark.parametrize("s", [1, 2, 3])
@pytest.mark.parametrize("shape", [(47, 61), (48, 62), (47, 62)])
def test_samples_and_candidate_points_kernels_equal_numpy(monkeypatch, s, shape):
    """The fused samples pass and the candidate pixels' points are the numpy code's, bit for
    bit (cells, pixels, depths, world points, weights, index and depth grids; even sizes take
    the stride-2 fast path of the samples, odd ones its general loops at the border)."""
    rng = np.random.default_rng(10 + s)
    H, W = shape
    valid = rng.random((H, W)) > 0.3
    valid[5:12, 20:40] = False
    depth = np.where(valid, rng.uniform(0.4, 4.5, (H, W)), 0.0)
    Hc, Wc = -(-H // s), -(-W // s)
    intr = Intrinsics(W, H, 55.5, 54.3, 30.2, 22.9)
    T = np.eye(4)
    T[:3, :3] = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])
    T[:3, 3] = (0.3, -1.1, 0.7)
    fv, vpf = 0.5 * (intr.fx + intr.fy) * 0.01, org.VOXELS_PER_FOOTPRINT
    got = numba_kernels.samples(
        valid, depth, s, Hc, Wc, intr.fx, intr.fy, intr.cx, intr.cy, T, fv, vpf
    )
    cell, rc, cc, sr, sc, nb = org._first_samples(valid, s, Hc, Wc)
    monkeypatch.setattr(org, "USE_NUMBA", False)
    z = depth[sr, sc]
    P = org._back_project(sr, sc, z, intr, T)
    w = nb * np.minimum(1.0, vpf * (z / fv) ** 2)
    idx = np.full(Hc * Wc, -1, dtype=np.int64)
    idx[cell] = np.arange(len(cell))
    zc = np.zeros(Hc * Wc)
    zc[cell] = z
    for x, y in zip((cell, rc, cc, sr, sc, nb, z, P, w, idx, zc), got, strict=True):
        np.testing.assert_array_equal(x, y)
    cand_cells = rng.random((Hc, Wc)) > 0.5
    pix, i0, j0, PP = numba_kernels.candidate_points(
        cand_cells, valid, depth, s, intr.fx, intr.fy, intr.cx, intr.cy, T
    )
    want = np.flatnonzero(np.repeat(np.repeat(cand_cells, s, 0), s, 1)[:H, :W] & valid)
    pr, pc = np.divmod(want, W)
    np.testing.assert_array_equal(pix, want)
    np.testing.assert_array_equal(i0, pr // s)
    np.testing.assert_array_equal(j0, pc // s)
    np.testing.assert_array_equal(PP, org._back_project(pr, pc, depth[pr, pc], intr, T))


@needs_numba
def test_plane_loop_kernels_equal_numpy():
    rng = np.random.default_rng(4)
    n = 40000
    robot_s = rng.random(n) < 0.1
    P, w = rng.normal(size=(n, 3)), rng.random(n)
    rc, cc = rng.integers(0, 300, n), rng.integers(0, 300, n)
    cur, V, Wt, sub = numba_kernels.plane_start(robot_s, P, w, rc, cc)
    keep = np.flatnonzero(~robot_s)
    np.testing.assert_array_equal(cur, keep)
    np.testing.assert_array_equal(V, np.take(P, keep, axis=0))
    np.testing.assert_array_equal(Wt, np.take(w, keep))
    np.testing.assert_array_equal(sub, ((rc[keep] | cc[keep]) & 1) == 0)
    signed = V @ np.array([0.6, 0.0, 0.8]) + 0.1
    signed[::97] = np.nan  # not on the plane
    for max_on in (15000, 1000, 7):
        on, on_idx = numba_kernels.plane_split(signed, 0.5, max_on)
        want_on = np.abs(signed) <= 0.5
        want = np.flatnonzero(want_on)
        if len(want) > max_on:
            want = want[:: -(-len(want) // max_on)]
        np.testing.assert_array_equal(on, want_on)
        np.testing.assert_array_equal(on_idx, want)
    searchable = rng.random(len(cur)) < 0.3
    got = numba_kernels.plane_compress(on, cur, Wt, V, searchable, sub)
    k = ~on
    want = (cur[k], Wt[k], V[k], searchable[k], sub[k])
    for x, y in zip(want, got, strict=True):
        np.testing.assert_array_equal(x, y)


@needs_numba
def test_components_and_fragment_joins_equal_scipy():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(5)
    for n in (1, 7, 300):
        a, b = rng.integers(0, n, 2 * n), rng.integers(0, n, 2 * n)
        g = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
        np.testing.assert_array_equal(
            numba_kernels.components(n, a, b), connected_components(g, directed=False)[1]
        )
    pts = rng.normal(size=(2000, 3)) * (0.5, 0.3, 0.05)
    frag = rng.integers(0, 150, len(pts))
    for tol in (0.005, 0.02, 0.06):
        pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray")
        fa, fb = frag[pairs[:, 0]], frag[pairs[:, 1]]
        g = coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(150, 150))
        want = connected_components(g, directed=False)[1]
        got = numba_kernels.join_fragments(pts, frag, 150, tol * tol, tol * (1 + 1e-9))
        np.testing.assert_array_equal(got, want)
        assert 1 < want.max() < 149 or tol == 0.06  # joins happened, not all of them


@needs_numba
@pytest.mark.parametrize("T", [16, 90])
def test_argmin_circular_numba_equals_numpy(monkeypatch, T):
    from artimodel.vision.vector_field import _argmin_circular

    rng = np.random.default_rng(T)
    count = rng.integers(0, 40, size=(300, T)).astype(float)
    count[:20] = 5.0  # flat: ties
    count[20:30] = np.arange(T)[::-1]  # the minimum at the wrap
    for bins in (1, 3):
        got = {}
        for flag in (False, True):
            monkeypatch.setattr(org, "USE_NUMBA", flag)
            got[flag] = _argmin_circular(count, bins)
        np.testing.assert_array_equal(got[True], got[False])


def _png(img, filters, n_idat=2):
    """A 16-bit greyscale PNG of ``img`` with the given per-row filter types, written by hand."""
    import struct
    import zlib

    h, w = img.shape
    be = img.astype(">u2").view(np.uint8).reshape(h, 2 * w).astype(np.int64)
    rows, prev = [], np.zeros(2 * w, np.int64)
    for y in range(h):
        f, cur = filters[y % len(filters)], be[y]
        a = np.concatenate([[0, 0], cur[:-2]])
        c = np.concatenate([[0, 0], prev[:-2]])
        if f == 0:
            fl = cur
        elif f == 1:
            fl = cur - a
        elif f == 2:
            fl = cur - prev
        elif f == 3:
            fl = cur - ((a + prev) >> 1)
        else:
            p = a + prev - c
            pa, pb, pc = abs(p - a), abs(p - prev), abs(p - c)
            fl = cur - np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, prev, c))
        rows.append(bytes([f]) + bytes((fl & 255).astype(np.uint8)))
        prev = cur
    z = zlib.compress(b"".join(rows), 6)
    cuts = np.linspace(0, len(z), n_idat + 1).astype(int)

    def chunk(kind, data):
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 0, 0, 0, 0))
    for a0, a1 in zip(cuts[:-1], cuts[1:], strict=True):
        out += chunk(b"IDAT", z[a0:a1])
    return out + chunk(b"IEND", b"")


@needs_numba
@pytest.mark.parametrize("shape", [(1, 1), (3, 7), (17, 5), (48, 64)])
def test_png_decoder_equals_pillow(tmp_path, shape):
    """The compiled PNG decoder gives Pillow's pixels for every PNG filter type (by hand) and for
    Pillow's own files; anything it does not handle goes to Pillow."""
    from PIL import Image

    from artimodel.io import depth_png

    rng = np.random.default_rng(shape[0])
    noise = rng.integers(0, 65536, size=shape).astype(np.uint16)
    smooth = (np.cumsum(rng.integers(0, 3, size=shape), axis=1) * 7 + 900).astype(np.uint16)
    for k, img in enumerate((noise, smooth)):
        for filters in ([0], [1], [2], [3], [4], [0, 1, 2, 3, 4], [4, 3, 2, 1]):
            p = tmp_path / f"f{k}{''.join(map(str, filters))}.png"
            p.write_bytes(_png(img, filters))
            got = depth_png._decode_gray16(p, None)
            with Image.open(p) as im:
                ref = np.array(im).astype(np.uint16)
            assert got is not None and got.dtype == np.uint16
            np.testing.assert_array_equal(got, ref)
            np.testing.assert_array_equal(got, img)
        for level in (0, 1, 9):
            p = tmp_path / f"pil{k}{level}.png"
            Image.fromarray(img).save(p, format="PNG", compress_level=level)
            np.testing.assert_array_equal(depth_png._decode_gray16(p, None), img)
            np.testing.assert_array_equal(depth_png.read_depth_png(p), img)
    # not decoded here (Pillow decides): a wrong size, a damaged CRC, an 8-bit image
    p = tmp_path / "f0_0.png"
    p.write_bytes(_png(noise, [0]))
    assert depth_png._decode_gray16(p, (shape[0] + 1, shape[1])) is None
    data = bytearray(p.read_bytes())
    data[40] ^= 0xFF  # inside the first IDAT: its CRC no longer matches
    p.write_bytes(bytes(data))
    assert depth_png._decode_gray16(p, None) is None
    Image.fromarray(noise.astype(np.uint8)).save(tmp_path / "g.png")
    assert depth_png._decode_gray16(tmp_path / "g.png", None) is None


def test_png_reader_falls_back_to_pillow_without_numba(tmp_path, monkeypatch):
    from artimodel.errors import InputError
    from artimodel.io import depth_png

    img = (np.arange(35, dtype=np.uint16).reshape(5, 7) * 1000).astype(np.uint16)
    p = tmp_path / "d.png"
    p.write_bytes(_png(img, [4, 1]))
    monkeypatch.setenv("ARTIMODEL_NO_NUMBA", "1")
    assert depth_png._decode_gray16(p, None) is None
    np.testing.assert_array_equal(depth_png.read_depth_png(p), img)
    with pytest.raises(InputError, match=r"Expected 6 x 7 px in .*d\.png .*got 5 x 7"):
        depth_png.read_depth_png(p, expected_shape=(6, 7))
    monkeypatch.delenv("ARTIMODEL_NO_NUMBA")
    with pytest.raises(InputError, match=r"Expected 6 x 7 px in .*d\.png .*got 5 x 7"):
        depth_png.read_depth_png(p, expected_shape=(6, 7))
    data = bytearray(p.read_bytes())
    p.write_bytes(bytes(data[: len(data) - 30]))  # truncated
    with pytest.raises(InputError, match=r"Cannot read depth PNG"):
        depth_png.read_depth_png(p)


@needs_numba
def test_png_inflaters_agree(tmp_path, monkeypatch):
    """libdeflate (the deflate package, when installed) and zlib inflate to the same pixels,
    and each refuses a stream that does not fill the image."""
    import sys
    import zlib

    from artimodel.io import depth_png

    img = (np.random.default_rng(1).integers(0, 4000, size=(33, 21))).astype(np.uint16)
    p = tmp_path / "d.png"
    p.write_bytes(_png(img, [1, 2, 4]))
    raw = zlib.compress(b"\0" * 100)
    import importlib.util

    libs = ["deflate"] if importlib.util.find_spec("deflate") else []
    for lib in [*libs, "zlib"]:
        if lib == "zlib":
            monkeypatch.setitem(sys.modules, "deflate", None)  # the package: not importable
        np.testing.assert_array_equal(depth_png._decode_gray16(p, None), img)
        assert depth_png._inflate(raw, 101) is None and depth_png._inflate(raw, 99) is None
        assert bytes(depth_png._inflate(raw, 100)) == b"\0" * 100
