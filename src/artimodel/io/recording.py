"""Recording directories on disk (DESIGN.md "On-disk formats"): what `artimodel simulate` writes and
what a real robot's logger can write.

    recording/
      meta.json               schema_version, object, camera (intrinsics, T_cam2world), rates, robot
      depth/000000.png        16-bit PNG, depth units (depth_scale per metre), 0 = no return
      depth/timestamps.csv    frame, t [s]
      clouds/000000.pcd       instead of depth/: point clouds in the camera frame (PCD, float32),
      clouds/timestamps.csv   organised (height x width as the intrinsics) or not; see points()
      robot/joint_positions.csv   frame, q_0..q_{n-1} [rad] (optional: arm joint positions)
      demos/demo_000.csv      t, x, y, z, fx, fy, fz  (end-effector position [m], force on the
                              object [N], world frame)
      ground_truth.json       simulator only: joints and per-frame joint states
      ground_truth/demo_000.csv   t, state (or state_0..), req_fx, req_fy, req_fz
      ground_truth/mask/000000.png  simulator only: 16-bit labels per pixel, 0 = background (floor,
                              wall), 1 = robot, 10 = object base, 11 + k = object link of joint k

Times are stored at 1 ns resolution (that of ROS time): :class:`RecordingWriter` rounds them with
:func:`quantize_time`, so that a recording survives a ROS bag round trip bit for bit.

A recording is written with :class:`RecordingWriter` into a temporary folder renamed into place on
success, and read with :func:`load_recording`, which checks every part and names the file and the
field at fault.
"""

from __future__ import annotations

import io
import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, RecordingError
from ..types import SCHEMA_VERSION, Intrinsics, Joint
from ..validation import check_transform
from .atomic import atomic_directory, atomic_write_json, atomic_write_text
from .depth_png import depth_from_units, depth_to_units, read_depth_png, write_depth_png
from .pointcloud import read_pcd, write_pcd

__all__ = [
    "Demonstration",
    "DemoTruth",
    "GroundTruth",
    "RecordingMeta",
    "Recording",
    "RecordingWriter",
    "load_recording",
    "read_csv_table",
    "write_csv_table",
    "load_meta",
    "quantize_time",
]

DEMO_COLUMNS = ("t", "x", "y", "z", "fx", "fy", "fz")


def quantize_time(t: ArrayLike) -> NDArray[np.float64]:
    """Round times [s] to whole nanoseconds (ROS time resolution); same shape as ``t``."""
    arr = np.asarray(t, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError("Expected finite times, got NaN/Inf; remove the invalid samples first")
    return np.round(arr * 1e9) / 1e9


@dataclass(eq=False)
class Demonstration:
    """One kinesthetic demonstration.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
        Time [s], strictly increasing.
    position : ndarray, shape (n_samples, 3)
        End-effector (handle) position, world frame [m].
    force : ndarray, shape (n_samples, 3)
        Task-space force applied on the object, world frame [N].
    """

    t: NDArray[np.float64]
    position: NDArray[np.float64]
    force: NDArray[np.float64]

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        self.position = np.asarray(self.position, dtype=np.float64).reshape(-1, 3)
        self.force = np.asarray(self.force, dtype=np.float64).reshape(-1, 3)
        n = len(self.t)
        if self.position.shape != (n, 3) or self.force.shape != (n, 3):
            raise InputError(
                f"Expected demonstration arrays with n_samples={n} rows, got position "
                f"{self.position.shape} and force {self.force.shape}"
            )

    @property
    def n_samples(self) -> int:
        return len(self.t)

    def as_table(self) -> NDArray[np.float64]:
        """Return shape (n_samples, 7): t, x, y, z, fx, fy, fz."""
        return np.column_stack([self.t, self.position, self.force])


@dataclass(eq=False)
class DemoTruth:
    """Simulator ground truth of one demonstration.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
    state : ndarray, shape (n_samples, n_joints)
        Joint state(s) [rad or m].
    required_force : ndarray, shape (n_samples, 3)
        Force on the handle that the object's dynamics demand [N], world frame.
    """

    t: NDArray[np.float64]
    state: NDArray[np.float64]
    required_force: NDArray[np.float64]

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        self.state = np.asarray(self.state, dtype=np.float64).reshape(len(self.t), -1)
        self.required_force = np.asarray(self.required_force, dtype=np.float64).reshape(-1, 3)


@dataclass(eq=False)
class GroundTruth:
    """Simulator ground truth of a recording.

    Attributes
    ----------
    joints : list of Joint, length n_joints
    frame_states : ndarray, shape (n_frames, n_joints)
    demos : list of DemoTruth
    extra : dict
        Anything else the simulator knows (link names, handle offset, ...), JSON-serialisable.
    """

    joints: list[Joint]
    frame_states: NDArray[np.float64]
    demos: list[DemoTruth] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frame_states = np.asarray(self.frame_states, dtype=np.float64).reshape(
            -1, max(len(self.joints), 1)
        )


@dataclass(eq=False)
class RecordingMeta:
    """Contents of meta.json.

    Attributes
    ----------
    object : str
    intrinsics : Intrinsics
    T_cam2world : ndarray, shape (4, 4)
    frame_rate, force_rate : float
        [Hz]
    robot : dict
        {"urdf": str, "T_base2world": 4x4 list, "joint_names": [...]} when the arm is in view.
    extra : dict
        Other keys of meta.json (seed, noise, simulator parameters), kept as they are.
    """

    object: str
    intrinsics: Intrinsics
    T_cam2world: NDArray[np.float64]
    frame_rate: float = 30.0
    force_rate: float = 1000.0
    robot: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        cam = self.intrinsics.to_dict()
        cam["T_cam2world"] = np.asarray(self.T_cam2world, dtype=float).tolist()
        d: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "object": self.object,
            "camera": cam,
            "frame_rate": float(self.frame_rate),
            "force_rate": float(self.force_rate),
        }
        if self.robot:
            d["robot"] = self.robot
        d.update({k: v for k, v in self.extra.items() if k not in d})
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "meta.json") -> RecordingMeta:
        if not isinstance(d, dict):
            raise RecordingError(f"Expected a JSON object in {source}, got {type(d).__name__}")
        version = d.get("schema_version")
        if version != SCHEMA_VERSION:
            raise RecordingError(
                f"Expected schema_version {SCHEMA_VERSION} in {source}, got {version!r}; "
                "re-record or convert the recording with this artimodel version"
            )
        cam = d.get("camera")
        if not isinstance(cam, dict):
            raise RecordingError(f"Expected a 'camera' object in {source}, got {cam!r}")
        try:
            intr = Intrinsics.from_dict(cam)
        except InputError as exc:
            raise RecordingError(f"Bad 'camera' in {source}: {exc}") from exc
        except (TypeError, ValueError, OverflowError) as exc:  # e.g. fx = 1e400 as an integer
            raise RecordingError(
                f"Bad 'camera' in {source}: expected finite numbers, got "
                f"{type(exc).__name__}: {exc}"
            ) from exc
        if "T_cam2world" not in cam:
            raise RecordingError(f"Expected field 'camera.T_cam2world' (4x4) in {source}")
        try:
            T = check_transform(cam["T_cam2world"], "camera.T_cam2world")
        except InputError as exc:
            raise RecordingError(f"Bad field in {source}: {exc}") from exc
        rates = {}
        for key, default in (("frame_rate", 30.0), ("force_rate", 1000.0)):
            v = d.get(key, default)
            if not _is_positive_finite(v):
                raise RecordingError(
                    f"Expected a positive number for '{key}' in {source}, got {v!r}"
                )
            rates[key] = float(v)
        robot = d.get("robot") or {}
        if not isinstance(robot, dict):
            raise RecordingError(f"Expected 'robot' to be a JSON object in {source}, got {robot!r}")
        known = {"schema_version", "object", "camera", "frame_rate", "force_rate", "robot"}
        return cls(
            object=str(d.get("object", "unknown")),
            intrinsics=intr,
            T_cam2world=T,
            robot=dict(robot),
            extra={k: v for k, v in d.items() if k not in known},
            **rates,
        )


def _is_positive_finite(v: Any) -> bool:
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v) and v > 0
    except OverflowError:  # an integer too large for a float
        return False


def write_csv_table(path: str | os.PathLike[str], columns: list[str], table: ArrayLike) -> Path:
    """Write a numeric table with a header line, full float64 precision, atomically.

    Parameters
    ----------
    columns : list of str, length n_columns
    table : array-like, shape (n_rows, n_columns)
    """
    arr = np.asarray(table, dtype=np.float64).reshape(-1, len(columns))
    buf = io.StringIO()
    np.savetxt(buf, arr, fmt="%.17g", delimiter=",", header=",".join(columns), comments="")
    return atomic_write_text(path, buf.getvalue())


def read_csv_table(
    path: str | os.PathLike[str], columns: list[str] | tuple[str, ...] | None = None
) -> tuple[list[str], NDArray[np.float64]]:
    """Read a numeric CSV table with a header line.

    Parameters
    ----------
    columns : sequence of str, optional
        The exact header expected; a mismatch raises a RecordingError naming the file.

    Returns
    -------
    header : list of str
    table : ndarray, shape (n_rows, n_columns)
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"Expected the file {path}, it does not exist")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"Cannot read {path} as text: {exc}") from exc
    lines = text.splitlines()
    if not lines:
        raise RecordingError(f"Expected a header line in {path}, the file is empty")
    header = [c.strip() for c in lines[0].split(",")]
    if columns is not None and header != list(columns):
        raise RecordingError(
            f"Expected columns {','.join(columns)} in {path}, got {','.join(header)}"
        )
    rows = []
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split(",")
        if len(parts) != len(header):
            raise RecordingError(
                f"Expected {len(header)} values on line {i} of {path}, got {len(parts)}"
            )
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise RecordingError(f"Expected numbers on line {i} of {path}, got {line!r}") from None
    table = np.array(rows, dtype=np.float64).reshape(-1, len(header))
    if not np.all(np.isfinite(table)):
        r = int(np.argwhere(~np.isfinite(table))[0, 0]) + 2
        raise RecordingError(f"Expected finite numbers in {path}, found NaN/Inf on line {r}")
    return header, table


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise RecordingError(f"Expected the file {path}, it does not exist")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordingError(f"Cannot parse {path} as JSON: {exc}") from exc


def load_meta(path: str | os.PathLike[str]) -> RecordingMeta:
    """Read a meta.json (of a recording, or standalone for `artimodel skeleton --meta`)."""
    path = Path(path)
    return RecordingMeta.from_dict(_read_json(path), source=str(path))


def _state_columns(n_joints: int) -> list[str]:
    return ["state"] if n_joints == 1 else [f"state_{i}" for i in range(n_joints)]


class Recording:
    """A recording directory opened for reading. Frames load lazily, one at a time.

    Frames are depth images (``depth/``) or point clouds (``clouds/``); ``depth(i)``,
    ``depth_units(i)``, ``cloud(i)`` and ``points(i)`` work for both.

    Attributes
    ----------
    path : Path
    meta : RecordingMeta
    frame_kind : {"depth", "cloud"}
    timestamps : ndarray, shape (n_frames,)
    robot_positions : ndarray, shape (n_frames, n_arm_joints) or None
    demos : list of Demonstration
    ground_truth : GroundTruth or None
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise RecordingError(
                f"Expected a recording directory at {self.path}; it does not exist or is not a "
                "folder (make one with `artimodel simulate` or `artimodel import-bag`)"
            )
        self.meta = load_meta(self.path / "meta.json")
        depth_dir = self.path / "depth"
        cloud_dir = self.path / "clouds"
        has_depth = (depth_dir / "timestamps.csv").exists()
        has_cloud = (cloud_dir / "timestamps.csv").exists()
        if has_depth and has_cloud:
            raise RecordingError(
                f"Expected either depth/ or clouds/ frames in {self.path}, found both; "
                "keep one of them"
            )
        #: "depth" (16-bit PNG frames) or "cloud" (PCD frames)
        self.frame_kind = "cloud" if has_cloud else "depth"
        frame_dir = cloud_dir if has_cloud else depth_dir
        if has_depth or has_cloud:
            _, ts = read_csv_table(frame_dir / "timestamps.csv", ["frame", "t"])
            if not np.array_equal(ts[:, 0], np.arange(len(ts))):
                raise RecordingError(
                    f"Expected frames 0..{len(ts) - 1} in order in {frame_dir / 'timestamps.csv'}"
                )
            self.timestamps = ts[:, 1]
        else:
            self.timestamps = np.zeros(0)
        for i in range(len(self.timestamps)):
            if not self._frame_path(i).is_file():
                raise RecordingError(
                    f"Expected the frame file {self._frame_path(i)}, it is missing"
                )
        robot_csv = self.path / "robot" / "joint_positions.csv"
        self.robot_positions = None
        if robot_csv.exists():
            header, table = read_csv_table(robot_csv)
            if header[0] != "frame" or len(table) != len(self.timestamps):
                raise RecordingError(
                    f"Expected {robot_csv} to start with a 'frame' column and hold one row per "
                    f"depth frame ({len(self.timestamps)}), got {header[0]!r} and {len(table)} rows"
                )
            self.robot_positions = table[:, 1:]
        self.demos = [
            Demonstration(t=tab[:, 0], position=tab[:, 1:4], force=tab[:, 4:7])
            for tab in (
                read_csv_table(p, DEMO_COLUMNS)[1]
                for p in sorted((self.path / "demos").glob("*.csv"))
            )
        ]
        for p, demo in zip(sorted((self.path / "demos").glob("*.csv")), self.demos, strict=True):
            if demo.n_samples and np.any(np.diff(demo.t) <= 0):
                raise RecordingError(f"Expected strictly increasing times in column 't' of {p}")
        self.ground_truth = self._load_ground_truth()

    def _frame_path(self, i: int) -> Path:
        if self.frame_kind == "cloud":
            return self.path / "clouds" / f"{i:06d}.pcd"
        return self.path / "depth" / f"{i:06d}.png"

    def _check_index(self, i: int) -> int:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise InputError(f"Expected an integer frame index, got {i!r}")
        if not 0 <= i < self.n_frames:
            raise InputError(f"Expected a frame index in [0, {self.n_frames}), got {i}")
        return int(i)

    def cloud(self, i: int) -> NDArray[np.float64]:
        """Points of frame ``i`` in the camera frame, shape (n_points, 3); an organised cloud
        (or a depth frame) has one row per pixel, row-major, NaN where there is no return.

        For depth recordings the cloud is back-projected from the depth image.
        """
        i = self._check_index(i)
        intr = self.intrinsics
        if self.frame_kind == "depth":
            from ..geometry import points_from_depth

            depth = self.depth(i)
            pts = np.full((intr.height * intr.width, 3), np.nan)
            valid, pix = points_from_depth(depth, intr)
            pts[pix[:, 0] * intr.width + pix[:, 1]] = valid
            return pts
        pc = read_pcd(self._frame_path(i))
        return pc.points

    @property
    def n_frames(self) -> int:
        return len(self.timestamps)

    @property
    def intrinsics(self) -> Intrinsics:
        return self.meta.intrinsics

    def depth_units(self, i: int) -> NDArray[np.uint16]:
        """Raw depth units of frame ``i``, shape (height, width), uint16."""
        i = self._check_index(i)
        intr = self.intrinsics
        if self.frame_kind == "cloud":
            return depth_to_units(self._cloud_depth(i), intr.depth_scale)
        return read_depth_png(self._frame_path(i), (intr.height, intr.width))

    def _cloud_depth(self, i: int) -> NDArray[np.float64]:
        """Depth image [m] of cloud frame ``i``: the z of an organised cloud of the camera's
        size, else the cloud projected with the intrinsics (nearest point wins)."""
        from ..geometry import depth_from_points

        intr = self.intrinsics
        pc = read_pcd(self._frame_path(i))
        if (pc.height, pc.width) == (intr.height, intr.width):
            z = pc.points[:, 2].reshape(intr.height, intr.width).copy()
            z[~np.isfinite(z) | (z <= 0)] = 0.0
            return z
        return depth_from_points(pc.valid_points(), intr)

    def depth(self, i: int) -> NDArray[np.float64]:
        """Metric depth of frame ``i``, shape (height, width) [m], 0 = no return.

        For a cloud recording: the z of an organised cloud (exact), or the cloud projected
        through the intrinsics."""
        if self.frame_kind == "cloud":
            return self._cloud_depth(self._check_index(i))
        return depth_from_units(self.depth_units(i), self.intrinsics.depth_scale)

    def points(self, i: int) -> NDArray[np.float64]:
        """Points of frame ``i`` in the world frame, shape (n_points, 3): the valid depth pixels
        (row-major), or the finite points of the frame's cloud."""
        from ..geometry import points_from_depth, transform_points

        if self.frame_kind == "cloud":
            pc = read_pcd(self._frame_path(self._check_index(i)))
            return transform_points(pc.valid_points(), self.meta.T_cam2world)
        pts, _ = points_from_depth(self.depth(i), self.intrinsics, self.meta.T_cam2world)
        return pts

    def mask(self, i: int) -> NDArray[np.uint16] | None:
        """Simulator label mask of frame ``i``, shape (height, width), or None (see module doc)."""
        i = self._check_index(i)
        p = self.path / "ground_truth" / "mask" / f"{i:06d}.png"
        if not p.exists():
            return None
        intr = self.intrinsics
        m = read_depth_png(p, (intr.height, intr.width))
        if m.shape != (intr.height, intr.width):
            raise RecordingError(
                f"Expected a {intr.height} x {intr.width} px mask in {p} (from meta.json), got "
                f"{m.shape[0]} x {m.shape[1]}"
            )
        return m

    def iter_depth(self) -> Iterator[NDArray[np.float64]]:
        for i in range(self.n_frames):
            yield self.depth(i)

    def _load_ground_truth(self) -> GroundTruth | None:
        gt_path = self.path / "ground_truth.json"
        if not gt_path.exists():
            return None
        d = _read_json(gt_path)
        if not isinstance(d, dict):
            raise RecordingError(f"Expected a JSON object in {gt_path}, got {type(d).__name__}")
        try:
            joints = [Joint.from_dict(j) for j in d["joints"]]
        except InputError as exc:
            raise RecordingError(f"Bad joint in {gt_path}: {exc}") from exc
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise RecordingError(
                f"Expected a list of joints in 'joints' of {gt_path}: {exc}"
            ) from exc
        try:
            states = np.asarray(d.get("frame_states", []), dtype=np.float64)
            states = states.reshape(-1, max(len(joints), 1))
        except (TypeError, ValueError) as exc:
            raise RecordingError(
                f"Expected 'frame_states' in {gt_path} as one row of {len(joints)} numbers per "
                f"frame: {exc}"
            ) from exc
        demos = []
        cols = ["t", *_state_columns(len(joints)), "req_fx", "req_fy", "req_fz"]
        for p in sorted((self.path / "ground_truth").glob("demo_*.csv")):
            tab = read_csv_table(p, cols)[1]
            demos.append(DemoTruth(t=tab[:, 0], state=tab[:, 1:-3], required_force=tab[:, -3:]))
        extra = {k: v for k, v in d.items() if k not in ("joints", "frame_states")}
        return GroundTruth(joints=joints, frame_states=states, demos=demos, extra=extra)


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Open and check a recording directory (see module docstring)."""
    return Recording(path)


class RecordingWriter:
    """Write a recording into a temporary folder; it appears at ``path`` only when complete.

    Use as a context manager::

        with RecordingWriter(out, meta) as w:
            w.add_frame(depth_m, t, robot_q)
            w.add_demo(demo, truth)
            w.set_ground_truth(joints, frame_states)
    """

    def __init__(self, path: str | os.PathLike[str], meta: RecordingMeta) -> None:
        self.path = Path(path)
        self.meta = meta
        self._ctx = None
        self._dir: Path | None = None
        self._times: list[float] = []
        self._robot: list[NDArray[np.float64]] = []
        self._n_demos = 0
        self._gt: dict[str, Any] | None = None
        self._kind: str | None = None  # "depth" or "cloud", set by the first frame

    def __enter__(self) -> RecordingWriter:
        self._ctx = atomic_directory(self.path)
        self._dir = self._ctx.__enter__()
        (self._dir / "depth").mkdir()
        (self._dir / "demos").mkdir()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        assert self._ctx is not None and self._dir is not None
        if exc_type is None:
            try:
                self._finish()
            except BaseException as err:
                self._ctx.__exit__(type(err), err, err.__traceback__)
                raise
        return bool(self._ctx.__exit__(exc_type, exc, tb))

    def add_frame(
        self,
        depth_m: ArrayLike,
        t: float,
        robot_positions: ArrayLike | None = None,
        mask: ArrayLike | None = None,
    ) -> None:
        """Add depth frame number len(frames), shape (height, width) [m] (or uint16 units), with
        the arm's joint positions and, for simulated recordings, the label mask (see module doc)."""
        assert self._dir is not None, "use RecordingWriter as a context manager"
        self._set_kind("depth")
        d = np.asarray(depth_m)
        intr = self.meta.intrinsics
        if d.shape != (intr.height, intr.width):
            raise InputError(
                f"Expected a depth frame of {intr.height} x {intr.width}, got {d.shape}"
            )
        units = d if d.dtype == np.uint16 else depth_to_units(d, intr.depth_scale)
        write_depth_png(self._dir / "depth" / f"{len(self._times):06d}.png", units)
        self._times.append(float(quantize_time(t)))
        if robot_positions is not None:
            self._robot.append(np.asarray(robot_positions, dtype=np.float64).reshape(-1))
        if mask is not None:
            mask_dir = self._dir / "ground_truth" / "mask"
            mask_dir.mkdir(parents=True, exist_ok=True)
            m = np.asarray(mask)
            if m.shape != d.shape:
                raise InputError(f"Expected a mask of shape {d.shape}, got {m.shape}")
            write_depth_png(mask_dir / f"{len(self._times) - 1:06d}.png", m.astype(np.uint16))

    def _set_kind(self, kind: str) -> None:
        if self._kind not in (None, kind):
            raise InputError(
                f"Expected only {self._kind} frames in one recording, got a {kind} frame; "
                "a recording holds depth images or point clouds, not both"
            )
        self._kind = kind

    def add_cloud(
        self,
        points_cam: ArrayLike,
        t: float,
        robot_positions: ArrayLike | None = None,
        organized: bool = False,
    ) -> None:
        """Add point-cloud frame number len(frames) (clouds/NNNNNN.pcd, float32, binary).

        Parameters
        ----------
        points_cam : array-like, shape (n_points, 3)
            Points in the camera frame [m]; NaN rows mark pixels without a return.
        t : float
            Time [s].
        robot_positions : array-like, shape (n_arm_joints,), optional
        organized : bool
            The cloud has one point per pixel (n_points = height * width of the intrinsics,
            row-major); it is stored organised so that ``Recording.depth`` is exact.
        """
        assert self._dir is not None, "use RecordingWriter as a context manager"
        self._set_kind("cloud")
        pts = np.asarray(points_cam, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InputError(f"Expected a cloud with shape (n_points, 3), got shape {pts.shape}")
        intr = self.meta.intrinsics
        width, height = len(pts), 1
        if organized:
            if len(pts) != intr.width * intr.height:
                raise InputError(
                    f"Expected an organised cloud of {intr.height} x {intr.width} points (from the "
                    f"intrinsics), got {len(pts)} points"
                )
            width, height = intr.width, intr.height
        cloud_dir = self._dir / "clouds"
        cloud_dir.mkdir(exist_ok=True)
        # binary, not binary_compressed: 30x faster to read and write (pure-Python LZF)
        write_pcd(
            cloud_dir / f"{len(self._times):06d}.pcd",
            pts,
            data="binary",
            width=width,
            height=height,
        )
        self._times.append(float(quantize_time(t)))
        if robot_positions is not None:
            self._robot.append(np.asarray(robot_positions, dtype=np.float64).reshape(-1))

    def set_robot_positions(self, positions: ArrayLike) -> None:
        """Set the arm's joint positions of every frame at once, shape (n_frames, n_arm_joints)
        (replacing those given to add_frame / add_cloud); checked against the frame count when
        the recording is finished."""
        q = np.asarray(positions, dtype=np.float64)
        if q.ndim != 2:
            raise InputError(
                f"Expected robot positions with shape (n_frames, n_joints), got {q.shape}"
            )
        self._robot = list(q)

    def add_demo(self, demo: Demonstration, truth: DemoTruth | None = None) -> None:
        """Add demonstration number n_demos (and its ground truth, for simulated recordings)."""
        assert self._dir is not None, "use RecordingWriter as a context manager"
        name = f"demo_{self._n_demos:03d}.csv"
        table = demo.as_table()
        table[:, 0] = quantize_time(table[:, 0])
        if np.any(np.diff(table[:, 0]) <= 0):
            raise InputError(
                f"Expected strictly increasing demonstration times (at 1 ns resolution) for {name}"
            )
        if not np.all(np.isfinite(table)):
            raise InputError(f"Expected finite positions and forces for {name}, got NaN/Inf")
        write_csv_table(self._dir / "demos" / name, list(DEMO_COLUMNS), table)
        if truth is not None:
            (self._dir / "ground_truth").mkdir(exist_ok=True)
            n_j = truth.state.shape[1]
            cols = ["t", *_state_columns(n_j), "req_fx", "req_fy", "req_fz"]
            write_csv_table(
                self._dir / "ground_truth" / name,
                cols,
                np.column_stack([quantize_time(truth.t), truth.state, truth.required_force]),
            )
        self._n_demos += 1

    def set_ground_truth(
        self, joints: list[Joint], frame_states: ArrayLike, extra: dict[str, Any] | None = None
    ) -> None:
        """Set the joints and per-frame joint states, shape (n_frames, n_joints)."""
        states = np.asarray(frame_states, dtype=np.float64).reshape(-1, max(len(joints), 1))
        self._gt = {
            "joints": [j.to_dict() for j in joints],
            "frame_states": states.tolist(),
            **(extra or {}),
        }

    def _finish(self) -> None:
        assert self._dir is not None
        atomic_write_json(self._dir / "meta.json", self.meta.to_dict())
        frame_dir = "depth"
        if self._kind == "cloud":
            frame_dir = "clouds"
            (self._dir / "depth").rmdir()
        if self._robot and len(self._robot) != len(self._times):
            raise InputError(
                f"Expected robot positions with every frame or with none, got {len(self._robot)} "
                f"for {len(self._times)} frames"
            )
        write_csv_table(
            self._dir / frame_dir / "timestamps.csv",
            ["frame", "t"],
            np.column_stack([np.arange(len(self._times)), self._times]),
        )
        if self._robot:
            (self._dir / "robot").mkdir()
            q = np.vstack(self._robot)
            write_csv_table(
                self._dir / "robot" / "joint_positions.csv",
                ["frame", *[f"q_{i}" for i in range(q.shape[1])]],
                np.column_stack([np.arange(len(q)), q]),
            )
        if self._gt is not None:
            atomic_write_json(self._dir / "ground_truth.json", self._gt)
