"""``artimodel simulate``: write a simulated recording (depth frames, demos, ground truth)."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import numpy as np

from ..errors import SimulationError
from ..progress import StderrProgress
from .common import Output

__all__ = ["register", "run", "plot_preview"]

NAME = "simulate"


def register(subparsers, parents) -> argparse.ArgumentParser:
    from ..sim.objects import BUILTIN_OBJECTS
    from ..sim.recorder import CAMERAS, DEFAULT_DEMOS, DEFAULT_FRAMES, DEFAULT_REST_FRAMES

    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="simulate kinesthetic teaching of an object and write a recording",
        description=(
            "Simulate a KUKA iiwa taught to open and close an articulated object (PyBullet), seen "
            "by a Kinect v1, and write a recording directory: depth frames at 30 Hz with the arm "
            "in "
            "view, demonstrations at 1 kHz (grasp point and wrist-sensor force), ground truth. "
            f"Objects: {', '.join(sorted(BUILTIN_OBJECTS))}; or --urdf PATH --joint NAME."
        ),
    )
    p.add_argument(
        "object",
        nargs="?",
        default=None,
        metavar="OBJECT",
        help="built-in object name (optional with --urdf: then a name for it)",
    )
    p.add_argument("--out", required=True, help="recording directory to write")
    p.add_argument(
        "--frames",
        type=int,
        default=DEFAULT_FRAMES,
        help=f"number of depth frames (default {DEFAULT_FRAMES})",
    )
    p.add_argument(
        "--rest-frames",
        type=int,
        default=DEFAULT_REST_FRAMES,
        metavar="N",
        help=f"of the frames, N show the object at rest before the first demonstration, the arm "
        f"parked out of view (default {DEFAULT_REST_FRAMES}; 0: every frame during the opening)",
    )
    p.add_argument(
        "--demos",
        type=int,
        default=DEFAULT_DEMOS,
        help=f"number of demonstrations (default {DEFAULT_DEMOS})",
    )
    p.add_argument(
        "--camera",
        choices=CAMERAS,
        default="framed",
        help="camera placement (default framed: above and behind the robot, far enough back "
        "that the object's swept volume is in view; near: then brought towards the object "
        "along its line of sight while the volume stays in view at least 0.8 m deep and the "
        "camera 0.3 m from the arm: a tap is seen from 1 m instead of 2 m)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes)")
    p.add_argument(
        "--noise",
        choices=["kinect", "none"],
        default="kinect",
        help="depth noise model (default kinect)",
    )
    p.add_argument(
        "--initial-state",
        default=None,
        metavar="X",
        help="initial joint state [rad or m]; comma-separated for several joints",
    )
    p.add_argument("--urdf", default=None, help="load any URDF (with --joint NAME)")
    p.add_argument("--joint", default=None, help="the URDF joint to model")
    p.add_argument(
        "--preview",
        default=None,
        metavar="PNG",
        help="also draw one depth frame and its point cloud into this PNG",
    )
    return p


def _parse_state(text: str | None):
    if text is None:
        return None
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SimulationError(
            f"Expected --initial-state as a number or comma-separated numbers, got {text!r}"
        ) from None
    if not vals:
        raise SimulationError(f"Expected --initial-state as a number, got {text!r}")
    return vals[0] if len(vals) == 1 else vals


def plot_preview(recording_path: str | Path, out_png: str | Path, frame: int | None = None) -> Path:
    """Draw one depth frame of a recording and its point cloud (world frame) into a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..geometry import points_from_depth
    from ..io.atomic import atomic_write_bytes
    from ..io.recording import load_recording

    rec = load_recording(recording_path)
    if rec.n_frames == 0:
        raise SimulationError("The recording has no depth frames to preview; pass --frames N > 0")
    i = rec.n_frames // 2 if frame is None else frame
    depth = rec.depth(i)
    pts, _ = points_from_depth(depth, rec.intrinsics, rec.meta.T_cam2world)
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1)
    im = ax.imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
    fig.colorbar(im, ax=ax, label="depth [m]")
    ax.set_title(f"{rec.meta.object}: depth frame {i} (t = {rec.timestamps[i]:.2f} s)")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    pick = np.random.default_rng(0).choice(len(pts), size=min(len(pts), 15000), replace=False)
    sub = pts[np.sort(pick)]
    ax3.scatter(sub[:, 0], sub[:, 1], sub[:, 2], s=0.3, c=sub[:, 2], cmap="viridis")
    if len(sub):
        ax3.set_box_aspect(np.ptp(sub, axis=0) + 1e-6)
    ax3.set_title("point cloud (world frame)")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return atomic_write_bytes(out_png, buf.getvalue())


def run(args) -> Output:
    from ..io.recording import load_recording
    from ..sim.recorder import simulate_recording

    if args.object is None and args.urdf is None:
        raise SimulationError("Expected an OBJECT name or --urdf PATH --joint NAME")
    if args.preview is not None:
        parent = Path(args.preview).resolve().parent
        if not parent.is_dir():
            raise SimulationError(
                f"Cannot write --preview {args.preview}: folder {parent} does not exist"
            )
    progress = StderrProgress(enabled=not args.quiet)
    path = simulate_recording(
        args.object,
        args.out,
        frames=args.frames,
        demos=args.demos,
        rest_frames=args.rest_frames,
        camera=args.camera,
        seed=args.seed,
        noise=args.noise,
        initial_state=_parse_state(args.initial_state),
        urdf=args.urdf,
        joint=args.joint,
        progress=progress,
    )
    rec = load_recording(path)
    if args.preview is not None:
        plot_preview(path, args.preview)
    gt = rec.ground_truth
    data = {
        "recording": str(path),
        "object": rec.meta.object,
        "frames": rec.n_frames,
        "demos": len(rec.demos),
        "seed": args.seed,
        "noise": args.noise,
        "joints": [j.to_dict() for j in gt.joints] if gt else [],
        "preview": args.preview,
    }
    lines = [
        f"wrote {path}: {rec.meta.object}, {rec.n_frames} depth frames, {len(rec.demos)} demos"
    ]
    for j in data["joints"]:
        lines.append(
            f"  joint {j.get('name', '')}: {j['type']}, axis {np.round(j['axis'], 3).tolist()}, "
            f"range [{j['lower']:.3f}, {j['upper']:.3f}] {j['unit']}"
        )
    if args.preview:
        lines.append(f"preview: {args.preview}")
    return Output(data, "\n".join(lines))
