"""Tests of artimodel.recognition: invariant skeleton descriptor, scores, ranking, rejection.

Synthetic objects (sizes of the simulator's built-in objects or close to them) are posed at random
joint states and seen from random viewpoints: the skeleton nodes get 1 cm noise, the extents come
from a partial, noisy surface cloud (the half facing a random camera, with an occluded patch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from artimodel.errors import InputError, RecognitionError
from artimodel.geometry import move_along_joint, rotation_about_axis
from artimodel.recognition import (
    REJECT_BELOW,
    SkeletonDescriptor,
    best_match,
    match_score,
    match_terms,
    principal_extents,
    recognize,
    skeleton_descriptor,
)
from artimodel.types import ArticulatedModel, Joint, Skeleton

# ----------------------------------------------------------------------------- synthetic world
# The six built-in objects of artimodel.sim.objects, as boxes at joint state 0 (object frame: the
# first hinge / slide at the origin, z up), their joints, and the skeleton that the vision stage
# gives for them (nodes, kinds, edges; a line per edge).


@dataclass
class SynthObject:
    name: str
    joints: list[Joint]
    boxes: list[tuple[tuple, tuple, int]]  # (size, centre, joint moving it: -1 static)
    nodes: np.ndarray  # (n_nodes, 3) at zero configuration
    node_joint: list[int]
    node_kinds: list[str]
    edges: list[tuple[int, int]]
    plane_like: bool

    def state_range(self):
        return [(j.lower, j.upper) for j in self.joints]


def _rad(deg):
    return math.radians(deg)


def make_objects():
    """Car door, cabinet door, dishwasher, drawer, tap and phone arm (the simulator's sizes)."""
    tilt = _rad(3.0)
    objs = [
        SynthObject(
            "car_door",
            [Joint("revolute", [math.sin(tilt), 0, math.cos(tilt)], [0, 0, 0], 0.0, _rad(65))],
            [
                ((1.0, 0.05, 0.5), (0.5, 0, 0.25), 0),
                ((0.05, 0.04, 0.4), (0.025, 0, 0.7), 0),
                ((0.05, 0.04, 0.4), (0.975, 0, 0.7), 0),
                ((1.0, 0.04, 0.04), (0.5, 0, 0.88), 0),
                ((0.14, 0.03, 0.03), (0.88, 0.055, 0.42), 0),
                ((0.04, 0.04, 0.9), (-0.03, 0, 0.45), -1),
            ],
            np.array([[0.03, 0, 0.45], [0.97, 0, 0.45]]),
            [0, 0],
            ["root", "root"],
            [(0, 1)],
            True,
        ),
        SynthObject(
            "cabinet_door",
            [Joint("revolute", [0, 0, 1], [0, 0, 0], 0.0, _rad(100))],
            [
                ((0.5, 0.02, 0.7), (0.25, 0, 0.35), 0),
                ((0.025, 0.03, 0.14), (0.45, 0.04, 0.35), 0),
                ((0.03, 0.03, 0.7), (-0.025, -0.01, 0.35), -1),
            ],
            np.array([[0.25, 0, 0.03], [0.25, 0, 0.67]]),
            [0, 0],
            ["root", "root"],
            [(0, 1)],
            True,
        ),
        SynthObject(
            "dishwasher",
            [Joint("revolute", [-1, 0, 0], [0, 0, 0], 0.0, _rad(85))],
            [
                ((0.6, 0.05, 0.7), (0, 0, 0.35), 0),
                ((0.3, 0.03, 0.025), (0, 0.055, 0.64), 0),
                ((0.6, 0.04, 0.04), (0, -0.03, -0.03), -1),
            ],
            np.array([[0, 0, 0.03], [0, 0, 0.67]]),
            [0, 0],
            ["root", "root"],
            [(0, 1)],
            True,
        ),
        SynthObject(
            "drawer",
            [Joint("prismatic", [1, 0, 0], [0, 0, 0], 0.0, 0.40)],
            [
                ((0.02, 0.49, 0.22), (0, 0, 0), 0),
                ((0.45, 0.015, 0.18), (-0.225, 0.225, 0), 0),
                ((0.45, 0.015, 0.18), (-0.225, -0.225, 0), 0),
                ((0.015, 0.45, 0.18), (-0.45, 0, 0), 0),
                ((0.45, 0.45, 0.012), (-0.225, 0, -0.09), 0),
                ((0.03, 0.16, 0.025), (0.045, 0, 0.03), 0),
            ],
            np.array([[0.0, -0.21, 0.0], [0.0, 0.21, 0.0]]),
            [0, 0],
            ["root", "root"],
            [(0, 1)],
            True,
        ),
        SynthObject(
            "tap",
            [Joint("revolute", [0, 0, 1], [0, 0, 0], 0.0, _rad(90))],
            [
                ((0.16, 0.025, 0.02), (0.08, 0, 0), 0),
                ((0.04, 0.04, 0.03), (0, 0, 0), 0),
                ((0.05, 0.05, 0.25), (0, 0, -0.14), -1),
                ((0.03, 0.14, 0.03), (0, -0.08, -0.06), -1),
            ],
            np.array([[0, 0, -0.25], [0, 0, 0.0], [0.15, 0, 0]]),
            [-1, 0, 0],
            ["root", "link", "root"],
            [(0, 1), (1, 2)],
            False,
        ),
        SynthObject(
            "phone_arm",
            [
                Joint("revolute", [0, 0, 1], [0, 0, 0], 0.0, _rad(90)),
                Joint("revolute", [0, 0, 1], [0.36, 0, 0], 0.0, _rad(100), parent=0),
            ],
            [
                ((0.36, 0.03, 0.03), (0.18, 0, 0), 0),
                ((0.30, 0.03, 0.03), (0.51, 0, 0.03), 1),
                ((0.08, 0.02, 0.15), (0.66, 0.02, 0.03), 1),
                ((0.05, 0.05, 0.16), (0, 0, -0.09), -1),
            ],
            np.array([[0.01, 0, 0], [0.36, 0, 0.015], [0.65, 0, 0.03]]),
            [0, 0, 1],
            ["root", "link", "root"],
            [(0, 1), (1, 2)],
            False,
        ),
    ]
    return {o.name: o for o in objs}


def _box_surface(size, centre, n, rng):
    """Points and outward normals sampled uniformly on the surface of an axis-aligned box."""
    size, centre = np.asarray(size, float), np.asarray(centre, float)
    lo = centre - size / 2
    areas = np.array([size[1] * size[2], size[0] * size[2], size[0] * size[1]] * 2)
    face = rng.choice(6, size=n, p=areas / areas.sum())
    pts = lo + rng.random((n, 3)) * size
    nrm = np.zeros((n, 3))
    for f in range(6):
        ax, side = f % 3, f // 3
        m = face == f
        pts[m, ax] = lo[ax] + size[ax] * side
        nrm[m, ax] = 1.0 if side else -1.0
    return pts, nrm


def _chain(joints, j):
    out = []
    while j >= 0:
        out.append(j)
        j = joints[j].parent
    return out


def _pose(joints, pts, joint, state):
    for j in _chain(joints, joint):
        pts = move_along_joint(joints[j], pts, state[j])
    return pts


def random_placement(rng):
    """Rotation about the vertical and a translation: where the object stands in the world."""
    R = rotation_about_axis([0, 0, 1], rng.uniform(0, 2 * np.pi))
    return R, rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 1.0])


def observe(obj, state, rng, placement=None, node_noise=0.015, point_noise=0.004, n_points=4000):
    """A Skeleton of ``obj`` at joint ``state`` seen from a random viewpoint.

    The extents come from the surfaces that face a random camera 2.5 m away (upper half-space),
    minus an occluded ball (15 % of the object's size), with ``point_noise`` [m] noise; node
    positions get ``node_noise`` [m] noise.
    """
    return observe_cloud(obj, state, rng, placement, node_noise, point_noise, n_points)[0]


def observe_cloud(
    obj,
    state,
    rng,
    placement=None,
    node_noise=0.015,
    point_noise=0.004,
    n_points=4000,
    view=None,
):
    """:func:`observe`, returning also the observed cloud, shape (n, 3), and the joint moving
    each of its points, shape (n,) (-1: static). ``view``: the camera's azimuth [rad] in the
    object's frame (default random)."""
    state = np.asarray(state, float)
    areas = np.array([2 * (a * b + b * c + a * c) for (a, b, c), _, _ in obj.boxes])
    counts = np.maximum(20, (n_points * areas / areas.sum()).astype(int))
    pts_all, nrm_all, lab_all = [], [], []
    for (size, centre, joint), n in zip(obj.boxes, counts, strict=True):
        p0, n0 = _box_surface(size, centre, n, rng)
        p = _pose(obj.joints, p0, joint, state)
        nrm_all.append(_pose(obj.joints, p0 + n0, joint, state) - p)
        pts_all.append(p)
        lab_all.append(np.full(len(p), joint))
    pts, nrm, lab = np.concatenate(pts_all), np.concatenate(nrm_all), np.concatenate(lab_all)
    nodes = np.array(
        [
            _pose(obj.joints, obj.nodes[i : i + 1], obj.node_joint[i], state)[0]
            for i in range(len(obj.nodes))
        ]
    )
    R, t = placement if placement is not None else random_placement(rng)
    pts, nrm, nodes = pts @ R.T + t, nrm @ R.T, nodes @ R.T + t
    centre = pts.mean(axis=0)
    d = rng.normal(size=3)
    d[2] = abs(d[2]) + 0.3
    if view is not None:
        d = R @ np.array([math.cos(view), math.sin(view), 0.5])
    cam = centre + 2.5 * d / np.linalg.norm(d)
    seen = np.einsum("ij,ij->i", nrm, cam - pts) > 0
    pts, lab = pts[seen], lab[seen]
    size = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    c = pts[rng.integers(len(pts))]
    keep = np.linalg.norm(pts - c, axis=1) > 0.15 * size
    pts, lab = pts[keep], lab[keep]
    pts = pts + rng.normal(scale=point_noise, size=pts.shape)
    nodes = nodes + rng.normal(scale=node_noise, size=nodes.shape)
    edges = np.array(obj.edges, dtype=np.int64)
    lines = np.stack([nodes[edges[:, 0]], nodes[edges[:, 1]]], axis=1)
    skel = Skeleton(
        nodes=nodes,
        node_kinds=list(obj.node_kinds),
        edges=edges,
        lines=lines,
        plane_like=obj.plane_like,
        extent=principal_extents(pts),
    )
    return skel, pts, lab


def make_model(obj, state, rng):
    """The stored model of ``obj``: skeleton observed at ``state``, joints placed in the world."""
    R, t = random_placement(rng)
    skel = observe(obj, state, rng, placement=(R, t))
    joints = [
        Joint(j.type, R @ j.axis, R @ j.origin + t, j.lower, j.upper, parent=j.parent)
        for j in obj.joints
    ]
    return ArticulatedModel(
        name=obj.name, skeleton=skel, joints=joints, reference_state=np.asarray(state, float)
    )


def random_state(obj, rng):
    return np.array([rng.uniform(lo, hi) for lo, hi in obj.state_range()])


def mid_state(obj):
    return np.array([(lo + hi) / 2 for lo, hi in obj.state_range()])


# ---------------------------------------------------------------------------------------- tests

OBJECTS = make_objects()


@pytest.fixture(scope="module")
def store_refs():
    """One stored model per object (observed at its mid state), as recognition candidates."""
    rng = np.random.default_rng(100)
    return [(name, make_model(o, mid_state(o), rng)) for name, o in OBJECTS.items()]


def test_descriptor_noise_free_is_invariant_to_state_and_viewpoint():
    rng = np.random.default_rng(0)
    for name, obj in OBJECTS.items():
        descs = [
            skeleton_descriptor(observe(obj, random_state(obj, rng), rng, node_noise=0.0))
            for _ in range(8)
        ]
        true_lengths = sorted(
            (float(np.linalg.norm(obj.nodes[a] - obj.nodes[b])) for a, b in obj.edges), reverse=True
        )
        for d in descs:
            assert (d.n_roots, d.n_links, d.n_lines) == (
                descs[0].n_roots,
                descs[0].n_links,
                len(obj.edges),
            ), name
            assert d.total_length == pytest.approx(sum(true_lengths), abs=1e-9), name
            assert d.longest_line == pytest.approx(true_lengths[0], abs=1e-9), name
            np.testing.assert_allclose(
                d.line_lengths_rel, np.array(true_lengths) / sum(true_lengths), atol=1e-9
            )
        # the elevation is unchanged by the viewpoint; only joints that tilt the line change it
        elev = np.array([d.elevation_deg[0] for d in descs])
        if name == "dishwasher":
            assert np.ptp(elev) > 20.0
        else:
            assert np.ptp(elev) < 4.0, (name, elev)  # car door: 3 degree hinge tilt


def test_scores_rank_the_right_object_first(store_refs):
    rng = np.random.default_rng(1)
    n_views, correct, per_object = 25, 0, {}
    for name, obj in OBJECTS.items():
        hits = 0
        for _ in range(n_views):
            ranking = recognize(observe(obj, random_state(obj, rng), rng), store_refs)
            assert [n for n, _ in ranking] == sorted(
                (n for n, _ in ranking), key=lambda n: -dict(ranking)[n]
            )
            assert len(ranking) == len(store_refs)
            scores = dict(ranking)
            assert scores[name] >= REJECT_BELOW, (name, ranking[:3])
            hits += ranking[0][0] == name
        per_object[name] = hits / n_views
        correct += hits
    assert correct / (n_views * len(OBJECTS)) >= 0.95, per_object
    # distinct sizes / topologies are never confused; only the two similar doors may be
    for name in ("car_door", "drawer", "tap", "phone_arm"):
        assert per_object[name] == 1.0, per_object


def test_objects_not_in_the_store_are_rejected(store_refs):
    rng = np.random.default_rng(2)
    for name, obj in OBJECTS.items():
        if name in ("cabinet_door", "dishwasher"):  # similar plates: each passes for the other
            continue
        others = [(n, m) for n, m in store_refs if n != name]
        for _ in range(10):
            with pytest.raises(RecognitionError, match="matches no stored model"):
                best_match(observe(obj, random_state(obj, rng), rng), others)
    # a van door 1.4 times the car door's size is not the car door
    van = SynthObject(
        "van_door",
        OBJECTS["car_door"].joints,
        [
            (tuple(1.4 * np.array(s)), tuple(1.4 * np.array(c)), j)
            for s, c, j in OBJECTS["car_door"].boxes
        ],
        1.4 * OBJECTS["car_door"].nodes,
        [0, 0],
        ["root", "root"],
        [(0, 1)],
        True,
    )
    for _ in range(10):
        ranking = recognize(observe(van, random_state(van, rng), rng), store_refs)
        assert ranking[0][1] < REJECT_BELOW, ranking[:2]


def _add_spur(skel, rng, length=0.04):
    """An extra root: a short spurious branch from a random node."""
    i = int(rng.integers(len(skel.nodes)))
    d = rng.normal(size=3)
    tip = skel.nodes[i] + length * d / np.linalg.norm(d)
    kinds = list(skel.node_kinds)
    kinds[i] = "link"
    return Skeleton(
        nodes=np.vstack([skel.nodes, tip]),
        node_kinds=kinds + ["root"],
        edges=np.vstack([skel.edges, [i, len(skel.nodes)]]),
        lines=np.concatenate([skel.lines, [[skel.nodes[i], tip]]]),
        plane_like=skel.plane_like,
        extent=skel.extent,
    )


def _drop_root(skel, rng):
    """A missing root node (its edge goes; the grown line stays)."""
    roots = [i for i, k in enumerate(skel.node_kinds) if k == "root"]
    i = int(rng.choice(roots))
    keep = [k for k in range(len(skel.nodes)) if k != i]
    remap = {old: new for new, old in enumerate(keep)}
    edges = [[remap[a], remap[b]] for a, b in skel.edges if i not in (a, b)]
    return Skeleton(
        nodes=skel.nodes[keep],
        node_kinds=[skel.node_kinds[k] for k in keep],
        edges=np.array(edges, dtype=np.int64).reshape(-1, 2),
        lines=skel.lines,
        plane_like=skel.plane_like,
        extent=skel.extent,
    )


def _split_longest(skel, rng):
    """An extra link node that splits the longest line in two collinear lines."""
    lengths = np.linalg.norm(skel.lines[:, 1] - skel.lines[:, 0], axis=1)
    k = int(np.argmax(lengths))
    a, b = skel.lines[k]
    m = a + rng.uniform(0.3, 0.7) * (b - a)
    lines = np.concatenate([np.delete(skel.lines, k, axis=0), [[a, m], [m, b]]])
    return Skeleton(
        nodes=np.vstack([skel.nodes, m]),
        node_kinds=list(skel.node_kinds) + ["link"],
        edges=skel.edges,
        lines=lines,
        plane_like=skel.plane_like,
        extent=skel.extent,
    )


def _scale_lines(skel, rng, rel=0.10):
    """Each line lengthened or shortened by up to ``rel`` about its midpoint."""
    mid = skel.lines.mean(axis=1, keepdims=True)
    f = rng.uniform(1 - rel, 1 + rel, size=(len(skel.lines), 1, 1))
    return Skeleton(
        nodes=skel.nodes,
        node_kinds=skel.node_kinds,
        edges=skel.edges,
        lines=mid + f * (skel.lines - mid),
        plane_like=skel.plane_like,
        extent=skel.extent,
    )


@pytest.mark.parametrize("perturb", [_add_spur, _drop_root, _split_longest, _scale_lines])
def test_robust_to_a_missing_or_extra_node_and_noisy_lengths(store_refs, perturb):
    rng = np.random.default_rng(3)
    hits = accepted = total = 0
    for name, obj in OBJECTS.items():
        for _ in range(12):
            skel = perturb(observe(obj, random_state(obj, rng), rng), rng)
            ranking = recognize(skel, store_refs)
            hits += ranking[0][0] == name
            accepted += dict(ranking)[name] >= REJECT_BELOW
            total += 1
            if name in ("car_door", "drawer", "tap", "phone_arm"):
                assert ranking[0][0] == name, (perturb.__name__, name, ranking[:2])
    assert hits / total >= 0.95
    assert accepted / total >= 0.95


def test_split_line_is_merged_back():
    skel = Skeleton(
        nodes=[[0, 0, 0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]],
        node_kinds=["root", "link", "root"],
        edges=[[0, 1], [1, 2]],
        lines=[[[0, 0, 0], [0.5, 0.01, 0]], [[0.5, 0.0, 0], [1.0, 0, 0]]],
        extent=[1.0, 0.9, 0.05],
        plane_like=True,
    )
    d = skeleton_descriptor(skel)
    assert d.n_lines == 2 and len(d.line_lengths_rel) == 2
    assert d.merged_lengths_rel == pytest.approx((1.0,))
    # an elbow (90 degrees) is not merged
    elbow = Skeleton(
        nodes=skel.nodes,
        node_kinds=skel.node_kinds,
        edges=skel.edges,
        lines=[[[0, 0, 0], [0.5, 0, 0]], [[0.5, 0, 0], [0.5, 0.4, 0]]],
    )
    assert len(skeleton_descriptor(elbow).merged_lengths_rel) == 2


def test_model_descriptor_sweeps_the_elevation_over_the_joint_range():
    rng = np.random.default_rng(4)
    model = make_model(OBJECTS["dishwasher"], [0.0], rng)
    lo, hi = match_desc = (
        __import__("artimodel.recognition", fromlist=["x"]).model_descriptor(model).elevation_deg
    )
    assert lo < 5.0 + 3.0 and hi > 84.0, match_desc  # door upright (90) to open at 85 deg (5)
    assert (
        skeleton_descriptor(model.skeleton).elevation_deg[0]
        == skeleton_descriptor(model.skeleton).elevation_deg[1]
    )


def test_pose_points_and_line_assignment_follow_the_chain():
    from artimodel.recognition import assign_lines_to_joints, pose_points

    rng = np.random.default_rng(5)
    obj = OBJECTS["phone_arm"]
    state0 = np.array([0.3, 0.9])
    model = make_model(obj, state0, rng)
    np.testing.assert_array_equal(assign_lines_to_joints(model), [0, 1])
    # from the geometry alone (no labelled cloud), at any state, despite 1.5 cm node noise
    right = [
        list(assign_lines_to_joints(make_model(obj, random_state(obj, rng), rng))) == [0, 1]
        for _ in range(40)
    ]
    assert np.mean(right) >= 0.95
    # moving the true nodes from state0 to state1 through the model = posing them directly
    R, t = np.eye(3), np.zeros(3)
    truth = ArticulatedModel(name="arm", joints=obj.joints, reference_state=state0)
    state1 = np.array([1.2, 0.1])
    for i in range(len(obj.nodes)):
        at0 = _pose(obj.joints, obj.nodes[i : i + 1] @ R.T + t, obj.node_joint[i], state0)
        at1 = _pose(obj.joints, obj.nodes[i : i + 1], obj.node_joint[i], state1)
        np.testing.assert_allclose(
            pose_points(truth, at0, obj.node_joint[i], state1), at1, atol=1e-12
        )
    # with a labelled reference cloud, the labels decide
    labelled = ArticulatedModel(
        name="arm",
        skeleton=model.skeleton,
        joints=model.joints,
        reference_points=model.skeleton.lines.reshape(-1, 3),
        reference_link=[1, 1, 0, 0],
    )
    np.testing.assert_array_equal(assign_lines_to_joints(labelled), [1, 0])


def test_principal_extents_of_a_box():
    rng = np.random.default_rng(6)
    pts = rng.uniform([-0.5, -0.3, -0.05], [0.5, 0.3, 0.05], size=(50_000, 3))
    rot = rotation_about_axis([1, 2, 3], 0.7)
    np.testing.assert_allclose(principal_extents(pts @ rot.T + 5.0), [1.0, 0.6, 0.1], rtol=0.02)


def test_descriptor_dict_round_trip_and_scores():
    rng = np.random.default_rng(7)
    skel = observe(OBJECTS["phone_arm"], [0.5, 0.5], rng)
    d = skeleton_descriptor(skel)
    assert SkeletonDescriptor.from_dict(d.to_dict()) == d
    empty = Skeleton(
        nodes=np.zeros((0, 3)), node_kinds=[], edges=np.zeros((0, 2)), lines=np.zeros((0, 2, 3))
    )
    de = skeleton_descriptor(empty)
    back = SkeletonDescriptor.from_dict(de.to_dict())
    assert back.n_lines == 0 and all(math.isnan(x) for x in back.elevation_deg)
    assert match_score(skel, skel) == 1.0
    assert set(match_terms(skel, d)) == {
        "total_length",
        "line_shape",
        "extent",
        "elevation",
        "topology",
        "plane_like",
    }
    assert all(v == 0.0 for v in match_terms(skel, d).values())
    assert 0.0 < match_score(skel, empty) < REJECT_BELOW


def test_bad_input_messages():
    rng = np.random.default_rng(8)
    skel = observe(OBJECTS["tap"], [0.2], rng)
    with pytest.raises(InputError, match="Expected an artimodel.types.Skeleton, got dict"):
        skeleton_descriptor({"nodes": []})
    with pytest.raises(InputError, match=r"Expected candidates as \(name, skeleton"):
        recognize(skel, [skel])
    with pytest.raises(InputError, match="Expected candidate 'x' as a Skeleton"):
        recognize(skel, [("x", 3.0)])
    with pytest.raises(InputError, match="without one"):
        recognize(skel, [("x", ArticulatedModel(name="x"))])
    with pytest.raises(RecognitionError, match="No stored model has a skeleton"):
        best_match(skel, [])
    with pytest.raises(InputError, match="Expected a skeleton descriptor dict"):
        SkeletonDescriptor.from_dict({"n_roots": 1})


def measure(n_views: int = 100, seed: int = 2026) -> None:
    """Print top-1 accuracy, acceptance and rejection rates on synthetic views (for the notes):
    ``.venv/bin/python tests/system/test_recognition.py``."""
    from artimodel.recognition import model_descriptor

    rng = np.random.default_rng(seed)
    refs = [(n, model_descriptor(make_model(o, mid_state(o), rng))) for n, o in OBJECTS.items()]
    print(f"{len(OBJECTS)} stored models, {n_views} views per object, seed {seed}")
    print(f"{'perturbation':15s} {'top-1':>7s} {'accepted':>9s} {'p1 score':>9s}  per-object top-1")
    for perturb in (None, _add_spur, _drop_root, _split_longest, _scale_lines):
        hits, same, per = 0, [], {}
        for name, obj in OBJECTS.items():
            h = 0
            for _ in range(n_views):
                skel = observe(obj, random_state(obj, rng), rng)
                if perturb is not None:
                    skel = perturb(skel, rng)
                ranking = recognize(skel, refs)
                h += ranking[0][0] == name
                same.append(dict(ranking)[name])
            per[name] = h / n_views
            hits += h
        same = np.array(same)
        label = "none" if perturb is None else perturb.__name__.lstrip("_")
        print(
            f"{label:15s} {100 * hits / (n_views * len(OBJECTS)):6.1f}% "
            f"{100 * np.mean(same >= REJECT_BELOW):8.1f}% {np.percentile(same, 1):9.3f}  "
            + " ".join(f"{k} {100 * v:.0f}%" for k, v in per.items())
        )
    print("object left out of the store: share of views rejected (best score < REJECT_BELOW)")
    for name, obj in OBJECTS.items():
        others = [(a, b) for a, b in refs if a != name]
        rejected = np.mean(
            [
                recognize(observe(obj, random_state(obj, rng), rng), others)[0][1] < REJECT_BELOW
                for _ in range(n_views)
            ]
        )
        print(f"  {name:14s} {100 * rejected:5.1f}%")


if __name__ == "__main__":
    measure()


def test_skeleton_without_lines_scores_without_crashing():
    """A frame whose skeleton has nodes but no line of positive length is still comparable."""
    from artimodel.recognition import recognize
    from artimodel.types import Skeleton

    empty = Skeleton(
        nodes=[[0.0, 0.0, 0.0]], node_kinds=["root"], edges=[], lines=[], extent=[0.3, 0.2, 0.1]
    )
    door = Skeleton(
        nodes=[[0, 0, 0], [1, 0, 0]],
        node_kinds=["root", "root"],
        edges=[[0, 1]],
        lines=[[[0, 0, 0], [1, 0, 0]]],
        plane_like=True,
        extent=[1.0, 0.9, 0.05],
    )
    ranking = recognize(empty, [("door", door), ("same", empty)])
    assert ranking[0][0] == "same"


# ------------------------------------------------------------- geometric verification (points)


def surface_cloud(obj, state, rng, placement, n_points=3000, noise=0.003):
    """Points on every face of ``obj`` at ``state`` (a model seen from all around), shape (n, 3),
    and the joint moving each, shape (n,)."""
    areas = np.array([2 * (a * b + b * c + a * c) for (a, b, c), _, _ in obj.boxes])
    counts = np.maximum(20, (n_points * areas / areas.sum()).astype(int))
    pts, lab = [], []
    for (size, centre, joint), n in zip(obj.boxes, counts, strict=True):
        p0, _ = _box_surface(size, centre, n, rng)
        pts.append(_pose(obj.joints, p0, joint, state))
        lab.append(np.full(n, joint))
    R, t = placement
    pts = np.concatenate(pts) @ R.T + t
    return pts + rng.normal(scale=noise, size=pts.shape), np.concatenate(lab)


#: Azimuth [rad] of each object's front (where a robot operating it stands), object frame.
FRONT = {
    "car_door": _rad(90),
    "cabinet_door": _rad(90),
    "dishwasher": _rad(90),
    "drawer": 0.0,
    "tap": _rad(90),
    "phone_arm": _rad(90),
    "faucet": _rad(90),
    "microwave": _rad(90),
}


FRONT_SPREAD = _rad(25)


def front_view(name, rng, spread=FRONT_SPREAD):
    """A camera azimuth within ``spread`` of the object's front."""
    return FRONT[name] + rng.uniform(-spread, spread)


def make_ref_model(obj, state, rng, placement=None, max_points=3000):
    """A stored model with a reference cloud as ``build_model`` makes one: the skeleton and the
    cloud of one view from the front at ``state`` (each point labelled by the joint moving it),
    joints in the world."""
    R, t = placement if placement is not None else random_placement(rng)
    skel, pts, lab = observe_cloud(
        obj, state, rng, placement=(R, t), n_points=8000, view=FRONT[obj.name]
    )
    if len(pts) > max_points:
        keep = np.sort(rng.choice(len(pts), max_points, replace=False))
        pts, lab = pts[keep], lab[keep]
    joints = [
        Joint(j.type, R @ j.axis, R @ j.origin + t, j.lower, j.upper, parent=j.parent)
        for j in obj.joints
    ]
    return ArticulatedModel(
        name=obj.name,
        skeleton=skel,
        joints=joints,
        reference_state=np.asarray(state, float),
        reference_points=pts,
        reference_link=lab,
    )


def _more_objects():
    """Shapes like the PartNet-Mobility ones that the skeleton alone confuses: a faucet (a long
    deck with a lever on a spout, ~0.9 x 0.3 m) and a microwave (a box with a door)."""
    return {
        "faucet": SynthObject(
            "faucet",
            [Joint("revolute", [0, 0, 1], [0, 0, 0], 0.0, _rad(75))],
            [
                ((0.28, 0.10, 0.05), (0.12, 0, 0.05), 0),
                ((0.88, 0.30, 0.04), (0, 0, -0.10), -1),
                ((0.06, 0.06, 0.10), (0, 0, -0.03), -1),
            ],
            np.array([[-0.40, 0, -0.10], [0.40, 0, -0.10]]),
            [-1, -1],
            ["root", "root"],
            [(0, 1)],
            True,
        ),
        "microwave": SynthObject(
            "microwave",
            [Joint("revolute", [0, 0, 1], [0, 0, 0], 0.0, _rad(82))],
            [
                ((0.50, 0.02, 0.30), (0.25, 0.01, 0.15), 0),
                ((0.02, 0.04, 0.20), (0.46, 0.04, 0.15), 0),
                ((0.80, 0.58, 0.30), (0.40, -0.29, 0.15), -1),
            ],
            np.array([[0.25, 0, 0.03], [0.25, 0, 0.27]]),
            [0, 0],
            ["root", "root"],
            [(0, 1)],
            True,
        ),
    }


ALL_OBJECTS = {**OBJECTS, **_more_objects()}


@pytest.fixture(scope="module")
def ref_models():
    """One stored model with a reference cloud per object (8), each at its own placement."""
    rng = np.random.default_rng(200)
    return [(n, make_ref_model(o, mid_state(o), rng)) for n, o in ALL_OBJECTS.items()]


def test_geometric_fit_finds_placement_and_state(ref_models):
    from artimodel.recognition import geometric_fit, pose_points

    rng = np.random.default_rng(10)
    models = dict(ref_models)
    for name in ("tap", "phone_arm", "microwave"):
        obj, model = ALL_OBJECTS[name], models[name]
        for _ in range(2):
            state = random_state(obj, rng)
            skel, pts, lab = observe_cloud(obj, state, rng, view=front_view(name, rng))
            fit = geometric_fit(model, pts)
            # the aligned observation lies on the model's reference cloud posed at fit.state
            c, s = math.cos(fit.yaw_rad), math.sin(fit.yaw_rad)
            Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            aligned = pts @ Rz.T + fit.translation
            posed = np.vstack(
                [
                    pose_points(
                        model, model.reference_points[model.reference_link == j], j, fit.state
                    )
                    for j in np.unique(model.reference_link)
                ]
            )
            from scipy.spatial import cKDTree

            d, _ = cKDTree(posed).query(aligned)
            # the reference is one view from the front, this view is up to 25 degrees off it:
            # some faces seen now were not then (a wrong placement leaves most points > 5 cm off)
            assert np.median(d) < 0.015, (name, np.median(d))
            assert fit.residual_trimmed_m < 0.02 and fit.residual_m < 0.025, (name, fit)
            # the state between large links is observable: the arm's elbow, the door against
            # the box (not the tap's: its 16 cm lever is a few per cent of the points)
            if name != "tap":
                k = 1 if name == "phone_arm" else 0
                assert abs(fit.state[k] - state[k]) < _rad(12), (name, fit.state, state)


def _moved(skel, pts, R, t):
    return skel.moved(R, t), pts @ R.T + t


def test_ranking_with_points_is_invariant_to_rigid_motion(ref_models):
    """Rotating the whole observation (cloud and skeleton) about the vertical and shifting it
    changes neither the ranking nor the scores."""
    from artimodel.recognition import rank

    rng = np.random.default_rng(11)
    cands = [(n, m) for n, m in ref_models if n in ("cabinet_door", "dishwasher", "faucet", "tap")]
    for name in ("dishwasher", "faucet"):
        obj = ALL_OBJECTS[name]
        skel, pts, _ = observe_cloud(obj, random_state(obj, rng), rng, view=front_view(name, rng))
        base = rank(skel, cands, points=pts)
        R = rotation_about_axis([0, 0, 1], rng.uniform(0, 2 * np.pi))
        t = rng.uniform([-3, -3, -1], [3, 3, 1])
        skel2, pts2 = _moved(skel, pts, R, t)
        moved = rank(skel2, cands, points=pts2)
        assert [m.name for m in moved] == [m.name for m in base]
        np.testing.assert_allclose(
            [m.score for m in moved], [m.score for m in base], rtol=1e-6, atol=1e-12
        )
        for a, b in zip(moved, base, strict=True):  # the fit moves with the observation
            assert a.fit.residual_m == pytest.approx(b.fit.residual_m, rel=1e-6, abs=1e-9)
            np.testing.assert_allclose(a.fit.state, b.fit.state, atol=1e-6)
        assert base[0].name == name, (name, [(m.name, round(m.score, 3)) for m in base])


@pytest.mark.parametrize(
    "pair",
    [("cabinet_door", "dishwasher"), ("faucet", "tap"), ("microwave", "cabinet_door")],
    ids=lambda p: "-".join(p),
)
def test_points_separate_the_confusable_objects(ref_models, pair):
    """The skeleton alone confuses these (similar plates; a long deck with a lever and a tap; a
    box's door and a cabinet door); the reference clouds tell them apart, whatever the joint
    state and the placement."""
    rng = np.random.default_rng(12)
    others = ("drawer", "car_door") if "drawer" not in pair else ("tap", "car_door")
    cands = [(n, m) for n, m in ref_models if n in pair or n in others]
    hits = accepted = total = 0
    for name in pair:
        obj = ALL_OBJECTS[name]
        for _ in range(3):
            skel, pts, _ = observe_cloud(
                obj, random_state(obj, rng), rng, view=front_view(name, rng)
            )
            ranking = recognize(skel, cands, points=pts)
            hits += ranking[0][0] == name
            accepted += dict(ranking)[name] >= REJECT_BELOW
            total += 1
    assert hits == total, (pair, hits, total)
    # the box's side faces that a view 25 degrees off the model's shows are not in its reference
    # cloud: one of the microwave's views may score below the rejection threshold
    assert accepted >= total - 1, (pair, accepted, total)


def test_points_reject_an_object_not_in_the_store(ref_models):
    rng = np.random.default_rng(13)
    for name, others in (
        ("car_door", ("cabinet_door", "drawer", "faucet")),
        ("phone_arm", ("tap", "faucet", "drawer")),
    ):
        cands = [(n, m) for n, m in ref_models if n in others]
        obj = ALL_OBJECTS[name]
        for _ in range(2):
            skel, pts, _ = observe_cloud(
                obj, random_state(obj, rng), rng, view=front_view(name, rng)
            )
            with pytest.raises(RecognitionError, match="matches no stored model"):
                best_match(skel, cands, points=pts)


def test_points_with_candidates_that_have_no_reference_cloud(ref_models):
    """Descriptors (no cloud) are still ranked, at a fixed geometry cost; bad clouds say why."""
    from artimodel.recognition import GEO_UNVERIFIED_COST, rank

    rng = np.random.default_rng(14)
    models = dict(ref_models)
    skel, pts, _ = observe_cloud(OBJECTS["drawer"], [0.2], rng, view=front_view("drawer", rng))
    cands = [("drawer", models["drawer"]), ("tap_descriptor", models["tap"].skeleton)]
    ranking = rank(skel, cands, points=pts)
    assert [m.name for m in ranking] == ["drawer", "tap_descriptor"]
    tap = ranking[1]
    assert tap.fit is None and tap.terms["geometry"] == GEO_UNVERIFIED_COST
    assert ranking[0].fit is not None and ranking[0].fit.residual_trimmed_m < 0.02
    with pytest.raises(InputError, match="observed points"):
        rank(skel, cands, points=np.zeros((5, 2)))
