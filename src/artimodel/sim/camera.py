"""Kinect v1 depth camera: pinhole intrinsics, PyBullet rendering (ER_TINY_RENDERER) and the
published noise model.

Noise model (Nguyen, Izadi and Lovell 2012; Khoshelham and Elberink 2012), applied in this order:

1. lateral noise: each pixel reads the depth of a point displaced by N(0, 0.8 px) in u and v
   (nearest pixel), which blurs depth edges as a Kinect does;
2. axial noise: z + N(0, sigma_g(z)), where sigma_g is chosen so that the total sigma including
   the disparity quantisation of step 3 equals sigma_z(z) = 1.2 mm + 1.9 mm (z - 0.4 m)^2 / m^2;
3. disparity quantisation: Kinect measures disparity in 1/8 px steps, i.e. depth in steps of
   ``KINECT_DEPTH_STEP * z^2`` (2.85e-3 * z^2 m); ``z_q = c / round(c / z)`` with ``c = 1/2.85e-3``;
4. missing returns: no return beyond the range [0.5 m, 4.5 m], at grazing angles (the angle
   between the view ray and the surface normal beyond 70 deg loses returns with rising
   probability, all beyond 82 deg) and at depth edges (pixels next to a depth jump of more than
   4 % of the depth lose their return with probability 0.6: the infrared shadow and the
   edge blur of the real sensor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..types import Intrinsics

__all__ = [
    "KinectCamera",
    "kinect_sigma_z",
    "apply_kinect_noise",
    "look_at",
    "KINECT_DEPTH_STEP",
    "KINECT_MIN_RANGE",
    "KINECT_MAX_RANGE",
    "LATERAL_SIGMA_PX",
]

WIDTH, HEIGHT = 640, 480
FOV_V_DEG = 45.0
KINECT_MIN_RANGE, KINECT_MAX_RANGE = 0.5, 4.5
KINECT_DEPTH_STEP = 2.85e-3  # [1/m]: depth step = KINECT_DEPTH_STEP * z^2
LATERAL_SIGMA_PX = 0.8
NEAR, FAR = 0.3, 8.0


def kinect_sigma_z(z: NDArray | float) -> NDArray | float:
    """Axial noise sigma [m] of Kinect v1 at depth ``z`` [m] (Nguyen et al. 2012)."""
    return 1.2e-3 + 1.9e-3 * (np.asarray(z) - 0.4) ** 2


def look_at(eye: NDArray, target: NDArray, up=(0.0, 0.0, 1.0)) -> NDArray[np.float64]:
    """Camera-to-world transform of an optical frame (x right, y down, z forward), shape (4, 4)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def apply_kinect_noise(
    depth_m: NDArray, intrinsics: Intrinsics, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Kinect v1 noise on a noise-free depth image (see the module docstring).

    Parameters
    ----------
    depth_m : ndarray, shape (height, width)
        Noise-free depth [m], 0 = nothing.
    intrinsics : Intrinsics
    rng : numpy Generator

    Returns
    -------
    noisy : ndarray, shape (height, width)
        Depth [m], 0 = no return.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    h, w = d.shape
    valid = d > 0
    # 4. missing returns at grazing angles and depth edges (decided on the clean image)
    drop = _grazing_drop(d, intrinsics, rng) | _edge_drop(d, rng)
    # 1. lateral noise: read a displaced pixel
    rows, cols = np.mgrid[0:h, 0:w]
    rr = np.clip(np.rint(rows + rng.normal(0, LATERAL_SIGMA_PX, (h, w))), 0, h - 1).astype(np.int64)
    cc = np.clip(np.rint(cols + rng.normal(0, LATERAL_SIGMA_PX, (h, w))), 0, w - 1).astype(np.int64)
    z = d[rr, cc]
    valid = z > 0
    drop |= ~valid | (drop[rr, cc])
    # 2. axial noise, leaving room for the quantisation variance (step^2 / 12)
    step = KINECT_DEPTH_STEP * z**2
    var = np.maximum(kinect_sigma_z(z) ** 2 - step**2 / 12.0, 0.0)
    z = z + rng.normal(0.0, 1.0, (h, w)) * np.sqrt(var)
    # 3. disparity quantisation
    c = 1.0 / KINECT_DEPTH_STEP
    with np.errstate(divide="ignore", invalid="ignore"):
        zq = np.where(z > 0, c / np.maximum(np.rint(c / np.where(z > 0, z, 1.0)), 1.0), 0.0)
    zq[drop] = 0.0
    zq[(zq < KINECT_MIN_RANGE) | (zq > KINECT_MAX_RANGE)] = 0.0
    return zq


def _normals_cos(d: NDArray, intr: Intrinsics) -> NDArray:
    """|cos| of the angle between view ray and surface normal per pixel (1 where unknown)."""
    h, w = d.shape
    d = d.astype(np.float32)
    xn = ((np.arange(w, dtype=np.float32) - intr.cx) / intr.fx)[None, :]
    yn = ((np.arange(h, dtype=np.float32) - intr.cy) / intr.fy)[:, None]
    X, Y = xn * d, yn * d
    # central differences along u (columns) and v (rows)
    ax = np.zeros((3, h, w), np.float32)
    bx = np.zeros((3, h, w), np.float32)
    for k, P in enumerate((X, Y, d)):
        ax[k, :, 1:-1] = P[:, 2:] - P[:, :-2]
        bx[k, 1:-1] = P[2:] - P[:-2]
    n0 = ax[1] * bx[2] - ax[2] * bx[1]
    n1 = ax[2] * bx[0] - ax[0] * bx[2]
    n2 = ax[0] * bx[1] - ax[1] * bx[0]
    nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    rn = np.sqrt(xn * xn + yn * yn + 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.abs(n0 * xn + n1 * yn + n2) / (nn * rn)
    cos[~np.isfinite(cos) | (nn == 0)] = 1.0
    return cos


def _grazing_drop(d: NDArray, intr: Intrinsics, rng: np.random.Generator) -> NDArray:
    cos = _normals_cos(d, intr)
    ang = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
    p = np.clip((ang - 70.0) / 12.0, 0.0, 1.0)
    return (rng.random(d.shape) < p) & (d > 0)


def _edge_drop(d: NDArray, rng: np.random.Generator) -> NDArray:
    jump = np.zeros(d.shape, dtype=bool)
    for axis in (0, 1):
        diff = np.abs(np.diff(d, axis=axis))
        ref = np.minimum(
            np.take(d, range(d.shape[axis] - 1), axis=axis),
            np.take(d, range(1, d.shape[axis]), axis=axis),
        )
        big = (diff > 0.04 * np.maximum(ref, 1e-3)) | (ref == 0)
        big &= (
            np.maximum(
                np.take(d, range(d.shape[axis] - 1), axis=axis),
                np.take(d, range(1, d.shape[axis]), axis=axis),
            )
            > 0
        )
        if axis == 0:
            jump[:-1] |= big
            jump[1:] |= big
        else:
            jump[:, :-1] |= big
            jump[:, 1:] |= big
    return jump & (d > 0) & (rng.random(d.shape) < 0.6)


@dataclass
class KinectCamera:
    """A Kinect v1 (640 x 480, 58 x 45 deg) at a pose.

    Attributes
    ----------
    T_cam2world : ndarray, shape (4, 4)
        Optical frame (x right, y down, z forward).
    intrinsics : Intrinsics
    """

    T_cam2world: NDArray[np.float64]
    intrinsics: Intrinsics

    @classmethod
    def looking_at(cls, eye, target) -> KinectCamera:
        f = (HEIGHT / 2) / math.tan(math.radians(FOV_V_DEG) / 2)
        # ER_TINY_RENDERER's principal point (measured): cx = W/2, cy = H/2 - 1; verified by the
        # reprojection test (tests/sim/test_sim_camera.py)
        intr = Intrinsics(WIDTH, HEIGHT, f, f, WIDTH / 2, HEIGHT / 2 - 1, 1000.0)
        return cls(look_at(eye, target), intr)

    def render(self, pb, seg_flags: bool = True) -> tuple[NDArray, NDArray]:
        """Render noise-free depth [m] (0 = nothing within FAR) and the raw segmentation buffer.

        Returns
        -------
        depth_m : ndarray, shape (height, width)
        seg : ndarray, shape (height, width), int (objectUid + (linkIndex + 1) << 24, -1 = none)
        """
        T = self.T_cam2world
        eye = T[:3, 3]
        target = eye + T[:3, 2]
        up = -T[:3, 1]
        view = pb.computeViewMatrix(eye.tolist(), target.tolist(), up.tolist())
        proj = pb.computeProjectionMatrixFOV(FOV_V_DEG, WIDTH / HEIGHT, NEAR, FAR)
        flags = pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if seg_flags else 0
        _, _, _, buf, seg = pb.getCameraImage(
            WIDTH, HEIGHT, view, proj, renderer=pb.ER_TINY_RENDERER, flags=flags
        )
        zbuf = np.asarray(buf, dtype=np.float64).reshape(HEIGHT, WIDTH)
        depth = FAR * NEAR / (FAR - (FAR - NEAR) * zbuf)
        depth[zbuf >= 1.0 - 1e-7] = 0.0
        return depth, np.asarray(seg, dtype=np.int64).reshape(HEIGHT, WIDTH)
