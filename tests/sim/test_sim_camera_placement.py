"""Camera placement (``place_camera``): the framed mount, and the near one that brings the camera
towards a small object while its swept volume stays in view and the camera clear of the arm."""

import numpy as np
import pytest

pytest.importorskip("pybullet")

from artimodel.errors import SimulationError
from artimodel.io import load_recording
from artimodel.sim import make_world, render_frame, simulate_recording
from artimodel.sim.recorder import (
    ARM_CLEARANCE_M,
    MIN_RANGE_M,
    _approach,
    _arm_points,
    _in_view,
    _visible_link_pixels,
    place_camera,
)


@pytest.fixture(scope="module")
def tap():
    w = make_world("tap")
    yield w
    w.close()


def _distance(world, cam) -> float:
    corners = world.swept_points()
    centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
    return float(np.linalg.norm(cam.T_cam2world[:3, 3] - centre))


def test_near_camera_sees_a_small_object_from_near(tap):
    """The tap sweeps 0.3 m. The framed mount sees it from 2.0 m (Kinect noise 6 mm, depth steps
    11 mm there); the near one from about 1 m, with every swept corner in view at least
    MIN_RANGE_M deep, and its lever covers several times the pixels."""
    framed, near = place_camera(tap), place_camera(tap, "near")
    assert _distance(tap, framed) > 1.8
    assert _distance(tap, near) < 1.2
    assert _in_view(near, tap.swept_points(), MIN_RANGE_M)
    assert _visible_link_pixels(tap, near, 1)[0] > 3 * _visible_link_pixels(tap, framed, 1)[0]


def test_the_approach_stops_short_of_the_arm(tap):
    """An arm point on the line of sight 1.5 m from the tap's centre: the eye stops at least
    ARM_CLEARANCE_M before it (without it, it comes to about 1 m)."""
    framed = place_camera(tap)
    corners = tap.swept_points()
    centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
    ray = framed.T_cam2world[:3, 3] - centre
    ray /= np.linalg.norm(ray)
    free = _approach(framed, corners, centre, np.zeros((0, 3)))
    blocked = _approach(framed, corners, centre, (centre + 1.5 * ray)[None])
    assert _distance(tap, free) < 1.2
    assert 1.5 + ARM_CLEARANCE_M <= _distance(tap, blocked) < 1.5 + ARM_CLEARANCE_M + 0.05 + 1e-9


def test_near_camera_leaves_the_object_and_the_arm_as_they_were(tap):
    state0, arm0 = tap.object_state()[0].copy(), tap.arm_state()[0].copy()
    place_camera(tap, "near")
    np.testing.assert_allclose(tap.object_state()[0], state0)
    np.testing.assert_allclose(tap.arm_state()[0], arm0)


def test_near_camera_keeps_the_framed_mount_of_an_object_that_fills_the_view():
    """The car door's swept volume fills the framed view: no step towards it keeps it in view."""
    w = make_world("car_door")
    try:
        np.testing.assert_array_equal(
            place_camera(w, "near").T_cam2world, place_camera(w).T_cam2world
        )
    finally:
        w.close()


def test_unknown_camera_placement_is_refused(tap):
    with pytest.raises(SimulationError, match="Expected camera one of .*'near'.*got 'close'"):
        place_camera(tap, "close")


def test_recording_and_new_frames_share_the_near_camera(tmp_path):
    out = tmp_path / "tap"
    simulate_recording("tap", out, frames=2, demos=1, seed=0, demo_duration_s=3.0, camera="near")
    T_rec = load_recording(out).meta.T_cam2world
    _depth, _intr, T_new, _mask, _q = render_frame("tap", [0.3], noise="none", camera="near")
    np.testing.assert_allclose(T_new, T_rec, atol=1e-12)
    w = make_world("tap")
    try:
        assert not np.allclose(T_rec, place_camera(w).T_cam2world)
    finally:
        w.close()


def test_arm_points_follow_the_arm_from_its_base_to_the_wrist(tap):
    from artimodel.sim.world import EE_LINK

    q = tap.ik_to_handle(0.0)
    pts = _arm_points(tap, q)
    np.testing.assert_allclose(pts[0], tap.pb.getBasePositionAndOrientation(tap.robot)[0])
    np.testing.assert_allclose(pts[-1], tap.pb.getLinkState(tap.robot, EE_LINK)[4])
    assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 0.02 + 1e-9
