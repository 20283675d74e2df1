"""The simulated world: floor, wall, a KUKA iiwa at the origin and one articulated object (PyBullet,
DIRECT mode, 1 kHz).

Facts this module relies on (PyBullet 3.2.7): every joint has a default velocity motor that brakes
it (disabled here); URDF ``<friction>`` is ignored, so Coulomb friction is a velocity motor at
target 0 whose maximum force is the friction; URDF ``<damping>`` is applied; links get a default
linear/angular damping of 0.04 (set to 0); constraint pivots and Jacobian points are given in a
link's centre-of-mass frame; ``calculateJacobian`` answers in the base frame. Contacts are switched
off for the robot and the object (the arm passes through nothing; the object's only interaction
is through the grasp), so the dynamics are those of the articulated bodies alone.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import SimulationError
from ..types import Joint, JointType
from ._pybullet import _stdout_to_stderr, data_path, new_client
from .objects import ObjectSpec

__all__ = ["World", "ROBOT_URDF", "LABEL_BACKGROUND", "LABEL_ROBOT", "LABEL_BASE", "GRAVITY"]

ROBOT_URDF = "kuka_iiwa/model.urdf"
LABEL_BACKGROUND, LABEL_ROBOT, LABEL_BASE = 0, 1, 10
GRAVITY = np.array([0.0, 0.0, -9.81])
#: The grasp point of the (virtual) gripper, in link 7's URDF frame [m].
EE_OFFSET = np.array([0.0, 0.0, 0.06])
EE_LINK = 6
N_ARM = 7
#: A comfortable arm posture used as IK rest pose and null-space target.
ARM_REST = np.array([0.0, 0.5, 0.0, -1.4, 0.0, 1.0, 0.0])


def _quat_yaw(pb, rpy) -> tuple[float, float, float, float]:
    return tuple(pb.getQuaternionFromEuler(rpy))


@dataclass
class _JointInfo:
    index: int
    name: str
    type: JointType
    parent_link: int
    child_link: int
    axis_local: NDArray[np.float64]
    lower: float
    upper: float


class World:
    """PyBullet world with the robot and one object.

    Parameters
    ----------
    spec : ObjectSpec
    dt : float
        Time step [s] (1 kHz by default).

    Attributes
    ----------
    pb : BulletClient
    robot, obj : int
        Body ids.
    joints : list of _JointInfo
        The modelled joints of the object, in the order of ``spec.joints``.
    signs : ndarray, shape (n_joints,)
        +1 or -1: model joint state = sign * PyBullet joint position (opening is positive).
    """

    def __init__(self, spec: ObjectSpec, dt: float = 1e-3) -> None:
        self.spec = spec
        self.dt = float(dt)
        pb = self.pb = new_client()
        pb.setAdditionalSearchPath(data_path())
        pb.setTimeStep(self.dt)
        pb.setGravity(*GRAVITY)
        pb.setPhysicsEngineParameter(numSolverIterations=50, deterministicOverlappingPairs=1)
        self.robot = pb.loadURDF(ROBOT_URDF, [0, 0, 0], [0, 0, 0, 1], useFixedBase=True)
        self._load_object()
        self._setup_dynamics()
        with _stdout_to_stderr():  # Bullet's inverse dynamics warns once about float32 axes
            self.object_inverse_dynamics(
                np.zeros(self.n_joints), np.zeros(self.n_joints), np.zeros(self.n_joints)
            )
        self.floor = self._visual_box([3.0, 3.0, 0.01], [0.5, 0.0, -0.01], [0.5, 0.45, 0.4, 1])
        self._add_wall()
        self.constraint: int | None = None
        self.grasp_local: NDArray[np.float64] | None = None  # in the handle link's COM frame
        self._closed = False

    # ------------------------------------------------------------------ setup
    def _visual_box(self, half, pos, rgba, quat=(0, 0, 0, 1)) -> int:
        pb = self.pb
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba)
        return pb.createMultiBody(
            baseMass=0, baseVisualShapeIndex=vis, basePosition=pos, baseOrientation=quat
        )

    def _load_object(self) -> None:
        pb, spec = self.pb, self.spec
        flags = pb.URDF_USE_INERTIA_FROM_FILE if not spec.extra.get("partnet") else 0
        urdf = str(spec.urdf_path)
        auto_place = not np.all(np.isfinite(spec.position))
        scale = spec.scale
        # PyBullet prints the link names of inertia-less URDFs (PartNet) on stdout
        try:
            with _stdout_to_stderr():
                if auto_place and spec.extra.get("partnet"):
                    probe = pb.loadURDF(urdf, [0, 0, 0], useFixedBase=True, flags=flags)
                    lo, hi = self._body_aabb(probe)
                    pb.removeBody(probe)
                    scale = 0.8 / float(np.max(hi - lo))
                    spec.scale = scale
                self.obj = pb.loadURDF(
                    urdf,
                    [0, 0, 0],
                    [0, 0, 0, 1],
                    useFixedBase=True,
                    flags=flags,
                    globalScaling=scale,
                )
        except pb.error as exc:
            raise SimulationError(
                f"PyBullet cannot load {urdf}: {exc}; check that the URDF and its meshes exist"
            ) from exc
        self.link_index = {pb.getBodyInfo(self.obj)[0].decode(): -1}
        self.joint_index = {}
        self._all_joints = []
        for j in range(pb.getNumJoints(self.obj)):
            info = pb.getJointInfo(self.obj, j)
            self.link_index[info[12].decode()] = j
            self.joint_index[info[1].decode()] = j
            self._all_joints.append(info)
        self.joints = []
        for jp in spec.joints:
            if jp.name not in self.joint_index:
                raise SimulationError(
                    f"Object {spec.name!r} has no joint {jp.name!r}; its joints are "
                    f"{sorted(self.joint_index)}"
                )
            info = self._all_joints[self.joint_index[jp.name]]
            jtype = {
                pb.JOINT_REVOLUTE: JointType.REVOLUTE,
                pb.JOINT_PRISMATIC: JointType.PRISMATIC,
            }.get(info[2])
            if jtype is None:
                raise SimulationError(
                    f"Joint {jp.name!r} of {spec.name!r} is not revolute or prismatic"
                )
            axis = np.asarray(info[13], dtype=float)
            axis = axis / np.linalg.norm(axis)
            self.joints.append(
                _JointInfo(
                    info[0], jp.name, jtype, info[16], info[0], axis, float(info[8]), float(info[9])
                )
            )
        self.signs = np.array([jp.sign for jp in spec.joints], dtype=float)
        if spec.handle_link not in self.link_index:
            raise SimulationError(f"Object {spec.name!r} has no link {spec.handle_link!r}")
        self.handle_link = self.link_index[spec.handle_link]
        # movable joints: modelled ones and the rest (locked)
        self.dof_joints = [i[0] for i in self._all_joints if i[2] != pb.JOINT_FIXED]
        self._cols = np.array([self.dof_joints.index(ji.index) for ji in self.joints], dtype=int)
        if auto_place:
            self._auto_place()
        else:
            quat = pb.getQuaternionFromEuler([spec.base_rpy[0], spec.base_rpy[1], spec.yaw_rad])
            self._set_base_frame(spec.position, quat)

    def _set_base_frame(self, pos, quat) -> None:
        """Put the base's URDF frame (not its centre of mass) at ``pos``, ``quat``."""
        pb = self.pb
        dyn = pb.getDynamicsInfo(self.obj, -1)
        p, q = pb.multiplyTransforms(list(map(float, pos)), quat, dyn[3], dyn[4])
        pb.resetBasePositionAndOrientation(self.obj, p, q)

    def _body_aabb(self, body: int) -> tuple[NDArray, NDArray]:
        pb = self.pb
        boxes = [pb.getAABB(body, -1)] + [pb.getAABB(body, j) for j in range(pb.getNumJoints(body))]
        lo = np.min([b[0] for b in boxes], axis=0)
        hi = np.max([b[1] for b in boxes], axis=0)
        return np.asarray(lo), np.asarray(hi)

    def _link_points(self, link: int) -> NDArray:
        """27 points of a link's world AABB (corners, edge and face centres, centre)."""
        lo, hi = (np.asarray(v) for v in self.pb.getAABB(self.obj, link))
        g = (
            np.array(np.meshgrid([0, 0.5, 1], [0, 0.5, 1], [0, 0.5, 1], indexing="ij"))
            .reshape(3, -1)
            .T
        )
        return lo + g * (hi - lo)

    def _auto_place(self) -> None:
        """Place a loaded URDF: choose the handle point, turn the object so that the handle moves
        towards the robot when it opens, and put the handle about 0.7 m in front of the robot."""
        pb, spec = self.pb, self.spec
        j = self.joints[0]
        pts = self._link_points(self.handle_link)
        centre = pts[13]
        axis_w, origin_w = self._joint_axis_world(0)
        if j.type is JointType.REVOLUTE:
            rel = pts - origin_w
            dist = np.linalg.norm(rel - np.outer(rel @ axis_w, axis_w), axis=1)
            h = pts[int(np.argmax(dist))].copy()
            h = h + ((centre - h) @ axis_w) * axis_w  # mid-height along the axis
            move = self.signs[0] * np.cross(axis_w, h - origin_w)
        else:
            lead = (pts - centre) @ (self.signs[0] * axis_w)
            h = pts[int(np.argmax(lead))]
            move = self.signs[0] * axis_w
        ls = pb.getLinkState(self.obj, self.handle_link, computeForwardKinematics=1)
        R = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        spec.handle_point = R.T @ (h - np.asarray(ls[4]))
        spec.handle_dir = (
            R.T @ axis_w if j.type is JointType.REVOLUTE else R.T @ np.array([0, 0, 1.0])
        )
        # yaw so that the opening motion points to -x (towards the robot at the origin)
        mv = move[:2]
        yaw = math.pi - math.atan2(mv[1], mv[0]) if np.linalg.norm(mv) > 1e-9 else 0.0
        c, s = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        target = np.array([0.68, 0.0, 0.55])
        if j.type is JointType.REVOLUTE:  # keep the hinge's swing within reach: shift sideways
            o2 = Rz @ origin_w
            h2 = Rz @ h
            r = np.linalg.norm((h2 - o2)[:2])
            target[1] = float(np.clip(-(o2 - h2)[1] * 0.0, -0.3, 0.3)) if r > 0 else 0.0
        lo, hi = self._body_aabb(self.obj)
        pos = target - Rz @ h
        low_z = min((Rz @ corner)[2] for corner in _corners(lo, hi)) + pos[2]
        if low_z < 0.02:
            pos[2] += 0.02 - low_z
        spec.position = pos
        spec.yaw_rad = yaw
        self._set_base_frame(pos, pb.getQuaternionFromEuler([0, 0, yaw]))

    def _setup_dynamics(self) -> None:
        pb = self.pb
        for body in (self.robot, self.obj):
            for link in range(-1, pb.getNumJoints(body)):
                pb.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0)
                pb.setCollisionFilterGroupMask(body, link, 0, 0)
        for j in range(N_ARM):
            pb.setJointMotorControl2(self.robot, j, pb.VELOCITY_CONTROL, force=0.0)
            # the iiwa URDF has joint damping 0.5: the robot's controller compensates its own
            # joint losses, as the real robot's does, so the arm model is the rigid-body one
            pb.changeDynamics(self.robot, j, jointDamping=0.0)
        modelled = {j.index for j in self.joints}
        if self.spec.extra.get("partnet"):
            # PartNet-Mobility has no inertial data: give the moving links a plausible mass
            for j in self.dof_joints:
                pb.changeDynamics(self.obj, j, mass=1.5)
        for j in self.dof_joints:
            if j in modelled:
                continue
            # joints the recording does not model are held still
            pb.setJointMotorControl2(
                self.obj, j, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=1e5
            )
        for jp, ji in zip(self.spec.joints, self.joints, strict=False):
            pb.setJointMotorControl2(
                self.obj,
                ji.index,
                pb.VELOCITY_CONTROL,
                targetVelocity=0.0,
                force=float(jp.friction),
            )
        pb.enableJointForceTorqueSensor(self.robot, EE_LINK, True)
        self.ee_mass = float(pb.getDynamicsInfo(self.robot, EE_LINK)[0])

    def _add_wall(self) -> None:
        """A wall behind the object (seen from the robot), as a second background plane."""
        lo, hi = self._swept_aabb()
        c = 0.5 * (lo + hi)
        d = c[:2] / max(np.linalg.norm(c[:2]), 1e-9)
        # distance of the farthest swept point along d, plus a gap
        far = max(float(np.array(p[:2]) @ d) for p in _corners(lo, hi)) + 0.35
        centre = np.array([d[0] * far, d[1] * far, 1.25])
        yaw = math.atan2(d[1], d[0])
        self.wall = self._visual_box(
            [0.01, 2.5, 1.25],
            centre.tolist(),
            [0.8, 0.78, 0.7, 1],
            self.pb.getQuaternionFromEuler([0, 0, yaw]),
        )

    def swept_points(self) -> NDArray:
        """Corners of every object link's world AABB over a few configurations spanning the joint
        ranges (joint by joint for a chain), shape (n_points, 3)."""
        saved = self.object_state()[0]
        lo_s, hi_s = self.state_limits()
        lo_s = np.maximum(lo_s, 0.0) if np.all(hi_s > 0) else lo_s
        n = len(self.joints)
        grid = np.linspace(0, 1, 5)
        combos = [np.full(n, g) for g in grid]
        if n > 1:
            combos += [np.r_[1.0, g * np.ones(n - 1)] for g in grid]
            combos += [np.r_[g, np.zeros(n - 1)] for g in grid]
        pts = []
        for frac in combos:
            self.set_object_state(lo_s + frac * (hi_s - lo_s))
            for link in range(-1, self.pb.getNumJoints(self.obj)):
                lo, hi = self.pb.getAABB(self.obj, link)
                pts.extend(_corners(lo, hi))
        self.set_object_state(saved)
        return np.array(pts)

    def _swept_aabb(self) -> tuple[NDArray, NDArray]:
        """World AABB of the object over its joint ranges."""
        pts = self.swept_points()
        return pts.min(axis=0), pts.max(axis=0)

    # ------------------------------------------------------------------ object state
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    def state_limits(self) -> tuple[NDArray, NDArray]:
        """Model joint limits (opening positive), shape (n_joints,) each."""
        a = np.array([j.lower for j in self.joints]) * self.signs
        b = np.array([j.upper for j in self.joints]) * self.signs
        return np.minimum(a, b), np.maximum(a, b)

    def object_state(self) -> tuple[NDArray, NDArray]:
        """Model joint states and velocities, shape (n_joints,) each."""
        st = self.pb.getJointStates(self.obj, [j.index for j in self.joints])
        q = np.array([s[0] for s in st]) * self.signs
        qd = np.array([s[1] for s in st]) * self.signs
        return q, qd

    def set_object_state(self, states: ArrayLike, velocities: ArrayLike | None = None) -> None:
        s = np.asarray(states, dtype=float).reshape(-1) * self.signs
        v = (
            np.zeros_like(s)
            if velocities is None
            else np.asarray(velocities, float).reshape(-1) * self.signs
        )
        for ji, q, qd in zip(self.joints, s, v, strict=False):
            self.pb.resetJointState(self.obj, ji.index, float(q), float(qd))

    def _joint_axis_world(self, k: int) -> tuple[NDArray, NDArray]:
        """Current world axis (PyBullet sign) and origin of modelled joint k."""
        # PyBullet reports the joint axis in the child link's centre-of-mass (inertial) frame
        ls = self.pb.getLinkState(self.obj, self.joints[k].child_link, computeForwardKinematics=1)
        Rc = np.array(self.pb.getMatrixFromQuaternion(ls[1])).reshape(3, 3)
        return Rc @ self.joints[k].axis_local, np.asarray(ls[4], dtype=float)

    def _link_com_frame(self, body: int, link: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """(com position, com rotation, URDF frame position, URDF frame rotation) in the world."""
        pb = self.pb
        if link == -1:
            pos, orn = pb.getBasePositionAndOrientation(body)
            R = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
            dyn = pb.getDynamicsInfo(body, -1)
            loc, lorn = np.asarray(dyn[3]), dyn[4]
            Rl = np.array(pb.getMatrixFromQuaternion(lorn)).reshape(3, 3)
            # base position is the COM; URDF frame = com * inverse(local inertial frame)
            Rf = R @ Rl.T
            return np.asarray(pos), R, np.asarray(pos) - Rf @ loc, Rf
        ls = pb.getLinkState(body, link, computeForwardKinematics=1)
        Rc = np.array(pb.getMatrixFromQuaternion(ls[1])).reshape(3, 3)
        Rf = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        return np.asarray(ls[0]), Rc, np.asarray(ls[4]), Rf

    def handle_world(self, offset_m: float = 0.0) -> NDArray:
        """World position of the handle grasp point slid by ``offset_m`` along the handle, (3,)."""
        _, _, p, R = self._link_com_frame(self.obj, self.handle_link)
        return p + R @ (self.spec.handle_point + offset_m * self.spec.handle_dir)

    def handle_com_local(self, offset_m: float = 0.0) -> NDArray:
        """The grasp point in the handle link's COM frame (for pivots and Jacobians), (3,)."""
        c, Rc, p, R = self._link_com_frame(self.obj, self.handle_link)
        w = p + R @ (self.spec.handle_point + offset_m * self.spec.handle_dir)
        return Rc.T @ (w - c)

    def ground_truth_joints(self) -> list[Joint]:
        """The modelled joints in the world frame at the current configuration's zero (call with
        all states at 0): axis oriented so opening is positive, origin on the axis, limits, parent
        index, and reference_point = the nominal grasp point at state 0."""
        saved = self.object_state()[0]
        self.set_object_state(np.zeros(self.n_joints))
        ref = self.handle_world()
        lo, hi = self.state_limits()
        out = []
        for k, ji in enumerate(self.joints):
            axis_pb, origin = self._joint_axis_world(k)
            axis = axis_pb * self.signs[k]
            parent = -1
            anc = self._ancestors(ji.index)
            for m in range(k):
                if self.joints[m].index in anc:
                    parent = m
            out.append(
                Joint(
                    type=ji.type,
                    axis=axis,
                    origin=origin if ji.type is JointType.REVOLUTE else ref,
                    lower=float(lo[k]),
                    upper=float(hi[k]),
                    name=ji.name,
                    parent=parent,
                    reference_point=ref,
                )
            )
        self.set_object_state(saved)
        return out

    def _ancestors(self, joint_index: int) -> set[int]:
        """Joint indices above ``joint_index`` in the object's tree (exclusive)."""
        out = set()
        link = self._all_joints[joint_index][16]
        while link != -1:
            out.add(link)
            link = self._all_joints[link][16]
        return out

    def link_labels(self) -> dict[int, int]:
        """Mask label of every object link: 10 for the base and links no modelled joint moves,
        11 + k for links moved by modelled joint k (the deepest one for a chain)."""
        labels = {-1: LABEL_BASE}
        mod = {ji.index: k for k, ji in enumerate(self.joints)}
        for j in range(self.pb.getNumJoints(self.obj)):
            chain = [j, *sorted(self._ancestors(j), reverse=True)]  # j, its parent, ...
            lab = LABEL_BASE
            link = j
            while link != -1:
                if link in mod:
                    lab = 11 + mod[link]
                    break
                link = self._all_joints[link][16]
            del chain
            labels[j] = lab
        return labels

    def object_link_names(self) -> dict[str, list[str]]:
        """Names of the static links and of the links moved by each modelled joint."""
        names = {v: k for k, v in self.link_index.items()}
        labels = self.link_labels()
        out: dict[str, list[str]] = {"static": []}
        for link, lab in sorted(labels.items()):
            key = "static" if lab == LABEL_BASE else f"joint_{lab - 11}"
            out.setdefault(key, []).append(names[link])
        return out

    # ------------------------------------------------------------------ robot
    def arm_state(self) -> tuple[NDArray, NDArray]:
        st = self.pb.getJointStates(self.robot, list(range(N_ARM)))
        return np.array([s[0] for s in st]), np.array([s[1] for s in st])

    def set_arm(self, q: ArrayLike, qd: ArrayLike | None = None) -> None:
        q = np.asarray(q, dtype=float)
        qd = np.zeros(N_ARM) if qd is None else np.asarray(qd, dtype=float)
        for j in range(N_ARM):
            self.pb.resetJointState(self.robot, j, float(q[j]), float(qd[j]))

    def ee_com_local(self) -> NDArray:
        c, Rc, p, R = self._link_com_frame(self.robot, EE_LINK)
        return Rc.T @ (p + R @ EE_OFFSET - c)

    def ee_world(self) -> NDArray:
        _, _, p, R = self._link_com_frame(self.robot, EE_LINK)
        return p + R @ EE_OFFSET

    def solve_ik(
        self, target: ArrayLike, q_start: ArrayLike | None = None, iters: int = 4
    ) -> NDArray:
        """Arm joint positions putting the grasp point at ``target`` (3,) [m]."""
        pb = self.pb
        q_prev, _ = self.arm_state()
        q = ARM_REST.copy() if q_start is None else np.asarray(q_start, float).copy()
        lower = [-2.96, -2.09, -2.96, -2.09, -2.96, -2.09, -3.05]
        upper = [2.96, 2.09, 2.96, 2.09, 2.96, 2.09, 3.05]
        for _ in range(iters):
            self.set_arm(q)
            sol = pb.calculateInverseKinematics(
                self.robot,
                EE_LINK,
                list(map(float, target)),
                lowerLimits=lower,
                upperLimits=upper,
                jointRanges=[u - lo for u, lo in zip(upper, lower, strict=False)],
                restPoses=ARM_REST.tolist(),
                maxNumIterations=200,
                residualThreshold=1e-5,
            )
            q = np.asarray(sol[:N_ARM])
            # calculateInverseKinematics targets the link frame: correct for the grasp offset
            self.set_arm(q)
            err = np.asarray(target) - self.ee_world()
            if np.linalg.norm(err) < 1e-4:
                break
            target_link = np.asarray(target) + (np.asarray(target) - self.ee_world()) * 0.0
            target = np.asarray(target)
            _, _, p, _R = self._link_com_frame(self.robot, EE_LINK)
            target_link = p + err
            sol = pb.calculateInverseKinematics(
                self.robot,
                EE_LINK,
                target_link.tolist(),
                lowerLimits=lower,
                upperLimits=upper,
                jointRanges=[u - lo for u, lo in zip(upper, lower, strict=False)],
                restPoses=ARM_REST.tolist(),
                maxNumIterations=200,
                residualThreshold=1e-5,
            )
            q = np.asarray(sol[:N_ARM])
        self.set_arm(q_prev)
        return q

    def ik_to_handle(self, offset_m: float = 0.0, q_start=None) -> NDArray:
        """Arm joint positions with the gripper on the handle (Newton steps on the exact point)."""
        target = self.handle_world(offset_m)
        q = self.solve_ik(target, q_start)
        # refine with damped least squares on the exact grasp point
        for _ in range(50):
            self.set_arm(q)
            err = target - self.ee_world()
            if np.linalg.norm(err) < 1e-6:
                break
            J = self.arm_jacobian(q)
            dq = J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), err)
            q = q + dq
        return q

    def arm_jacobian(self, q: ArrayLike) -> NDArray:
        """Linear Jacobian of the grasp point, world frame (base at the origin), shape (3, 7)."""
        zeros = [0.0] * N_ARM
        # calculateJacobian takes the point in the link's URDF frame (checked against finite
        # differences), not in its centre-of-mass frame
        lin, _ = self.pb.calculateJacobian(
            self.robot, EE_LINK, EE_OFFSET.tolist(), list(map(float, q)), zeros, zeros
        )
        return np.asarray(lin)

    def object_jacobian(self, q_model: ArrayLike, point_link: ArrayLike) -> NDArray:
        """Jacobian of a point on the handle link (in the link's URDF frame) w.r.t. the model joint
        states at configuration ``q_model``, world frame, shape (3, n_joints)."""
        pb = self.pb
        qfull = self._full_q(q_model)
        zeros = [0.0] * len(qfull)
        lin, _ = pb.calculateJacobian(
            self.obj, self.handle_link, list(map(float, point_link)), qfull, zeros, zeros
        )
        lin = np.asarray(lin)
        Rb = getattr(self, "_Rb", None)
        if Rb is None:  # the base is fixed once placed
            _, orn = pb.getBasePositionAndOrientation(self.obj)
            Rb = self._Rb = np.array(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
        return (Rb @ lin[:, self._cols]) * self.signs

    def _full_q(self, q_model: ArrayLike) -> list[float]:
        """Positions of every movable object joint (unmodelled ones at 0), PyBullet sign."""
        q = np.asarray(q_model, dtype=float).reshape(-1) * self.signs
        full = np.zeros(len(self.dof_joints))
        full[self._cols] = q
        return full.tolist()

    def object_inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> NDArray:
        """Rigid-body generalised forces (inertia, Coriolis, gravity) of the object's model joints,
        from the URDF model (Featherstone inverse dynamics), model sign, shape (n_joints,)."""

        def full(x):
            return self._full_q(x)

        tau = self.pb.calculateInverseDynamics(self.obj, full(q), full(qd), full(qdd))
        tau = np.asarray(tau)
        return tau[self._cols] * self.signs

    # ------------------------------------------------------------------ grasp, forces, stepping
    def grasp(self, offset_m: float = 0.0) -> int:
        """Attach the gripper to the handle with a point-to-point constraint (arm must be there)."""
        pb = self.pb
        if self.constraint is not None:
            pb.removeConstraint(self.constraint)
        self.grasp_offset = float(offset_m)
        self.grasp_local = self.handle_com_local(offset_m)
        self.grasp_link = self.spec.handle_point + offset_m * self.spec.handle_dir
        self.constraint = pb.createConstraint(
            self.robot,
            EE_LINK,
            self.obj,
            self.handle_link,
            pb.JOINT_POINT2POINT,
            [0, 0, 0],
            self.ee_com_local().tolist(),
            self.grasp_local.tolist(),
        )
        pb.changeConstraint(self.constraint, maxForce=1e4)
        self._ee_v_prev = None
        return self.constraint

    def slide_grasp(self, offset_m: float) -> None:
        """Move the grasp point along the handle (the hand slides)."""
        self.grasp_offset = float(offset_m)
        self.grasp_local = self.handle_com_local(offset_m)
        self.grasp_link = self.spec.handle_point + offset_m * self.spec.handle_dir
        self.pb.changeConstraint(
            self.constraint, jointChildPivot=self.grasp_local.tolist(), maxForce=1e4
        )

    def constraint_force(self) -> NDArray:
        """Force of the grasp constraint on the object (world frame) [N], shape (3,)."""
        return np.asarray(self.pb.getConstraintState(self.constraint), dtype=float)[:3]

    def wrist_force(self) -> NDArray:
        """Force on the object from the wrist F/T sensor [N], world frame, shape (3,).

        The reaction of joint 7 (force of link 6 on link 7, in link 7's frame) rotated to the
        world, with the gripper link's load compensated as a real sensor's tool compensation does:
        its weight and its inertial force ``m a`` (``a`` from the link's centre-of-mass velocity
        over the last step; call once per step for that estimate to hold)."""
        pb = self.pb
        reaction = np.asarray(pb.getJointState(self.robot, EE_LINK)[2][:3], dtype=float)
        ls = pb.getLinkState(self.robot, EE_LINK, computeLinkVelocity=1, computeForwardKinematics=1)
        R = np.array(pb.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        v = np.asarray(ls[6], dtype=float)
        prev = getattr(self, "_ee_v_prev", None)
        a = np.zeros(3) if prev is None else (v - prev) / self.dt
        self._ee_v_prev = v
        return R @ reaction + self.ee_mass * (GRAVITY - a)

    def apply_mechanism_forces(self, q: NDArray) -> NDArray:
        """Apply the position-dependent forces of the object's mechanisms (detents, springs) for
        this step; returns them (model sign), shape (n_joints,)."""
        pb = self.pb
        taus = np.zeros(self.n_joints)
        for k, (jp, ji) in enumerate(zip(self.spec.joints, self.joints, strict=False)):
            if jp.extra_torque is None:
                continue
            tau = jp.extra_torque(float(q[k]))
            taus[k] = tau
            axis_pb, _ = self._joint_axis_world(k)
            vec = (tau * self.signs[k]) * axis_pb
            if ji.type is JointType.REVOLUTE:
                pb.applyExternalTorque(self.obj, ji.child_link, vec.tolist(), pb.WORLD_FRAME)
                if ji.parent_link != -1:
                    pb.applyExternalTorque(
                        self.obj, ji.parent_link, (-vec).tolist(), pb.WORLD_FRAME
                    )
            else:
                c = self._link_com_frame(self.obj, ji.child_link)[0]
                pb.applyExternalForce(
                    self.obj, ji.child_link, vec.tolist(), c.tolist(), pb.WORLD_FRAME
                )
                if ji.parent_link != -1:
                    pb.applyExternalForce(
                        self.obj, ji.parent_link, (-vec).tolist(), c.tolist(), pb.WORLD_FRAME
                    )
        return taus

    def mechanism_forces(self, q: NDArray) -> NDArray:
        """The same forces without applying them, shape (n_joints,)."""
        return np.array(
            [
                0.0 if jp.extra_torque is None else jp.extra_torque(float(qk))
                for jp, qk in zip(self.spec.joints, q, strict=False)
            ]
        )

    def close(self) -> None:
        if not self._closed:
            with contextlib.suppress(Exception):  # already gone
                self.pb.disconnect()
            self._closed = True

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover
        with contextlib.suppress(Exception):
            self.close()


def _corners(lo, hi) -> list[NDArray]:
    lo, hi = np.asarray(lo), np.asarray(hi)
    return [
        np.array([x, y, z]) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])
    ]
