"""Robot model (URDF, forward kinematics) and the self-filter."""

from __future__ import annotations

import numpy as np
import pytest

from artimodel.errors import InputError
from artimodel.vision import RobotModel, RobotPose, SelfFilterParams, robot_point_mask


@pytest.fixture(scope="module")
def kuka():
    return RobotModel.from_urdf("kuka_iiwa/model.urdf")


def test_parses_the_iiwa(kuka):
    assert kuka.n_dof == 7
    assert kuka.joint_names == [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
    assert set(kuka.link_points) == {f"lbr_iiwa_link_{i}" for i in range(8)}
    # at q = 0 the arm stands straight up: link 7's frame sits at the sum of the joint offsets
    T = kuka.link_transforms(np.zeros(7))
    assert np.allclose(
        T["lbr_iiwa_link_7"][:3, 3],
        [0, 0, 0.1575 + 0.2025 + 0.2045 + 0.2155 + 0.1845 + 0.2155 + 0.081],
        atol=1e-9,
    )


def test_forward_kinematics_matches_pybullet(kuka):
    pb = pytest.importorskip("pybullet")
    import pybullet_data

    cid = pb.connect(pb.DIRECT)
    try:
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=cid)
        base = np.array([0.3, -0.2, 0.1])
        body = pb.loadURDF(
            "kuka_iiwa/model.urdf", base.tolist(), useFixedBase=True, physicsClientId=cid
        )
        rng = np.random.default_rng(0)
        T_base = np.eye(4)
        T_base[:3, 3] = base
        for _ in range(3):
            q = rng.uniform(-1.5, 1.5, 7)
            for j in range(7):
                pb.resetJointState(body, j, q[j], physicsClientId=cid)
            T = kuka.link_transforms(q, T_base)
            for j in range(7):
                st = pb.getLinkState(body, j, computeForwardKinematics=True, physicsClientId=cid)
                name = pb.getJointInfo(body, j, physicsClientId=cid)[12].decode()
                R = np.array(pb.getMatrixFromQuaternion(st[5])).reshape(3, 3)
                assert np.allclose(T[name][:3, 3], st[4], atol=1e-6), name
                assert np.allclose(T[name][:3, :3], R, atol=1e-6), name
    finally:
        pb.disconnect(cid)


def test_self_filter_removes_robot_keeps_the_rest(kuka):
    rng = np.random.default_rng(1)
    q = np.array([0.3, 0.5, -0.2, -1.2, 0.1, 0.8, 0.0])
    pose = RobotPose(kuka, q)
    surf = kuka.surface_points(q)
    robot_pts = surf[rng.choice(len(surf), 3000, replace=False)] + rng.normal(0, 0.004, (3000, 3))
    # points 6 cm off the surface, along random directions, kept
    far = surf[rng.choice(len(surf), 3000, replace=False)]
    from scipy.spatial import cKDTree

    off = far + 0.06 * rng.normal(size=far.shape) / 1.7
    d, _ = cKDTree(surf).query(off)
    off = off[d > 0.045]
    mask = robot_point_mask(np.vstack([robot_pts, off]), pose)
    assert mask[:3000].mean() >= 0.995
    assert mask[3000:].mean() <= 0.01


def test_bad_robot_input(kuka):
    with pytest.raises(InputError, match="7 finite joint positions"):
        kuka.link_transforms(np.zeros(6))
    with pytest.raises(InputError, match="not found"):
        RobotModel.from_urdf("no/such/robot.urdf")
    with pytest.raises(InputError, match="7 joint positions"):
        RobotPose(kuka, np.zeros(3))
    with pytest.raises(InputError, match="positive self-filter margin"):
        SelfFilterParams(margin_m=0.0)
