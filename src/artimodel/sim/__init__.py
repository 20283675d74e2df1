"""PyBullet simulator: articulated objects, a Kinect v1, kinesthetic teaching with a KUKA iiwa,
execution of a force policy, and the ground truth of it all. Importing this package does not import
pybullet; the functions below do (``pip install 'artimodel[sim]'``).

API (others call these)
-----------------------
``simulate_recording(object_name, out, frames=30, demos=3, seed=0, noise="kinect"|"none",
initial_state=None, urdf=None, joint=None, progress=None, demo_duration_s=7.0, rest_frames=1,
camera="framed") -> Path``
    Writes a recording (artimodel.io.RecordingWriter): depth frames at 30 Hz during the opening of
    demo 0 (arm in view), robot joint positions and label masks per frame (0 background, 1 robot,
    10 object base, 11 + k link moved by joint k), demos at 1 kHz (t, grasp point, force ON the
    object from the wrist F/T sensor, world frame, with sensor noise), ground truth (joints in the
    world frame at the all-zero configuration, opening positive, reference_point = grasp point at
    state 0; frame_states; per-demo state and required force from the object's model) and extra =
    {object, handle_link, links: {static: [...], joint_0: [...]}, link_labels, joint_params, ...}.
    Same seed -> same bytes. Object names: ``BUILTIN_OBJECTS`` (car_door, cabinet_door,
    dishwasher, drawer, tap, phone_arm); or ``urdf=PATH, joint=NAME`` for any URDF.
    Each demo is a minimum-jerk joint-state trajectory from the initial state to 80-97 % of the
    range and back, no stop between (speed, amplitude and the hand's slide along the handle vary).
    phone_arm's demos are phased: joint 1 opens, then joint 2, then both close together; its
    frames (taken while demo 0 opens) therefore move joint 1 first, then joint 2.
``render_frame(object_name, states, seed=0, noise="kinect", robot_q=None, urdf=None, joint=None,
grasp=True, camera="framed") -> (depth_m (480, 640), Intrinsics, T_cam2world (4, 4),
mask (480, 640), robot_q (7,))``
    One frame at given joint state(s), the arm holding the handle (``grasp=False``: parked out of
    view); same camera as the recording.
``execute(object_name, initial_state, controller, duration_s, stop=None, seed=0, urdf=None,
joint=None) -> ExecutionTrace``
    controller(t, state (n_joints,), velocity (n_joints,), handle_position (3,)) -> force (3,) on
    the handle, world frame, applied through the arm as tau = g + (arm dynamics) + J^T f.
``object_joints(object_name, urdf=None, joint=None) -> list[Joint]``: ground-truth joints without
    simulating a recording (same world frame as the recording's ground_truth.json).
``apply_kinect_noise(depth_m, intrinsics, rng)``, ``kinect_sigma_z(z)``: the camera noise model.
"""

from __future__ import annotations

from .camera import KinectCamera, apply_kinect_noise, kinect_sigma_z, look_at
from .execution import ExecutionTrace, execute
from .objects import BUILTIN_OBJECTS, ObjectSpec, builtin_object, object_spec, urdf_object
from .recorder import (
    DEFAULT_DEMOS,
    DEFAULT_FRAMES,
    make_world,
    object_joints,
    render_frame,
    simulate_recording,
)

__all__ = [
    "BUILTIN_OBJECTS",
    "DEFAULT_DEMOS",
    "DEFAULT_FRAMES",
    "ExecutionTrace",
    "KinectCamera",
    "ObjectSpec",
    "apply_kinect_noise",
    "builtin_object",
    "execute",
    "kinect_sigma_z",
    "look_at",
    "make_world",
    "object_joints",
    "object_spec",
    "render_frame",
    "simulate_recording",
    "urdf_object",
]
