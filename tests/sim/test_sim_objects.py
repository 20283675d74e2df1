"""Objects: every built-in object and the PartNet-Mobility objects simulate; URDF loading checks."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

from artimodel.errors import SimulationError
from artimodel.geometry import joint_state_from_points
from artimodel.io import load_recording
from artimodel.sim import (
    BUILTIN_OBJECTS,
    builtin_object,
    object_joints,
    simulate_recording,
    urdf_object,
)

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "partnet-mobility"
PARTNET = ["Microwave/7236", "Faucet/148", "CabinetTall/46236"]


def _check(rec, n_joints):
    gt = rec.ground_truth
    assert len(gt.joints) == n_joints
    truth = gt.demos[0]
    lo, hi = gt.joints[0].lower, gt.joints[0].upper
    # the demonstration opens the object well into its range
    assert truth.state[:, 0].max() > lo + 0.5 * (hi - lo)
    # and the handle trajectory measures the same joint state as PyBullet
    if n_joints == 1:
        est = joint_state_from_points(gt.joints[0], rec.demos[0].position)
        assert np.max(np.abs(est - truth.state[:, 0])) < 5e-3
    assert np.all(np.isfinite(rec.demos[0].force))
    assert np.linalg.norm(rec.demos[0].force, axis=1).max() < 300.0  # no blow-up


@pytest.mark.parametrize("name", sorted(BUILTIN_OBJECTS))
def test_builtin_object_simulates(name, tmp_path):
    out = simulate_recording(
        name, tmp_path / name, frames=1, demos=1, seed=0, demo_duration_s=1.5, noise="none"
    )
    rec = load_recording(out)
    assert rec.n_frames == 2  # one during the opening, one at rest before it
    _check(rec, 2 if name == "phone_arm" else 1)


def test_phone_arm_is_a_chain_whose_frames_move_joint_1_then_joint_2(tmp_path):
    out = simulate_recording(
        "phone_arm", tmp_path / "p", frames=6, demos=0, seed=1, demo_duration_s=3.0, noise="none"
    )
    gt = load_recording(out).ground_truth
    assert gt.joints[1].parent == 0 and gt.joints[0].parent == -1
    fs = gt.frame_states
    k = int(np.argmax(fs[:, 1] > 0.05))  # first frame where joint 2 has moved
    assert k >= 2
    assert np.all(np.abs(fs[:k, 1]) < 0.05)  # joint 2 still while joint 1 opens
    assert fs[k - 1, 0] > 0.5 * gt.joints[0].upper
    assert fs[-1, 1] > 0.5 * gt.joints[1].upper


@pytest.mark.parametrize("obj", PARTNET)
def test_partnet_mobility_object_simulates(obj, tmp_path):
    urdf = DATA / obj / "mobility.urdf"
    if not urdf.exists():
        pytest.skip(f"PartNet-Mobility data not found at {DATA} (../shared/data is absent)")
    out = simulate_recording(
        None,
        tmp_path / "r",
        frames=1,
        demos=1,
        seed=0,
        urdf=urdf,
        joint="joint_0",
        demo_duration_s=1.5,
        noise="none",
    )
    rec = load_recording(out)
    _check(rec, 1)
    # the URDF's axis, turned into the world: unit length, and limits kept
    assert np.linalg.norm(rec.ground_truth.joints[0].axis) == pytest.approx(1.0)


def test_builtin_parameters():
    door = builtin_object("car_door")
    assert door.joints[0].friction > 0 and door.joints[0].damping > 0
    # two check-strap detents: each pulls the door in, then resists opening out of it
    tau = door.joints[0].extra_torque
    for c in (np.radians(22.0), np.radians(45.0)):
        assert tau(c - 0.05) > 3.0 and tau(c + 0.05) < -3.0
        assert abs(tau(c)) < 1e-9
    joint = object_joints("car_door")[0]
    tilt = np.degrees(np.arccos(joint.axis[2]))
    assert 2.0 < tilt < 5.0  # hinge tilted a few degrees: gravity pulls the door shut


def test_urdf_loading_normalises_axes_and_checks_the_joint(tmp_path):
    urdf = tmp_path / "lever.urdf"
    inertia = '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/>'
    box = '<origin xyz="0.15 0 0"/><geometry><box size="0.3 0.03 0.03"/></geometry>'
    base = '<geometry><box size="0.1 0.1 0.1"/></geometry>'
    urdf.write_text(
        '<robot name="lever">'
        f'<link name="base"><inertial><mass value="1"/>{inertia}</inertial>'
        f"<visual>{base}</visual><collision>{base}</collision></link>"
        f'<link name="arm"><inertial><origin xyz="0.15 0 0"/><mass value="0.5"/>{inertia}'
        f"</inertial><visual>{box}</visual><collision>{box}</collision></link>"
        '<joint name="pivot" type="revolute"><parent link="base"/><child link="arm"/>'
        '<origin xyz="0 0 0.05"/><axis xyz="0 0 2"/><limit lower="0" upper="1.5"/></joint></robot>'
    )
    spec = urdf_object(urdf, "pivot")
    assert spec.urdf_path != urdf.resolve()
    assert 'xyz="0 0 1"' in spec.urdf_path.read_text()
    joints = object_joints(None, urdf=urdf, joint="pivot")
    assert np.linalg.norm(joints[0].axis) == pytest.approx(1.0)
    with pytest.raises(SimulationError, match="no joint named 'elbow'.*'pivot'"):
        urdf_object(urdf, "elbow")
    with pytest.raises(SimulationError, match="does not exist"):
        urdf_object(tmp_path / "none.urdf", "pivot")
