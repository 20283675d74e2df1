"""``artimodel skeleton DEPTH_PNG --meta META_JSON [--robot-state q0,...] [--out skeleton.json]
[--plot fig.png] [--json]``: the skeleton of the object in one depth frame (paper section 2.1).

The robot is filtered out when meta.json names its URDF (``robot.urdf``) and its joint positions
are known: ``--robot-state``, or, for a frame inside a recording (``REC/depth/000012.png``), row 12
of ``REC/robot/joint_positions.csv``. ``--json`` prints the skeleton (nodes, node_kinds, edges,
lines, plane_like, extent) with ``summary`` (lines, roots, links, scale), ``segmentation`` (planes,
clusters, robot voxels) and ``timings_s``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..io import atomic_write_json, depth_from_units, load_meta, read_depth_png
from ..progress import StderrProgress, report
from .common import Output
from .frames import robot_state_for

NAME = "skeleton"


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="skeleton (nodes, lines, topology) of the object in one depth frame",
        description=(
            "Depth PNG + meta.json -> object cloud (voxel grid, robot self-filter, RANSAC "
            "background planes, Euclidean clustering) -> vector field of min-inlier cutting "
            "planes -> line skeleton and topology (root and link nodes)."
        ),
    )
    p.add_argument("depth", metavar="DEPTH_PNG", help="16-bit depth PNG")
    p.add_argument("--meta", required=True, metavar="META_JSON", help="meta.json with the camera")
    p.add_argument(
        "--robot-state",
        metavar="Q0,Q1,...",
        help="arm joint positions [rad] for the self-filter (default: from the recording, if any)",
    )
    p.add_argument("--no-robot-filter", action="store_true", help="do not remove the robot")
    p.add_argument("--out", metavar="SKELETON_JSON", help="write the skeleton as JSON")
    p.add_argument("--plot", metavar="FIG_PNG", help="write the paper's Fig. 3 panels")
    p.add_argument(
        "--method",
        choices=("cutting_plane", "rosa"),
        default="cutting_plane",
        help="vector-field estimator (default: cutting_plane, the paper's)",
    )
    return p


def run(args) -> Output:
    from threadpoolctl import threadpool_limits

    from ..vision import RobotPose, extract_skeleton, object_cloud_from_depth

    progress = StderrProgress(enabled=not args.quiet)
    depth_path = Path(args.depth)
    meta = load_meta(args.meta)
    units = read_depth_png(depth_path)
    depth = depth_from_units(units, meta.intrinsics.depth_scale)
    robot = None
    if meta.robot and not args.no_robot_filter:
        q = robot_state_for(depth_path, args.robot_state)
        if q is not None:
            robot = RobotPose.from_meta(meta.robot, q)
    report(progress, "segmentation", 0.0)
    with threadpool_limits(1):  # one core: small BLAS calls are slower multi-threaded
        cloud = object_cloud_from_depth(depth, meta.intrinsics, meta.T_cam2world, robot=robot)
        report(progress, "skeleton", 0.5)
        from ..vision import FieldParams, SkeletonParams

        params = SkeletonParams(field=FieldParams(method=args.method))
        result = extract_skeleton(
            cloud.points,
            params=params,
            base_normal=cloud.base_normal,
            view_point=np.asarray(meta.T_cam2world)[:3, 3],
        )
    report(progress, "skeleton", 1.0)
    sk = result.skeleton
    data = sk.to_dict()
    data["summary"] = {
        "n_lines": len(sk.lines),
        "n_roots": sk.n_roots,
        "n_links": sk.n_links,
        "scale_m": result.field.scale.radius_m,
        "n_object_points": len(cloud.points),
        "robot_filtered": robot is not None,
    }
    data["segmentation"] = cloud.summary()
    data["timings_s"] = dict(result.timings)
    if args.out:
        atomic_write_json(args.out, sk.to_dict())
    if args.plot:
        from ..plots import plot_skeleton_panels

        plot_skeleton_panels(result, args.plot, object_points=cloud.points, title=str(depth_path))
    kind = "plate-like" if sk.plane_like else "pipe-like"
    lines = [
        f"{depth_path}: {kind} object, {len(cloud.points)} points, "
        f"scale {result.field.scale.radius_m:.3f} m"
        + ("" if robot is not None else " (robot not filtered)"),
        f"  {len(sk.lines)} line(s), {sk.n_roots} root node(s), {sk.n_links} link node(s)",
    ]
    for i, (p, k) in enumerate(zip(sk.nodes, sk.node_kinds, strict=True)):
        lines.append(f"  node {i}: {k:4s} [{p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}] m")
    lines.append("  edges: " + ", ".join(f"{a}-{b}" for a, b in sk.edges))
    if args.out:
        lines.append(f"  wrote {args.out}")
    if args.plot:
        lines.append(f"  wrote {args.plot}")
    return Output(data, "\n".join(lines))
