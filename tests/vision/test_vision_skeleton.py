"""Line skeleton and topology (paper 2.1.2-2.1.3) on synthetic Kinect frames."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from artimodel.errors import InputError, VisionError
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


def _tall_box(seed: int = 0):
    """A closed tall cabinet: a 0.22 x 0.18 x 0.8 m box standing on the floor, Kinect-rendered."""
    c = np.array([0.0, 0.0, 0.45])
    surf = sy.plate_surface(c, (1.0, 0, 0), (0, 0, 1.0), 0.22, 0.8, thickness=0.18, spacing=0.004)
    ends = np.array([c - [0, 0, 0.4], c + [0, 0, 0.4]])
    cam = sy.look_at([1.2, -1.4, 1.3], [0.0, 0.0, 0.45])
    pts, _ = sy.synthetic_cloud(
        sy.SyntheticShape(surf, ends, np.zeros((0, 3))), cam, rng=np.random.default_rng(seed)
    )
    return pts, ends, cam[:3, 3]


def test_fat_bar_without_a_coherent_field_falls_back_to_its_long_axis():
    # A real closed tall cabinet's tube field scatters (median coherence ~0.25 on its ~70
    # seeds); a coherence threshold no point reaches stands in for it here
    pts, ends, eye = _tall_box()
    strict = SkeletonParams(min_coherence=1.0)
    with pytest.raises(VisionError, match="No line found"):
        extract_skeleton(pts, replace(strict, bar_fraction=None), [0, 0, 1], eye)
    res = extract_skeleton(pts, strict, base_normal=[0, 0, 1], view_point=eye)
    sk = res.skeleton
    assert len(sk.lines) == 1 and sk.n_roots == 2 and sk.n_links == 0
    d = sk.lines[0][1] - sk.lines[0][0]
    assert np.degrees(np.arccos(abs(d[2]) / np.linalg.norm(d))) < 5.0  # along the long axis
    assert 0.7 <= np.linalg.norm(d) <= 0.85
    # roots at the box's two ends (they lie on the seen faces, within a half-width of its axis)
    assert _match_error(_nodes(sk, "root"), ends) < 0.1
    assert res.field.scale.compact and res.field.scale.plane_like


def test_bar_fallback_spares_branching_tubes():
    # an L of thin tubes (r far below a quarter of its second extent) keeps its error
    shape = sy.l_shape()
    pts = _cloud(shape, seed=1)
    with pytest.raises(VisionError, match="No line found"):
        extract_skeleton(pts, SkeletonParams(min_coherence=1.0))


def test_bar_fraction_is_validated():
    with pytest.raises(InputError, match="bar_fraction"):
        SkeletonParams(bar_fraction=-1.0)
