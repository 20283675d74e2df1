"""Hidden and in-place points against a depth image with known geometry."""

import numpy as np
import pytest

from artimodel.errors import InputError
from artimodel.kinematics.visibility import (
    HIDE_MARGIN_M,
    DepthView,
    hidden_mask,
    in_place_mask,
)
from artimodel.types import Intrinsics

INTR = Intrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)


def _look_down_x():
    """A camera at (0, 0, 1) looking along world +x (image x = -world y, image y = -world z)."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = [0.0, 0.0, 1.0]
    return T


def _wall_view(dist=2.0, hole=False):
    """A wall at ``dist`` metres in front of the camera; with ``hole`` no return in the image's
    left half (columns < 32)."""
    depth = np.full((INTR.height, INTR.width), dist)
    if hole:
        depth[:, :32] = 0.0
    return DepthView(depth, INTR, _look_down_x())


def test_points_before_on_and_behind_a_wall():
    view = _wall_view(2.0)
    # on the optical axis (world y = 0, z = 1), at depths 1.5 (before), 2.0 (on), 2.5 (behind)
    pts = np.array([[1.5, 0.0, 1.0], [2.0, 0.0, 1.0], [2.5, 0.0, 1.0]])
    assert hidden_mask(view, pts).tolist() == [False, False, True]
    assert in_place_mask(view, pts).tolist() == [False, True, False]


def test_margin_is_the_sensor_noise_allowance():
    view = _wall_view(2.0)
    inside = 0.5 * HIDE_MARGIN_M
    pts = np.array([[2.0 + inside, 0.0, 1.0], [2.0 - inside, 0.0, 1.0]])
    assert not hidden_mask(view, pts).any()
    assert in_place_mask(view, pts).all()
    assert hidden_mask(view, pts, margin_m=0.1 * inside).tolist() == [True, False]
    assert not in_place_mask(view, pts, margin_m=0.1 * inside).any()


def test_out_of_view_behind_the_camera_and_no_return_are_hidden():
    view = _wall_view(2.0, hole=True)
    pts = np.array(
        [
            [2.0, 5.0, 1.0],  # far to the side: outside the image
            [-1.0, 0.0, 1.0],  # behind the camera
            [2.0, 0.5, 1.0],  # world +y is image left: the half without returns
            [2.0, -0.5, 1.0],  # image right: the wall, on it
        ]
    )
    assert hidden_mask(view, pts).tolist() == [True, True, True, False]
    assert in_place_mask(view, pts).tolist() == [False, False, False, True]


def test_a_depth_image_that_does_not_match_the_intrinsics_is_refused():
    with pytest.raises(InputError, match=r"Expected a depth image of 48 x 64 px"):
        DepthView(np.zeros((10, 10)), INTR, np.eye(4))
    with pytest.raises(InputError, match=r"Expected T_cam2world as a finite 4 x 4"):
        DepthView(np.zeros((48, 64)), INTR, np.eye(3))
