"""Simulated recordings: contents, ground truth, determinism, force agreement, bad input."""

import hashlib
import math
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

from artimodel.cli.main import main
from artimodel.errors import SimulationError
from artimodel.geometry import joint_state_from_points
from artimodel.io import load_recording
from artimodel.sim import make_world, simulate_recording
from artimodel.sim.teaching import make_plan, teach


@pytest.fixture(scope="module")
def car_door(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "car_door"
    simulate_recording("car_door", out, frames=5, demos=1, seed=3, demo_duration_s=4.0)
    return load_recording(out)


def _digest(path: Path) -> dict[str, str]:
    out = {}
    for root, _, files in os.walk(path):
        for f in files:
            p = Path(root) / f
            out[str(p.relative_to(path))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_recording_holds_frames_demos_masks_and_robot(car_door):
    rec = car_door
    assert rec.n_frames == 6 and len(rec.demos) == 1  # 5 during the opening + 1 at rest
    assert rec.meta.robot["urdf"] == "kuka_iiwa/model.urdf"
    assert len(rec.meta.robot["joint_names"]) == 7
    assert rec.robot_positions.shape == (6, 7)
    k = rec.timestamps * 30.0
    assert np.all(np.abs(k - np.round(k)) < 0.031)  # on the 30 Hz grid (to the 1 ms step)
    from artimodel.io.depth_png import read_depth_png

    mask = read_depth_png(rec.path / "ground_truth" / "mask" / "000002.png")
    labels = set(np.unique(mask).tolist())
    assert {0, 1, 11} <= labels  # background, robot, door
    gt = rec.ground_truth
    assert gt.extra["object"] == "car_door"
    assert gt.extra["handle_link"] == "door"
    assert gt.extra["links"] == {"static": ["hinge_post"], "joint_0": ["door"]}
    # frame 0 sees the object at rest (closed) before the demonstration; the others spread over
    # the opening: states increase to near the upper limit
    fs = gt.frame_states[:, 0]
    assert fs[0] == 0.0
    assert np.all(np.diff(fs[1:]) > 0)
    assert fs[-1] > 0.8 * gt.joints[0].upper


def test_ground_truth_joint_agrees_with_the_handle_trajectory(car_door):
    gt = car_door.ground_truth
    joint = gt.joints[0]
    assert joint.type.value == "revolute"
    assert abs(joint.axis[2]) == pytest.approx(np.cos(np.radians(3.0)), abs=1e-6)  # tilted hinge
    assert joint.upper == pytest.approx(np.radians(65.0))
    demo, truth = car_door.demos[0], gt.demos[0]
    est = joint_state_from_points(joint, demo.position)
    # the hand slides along the handle (a few mm), which barely changes the angle
    assert np.max(np.abs(est - truth.state[:, 0])) < 2e-3
    assert truth.state[:, 0].max() > 0.85 * joint.upper


def test_frame_states_equal_pybullet_joint_states(car_door):
    """Replaying the recorded arm pose of a frame, the handle sits where the frame's joint state
    puts it (the arm holds the handle in every frame after the rest frame)."""
    gt = car_door.ground_truth
    world = make_world("car_door")
    try:
        for i in range(1, car_door.n_frames):
            world.set_object_state(gt.frame_states[i])
            world.set_arm(car_door.robot_positions[i])
            assert np.linalg.norm(world.ee_world() - world.handle_world(0.0)) < 0.02
            s, _ = world.object_state()
            assert s[0] == pytest.approx(gt.frame_states[i, 0], abs=1e-9)
    finally:
        world.close()


def test_rest_frame_sees_the_object_before_the_arm_reaches_it(car_door):
    """Frame 0: about a second before the demonstration's clock starts, the object in the state
    the demonstration starts from, the arm parked away from the handle (its pose recorded), and
    more of the object in view than while the arm holds the handle."""
    from artimodel.io.depth_png import read_depth_png
    from artimodel.sim.world import ARM_REST

    rec = car_door
    t = rec.timestamps
    assert t[0] == pytest.approx(-1.0, abs=1e-9) and np.all(t[1:] > 0)
    assert rec.ground_truth.demos[0].state[0, 0] == pytest.approx(0.0, abs=math.radians(0.5))
    q0 = rec.robot_positions[0]
    assert np.allclose(q0[1:], ARM_REST[1:])  # the rest posture turned about the base joint
    world = make_world("car_door")
    try:
        sw = world.swept_points()
        c = 0.5 * (sw.min(axis=0) + sw.max(axis=0))
        away = math.remainder(q0[0] - math.atan2(c[1], c[0]), 2 * math.pi)
        assert abs(away) >= math.radians(89)  # turned away from the object
        world.set_object_state(rec.ground_truth.frame_states[0])
        world.set_arm(q0)
        assert np.linalg.norm(world.ee_world() - world.handle_world(0.0)) > 0.3
    finally:
        world.close()
    masks = [read_depth_png(rec.path / "ground_truth" / "mask" / f"{i:06d}.png") for i in (0, 1)]
    seen = [int((m >= 10).sum()) for m in masks]
    assert seen[0] > seen[1]


def test_rest_frames_can_be_turned_off(tmp_path):
    """rest_frames=0: every frame during the opening (the arm on the handle), and the same bytes
    as the recording with a rest frame apart from that frame (its noise has a stream of its
    own); a negative count is an error."""
    kw = dict(frames=2, demos=1, seed=0, demo_duration_s=1.5, noise="kinect")
    out = simulate_recording("drawer", tmp_path / "a", rest_frames=0, **kw)
    rec = load_recording(out)
    assert rec.n_frames == 2 and np.all(rec.timestamps > 0)
    rec1 = load_recording(simulate_recording("drawer", tmp_path / "b", rest_frames=1, **kw))
    assert rec1.n_frames == 3 and rec1.timestamps[0] < 0
    np.testing.assert_array_equal(rec1.timestamps[1:], rec.timestamps)
    for i in range(2):
        np.testing.assert_array_equal(rec1.depth(i + 1), rec.depth(i))
    np.testing.assert_array_equal(rec1.robot_positions[1:], rec.robot_positions)
    np.testing.assert_array_equal(rec1.demos[0].force, rec.demos[0].force)
    np.testing.assert_array_equal(rec1.ground_truth.frame_states[1:], rec.ground_truth.frame_states)
    with pytest.raises(SimulationError, match="rest frames to be an integer >= 0"):
        simulate_recording("drawer", tmp_path / "c", frames=3, rest_frames=-1)


def test_frame_states_from_the_demonstration_include_the_rest_frame(car_door):
    """The pipeline's frame states (the demonstration's handle path, same clock) give the rest
    frame, taken before the demonstration starts, the demonstration's start state."""
    from artimodel.pipeline import _frame_states_from_demo, _rest_frames

    gt = car_door.ground_truth
    # the rest frame is told apart (it serves the state reference, not the node traces)
    assert _rest_frames(car_door, car_door.timestamps).tolist() == [True] + [False] * 5
    fs = _frame_states_from_demo(car_door, gt.joints[0], car_door.timestamps)
    assert fs is not None and fs.shape == (car_door.n_frames, 1)
    assert np.max(np.abs(fs[:, 0] - gt.frame_states[:, 0])) < math.radians(0.5)
    # frames that all lie before every demonstration: no clock in common, no states
    assert _frame_states_from_demo(car_door, gt.joints[0], np.array([-5.0, -4.0])) is None


def test_demo_force_matches_the_required_force(car_door):
    demo, truth = car_door.demos[0], car_door.ground_truth.demos[0]
    v = np.gradient(truth.state[:, 0], truth.t)
    moving = np.abs(v) > 0.05 * np.abs(v).max()
    peak = np.linalg.norm(truth.required_force, axis=1).max()
    err = np.linalg.norm(demo.force[moving] - truth.required_force[moving], axis=1)
    assert peak > 5.0
    assert np.sqrt(np.mean(err**2)) < 0.05 * peak


def test_wrist_sensor_matches_the_constraint_force():
    world = make_world("cabinet_door")
    try:
        lo, hi = world.state_limits()
        plan = make_plan(lo, hi, lo.copy(), np.random.default_rng(0), [0.8], False, 4.0, 0.05)
        world.set_object_state(plan.waypoints[0])
        world.set_arm(world.ik_to_handle(plan.slide(0.0)))
        world.grasp(plan.slide(0.0))
        trace = teach(world, plan)
    finally:
        world.close()
    err = np.linalg.norm(trace.force_sensor - trace.force_constraint, axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.2
    assert np.abs(trace.force_constraint).max() > 1.0  # a real load


def test_same_seed_gives_identical_files(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for out, seed in ((a, 7), (b, 7), (c, 8)):
        simulate_recording("tap", out, frames=2, demos=1, seed=seed, demo_duration_s=1.5)
    assert _digest(a) == _digest(b)
    assert _digest(a) != _digest(c)


def test_bad_input_exits_2_and_leaves_nothing(tmp_path, capsys):
    out = tmp_path / "rec"
    assert main(["simulate", "no_such_object", "--out", str(out)]) == 2
    assert "expected one of" in capsys.readouterr().err
    assert main(["simulate", "drawer", "--out", str(out), "--frames", "-3"]) == 2
    assert "--frames N with N >= 0" in capsys.readouterr().err
    assert main(["simulate", "drawer", "--out", str(tmp_path / "missing" / "rec")]) == 2
    assert "does not exist" in capsys.readouterr().err
    urdf = tmp_path / "one.urdf"
    urdf.write_text(
        '<robot name="r"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
        '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="0" upper="1"/>'
        "</joint></robot>"
    )
    assert main(["simulate", "--urdf", str(urdf), "--joint", "nope", "--out", str(out)]) == 2
    assert "no joint named 'nope'" in capsys.readouterr().err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["one.urdf"]  # no temporary folders left


def test_api_errors_are_simulation_errors(tmp_path):
    with pytest.raises(SimulationError, match="integer >= 0"):
        simulate_recording("drawer", tmp_path / "x", frames=-1)
    with pytest.raises(SimulationError, match="noise one of"):
        simulate_recording("drawer", tmp_path / "x", noise="loud")
    with pytest.raises(SimulationError, match="initial state within"):
        simulate_recording("drawer", tmp_path / "x", initial_state=2.0, frames=1, demos=0)


def test_cli_preview_and_json(tmp_path, capsys):
    out, png = tmp_path / "rec", tmp_path / "fig.png"
    code = main(
        [
            "simulate",
            "tap",
            "--out",
            str(out),
            "--frames",
            "2",
            "--demos",
            "0",
            "--preview",
            str(png),
            "--json",
            "--quiet",
        ]
    )
    assert code == 0
    import json

    data = json.loads(capsys.readouterr().out)
    assert data["frames"] == 3 and data["demos"] == 0  # --frames 2 during the opening + 1 at rest
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_frame_shows_the_object_at_the_given_state():
    from artimodel.sim import render_frame

    frames = [render_frame("cabinet_door", [s], seed=0, noise="none") for s in (0.2, 1.2)]
    (d0, intr, T, m0, q0), (d1, _, T1, m1, _) = frames
    assert d0.shape == (480, 640) and m0.shape == (480, 640) and q0.shape == (7,)
    np.testing.assert_array_equal(T, T1)  # same camera for every state
    assert {0, 1, 11} <= set(np.unique(m0).tolist())
    assert (m0 == 11).sum() > 500
    # the door moved: its pixels differ between the two states
    assert ((m0 == 11) != (m1 == 11)).sum() > 500
    with pytest.raises(SimulationError, match="joint state"):
        render_frame("cabinet_door", [3.0])


def test_render_frame_without_grasp_parks_the_arm_out_of_view():
    """grasp=False: the robot waits clear of the object, as before it reaches for the handle; the
    tap's lever, which the hand hides while it holds it, is then in view."""
    from artimodel.sim import render_frame
    from artimodel.sim.world import ARM_REST

    held = render_frame("tap", [0.6], seed=0, noise="none")
    clear = render_frame("tap", [0.6], seed=0, noise="none", grasp=False)
    np.testing.assert_array_equal(held[2], clear[2])  # same camera
    q = clear[4]
    assert np.allclose(q[1:], ARM_REST[1:]) and not np.allclose(q, held[4])
    moving_held, moving_clear = int((held[3] == 11).sum()), int((clear[3] == 11).sum())
    assert moving_clear > 1.5 * moving_held
