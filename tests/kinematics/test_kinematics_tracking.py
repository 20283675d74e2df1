"""Node correspondence across frames."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import KinematicsError
from artimodel.geometry import rotate_about_line
from artimodel.kinematics import track_nodes


def _plate_nodes(n_frames=30, noise=0.003, seed=0):
    rng = np.random.default_rng(seed)
    corners = np.array([[0, 0, 0], [0, 0, 0.8], [0.6, 0, 0], [0.6, 0, 0.8], [0.3, 0, 0.4]], float)
    ang = np.radians(np.linspace(0, 70, n_frames))
    truth = np.array([rotate_about_line(corners, [0, 0, 1], [0, 0, 0], t) for t in ang])
    return truth + rng.normal(scale=noise, size=truth.shape), rng


def test_shuffled_nodes_with_a_missing_one_keep_their_traces():
    truth, rng = _plate_nodes()
    frames, perms = [], []
    for f in range(len(truth)):
        perm = rng.permutation(5)
        p = truth[f][perm]
        if f == 10:  # node perm[0] not detected in frame 10
            p = p[1:]
            missing = perm[0]
        frames.append(p)
        perms.append(perm)
    traces = track_nodes(frames)
    assert traces.shape == (30, 5, 3)
    assert np.isnan(traces[:, :, 0]).sum() == 1
    # each track follows one true node in every frame
    for j in range(5):
        seen = ~np.isnan(traces[:, j, 0])
        d = np.linalg.norm(traces[seen, j][:, None, :] - truth[seen], axis=2)
        owner = np.argmin(d, axis=1)
        assert len(set(owner.tolist())) == 1
    gap = np.nonzero(np.isnan(traces[10, :, 0]))[0][0]
    assert np.linalg.norm(traces[0, gap] - truth[0, missing]) < 0.02


def test_gate_starts_new_track_for_far_node_and_empty_frames():
    frames = [np.array([[0.0, 0, 0]]), np.zeros((0, 3)), np.array([[0.01, 0, 0], [5.0, 5, 5]])]
    traces = track_nodes(frames, max_distance_m=0.1)
    assert traces.shape == (3, 2, 3)
    assert np.isnan(traces[1]).all()
    assert np.allclose(traces[2, 0], [0.01, 0, 0]) and np.allclose(traces[2, 1], [5, 5, 5])


def test_bad_input():
    with pytest.raises(KinematicsError, match=r"frame 1 with shape \(n_nodes, 3\)"):
        track_nodes([np.zeros((2, 3)), np.zeros((2, 2))])
    with pytest.raises(KinematicsError, match="at least one frame"):
        track_nodes([])
