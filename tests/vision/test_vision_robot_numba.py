"""The numba kernels of the self-filter (vision/_numba_robot.py) give the numpy path's masks bit
for bit, and the numpy facts they rely on hold on this machine."""

from __future__ import annotations

import numpy as np
import pytest

import artimodel.vision.robot_filter as rf
from artimodel.vision import RobotModel, RobotPose, SelfFilterParams, robot_point_mask

kernels = rf.get_robot_kernels()
needs_numba = pytest.mark.skipif(
    kernels is None, reason="numba not importable or ARTIMODEL_NO_NUMBA=1"
)


@pytest.fixture(scope="module")
def kuka():
    return RobotModel.from_urdf("kuka_iiwa/model.urdf")


def _scene(kuka, seed: int):
    """The arm at a random pose, seen from a camera 2 m away: its surface samples with Kinect
    axial noise, points at 0-3 tolerances off its surface (the padding's edge), a plate touching
    its hand (the object hypothesis), points around it in its box and a far cloud."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.2, 1.2, 7)
    T_base = np.eye(4)
    T_base[:3, 3] = rng.uniform(-0.2, 0.2, 3)
    pose = RobotPose(kuka, q, T_base)
    Ts = kuka.link_transforms(q, T_base)
    surf = kuka.surface_points(q, T_base)
    nrm = np.vstack([kuka.link_normals[n] @ Ts[n][:3, :3].T for n in kuka.link_points])
    cam = surf.mean(axis=0) + 2.0 * np.array([np.cos(seed), np.sin(seed), 0.4])
    pick = rng.choice(len(surf), 2500, replace=False)
    p, n = surf[pick], nrm[pick]
    ray = (p - cam) / np.linalg.norm(p - cam, axis=1)[:, None]
    noisy = p + rng.normal(0, 0.004, len(p))[:, None] * ray
    edge = p + rng.uniform(0.0, 0.02, len(p))[:, None] * n * rng.choice([-1, 1], len(p))[:, None]
    hand = Ts["lbr_iiwa_link_7"][:3, 3]
    u, v = np.meshgrid(np.linspace(-0.06, 0.06, 40), np.linspace(-0.06, 0.06, 40))
    ax = Ts["lbr_iiwa_link_7"][:3, :3]
    plate = hand + 0.04 * ax[:, 0] + u.reshape(-1, 1) * ax[:, 1] + v.reshape(-1, 1) * ax[:, 2]
    plate += rng.normal(0, 0.002, plate.shape)
    lo, hi = surf.min(axis=0) - 0.05, surf.max(axis=0) + 0.05
    box = rng.uniform(lo, hi, (3000, 3))
    far = rng.uniform(-3, 3, (500, 3))
    pts = np.vstack([noisy, edge, plate, box, far])
    return pts[rng.permutation(len(pts))], pose, cam


PARAMS = [
    SelfFilterParams(),
    SelfFilterParams(object_radius_m=0.0),
    SelfFilterParams(margin_m=0.02, lateral_px=2.0, object_radius_m=0.03),
    # zero tolerances beside the ray: divisions by zero (nan / inf scores fail the test)
    SelfFilterParams(model_error_m=0.0, lateral_px=0.0),
]


def _both(monkeypatch, *args):
    monkeypatch.setattr(rf, "USE_NUMBA", False)
    ref = robot_point_mask(*args)
    monkeypatch.setattr(rf, "USE_NUMBA", True)
    got = robot_point_mask(*args)
    return ref, got


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("k", range(len(PARAMS)))
def test_robot_mask_numba_equals_numpy(monkeypatch, kuka, seed, k):
    pts, pose, cam = _scene(kuka, seed)
    for vp in (cam, None):
        ref, got = _both(monkeypatch, pts, pose, PARAMS[k], vp)
        assert got.dtype == bool and got.shape == (len(pts),)
        np.testing.assert_array_equal(got, ref)
        if k != 3:  # (zero lateral tolerance: nothing passes)
            assert 0 < ref.sum() < len(pts)  # the scene tests something
    # the few points of a silhouette call, and none at all
    for sl in (slice(0, 7), slice(0, 0)):
        ref, got = _both(monkeypatch, pts[sl], pose, PARAMS[k], cam)
        np.testing.assert_array_equal(got, ref)


@needs_numba
def test_object_hypothesis_is_exercised(monkeypatch, kuka):
    """The scenes reach the object hypothesis's plane fit and it changes the mask (so the
    equality above covers its kernels)."""
    pts, pose, cam = _scene(kuka, 1)
    with_h, _ = _both(monkeypatch, pts, pose, PARAMS[0], cam)
    without, _ = _both(monkeypatch, pts, pose, PARAMS[1], cam)
    assert (without & ~with_h).sum() >= 5


def test_no_numba_env_gives_numpy(monkeypatch):
    monkeypatch.setenv("ARTIMODEL_NO_NUMBA", "1")
    assert rf.get_robot_kernels() is None
    monkeypatch.setattr(rf, "USE_NUMBA", False)
    monkeypatch.delenv("ARTIMODEL_NO_NUMBA")
    assert rf.get_robot_kernels() is None


def test_numpy_facts_the_kernels_rely_on():
    """einsum("ij,ij->i") sums 3 products as (x0 y0 + x2 y2) + x1 y1, and a (m, 3) x (3, 3)
    matmul's rows do not depend on the other rows (the kernels transform every link's box
    points in one product per link, the numpy path only the untested ones)."""
    rng = np.random.default_rng(0)
    for m in (1, 2, 3, 5, 17, 1000):
        pn = rng.normal(size=(m, 6)) * rng.uniform(1e-3, 10)
        x = rng.normal(size=(m, 3)) - pn[:, :3]
        y = pn[:, 3:]  # strided, as the samples' normals
        for a, b in ((x, y), (x, x)):
            want = (a[:, 0] * b[:, 0] + a[:, 2] * b[:, 2]) + a[:, 1] * b[:, 1]
            np.testing.assert_array_equal(np.einsum("ij,ij->i", a, b), want)
    T = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R = np.eye(4)
    R[:3, :3] = T
    R = R[:3, :3]  # a strided view, as T_link2world[:3, :3]
    P = rng.normal(size=(2000, 3))
    full = P @ R
    for m in (1, 2, 3, 7, 64, 1000):
        idx = np.sort(rng.choice(len(P), m, replace=False))
        out = np.empty((m, 3))
        np.matmul(np.take(P, idx, axis=0), R, out=out)
        np.testing.assert_array_equal(out, full[idx])


@needs_numba
def test_simulated_frames_numba_equals_numpy(monkeypatch, kuka):
    """A simulated grasp frame (phone_arm at the grasp onset, every point): the same masks."""
    pytest.importorskip("pybullet")
    from artimodel.geometry import points_from_depth

    try:
        from artimodel.sim import render_frame

        depth, intr, T, _, q = render_frame("phone_arm", [0.0, 0.0], seed=0)
    except Exception as exc:  # someone else's module
        pytest.skip(f"simulator could not render phone_arm: {exc}")
    pts, _ = points_from_depth(depth, intr, T)
    pose = RobotPose(kuka, q)
    for vp in (T[:3, 3], None):
        ref, got = _both(monkeypatch, pts, pose, None, vp)
        np.testing.assert_array_equal(got, ref)
        assert ref.sum() > 1000


@needs_numba
@pytest.mark.parametrize("with_rays", [True, False])
def test_kernel_scores_equal_numpy_bit_for_bit(kuka, with_rays):
    """The kernels' normalised distances themselves (not only the decisions they make) are the
    numpy test's, float for float: every link, the cell's sample and its 6 neighbours."""
    pts, pose, cam = _scene(kuka, 5)
    links = rf._links(kuka)
    Ts, pa = rf._pose_arrays(pose, links)
    params = SelfFilterParams()
    t_pad = 0.6 * kuka.sample_spacing
    rays_w = (pts - cam) / np.linalg.norm(pts - cam, axis=1)[:, None] if with_rays else None
    a, lat = params.tolerances(np.linalg.norm(pts - cam, axis=1))
    if not with_rays:
        a = lat = np.full(len(pts), params.margin_m)
    st = rf._stacked(links)
    g = st["grid"]
    for k, link in enumerate(links):
        R, t = Ts[link.name][:3, :3], Ts[link.name][:3, 3]
        local = (pts - t) @ R
        rays_l = rays_w @ R if with_rays else np.zeros((0, 3))
        seg = np.zeros(len(links) + 1, dtype=np.int64)
        seg[k + 1 :] = len(pts)
        best = kernels.best_over_links(
            np.arange(len(pts)),
            len(pts),
            local,
            rays_l,
            np.arange(len(pts)),
            seg,
            a,
            lat,
            g[0],
            g[1],
            *g[3:],
            t_pad,
        )
        idx, _, q, _, _ = rf._test_link(
            local, rays_l if with_rays else None, a, lat, link, t_pad, neighbours=True
        )
        assert len(idx) > 100
        np.testing.assert_array_equal(best[idx], q)
        outside = np.ones(len(pts), dtype=bool)
        outside[idx] = False
        assert np.all(np.isinf(best[outside]))
