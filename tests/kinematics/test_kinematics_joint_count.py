"""DIF of eq. (3), single vs multi joint, hierarchical fitting of a two-link chain."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _kinsynth import two_link_traces

from artimodel.errors import KinematicsError
from artimodel.geometry import axis_angle_error, line_to_line_distance, rotate_about_line
from artimodel.kinematics import (
    analyse_traces,
    dif_cost,
    estimate_joint_count,
    fit_joints_from_traces,
)
from artimodel.types import JointType


def test_dif_is_eq3_exactly():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(6, 4, 3))
    dif = dif_cost(t, base=1)
    E = np.linalg.norm(t - t[:, 1:2], axis=2)
    for j in range(1, 6):
        expect = sum(abs(E[j, i] - E[j - 1, i]) / E[j - 1, i] for i in (0, 2, 3))
        assert dif[j] == pytest.approx(expect, rel=1e-12)
    assert dif[0] == 0.0
    # scale-free
    assert np.allclose(dif_cost(10.0 * t, base=1), dif)
    t[3, 2] = np.nan  # missing node: its terms are left out
    assert np.isfinite(dif_cost(t, base=1)).all()
    with pytest.raises(KinematicsError, match="base node index"):
        dif_cost(t, base=7)


def _door_traces(seed=0, n_frames=30, scale=1.0):
    rng = np.random.default_rng(seed)
    nodes = np.array([[0, 0, 0], [0, 0, 0.8], [0.6, 0, 0], [0.6, 0, 0.8], [0.3, 0, 0.4]], float)
    ang = np.radians(np.linspace(0, 70, n_frames))
    tr = np.array([rotate_about_line(nodes, [0, 0, 1], [0, 0, 0], a) for a in ang])
    return scale * (tr + rng.normal(scale=0.003, size=tr.shape))


@pytest.mark.parametrize("scale", [0.1, 1.0, 10.0])
def test_single_joint_door_at_any_scale(scale):
    res = estimate_joint_count(_door_traces(scale=scale))
    assert res.n_joints == 1 and not res.multi_joint
    assert set(res.static.tolist()) == {0, 1}  # the hinge nodes


def test_two_link_chain_is_multi_joint_and_dif_jumps_when_second_joint_moves():
    traces, truth, states = two_link_traces(np.random.default_rng(1), n_frames=60, noise_m=0.0015)
    res = estimate_joint_count(traces)
    assert res.n_joints == 2 and res.multi_joint
    assert res.base == 0  # the node on the first axis
    # noise-free, as in the paper's Fig. 4: with the base on axis 0, joint 0 keeps every distance
    # to the base (DIF = 0) and DIF jumps when joint 1 starts to move
    clean, _, _ = two_link_traces(np.random.default_rng(1), n_frames=12, noise_m=0.0)
    dif = dif_cost(clean, base=0)
    assert np.all(dif[1:6] < 1e-9)
    assert np.all(dif[7:] > 0.01)


def test_two_link_chain_joints_hierarchically():
    errs = []
    for seed in range(6):
        traces, truth, states = two_link_traces(
            np.random.default_rng(seed), n_frames=60, noise_m=0.0015
        )
        an = analyse_traces(traces)
        assert [j.type for j in an.joints] == [JointType.REVOLUTE, JointType.REVOLUTE]
        assert [j.parent for j in an.joints] == [-1, 0]
        assert sorted(an.links[0].tolist()) == [1, 2] and sorted(an.links[1].tolist()) == [3, 4]
        for j, (a, o), s in zip(an.joints, truth, states.T, strict=True):
            errs.append(math.degrees(axis_angle_error(a, j.axis)))
            assert line_to_line_distance(a, o, j.axis, j.origin) < 0.01
            assert j.upper - j.lower == pytest.approx(np.ptp(s), abs=math.radians(3))
        assert an.frame_states.shape == (60, 2)
    assert np.median(errs) < 2.0
    assert max(errs) < 5.0
    joints = fit_joints_from_traces(traces)
    assert len(joints) == 2


def test_static_traces_have_no_joint():
    rng = np.random.default_rng(0)
    t = np.tile(rng.normal(size=(1, 4, 3)), (10, 1, 1)) + rng.normal(scale=1e-3, size=(10, 4, 3))
    assert estimate_joint_count(t).n_joints == 0
    with pytest.raises(KinematicsError, match=r"\(n_frames, n_tracks, 3\)"):
        estimate_joint_count(np.zeros((5, 3)))
    with pytest.raises(KinematicsError, match="at least one track seen"):
        estimate_joint_count(np.full((5, 2, 3), np.nan))


def test_child_seen_only_while_parent_rests_gets_the_right_parent():
    # the child link's nodes appear only in the second half, when joint 0 no longer moves: base
    # and joint 0 explain their motion equally; the joint sits on its parent link (the elbow)
    traces, truth, _ = two_link_traces(np.random.default_rng(4), n_frames=60, noise_m=0.0015)
    traces[:30, 3:] = np.nan
    an = analyse_traces(traces, min_presence=0.4)
    assert an.count.n_joints == 2
    assert an.joints[1].parent == 0
    (a1, o1) = truth[1]
    assert math.degrees(axis_angle_error(a1, an.joints[1].axis)) < 5.0
    assert line_to_line_distance(a1, o1, an.joints[1].axis, an.joints[1].origin) < 0.02
