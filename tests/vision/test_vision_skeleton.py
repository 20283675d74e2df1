"""Line skeleton and topology (paper 2.1.2-2.1.3) on synthetic Kinect frames."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import VisionError
from artimodel.geometry import rotation_about_axis
from artimodel.types import Skeleton
from artimodel.vision import SkeletonParams, extract_skeleton
from artimodel.vision import synthetic as sy

CAM = sy.look_at([0.3, -1.3, 1.2], [0.0, 0.0, 0.55])
CAM_DOOR = sy.look_at([0.4, -1.8, 1.3], [0.0, 0.0, 0.75])


def _cloud(shape, cam=CAM, seed=0):
    pts, _ = sy.synthetic_cloud(shape, cam, rng=np.random.default_rng(seed))
    return pts


def _nodes(sk: Skeleton, kind: str) -> np.ndarray:
    return sk.nodes[[k == kind for k in sk.node_kinds]].reshape(-1, 3)


def _match_error(found: np.ndarray, truth: np.ndarray) -> float:
    """Largest distance from a true node to its nearest found node (counts must match)."""
    assert len(found) == len(truth)
    return float(max(np.min(np.linalg.norm(found - t, axis=1)) for t in truth))


@pytest.fixture(scope="module")
def l_result():
    shape = sy.l_shape()
    pts = _cloud(shape, seed=1)
    return shape, pts, extract_skeleton(pts)


def test_tube_one_line_two_roots():
    shape = sy.tube(0.6, 0.02, center=(0.0, 0.0, 0.55), direction=(1.0, 0.3, 0.2))
    res = extract_skeleton(_cloud(shape, seed=2))
    sk = res.skeleton
    assert isinstance(sk, Skeleton)
    assert (len(sk.lines), sk.n_roots, sk.n_links) == (1, 2, 0)
    assert _match_error(_nodes(sk, "root"), shape.roots) <= 0.02
    assert sk.edges.tolist() == [[0, 1]]
    assert not sk.plane_like


def test_l_shape_two_lines_and_elbow(l_result):
    shape, _, res = l_result
    sk = res.skeleton
    assert (len(sk.lines), sk.n_roots, sk.n_links) == (2, 2, 1)
    assert _match_error(_nodes(sk, "link"), shape.links) <= 0.015
    assert _match_error(_nodes(sk, "root"), shape.roots) <= 0.02
    link = sk.node_kinds.index("link")
    assert sorted(link in e for e in sk.edges.tolist()) == [True, True]


def test_t_shape_three_roots_one_link():
    shape = sy.t_shape()
    sk = extract_skeleton(_cloud(shape, seed=3)).skeleton
    assert (sk.n_roots, sk.n_links) == (3, 1)
    assert _match_error(_nodes(sk, "link"), shape.links) <= 0.015
    assert _match_error(_nodes(sk, "root"), shape.roots) <= 0.02
    assert len(sk.edges) == 3


@pytest.mark.parametrize("window", [False, True])
def test_plate_one_line_two_roots(window):
    shape = sy.door_plate(window=window)
    sk = extract_skeleton(_cloud(shape, CAM_DOOR, seed=4)).skeleton
    assert sk.plane_like
    assert (len(sk.lines), sk.n_roots, sk.n_links) == (1, 2, 0)
    d = sk.lines[0, 1] - sk.lines[0, 0]
    assert np.degrees(np.arccos(abs(d[0]) / np.linalg.norm(d))) <= 5.0
    # ends at the plate's left and right edges, on the visible face (y = -0.02)
    assert np.allclose(np.sort(np.abs(sk.nodes[:, 0])), [0.5, 0.5], atol=0.02)
    assert np.all(np.abs(sk.nodes[:, 1] + 0.02) <= 0.01)
    if not window:  # the medial axis of the full plate is at mid height (z = 0.75)
        assert np.all(np.abs(sk.nodes[:, 2] - 0.75) <= 0.02)
    else:  # the cuts through the window centre on the panel below it
        assert np.all((sk.nodes[:, 2] > 0.55) & (sk.nodes[:, 2] < 0.75))


def test_rigid_motion_moves_skeleton_rigidly(l_result):
    _, pts, res = l_result
    R = rotation_about_axis([0.3, -0.5, 0.8], 0.7)
    t = np.array([0.4, -0.2, 0.3])
    moved = extract_skeleton(pts @ R.T + t).skeleton
    sk = res.skeleton
    assert sorted(moved.node_kinds) == sorted(sk.node_kinds)
    expected = sk.nodes @ R.T + t
    assert _match_error(moved.nodes, expected) <= 0.005


def test_intermediates_for_the_plots(l_result):
    _, _, res = l_result
    n = len(res.field.points)
    assert res.field.directions.shape == res.field.smoothed.shape == (n, 3)
    assert res.skeletal_points.shape == (n, 3) and res.labels.shape == (n,)
    assert set(np.unique(res.labels)) <= set(range(-1, len(res.lines)))
    assert set(res.timings) >= {"vector_field", "topology", "total"}


def test_no_line_in_a_blob():
    rng = np.random.default_rng(0)
    blob = rng.normal(size=(400, 3)) * 0.002
    with pytest.raises(VisionError, match="No line found|scale"):
        extract_skeleton(blob, SkeletonParams(min_cluster_fraction=0.9))


def test_skeleton_round_trips(l_result):
    sk = l_result[2].skeleton
    assert Skeleton.from_dict(sk.to_dict()) == sk
