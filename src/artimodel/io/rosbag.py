"""ROS bags to recordings and back, through ``rosbags`` (pure Python; no ROS installation needed).

Reads ROS 1 ``.bag`` files and ROS 2 bags (a folder with metadata.yaml, or a bare ``.db3`` /
``.mcap`` file):

=====================================  ==========================================================
message                                becomes
=====================================  ==========================================================
sensor_msgs/Image 16UC1 (or mono16)    depth/NNNNNN.png, the units as they are (millimetres:
                                       ``depth_scale`` 1000, REP 118)
sensor_msgs/Image 32FC1 [m]            depth/NNNNNN.png, rounded to 1 / ``depth_scale`` m
sensor_msgs/PointCloud2                clouds/NNNNNN.pcd (x, y, z as float32, camera frame)
sensor_msgs/CameraInfo                 meta.json camera (width, height, fx, fy, cx, cy from K)
geometry_msgs/WrenchStamped            demos/demo_KKK.csv force columns (one demo per burst of
                                       samples, bursts split at gaps longer than ``demo_gap_s``)
geometry_msgs/PoseStamped or TF        demos/demo_KKK.csv position columns, synchronised to the
                                       wrench stamps (exact at equal stamps, else linear)
tf2_msgs/TFMessage (/tf, /tf_static)   camera.T_cam2world (world frame -> image frame_id)
sensor_msgs/JointState                 robot/joint_positions.csv (the state at each frame stamp)
=====================================  ==========================================================

Times: a message's header stamp (its bag time when the stamp is zero). Frame times are seconds since
the first frame, each demonstration's times seconds since its first sample; the absolute stamps [ns]
are kept in meta.json under ``source``. :func:`export_bag` writes a recording as a bag that
:func:`import_bag` reads back to the same arrays (times to the nanosecond of ROS time).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..progress import ProgressFn, report
from ..types import Intrinsics
from ..validation import check_transform
from .depth_png import depth_to_units
from .recording import Demonstration, Recording, RecordingMeta, RecordingWriter, load_recording

__all__ = ["BagTopic", "BagImportResult", "bag_topics", "import_bag", "export_bag", "TfBuffer"]

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POINT_CLOUD = "sensor_msgs/msg/PointCloud2"
WRENCH = "geometry_msgs/msg/WrenchStamped"
POSE = "geometry_msgs/msg/PoseStamped"
TF = "tf2_msgs/msg/TFMessage"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"

#: Topic on which :func:`export_bag` stores what a bag cannot say by itself (object name, rates,
#: the exact camera pose, the time origin of the frames and of each demonstration), as JSON.
RECORDING_META_TOPIC = "/artimodel/recording"

_TF_MSGDEF = "geometry_msgs/TransformStamped[] transforms\n"


def _require_rosbags() -> None:
    try:
        import rosbags  # noqa: F401
    except ImportError as exc:  # pragma: no cover - rosbags is in the dev environment
        raise ImportError(
            "Reading and writing ROS bags needs the 'rosbags' package: pip install 'artimodel[ros]'"
        ) from exc


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag: name, message type (``pkg/msg/Type``) and message count."""

    name: str
    msgtype: str
    count: int


@dataclass
class BagImportResult:
    """What :func:`import_bag` did.

    Attributes
    ----------
    out : Path
        The recording written.
    topics : dict of str to str
        Role ("depth", "camera_info", "wrench", "pose", "tf", "joint_state") -> topic used.
    n_frames, n_demos : int
    frame_kind : str
        "depth" or "cloud".
    notes : list of str
        Assumptions made (identity T_cam2world, forces taken as world-frame, dropped samples...).
    """

    out: Path
    topics: dict[str, str]
    n_frames: int
    n_demos: int
    frame_kind: str
    notes: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "out": str(self.out),
            "topics": dict(self.topics),
            "n_frames": self.n_frames,
            "n_demos": self.n_demos,
            "frame_kind": self.frame_kind,
            "notes": list(self.notes),
        }


# ----------------------------------------------------------------------------------------------
# Reading


class _Bag:
    """An open bag (AnyReader) with errors turned into InputError naming the file."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        _require_rosbags()
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"Expected a ROS bag at {self.path}; no such file or folder")
        if self.path.is_file() and self.path.stat().st_size == 0:
            raise InputError(f"Expected a ROS bag in {self.path}, got an empty file")
        if self.path.is_file() and self.path.suffix not in (".bag", ".db3", ".mcap"):
            raise InputError(
                f"Expected a ROS 1 .bag file, a ROS 2 bag folder, or a .db3 / .mcap file, got "
                f"{self.path}"
            )
        store = Stores.ROS1_NOETIC if self.path.suffix == ".bag" else Stores.ROS2_HUMBLE
        try:
            self.reader = AnyReader([self.path], default_typestore=get_typestore(store))
            self.reader.open()
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - any failure here means a damaged or foreign file
            raise InputError(
                f"Cannot read {self.path} as a ROS bag ({type(exc).__name__}: {exc}); expected a "
                "ROS 1 .bag or a ROS 2 sqlite3 / MCAP bag"
            ) from exc

    def close(self) -> None:
        with contextlib.suppress(Exception):  # closing a broken reader must not mask the cause
            self.reader.close()

    def __enter__(self) -> _Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def topics(self) -> list[BagTopic]:
        out = []
        for name, info in sorted(self.reader.topics.items()):
            out.append(BagTopic(name, str(info.msgtype), int(info.msgcount)))
        return out

    def messages(self, topics: list[str]) -> Iterator[tuple[str, int, Any]]:
        """Yield (topic, bag time [ns], message) for the given topics, in bag-time order."""
        conns = [c for c in self.reader.connections if c.topic in topics]
        if not conns:
            return
        try:
            for conn, t_ns, raw in self.reader.messages(connections=conns):
                yield conn.topic, int(t_ns), self.reader.deserialize(raw, conn.msgtype)
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001
            raise InputError(
                f"Cannot read the messages of {self.path} ({type(exc).__name__}: {exc}); the bag "
                "is damaged or truncated"
            ) from exc


def bag_topics(path: str | os.PathLike[str]) -> list[BagTopic]:
    """Topics of a bag, sorted by name."""
    with _Bag(path) as bag:
        return bag.topics()


def _topic_list(topics: list[BagTopic]) -> str:
    if not topics:
        return "the bag holds no topics"
    return "the bag holds: " + "; ".join(f"{t.name} ({t.msgtype}, {t.count} msgs)" for t in topics)


def _pick(
    topics: list[BagTopic],
    name: str | None,
    types: tuple[str, ...],
    role: str,
    option: str,
    required: bool,
    prefer: str = "",
) -> BagTopic | None:
    by_name = {t.name: t for t in topics}
    if name is not None:
        if name not in by_name:
            raise InputError(
                f"Expected the {role} topic {name!r} in the bag, it is not there; "
                f"{_topic_list(topics)}. Pass one of them with {option}"
            )
        t = by_name[name]
        if t.msgtype not in types:
            raise InputError(
                f"Expected the {role} topic {name!r} to carry {' or '.join(types)}, got "
                f"{t.msgtype}; {_topic_list(topics)}"
            )
        return t
    cands = [t for t in topics if t.msgtype in types and t.count > 0]
    if len(cands) > 1:
        # Prefer the type listed first, then names containing `prefer`, then the same namespace.
        first = [t for t in cands if t.msgtype == types[0]] or cands
        cands = [t for t in first if prefer and prefer in t.name.lower()] or first
    if len(cands) == 1:
        return cands[0]
    if len(cands) > 1:
        raise InputError(
            f"Found several {role} topics ({', '.join(t.name for t in cands)}); name one with "
            f"{option}"
        )
    if required:
        raise InputError(
            f"Expected a {role} topic ({' or '.join(types)}) in the bag, found none; "
            f"{_topic_list(topics)}. Name one with {option}"
        )
    return None


def _stamp_ns(msg: Any, bag_ns: int) -> int:
    header = getattr(msg, "header", None)
    if header is None:
        return bag_ns
    st = header.stamp
    ns = int(st.sec) * 1_000_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))
    return ns if ns > 0 else bag_ns


def _image_units(msg: Any, depth_scale: float, where: str) -> NDArray[np.uint16]:
    """Depth image message -> uint16 units, shape (height, width)."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    enc = str(msg.encoding).strip().upper()
    data = np.asarray(msg.data, dtype=np.uint8)
    if enc in ("16UC1", "MONO16"):
        nbytes, dt = 2, np.dtype(">u2" if msg.is_bigendian else "<u2")
    elif enc == "32FC1":
        nbytes, dt = 4, np.dtype(">f4" if msg.is_bigendian else "<f4")
    else:
        raise InputError(
            f"Expected depth images with encoding 16UC1 (millimetres) or 32FC1 (metres) in "
            f"{where}, "
            f"got {msg.encoding!r}; choose the depth topic with --depth-topic"
        )
    if h <= 0 or w <= 0 or step < w * nbytes or data.size < step * h:
        raise InputError(
            f"Expected an image of {h} x {w} px with a row step >= {w * nbytes} bytes in {where}, "
            f"got step {step} and {data.size} bytes of data"
        )
    rows = data[: step * h].reshape(h, step)[:, : w * nbytes]
    arr = np.ascontiguousarray(rows).view(dt).reshape(h, w)
    if enc == "32FC1":
        return depth_to_units(arr.astype(np.float64), depth_scale)
    return arr.astype(np.uint16)


_PF_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def _cloud_points(msg: Any, where: str) -> NDArray[np.float64]:
    """PointCloud2 -> points, shape (height * width, 3), row-major (NaN kept)."""
    fields = {f.name: f for f in msg.fields}
    missing = [c for c in "xyz" if c not in fields]
    if missing:
        raise InputError(
            f"Expected fields x, y, z in the PointCloud2 of {where}, got {sorted(fields)}"
        )
    h, w, ps, rs = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    order = ">" if msg.is_bigendian else "<"
    if h < 0 or w < 0 or ps <= 0 or rs < w * ps or data.size < rs * h:
        raise InputError(
            f"Expected {h} rows of {w} points ({ps} bytes each) in the PointCloud2 of {where}, "
            f"got row step {rs} and {data.size} bytes"
        )
    cols = []
    for c in "xyz":
        f = fields[c]
        if int(f.datatype) not in (7, 8):
            raise InputError(
                f"Expected float32 or float64 field {c!r} in {where}, got datatype {f.datatype}"
            )
        dt = np.dtype(order + _PF_TYPES[int(f.datatype)])
        if int(f.offset) + dt.itemsize > ps:
            raise InputError(f"Expected field {c!r} inside the point step in {where}")
        rows = data[: rs * h].reshape(h, rs)[:, : w * ps].reshape(h * w, ps)
        col = np.ascontiguousarray(rows[:, int(f.offset) : int(f.offset) + dt.itemsize])
        cols.append(col.view(dt).reshape(-1).astype(np.float64))
    return np.column_stack(cols) if cols[0].size else np.zeros((0, 3))


def _intrinsics_from_info(msg: Any, depth_scale: float, where: str) -> Intrinsics:
    K = getattr(msg, "k", None)
    if K is None:
        K = msg.K
    K = np.asarray(K, dtype=np.float64).reshape(-1)
    if K.shape != (9,):
        raise InputError(f"Expected a 3x3 camera matrix K in {where}, got {K.size} values")
    try:
        return Intrinsics(
            width=int(msg.width),
            height=int(msg.height),
            fx=float(K[0]),
            fy=float(K[4]),
            cx=float(K[2]),
            cy=float(K[5]),
            depth_scale=float(depth_scale),
        )
    except InputError as exc:
        raise InputError(f"Bad CameraInfo in {where}: {exc}") from exc


def _intrinsics_from_cloud(pts: NDArray[np.float64], h: int, w: int, scale: float) -> Intrinsics:
    """Fit fx, cx, fy, cy to an organised cloud (column = fx x / z + cx, row = fy y / z + cy)."""
    rows, cols = np.divmod(np.arange(h * w), w)
    ok = np.all(np.isfinite(pts), axis=1) & (pts[:, 2] > 0)
    if ok.sum() < 3:
        raise InputError(
            "Cannot estimate the intrinsics from an organised cloud with fewer than 3 valid "
            "points; "
            "add a CameraInfo topic (--camera-info-topic)"
        )
    u, v = pts[ok, 0] / pts[ok, 2], pts[ok, 1] / pts[ok, 2]
    fx, cx = np.linalg.lstsq(np.column_stack([u, np.ones_like(u)]), cols[ok], rcond=None)[0]
    fy, cy = np.linalg.lstsq(np.column_stack([v, np.ones_like(v)]), rows[ok], rcond=None)[0]
    return Intrinsics(width=w, height=h, fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy),
                      depth_scale=scale)  # fmt: skip


# ----------------------------------------------------------------------------------------------
# TF


def _quat_to_matrix(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions (x, y, z, w), shape (n, 4) -> rotation matrices, shape (n, 3, 3)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    if np.any(~np.isfinite(norm)) or np.any(norm < 1e-9):
        raise InputError(
            "Expected unit quaternions in the TF / pose messages, got a zero or NaN one"
        )
    return Rotation.from_quat(q).as_matrix()


class TfBuffer:
    """Transforms of a bag's /tf and /tf_static, looked up between frames at given times.

    Dynamic transforms are interpolated (translation linearly, rotation by slerp) and held at
    their first / last value outside their time range; static ones hold at all times.
    """

    def __init__(self) -> None:
        # child -> (parent, list of (t_ns, translation, quaternion xyzw)), static flag
        self._edges: dict[str, tuple[str, list[tuple[int, NDArray, NDArray]], bool]] = {}

    def add(self, msg: Any, static: bool) -> None:
        for tr in msg.transforms:
            child = str(tr.child_frame_id).lstrip("/")
            parent = str(tr.header.frame_id).lstrip("/")
            st = tr.header.stamp
            t_ns = int(st.sec) * 1_000_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))
            x = tr.transform.translation
            r = tr.transform.rotation
            entry = (t_ns, np.array([x.x, x.y, x.z], float), np.array([r.x, r.y, r.z, r.w], float))
            if child not in self._edges or self._edges[child][0] != parent:
                self._edges[child] = (parent, [], static)
            self._edges[child][1].append(entry)

    @property
    def frames(self) -> set[str]:
        return set(self._edges) | {p for p, _, _ in self._edges.values()}

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._edges and len(chain) <= len(self._edges) + 1:
            chain.append(self._edges[chain[-1]][0])
        return chain

    def root_of(self, frame: str) -> str:
        return self._chain(frame)[-1]

    def _edge_at(self, child: str, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
        """T_child2parent at times t_ns, shape (n, 4, 4)."""
        from scipy.spatial.transform import Rotation, Slerp

        _, samples, static = self._edges[child]
        samples = sorted(samples, key=lambda s: s[0])
        ts = np.array([s[0] for s in samples], dtype=np.int64)
        trans = np.array([s[1] for s in samples])
        quats = np.array([s[2] for s in samples])
        _quat_to_matrix(quats)  # validates
        n = len(t_ns)
        T = np.tile(np.eye(4), (n, 1, 1))
        if static or len(ts) == 1:
            T[:, :3, :3] = _quat_to_matrix(quats[-1:])[0]
            T[:, :3, 3] = trans[-1]
            return T
        ts, keep = np.unique(ts, return_index=True)
        trans, quats = trans[keep], quats[keep]
        tq = np.clip(t_ns, ts[0], ts[-1])
        slerp = Slerp(ts.astype(np.float64), Rotation.from_quat(quats))
        T[:, :3, :3] = slerp(tq.astype(np.float64)).as_matrix()
        idx = np.clip(np.searchsorted(ts, tq, side="right") - 1, 0, len(ts) - 2)
        w = ((tq - ts[idx]) / (ts[idx + 1] - ts[idx]).astype(np.float64))[:, None]
        T[:, :3, 3] = (1.0 - w) * trans[idx] + w * trans[idx + 1]
        exact = tq == ts[idx]
        T[exact, :3, 3] = trans[idx[exact]]
        return T

    def lookup(self, target: str, source: str, t_ns: ArrayLike) -> NDArray[np.float64]:
        """T_source2target at each time, shape (n, 4, 4) (maps points in ``source`` to ``target``).

        Raises
        ------
        InputError
            When the two frames are not connected by the bag's transforms.
        """
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        target, source = target.lstrip("/"), source.lstrip("/")
        up_s, up_t = self._chain(source), self._chain(target)
        common = next((f for f in up_s if f in up_t), None)
        if common is None:
            raise InputError(
                f"Expected a TF path from frame {source!r} to {target!r}, found none; the bag's TF "
                f"frames are {sorted(self.frames) or 'none'}. Pass --world-frame / --ee-frame"
            )
        eye = np.tile(np.eye(4), (len(t), 1, 1))
        T_s2c = eye.copy()
        for f in up_s[: up_s.index(common)]:
            T_s2c = self._edge_at(f, t) @ T_s2c
        T_t2c = eye.copy()
        for f in up_t[: up_t.index(common)]:
            T_t2c = self._edge_at(f, t) @ T_t2c
        R = np.transpose(T_t2c[:, :3, :3], (0, 2, 1))
        T_c2t = eye.copy()
        T_c2t[:, :3, :3] = R
        T_c2t[:, :3, 3] = -np.einsum("nij,nj->ni", R, T_t2c[:, :3, 3])
        return T_c2t @ T_s2c


# ----------------------------------------------------------------------------------------------
# Import


def _split_bursts(t_ns: NDArray[np.int64], gap_s: float) -> list[NDArray[np.int64]]:
    """Index arrays of runs of samples whose neighbours are at most ``gap_s`` apart."""
    if len(t_ns) == 0:
        return []
    cuts = np.flatnonzero(np.diff(t_ns) > gap_s * 1e9) + 1
    return [np.asarray(s) for s in np.split(np.arange(len(t_ns)), cuts)]


def _sample_at(
    t_src: NDArray[np.int64], values: NDArray[np.float64], t_query: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Values of a time series at query times: exact at equal stamps, linear between samples.

    Returns the values, shape (n_query, n_dims), and which queries lay inside the series' span.
    """
    inside = (t_query >= t_src[0]) & (t_query <= t_src[-1])
    out = np.full((len(t_query), values.shape[1]), np.nan)
    if len(t_src) == 1:
        out[inside] = values[0]
        return out, inside
    j = np.clip(np.searchsorted(t_src, t_query, side="right") - 1, 0, len(t_src) - 2)
    w = ((t_query - t_src[j]) / (t_src[j + 1] - t_src[j]).astype(np.float64))[:, None]
    out[:] = (1.0 - w) * values[j] + w * values[j + 1]
    exact = t_query == t_src[j]
    out[exact] = values[j[exact]]
    last = t_query == t_src[-1]
    out[last] = values[-1]
    out[~inside] = np.nan
    return out, inside


def _namespace(topic: str) -> str:
    return topic.rsplit("/", 1)[0]


def _rate_hz(t_ns: NDArray[np.int64], default: float) -> float:
    if len(t_ns) < 2:
        return default
    dt = float(np.median(np.diff(np.sort(t_ns))))
    return round(1e9 / dt, 3) if dt > 0 else default


def import_bag(
    bag: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    depth_topic: str | None = None,
    camera_info_topic: str | None = None,
    wrench_topic: str | None = None,
    pose_topic: str | None = None,
    use_tf: bool = False,
    world_frame: str | None = None,
    ee_frame: str | None = None,
    joint_state_topic: str | None = None,
    T_cam2world: ArrayLike | None = None,
    depth_scale: float = 1000.0,
    demo_gap_s: float = 0.5,
    object_name: str | None = None,
    overwrite: bool = True,
    progress: ProgressFn | None = None,
) -> BagImportResult:
    """Convert a ROS bag into a recording directory (see the module docstring for the mapping).

    Parameters
    ----------
    bag : path
        ROS 1 .bag, ROS 2 bag folder, or a .db3 / .mcap file.
    out : path
        Recording directory to write (atomically: nothing appears on failure).
    depth_topic, camera_info_topic, wrench_topic, pose_topic, joint_state_topic : str, optional
        Topics to use; found by message type when there is one candidate. A named topic that is
        not in the bag raises an InputError listing the bag's topics.
    use_tf : bool
        Take the demonstration positions from TF (``world_frame`` -> ``ee_frame``) instead of a
        PoseStamped topic, and rotate the forces into the world frame.
    world_frame, ee_frame : str, optional
        TF frames; defaults: "world" if the bag has it, else the root of the TF tree; the end
        effector is the wrench's frame_id.
    T_cam2world : array-like, shape (4, 4), optional
        Overrides the camera pose found in TF (identity when neither is there).
    depth_scale : float
        Units per metre of 16UC1 images (1000: millimetres); 32FC1 metres are rounded to it.
    demo_gap_s : float
        A pause in the wrench stream longer than this [s] starts a new demonstration.
    object_name : str, optional
        meta.json ``object`` (default: the bag's name).

    Returns
    -------
    result : BagImportResult
    """
    bag_path = Path(bag)
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise InputError(f"Expected a positive depth scale, got {depth_scale!r}")
    if not (np.isfinite(demo_gap_s) and demo_gap_s > 0):
        raise InputError(f"Expected a positive demo gap [s], got {demo_gap_s!r}")
    T_override = None if T_cam2world is None else check_transform(T_cam2world, "T_cam2world")
    notes: list[str] = []
    with _Bag(bag_path) as reader:
        topics = reader.topics()
        depth_t = _pick(topics, depth_topic, (IMAGE, POINT_CLOUD), "depth", "--depth-topic", True,
                        prefer="depth")  # fmt: skip
        assert depth_t is not None
        is_cloud = depth_t.msgtype == POINT_CLOUD
        ns = _namespace(depth_t.name)
        info_cands = [t for t in topics if t.msgtype == CAMERA_INFO]
        if camera_info_topic is None and len(info_cands) > 1:
            same = [t for t in info_cands if _namespace(t.name) == ns]
            if len(same) == 1:
                camera_info_topic = same[0].name
        info_t = _pick(topics, camera_info_topic, (CAMERA_INFO,), "camera info",
                       "--camera-info-topic", required=not is_cloud)  # fmt: skip
        wrench_t = _pick(topics, wrench_topic, (WRENCH,), "wrench", "--wrench-topic", False)
        pose_t = None
        if not use_tf:
            pose_t = _pick(topics, pose_topic, (POSE,), "pose", "--pose-topic", False)
        elif pose_topic is not None:
            raise InputError("Expected either --pose-topic or --tf for the positions, got both")
        tf_topics = [t.name for t in topics if t.msgtype == TF]
        meta_topics = [
            t.name for t in topics if t.name == RECORDING_META_TOPIC and t.msgtype == STRING
        ]
        if use_tf and not tf_topics:
            raise InputError(
                f"Expected /tf or /tf_static topics for --tf, found none; {_topic_list(topics)}"
            )
        js_t = _pick(topics, joint_state_topic, (JOINT_STATE,), "joint state",
                     "--joint-state-topic", False)  # fmt: skip
        if wrench_t is not None and pose_t is None and not use_tf and wrench_topic is None:
            notes.append(
                f"demonstrations skipped: {wrench_t.name} has forces but the bag has no "
                "PoseStamped topic; pass --pose-topic or --tf"
            )
            wrench_t = None
        if wrench_t is not None and pose_t is None and not use_tf:
            raise InputError(
                f"Expected a PoseStamped topic (--pose-topic) or --tf for the positions of the "
                f"demonstrations on {wrench_t.name}, found neither; {_topic_list(topics)}"
            )
        if wrench_t is None and pose_topic is not None:
            raise InputError(
                f"Expected a WrenchStamped topic for the forces of the demonstrations on "
                f"{pose_topic}, found none; {_topic_list(topics)}. Name it with --wrench-topic"
            )
        used = {"depth": depth_t.name}
        for role, t in (("camera_info", info_t), ("wrench", wrench_t), ("pose", pose_t),
                        ("joint_state", js_t)):  # fmt: skip
            if t is not None:
                used[role] = t.name
        if tf_topics:
            used["tf"] = ",".join(tf_topics)

        # Pass 1: everything but the depth frames.
        small = [t for t in (info_t, wrench_t, pose_t, js_t) if t is not None]
        info_msg = None
        wr_t, wr_f, wr_frame = [], [], ""
        po_t, po_p, po_frame = [], [], ""
        js: list[tuple[int, NDArray[np.float64]]] = []
        tf = TfBuffer()
        report(progress, "reading bag", 0.0)
        am: dict[str, Any] = {}
        wanted = [t.name for t in small] + tf_topics + meta_topics
        for topic, bag_ns, msg in reader.messages(wanted):
            where = f"topic {topic} of {bag_path}"
            if topic in meta_topics:
                am = _parse_recording_meta(msg, notes)
            elif info_t is not None and topic == info_t.name:
                info_msg = info_msg or msg
            elif wrench_t is not None and topic == wrench_t.name:
                f = msg.wrench.force
                wr_t.append(_stamp_ns(msg, bag_ns))
                wr_f.append((f.x, f.y, f.z))
                wr_frame = wr_frame or str(msg.header.frame_id).lstrip("/")
            elif pose_t is not None and topic == pose_t.name:
                p = msg.pose.position
                po_t.append(_stamp_ns(msg, bag_ns))
                po_p.append((p.x, p.y, p.z))
                po_frame = po_frame or str(msg.header.frame_id).lstrip("/")
            elif js_t is not None and topic == js_t.name:
                js.append((_stamp_ns(msg, bag_ns), np.asarray(msg.position, dtype=np.float64)))
            elif topic in tf_topics:
                try:
                    tf.add(msg, static="static" in topic)
                except AttributeError as exc:
                    raise InputError(f"Expected TF messages on {where}: {exc}") from exc

        # Pass 2: the frames, straight into the recording.
        intr = None
        if info_msg is not None:
            intr = _intrinsics_from_info(info_msg, depth_scale, f"{info_t.name} of {bag_path}")
        frame_ns: list[int] = []
        frame_id = ""
        n_total = max(depth_t.count, 1)
        writer: RecordingWriter | None = None
        meta: RecordingMeta | None = None
        try:
            for k, (_, bag_ns, msg) in enumerate(reader.messages([depth_t.name])):
                where = f"message {k} of {depth_t.name} in {bag_path}"
                stamp = _stamp_ns(msg, bag_ns)
                if writer is None:
                    frame_id = str(msg.header.frame_id).lstrip("/")
                    if intr is None:  # organised cloud without CameraInfo
                        pts0 = _cloud_points(msg, where)
                        if int(msg.height) <= 1:
                            raise InputError(
                                f"Expected a CameraInfo topic for the unorganised clouds on "
                                f"{depth_t.name}, found none; {_topic_list(topics)}"
                            )
                        intr = _intrinsics_from_cloud(pts0, int(msg.height), int(msg.width),
                                                      depth_scale)  # fmt: skip
                        notes.append(
                            "intrinsics estimated from the organised cloud (no CameraInfo)"
                        )
                    if T_override is None and "T_cam2world" in am:
                        T, note = am["T_cam2world"], ""
                    else:
                        T, note = _camera_pose(tf, frame_id, world_frame, stamp, T_override)
                    if note:
                        notes.append(note)
                    meta = RecordingMeta(
                        object=object_name or am.get("object") or bag_path.stem,
                        intrinsics=intr,
                        T_cam2world=T,
                        frame_rate=am.get("frame_rate", 30.0),
                        force_rate=am.get(
                            "force_rate", _rate_hz(np.asarray(wr_t, dtype=np.int64), 1000.0)
                        ),
                        robot=am.get("robot", {}),
                        extra=dict(am.get("extra", {})),
                    )
                    writer = RecordingWriter(out, meta)
                    writer.__enter__()
                    frame_t0 = am.get("frame_t0_ns", stamp)
                t_s = (stamp - frame_t0) / 1e9
                if is_cloud:
                    pts = _cloud_points(msg, where)
                    organised = (int(msg.height), int(msg.width)) == (intr.height, intr.width)
                    writer.add_cloud(pts, t_s, organized=organised)
                else:
                    units = _image_units(msg, depth_scale, where)
                    if units.shape != (intr.height, intr.width):
                        raise InputError(
                            f"Expected {intr.height} x {intr.width} px depth images (from the "
                            f"CameraInfo on {info_t.name}), got {units.shape[0]} x "
                            f"{units.shape[1]} in {where}"
                        )
                    writer.add_frame(units, t_s)
                frame_ns.append(stamp)
                report(progress, "importing frames", (k + 1) / n_total)
            if writer is None:
                raise InputError(
                    f"Expected depth messages on {depth_t.name} in {bag_path}, got none"
                )
            assert meta is not None
            if "frame_rate" not in am:
                meta.frame_rate = _rate_hz(np.asarray(frame_ns, dtype=np.int64), 30.0)
            if np.any(np.diff(frame_ns) <= 0):
                notes.append("frame stamps are not strictly increasing; frames kept in bag order")
            # Robot joint positions at the frame stamps.
            if js:
                q = _joint_positions_at(js, np.asarray(frame_ns, dtype=np.int64), notes)
                if q is not None:
                    writer.set_robot_positions(q)
            # Demonstrations.
            demo_ns: list[int] = []
            if wrench_t is not None:
                demos = _demos(
                    np.asarray(wr_t, dtype=np.int64),
                    np.asarray(wr_f, dtype=np.float64),
                    wr_frame,
                    np.asarray(po_t, dtype=np.int64),
                    np.asarray(po_p, dtype=np.float64).reshape(-1, 3),
                    po_frame,
                    tf if use_tf else None,
                    world_frame,
                    ee_frame,
                    demo_gap_s,
                    notes,
                    am.get("demo_t0_ns"),
                )
                for start, demo in demos:
                    writer.add_demo(demo)
                    demo_ns.append(start)
            meta.extra["source"] = {
                "kind": "rosbag",
                "bag": str(bag_path),
                "topics": used,
                "frame_t0_ns": int(frame_t0),
                "demo_start_ns": demo_ns,
            }
        except BaseException as exc:
            if writer is not None:
                writer.__exit__(type(exc), exc, exc.__traceback__)
            raise
        writer.__exit__(None, None, None)
    report(progress, "importing frames", 1.0)
    return BagImportResult(
        out=Path(out),
        topics=used,
        n_frames=len(frame_ns),
        n_demos=len(demo_ns),
        frame_kind="cloud" if is_cloud else "depth",
        notes=notes,
    )


def _parse_recording_meta(msg: Any, notes: list[str]) -> dict[str, Any]:
    """The JSON that export_bag writes on RECORDING_META_TOPIC, checked; {} when unusable."""
    try:
        d = json.loads(str(msg.data))
        if not isinstance(d, dict) or d.get("format") != "artimodel-recording":
            raise ValueError("not an artimodel recording description")
        out: dict[str, Any] = {}
        if "T_cam2world" in d:
            out["T_cam2world"] = check_transform(d["T_cam2world"], "T_cam2world")
        for key in ("frame_rate", "force_rate"):
            if key in d:
                v = float(d[key])
                if not (np.isfinite(v) and v > 0):
                    raise ValueError(f"{key} {v}")
                out[key] = v
        if "frame_t0_ns" in d:
            out["frame_t0_ns"] = int(d["frame_t0_ns"])
        if "demo_t0_ns" in d:
            out["demo_t0_ns"] = [int(v) for v in d["demo_t0_ns"]]
        if isinstance(d.get("object"), str) and d["object"]:
            out["object"] = d["object"]
        for key in ("robot", "extra"):
            if isinstance(d.get(key), dict):
                out[key] = d[key]
        return out
    except (ValueError, TypeError, OverflowError, InputError) as exc:
        notes.append(f"{RECORDING_META_TOPIC} ignored: {exc}")
        return {}


def _camera_pose(
    tf: TfBuffer, frame_id: str, world_frame: str | None, stamp: int, T_override: Any
) -> tuple[NDArray[np.float64], str]:
    if T_override is not None:
        return T_override, ""
    if frame_id and frame_id in tf.frames:
        world = world_frame or ("world" if "world" in tf.frames else tf.root_of(frame_id))
        if world != frame_id:
            T = tf.lookup(world, frame_id, [stamp])[0]
            return T, ""
    if world_frame is not None:
        raise InputError(
            f"Expected a TF path from the camera frame {frame_id!r} to {world_frame!r}, found "
            f"none (TF frames: {sorted(tf.frames) or 'none'}); pass --T-cam2world"
        )
    return np.eye(4), (
        f"no TF for the camera frame {frame_id!r}: T_cam2world is the identity (points stay in "
        "the camera frame)"
    )


def _joint_positions_at(
    js: list[tuple[int, NDArray[np.float64]]], frame_ns: NDArray[np.int64], notes: list[str]
) -> NDArray[np.float64] | None:
    sizes = {len(q) for _, q in js}
    if len(sizes) != 1 or 0 in sizes:
        notes.append("joint states skipped: their number of joints changes or is zero")
        return None
    order = np.argsort([t for t, _ in js], kind="stable")
    t = np.array([js[i][0] for i in order], dtype=np.int64)
    q = np.array([js[i][1] for i in order])
    t, keep = np.unique(t, return_index=True)
    q = q[keep]
    vals, inside = _sample_at(t, q, frame_ns)
    if not np.all(inside):
        notes.append(
            f"joint states skipped: {int((~inside).sum())} frame(s) lie outside the joint-state "
            "stream"
        )
        return None
    return vals


def _demos(
    wr_t: NDArray[np.int64],
    wr_f: NDArray[np.float64],
    wr_frame: str,
    po_t: NDArray[np.int64],
    po_p: NDArray[np.float64],
    po_frame: str,
    tf: TfBuffer | None,
    world_frame: str | None,
    ee_frame: str | None,
    gap_s: float,
    notes: list[str],
    origins: list[int] | None = None,
) -> list[tuple[int, Demonstration]]:
    if len(wr_t) == 0:
        return []
    order = np.argsort(wr_t, kind="stable")
    wr_t, wr_f = wr_t[order], wr_f[order]
    wr_t, first = np.unique(wr_t, return_index=True)
    if len(first) < len(order):
        notes.append(f"{len(order) - len(first)} wrench sample(s) with a repeated stamp dropped")
    wr_f = wr_f[first]
    if not np.all(np.isfinite(wr_f)):
        raise InputError("Expected finite forces in the wrench messages, got NaN/Inf")
    if tf is None:
        if len(po_t) == 0:
            raise InputError("Expected pose messages for the demonstrations, got none")
        order = np.argsort(po_t, kind="stable")
        po_t, po_p = po_t[order], po_p[order]
        po_t, first = np.unique(po_t, return_index=True)
        po_p = po_p[first]
        if not np.all(np.isfinite(po_p)):
            raise InputError("Expected finite positions in the pose messages, got NaN/Inf")
        pos, inside = _sample_at(po_t, po_p, wr_t)
        if wr_frame and po_frame and wr_frame != po_frame:
            notes.append(
                f"forces (frame {wr_frame!r}) taken as given in the pose frame {po_frame!r}; use "
                "--tf to rotate them"
            )
    else:
        ee = (ee_frame or wr_frame).lstrip("/")
        if not ee:
            raise InputError("Expected --ee-frame for --tf (the wrench messages name no frame)")
        world = world_frame or ("world" if "world" in tf.frames else tf.root_of(ee))
        T = tf.lookup(world, ee, wr_t)
        pos = T[:, :3, 3]
        inside = np.ones(len(wr_t), dtype=bool)
        if wr_frame and wr_frame != world:
            R = tf.lookup(world, wr_frame, wr_t)[:, :3, :3]
            wr_f = np.einsum("nij,nj->ni", R, wr_f)
    if not np.all(inside):
        notes.append(f"{int((~inside).sum())} wrench sample(s) outside the pose stream dropped")
    wr_t, wr_f, pos = wr_t[inside], wr_f[inside], pos[inside]
    out = []
    all_bursts = _split_bursts(wr_t, gap_s)
    bursts = [idx for idx in all_bursts if len(idx) >= 2]
    if len(bursts) < len(all_bursts):
        notes.append("demonstration(s) of a single sample dropped")
    if origins is not None and len(origins) != len(bursts):
        notes.append(
            f"{RECORDING_META_TOPIC} names {len(origins)} demonstration(s), the wrench stream "
            f"splits into {len(bursts)}: demonstration times start at their first sample"
        )
        origins = None
    for k, idx in enumerate(bursts):
        t0 = int(wr_t[idx[0]]) if origins is None else int(origins[k])
        t = (wr_t[idx] - t0) / 1e9
        out.append((t0, Demonstration(t=t, position=pos[idx], force=wr_f[idx])))
    return out


# ----------------------------------------------------------------------------------------------
# Export


def _typestore(ros_version: int) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if ros_version == 1:
        ts = get_typestore(Stores.ROS1_NOETIC)
        ts.register(get_types_from_msg(_TF_MSGDEF, TF))
        return ts
    return get_typestore(Stores.ROS2_HUMBLE)


def export_bag(
    recording: str | os.PathLike[str] | Recording,
    bag: str | os.PathLike[str],
    *,
    ros_version: int = 2,
    storage: str = "sqlite3",
    depth_topic: str = "/camera/depth/image_raw",
    camera_info_topic: str = "/camera/depth/camera_info",
    wrench_topic: str = "/ft_sensor/wrench",
    pose_topic: str = "/ee_pose",
    joint_state_topic: str = "/joint_states",
    camera_frame: str = "camera_depth_optical_frame",
    world_frame: str = "world",
    ee_frame: str = "ee_link",
    start_ns: int = 1_000_000_000,
    demo_gap_s: float = 2.0,
    as_clouds: bool = False,
) -> Path:
    """Write a recording as a ROS bag (the inverse of :func:`import_bag`), atomically.

    Depth frames become 16UC1 images (32FC1 metres when depth_scale is not 1000) or, with
    ``as_clouds`` / for cloud recordings, organised PointCloud2; T_cam2world a /tf_static
    transform; each demonstration WrenchStamped + PoseStamped messages at its sample times,
    demonstrations ``demo_gap_s`` apart; robot joint positions JointState messages at the frame
    stamps.

    Parameters
    ----------
    recording : path or Recording
    bag : path
        A .bag file (ROS 1) or a folder (ROS 2).
    ros_version : {1, 2}
    storage : {"sqlite3", "mcap"}
        ROS 2 storage plugin.
    start_ns : int
        ROS time of the first frame.
    """
    _require_rosbags()
    from rosbags.rosbag2 import StoragePlugin

    rec = recording if isinstance(recording, Recording) else load_recording(recording)
    if ros_version not in (1, 2):
        raise InputError(f"Expected ROS version 1 or 2, got {ros_version!r}")
    if storage not in ("sqlite3", "mcap"):
        raise InputError(f"Expected storage 'sqlite3' or 'mcap', got {storage!r}")
    bag = Path(bag)
    if bag.exists():
        raise InputError(f"Cannot write the bag {bag}: it exists; remove it or choose another path")
    parent = bag.parent if str(bag.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"Cannot write {bag}: its folder {parent} does not exist")
    ts = _typestore(ros_version)
    T = ts.types
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{bag.name}.tmp-", dir=parent))
    tmp = tmpdir / bag.name
    try:
        if ros_version == 1:
            from rosbags.rosbag1 import Writer as Writer1

            writer = Writer1(tmp)
            serialize = ts.serialize_ros1
        else:
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            writer = Writer2(tmp, version=9, storage_plugin=plugin)
            serialize = ts.serialize_cdr
        seq = [0]

        def header(t_ns: int, frame: str) -> Any:
            stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
            if ros_version == 1:
                seq[0] += 1
                return T["std_msgs/msg/Header"](seq=seq[0], stamp=stamp, frame_id=frame)
            return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

        with writer:
            conns: dict[str, Any] = {}

            def write(topic: str, msgtype: str, t_ns: int, msg: Any) -> None:
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
                writer.write(conns[topic], t_ns, serialize(msg, msgtype))

            intr = rec.intrinsics
            frame_ns = [start_ns + round(float(t) * 1e9) for t in rec.timestamps]
            # Camera pose as a static transform (world -> camera), stamped at the first frame.
            from scipy.spatial.transform import Rotation

            Tc = np.asarray(rec.meta.T_cam2world, dtype=np.float64)
            q = Rotation.from_matrix(Tc[:3, :3]).as_quat()
            g = T
            tr = g["geometry_msgs/msg/TransformStamped"](
                header=header(start_ns, world_frame),
                child_frame_id=camera_frame,
                transform=g["geometry_msgs/msg/Transform"](
                    translation=g["geometry_msgs/msg/Vector3"](x=Tc[0, 3], y=Tc[1, 3], z=Tc[2, 3]),
                    rotation=g["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
            write("/tf_static", TF, start_ns, g[TF](transforms=[tr]))
            # Demonstration placement: each starts demo_gap_s after the previous one ended.
            demo_t0: list[int] = []
            cursor = start_ns
            for demo in rec.demos:
                base = cursor - round(float(demo.t[0]) * 1e9) if demo.n_samples else cursor
                demo_t0.append(base)
                if demo.n_samples:
                    cursor = base + round(float(demo.t[-1]) * 1e9) + round(demo_gap_s * 1e9)
            description = {
                "format": "artimodel-recording",
                "version": 1,
                "object": rec.meta.object,
                "frame_rate": rec.meta.frame_rate,
                "force_rate": rec.meta.force_rate,
                "T_cam2world": Tc.tolist(),
                "robot": rec.meta.robot,
                "extra": rec.meta.extra,
                "frame_t0_ns": start_ns,
                "demo_t0_ns": demo_t0,
            }
            write(RECORDING_META_TOPIC, STRING, start_ns, g[STRING](data=json.dumps(description)))
            K = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
            P = [intr.fx, 0.0, intr.cx, 0.0, 0.0, intr.fy, intr.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
            roi = g["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                         do_rectify=False)  # fmt: skip
            clouds = as_clouds or rec.frame_kind == "cloud"
            for i, t_ns in enumerate(frame_ns):
                h = header(t_ns, camera_frame)
                info_kwargs = {"D": np.zeros(5), "K": np.array(K), "R": np.eye(3).ravel(),
                               "P": np.array(P)}  # fmt: skip
                if ros_version == 2:
                    info_kwargs = {k.lower(): v for k, v in info_kwargs.items()}
                info = g[CAMERA_INFO](header=h, height=intr.height, width=intr.width,
                                      distortion_model="plumb_bob", binning_x=0, binning_y=0,
                                      roi=roi, **info_kwargs)  # fmt: skip
                write(camera_info_topic, CAMERA_INFO, t_ns, info)
                if clouds:
                    pts = rec.cloud(i).astype(np.float32)
                    organised = len(pts) == intr.width * intr.height
                    pf = g["sensor_msgs/msg/PointField"]
                    fields = [
                        pf(name=c, offset=4 * k, datatype=7, count=1) for k, c in enumerate("xyz")
                    ]
                    msg = g[POINT_CLOUD](
                        header=h, height=intr.height if organised else 1,
                        width=intr.width if organised else len(pts), fields=fields,
                        is_bigendian=False, point_step=12,
                        row_step=12 * (intr.width if organised else len(pts)),
                        data=np.frombuffer(pts.astype("<f4").tobytes(), dtype=np.uint8),
                        is_dense=bool(np.all(np.isfinite(pts))),
                    )  # fmt: skip
                    write(depth_topic, POINT_CLOUD, t_ns, msg)
                else:
                    units = rec.depth_units(i)
                    if intr.depth_scale == 1000.0:
                        enc, arr = "16UC1", units.astype("<u2")
                    else:
                        enc = "32FC1"
                        arr = (units.astype(np.float64) / intr.depth_scale).astype("<f4")
                    img = g[IMAGE](header=h, height=intr.height, width=intr.width, encoding=enc,
                                   is_bigendian=0, step=intr.width * arr.itemsize,
                                   data=np.frombuffer(arr.tobytes(), dtype=np.uint8))  # fmt: skip
                    write(depth_topic, IMAGE, t_ns, img)
                if rec.robot_positions is not None:
                    qj = rec.robot_positions[i]
                    names = [f"q_{k}" for k in range(len(qj))]
                    jsm = g[JOINT_STATE](
                        header=header(t_ns, ""),
                        name=names,
                        position=np.asarray(qj),
                        velocity=np.zeros(0),
                        effort=np.zeros(0),
                    )
                    write(joint_state_topic, JOINT_STATE, t_ns, jsm)
            for demo, base in zip(rec.demos, demo_t0, strict=True):
                for t, p, f in zip(demo.t, demo.position, demo.force, strict=True):
                    t_ns = base + round(float(t) * 1e9)
                    vec = g["geometry_msgs/msg/Vector3"]
                    wrench = g["geometry_msgs/msg/Wrench"](
                        force=vec(x=f[0], y=f[1], z=f[2]), torque=vec(x=0.0, y=0.0, z=0.0)
                    )
                    wr = g[WRENCH](header=header(t_ns, world_frame), wrench=wrench)
                    write(wrench_topic, WRENCH, t_ns, wr)
                    pose = g["geometry_msgs/msg/Pose"](
                        position=g["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                        orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    )
                    ps = g[POSE](header=header(t_ns, world_frame), pose=pose)
                    write(pose_topic, POSE, t_ns, ps)
        os.replace(tmp, bag)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
    return bag
