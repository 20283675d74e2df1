"""DIF of eq. (3), single vs multi joint, hierarchical fitting of a two-link chain."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _kinsynth import two_link_traces, unit

from artimodel.errors import KinematicsError
from artimodel.geometry import axis_angle_error, line_to_line_distance, rotate_about_line
from artimodel.kinematics import (
    analyse_traces,
    dif_cost,
    estimate_joint_count,
    fit_joints_from_traces,
)
from artimodel.kinematics.joint_count import motion_agreement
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


# --- several skeleton nodes on one link: nodes slide along the link from frame to frame --------


def _cos_profile(n, travel):
    return travel * 0.5 * (1 - np.cos(np.linspace(0, np.pi, n)))


def _sliding_drawer(rng, n_frames=20, travel=0.35, slide_m=0.05, along_slide=True):
    """Two nodes of one drawer, each sliding independently by +-slide_m along the drawer line
    (the slide direction, or the front edge across it) every frame; 2 mm noise."""
    d = unit(rng.normal(size=3))
    front = unit(np.cross(d, rng.normal(size=3)))
    line = d if along_slide else front
    start = rng.uniform(-1, 1, 3)
    nodes = np.array([start, start + 0.4 * front + 0.1 * d])
    s = _cos_profile(n_frames, travel)
    tr = nodes[None] + s[:, None, None] * d
    tr = tr + rng.uniform(-slide_m, slide_m, size=(n_frames, 2, 1)) * line
    return tr + rng.normal(scale=0.002, size=tr.shape), d


@pytest.mark.parametrize(("along_slide", "slide_m"), [(True, 0.05), (False, 0.02)])
def test_two_sliding_nodes_on_one_drawer_are_one_joint(along_slide, slide_m):
    # +-5 cm along the slide: before the same-joint rule, 3 of these 4 seeds gave 2 joints
    for seed in range(4):
        traces, d = _sliding_drawer(
            np.random.default_rng(seed), along_slide=along_slide, slide_m=slide_m
        )
        an = analyse_traces(traces)
        assert an.count.n_joints == 1, (seed, [j.type for j in an.joints])
        assert an.joints[0].type is JointType.PRISMATIC
        assert sorted(an.links[0].tolist()) == [0, 1]
        assert math.degrees(axis_angle_error(d, an.joints[0].axis)) < 5.0


def test_two_drawers_opened_one_after_the_other_stay_two_joints():
    # parallel slides of one cabinet, the second opened when the first has stopped: the axes agree
    # but the motions do not (motion_agreement ~0), so they are two joints
    rng = np.random.default_rng(3)
    d = unit([1.0, 0.2, 0.0])
    n = 30
    s = np.column_stack(
        [np.r_[_cos_profile(15, 0.3), np.full(15, 0.3)], np.r_[np.zeros(15), _cos_profile(15, 0.3)]]
    )
    base = np.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    drawers = np.array([[0.0, 0.0, 0.5], [0.0, 0.5, 0.5], [0.0, 0.0, 0.2], [0.0, 0.5, 0.2]])
    link = [0, 0, 1, 1]
    tr = np.zeros((n, 6, 3))
    tr[:, :2] = base
    for i, p in enumerate(drawers):
        tr[:, 2 + i] = p + (s[:, link[i], None] + rng.uniform(-0.05, 0.05, (n, 1))) * d
    tr += rng.normal(scale=0.002, size=tr.shape)
    an = analyse_traces(tr)
    assert an.count.n_joints == 2
    assert [j.type for j in an.joints] == [JointType.PRISMATIC] * 2
    assert sorted(sorted(x.tolist()) for x in an.links) == [[2, 3], [4, 5]]
    # the motion agreement is what keeps them apart (same type, parallel axes)
    assert analyse_traces(tr, merge_agreement=-1.0).count.n_joints == 1


def _parallel_chain(rng, n_frames=20, slide_m=0.02):
    """Two-link arm with parallel vertical axes 0.36 m apart (as phone_arm): joint 0 moves, then
    joint 1; nodes slide by +-slide_m along their link. Nodes: 0 base (on axis 0), 1 elbow (on
    axis 1), 2 mid link 1, 3 mid link 2, 4 tip."""
    a = np.array([0.0, 0.0, 1.0])
    o0 = np.array([1.0, -0.2, 0.45])
    o1 = o0 + np.array([0.0, 0.36, 0.0])
    e = unit(o1 - o0)
    nodes0 = np.array([o0, o1, o0 + 0.18 * e, o1 + 0.15 * e, o1 + 0.3 * e + [0, 0, 0.03]])
    link_dir = [a, e, e, e, e]
    half = n_frames // 2
    s0 = np.r_[_cos_profile(half, np.radians(70)), np.full(n_frames - half, np.radians(70))]
    s1 = np.r_[np.zeros(half), _cos_profile(n_frames - half, np.radians(70))]
    traces = np.zeros((n_frames, 5, 3))
    for f in range(n_frames):
        p = nodes0 + rng.uniform(-slide_m, slide_m, (5, 1)) * np.array(link_dir)
        p[1] = nodes0[1]  # the elbow node stays on axis 1
        p[3:] = rotate_about_line(p[3:], a, o1, s1[f])
        p[1:] = rotate_about_line(p[1:], a, o0, s0[f])
        traces[f] = p
    traces += rng.normal(scale=0.002, size=traces.shape)
    return traces, [(a, o0), (a, o1)]


def test_chain_with_parallel_axes_is_two_joints():
    for seed in range(4):
        traces, truth = _parallel_chain(np.random.default_rng(seed))
        an = analyse_traces(traces)
        assert an.count.n_joints == 2, seed
        assert [j.type for j in an.joints] == [JointType.REVOLUTE] * 2
        assert [j.parent for j in an.joints] == [-1, 0]
        for j, (a, o) in zip(an.joints, truth, strict=True):
            assert math.degrees(axis_angle_error(a, j.axis)) < 4.0
            # the other joint's axis line is 0.36 m away; nodes slide by +-2 cm
            assert line_to_line_distance(a, o, j.axis, j.origin) < 0.06


def test_motion_agreement_is_scale_free_and_separates_sequential_motion():
    s = _cos_profile(30, 1.0)
    rng = np.random.default_rng(0)
    noisy = 0.6 * s + rng.uniform(-0.1, 0.1, 30)  # scaled travel, sliding noise
    assert motion_agreement(s, noisy) > 0.8
    assert motion_agreement(s, 1000.0 * noisy) == pytest.approx(motion_agreement(s, noisy))
    first = np.r_[_cos_profile(15, 1.0), np.ones(15)]
    second = np.r_[np.zeros(15), _cos_profile(15, 1.0)]
    assert motion_agreement(first, second) < 0.2
    assert math.isnan(motion_agreement(s, np.zeros(30)))  # one does not move
    assert math.isnan(motion_agreement(s[:3], s[:3]))  # too few frames


def test_node_sliding_along_a_hinge_line_is_not_a_joint():
    # as phone_arm seed 1: a skeleton node on the hinge jumps 0.2 m along it halfway through;
    # a link cannot slide along a revolute axis, so it goes to the base, not to a joint of its own
    traces = _door_traces(seed=2, n_frames=30)
    hinge = np.zeros((30, 1, 3))
    hinge[:, 0, 2] = np.where(np.arange(30) < 14, 0.2, 0.4)
    hinge += np.random.default_rng(5).normal(scale=0.003, size=hinge.shape)
    an = analyse_traces(np.concatenate([traces, hinge], axis=1))
    assert an.count.n_joints == 1
    assert 5 in an.count.static.tolist()


# --- the single-joint hypothesis a second joint must fail -------------------------------------


def _sliding_door(seed, n=20, noise=0.008):
    """A door (random hinge, 75 deg) seen through three skeleton nodes that slide along it: two
    line ends on a hinge-parallel line, sliding +-5 cm along it, each seen in about half the
    frames (two frames shared); and a node sliding radially from 0.35 to 0.2 m. 8 mm noise."""
    rng = np.random.default_rng(seed)
    a = unit(rng.normal(size=3))
    e = unit(np.cross(a, rng.normal(size=3)))
    o = rng.uniform(-1, 1, 3)
    ang = np.radians(75 * 0.5 * (1 - np.cos(np.linspace(0, np.pi, n))))
    r_slide = np.linspace(0.35, 0.2, n) + rng.uniform(-0.02, 0.02, n)
    h_slide = rng.uniform(-0.05, 0.05, (n, 2))
    tr = np.empty((n, 3, 3))
    for f in range(n):
        nodes = np.array(
            [
                o + (0.3 + h_slide[f, 0]) * a + 0.33 * e,
                o + (-0.3 + h_slide[f, 1]) * a + 0.33 * e,
                o + 0.05 * a + r_slide[f] * e,
            ]
        )
        tr[f] = rotate_about_line(nodes, a, o, ang[f])
    tr += rng.normal(scale=noise, size=tr.shape)
    tr[11:, 0] = np.nan
    tr[:9, 1] = np.nan
    return tr, a


def test_sliding_nodes_of_one_door_are_one_joint():
    # peeling alone gives 2 joints on 8 of these 10 seeds (each short track's own circle has an
    # axis several degrees off, under which the other line end seems to turn differently); one
    # joint refitted on all tracks explains every node's angle
    peeled = []
    for seed in range(10):
        traces, a = _sliding_door(seed)
        peeled.append(analyse_traces(traces, one_joint_test=False).count.n_joints)
        an = analyse_traces(traces)
        assert an.count.n_joints == 1, seed
        assert an.joints[0].type is JointType.REVOLUTE
        # every node on the door's link (or left unexplained, never a link of its own)
        assert set(an.links[0].tolist()) <= {0, 1, 2} and len(an.links[0]) >= 2
        # the sliding nodes bias the axis (the cloud refinement corrects it); still the hinge
        assert math.degrees(axis_angle_error(a, an.joints[0].axis)) < 25.0
    assert sum(n > 1 for n in peeled) >= 6


def _phone_like_chain(seed, n=20, noise=0.004):
    """phone_arm-like chain: two parallel vertical hinges 0.36 m apart, joint 0 turning to 70 deg
    in the first 60 % of the frames, joint 1 to 65 deg in the last 60 % (both move in the middle
    fifth); nodes: one on axis 0, two on link 1, two on link 2. 4 mm noise."""
    rng = np.random.default_rng(seed)
    a = np.array([0.0, 0.0, 1.0])
    o0 = rng.uniform(-1, 1, 3)
    e = unit(np.r_[rng.normal(size=2), 0.0])
    elbow = o0 + 0.36 * e
    nodes = np.array([o0, o0 + 0.18 * e, elbow + 0.02 * a, elbow + 0.15 * e, elbow + 0.3 * e])
    u = np.linspace(0, 1, n)
    u0, u1 = np.clip(u / 0.6, 0, 1), np.clip((u - 0.4) / 0.6, 0, 1)
    s0 = np.radians(70) * 0.5 * (1 - np.cos(np.pi * u0))
    s1 = np.radians(65) * 0.5 * (1 - np.cos(np.pi * u1))
    tr = np.empty((n, 5, 3))
    for f in range(n):
        q = nodes.copy()
        q[3:] = rotate_about_line(q[3:], a, elbow, s1[f])
        q[1:] = rotate_about_line(q[1:], a, o0, s0[f])
        tr[f] = q
    return tr + rng.normal(scale=noise, size=tr.shape), (a, o0), (a, elbow)


def test_parallel_chain_fails_the_single_joint_test():
    # parallel axes, motions overlapping in time: one joint refitted on all tracks finds a
    # compromise axis about which every node's angle nearly follows one state, but the root
    # link's node no longer stays on a circle about it, so the test never merges the chain.
    # (Peeling itself finds one joint on seed 3 of these 8, the tip's circle explaining all:
    # a known limit when both joints move over many of the same frames.)
    found = []
    for seed in range(8):
        traces, (a0, o0), (a1, o1) = _phone_like_chain(seed)
        an = analyse_traces(traces)
        assert an.count.n_joints == analyse_traces(traces, one_joint_test=False).count.n_joints
        found.append(an.count.n_joints)
        if an.count.n_joints == 2:  # both vertical
            for j in an.joints:
                assert math.degrees(axis_angle_error(a0, j.axis)) < 10.0
    assert found.count(2) >= 7
