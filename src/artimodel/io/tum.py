"""A folder of 16-bit depth PNGs (TUM RGB-D layout, or just PNGs) to a recording.

TUM RGB-D layout (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats)::

    folder/
      depth.txt        "# comments", then one line per frame: "timestamp filename"
                       (e.g. "1305031102.160407 depth/1305031102.160407.png")
      depth/*.png      16-bit depth, ``depth_scale`` units per metre (TUM: 5000; Kinect mm: 1000)

Without depth.txt every ``*.png`` of the folder (or of its ``depth/`` subfolder) is a frame, in name
order; its time is the file name when that is a number (TUM names), else index / frame_rate.

A folder of point clouds (``*.pcd`` / ``*.ply``, e.g. written by PCL) becomes a recording of cloud
frames (``clouds/NNNNNN.pcd``, camera frame, float32), organised when a cloud has the camera's
height x width points.

The PNG units are copied as they are (the recording keeps ``depth_scale``), so depth is exact.
Frame times are seconds since the first frame; the first absolute timestamp is kept in meta.json
under ``source``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..progress import ProgressFn, report
from ..types import Intrinsics
from ..validation import check_transform
from .depth_png import read_depth_png
from .pointcloud import read_point_cloud
from .recording import RecordingMeta, RecordingWriter

__all__ = ["DepthFolderImportResult", "depth_folder_frames", "import_depth_folder"]


@dataclass
class DepthFolderImportResult:
    """What :func:`import_depth_folder` did: the recording, its frame count and time span [s]."""

    out: Path
    n_frames: int
    duration_s: float
    layout: str  # "tum" (depth.txt) or "plain"

    def to_dict(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "n_frames": self.n_frames,
            "duration_s": self.duration_s,
            "layout": self.layout,
        }


def _parse_depth_txt(path: Path) -> list[tuple[float, Path]]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"Cannot read {path} as text: {exc}") from exc
    frames = []
    for i, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) < 2:
            raise InputError(
                f"Expected 'timestamp filename' on line {i} of {path} (TUM RGB-D depth.txt), "
                f"got {line!r}"
            )
        try:
            t = float(parts[0])
        except ValueError:
            raise InputError(
                f"Expected a timestamp [s] first on line {i} of {path}, got {parts[0]!r}"
            ) from None
        if not np.isfinite(t):
            raise InputError(f"Expected a finite timestamp on line {i} of {path}, got {parts[0]!r}")
        frames.append((t, path.parent / parts[1]))
    if not frames:
        raise InputError(f"Expected at least one 'timestamp filename' line in {path}, found none")
    return frames


def depth_folder_frames(
    folder: str | os.PathLike[str], frame_rate: float = 30.0
) -> tuple[list[tuple[float, Path]], str]:
    """List the frames of a depth folder.

    Returns
    -------
    frames : list of (time [s], path)
        In order.
    layout : str
        "tum" when read from depth.txt, else "plain".
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(
            f"Expected a folder of depth PNGs at {folder}; it does not exist or is a file"
        )
    if not (np.isfinite(frame_rate) and frame_rate > 0):
        raise InputError(f"Expected a positive frame rate, got {frame_rate!r}")
    if (folder / "depth.txt").is_file():
        frames = _parse_depth_txt(folder / "depth.txt")
        missing = [p for _, p in frames if not p.is_file()]
        if missing:
            raise InputError(
                f"Expected the {len(frames)} depth images listed in {folder / 'depth.txt'}, "
                f"{len(missing)} are missing (first: {missing[0]})"
            )
        return frames, "tum"
    pngs = sorted(folder.glob("*.png")) or sorted((folder / "depth").glob("*.png"))
    if not pngs:
        pngs = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".pcd", ".ply"))
    if not pngs:
        raise InputError(
            f"Expected depth PNGs (or a TUM RGB-D depth.txt, or .pcd / .ply clouds) in {folder}, "
            "found none"
        )
    try:
        times = [float(p.stem) for p in pngs]
        if not all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
            raise ValueError
        order = np.argsort(times)
        return [(times[i], pngs[i]) for i in order], "plain"
    except ValueError:
        return [(i / frame_rate, p) for i, p in enumerate(pngs)], "plain"


def import_depth_folder(
    folder: str | os.PathLike[str],
    out: str | os.PathLike[str],
    intrinsics: Intrinsics,
    T_cam2world: ArrayLike | None = None,
    frame_rate: float = 30.0,
    object_name: str | None = None,
    progress: ProgressFn | None = None,
) -> DepthFolderImportResult:
    """Make a recording of a folder of 16-bit depth PNGs (see the module docstring).

    Parameters
    ----------
    folder : path
    out : path
        Recording directory, written atomically.
    intrinsics : Intrinsics
        Camera of the images, with their ``depth_scale`` (TUM: 5000, millimetres: 1000).
    T_cam2world : array-like, shape (4, 4), optional
        Camera pose in the world (default identity).
    frame_rate : float
        [Hz] for folders whose file names are not times.
    """
    frames, layout = depth_folder_frames(folder, frame_rate)
    T = np.eye(4) if T_cam2world is None else check_transform(T_cam2world, "T_cam2world")
    times: NDArray[np.float64] = np.array([t for t, _ in frames])
    if np.any(np.diff(times) <= 0):
        i = int(np.flatnonzero(np.diff(times) <= 0)[0])
        raise InputError(
            f"Expected strictly increasing timestamps in {folder}, got {times[i]!r} then "
            f"{times[i + 1]!r} ({frames[i + 1][1].name})"
        )
    rate = float(round(1.0 / np.median(np.diff(times)), 3)) if len(times) > 1 else frame_rate
    meta = RecordingMeta(
        object=object_name or Path(folder).resolve().name,
        intrinsics=intrinsics,
        T_cam2world=T,
        frame_rate=rate,
        extra={
            "source": {
                "kind": "depth-folder",
                "layout": layout,
                "folder": str(folder),
                "first_timestamp": float(times[0]),
            }  # fmt: skip
        },
    )
    with RecordingWriter(out, meta) as w:
        for k, (t, path) in enumerate(frames):
            if path.suffix.lower() in (".pcd", ".ply"):
                cloud = read_point_cloud(path)
                organised = (cloud.height, cloud.width) == (intrinsics.height, intrinsics.width)
                w.add_cloud(cloud.points, t - times[0], organized=organised)
                report(progress, "importing clouds", (k + 1) / len(frames))
                continue
            units = read_depth_png(path)
            if units.shape != (intrinsics.height, intrinsics.width):
                raise InputError(
                    f"Expected {intrinsics.height} x {intrinsics.width} px depth images (from the "
                    f"intrinsics --width/--height), got {units.shape[0]} x {units.shape[1]} in "
                    f"{path}"
                )
            w.add_frame(units, t - times[0])
            report(progress, "importing depth", (k + 1) / len(frames))
    return DepthFolderImportResult(
        out=Path(out),
        n_frames=len(frames),
        duration_s=float(times[-1] - times[0]),
        layout=layout,
    )
