"""Joint state from one frame: align the model's reference cloud moved along its joint(s)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _kinsynth import perpendicular, plate_cloud, unit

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


# --- a tap-like object: a lever on a square post (seeded ground truth) ---------------------------

TAP_AXIS = np.array([0.0, 0.0, 1.0])
TAP_ORIGIN = np.array([0.6, -0.1, 0.55])


def _tap_parts(rng, n_post=5000, n_lever=800, n_disc=150):
    """Surface samples of a 5 x 5 cm square post below the pivot (static), a 16 x 2.5 cm lever
    top (moving) and a 1.5 cm disc on the lever centred on the axis (moving, but the same in every
    state), at state 0. Returns (points, truth_link, part) with part 0 post, 1 lever, 2 disc."""
    side = rng.integers(0, 4, n_post)
    t = rng.uniform(-0.025, 0.025, n_post)
    x = np.where(side == 0, 0.025, np.where(side == 1, -0.025, t))
    y = np.where(side == 2, 0.025, np.where(side == 3, -0.025, t))
    post = np.column_stack([x, y, rng.uniform(-0.25, -0.02, n_post)])
    lever = np.column_stack(
        [
            rng.uniform(0.02, 0.16, n_lever),
            rng.uniform(-0.0125, 0.0125, n_lever),
            np.full(n_lever, 0.01),
        ]
    )
    r, a = 0.015 * np.sqrt(rng.random(n_disc)), rng.uniform(0, 2 * np.pi, n_disc)
    disc = np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n_disc, 0.015)])
    pts = np.concatenate([post, lever, disc]) + TAP_ORIGIN
    part = np.r_[np.zeros(n_post, int), np.ones(n_lever, int), np.full(n_disc, 2)]
    return pts, np.where(part == 0, -1, 0), part


def _tap_joint():
    return Joint(
        "revolute",
        TAP_AXIS,
        TAP_ORIGIN,
        0.0,
        math.radians(90),
        reference_point=TAP_ORIGIN + [0.14, 0, 0],
    )


def _tap_frames(rng, states, lever_seen):
    """One cloud per state: the post with a random 60-degree sector hidden (an arm in front of
    it), the lever and disc moved to the state; the lever only where ``lever_seen(k, r)``."""
    joint = _tap_joint()
    clouds = []
    for k, s in enumerate(states):
        pts, link, part = _tap_parts(rng)
        moved = pose_points([joint], pts, link, [0.0], [s])
        ang = np.degrees(np.arctan2(*(moved[:, :2] - TAP_ORIGIN[:2]).T[::-1]))
        hide0 = rng.uniform(-180, 180)
        hidden = (part == 0) & (((ang - hide0) % 360) < 60) if k else np.zeros(len(pts), bool)
        r = np.linalg.norm((pts - TAP_ORIGIN)[:, :2], axis=1)
        seen = (part != 1) | lever_seen(k, r)
        keep = moved[seen & ~hidden]
        clouds.append(keep + rng.normal(scale=0.0005, size=keep.shape))
    return clouds


def test_labels_survive_a_symmetric_static_part_and_occlusion():
    """A square post turned by ~90 degrees looks like itself and the arm hides a different part
    of it in every frame: the post stays static, the lever moving, and the disc on the axis (the
    same in every state) static too."""
    rng = np.random.default_rng(11)
    states = np.radians([0.0, 10, 25, 40, 55, 70, 80, 88, 90])
    clouds = _tap_frames(rng, states, lambda k, r: np.ones(len(r), bool))
    ref, link, rs = make_state_reference(clouds, states[:, None], [_tap_joint()])
    assert rs[0] == 0.0
    h = ref[:, 2] - TAP_ORIGIN[2]
    r = np.linalg.norm((ref - TAP_ORIGIN)[:, :2], axis=1)
    post, lever, disc = h < -0.02, (h > 0.0) & (r > 0.03), (h > 0.012) & (r < 0.012)
    assert np.mean(link[post] >= 0) < 0.03
    assert np.mean(link[lever] == 0) > 0.9
    assert np.mean(link[disc] == 0) < 0.2


def test_a_link_never_seen_moving_is_found_from_the_grasp_point():
    """The reference frame (the object at rest, the arm clear) shows the whole lever; in every
    other frame the arm (and the sensor's noise) hides all of it, as in the simulated Kinect
    recordings of the tap. Without a known link point the lever stays static (no frame shows it
    move); the hand's grasp point (``link_points``) labels it, and frames that show the lever up
    to 6 cm from the axis give the state within 1 degree (median; a 4 cm stretch of lever against
    a 3.3 mm voxel reference leaves up to 2.5 degrees on a single frame)."""
    rng = np.random.default_rng(12)
    states = np.radians([0.0, 5, 15, 30, 45, 60, 75, 85])
    clouds = _tap_frames(rng, states, lambda k, r: np.full(len(r), k == 0))
    joint = _tap_joint()
    grasp = {0: (TAP_ORIGIN + [0.14, 0.0, 0.0])[None]}
    # every voxel kept (the default caps the reference at 3000 points, which leaves holes in
    # the static post that the observed post points then fall through)
    plain = make_state_reference(clouds, states[:, None], [joint], max_points=6000)
    seeded = make_state_reference(
        clouds, states[:, None], [joint], link_points=grasp, max_points=6000
    )
    for ref, link, _ in (plain, seeded):
        assert np.mean(link[ref[:, 2] - TAP_ORIGIN[2] < -0.02] >= 0) < 0.03  # post static
    r_plain = np.linalg.norm((plain[0] - TAP_ORIGIN)[:, :2], axis=1)
    r_seed = np.linalg.norm((seeded[0] - TAP_ORIGIN)[:, :2], axis=1)
    outer_p = (r_plain > 0.06) & (plain[0][:, 2] > TAP_ORIGIN[2])
    outer_s = (r_seed > 0.06) & (seeded[0][:, 2] > TAP_ORIGIN[2])
    assert np.mean(plain[1][outer_p] == 0) < 0.1
    assert np.mean(seeded[1][outer_s] == 0) > 0.9
    errs = []
    for th in np.radians([20.0, 35.0, 50.0, 65.0]):
        obs = _tap_frames(rng, [0.0, th], lambda k, r: r < 0.06)[1]
        s = estimate_joint_state([joint], *seeded, obs)
        errs.append(abs(math.degrees(s[0] - th)))
    assert np.median(errs) <= 1.0 and max(errs) <= 2.5, errs
    with pytest.raises(KinematicsError, match="link_points keyed by joint index"):
        make_state_reference(clouds, states[:, None], [joint], link_points={3: grasp[0]})


def test_a_small_link_keeps_all_its_points_next_to_a_large_static_base():
    """5000 static points and 120 on a small lever: the lever is not subsampled away."""
    rng = np.random.default_rng(13)
    joint = _tap_joint()
    base = TAP_ORIGIN + rng.uniform([-0.5, -0.5, -0.6], [0.5, 0.5, -0.3], size=(5000, 3))
    lever = TAP_ORIGIN + np.column_stack(
        [rng.uniform(0.02, 0.16, 120), rng.uniform(-0.0125, 0.0125, 120), np.full(120, 0.01)]
    )
    ref = np.concatenate([base, lever])
    link = np.r_[-np.ones(5000, int), np.zeros(120, int)]
    errs = []
    for th in np.radians([12.0, 33.0, 61.0, 84.0]):
        obs = pose_points([joint], ref, link, [0.0], [th]) + rng.normal(scale=5e-4, size=ref.shape)
        s = estimate_joint_state([joint], ref, link, [0.0], obs)
        errs.append(abs(math.degrees(s[0] - th)))
    assert max(errs) <= 0.5, errs


def test_a_plate_seen_from_its_other_face_before_it_turns_edge_on_is_still_moving():
    """A door 4.5 cm thick turns edge-on to the camera at 30 degrees: the frames below show its
    other face, 4.5 cm behind the face the reference frame (open, the most points) shows. The
    median over the informative frames then sees the door nowhere it moves to; that it is seen
    moved, and never in place, in the frames past the turn labels it moving (the dishwasher's
    door came out 94 % static), and the state of a new frame follows."""
    rng = np.random.default_rng(15)
    joint = _door_joint()
    e = perpendicular(AXIS, np.random.default_rng(7))  # as plate_cloud
    angles = np.radians([0.0, 6, 12, 18, 24, 36, 48, 60, 75])
    clouds = []
    for a in angles:
        pts, lab = plate_cloud(rng, a, AXIS, ORIGIN, n=5000 if a == angles[-1] else 4000)
        if a < math.radians(30):
            normal = rotate_about_line(np.cross(AXIS, e)[None], AXIS, np.zeros(3), a)[0]
            pts[lab == 0] -= 0.045 * normal
        clouds.append(pts)
    ref, link, rs = make_state_reference(clouds, angles[:, None], [joint])
    assert rs[0] == pytest.approx(angles[-1])
    # the door's reference points: on its face in the reference frame, off the hinge
    e_ref, n_ref = rotate_about_line(np.stack([e, np.cross(AXIS, e)]), AXIS, np.zeros(3), rs[0])
    plate = (np.abs((ref - ORIGIN) @ n_ref) < 0.01) & ((ref - ORIGIN) @ e_ref > 0.05)
    assert plate.sum() > 1000 and np.mean(link[plate] == 0) > 0.8
    errs = []
    for th in np.radians([40.0, 52.0, 66.0]):
        obs, _ = plate_cloud(rng, th, AXIS, ORIGIN, n=800)
        errs.append(abs(math.degrees(estimate_joint_state([joint], ref, link, rs, obs)[0] - th)))
    assert max(errs) <= 1.0, errs
