"""Core types: validation, exact to_dict/from_dict round trips, schema_version checks."""

import json

import numpy as np
import pytest

from artimodel.errors import InputError, ModelFormatError
from artimodel.types import ArticulatedModel, Intrinsics, Joint, JointType, Skeleton


def make_skeleton(rng):
    return Skeleton(
        nodes=rng.normal(size=(3, 3)),
        node_kinds=["root", "link", "root"],
        edges=[[0, 1], [1, 2]],
        lines=rng.normal(size=(2, 2, 3)),
        plane_like=True,
        extent=[1.0, 0.9, 0.05],
    )


def test_joint_normalises_axis_and_round_trips():
    j = Joint(
        "revolute", [0, 0, 2.0], [1, 2, 3], -0.1, 1.1, name="hinge", reference_point=[1, 0, 0]
    )
    assert np.allclose(j.axis, [0, 0, 1])
    assert j.unit == "rad"
    d = j.to_dict()
    assert d["type"] == "revolute" and d["unit"] == "rad"
    assert Joint.from_dict(json.loads(json.dumps(d))) == j
    assert Joint("prismatic", [1, 0, 0], [0, 0, 0]).unit == "m"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"type": "hinge"}, "Expected joint type one of"),
        ({"axis": [0, 0, 0]}, "non-zero joint axis"),
        ({"axis": [0, 0]}, r"shape \(3,\)"),
        ({"lower": 1.0, "upper": 0.0}, "lower limit <= upper limit"),
        ({"origin": [0, np.nan, 0]}, "NaN"),
    ],
)
def test_joint_rejects_bad_values(kwargs, match):
    args = {"type": "revolute", "axis": [0, 0, 1], "origin": [0, 0, 0], "lower": 0.0, "upper": 1.0}
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        Joint(**args)


def test_joint_unit_mismatch_in_dict():
    d = Joint("revolute", [0, 0, 1], [0, 0, 0]).to_dict()
    d["unit"] = "m"
    with pytest.raises(ModelFormatError, match="Expected unit 'rad'"):
        Joint.from_dict(d)


def test_skeleton_round_trip_and_counts():
    s = make_skeleton(np.random.default_rng(0))
    assert s.n_roots == 2 and s.n_links == 1
    assert Skeleton.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    with pytest.raises(InputError, match="edge node indices"):
        Skeleton(nodes=np.zeros((2, 3)), node_kinds=["root", "root"], edges=[[0, 5]], lines=[])
    with pytest.raises(InputError, match="node kinds"):
        Skeleton(nodes=np.zeros((1, 3)), node_kinds=["leaf"], edges=[], lines=[])


def test_skeleton_moved_rigidly_keeps_topology_and_distances():
    s = make_skeleton(np.random.default_rng(0))
    c, sn = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    t = np.array([1.0, -2.0, 0.5])
    m = s.moved(R, t)
    assert np.allclose(m.nodes, s.nodes @ R.T + t) and np.allclose(m.lines, s.lines @ R.T + t)
    assert m.node_kinds == s.node_kinds and np.array_equal(m.edges, s.edges)
    assert m.plane_like == s.plane_like and np.array_equal(m.extent, s.extent)
    assert s.moved(np.eye(3), np.zeros(3)) == s


def test_model_round_trip_is_exact():
    rng = np.random.default_rng(1)
    m = ArticulatedModel(
        name="car_door",
        skeleton=make_skeleton(rng),
        joints=[Joint("revolute", rng.normal(size=3), rng.normal(size=3), 0.0, 1.13)],
        reference_points=rng.normal(size=(10, 3)),
        reference_link=np.r_[np.full(4, -1), np.zeros(6, int)],
        reference_state=[0.0],
        provenance={"source": "test", "seed": 3},
    )
    back = ArticulatedModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert back == m
    assert back.reference_points.dtype == np.float64


def test_model_unknown_schema_version():
    d = ArticulatedModel(name="x").to_dict()
    d["schema_version"] = 99
    with pytest.raises(ModelFormatError, match="schema_version 1, got 99"):
        ArticulatedModel.from_dict(d)
    with pytest.raises(ModelFormatError, match="Expected field 'name'"):
        ArticulatedModel.from_dict({"schema_version": 1, "joints": []})


def test_intrinsics_validation_and_round_trip():
    k = Intrinsics(640, 480, 525.0, 525.0, 320.0, 239.0)
    assert Intrinsics.from_dict(k.to_dict()) == k
    assert k.K[0, 2] == 320.0
    with pytest.raises(InputError, match="width to be a positive integer"):
        Intrinsics(0, 480, 525.0, 525.0, 320.0, 239.0)
    with pytest.raises(InputError, match="fx to be a positive number"):
        Intrinsics(640, 480, float("nan"), 525.0, 320.0, 239.0)


def test_joint_type_units():
    assert JointType.REVOLUTE.unit == "rad"
    assert JointType.parse("prismatic") is JointType.PRISMATIC
