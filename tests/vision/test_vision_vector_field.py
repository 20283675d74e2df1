"""Vector field (paper 2.1.1) on synthetic Kinect frames with analytic ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import InputError, VisionError
from artimodel.vision import FieldParams, compute_vector_field, estimate_scale
from artimodel.vision import synthetic as sy

CAM_TUBE = sy.look_at([0.3, -1.3, 1.2], [0.0, 0.0, 0.55])
CAM_DOOR = sy.look_at([0.4, -1.8, 1.3], [0.0, 0.0, 0.75])


def _angles_deg(field, axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.degrees(np.arccos(np.clip(np.abs(field @ axis), 0.0, 1.0)))


@pytest.fixture(scope="module")
def tube_cloud():
    shape = sy.tube(0.6, 0.02, center=(0.0, 0.0, 0.55), direction=(1.0, 0.3, 0.2))
    pts, _ = sy.synthetic_cloud(shape, CAM_TUBE, rng=np.random.default_rng(3))
    axis = shape.axes[0][1] - shape.axes[0][0]
    return pts, axis


@pytest.fixture(scope="module")
def door_cloud():
    pts, _ = sy.synthetic_cloud(sy.door_plate(), CAM_DOOR, rng=np.random.default_rng(4))
    return pts


@pytest.mark.parametrize("method", ["cutting_plane", "rosa"])
def test_tube_field_follows_axis(tube_cloud, method):
    pts, axis = tube_cloud
    vf = compute_vector_field(pts, FieldParams(method=method))
    assert not vf.scale.plane_like
    err = _angles_deg(vf.smoothed, axis)
    assert np.median(err) <= 5.0, f"{method}: median {np.median(err):.1f} deg"


def test_known_trap_small_neighbourhood_fails(tube_cloud):
    """A ball of 0.6 r (about the 30 nearest points) is a flat patch: near-random directions."""
    pts, axis = tube_cloud
    vf = compute_vector_field(pts, FieldParams(ball_factor=0.6))
    assert np.median(_angles_deg(vf.directions, axis)) > 25.0


def test_plate_field_follows_long_medial_axis(door_cloud):
    vf = compute_vector_field(door_cloud)
    assert vf.scale.plane_like
    assert np.median(_angles_deg(vf.smoothed, [1.0, 0.0, 0.0])) <= 5.0


@pytest.mark.parametrize("radius", [0.01, 0.02, 0.04])
def test_scale_is_the_tube_radius(radius):
    shape = sy.tube(0.5, radius, center=(0.0, 0.0, 0.55), direction=(1.0, 0.2, 0.1))
    pts, _ = sy.synthetic_cloud(shape, CAM_TUBE, rng=np.random.default_rng(5))
    scale = estimate_scale(pts)
    assert 0.75 * radius <= scale.radius_m <= 1.35 * radius
    assert not scale.plane_like


def test_field_is_oriented_by_base_normal(tube_cloud):
    pts, _ = tube_cloud
    up = np.array([0.0, 0.0, 1.0])
    vf = compute_vector_field(pts, base_normal=up)
    d = vf.smoothed @ up
    assert np.all(d[np.abs(d) > 0.1] > 0)


def test_bad_parameters_and_inputs():
    with pytest.raises(InputError, match="field method"):
        FieldParams(method="magic")
    with pytest.raises(InputError, match="positive ball_factor"):
        FieldParams(ball_factor=0.0)
    with pytest.raises(VisionError, match="at least 20 points"):
        compute_vector_field(np.zeros((5, 3)))
    with pytest.raises(InputError, match=r"shape \(n_points, 3\)"):
        compute_vector_field(np.zeros((30, 2)))


def test_forced_box_runs_along_the_long_axis():
    # a 0.22 x 0.18 x 0.8 m box, evenly sampled on its faces: as a box its field is its long axis
    surf = sy.plate_surface(
        (0, 0, 0.45), (1.0, 0, 0), (0, 0, 1.0), 0.22, 0.8, thickness=0.18, spacing=0.01
    )
    vf = compute_vector_field(surf, FieldParams(box=True, box_axis="long"), base_normal=[0, 0, 1])
    assert vf.scale.compact and vf.scale.plane_like
    assert np.all(vf.coherence == 1.0)
    assert np.all(np.abs(vf.smoothed[:, 2]) > np.cos(np.radians(2.0)))
    with pytest.raises(InputError, match="box"):
        FieldParams(box="yes")
