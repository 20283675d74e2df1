"""Vision on every frame of simulated recordings (issue 3 regressions): a drawer (a box, whose
scale r is as large as the object) and a car door that turns towards the camera while the arm
holds it. Through ``pipeline.observe`` as ``build_model`` uses it; the simulator's mask is not
used.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pybullet")


def _observations(tmp_path_factory, name, frames):
    try:
        from artimodel.io import load_recording
        from artimodel.sim import simulate_recording

        out = tmp_path_factory.mktemp("simrec") / name
        simulate_recording(name, out, frames=frames, demos=1, seed=1)
        rec = load_recording(out)
    except Exception as exc:  # the simulator is someone else's module: skip, do not fail here
        pytest.skip(f"simulate_recording failed: {type(exc).__name__}: {exc}")
    from artimodel.pipeline import observe, robot_pose_for_frame

    vp = rec.meta.T_cam2world[:3, 3]
    obs = [
        observe(rec.points(i), robot_pose_for_frame(rec, i), view_point=vp)
        for i in range(rec.n_frames)
    ]
    return rec, obs


@pytest.fixture(scope="module")
def drawer(tmp_path_factory):
    return _observations(tmp_path_factory, "drawer", 8)


@pytest.fixture(scope="module")
def car_door(tmp_path_factory):
    return _observations(tmp_path_factory, "car_door", 8)


def _topology(sk):
    return (len(sk.lines), sk.n_roots, sk.n_links)


def test_drawer_every_frame_one_level_line(drawer):
    rec, obs = drawer
    slide = rec.ground_truth.joints[0].axis
    for i, o in enumerate(obs):
        assert o.skeleton is not None, f"frame {i}: {o.error}"
        sk = o.skeleton
        assert sk.plane_like and _topology(sk) == (1, 2, 0), f"frame {i}"
        d = sk.lines[0][1] - sk.lines[0][0]
        # the box's front axis: level, across the slide, about the drawer's 0.45 m width
        assert abs(d @ slide) / np.linalg.norm(d) <= np.sin(np.radians(15)), f"frame {i}"
        assert abs(d[2]) / np.linalg.norm(d) <= 0.02, f"frame {i}"
        assert 0.35 <= np.linalg.norm(d) <= 0.6, f"frame {i}"
        # second-moment extents of the object cloud (not ranges)
        assert sk.extent[0] >= sk.extent[1] >= sk.extent[2] > 0


def test_drawer_nodes_follow_the_slide(drawer):
    rec, obs = drawer
    from artimodel.kinematics import track_nodes

    traces = track_nodes([o.skeleton.nodes for o in obs])
    assert traces.shape[1] == 2 and np.all(np.isfinite(traces))
    slide = rec.ground_truth.joints[0].axis
    travel = traces[-1] - traces[0]
    moved = float(np.median(rec.ground_truth.frame_states[-1] - rec.ground_truth.frame_states[0]))
    for k in range(2):
        along = travel[k] @ slide
        assert along > 0.5 * moved, (along, moved)  # both ends move with the drawer
        assert np.linalg.norm(travel[k] - along * slide) <= 0.05


def test_car_door_every_frame_plate(car_door):
    rec, obs = car_door
    hinge = rec.ground_truth.joints[0]
    for i, o in enumerate(obs):
        assert o.skeleton is not None, f"frame {i}: {o.error}"
        sk = o.skeleton
        assert sk.plane_like and _topology(sk) == (1, 2, 0), f"frame {i}"
        d = sk.lines[0][1] - sk.lines[0][0]
        # the panel's level medial axis, perpendicular to the hinge, ~1 m long
        assert abs(d @ hinge.axis) / np.linalg.norm(d) <= np.sin(np.radians(8)), f"frame {i}"
        assert 0.9 <= np.linalg.norm(d) <= 1.15, f"frame {i}"
        rel = sk.nodes - hinge.origin
        dist = np.linalg.norm(rel - np.outer(rel @ hinge.axis, hinge.axis), axis=1)
        assert dist.min() <= 0.08, f"frame {i}: no node at the hinge"
