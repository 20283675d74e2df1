"""One depth frame from the command line: DEPTH_PNG + META_JSON (+ the arm's joint positions)."""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..io import depth_from_units, load_meta, read_csv_table, read_depth_png

__all__ = ["Frame", "add_frame_arguments", "load_frame", "robot_state_for"]


@dataclass
class Frame:
    """A depth frame loaded from disk.

    Attributes
    ----------
    depth_m : ndarray, shape (height, width)
    meta : artimodel.io.RecordingMeta
    points : ndarray, shape (n_points, 3)
        World-frame points of the valid pixels.
    robot : artimodel.vision.RobotPose or None
        The arm for the self-filter (None when meta.json names no robot or its state is unknown).
    """

    depth_m: NDArray[np.float64]
    meta: object
    points: NDArray[np.float64]
    robot: object


def add_frame_arguments(p: argparse.ArgumentParser, depth_flag: str | None = None) -> None:
    """Add DEPTH_PNG (positional, or ``depth_flag``), --meta, --robot-state, --no-robot-filter."""
    if depth_flag:
        p.add_argument(
            depth_flag,
            dest="depth",
            required=True,
            metavar="DEPTH_PNG",
            help="16-bit depth PNG of the current frame",
        )
    else:
        p.add_argument("depth", metavar="DEPTH_PNG", help="16-bit depth PNG")
    p.add_argument("--meta", required=True, metavar="META_JSON", help="meta.json with the camera")
    p.add_argument(
        "--robot-state",
        metavar="Q0,Q1,...",
        help="arm joint positions [rad] for the self-filter (default: from the recording, if the "
        "PNG lies in one)",
    )
    p.add_argument("--no-robot-filter", action="store_true", help="do not remove the robot")


def robot_state_for(depth_path: Path, robot_state: str | None) -> NDArray[np.float64] | None:
    """The arm's joint positions: ``--robot-state`` if given, else, for a frame inside a recording
    (``REC/depth/000012.png``), row 12 of ``REC/robot/joint_positions.csv``; None when unknown."""
    if robot_state:
        try:
            return np.array([float(v) for v in robot_state.split(",")], dtype=np.float64)
        except ValueError:
            raise InputError(
                f"Expected --robot-state as comma-separated numbers, got {robot_state!r}"
            ) from None
    m = re.fullmatch(r"(\d+)\.png", depth_path.name)
    csv = depth_path.parent.parent / "robot" / "joint_positions.csv"
    if m and depth_path.parent.name == "depth" and csv.is_file():
        _, table = read_csv_table(csv)
        i = int(m.group(1))
        if 0 <= i < len(table):
            return table[i, 1:]
    return None


def load_frame(args) -> Frame:
    """Load the frame named by the arguments of :func:`add_frame_arguments`."""
    from ..geometry import points_from_depth

    depth_path = Path(args.depth)
    meta = load_meta(args.meta)
    depth = depth_from_units(read_depth_png(depth_path), meta.intrinsics.depth_scale)
    points, _ = points_from_depth(depth, meta.intrinsics, meta.T_cam2world)
    robot = None
    if meta.robot and not getattr(args, "no_robot_filter", False):
        q = robot_state_for(depth_path, getattr(args, "robot_state", None))
        if q is not None:
            from ..vision import RobotPose

            robot = RobotPose.from_meta(meta.robot, q)
    return Frame(depth, meta, points, robot)
