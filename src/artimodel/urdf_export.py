"""URDF export of an articulated-object model: links from the skeleton, joints from the model.

Layout of the written URDF
--------------------------
- ``base``: the static part, at the world origin with the world's axes, mass 0 (static in
  PyBullet; ``useFixedBase=True`` says the same; elsewhere attach it to ``world`` with a fixed
  joint). It carries the skeleton lines that no joint moves.
- one link ``link_<m>`` per model joint ``m``, child of ``base`` or of the link of joint
  ``joints[m].parent``. Its frame sits at the joint's origin with the **world's axes at the all-zero
  joint configuration**, so the joint's ``<origin xyz>`` is the joint origin minus the parent
  link's origin (``rpy = 0``) and its ``<axis>`` is the model's axis: both expressed in the parent
  frame, as URDF wants.
- joint types: revolute -> ``revolute``, prismatic -> ``prismatic`` (limits in rad / m, the joint's
  unit), rigid -> ``fixed``.
- geometry (visual and collision), moved from the model's reference configuration to the zero
  configuration: for a plate-like skeleton, the oriented box of the link's reference points when
  the model has a labelled reference cloud (``reference_points`` / ``reference_link``), else a box
  along each skeleton line (width = the second principal extent, spanning towards the hinge axis
  of a revolute joint); for a pipe-like one a cylinder along each line (radius from the link's
  points when known). Inertials are those of the shapes, ``link_mass_kg`` spread by volume.

Lines are assigned to joints by :func:`artimodel.recognition.assign_lines_to_joints` (the labelled
reference cloud when the model has one).

Joint axes and origins of the model are taken as those of the all-zero configuration (a child
joint's axis moves with its parent); the skeleton is at ``model.reference_state``.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError
from .io.atomic import atomic_write_text
from .recognition import assign_lines_to_joints, joint_chain, pose_points
from .types import ArticulatedModel, JointType

__all__ = ["model_to_urdf", "export_urdf", "urdf_names", "rpy_from_matrix", "BASE_LINK"]

#: Name of the static base link.
BASE_LINK = "base"

#: A link's reference cloud of at least this many points gives its shape (an oriented box).
MIN_CLOUD_POINTS = 20
#: Smallest edge of a shape [m].
MIN_SHAPE_M = 0.005

_URDF_TYPE = {
    JointType.REVOLUTE: "revolute",
    JointType.PRISMATIC: "prismatic",
    JointType.RIGID: "fixed",
}


def _f(x: float) -> str:
    """A float that reads back exactly (shortest repr), without '-0'."""
    x = float(x)
    return repr(0.0 if x == 0.0 else x)


def _v(v: ArrayLike) -> str:
    return " ".join(_f(x) for x in np.asarray(v, dtype=np.float64).reshape(-1))


def rpy_from_matrix(R: ArrayLike) -> NDArray[np.float64]:
    """URDF roll-pitch-yaw of a rotation matrix, ``R = Rz(yaw) Ry(pitch) Rx(roll)``.

    Parameters
    ----------
    R : array-like, shape (3, 3)

    Returns
    -------
    rpy : ndarray, shape (3,)
        [rad].
    """
    R = np.asarray(R, dtype=np.float64)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    return np.array([roll, pitch, yaw])


def _frame_from(x: NDArray[np.float64], hint: NDArray[np.float64]) -> NDArray[np.float64]:
    """Right-handed rotation, shape (3, 3), whose first column is ``x`` and second lies towards
    ``hint`` (orthogonalised; any perpendicular when ``hint`` is parallel to ``x``)."""
    x = x / np.linalg.norm(x)
    y = hint - (hint @ x) * x
    if np.linalg.norm(y) < 1e-9:
        trial = np.eye(3)[int(np.argmin(np.abs(x)))]
        y = trial - (trial @ x) * x
    y = y / np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def _check_tree(model: ArticulatedModel) -> list[int]:
    """Joint indices in an order where every parent comes before its children."""
    for j in range(model.n_joints):
        joint_chain(model, j)  # raises on cycles / out-of-range parents
    order: list[int] = []
    placed: set[int] = set()
    while len(order) < model.n_joints:
        for j, joint in enumerate(model.joints):
            if j not in placed and (joint.parent < 0 or joint.parent in placed):
                order.append(j)
                placed.add(j)
    return order


def urdf_names(model: ArticulatedModel) -> tuple[list[str], list[str]]:
    """The URDF joint and link names of a model's joints (sanitised, unique), in joint order."""
    used: set[str] = {BASE_LINK}
    joint_names, link_names = [], []
    for m, j in enumerate(model.joints):
        base = re.sub(r"[^A-Za-z0-9_.-]", "_", j.name) if j.name else f"joint_{m}"
        name = base
        k = 1
        while name in used:
            name = f"{base}_{k}"
            k += 1
        used.add(name)
        joint_names.append(name)
        link = f"link_{m}"
        while link in used:
            link = f"{link}_"
        used.add(link)
        link_names.append(link)
    return joint_names, link_names


def _shape_sizes(
    model: ArticulatedModel, link_radius_m: float | None
) -> tuple[float, float, float]:
    """(cylinder radius, box width, box thickness) [m] from the skeleton's extent."""
    ext = (
        np.sort(np.abs(model.skeleton.extent))[::-1] if model.skeleton is not None else np.zeros(3)
    )
    if link_radius_m is not None:
        radius = float(link_radius_m)
    else:
        radius = float(np.clip(0.5 * ext[2], 0.005, 0.03)) if ext[2] > 0 else 0.01
    width = float(ext[1]) if ext[1] > 0 else 0.05
    thickness = float(np.clip(ext[2], 0.005, 0.1)) if ext[2] > 0 else 0.02
    return radius, width, thickness


@dataclass(frozen=True)
class _Shape:
    """A box (dims: 3 edge lengths, along R's columns) or a cylinder (dims: radius, length; axis
    R's third column), centred at ``centre`` (world, zero configuration) [m]."""

    kind: str
    dims: tuple[float, ...]
    centre: NDArray[np.float64]
    R: NDArray[np.float64]

    @property
    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.dims))
        return float(math.pi * self.dims[0] ** 2 * self.dims[1])

    @property
    def unit_inertia(self) -> NDArray[np.float64]:
        """Inertia per kg about the centre, in the shape's frame, shape (3, 3)."""
        if self.kind == "box":
            a, b, c = self.dims
            return np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) / 12.0
        r, h = self.dims
        return np.diag([(3 * r * r + h * h) / 12.0, (3 * r * r + h * h) / 12.0, r * r / 2.0])


def _cloud_box(points: NDArray[np.float64]) -> _Shape:
    """Oriented box of a link's points (principal axes; 2nd-98th percentile on each)."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    R = vt.T
    if np.linalg.det(R) < 0:
        R[:, 2] *= -1.0
    proj = (points - c) @ R
    lo, hi = np.percentile(proj, 2.0, axis=0), np.percentile(proj, 98.0, axis=0)
    dims = np.maximum(hi - lo, MIN_SHAPE_M)
    return _Shape("box", tuple(float(x) for x in dims), c + R @ (0.5 * (lo + hi)), R)


def _link_shapes(model: ArticulatedModel, link_radius_m: float | None) -> dict[int, list[_Shape]]:
    """Shapes per joint index (-1: base) at the all-zero configuration."""
    zeros = np.zeros(model.n_joints)
    skel = model.skeleton
    plane_like = bool(skel is not None and skel.plane_like)
    # the labelled reference cloud at the zero configuration, per link
    clouds: dict[int, NDArray[np.float64]] = {}
    if model.reference_points is not None and model.reference_link is not None:
        for j in np.unique(model.reference_link):
            j = int(j)
            if j >= model.n_joints:
                continue
            pts = model.reference_points[model.reference_link == j]
            clouds[j] = pose_points(model, pts, j, zeros) if j >= 0 else pts
    segs: dict[int, list[NDArray[np.float64]]] = {}
    if skel is not None and len(skel.lines):
        owner = assign_lines_to_joints(model)
        for line, j in zip(skel.lines, owner, strict=True):
            seg = pose_points(model, line, int(j), zeros) if j >= 0 else line.copy()
            if np.linalg.norm(seg[1] - seg[0]) > 1e-6:
                segs.setdefault(int(j), []).append(seg)
    radius, width, thickness = _shape_sizes(model, link_radius_m)
    out: dict[int, list[_Shape]] = {}
    for j in sorted(set(segs) | set(clouds)):
        cloud = clouds.get(j)
        has_cloud = cloud is not None and len(cloud) >= MIN_CLOUD_POINTS
        if has_cloud and (plane_like or j not in segs):
            out[j] = [_cloud_box(cloud)]
            continue
        shapes = []
        for a, b in segs.get(j, []):
            length = float(np.linalg.norm(b - a))
            centre = 0.5 * (a + b)
            if plane_like:
                joint = model.joints[j] if j >= 0 else None
                hint = np.array([0.0, 0.0, 1.0])
                if joint is not None and joint.type is JointType.REVOLUTE:
                    # the plate holds the hinge axis: width towards it, or radial when parallel
                    hint = joint.axis.copy()
                    if abs(joint.axis @ (b - a)) / length > 0.95:
                        rel = centre - joint.origin
                        hint = -(rel - (rel @ joint.axis) * joint.axis)
                elif joint is not None and joint.type is JointType.PRISMATIC:
                    hint = np.cross(joint.axis, (b - a) / length)
                R = _frame_from(b - a, hint)
                shapes.append(_Shape("box", (length, width, thickness), centre, R))
            else:
                r = radius
                if has_cloud and link_radius_m is None:
                    r = float(np.clip(np.median(_segment_distance(cloud, a, b)), 0.005, 0.05))
                R = _frame_from(b - a, np.array([0.0, 0.0, 1.0]))[:, [1, 2, 0]]  # z along line
                shapes.append(_Shape("cylinder", (r, length), centre, R))
        out[j] = shapes
    return out


def _segment_distance(points: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]):
    """Distance of each point, shape (n_points, 3), to the segment a-b, shape (n_points,)."""
    d = b - a
    t = np.clip((points - a) @ d / float(d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * d), axis=1)


def model_to_urdf(
    model: ArticulatedModel,
    robot_name: str | None = None,
    link_mass_kg: float = 1.0,
    link_radius_m: float | None = None,
    effort: float = 1000.0,
    velocity: float = 10.0,
) -> str:
    """The URDF text of a model (see the module docstring for the layout).

    Parameters
    ----------
    model : ArticulatedModel
        Joints (axis, origin, limits, parent) and, for geometry, a skeleton.
    robot_name : str, optional
        ``<robot name>``; default the model's name.
    link_mass_kg : float
        Mass of each moving link [kg].
    link_radius_m : float, optional
        Cylinder radius of pipe-like links; default half the skeleton's smallest extent, clipped
        to [5 mm, 3 cm].
    effort, velocity : float
        URDF ``<limit>`` effort [N m or N] and velocity [rad/s or m/s] (not known to the model).

    Returns
    -------
    urdf : str
    """
    if not isinstance(model, ArticulatedModel):
        raise InputError(f"Expected an ArticulatedModel, got {type(model).__name__}")
    if not (link_mass_kg > 0 and math.isfinite(link_mass_kg)):
        raise InputError(f"Expected a positive link mass, got {link_mass_kg!r}")
    order = _check_tree(model)
    joint_names, link_names = urdf_names(model)
    shapes = _link_shapes(model, link_radius_m)

    robot = ET.Element("robot", name=robot_name or model.name)
    robot.append(
        ET.Comment(
            f" written by artimodel from model {model.name!r}: link frames are world-aligned "
            "at the all-zero joint configuration; fix the base (useFixedBase=True) "
        )
    )

    def add_link(name: str, joint_index: int, frame_origin: NDArray[np.float64]) -> None:
        link = ET.SubElement(robot, "link", name=name)
        own = shapes.get(joint_index, [])
        for shape in own:
            rpy = rpy_from_matrix(shape.R)
            for tag in ("visual", "collision"):
                el = ET.SubElement(link, tag)
                ET.SubElement(el, "origin", xyz=_v(shape.centre - frame_origin), rpy=_v(rpy))
                g = ET.SubElement(el, "geometry")
                if shape.kind == "box":
                    ET.SubElement(g, "box", size=_v(shape.dims))
                else:
                    ET.SubElement(g, "cylinder", radius=_f(shape.dims[0]), length=_f(shape.dims[1]))
        inertial = ET.SubElement(link, "inertial")
        if joint_index < 0:  # the base: mass 0, i.e. static in PyBullet even without useFixedBase
            ET.SubElement(inertial, "mass", value="0")
            ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
            return
        if not own:  # a link without geometry: a small point-like mass at its frame
            com, inertia = np.zeros(3), 1e-4 * link_mass_kg * np.eye(3)
        else:
            vol = np.array([sh.volume for sh in own])
            w = vol / vol.sum()
            centres = np.array([sh.centre - frame_origin for sh in own])
            com = w @ centres
            inertia = np.zeros((3, 3))
            for wk, ck, sh in zip(w, centres, own, strict=True):
                mk = wk * link_mass_kg
                r = ck - com
                inertia += mk * (sh.R @ sh.unit_inertia @ sh.R.T)
                inertia += mk * ((r @ r) * np.eye(3) - np.outer(r, r))
        ET.SubElement(inertial, "origin", xyz=_v(com), rpy="0 0 0")
        ET.SubElement(inertial, "mass", value=_f(link_mass_kg))
        ET.SubElement(
            inertial,
            "inertia",
            ixx=_f(inertia[0, 0]),
            ixy=_f(inertia[0, 1]),
            ixz=_f(inertia[0, 2]),
            iyy=_f(inertia[1, 1]),
            iyz=_f(inertia[1, 2]),
            izz=_f(inertia[2, 2]),
        )

    add_link(BASE_LINK, -1, np.zeros(3))
    for m in order:
        add_link(link_names[m], m, model.joints[m].origin)
    for m in order:
        j = model.joints[m]
        parent_origin = np.zeros(3) if j.parent < 0 else model.joints[j.parent].origin
        parent_link = BASE_LINK if j.parent < 0 else link_names[j.parent]
        el = ET.SubElement(robot, "joint", name=joint_names[m], type=_URDF_TYPE[j.type])
        ET.SubElement(el, "parent", link=parent_link)
        ET.SubElement(el, "child", link=link_names[m])
        ET.SubElement(el, "origin", xyz=_v(j.origin - parent_origin), rpy="0 0 0")
        if j.type is not JointType.RIGID:
            ET.SubElement(el, "axis", xyz=_v(j.axis))
            ET.SubElement(
                el,
                "limit",
                lower=_f(j.lower),
                upper=_f(j.upper),
                effort=_f(effort),
                velocity=_f(velocity),
            )
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def export_urdf(model: ArticulatedModel, path: str | os.PathLike[str], **kwargs: object) -> Path:
    """Write :func:`model_to_urdf` of ``model`` to ``path`` atomically (temp file + rename).

    Parameters
    ----------
    model : ArticulatedModel
    path : str or path-like
        Target ``.urdf`` file; its folder must exist.
    **kwargs
        Passed to :func:`model_to_urdf`.

    Returns
    -------
    path : Path
    """
    return atomic_write_text(path, model_to_urdf(model, **kwargs))
