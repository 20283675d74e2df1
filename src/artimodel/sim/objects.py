"""Articulated objects for the simulator: parametric URDFs of the built-in objects, and any URDF
with a named joint (PartNet-Mobility's ``mobility.urdf`` included).

Every built-in object is generated as URDF text from the parameters below, with the object frame at
its first hinge / slide: the moving panel extends along +x of the object frame at joint state 0, the
handle sits on the +y side (the side the robot stands on), and a positive joint state opens it.
The static base is kept small (a hinge post, a rail frame), so the object's skeleton is that of its
moving parts.

Object parameters (documented here, used by both the simulation and the ground-truth model)
------------------------------------------------------------------------------------------------
car_door
    Door 1.0 m wide x 0.9 m high (0.5 m panel + 0.4 m window frame), 25 kg. Hinge axis tilted
    3 degrees from vertical towards the door, so gravity pulls it shut with
    ``m g r_com sin(3 deg) sin(q)`` (about 6.4 N m at 90 deg, 5.8 N m at the 65 deg limit).
    Range 0 to 65 deg. Viscous damping 2.0 N m s/rad, Coulomb friction 0.8 N m. Check strap with two
    detents (at 22 and 45 deg): potential wells of depth 0.35 J and width 0.05 rad that pull the
    door into each detent and then resist opening out of it with up to 4.2 N m. Handle at the rear
    edge, 0.88 m from the hinge, 0.42 m above the door's bottom.
cabinet_door
    Kitchen cabinet door 0.5 m x 0.7 m, 4 kg, vertical hinge, range 0 to 100 deg, damping
    0.3 N m s/rad, friction 0.15 N m, a weak magnetic catch at 0 (well of 0.05 J, width 0.06 rad).
dishwasher
    Door 0.6 m wide x 0.6 m high, 7 kg, horizontal hinge at the bottom: gravity opens it
    (``m g r sin q``, up to 21 N m), a counterbalance spring closes it (``k (q + q0)``,
    k = 9 N m/rad, q0 = 0.5 rad). Range 0 to 85 deg, damping 1.0 N m s/rad, friction 0.6 N m.
drawer
    Drawer 0.45 x 0.45 x 0.18 m, 3 kg, prismatic, range 0 to 0.40 m, damping 6 N s/m, friction 3 N,
    on a small rail frame.
tap
    Lever 0.16 m, 0.25 kg, vertical axis on a small post (the tap body), range 0 to 90 deg, damping
    0.02 N m s/rad, friction 0.05 N m.
phone_arm
    Two 0.36 m / 0.30 m tubes (0.6 kg / 0.4 kg) and a phone plate (0.2 kg) on a clamp post; two
    revolute joints with parallel vertical axes (a chain: joint 1 is carried by link 1), ranges 0 to
    90 deg and 0 to 100 deg, friction hinges (0.35 / 0.25 N m), damping 0.1 N m s/rad.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import SimulationError

__all__ = [
    "BUILTIN_OBJECTS",
    "Box",
    "JointParams",
    "ObjectSpec",
    "builtin_object",
    "object_spec",
    "urdf_object",
    "gaussian_detents",
]


@dataclass(frozen=True)
class Box:
    """A box-shaped visual/collision element of a link, in the link frame.

    Attributes
    ----------
    size : tuple of 3 float
        Edge lengths [m].
    xyz : tuple of 3 float
        Centre [m].
    rgba : tuple of 4 float
    """

    size: tuple[float, float, float]
    xyz: tuple[float, float, float]
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.65, 1.0)

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))


ExtraTorque = Callable[[float], float]


def gaussian_detents(centres: list[float], depth: float, width: float) -> Callable[[float], float]:
    """Generalised force of detents (potential wells) that the object exerts on itself.

    ``V(q) = -depth * sum_k exp(-(q - c_k)^2 / (2 width^2))``; the returned function gives
    ``-dV/dq`` [N m or N], i.e. the torque the detent applies to the joint (the force the user must
    overcome is its negative).
    """
    c = [float(x) for x in centres]
    w2 = float(width) ** 2

    def tau(q: float) -> float:
        total = 0.0
        for ck in c:
            x = q - ck
            total -= depth * x / w2 * math.exp(-(x * x) / (2.0 * w2))
        return total

    return tau


@dataclass
class JointParams:
    """Dynamics of one actuated joint of an object, beyond what the URDF holds.

    Attributes
    ----------
    name : str
        URDF joint name.
    friction : float
        Coulomb friction [N m or N] (a velocity motor at target 0 with this maximum force).
    damping : float
        Viscous damping [N m s/rad or N s/m] (written into the URDF; PyBullet applies it).
    extra_torque : callable q -> float or None
        Position-dependent generalised force the mechanism applies to the joint (detents,
        springs) [N m or N]; gravity is not part of it (the simulation applies gravity).
    demo_fraction : float
        Fraction of the joint range a demonstration opens to (about; varied per demo).
    """

    name: str
    friction: float = 0.0
    damping: float = 0.0
    extra_torque: Callable[[float], float] | None = None
    demo_fraction: float = 0.92
    sign: float = 1.0


@dataclass
class ObjectSpec:
    """An articulated object ready to be loaded into the simulated world.

    Attributes
    ----------
    name : str
    urdf_path : Path
        URDF file (generated into a cache folder for built-in objects).
    joints : list of JointParams
        The joints the recording models, in order (a chain parent before its child).
    handle_link : str
        Link carrying the grasp point.
    handle_point : ndarray, shape (3,)
        Grasp point in the handle link's URDF frame [m].
    handle_dir : ndarray, shape (3,)
        Unit direction along the handle in the handle link frame (the hand slides along it).
    position : ndarray, shape (3,)
        World position of the object's base frame [m].
    yaw_rad : float
        Rotation of the base about the world z axis.
    base_rpy : tuple of 3 float
        Extra roll-pitch-yaw applied before the yaw (PartNet objects are y-up).
    scale : float
        Global scaling passed to ``loadURDF``.
    description : str
    """

    name: str
    urdf_path: Path
    joints: list[JointParams]
    handle_link: str
    handle_point: NDArray[np.float64]
    handle_dir: NDArray[np.float64]
    position: NDArray[np.float64]
    yaw_rad: float = 0.0
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0
    description: str = ""
    phased: bool = False
    extra: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# URDF generation


def _fmt(v) -> str:
    return " ".join(f"{float(x):.12g}" for x in v)


def _inertial(boxes: list[Box], mass: float) -> tuple[NDArray, NDArray]:
    """Centre of mass and inertia tensor (about the COM, link axes) of boxes of uniform density.

    The URDF gets only the diagonal (products of inertia dropped, a few per cent of the diagonal for
    these shapes): PyBullet would otherwise rotate the link's inertial frame, and its inverse
    dynamics then reads joint axes in the wrong frame."""
    vols = np.array([b.volume for b in boxes])
    masses = mass * vols / vols.sum()
    centres = np.array([b.xyz for b in boxes], dtype=float)
    com = (masses[:, None] * centres).sum(axis=0) / mass
    inertia = np.zeros((3, 3))
    for b, m, c in zip(boxes, masses, centres, strict=False):
        sx, sy, sz = b.size
        local = m / 12.0 * np.diag([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])
        d = c - com
        inertia += local + m * (d @ d * np.eye(3) - np.outer(d, d))
    return com, inertia


def _link_xml(name: str, boxes: list[Box], mass: float) -> str:
    com, inertia = _inertial(boxes, mass)
    parts = [f'  <link name="{name}">']
    parts.append(
        f'    <inertial><origin xyz="{_fmt(com)}"/><mass value="{mass:.6g}"/>'
        f'<inertia ixx="{inertia[0, 0]:.6g}" ixy="0" ixz="0" '
        f'iyy="{inertia[1, 1]:.6g}" iyz="0" izz="{inertia[2, 2]:.6g}"/></inertial>'
    )
    for b in boxes:
        geom = f'<geometry><box size="{_fmt(b.size)}"/></geometry>'
        parts.append(
            f'    <visual><origin xyz="{_fmt(b.xyz)}"/>{geom}'
            f'<material name="m_{name}"><color rgba="{_fmt(b.rgba)}"/></material></visual>'
        )
        parts.append(f'    <collision><origin xyz="{_fmt(b.xyz)}"/>{geom}</collision>')
    parts.append("  </link>")
    return "\n".join(parts)


def _joint_xml(
    name: str,
    jtype: str,
    parent: str,
    child: str,
    xyz=(0.0, 0.0, 0.0),
    axis=(0.0, 0.0, 1.0),
    lower: float = 0.0,
    upper: float = 0.0,
    damping: float = 0.0,
    rpy=(0.0, 0.0, 0.0),
) -> str:
    s = (
        f'  <joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
    )
    if jtype != "fixed":
        s += (
            f'<axis xyz="{_fmt(axis)}"/><limit lower="{lower:.9g}" upper="{upper:.9g}" '
            f'effort="1000" velocity="10"/><dynamics damping="{damping:.6g}" friction="0"/>'
        )
    return s + "</joint>"


def _robot_xml(name: str, links: list[str], joints: list[str]) -> str:
    return "\n".join(
        ['<?xml version="1.0"?>', f'<robot name="{name}">', *links, *joints, "</robot>"]
    )


def _cache_dir() -> Path:
    base = os.environ.get("ARTIMODEL_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "artimodel"
    )
    d = Path(base) / "urdf"
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        import tempfile

        d = Path(tempfile.gettempdir()) / "artimodel-urdf"
        d.mkdir(parents=True, exist_ok=True)
    return d


def _write_urdf(name: str, text: str) -> Path:
    import hashlib

    digest = hashlib.sha1(text.encode()).hexdigest()[:12]
    path = _cache_dir() / f"{name}-{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    return path


GREY = (0.55, 0.55, 0.6, 1.0)
BLUE = (0.2, 0.3, 0.7, 1.0)
DARK = (0.15, 0.15, 0.15, 1.0)
WHITE = (0.85, 0.85, 0.85, 1.0)


def _car_door() -> ObjectSpec:
    tilt = math.radians(3.0)
    w, t = 1.0, 0.05
    door = [
        Box((w, t, 0.5), (w / 2, 0.0, 0.25), BLUE),  # panel
        Box((0.05, 0.04, 0.4), (0.025, 0.0, 0.7), BLUE),  # front pillar (at the hinge)
        Box((0.05, 0.04, 0.4), (w - 0.025, 0.0, 0.7), BLUE),  # rear pillar
        Box((w, 0.04, 0.04), (w / 2, 0.0, 0.88), BLUE),  # roof rail
        Box((0.14, 0.03, 0.03), (0.88, t / 2 + 0.03, 0.42), DARK),  # pull handle (robot side)
        Box((0.02, 0.03, 0.03), (0.82, t / 2 + 0.015, 0.42), DARK),  # handle stand-offs
        Box((0.02, 0.03, 0.03), (0.94, t / 2 + 0.015, 0.42), DARK),
    ]
    post = [Box((0.04, 0.04, 0.9), (-0.03, 0.0, 0.45), GREY)]
    damping = 2.0
    links = [_link_xml("hinge_post", post, 3.0), _link_xml("door", door, 25.0)]
    joints = [
        _joint_xml(
            "door_hinge",
            "revolute",
            "hinge_post",
            "door",
            axis=(math.sin(tilt), 0.0, math.cos(tilt)),
            lower=0.0,
            upper=math.radians(65.0),
            damping=damping,
        )
    ]
    path = _write_urdf("car_door", _robot_xml("car_door", links, joints))
    return ObjectSpec(
        name="car_door",
        urdf_path=path,
        joints=[
            JointParams(
                "door_hinge",
                friction=0.8,
                damping=damping,
                extra_torque=gaussian_detents([math.radians(22.0), math.radians(45.0)], 0.35, 0.05),
            )
        ],
        handle_link="door",
        handle_point=np.array([0.88, t / 2 + 0.045, 0.42]),
        handle_dir=np.array([1.0, 0.0, 0.0]),
        position=np.array([0.92, -0.78, 0.15]),
        yaw_rad=math.radians(90.0),
        description="car door, tilted hinge (gravity closes), two check-strap detents",
    )


def _cabinet_door() -> ObjectSpec:
    w, h, t = 0.5, 0.7, 0.02
    door = [
        Box((w, t, h), (w / 2, 0.0, h / 2), WHITE),
        Box((0.025, 0.03, 0.14), (w - 0.05, t / 2 + 0.03, h / 2), DARK),
        Box((0.02, 0.03, 0.02), (w - 0.05, t / 2 + 0.015, h / 2 - 0.06), DARK),
        Box((0.02, 0.03, 0.02), (w - 0.05, t / 2 + 0.015, h / 2 + 0.06), DARK),
    ]
    post = [Box((0.03, 0.03, h), (-0.025, -0.01, h / 2), GREY)]
    damping = 0.3
    links = [_link_xml("frame", post, 1.0), _link_xml("door", door, 4.0)]
    joints = [
        _joint_xml(
            "hinge",
            "revolute",
            "frame",
            "door",
            axis=(0, 0, 1),
            lower=0.0,
            upper=math.radians(100.0),
            damping=damping,
        )
    ]
    path = _write_urdf("cabinet_door", _robot_xml("cabinet_door", links, joints))
    return ObjectSpec(
        name="cabinet_door",
        urdf_path=path,
        joints=[
            JointParams(
                "hinge",
                friction=0.15,
                damping=damping,
                extra_torque=gaussian_detents([0.0], 0.05, 0.06),
                demo_fraction=0.85,
            )
        ],
        handle_link="door",
        handle_point=np.array([w - 0.05, t / 2 + 0.045, h / 2]),
        handle_dir=np.array([0.0, 0.0, 1.0]),
        position=np.array([0.78, -0.45, 0.3]),
        yaw_rad=math.radians(90.0),
        description="kitchen cabinet door, vertical hinge, magnetic catch",
    )


def _dishwasher() -> ObjectSpec:
    # Object frame: hinge along +x at the door's bottom edge; the door stands up along +z at q = 0
    # and falls towards +y (the robot side) when it opens (rotation about +x would tilt +z to -y,
    # so the axis is -x).
    w, h, t = 0.6, 0.6, 0.05
    door = [
        Box((w, t, h), (0.0, 0.0, h / 2), WHITE),
        Box((0.3, 0.03, 0.025), (0.0, t / 2 + 0.03, h - 0.06), DARK),
        Box((0.02, 0.03, 0.025), (-0.14, t / 2 + 0.015, h - 0.06), DARK),
        Box((0.02, 0.03, 0.025), (0.14, t / 2 + 0.015, h - 0.06), DARK),
    ]
    base = [Box((w, 0.04, 0.04), (0.0, -0.03, -0.03), GREY)]
    damping = 1.0
    k, q0 = 9.0, 0.5
    links = [_link_xml("hinge_bar", base, 2.0), _link_xml("door", door, 7.0)]
    joints = [
        _joint_xml(
            "door_hinge",
            "revolute",
            "hinge_bar",
            "door",
            axis=(-1, 0, 0),
            lower=0.0,
            upper=math.radians(85.0),
            damping=damping,
        )
    ]
    path = _write_urdf("dishwasher", _robot_xml("dishwasher", links, joints))
    return ObjectSpec(
        name="dishwasher",
        urdf_path=path,
        joints=[
            JointParams(
                "door_hinge",
                friction=0.6,
                damping=damping,
                extra_torque=lambda q: -k * (q + q0),
                demo_fraction=0.9,
            )
        ],
        handle_link="door",
        handle_point=np.array([0.0, t / 2 + 0.045, h - 0.06]),
        handle_dir=np.array([1.0, 0.0, 0.0]),
        position=np.array([0.82, 0.25, 0.18]),
        yaw_rad=math.radians(90.0),
        description="dishwasher door, horizontal hinge (gravity opens), counterbalance spring",
    )


def _drawer() -> ObjectSpec:
    # Object frame: the drawer slides along +x (towards the robot after placement).
    d, w, h = 0.45, 0.45, 0.18
    box = [
        Box((0.02, w + 0.04, h + 0.04), (0.0, 0.0, 0.0), WHITE),  # front panel at x = 0
        Box((d, 0.015, h), (-d / 2, w / 2, 0.0), WHITE),
        Box((d, 0.015, h), (-d / 2, -w / 2, 0.0), WHITE),
        Box((0.015, w, h), (-d, 0.0, 0.0), WHITE),
        Box((d, w, 0.012), (-d / 2, 0.0, -h / 2), WHITE),
        Box((0.03, 0.16, 0.025), (0.045, 0.0, 0.03), DARK),  # bar handle
        Box((0.03, 0.02, 0.025), (0.025, -0.07, 0.03), DARK),
        Box((0.03, 0.02, 0.025), (0.025, 0.07, 0.03), DARK),
    ]
    rails = [
        Box((d + 0.05, 0.02, 0.02), (-d / 2 - 0.02, w / 2 + 0.02, -h / 2 - 0.01), GREY),
        Box((d + 0.05, 0.02, 0.02), (-d / 2 - 0.02, -w / 2 - 0.02, -h / 2 - 0.01), GREY),
        Box((0.02, w + 0.06, 0.02), (-d - 0.04, 0.0, -h / 2 - 0.01), GREY),
    ]
    damping = 6.0
    links = [_link_xml("rails", rails, 2.0), _link_xml("drawer", box, 3.0)]
    joints = [
        _joint_xml(
            "slide",
            "prismatic",
            "rails",
            "drawer",
            axis=(1, 0, 0),
            lower=0.0,
            upper=0.40,
            damping=damping,
        )
    ]
    path = _write_urdf("drawer", _robot_xml("drawer", links, joints))
    return ObjectSpec(
        name="drawer",
        urdf_path=path,
        joints=[JointParams("slide", friction=3.0, damping=damping)],
        handle_link="drawer",
        handle_point=np.array([0.06, 0.0, 0.03]),
        handle_dir=np.array([0.0, 1.0, 0.0]),
        position=np.array([0.82, 0.0, 0.55]),
        yaw_rad=math.radians(180.0),
        description="drawer on rails, prismatic",
    )


def _tap() -> ObjectSpec:
    lever = [
        Box((0.16, 0.025, 0.02), (0.08, 0.0, 0.0), WHITE),
        Box((0.04, 0.04, 0.03), (0.0, 0.0, 0.0), WHITE),
    ]
    body = [
        Box((0.05, 0.05, 0.25), (0.0, 0.0, -0.14), GREY),
        Box((0.03, 0.14, 0.03), (0.0, -0.08, -0.06), GREY),
    ]
    damping = 0.02
    links = [_link_xml("tap_body", body, 1.5), _link_xml("lever", lever, 0.25)]
    joints = [
        _joint_xml(
            "lever_joint",
            "revolute",
            "tap_body",
            "lever",
            axis=(0, 0, 1),
            lower=0.0,
            upper=math.radians(90.0),
            damping=damping,
        )
    ]
    path = _write_urdf("tap", _robot_xml("tap", links, joints))
    return ObjectSpec(
        name="tap",
        urdf_path=path,
        joints=[JointParams("lever_joint", friction=0.05, damping=damping)],
        handle_link="lever",
        handle_point=np.array([0.14, 0.0, 0.0]),
        handle_dir=np.array([1.0, 0.0, 0.0]),
        position=np.array([0.62, -0.1, 0.55]),
        yaw_rad=math.radians(-90.0),
        description="tap lever, small revolute joint",
    )


def _phone_arm() -> ObjectSpec:
    l1, l2 = 0.36, 0.30
    post = [Box((0.05, 0.05, 0.16), (0.0, 0.0, -0.09), GREY)]
    link1 = [
        Box((l1, 0.03, 0.03), (l1 / 2, 0.0, 0.0), DARK),
        Box((0.04, 0.04, 0.03), (l1, 0, 0), DARK),
    ]
    link2 = [Box((l2, 0.03, 0.03), (l2 / 2, 0.0, 0.03), DARK)]
    holder = [Box((0.08, 0.02, 0.15), (0.0, 0.02, 0.0), WHITE)]
    links = [
        _link_xml("clamp", post, 1.0),
        _link_xml("arm_1", link1, 0.6),
        _link_xml("arm_2", link2, 0.4),
        _link_xml("holder", holder, 0.2),
    ]
    joints = [
        _joint_xml(
            "joint_1",
            "revolute",
            "clamp",
            "arm_1",
            axis=(0, 0, 1),
            lower=0.0,
            upper=math.radians(90.0),
            damping=0.1,
        ),
        _joint_xml(
            "joint_2",
            "revolute",
            "arm_1",
            "arm_2",
            xyz=(l1, 0.0, 0.0),
            axis=(0, 0, 1),
            lower=0.0,
            upper=math.radians(90.0),
            damping=0.1,
            rpy=(0.0, 0.0, math.radians(40.0)),
        ),
        _joint_xml("holder_mount", "fixed", "arm_2", "holder", xyz=(l2, 0.0, 0.03)),
    ]
    path = _write_urdf("phone_arm", _robot_xml("phone_arm", links, joints))
    return ObjectSpec(
        name="phone_arm",
        urdf_path=path,
        joints=[
            JointParams("joint_1", friction=0.35, damping=0.1, demo_fraction=0.8),
            JointParams("joint_2", friction=0.25, damping=0.1, demo_fraction=0.8),
        ],
        handle_link="holder",
        handle_point=np.array([0.0, 0.035, 0.0]),
        handle_dir=np.array([0.0, 0.0, 1.0]),
        position=np.array([1.0, -0.2, 0.45]),
        yaw_rad=math.radians(90.0),
        phased=True,
        description="phone arm: two revolute joints in a chain",
    )


BUILTIN_OBJECTS: dict[str, Callable[[], ObjectSpec]] = {
    "car_door": _car_door,
    "cabinet_door": _cabinet_door,
    "dishwasher": _dishwasher,
    "drawer": _drawer,
    "tap": _tap,
    "phone_arm": _phone_arm,
}


def builtin_object(name: str) -> ObjectSpec:
    """The built-in object ``name`` (one of ``BUILTIN_OBJECTS``)."""
    if name not in BUILTIN_OBJECTS:
        raise SimulationError(
            f"Unknown object {name!r}; expected one of {sorted(BUILTIN_OBJECTS)}, or pass "
            "--urdf PATH --joint NAME to load any URDF"
        )
    return BUILTIN_OBJECTS[name]()


# --------------------------------------------------------------------------------------------
# Any URDF


def _urdf_tree(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise SimulationError(f"Cannot read {path} as URDF XML: {exc}; pass a valid URDF") from exc


def urdf_object(
    urdf: str | os.PathLike[str],
    joint: str,
    name: str | None = None,
    friction: float = 0.2,
    damping: float | None = None,
) -> ObjectSpec:
    """An object from any URDF with a revolute or prismatic joint named ``joint``.

    Non-unit joint axes are normalised (a normalised copy of the URDF is written next to the
    cache); PartNet-Mobility's y-up models are turned z-up. The handle is placed on the moving
    link automatically (see ``world.World``): for a revolute joint the point of the link's bounding
    box farthest from the axis, for a prismatic joint the centre of its leading face.

    Parameters
    ----------
    urdf : path
    joint : str
        Name of the joint to model.
    friction : float
        Coulomb friction of the joint [N m or N] (URDF friction is ignored by PyBullet).
    damping : float, optional
        Viscous damping; the URDF's ``<dynamics damping>`` when omitted (default 0.5).
    """
    path = Path(urdf).expanduser().resolve()
    if not path.is_file():
        raise SimulationError(f"URDF {path} does not exist; pass the path of a .urdf file")
    root = _urdf_tree(path)
    joints = {j.get("name"): j for j in root.iter("joint")}
    movable = [
        n for n, j in joints.items() if j.get("type") in ("revolute", "prismatic", "continuous")
    ]
    if joint not in joints:
        raise SimulationError(
            f"URDF {path} has no joint named {joint!r}; its movable joints are {movable}: pass one "
            "of them with --joint"
        )
    jel = joints[joint]
    if jel.get("type") not in ("revolute", "prismatic", "continuous"):
        raise SimulationError(
            f"Joint {joint!r} of {path} is {jel.get('type')!r}; expected a revolute or prismatic "
            f"joint, one of {movable}"
        )
    changed = False
    for j in root.iter("joint"):
        ax = j.find("axis")
        if ax is not None and ax.get("xyz"):
            v = np.array([float(x) for x in ax.get("xyz").split()])
            n = float(np.linalg.norm(v))
            if n == 0:
                raise SimulationError(f"Joint {j.get('name')!r} of {path} has a zero axis")
            if abs(n - 1.0) > 1e-12:
                ax.set("xyz", _fmt(v / n))
                changed = True
        if j.get("type") == "continuous" and j.get("name") == joint:
            j.set("type", "revolute")
            lim = j.find("limit")
            if lim is None:
                lim = ET.SubElement(j, "limit")
            lim.set("lower", "0")
            lim.set("upper", f"{math.pi:.9g}")
            changed = True
        if j.get("name") == joint:
            dyn = j.find("dynamics")
            if damping is not None or dyn is None or dyn.get("damping") is None:
                if dyn is None:
                    dyn = ET.SubElement(j, "dynamics")
                dyn.set("damping", f"{(0.5 if damping is None else damping):.6g}")
                changed = True
    dyn = jel.find("dynamics")
    damp = float(dyn.get("damping")) if dyn is not None and dyn.get("damping") else 0.5
    lim = jel.find("limit")
    lower = float(lim.get("lower", 0)) if lim is not None else 0.0
    upper = float(lim.get("upper", 0)) if lim is not None else 0.0
    if not upper > lower:
        raise SimulationError(
            f"Joint {joint!r} of {path} has limits [{lower}, {upper}]; expected lower < upper"
        )
    sign = -1.0 if abs(lower) > abs(upper) else 1.0
    if changed:
        text = ET.tostring(root, encoding="unicode")
        # the copy lives in the cache: make mesh paths absolute so they still resolve
        text = re.sub(
            r'filename="(?!/)([^"]+)"', lambda m: f'filename="{path.parent / m.group(1)}"', text
        )
        path_used = _write_urdf(path.stem, text)
    else:
        path_used = path
    is_partnet = (path.parent / "mobility_v2.json").exists() or path.name == "mobility.urdf"
    child = jel.find("child").get("link")
    return ObjectSpec(
        name=name or f"{path.parent.name}_{joint}",
        urdf_path=path_used,
        joints=[JointParams(joint, friction=friction, damping=damp, sign=sign)],
        handle_link=child,
        handle_point=np.full(3, np.nan),  # chosen from the link's geometry once loaded
        handle_dir=np.array([0.0, 0.0, 1.0]),
        position=np.array([np.nan, np.nan, np.nan]),  # placed once loaded (size known)
        yaw_rad=0.0,
        description=f"URDF {path} joint {joint}",
        extra={"source_urdf": str(path), "partnet": is_partnet},
    )


def object_spec(
    object_name: str | None, urdf: str | os.PathLike[str] | None = None, joint: str | None = None
) -> ObjectSpec:
    """Resolve a built-in object name or a URDF + joint into an :class:`ObjectSpec`."""
    if urdf is not None:
        if not joint:
            raise SimulationError(
                "Loading a URDF needs the joint to model: pass --joint NAME with --urdf PATH"
            )
        return urdf_object(urdf, joint, name=object_name)
    if joint is not None:
        raise SimulationError("--joint needs --urdf PATH (built-in objects know their joints)")
    if not object_name:
        raise SimulationError(f"Expected an object name, one of {sorted(BUILTIN_OBJECTS)}")
    return builtin_object(object_name)
