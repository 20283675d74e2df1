"""Joint state from one frame: align the model's reference cloud moved along its joint(s)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _kinsynth import plate_cloud, unit

from artimodel.errors import KinematicsError
from artimodel.geometry import rotate_about_line
from artimodel.kinematics import estimate_joint_state, make_state_reference, pose_points
from artimodel.types import Joint

AXIS = unit([0.05, 0.0, 1.0])
ORIGIN = np.array([0.5, 0.2, 0.1])


def _door_joint():
    return Joint(
        "revolute", AXIS, ORIGIN, 0.0, math.radians(80), reference_point=ORIGIN + [0.6, 0, 0]
    )


def test_revolute_plate_state_within_1_degree_over_random_states():
    rng = np.random.default_rng(0)
    joint = _door_joint()
    angles = np.radians(np.linspace(0, 80, 6))
    clouds = [plate_cloud(rng, a, AXIS, ORIGIN, n=800)[0] for a in angles]
    ref, link, ref_state = make_state_reference(clouds, angles[:, None], [joint])
    assert ref_state.shape == (1,)
    # the plate is labelled moving, the frame static
    truth_ref = plate_cloud(rng, ref_state[0], AXIS, ORIGIN, n=800)
    assert 0.5 < np.mean(link == 0) < 0.9 and np.any(link == -1)
    errs = []
    for _ in range(8):
        th = rng.uniform(0, math.radians(80))
        obs, _ = plate_cloud(rng, th, AXIS, ORIGIN, n=800)
        keep = rng.random(len(obs)) > 0.3  # occlusion: 30 % of the points missing
        s = estimate_joint_state([joint], ref, link, ref_state, obs[keep])
        errs.append(abs(math.degrees(s[0] - th)))
    assert truth_ref is not None
    assert np.median(errs) <= 1.0
    assert max(errs) <= 2.0


def test_reference_accumulates_a_link_the_reference_frame_barely_shows():
    """The plate's outer half is hidden in the frame with the most points (the reference): the
    other frames complete it, so a frame that shows only the outer half is still estimated."""
    rng = np.random.default_rng(3)
    joint = _door_joint()
    angles = np.radians([0.0, 20.0, 40.0, 60.0, 80.0])
    clouds = []
    for k, a in enumerate(angles):
        pts, lab = plate_cloud(rng, a, AXIS, ORIGIN, n=800 if k else 2000)
        if k == 0:  # hide the plate's outer half (distance from the axis > 0.3 m)
            r = np.linalg.norm(np.cross(pts - ORIGIN, AXIS), axis=1)
            pts = pts[(lab < 0) | (r < 0.3)]
        clouds.append(pts)
    old = make_state_reference(clouds, angles[:, None], [joint], accumulate=False)
    new = make_state_reference(clouds, angles[:, None], [joint])
    assert old[2][0] == 0.0 and new[2][0] == 0.0  # the big frame is the reference
    r_old = np.linalg.norm(np.cross(old[0][old[1] == 0] - ORIGIN, AXIS), axis=1)
    r_new = np.linalg.norm(np.cross(new[0][new[1] == 0] - ORIGIN, AXIS), axis=1)
    assert r_old.max() < 0.32 and r_new.max() > 0.55  # the outer half is back, where it belongs
    # every accumulated moving point lies on the plate at the reference state
    truth, tl = plate_cloud(rng, 0.0, AXIS, ORIGIN, n=4000, noise_m=0.0)
    from scipy.spatial import cKDTree

    d = cKDTree(truth[tl == 0]).query(new[0][new[1] == 0])[0]
    assert np.percentile(d, 95) < 0.02
    errs = []
    for th in np.radians([15.0, 35.0, 55.0, 70.0]):
        obs, lab = plate_cloud(rng, th, AXIS, ORIGIN, n=800)
        r = np.linalg.norm(np.cross(obs - ORIGIN, AXIS), axis=1)
        obs = obs[(lab < 0) | (r > 0.3)]  # only the outer half in view
        s = estimate_joint_state([joint], *new, obs)
        errs.append(abs(math.degrees(s[0] - th)))
    assert max(errs) <= 1.5, errs


def test_prismatic_state_within_5_mm():
    rng = np.random.default_rng(1)
    d = unit([1.0, 0.2, 0.0])
    joint = Joint("prismatic", d, [0, 0, 0], 0.0, 0.4, reference_point=[0, 0, 0])
    box = rng.uniform([-0.2, -0.2, 0], [0.0, 0.2, 0.2], size=(1500, 3))
    frame = rng.uniform([-0.25, -0.25, -0.05], [0.05, 0.25, -0.02], size=(500, 3))
    ref = np.concatenate([box, frame])
    link = np.r_[np.zeros(1500, int), -np.ones(500, int)]
    errs = []
    for _ in range(6):
        x = rng.uniform(0, 0.4)
        obs = np.concatenate([box + x * d, frame]) + rng.normal(scale=0.002, size=(2000, 3))
        s = estimate_joint_state([joint], ref, link, [0.0], obs)
        errs.append(abs(s[0] - x))
    assert np.median(errs) <= 0.005


def test_two_joint_chain_state():
    rng = np.random.default_rng(2)
    j0 = Joint("revolute", [0, 0, 1], [0, 0, 0], 0.0, math.radians(90), reference_point=[0.4, 0, 0])
    j1 = Joint(
        "revolute",
        [0, 0, 1],
        [0.4, 0, 0],
        0.0,
        math.radians(90),
        parent=0,
        reference_point=[0.7, 0, 0],
    )
    l1 = np.column_stack(
        [rng.uniform(0.02, 0.4, 600), rng.uniform(-0.02, 0.02, 600), rng.uniform(0, 0.03, 600)]
    )
    l2 = np.column_stack(
        [rng.uniform(0.42, 0.7, 600), rng.uniform(-0.02, 0.02, 600), rng.uniform(0, 0.03, 600)]
    )
    ref = np.concatenate([l1, l2])
    link = np.r_[np.zeros(600, int), np.ones(600, int)]
    truth = np.array([math.radians(30), math.radians(50)])
    obs = pose_points([j0, j1], ref, link, [0, 0], truth)
    # pose_points agrees with rotating by hand: link 2 about the moved elbow
    by_hand = rotate_about_line(
        rotate_about_line(l2, [0, 0, 1], [0.4, 0, 0], truth[1]), [0, 0, 1], [0, 0, 0], truth[0]
    )
    assert np.allclose(obs[600:], by_hand)
    s = estimate_joint_state(
        [j0, j1], ref, link, [0, 0], obs + rng.normal(scale=0.002, size=obs.shape)
    )
    assert np.degrees(np.abs(s - truth)).max() < 1.5


def test_state_errors():
    j = _door_joint()
    ref = np.zeros((10, 3))
    with pytest.raises(KinematicsError, match="one reference_link per reference point"):
        estimate_joint_state([j], ref, np.zeros(3, int), [0.0], ref)
    with pytest.raises(KinematicsError, match="moving link"):
        estimate_joint_state([j], ref + np.arange(10)[:, None], -np.ones(10, int), [0.0], ref)
    with pytest.raises(KinematicsError, match=r"reference_state with shape \(1,\)"):
        estimate_joint_state([j], ref, np.zeros(10, int), [0.0, 1.0], ref)
