"""Tests of artimodel.urdf_export: the URDF loads in PyBullet and gives back the model's joints
(axis, position, limits) in the world frame at state 0 and at other states, within 1e-6."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from artimodel.cli.main import main
from artimodel.errors import InputError
from artimodel.geometry import rotation_about_axis
from artimodel.recognition import joint_chain
from artimodel.types import ArticulatedModel, Joint, JointType, Skeleton
from artimodel.urdf_export import export_urdf, model_to_urdf, rpy_from_matrix, urdf_names


def _skeleton(lines, plane_like, extent):
    lines = np.asarray(lines, float).reshape(-1, 2, 3)
    nodes = lines.reshape(-1, 3)
    return Skeleton(
        nodes=nodes,
        node_kinds=["root"] * len(nodes),
        edges=np.arange(len(nodes)).reshape(-1, 2),
        lines=lines,
        plane_like=plane_like,
        extent=extent,
    )


def car_door():
    tilt = math.radians(3.0)
    axis = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    hinge = np.array([0.92, -0.78, 0.15])
    line = np.array([[0.05, 0.0, 0.45], [0.97, 0.0, 0.45]])
    # the skeleton was seen at 0.3 rad
    seen = (line @ rotation_about_axis(axis, 0.3).T) + hinge
    return ArticulatedModel(
        name="car_door",
        skeleton=_skeleton(seen, True, [1.0, 0.9, 0.05]),
        joints=[Joint("revolute", axis, hinge, 0.0, math.radians(65), name="door hinge")],
        reference_state=[0.3],
    )


def drawer():
    axis = np.array([0.8, 0.6, 0.0])
    return ArticulatedModel(
        name="drawer",
        skeleton=_skeleton([[1.0, 2.0, 0.5], [1.3, 1.6, 0.5]], True, [0.5, 0.45, 0.2]),
        joints=[Joint("prismatic", axis, [1.0, 2.0, 0.5], 0.0, 0.4, name="slide")],
        reference_state=[0.0],
    )


def phone_arm():
    """Two revolute joints in a chain with tilted axes, a rigid holder, joints listed out of order
    (the child before its parent)."""
    a0 = np.array([0.1, -0.2, 1.0])
    a1 = np.array([0.0, 0.3, 1.0])
    o0 = np.array([0.75, -0.45, 0.45])
    o1 = o0 + np.array([0.0, 0.36, 0.0])
    o2 = o1 + np.array([0.0, 0.30, 0.03])
    joints = [
        Joint("revolute", a1, o1, 0.0, math.radians(100), name="joint_2", parent=2),
        Joint("rigid", [0, 0, 1], o2, name="holder_mount", parent=0),
        Joint("revolute", a0, o0, -0.5, math.radians(90), name="joint_1"),
    ]
    lines = [[o0, o1], [o1, o2]]
    return ArticulatedModel(
        name="phone_arm",
        skeleton=_skeleton(lines, False, [0.66, 0.1, 0.03]),
        joints=joints,
        reference_state=[0.0, 0.0, 0.0],
        reference_points=np.array(
            [o0 + 0.1 * (o1 - o0), o0 + 0.9 * (o1 - o0), o1 + 0.1 * (o2 - o1), o1 + 0.9 * (o2 - o1)]
        ),
        reference_link=[2, 2, 0, 0],
    )


def _world_at(model, points, joint, q):
    """Points given at the all-zero configuration on the link of ``joint``, at states ``q``."""
    from artimodel.geometry import move_along_joint

    pts = np.atleast_2d(np.asarray(points, float))
    for j in joint_chain(model, joint):
        pts = move_along_joint(model.joints[j], pts, q[j])
    return pts


def _check_in_pybullet(model, path, states):
    pb = pytest.importorskip("pybullet")
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(path), useFixedBase=True, physicsClientId=cid)
        joint_names, _ = urdf_names(model)
        index = {
            pb.getJointInfo(body, i, physicsClientId=cid)[1].decode(): i
            for i in range(pb.getNumJoints(body, physicsClientId=cid))
        }
        assert sorted(index) == sorted(joint_names)
        kind = {
            JointType.REVOLUTE: pb.JOINT_REVOLUTE,
            JointType.PRISMATIC: pb.JOINT_PRISMATIC,
            JointType.RIGID: pb.JOINT_FIXED,
        }
        for q in states:
            q = np.asarray(q, float)
            for m, j in enumerate(model.joints):
                if j.type is not JointType.RIGID:
                    pb.resetJointState(body, index[joint_names[m]], q[m], physicsClientId=cid)
            for m, j in enumerate(model.joints):
                i = index[joint_names[m]]
                info = pb.getJointInfo(body, i, physicsClientId=cid)
                assert info[2] == kind[j.type]
                if j.type is not JointType.RIGID:
                    assert info[8] == pytest.approx(j.lower, abs=1e-12)
                    assert info[9] == pytest.approx(j.upper, abs=1e-12)
                ls = pb.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=cid)
                pos = np.array(ls[4])
                R = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
                # the joint axis and its position in the world frame, as the model predicts
                o_q, tip_q = _world_at(model, [j.origin, j.origin + j.axis], j.parent, q)
                if j.type is not JointType.RIGID:
                    axis_pb = R @ np.array(info[13])
                    np.testing.assert_allclose(axis_pb, tip_q - o_q, atol=1e-6)
                frame_q = _world_at(model, j.origin, m, q)[0]  # moved by the joint itself too
                np.testing.assert_allclose(pos, frame_q, atol=1e-6)
                if j.type is JointType.REVOLUTE:
                    np.testing.assert_allclose(pos, o_q, atol=1e-6)  # the frame is on the axis
                # the whole link frame: a point 0.3 m out along each world axis at zero config
                for e in np.eye(3):
                    np.testing.assert_allclose(
                        pos + R @ (0.3 * e),
                        _world_at(model, j.origin + 0.3 * e, m, q)[0],
                        atol=1e-6,
                    )
        n_shapes = len(pb.getVisualShapeData(body, physicsClientId=cid))
        assert n_shapes == len(ET.parse(path).getroot().findall("link/visual")) >= 1
    finally:
        pb.disconnect(cid)


def _random_states(model, rng, n=3):
    out = [np.zeros(model.n_joints)]
    for _ in range(n):
        out.append(np.array([rng.uniform(j.lower, j.upper) for j in model.joints]))
    return out


@pytest.mark.parametrize("make", [car_door, drawer, phone_arm, "labelled_car_door"])
def test_pybullet_gives_back_the_joints(tmp_path, make):
    make = globals()[make] if isinstance(make, str) else make
    model = make()
    path = export_urdf(model, tmp_path / f"{model.name}.urdf")
    ET.parse(path)  # well-formed XML
    _check_in_pybullet(model, path, _random_states(model, np.random.default_rng(0)))


def test_urdf_layout():
    model = phone_arm()
    root = ET.fromstring(model_to_urdf(model))
    assert root.tag == "robot" and root.get("name") == "phone_arm"
    links = [el.get("name") for el in root.findall("link")]
    assert links == ["base", "link_2", "link_0", "link_1"]  # parents first
    joints = {el.get("name"): el for el in root.findall("joint")}
    assert joints["joint_1"].find("parent").get("link") == "base"
    assert joints["joint_2"].find("parent").get("link") == "link_2"
    assert joints["holder_mount"].get("type") == "fixed"
    assert joints["holder_mount"].find("limit") is None
    # joint 2's origin is given in its parent's (world-aligned) frame: o1 - o0
    xyz = np.array(joints["joint_2"].find("origin").get("xyz").split(), float)
    np.testing.assert_allclose(xyz, model.joints[0].origin - model.joints[2].origin, atol=1e-15)
    axis = np.array(joints["joint_2"].find("axis").get("xyz").split(), float)
    np.testing.assert_array_equal(axis, model.joints[0].axis)  # exact: shortest repr
    # the labelled reference cloud put line 0 on link_2 and line 1 on link_0
    link = {el.get("name"): el for el in root.findall("link")}
    assert len(link["link_2"].findall("visual")) == 1
    assert len(link["link_0"].findall("visual")) == 1
    assert link["link_2"].find("visual/geometry/cylinder") is not None
    assert float(link["base"].find("inertial/mass").get("value")) == 0.0
    # names are sanitised and unique
    dup = ArticulatedModel(
        name="x",
        joints=[
            Joint("revolute", [0, 0, 1], [0, 0, 0], name="a b"),
            Joint("revolute", [0, 0, 1], [0, 0, 0], name="a_b"),
        ],
    )
    assert urdf_names(dup) == (["a_b", "a_b_1"], ["link_0", "link_1"])


def test_plate_box_spans_towards_the_hinge():
    """A plate's box: length along the line, width along the hinge axis (car door)."""
    model = car_door()
    root = ET.fromstring(model_to_urdf(model))
    vis = root.find("link[@name='link_0']/visual")
    size = np.array(vis.find("geometry/box").get("size").split(), float)
    np.testing.assert_allclose(size, [0.92, 0.9, 0.05], atol=1e-9)
    rpy = np.array(vis.find("origin").get("rpy").split(), float)
    r, p, y = rpy
    R = (
        rotation_about_axis([0, 0, 1], y)
        @ rotation_about_axis([0, 1, 0], p)
        @ rotation_about_axis([1, 0, 0], r)
    )
    # at the zero configuration the line runs along the door's +x (world), width along the hinge
    line_dir = R[:, 0]
    assert abs(line_dir @ np.array([1.0, 0.0, 0.0])) > 0.998
    assert abs(R[:, 1] @ model.joints[0].axis) > 0.99
    centre = np.array(vis.find("origin").get("xyz").split(), float)
    np.testing.assert_allclose(centre, [0.51, 0.0, 0.45], atol=0.03)  # relative to the hinge


def test_rpy_from_matrix_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(50):
        R = rotation_about_axis(rng.normal(size=3), rng.uniform(-np.pi, np.pi))
        r, p, y = rpy_from_matrix(R)
        back = (
            rotation_about_axis([0, 0, 1], y)
            @ rotation_about_axis([0, 1, 0], p)
            @ rotation_about_axis([1, 0, 0], r)
        )
        np.testing.assert_allclose(back, R, atol=1e-12)
    R = rotation_about_axis([0, 1, 0], np.pi / 2)  # gimbal lock
    r, p, y = rpy_from_matrix(R)
    back = (
        rotation_about_axis([0, 0, 1], y)
        @ rotation_about_axis([0, 1, 0], p)
        @ rotation_about_axis([1, 0, 0], r)
    )
    np.testing.assert_allclose(back, R, atol=1e-12)


def test_bad_models_and_atomic_write(tmp_path):
    out = tmp_path / "x.urdf"
    out.write_text("old")
    cyclic = ArticulatedModel(
        name="c",
        joints=[
            Joint("revolute", [0, 0, 1], [0, 0, 0], parent=1),
            Joint("revolute", [0, 0, 1], [0, 0, 0], parent=0),
        ],
    )
    with pytest.raises(InputError, match="Expected joint parents to form a tree"):
        export_urdf(cyclic, out)
    assert out.read_text() == "old"  # nothing half-written
    with pytest.raises(InputError, match="folder .* does not exist"):
        export_urdf(car_door(), tmp_path / "nope" / "x.urdf")
    with pytest.raises(InputError, match="positive link mass"):
        model_to_urdf(car_door(), link_mass_kg=0.0)
    # a model without a skeleton still exports (point-mass links)
    bare = ArticulatedModel(name="bare", joints=[Joint("prismatic", [1, 0, 0], [0, 0, 0], 0, 1)])
    root = ET.fromstring(model_to_urdf(bare))
    assert root.find("link[@name='link_0']/inertial/mass").get("value") == "1.0"


def test_cli_export_urdf(tmp_path, capsys):
    model = drawer()
    mj = tmp_path / "model.json"
    mj.write_text(json.dumps(model.to_dict()))
    out = tmp_path / "drawer.urdf"
    assert main(["export-urdf", str(mj), "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["joints"] == [
        {"index": 0, "name": "slide", "type": "prismatic", "parent": "base", "child": "link_0"}
    ]
    assert out.read_text() == model_to_urdf(model)
    # from a store, by name
    from artimodel.store import ModelStore

    ModelStore(tmp_path / "m.db").put(model)
    out2 = tmp_path / "from_store.urdf"
    assert (
        main(["export-urdf", "drawer", "--store", str(tmp_path / "m.db"), "--out", str(out2)]) == 0
    )
    assert out2.read_text() == out.read_text()
    capsys.readouterr()
    assert main(["export-urdf", str(tmp_path / "none.json"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{not json")
    assert main(["export-urdf", str(tmp_path / "bad.json"), "--out", str(out)]) == 2
    assert "Cannot parse the model file" in capsys.readouterr().err


def labelled_car_door():
    """The car door with a labelled reference cloud (door plate: joint 0, hinge post: base)."""
    rng = np.random.default_rng(2)
    model = car_door()
    hinge, axis = model.joints[0].origin, model.joints[0].axis
    door = rng.uniform([0.0, -0.025, 0.0], [1.0, 0.025, 0.9], size=(3000, 3))
    post = rng.uniform([-0.05, -0.01, 0.0], [-0.01, 0.01, 0.9], size=(300, 3))
    R = rotation_about_axis(axis, 0.3)  # the cloud was seen at the reference state 0.3 rad
    cloud = np.vstack([door @ R.T + hinge, post + hinge])
    return ArticulatedModel(
        name="car_door",
        skeleton=model.skeleton,
        joints=model.joints,
        reference_points=cloud,
        reference_link=np.r_[np.zeros(len(door), int), -np.ones(len(post), int)],
        reference_state=[0.3],
    )


def test_plate_links_from_the_labelled_reference_cloud():
    """With a labelled reference cloud, each plate link is the oriented box of its points."""
    labelled = labelled_car_door()
    hinge = labelled.joints[0].origin
    root = ET.fromstring(model_to_urdf(labelled))
    for link, size_true, centre_true in (
        ("link_0", [1.0, 0.9, 0.05], [0.5, 0.0, 0.45]),  # relative to the hinge
        ("base", [0.9, 0.04, 0.02], hinge + [-0.03, 0.0, 0.45]),
    ):
        vis = root.findall(f"link[@name='{link}']/visual")
        assert len(vis) == 1
        size = np.sort(np.array(vis[0].find("geometry/box").get("size").split(), float))[::-1]
        np.testing.assert_allclose(size, sorted(size_true, reverse=True), rtol=0.06)
        centre = np.array(vis[0].find("origin").get("xyz").split(), float)
        np.testing.assert_allclose(centre, centre_true, atol=0.01)
