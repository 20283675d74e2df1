"""Core data types: camera intrinsics, joints, skeletons and the articulated-object model (eq. 1).

    Obj = (S, J_m(T, P, C), f),  m = 1..M

Every type is a dataclass with ``to_dict()`` / ``from_dict()`` of plain JSON types. Storage (JSON
file, SQLite) picks the format; the model does not. ``from_dict(to_dict(x)) == x`` holds exactly.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ModelFormatError
from .validation import check_points, check_unit_vector, check_vector

if TYPE_CHECKING:  # pragma: no cover
    from .haptics.policy import ForcePolicy

__all__ = [
    "SCHEMA_VERSION",
    "Intrinsics",
    "JointType",
    "Joint",
    "Skeleton",
    "ArticulatedModel",
]

#: Version of the model / recording dict layout. Bump it, and add a migration, when the layout
#: changes.
SCHEMA_VERSION = 1


def _require(d: dict[str, Any], key: str, where: str) -> Any:
    if not isinstance(d, dict):
        raise ModelFormatError(f"Expected {where} to be a JSON object, got {type(d).__name__}")
    if key not in d:
        raise ModelFormatError(f"Expected field '{key}' in {where}, found only {sorted(d)}")
    return d[key]


def _model_format_errors(where: str):
    """Decorate a ``from_dict``: a field of the wrong JSON type (TypeError, KeyError, ...) becomes
    a :class:`ModelFormatError` naming ``where``; InputErrors keep their message."""

    def deco(fn):
        import functools

        @functools.wraps(fn)
        def wrapper(cls, d, *args, **kwargs):
            try:
                return fn(cls, d, *args, **kwargs)
            except ModelFormatError:
                raise
            except InputError as exc:
                raise ModelFormatError(f"Invalid {where}: {exc}") from exc
            except (
                TypeError,
                ValueError,
                KeyError,
                AttributeError,
                IndexError,
                OverflowError,
            ) as exc:
                raise ModelFormatError(
                    f"Invalid {where}: a field has the wrong type or shape ({type(exc).__name__}: "
                    f"{exc}); see docs/formats.md for the layout"
                ) from exc

        return wrapper

    return deco


def _array_eq(a: NDArray | None, b: NDArray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and bool(np.array_equal(a, b))


def _finite(v: float) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an int too large for a float
        return False


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth camera.

    Attributes
    ----------
    width, height : int
        Image size [px].
    fx, fy, cx, cy : float
        Focal lengths and principal point [px]; pixel (u, v) = column, row.
    depth_scale : float
        Depth PNG units per metre (1000.0: millimetres, TUM RGB-D uses 5000.0).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v <= 0:
                raise InputError(f"Expected camera {name} to be a positive integer, got {v!r}")
        for name in ("fx", "fy", "depth_scale"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not _finite(v) or v <= 0:
                raise InputError(f"Expected camera {name} to be a positive number, got {v!r}")
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not _finite(v):
                raise InputError(f"Expected camera {name} to be a finite number, got {v!r}")

    @property
    def K(self) -> NDArray[np.float64]:
        """Camera matrix, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict[str, Any]:
        return {
            "width": int(self.width),
            "height": int(self.height),
            "fx": float(self.fx),
            "fy": float(self.fy),
            "cx": float(self.cx),
            "cy": float(self.cy),
            "depth_scale": float(self.depth_scale),
        }

    @classmethod
    @_model_format_errors("camera intrinsics")
    def from_dict(cls, d: dict[str, Any]) -> Intrinsics:
        where = "camera intrinsics"
        return cls(
            width=_require(d, "width", where),
            height=_require(d, "height", where),
            fx=_require(d, "fx", where),
            fy=_require(d, "fy", where),
            cx=_require(d, "cx", where),
            cy=_require(d, "cy", where),
            depth_scale=d.get("depth_scale", 1000.0),
        )


class JointType(str, enum.Enum):
    """Kinematic joint type (Sturm et al. 2011: rigid, prismatic, rotational)."""

    RIGID = "rigid"
    PRISMATIC = "prismatic"
    REVOLUTE = "revolute"

    @property
    def unit(self) -> str:
        """Unit of the joint state: "rad" for revolute, "m" otherwise."""
        return "rad" if self is JointType.REVOLUTE else "m"

    @classmethod
    def parse(cls, value: str | JointType) -> JointType:
        try:
            return cls(value)
        except ValueError:
            raise InputError(
                f"Expected joint type one of {[t.value for t in cls]}, got {value!r}"
            ) from None


@dataclass(eq=False)
class Joint:
    """One joint J_m = (T, P, C) of eq. (1), in the world frame.

    Attributes
    ----------
    type : JointType
    axis : ndarray, shape (3,)
        Unit direction: rotation axis (right-hand rule gives positive state) or slide direction.
    origin : ndarray, shape (3,)
        A point on the rotation axis (revolute); for prismatic, the reference position of the
        moving point at state 0.
    lower, upper : float
        Joint limits (constraints C), in rad or m.
    name : str
        Optional name (the URDF joint name when known).
    parent : int
        Index of the joint whose child link carries this joint (-1: attached to the base).
    reference_point : ndarray, shape (3,) or None
        A point on the moving link (the handle, a skeleton node) at joint state 0: the zero from
        which states are measured (``geometry.joint_state_from_points``). A joint fitted to a
        trajectory takes its first sample; a simulator joint the handle at the URDF's zero.
    """

    type: JointType
    axis: NDArray[np.float64]
    origin: NDArray[np.float64]
    lower: float = 0.0
    upper: float = 0.0
    name: str = ""
    parent: int = -1
    reference_point: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        self.type = JointType.parse(self.type)
        self.axis = check_unit_vector(self.axis, "joint axis")
        self.origin = check_vector(self.origin, 3, "joint origin")
        if self.reference_point is not None:
            self.reference_point = check_vector(self.reference_point, 3, "joint reference_point")
        self.lower = float(self.lower)
        self.upper = float(self.upper)
        if not (math.isfinite(self.lower) and math.isfinite(self.upper)):
            raise InputError(f"Expected finite joint limits, got [{self.lower}, {self.upper}]")
        if self.lower > self.upper:
            raise InputError(
                f"Expected joint lower limit <= upper limit, got [{self.lower}, {self.upper}]"
            )

    @property
    def unit(self) -> str:
        return self.type.unit

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Joint):
            return NotImplemented
        return (
            self.type is other.type
            and _array_eq(self.axis, other.axis)
            and _array_eq(self.origin, other.origin)
            and self.lower == other.lower
            and self.upper == other.upper
            and self.name == other.name
            and self.parent == other.parent
            and _array_eq(self.reference_point, other.reference_point)
        )

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "type": self.type.value,
            "axis": [float(x) for x in self.axis],
            "origin": [float(x) for x in self.origin],
            "lower": self.lower,
            "upper": self.upper,
            "unit": self.unit,
        }
        if self.name:
            d["name"] = self.name
        if self.parent != -1:
            d["parent"] = int(self.parent)
        if self.reference_point is not None:
            d["reference_point"] = [float(x) for x in self.reference_point]
        return d

    @classmethod
    @_model_format_errors("joint")
    def from_dict(cls, d: dict[str, Any]) -> Joint:
        where = "joint"
        joint = cls(
            type=_require(d, "type", where),
            axis=_require(d, "axis", where),
            origin=_require(d, "origin", where),
            lower=d.get("lower", 0.0),
            upper=d.get("upper", 0.0),
            name=d.get("name", ""),
            parent=int(d.get("parent", -1)),
            reference_point=d.get("reference_point"),
        )
        if "unit" in d and d["unit"] != joint.unit:
            raise ModelFormatError(
                f"Expected unit '{joint.unit}' for a {joint.type.value} joint, got {d['unit']!r}"
            )
        return joint


NODE_KINDS = ("root", "link")


@dataclass(eq=False)
class Skeleton:
    """Line-shaped skeleton S of an object in one frame (paper section 2.1.2-2.1.3), world frame.

    Attributes
    ----------
    nodes : ndarray, shape (n_nodes, 3)
        Skeleton node positions [m].
    node_kinds : list of str, length n_nodes
        "root" (a line end at the object's edge) or "link" (where lines meet).
    edges : ndarray, shape (n_edges, 2), int
        Pairs of node indices joined by a skeleton line (the topology).
    lines : ndarray, shape (n_lines, 2, 3)
        The grown skeleton lines as segments (start, end) [m].
    plane_like : bool
        True when the object is plate-like (car door), False when pipe-like (phone arm).
    extent : ndarray, shape (3,)
        Principal extents of the object cloud [m] (largest first), for recognition.
    """

    nodes: NDArray[np.float64]
    node_kinds: list[str]
    edges: NDArray[np.int64]
    lines: NDArray[np.float64]
    plane_like: bool = False
    extent: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.nodes = check_points(np.reshape(self.nodes, (-1, 3)), "skeleton nodes")
        self.node_kinds = [str(k) for k in self.node_kinds]
        if len(self.node_kinds) != len(self.nodes):
            raise InputError(
                f"Expected one kind per skeleton node ({len(self.nodes)}), "
                f"got {len(self.node_kinds)}"
            )
        bad = sorted(set(self.node_kinds) - set(NODE_KINDS))
        if bad:
            raise InputError(f"Expected node kinds in {NODE_KINDS}, got {bad}")
        self.edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        if self.edges.size and (self.edges.min() < 0 or self.edges.max() >= len(self.nodes)):
            raise InputError(
                f"Expected edge node indices in [0, {len(self.nodes)}), got {self.edges.tolist()}"
            )
        self.lines = np.asarray(self.lines, dtype=np.float64).reshape(-1, 2, 3)
        self.plane_like = bool(self.plane_like)
        self.extent = check_vector(self.extent, 3, "skeleton extent")

    @property
    def n_roots(self) -> int:
        return sum(k == "root" for k in self.node_kinds)

    def moved(self, R: ArrayLike, t: ArrayLike) -> Skeleton:
        """The same skeleton moved rigidly, ``x -> R x + t``; topology and extents stay.

        Parameters
        ----------
        R : array-like, shape (3, 3)
            Rotation.
        t : array-like, shape (3,)
            Translation [m].
        """
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        return Skeleton(
            nodes=self.nodes @ R.T + t,
            node_kinds=list(self.node_kinds),
            edges=self.edges,
            lines=self.lines @ R.T + t,
            plane_like=self.plane_like,
            extent=self.extent,
        )

    @property
    def n_links(self) -> int:
        return sum(k == "link" for k in self.node_kinds)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Skeleton):
            return NotImplemented
        return (
            _array_eq(self.nodes, other.nodes)
            and self.node_kinds == other.node_kinds
            and _array_eq(self.edges, other.edges)
            and _array_eq(self.lines, other.lines)
            and self.plane_like == other.plane_like
            and _array_eq(self.extent, other.extent)
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "nodes": self.nodes.tolist(),
            "node_kinds": list(self.node_kinds),
            "edges": self.edges.tolist(),
            "lines": self.lines.tolist(),
            "plane_like": self.plane_like,
            "extent": self.extent.tolist(),
        }

    @classmethod
    @_model_format_errors("skeleton")
    def from_dict(cls, d: dict[str, Any]) -> Skeleton:
        where = "skeleton"
        return cls(
            nodes=np.asarray(_require(d, "nodes", where), dtype=float).reshape(-1, 3),
            node_kinds=_require(d, "node_kinds", where),
            edges=np.asarray(_require(d, "edges", where), dtype=np.int64).reshape(-1, 2),
            lines=np.asarray(_require(d, "lines", where), dtype=float).reshape(-1, 2, 3),
            plane_like=d.get("plane_like", False),
            extent=d.get("extent", [0.0, 0.0, 0.0]),
        )


@dataclass(eq=False)
class ArticulatedModel:
    """The model of an articulated object, eq. (1): Obj = (S, J_m(T, P, C), f).

    Attributes
    ----------
    name : str
    skeleton : Skeleton or None
        Skeleton at the reference configuration (recognition).
    joints : list of Joint, length n_joints
    force_policy : ForcePolicy or None
        Force as a function of joint state, one GMR per phase (``artimodel.haptics.policy``).
    reference_points : ndarray, shape (n_points, 3) or None
        Downsampled object cloud at the reference configuration (joint-state estimation).
    reference_link : ndarray, shape (n_points,), int or None
        For each reference point, the index of the joint that moves it (-1: base / static).
    reference_state : ndarray, shape (n_joints,) or None
        Joint states of the reference configuration.
    provenance : dict
        Where the model came from: source, artimodel version, seed, ...
    """

    name: str
    skeleton: Skeleton | None = None
    joints: list[Joint] = field(default_factory=list)
    force_policy: ForcePolicy | None = None
    reference_points: NDArray[np.float64] | None = None
    reference_link: NDArray[np.int64] | None = None
    reference_state: NDArray[np.float64] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    schema_version: int = SCHEMA_VERSION

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise InputError(f"Expected a non-empty model name, got {self.name!r}")
        if self.reference_points is not None:
            self.reference_points = check_points(self.reference_points, "reference points")
            if self.reference_link is None:
                self.reference_link = np.full(len(self.reference_points), -1, dtype=np.int64)
            self.reference_link = np.asarray(self.reference_link, dtype=np.int64).reshape(-1)
            if self.reference_link.shape != (len(self.reference_points),):
                raise InputError(
                    "Expected one reference_link entry per reference point "
                    f"({len(self.reference_points)}), got {self.reference_link.shape}"
                )
        if self.reference_state is not None:
            self.reference_state = np.asarray(self.reference_state, dtype=np.float64).reshape(-1)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ArticulatedModel):
            return NotImplemented
        fp_a = None if self.force_policy is None else self.force_policy.to_dict()
        fp_b = None if other.force_policy is None else other.force_policy.to_dict()
        return (
            self.name == other.name
            and self.skeleton == other.skeleton
            and self.joints == other.joints
            and fp_a == fp_b
            and _array_eq(self.reference_points, other.reference_points)
            and _array_eq(self.reference_link, other.reference_link)
            and _array_eq(self.reference_state, other.reference_state)
            and self.provenance == other.provenance
            and self.schema_version == other.schema_version
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": self.schema_version,
            "name": self.name,
            "skeleton": None if self.skeleton is None else self.skeleton.to_dict(),
            "joints": [j.to_dict() for j in self.joints],
            "force_policy": None if self.force_policy is None else self.force_policy.to_dict(),
            "reference": None
            if self.reference_points is None
            else {
                "points": self.reference_points.tolist(),
                "link": self.reference_link.tolist(),
                "state": None if self.reference_state is None else self.reference_state.tolist(),
            },
            "provenance": dict(self.provenance),
        }

    @classmethod
    @_model_format_errors("model")
    def from_dict(cls, d: dict[str, Any]) -> ArticulatedModel:
        where = "model"
        version = _require(d, "schema_version", where)
        if version != SCHEMA_VERSION:
            raise ModelFormatError(
                f"Expected model schema_version {SCHEMA_VERSION}, got {version!r}; "
                "this model was written by another artimodel version: upgrade artimodel or "
                "rebuild the model with `artimodel model`"
            )
        skel = d.get("skeleton")
        fp = d.get("force_policy")
        policy = None
        if fp is not None:
            from .haptics.policy import ForcePolicy

            policy = ForcePolicy.from_dict(fp)
        ref = d.get("reference") or {}
        state = ref.get("state")
        try:
            return cls(
                name=_require(d, "name", where),
                skeleton=None if skel is None else Skeleton.from_dict(skel),
                joints=[Joint.from_dict(j) for j in _require(d, "joints", where)],
                force_policy=policy,
                reference_points=None
                if not ref
                else np.asarray(ref["points"], float).reshape(-1, 3),
                reference_link=None if not ref else ref.get("link"),
                reference_state=None if state is None else np.asarray(state, float),
                provenance=dict(d.get("provenance", {})),
            )
        except ModelFormatError:
            raise
        except InputError as exc:
            raise ModelFormatError(f"Invalid model: {exc}") from exc


def as_joint_states(x: ArrayLike, n_joints: int) -> NDArray[np.float64]:
    """Return joint states as ndarray, shape (n_samples, n_joints)."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1 and n_joints == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != n_joints:
        raise InputError(
            f"Expected joint states with shape (n_samples, {n_joints}), got {arr.shape}"
        )
    return arr
