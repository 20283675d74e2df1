"""A robot's own geometry from its URDF, for the self-filter (no PyBullet).

:class:`RobotModel` parses a URDF (links, joints, visual or collision geometry: meshes in STL/OBJ,
boxes, cylinders, spheres), samples each link's surface into points in the link frame once, and
places those samples in the world for given joint positions by forward kinematics
(:meth:`RobotModel.link_transforms`). Relative URDF paths are resolved against
``pybullet_data.getDataPath()`` (the simulator's data folder) when they do not exist as given.
"""

from __future__ import annotations

import math
import os
import struct
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..validation import check_transform

__all__ = ["RobotModel", "RobotPose", "resolve_urdf_path", "rpy_to_matrix"]


def resolve_urdf_path(urdf: str | os.PathLike[str]) -> Path:
    """Return an existing URDF path: as given, else relative to ``pybullet_data.getDataPath()``."""
    p = Path(urdf)
    if p.is_file():
        return p
    if not p.is_absolute():
        try:
            import pybullet_data  # tiny pure-Python package: only its data path is used

            q = Path(pybullet_data.getDataPath()) / p
            if q.is_file():
                return q
        except ImportError:  # pragma: no cover - pybullet_data ships with pybullet
            pass
    raise InputError(
        f"Robot URDF {str(urdf)!r} not found (tried it as given and relative to pybullet_data); "
        "pass an existing URDF path in meta.json 'robot.urdf'"
    )


def rpy_to_matrix(rpy: ArrayLike) -> NDArray[np.float64]:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to a rotation matrix, shape (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _origin(elem: ET.Element | None) -> NDArray[np.float64]:
    T = np.eye(4)
    if elem is None:
        return T
    xyz = [float(v) for v in elem.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in elem.get("rpy", "0 0 0").split()]
    T[:3, :3] = rpy_to_matrix(rpy)
    T[:3, 3] = xyz
    return T


def _axis_rotation(axis: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    a = axis
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


# ---------------------------------------------------------------------------------------------
# Mesh reading and surface sampling
# ---------------------------------------------------------------------------------------------


def _read_stl(path: Path) -> NDArray[np.float64]:
    data = path.read_bytes()
    if len(data) >= 84:
        (n_tri,) = struct.unpack("<I", data[80:84])
        if 84 + 50 * n_tri == len(data):
            rec = np.frombuffer(
                data,
                dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                count=n_tri,
                offset=84,
            )
            return rec["v"].astype(np.float64)
    # ASCII STL
    verts = [
        [float(x) for x in line.split()[1:4]]
        for line in data.decode("utf-8", errors="replace").splitlines()
        if line.strip().startswith("vertex")
    ]
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3, 3)


def _read_obj(path: Path) -> NDArray[np.float64]:
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            for k in range(1, len(idx) - 1):  # fan triangulation
                faces.append([idx[0], idx[k], idx[k + 1]])
    if not faces:
        return np.zeros((0, 3, 3))
    return np.asarray(verts, dtype=np.float64)[np.asarray(faces)]


def _split_triangles(
    tri: NDArray[np.float64], max_edge: float
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Bisect every triangle at the midpoint of its longest edge until no edge is longer than
    ``max_edge`` (slivers split along their length only).

    Returns
    -------
    pieces : ndarray, shape (n_pieces, 3, 3)
    parent : ndarray, shape (n_pieces,), int
        Index of the input triangle each piece comes from.
    """
    out, out_id = [], []
    todo, ids = tri, np.arange(len(tri))
    for _ in range(64):
        if len(todo) == 0:
            break
        e = np.stack(
            [
                np.linalg.norm(todo[:, 1] - todo[:, 0], axis=1),
                np.linalg.norm(todo[:, 2] - todo[:, 1], axis=1),
                np.linalg.norm(todo[:, 0] - todo[:, 2], axis=1),
            ],
            axis=1,
        )
        longest = np.argmax(e, axis=1)
        done = e[np.arange(len(todo)), longest] <= max_edge
        out.append(todo[done])
        out_id.append(ids[done])
        todo, ids, longest = todo[~done], ids[~done], longest[~done]
        # rotate so that the longest edge is v0 -> v1, then split it at its midpoint
        k = (longest[:, None] + np.arange(3)[None, :]) % 3
        r = np.take_along_axis(todo, k[:, :, None], axis=1)
        m = 0.5 * (r[:, 0] + r[:, 1])
        todo = np.concatenate(
            [np.stack([r[:, 0], m, r[:, 2]], axis=1), np.stack([m, r[:, 1], r[:, 2]], axis=1)]
        )
        ids = np.concatenate([ids, ids])
    out.append(todo)
    out_id.append(ids)
    return np.concatenate(out), np.concatenate(out_id)


def _sample_triangles(
    tri: NDArray[np.float64], spacing: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Surface samples of a triangle mesh with their face normals.

    The triangles are bisected until no edge is longer than ``spacing``; one sample sits at the
    centroid of every piece, so every point of the surface lies within about ``0.6 * spacing`` of
    a sample (no gaps, unlike area-weighted random sampling) and each sample carries the exact
    normal of its face.

    Parameters
    ----------
    tri : ndarray, shape (n_triangles, 3, 3)
    spacing : float
        Longest edge of a piece [m].

    Returns
    -------
    points : ndarray, shape (n_samples, 3)
    normals : ndarray, shape (n_samples, 3)
        Unit face normals (sign as the mesh's winding; the self-filter ignores the sign).
    """
    if len(tri) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1)
    ok = ln > 1e-14
    tri, n = tri[ok], n[ok] / ln[ok, None]
    pieces, parent = _split_triangles(tri, spacing)
    return pieces.mean(axis=1), n[parent]


def _primitive_points(
    geom: ET.Element, spacing: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Surface samples and unit normals of a URDF box, cylinder or sphere (shape (n, 3) each),
    on a regular grid of about ``spacing``; None for other geometry."""
    box = geom.find("box")
    if box is not None:
        size = np.array([float(v) for v in box.get("size", "0 0 0").split()])
        half = size / 2
        pts, nrm = [], []
        for ax in range(3):
            u, v = [k for k in range(3) if k != ax]
            nu = max(1, int(math.ceil(size[u] / spacing)))
            nv = max(1, int(math.ceil(size[v] / spacing)))
            gu = (np.arange(nu) + 0.5) / nu * size[u] - half[u]
            gv = (np.arange(nv) + 0.5) / nv * size[v] - half[v]
            U, V = (a.ravel() for a in np.meshgrid(gu, gv, indexing="ij"))
            for sgn in (-1.0, 1.0):
                p = np.zeros((len(U), 3))
                p[:, u], p[:, v], p[:, ax] = U, V, sgn * half[ax]
                q = np.zeros((len(U), 3))
                q[:, ax] = sgn
                pts.append(p)
                nrm.append(q)
        return np.vstack(pts), np.vstack(nrm)
    cyl = geom.find("cylinder")
    if cyl is not None:
        r, h = float(cyl.get("radius", 0)), float(cyl.get("length", 0))
        n_c = max(8, int(math.ceil(2 * math.pi * r / spacing)))
        th = (np.arange(n_c) + 0.5) * 2 * math.pi / n_c
        n_z = max(1, int(math.ceil(h / spacing)))
        zs = (np.arange(n_z) + 0.5) / n_z * h - h / 2
        side = np.column_stack(
            [np.tile(r * np.cos(th), n_z), np.tile(r * np.sin(th), n_z), np.repeat(zs, n_c)]
        )
        side_n = np.column_stack(
            [np.tile(np.cos(th), n_z), np.tile(np.sin(th), n_z), np.zeros(len(side))]
        )
        n_r = max(1, int(math.ceil(r / spacing)))
        disc = []
        for k in range(n_r):  # rings of equal width, samples about spacing apart on each
            rr = (k + 0.5) / n_r * r
            m = max(1, int(math.ceil(2 * math.pi * rr / spacing)))
            t = (np.arange(m) + 0.5) * 2 * math.pi / m
            disc.append(np.column_stack([rr * np.cos(t), rr * np.sin(t)]))
        disc = np.vstack(disc)
        caps = [np.column_stack([disc, np.full(len(disc), z)]) for z in (-h / 2, h / 2)]
        caps_n = [np.tile([0.0, 0.0, s], (len(disc), 1)) for s in (-1.0, 1.0)]
        return np.vstack([side, *caps]), np.vstack([side_n, *caps_n])
    sph = geom.find("sphere")
    if sph is not None:
        r = float(sph.get("radius", 0))
        n = max(20, int(math.ceil(4 * math.pi * r**2 / spacing**2)))
        k = np.arange(n) + 0.5  # Fibonacci sphere: even coverage
        z = 1 - 2 * k / n
        phi = math.pi * (1 + 5**0.5) * k
        u = np.column_stack([np.sqrt(1 - z**2) * np.cos(phi), np.sqrt(1 - z**2) * np.sin(phi), z])
        return r * u, u
    return None


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    T_origin: NDArray[np.float64]
    axis: NDArray[np.float64]


@dataclass(eq=False)
class RobotModel:
    """A robot's kinematic tree and link surface samples, parsed from a URDF.

    Build with :meth:`from_urdf`. Attributes
    ----------
    name : str
    links : list of str
        Link names in tree order (parents before children).
    joints : list of _Joint
        Every joint, in tree order.
    joint_names : list of str, length n_dof
        Movable (revolute, continuous, prismatic) joints: the order of ``joint_positions``.
    link_points : dict of str to ndarray, shape (n_samples, 3)
        Surface samples of each link with geometry, in the link frame [m].
    sample_spacing : float
        Surface sample spacing [m].
    link_normals : dict of str to ndarray, shape (n_samples, 3)
        Unit surface normal at each sample, link frame (sign arbitrary).
    """

    name: str
    links: list[str]
    joints: list[_Joint]
    joint_names: list[str]
    link_points: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    sample_spacing: float = 0.005
    link_normals: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    @property
    def n_dof(self) -> int:
        return len(self.joint_names)

    @classmethod
    def from_urdf(
        cls,
        urdf: str | os.PathLike[str],
        sample_spacing: float = 0.005,
        geometry: str = "visual",
        random_state: int = 0,
    ) -> RobotModel:
        """Parse a URDF and sample its link surfaces.

        Parameters
        ----------
        urdf : path
            URDF file; a relative path that does not exist is looked up in pybullet_data.
        sample_spacing : float
            Surface sample spacing [m]: mesh triangles are bisected until no edge is longer,
            one sample (with its face normal) per piece; primitives on a grid of that step.
            5 mm by default: with the normals the self-filter's surface distance is accurate to
            well under a millimetre across a face, and the spacing only pads sharp edges.
        geometry : {"visual", "collision"}
            Which link geometry to sample (a depth camera sees the visual one); the other is used
            for links that lack the chosen kind.
        random_state : int
            Unused (the sampling is deterministic); kept for compatibility.
        """
        if geometry not in ("visual", "collision"):
            raise InputError(f"Expected geometry 'visual' or 'collision', got {geometry!r}")
        if not sample_spacing > 0:
            raise InputError(f"Expected a positive sample_spacing [m], got {sample_spacing!r}")
        path = resolve_urdf_path(urdf)
        try:
            root = ET.parse(path).getroot()
        except ET.ParseError as exc:
            raise InputError(f"Cannot parse robot URDF {path}: {exc}") from exc
        joints: list[_Joint] = []
        for j in root.findall("joint"):
            axis_el = j.find("axis")
            axis = np.array(
                [
                    float(v)
                    for v in (
                        axis_el.get("xyz", "1 0 0") if axis_el is not None else "1 0 0"
                    ).split()
                ]
            )
            nrm = np.linalg.norm(axis)
            joints.append(
                _Joint(
                    name=j.get("name", ""),
                    type=j.get("type", "fixed"),
                    parent=j.find("parent").get("link"),
                    child=j.find("child").get("link"),
                    T_origin=_origin(j.find("origin")),
                    axis=axis / nrm if nrm > 0 else np.array([1.0, 0.0, 0.0]),
                )
            )
        link_names = [lk.get("name") for lk in root.findall("link")]
        children = {j.child for j in joints}
        roots = [n for n in link_names if n not in children]
        if len(roots) != 1:
            raise InputError(f"Expected one root link in {path}, got {roots}")
        order, tree_joints, frontier = [roots[0]], [], [roots[0]]
        while frontier:
            parent = frontier.pop(0)
            for j in joints:
                if j.parent == parent:
                    tree_joints.append(j)
                    order.append(j.child)
                    frontier.append(j.child)
        other = "collision" if geometry == "visual" else "visual"
        link_points: dict[str, NDArray[np.float64]] = {}
        link_normals: dict[str, NDArray[np.float64]] = {}
        for lk in root.findall("link"):
            chunks, nchunks = [], []
            elems = lk.findall(geometry) or lk.findall(other)
            for el in elems:
                geom = el.find("geometry")
                if geom is None:
                    continue
                T = _origin(el.find("origin"))
                mesh = geom.find("mesh")
                if mesh is not None:
                    mpath = (path.parent / mesh.get("filename", "")).resolve()
                    fname = mesh.get("filename", "")
                    if fname.startswith("package://"):
                        mpath = path.parent / fname.split("/", 3)[-1]
                    if not mpath.is_file():
                        raise InputError(
                            f"Mesh {mpath} of link {lk.get('name')} in {path} not found"
                        )
                    tri = _read_stl(mpath) if mpath.suffix.lower() == ".stl" else _read_obj(mpath)
                    scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
                    pts, nrm = _sample_triangles(tri * scale, sample_spacing)
                else:
                    prim = _primitive_points(geom, sample_spacing)
                    if prim is None:
                        continue
                    pts, nrm = prim
                chunks.append(pts @ T[:3, :3].T + T[:3, 3])
                nchunks.append(nrm @ T[:3, :3].T)
            if chunks:
                link_points[lk.get("name")] = np.vstack(chunks)
                link_normals[lk.get("name")] = np.vstack(nchunks)
        movable = [j.name for j in tree_joints if j.type in ("revolute", "continuous", "prismatic")]
        return cls(
            name=root.get("name", path.stem),
            links=order,
            joints=tree_joints,
            joint_names=movable,
            link_points=link_points,
            sample_spacing=float(sample_spacing),
            link_normals=link_normals,
        )

    def link_transforms(
        self, joint_positions: ArrayLike, T_base2world: ArrayLike | None = None
    ) -> dict[str, NDArray[np.float64]]:
        """Forward kinematics: the pose of every link in the world.

        Parameters
        ----------
        joint_positions : array-like, shape (n_dof,)
            Positions of the movable joints, in the order of ``joint_names`` [rad or m].
        T_base2world : array-like, shape (4, 4), optional
            Pose of the root link in the world (identity when omitted).

        Returns
        -------
        T_link2world : dict of str to ndarray, shape (4, 4)
        """
        q = np.asarray(joint_positions, dtype=np.float64).reshape(-1)
        if q.shape != (self.n_dof,) or not np.all(np.isfinite(q)):
            raise InputError(
                f"Expected {self.n_dof} finite joint positions for robot {self.name!r} "
                f"({', '.join(self.joint_names)}), got shape {q.shape}"
            )
        T0 = np.eye(4) if T_base2world is None else check_transform(T_base2world, "T_base2world")
        qmap = dict(zip(self.joint_names, q, strict=True))
        out = {self.links[0]: T0}
        for j in self.joints:
            T = out[j.parent] @ j.T_origin
            if j.name in qmap:
                M = np.eye(4)
                if j.type == "prismatic":
                    M[:3, 3] = j.axis * qmap[j.name]
                else:
                    M[:3, :3] = _axis_rotation(j.axis, qmap[j.name])
                T = T @ M
            out[j.child] = T
        return out

    def surface_points(
        self, joint_positions: ArrayLike, T_base2world: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Link surface samples in the world at the given joint positions, shape (n_samples, 3)."""
        Ts = self.link_transforms(joint_positions, T_base2world)
        chunks = [p @ Ts[n][:3, :3].T + Ts[n][:3, 3] for n, p in self.link_points.items()]
        return np.vstack(chunks) if chunks else np.zeros((0, 3))


@dataclass(eq=False)
class RobotPose:
    """A robot at a known configuration: what the self-filter needs for one frame.

    Attributes
    ----------
    model : RobotModel
    joint_positions : ndarray, shape (n_dof,)
        [rad or m], in ``model.joint_names`` order.
    T_base2world : ndarray, shape (4, 4)
    """

    model: RobotModel
    joint_positions: NDArray[np.float64]
    T_base2world: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        self.joint_positions = np.asarray(self.joint_positions, dtype=np.float64).reshape(-1)
        if self.joint_positions.shape != (self.model.n_dof,):
            raise InputError(
                f"Expected {self.model.n_dof} joint positions for robot {self.model.name!r}, got "
                f"{self.joint_positions.shape[0]}; pass --robot-state with one value per joint"
            )
        self.T_base2world = check_transform(self.T_base2world, "T_base2world")

    @classmethod
    def from_meta(
        cls, robot_meta: dict, joint_positions: ArrayLike, sample_spacing: float = 0.005
    ) -> RobotPose:
        """Build from a recording's ``meta.robot`` ({"urdf", "T_base2world", "joint_names"})."""
        if not robot_meta or "urdf" not in robot_meta:
            raise InputError(
                "Expected meta.json 'robot' with a 'urdf' entry to filter the robot out"
            )
        model = _cached_model(str(robot_meta["urdf"]), float(sample_spacing))
        q = np.asarray(joint_positions, dtype=np.float64).reshape(-1)
        names = robot_meta.get("joint_names")
        if names and list(names) != model.joint_names and set(names) <= set(model.joint_names):
            full = np.zeros(model.n_dof)
            for name, v in zip(names, q, strict=False):
                full[model.joint_names.index(name)] = v
            q = full
        return cls(
            model, q, np.asarray(robot_meta.get("T_base2world", np.eye(4)), dtype=np.float64)
        )


_MODEL_CACHE: dict[tuple[str, float], RobotModel] = {}


def _cached_model(urdf: str, spacing: float) -> RobotModel:
    key = (urdf, spacing)
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = RobotModel.from_urdf(urdf, sample_spacing=spacing)
    return _MODEL_CACHE[key]
