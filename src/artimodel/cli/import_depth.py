"""``artimodel import-depth FOLDER --out RECORDING --fx .. --fy .. --cx .. --cy ..``: a folder of
16-bit depth PNGs (TUM RGB-D layout with depth.txt, or plain PNGs) becomes a recording."""

from __future__ import annotations

import argparse

from ..errors import InputError
from ..progress import StderrProgress
from .common import Output
from .import_bag import parse_transform

NAME = "import-depth"

__all__ = ["register", "run"]


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="convert a folder of 16-bit depth PNGs (TUM RGB-D layout) into a recording",
        description=(
            "Convert a folder of 16-bit depth PNGs into a recording. TUM RGB-D layout: depth.txt "
            "('timestamp filename' per line) beside depth/*.png, depth scale 5000 units per "
            "metre; a plain folder: every *.png in name order (times from numeric names, else "
            "--frame-rate); a folder of .pcd / .ply clouds: a recording of cloud frames. The "
            "intrinsics are given on the command line."
        ),
    )
    p.add_argument(
        "folder", metavar="FOLDER", help="the dataset folder (holding depth.txt or PNGs)"
    )
    p.add_argument("--out", required=True, metavar="RECORDING", help="recording directory to write")
    for name in ("fx", "fy", "cx", "cy"):
        p.add_argument(f"--{name}", type=float, required=True, metavar="PX", help=f"camera {name}")
    p.add_argument(
        "--width", type=int, metavar="PX", help="image width [px] (default: the first image's)"
    )
    p.add_argument(
        "--height", type=int, metavar="PX", help="image height [px] (default: the first image's)"
    )
    p.add_argument(
        "--depth-scale", type=float, default=5000.0, metavar="UNITS",
        help="PNG units per metre (default 5000, TUM RGB-D; Kinect millimetres: 1000)",
    )  # fmt: skip
    p.add_argument(
        "--T-cam2world", dest="T_cam2world", metavar="T", help="camera pose: 16 numbers or JSON"
    )
    p.add_argument(
        "--frame-rate", type=float, default=30.0, metavar="HZ", help="[Hz] when names are not times"
    )
    p.add_argument(
        "--object", metavar="NAME", help="object name for meta.json (default: the folder's name)"
    )
    return p


def run(args: argparse.Namespace) -> Output:
    from ..io.depth_png import read_depth_png
    from ..io.tum import depth_folder_frames, import_depth_folder
    from ..types import Intrinsics

    width, height = args.width, args.height
    if width is None or height is None:
        frames, _ = depth_folder_frames(args.folder, args.frame_rate)
        first = frames[0][1]
        if first.suffix.lower() in (".pcd", ".ply"):
            raise InputError(
                f"Expected --width and --height for a folder of point clouds ({first.name})"
            )
        h0, w0 = read_depth_png(first).shape
        width = w0 if width is None else width
        height = h0 if height is None else height
    try:
        intr = Intrinsics(
            width=width, height=height, fx=args.fx, fy=args.fy, cx=args.cx, cy=args.cy,
            depth_scale=args.depth_scale,
        )  # fmt: skip
    except InputError as exc:
        raise InputError(f"Bad intrinsics on the command line: {exc}") from exc
    result = import_depth_folder(
        args.folder,
        args.out,
        intr,
        T_cam2world=parse_transform(args.T_cam2world),
        frame_rate=args.frame_rate,
        object_name=args.object,
        progress=StderrProgress(enabled=not args.quiet),
    )
    text = (
        f"wrote {result.out}: {result.n_frames} depth frame(s) over {result.duration_s:.3f} s "
        f"({result.layout} layout, depth scale {args.depth_scale:g} per metre)"
    )
    return Output(data=result.to_dict(), text=text)
