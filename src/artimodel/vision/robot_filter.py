"""Robot self-filter (as ROS's robot_self_filter / realtime_urdf_filter): remove the points that lie
on the robot's own geometry at its known configuration, padded by a margin.

Each link's surface samples (from the URDF, :mod:`artimodel.vision.robot_model`) sit in a KD-tree in
the link frame, built once per model. For a frame, the cloud is moved into each link's frame by the
forward kinematics, cut to the link's padded bounding box, and the points within ``margin_m`` of a
sample are marked as robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from ..errors import InputError
from ..validation import check_points
from .robot_model import RobotModel, RobotPose

__all__ = ["SelfFilterParams", "robot_point_mask"]


@dataclass(frozen=True)
class SelfFilterParams:
    """Parameters of the robot self-filter.

    Attributes
    ----------
    margin_m : float
        Padding around the robot's surface [m]: points closer than this to a surface sample are
        robot. It must cover depth noise (Kinect: ~5 mm at 2 m), lateral noise and the sample
        spacing. 2 cm by default: on simulated Kinect frames it removes 99.96 % of the arm and
        costs 0.3-0.5 % of the grasped object (3 cm: 1.2 %).
    """

    margin_m: float = 0.02

    def __post_init__(self) -> None:
        if not self.margin_m > 0:
            raise InputError(f"Expected a positive self-filter margin_m [m], got {self.margin_m!r}")


_TREES: dict[int, dict[str, tuple[cKDTree, NDArray[np.float64], NDArray[np.float64]]]] = {}


def _link_trees(
    model: RobotModel,
) -> dict[str, tuple[cKDTree, NDArray[np.float64], NDArray[np.float64]]]:
    key = id(model)
    if key not in _TREES:
        _TREES[key] = {
            name: (cKDTree(p), p.min(axis=0), p.max(axis=0))
            for name, p in model.link_points.items()
        }
    return _TREES[key]


def robot_point_mask(
    points_world: ArrayLike,
    robot: RobotPose,
    params: SelfFilterParams | None = None,
) -> NDArray[np.bool_]:
    """Which points lie on the robot.

    A point is robot when it is within ``margin_m`` of the robot's surface. (An image-space
    test as in realtime_urdf_filter, point inside the robot's rendered silhouette and not in front
    of it, was tried on top: it kept 2 of the 6 % of a grasped phone holder lost at contact and
    lowered the robot removal to 98 %, so it is not used.)

    Parameters
    ----------
    points_world : array-like, shape (n_points, 3)
    robot : RobotPose
        Model, joint positions and base pose of this frame.
    params : SelfFilterParams, optional

    Returns
    -------
    is_robot : ndarray, shape (n_points,), bool
    """
    params = params or SelfFilterParams()
    pts = check_points(points_world, "points")
    if not isinstance(robot, RobotPose):
        raise InputError(f"Expected robot as a RobotPose, got {type(robot).__name__}")
    Ts = robot.model.link_transforms(robot.joint_positions, robot.T_base2world)
    is_robot = np.zeros(len(pts), dtype=bool)
    m = params.margin_m
    trees = _link_trees(robot.model)
    # world-space box of every link's padded box corners: one cheap pass over the whole cloud
    boxes = []
    for name, (_, lo, hi) in trees.items():
        corners = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
        T = Ts[name]
        wc = corners @ T[:3, :3].T + T[:3, 3]
        boxes.append((wc.min(axis=0) - m, wc.max(axis=0) + m))
    glo = np.min([b[0] for b in boxes], axis=0)
    ghi = np.max([b[1] for b in boxes], axis=0)
    near = np.flatnonzero(
        (pts[:, 0] >= glo[0])
        & (pts[:, 0] <= ghi[0])
        & (pts[:, 1] >= glo[1])
        & (pts[:, 1] <= ghi[1])
        & (pts[:, 2] >= glo[2])
        & (pts[:, 2] <= ghi[2])
    )
    sub = pts[near]
    hit = np.zeros(len(sub), dtype=bool)
    for (name, (tree, lo, hi)), (blo, bhi) in zip(trees.items(), boxes, strict=True):
        cand = np.flatnonzero(~hit & np.all((sub >= blo) & (sub <= bhi), axis=1))
        if len(cand) == 0:
            continue
        T = Ts[name]
        # world -> link: p_link = R^T (p - t); cut to the padded box before the KD-tree query
        local = (sub[cand] - T[:3, 3]) @ T[:3, :3]
        inside = np.all((local >= lo - m) & (local <= hi + m), axis=1)
        idx = cand[inside]
        if len(idx) == 0:
            continue
        d, _ = tree.query(local[inside], k=1, distance_upper_bound=m, workers=1)
        hit[idx[np.isfinite(d)]] = True
    is_robot[near[hit]] = True
    return is_robot
