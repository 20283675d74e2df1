"""The backdrop rule of the background planes: a wall the camera sees only in part (narrower
than ``background_extent_m``) behind the object is background whatever the view; an object's
panel, which has the wall and floor behind it, is not."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from artimodel.errors import InputError
from artimodel.geometry import points_from_depth
from artimodel.vision import SegmentationParams, object_cloud_from_depth, object_cloud_from_points
from artimodel.vision import synthetic as sy
from artimodel.vision.segmentation import _background_reason

WALL_Y = 1.0

# Camera low and to the side of a small object, 0.45 m from the wall and looking along it (as
# the simulated side-mount tap: 1.0 m high, 0.8 m from the tap): it sees 1.85 m of the wall.
SIDE_CAM = sy.look_at([0.7, 0.55, 1.0], [0.0, 0.65, 0.15])
# Camera facing a door that hides most of the wall: 1.38 m of the wall seen around it.
FRONT_CAM = sy.look_at([0.5, -0.2, 1.2], [-0.2, 0.65, 0.5])


def _render(obj_surface, T, seed):
    """Kinect-noised frame of an object before a floor (z = 0) and a wall (y = WALL_Y; the
    floor stops at the wall: the renderer's point samples leave gaps at close range through
    which a floor behind the wall would show, which a real wall hides). Returns the scene
    points, the depth image and which points are the object's (within 1.5 cm of its
    surface)."""
    bg = sy.floor_and_wall(floor_z=0.0, wall_y=WALL_Y, half=2.5, spacing=0.006)
    bg = bg[bg[:, 1] <= WALL_Y + 1e-9]
    intr = sy.kinect_intrinsics()
    depth = sy.render_depth(np.vstack([obj_surface, bg]), intr, T)
    depth = sy.kinect_noise(depth, np.random.default_rng(seed))
    pts, _ = points_from_depth(depth, intr, T)
    d, _ = cKDTree(obj_surface).query(pts, distance_upper_bound=0.015)
    return pts, depth, intr, np.isfinite(d)


@pytest.fixture(scope="module")
def tap_scene():
    """A tap-like bent tube (2.5 cm radius, 35 cm high) standing on the floor 0.35 m in front
    of the wall, seen from the side."""
    shape = sy.l_shape(
        a=0.2, b=0.35, radius=0.025, elbow=(0.0, 0.65, 0.35), dir_a=(-1, 0, 0), dir_b=(0, 0, -1)
    )
    return _render(shape.surface, SIDE_CAM, 1)


def _door(width, thickness):
    """A car-door-like plate (width x 0.9 m with a window, centred on y = 0.65: 0.35 m in
    front of the wall) and a handle bar 3 cm in front of its face (y = 0.62)."""
    door = sy.door_plate(
        width=width, height=0.9, center=(-0.2, 0.65, 0.6), v_axis=(0, 0, 1), thickness=thickness
    )
    x1 = -0.2 + width / 2
    handle = sy.cylinder_surface([x1 - 0.15, 0.62, 0.45], [x1 - 0.05, 0.62, 0.45], 0.012)
    return np.vstack([door.surface, handle])


@pytest.fixture(scope="module")
def wide_door_scene():
    """A closed door 1.4 m wide (wider than backdrop_extent_m) seen from the side: once the
    wall and floor are removed (wider than background_extent_m), nothing but its handle is
    left off its plane (one face: the renderer's gaps between point samples would show a back
    face through it)."""
    return _render(_door(1.4, 0.0), SIDE_CAM, 2)


@pytest.fixture(scope="module")
def front_door_scene():
    """A 1.0 m door (4 cm thick: its back face hides the wall from the renderer's gaps)
    facing the camera, hiding most of the wall."""
    return _render(_door(1.0, 0.04), FRONT_CAM, 3)


def _wall_plane(oc):
    wall = [p for p in oc.planes if abs(p.normal[1]) > 0.99 and abs(abs(p.offset) - WALL_Y) < 0.02]
    assert len(wall) == 1
    return wall[0]


@pytest.mark.parametrize("method", ["image", "points"])
def test_partly_seen_wall_behind_a_small_object_is_background(tap_scene, method):
    pts, depth, intr, on_obj = tap_scene
    oc = object_cloud_from_depth(depth, intr, SIDE_CAM, method=method)
    assert on_obj[oc.input_mask].mean() > 0.95  # the object cloud is the tube, not the wall
    assert oc.input_mask[on_obj].mean() > 0.9  # and holds most of it
    wall = _wall_plane(oc)
    # seen narrower than background_extent_m: removed by the backdrop rule, not the width rule
    assert wall.removed and SegmentationParams().backdrop_extent_m < wall.extent_m < 2.0
    assert wall.reason.startswith("backdrop")


def test_without_the_backdrop_rule_the_wall_is_the_object(tap_scene):
    """The failure the rule fixes (the rule off: backdrop_extent_m = background_extent_m; or
    the points path without the camera position, which the rule needs)."""
    pts, depth, intr, on_obj = tap_scene
    off = SegmentationParams(backdrop_extent_m=2.0)
    for oc in (
        object_cloud_from_depth(depth, intr, SIDE_CAM, params=off, method="image"),
        object_cloud_from_points(pts),
    ):
        assert not _wall_plane(oc).removed
        assert on_obj[oc.input_mask].mean() < 0.5
    with pytest.raises(InputError, match="positive backdrop_extent_m"):
        SegmentationParams(backdrop_extent_m=0.0)


@pytest.mark.parametrize("method", ["image", "points"])
def test_a_wide_closed_door_is_not_a_backdrop(wide_door_scene, method):
    """Among the points left when its plane is found the door has only its handle in front of
    it; the frame's wall and floor behind it keep it (the rule weighs the whole frame)."""
    pts, depth, intr, on_obj = wide_door_scene
    oc = object_cloud_from_depth(depth, intr, SIDE_CAM, method=method)
    door = [p for p in oc.planes if abs(p.normal[1]) > 0.99 and abs(abs(p.offset) - 0.65) < 0.02]
    assert door and door[0].extent_m > SegmentationParams().backdrop_extent_m
    assert not door[0].removed
    assert oc.input_mask[on_obj].mean() > 0.95
    assert on_obj[oc.input_mask].mean() > 0.99


@pytest.mark.parametrize("method", ["image", "points"])
def test_wall_around_a_door_is_background_and_the_door_stays(front_door_scene, method):
    pts, depth, intr, on_obj = front_door_scene
    oc = object_cloud_from_depth(depth, intr, FRONT_CAM, method=method)
    wall = _wall_plane(oc)
    assert wall.removed and wall.reason.startswith("backdrop")
    assert oc.input_mask[on_obj].mean() > 0.95
    assert on_obj[oc.input_mask].mean() > 0.99


@pytest.mark.parametrize(
    ("extent", "horizontal", "front_share", "camera_y", "weighted", "expected"),
    [
        (1.85, False, 1.0, -1.0, False, "backdrop"),  # the wall behind everything
        (1.85, False, 0.85, -1.0, False, ""),  # 15 % of the frame behind it: kept
        (1.85, False, 0.85, -1.0, True, "backdrop"),  # ... unless those weigh little
        (1.85, False, 0.0, 1.0, False, "backdrop"),  # the camera on the other side
        (1.1, False, 1.0, -1.0, False, ""),  # narrower than backdrop_extent_m: a panel
        (1.85, False, 1.0, None, False, ""),  # no camera position: no side to tell
        (1.85, False, 1.0, 0.01, False, ""),  # camera within plane_distance_m of the plane
        (2.1, False, 0.0, None, False, "patch"),  # wider than background_extent_m: always
        (1.85, True, 1.0, -1.0, False, ""),  # horizontal: only the supporting-plane rule
    ],
)
def test_background_reason_rules(extent, horizontal, front_share, camera_y, weighted, expected):
    """The plane y = 0 and a frame of 1000 points: 200 on it, of the 800 others the share
    ``front_share`` at y = -0.3 (the side of a camera at y < 0) and the rest at y = +0.3;
    ``weighted``: the points at y = +0.3 weigh 1/4."""
    n_front = int(round(800 * front_share))
    y = np.r_[np.zeros(200), np.full(n_front, -0.3), np.full(800 - n_front, 0.3)]
    scene = np.column_stack([np.zeros_like(y), y, np.zeros_like(y)])
    w = np.r_[np.ones(200 + n_front), np.full(800 - n_front, 0.25)] if weighted else None
    normal = np.array([0.0, 1.0, 0.0])
    got = _background_reason(
        extent,
        horizontal,
        np.abs(y) <= 0.02,
        y,
        1.0,  # the normal is up for a horizontal plane: the points at y = -0.3 are below it
        SegmentationParams(),
        None,
        plane=(normal, 0.0),
        view_point=None if camera_y is None else np.array([0.0, camera_y, 1.0]),
        scene=scene,
        scene_weights=w,
    )
    assert got.startswith(expected) if expected else got == ""


@pytest.mark.parametrize(("frame_z", "expected"), [(0.5, "horizontal supporting"), (-0.5, "")])
def test_a_horizontal_plane_left_alone_is_decided_by_the_frame(frame_z, expected):
    """A horizontal plane (z = 0) holding every point left (the floor once the wall is gone;
    before, it was kept and became the object): background when the frame's other points
    (the planes removed before) lie above it, kept when they lie below it."""
    left = np.column_stack([np.linspace(0, 1, 300), np.zeros(300), np.zeros(300)])
    frame = np.vstack([left, np.column_stack([np.zeros(500), np.ones(500), np.full(500, frame_z)])])
    got = _background_reason(
        1.3,
        True,
        np.ones(300, dtype=bool),
        np.zeros(300),
        1.0,
        SegmentationParams(),
        plane=(np.array([0.0, 0.0, 1.0]), 0.0),
        scene=frame,
    )
    assert got.startswith(expected) if expected else got == ""
