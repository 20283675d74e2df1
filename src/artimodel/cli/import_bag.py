"""``artimodel import-bag BAG --out RECORDING``: a ROS 1 / ROS 2 bag becomes a recording.

Topics are found by message type when the bag has one candidate; name them with the options
otherwise. ``--list-topics`` prints the bag's topics and writes nothing. With ``--json``: the
topics used, frame and demonstration counts and the assumptions made (``notes``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..progress import StderrProgress
from .common import Output

NAME = "import-bag"

__all__ = ["register", "run", "parse_transform"]


def parse_transform(s: str | None) -> np.ndarray | None:
    """Parse ``--T-cam2world``: 16 numbers (row-major, separated by commas or spaces), a JSON
    4x4 list, or a path to a JSON file holding one (or a meta.json: its camera.T_cam2world)."""
    if s is None:
        return None
    text = s
    p = Path(s)
    if p.suffix == ".json" or p.is_file():
        if not p.is_file():
            raise InputError(
                f"Expected a JSON file with a 4x4 T_cam2world at {s}, it does not exist"
            )
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"Cannot read {p}: {exc}") from exc
    try:
        obj = json.loads(text)
        if isinstance(obj, dict):
            obj = obj.get("T_cam2world", (obj.get("camera") or {}).get("T_cam2world"))
        arr = np.asarray(obj, dtype=np.float64)
    except (json.JSONDecodeError, TypeError, ValueError, AttributeError):
        try:
            arr = np.array([float(v) for v in text.replace(",", " ").split()])
        except ValueError:
            raise InputError(
                f"Expected --T-cam2world as 16 numbers (row-major 4x4) or a JSON file, got {s!r}"
            ) from None
    if arr.size != 16:
        raise InputError(f"Expected --T-cam2world with 16 numbers (4x4), got {arr.size}")
    from ..validation import check_transform

    return check_transform(arr.reshape(4, 4), "--T-cam2world")


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="convert a ROS bag (ROS 1 .bag, ROS 2 sqlite3 / MCAP) into a recording",
        description=(
            "Convert a ROS bag into a recording directory: sensor_msgs/Image (16UC1 mm or 32FC1 m) "
            "or PointCloud2 frames, CameraInfo intrinsics, WrenchStamped forces with PoseStamped "
            "(or TF) positions as demonstrations (split at pauses), TF for the camera pose and "
            "JointState for the arm. Needs the 'rosbags' package (pip install 'artimodel[ros]')."
        ),
    )
    p.add_argument("bag", metavar="BAG", help="a .bag file, a ROS 2 bag folder, or a .db3/.mcap")
    p.add_argument(
        "--out",
        metavar="RECORDING",
        help="recording directory to write (required unless --list-topics)",
    )
    p.add_argument("--depth-topic", metavar="T", help="sensor_msgs/Image or PointCloud2 topic")
    p.add_argument("--camera-info-topic", metavar="T", help="sensor_msgs/CameraInfo topic")
    p.add_argument("--wrench-topic", metavar="T", help="geometry_msgs/WrenchStamped topic (forces)")
    p.add_argument(
        "--pose-topic", metavar="T", help="geometry_msgs/PoseStamped topic (end-effector positions)"
    )
    p.add_argument(
        "--tf", action="store_true",
        help="take the end-effector positions from /tf (world frame -> --ee-frame) instead of a "
        "pose topic, and rotate the forces into the world frame",
    )  # fmt: skip
    p.add_argument(
        "--world-frame", metavar="FRAME", help="TF world frame (default: 'world', else the TF root)"
    )
    p.add_argument(
        "--ee-frame", metavar="FRAME", help="TF end-effector frame (default: the wrench's frame_id)"
    )
    p.add_argument(
        "--joint-state-topic", metavar="T", help="sensor_msgs/JointState topic of the arm"
    )
    p.add_argument(
        "--T-cam2world", dest="T_cam2world", metavar="T", help="camera pose: 16 numbers or JSON"
    )
    p.add_argument(
        "--depth-scale", type=float, default=1000.0, metavar="UNITS",
        help="16UC1 units per metre (default 1000: millimetres)",
    )  # fmt: skip
    p.add_argument(
        "--demo-gap", type=float, default=0.5, metavar="S",
        help="a pause in the wrench stream longer than this [s] starts a new demonstration",
    )  # fmt: skip
    p.add_argument(
        "--object", metavar="NAME", help="object name for meta.json (default: the bag's name)"
    )
    p.add_argument("--list-topics", action="store_true", help="list the bag's topics and stop")
    return p


def run(args: argparse.Namespace) -> Output:
    from ..io.rosbag import bag_topics, import_bag

    if args.list_topics:
        topics = bag_topics(args.bag)
        lines = [f"{t.name}  {t.msgtype}  ({t.count} messages)" for t in topics]
        return Output(
            data=[{"name": t.name, "msgtype": t.msgtype, "count": t.count} for t in topics],
            text="\n".join(lines) or "the bag holds no topics",
        )
    if not args.out:
        raise InputError("Expected --out RECORDING (the directory to write), got none")
    result = import_bag(
        args.bag,
        args.out,
        depth_topic=args.depth_topic,
        camera_info_topic=args.camera_info_topic,
        wrench_topic=args.wrench_topic,
        pose_topic=args.pose_topic,
        use_tf=args.tf,
        world_frame=args.world_frame,
        ee_frame=args.ee_frame,
        joint_state_topic=args.joint_state_topic,
        T_cam2world=parse_transform(args.T_cam2world),
        depth_scale=args.depth_scale,
        demo_gap_s=args.demo_gap,
        object_name=args.object,
        progress=StderrProgress(enabled=not args.quiet),
    )
    used = ", ".join(f"{k} {v}" for k, v in result.topics.items())
    text = (
        f"wrote {result.out}: {result.n_frames} {result.frame_kind} frame(s), "
        f"{result.n_demos} demonstration(s) from {used}"
    )
    if result.notes:
        text += "\nnotes:\n" + "\n".join(f"  - {n}" for n in result.notes)
    return Output(data=result.to_dict(), text=text)
