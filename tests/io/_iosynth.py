"""Small seeded recordings for the io tests (no simulator needed)."""
# ruff: noqa: E501 - tables of cases read better one per line

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from artimodel.io import Demonstration, DemoTruth, RecordingMeta, RecordingWriter
from artimodel.types import ArticulatedModel, Intrinsics, Joint, Skeleton

INTR = Intrinsics(width=32, height=24, fx=30.0, fy=31.0, cx=15.5, cy=11.5, depth_scale=1000.0)


def camera_pose(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = rng.normal(size=3)
    return T


def make_recording(
    path: Path,
    n_frames: int = 4,
    n_demos: int = 2,
    seed: int = 0,
    intrinsics: Intrinsics = INTR,
    clouds: bool = False,
    robot: bool = True,
    truth: bool = False,
    frame_rate: float = 30.0,
    sim_clock: bool = False,
) -> Path:
    """Write a recording with random depth (10 % holes), demos at 1 kHz and arm positions.

    Frame times are i / frame_rate (not on the nanosecond grid: the writer rounds them). With
    ``sim_clock`` the times look like the simulator's: frames at irregular times from 0.033 s,
    every demonstration from 0.001 s."""
    rng = np.random.default_rng(seed)
    meta = RecordingMeta(object="door", intrinsics=intrinsics, T_cam2world=camera_pose(seed),
                         frame_rate=frame_rate, force_rate=1000.0)  # fmt: skip
    h, w = intrinsics.height, intrinsics.width
    frame_t = np.arange(n_frames) / frame_rate
    if sim_clock:
        frame_t = 0.033 + np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 0.5, n_frames - 1))])
    with RecordingWriter(path, meta) as wr:
        for i in range(n_frames):
            q = rng.normal(size=7) if robot else None
            if clouds:
                pts = rng.normal(size=(h * w, 3)) + [0, 0, 3]
                pts[rng.random(h * w) < 0.1] = np.nan
                wr.add_cloud(pts, frame_t[i], robot_positions=q, organized=True)
            else:
                d = rng.uniform(0.5, 4.0, (h, w))
                d[rng.random((h, w)) < 0.1] = 0.0
                wr.add_frame(d, frame_t[i], robot_positions=q)
        for k in range(n_demos):
            n = 150 + 10 * k
            t = np.arange(n) * 0.001 + (0.001 if sim_clock else 0.0)  # off the ns grid at times
            demo = Demonstration(
                t=t, position=rng.normal(size=(n, 3)), force=rng.normal(size=(n, 3))
            )
            dt = DemoTruth(
                t=t, state=rng.normal(size=(n, 1)), required_force=rng.normal(size=(n, 3))
            )
            wr.add_demo(demo, dt if truth else None)
        if truth:
            j = Joint(type="revolute", axis=[0, 0, 1], origin=[1, 0, 0], lower=0.0, upper=1.2)
            wr.set_ground_truth([j], rng.uniform(0, 1, (n_frames, 1)))
    return path


def valid_model_dict() -> dict:
    """A model dict with a skeleton, one revolute joint, reference points and a force policy."""
    phase = {"priors": [1.0], "means": [[0.5, 1.0, 2.0, 3.0]],
             "covariances": [np.eye(4).tolist()], "state_range": [0.0, 1.0]}  # fmt: skip
    skel = Skeleton(nodes=[[0, 0, 0], [1, 0, 0]], node_kinds=["root", "link"], edges=[[0, 1]],
                    lines=[[[0, 0, 0], [1, 0, 0]]])  # fmt: skip
    joint = Joint(type="revolute", axis=[0, 0, 1], origin=[0, 0, 0], lower=0.0, upper=1.0,
                  reference_point=[1, 0, 0])  # fmt: skip
    m = ArticulatedModel(name="door", skeleton=skel, joints=[joint], reference_points=np.zeros((3, 3)),
                         reference_state=[0.0], provenance={"seed": 0})  # fmt: skip
    d = m.to_dict()
    d["force_policy"] = {"joint": 0, "unit": "rad", "state_range": [0.0, 1.0], "open_sign": 1,
                         "covariance_type": "mixture", "info": {},
                         "phases": {"open": phase, "close": {k: list(v) for k, v in phase.items()}}}  # fmt: skip
    return d
