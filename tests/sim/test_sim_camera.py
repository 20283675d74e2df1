"""Kinect v1 camera: intrinsics that reproject rendered depth onto the true surfaces, and the noise
model (axial sigma, quantisation, missing returns)."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from artimodel.geometry import points_from_depth
from artimodel.sim.camera import (
    KINECT_DEPTH_STEP,
    KinectCamera,
    apply_kinect_noise,
    kinect_sigma_z,
    look_at,
)


@pytest.fixture(scope="module")
def clean_frame():
    """A noise-free frame of the drawer (open 0.2 m) from a camera 1.6 m above the floor, so that
    floor and drawer lie 1 to 2 m away."""
    from artimodel.sim import make_world
    from artimodel.sim.recorder import label_mask

    world = make_world("drawer")
    try:
        world.set_object_state([0.2])
        cam = KinectCamera.looking_at([-0.2, 0.0, 1.5], [0.8, 0.0, 0.3])
        depth, seg = cam.render(world.pb)
        mask = label_mask(world, seg)
        joint = world.ground_truth_joints()[0]
        return depth, cam.intrinsics, cam.T_cam2world, mask, joint
    finally:
        world.close()


def test_look_at_is_an_optical_frame():
    T = look_at([0, 0, 1], [1, 0, 1])
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # z forward
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # x right
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # y down
    np.testing.assert_allclose(np.linalg.det(T[:3, :3]), 1.0)


def test_intrinsics_match_a_kinect_v1():
    cam = KinectCamera.looking_at([0, 0, 2], [1, 0, 0])
    intr = cam.intrinsics
    assert (intr.width, intr.height) == (640, 480)
    fov_h = 2 * np.degrees(np.arctan(intr.width / 2 / intr.fx))
    fov_v = 2 * np.degrees(np.arctan(intr.height / 2 / intr.fy))
    assert 56 < fov_h < 60 and 43 < fov_v < 47


def test_noise_free_depth_reprojects_onto_the_floor_and_the_drawer(clean_frame):
    depth, intr, T, mask, joint = clean_frame
    pts, pix = points_from_depth(depth, intr, T)
    labels = mask[pix[:, 0], pix[:, 1]]
    z = depth[pix[:, 0], pix[:, 1]]
    band = (z > 1.0) & (z < 2.0)
    floor = (labels == 0) & (pts[:, 2] < 0.3) & band
    assert floor.sum() > 5000
    assert np.median(np.abs(pts[floor, 2])) < 1e-3  # the floor is the plane z = 0
    # the drawer's front panel: the plane 0.01 m in front of the slide's reference (x = 0 of the
    # drawer frame, panel 0.02 m thick), moved 0.2 m along the axis
    drawer = (labels == 11) & band
    assert drawer.sum() > 2000
    face = joint.reference_point + joint.axis * (0.2 + 0.01 - 0.06)
    d = (pts[drawer] - face) @ joint.axis
    on_face = np.abs(d) < 0.005
    assert on_face.sum() > 500
    assert np.median(np.abs(d[on_face])) < 1e-3


@pytest.mark.parametrize("z", [1.0, 2.0])
def test_axial_noise_matches_the_published_model(z):
    cam = KinectCamera.looking_at([0, 0, 2], [1, 0, 0])
    depth = np.full((480, 640), z)
    noisy = apply_kinect_noise(depth, cam.intrinsics, np.random.default_rng(1))
    valid = noisy > 0
    assert valid.mean() > 0.95
    sigma = np.std(noisy[valid] - z)
    assert sigma == pytest.approx(kinect_sigma_z(z), rel=0.2)
    # depth values fall on the disparity grid: steps of about 2.85e-3 z^2
    levels = np.unique(np.round(noisy[valid], 9))
    step = np.median(np.diff(levels))
    assert step == pytest.approx(KINECT_DEPTH_STEP * z**2, rel=0.05)


def test_no_returns_out_of_range_and_at_grazing_angles():
    cam = KinectCamera.looking_at([0, 0, 2], [1, 0, 0])
    intr = cam.intrinsics
    rng = np.random.default_rng(2)
    far = apply_kinect_noise(np.full((480, 640), 5.0), intr, rng)
    assert not np.any(far > 0)
    # a plane seen at about 85 degrees from its normal: depth grows quickly along the rows
    v = np.arange(480)[:, None]
    ray_y = (v - intr.cy) / intr.fy
    # plane y = 0.1 + 0.0875 z (i.e. tilted 85 deg to the view axis): z = 0.1 / (ray_y - 0.0875)
    with np.errstate(divide="ignore"):
        z = np.where(ray_y > 0.15, 0.1 / (ray_y - 0.0875), 0.0)
    z = np.broadcast_to(z, (480, 640)).copy()
    z[(z < 0.6) | (z > 4.0)] = 0.0
    grazing = apply_kinect_noise(z, intr, rng)
    kept = (grazing > 0).sum() / max((z > 0).sum(), 1)
    frontal = apply_kinect_noise(np.full((480, 640), 1.5), intr, rng)
    assert kept < 0.5 * (frontal > 0).mean()


def test_depth_edges_lose_returns():
    cam = KinectCamera.looking_at([0, 0, 2], [1, 0, 0])
    depth = np.full((480, 640), 2.0)
    depth[:, 320:] = 1.0
    noisy = apply_kinect_noise(depth, cam.intrinsics, np.random.default_rng(3))
    edge = (noisy[:, 318:322] == 0).mean()
    inside = (noisy[:, 100:200] == 0).mean()
    assert edge > 0.3 > inside
