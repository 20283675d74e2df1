"""What a depth frame's camera shows at a point's place: hidden, still there, or neither.

A reference point missing from another frame's *object cloud* is evidence that it moved only
where that frame's camera sees its place and finds it empty:

- *hidden*: something lies in front of the place on its ray (the arm holding a tap's lever hides
  the tap's body), or the place is out of the image or gave no return. No evidence either way:
  the refinement that counted hidden points as moving took the body for the moving link (the
  tap: 830 of 1237 "moving" reference points were its body, behind the arm).
- *in place*: the depth image holds a surface at the point's own depth. The point is still
  there, whatever the object cloud says: the segmentation dropped it (a piece of the
  Faucet_148's body that the arm cuts off in the first frames: 624 of the 701 "moving" reference
  points of seed 0 were the body, 77 the lever).

Both project points into a frame's depth image (:class:`DepthView`) and compare their depth with
the image's at their pixel, with a margin of ``HIDE_MARGIN_M`` for the sensor's noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..types import Intrinsics

__all__ = ["HIDE_MARGIN_M", "DepthView", "hidden_mask", "in_place_mask"]

#: Depth difference [m] beyond which something on a point's ray is in front of it (hides it), and
#: within which the image's surface is the point itself: 3 sigma of the Kinect's depth noise at
#: 2.5 m (``artimodel.sim.kinect_sigma_z``), about the farthest the simulated recordings look.
HIDE_MARGIN_M = 0.02


@dataclass(frozen=True)
class DepthView:
    """One frame's depth image and camera pose.

    Attributes
    ----------
    depth : ndarray, shape (height, width)
        Metric depth [m] of the whole frame (robot and background included), 0 where the sensor
        gave no return.
    intrinsics : Intrinsics
        Its width and height match ``depth``.
    T_cam2world : ndarray, shape (4, 4)
        Camera pose in the frame of the points tested (the clouds' world frame).
    """

    depth: NDArray
    intrinsics: Intrinsics
    T_cam2world: NDArray

    def __post_init__(self) -> None:
        d = np.asarray(self.depth)
        it = self.intrinsics
        if d.shape != (it.height, it.width):
            raise InputError(
                f"Expected a depth image of {it.height} x {it.width} px (the intrinsics), got "
                f"shape {d.shape}; pass the frame's depth in metres with its intrinsics"
            )
        T = np.asarray(self.T_cam2world, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise InputError(
                f"Expected T_cam2world as a finite 4 x 4 matrix, got shape {T.shape}; pass the "
                "recording's camera pose"
            )

    def project(self, points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Depth of ``points`` (shape (n, 3), world frame) along the optical axis and the
        image's depth at their pixels, both shape (n,); the image depth is NaN for points
        behind the camera or outside the image.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        T = np.asarray(self.T_cam2world, dtype=np.float64)
        pc = (p - T[:3, 3]) @ T[:3, :3]
        it = self.intrinsics
        z = pc[:, 2]
        front = z > 1e-6
        zs = np.where(front, z, 1.0)
        u = np.round(it.fx * pc[:, 0] / zs + it.cx)
        v = np.round(it.fy * pc[:, 1] / zs + it.cy)
        inside = front & (u >= 0) & (u < it.width) & (v >= 0) & (v < it.height)
        img = np.full(len(p), np.nan)
        img[inside] = np.asarray(self.depth)[v[inside].astype(np.int64), u[inside].astype(np.int64)]
        return z, img

    def surface_points(self, points: ArrayLike) -> NDArray[np.float64]:
        """Where the image's surface lies on each point's ray, shape (n, 3), world frame: the
        point moved along its ray to the image's depth at its pixel (NaN where there is none)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        z, img = self.project(p)
        eye = np.asarray(self.T_cam2world, dtype=np.float64)[:3, 3]
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(np.isfinite(img) & (img > 0.0) & (z > 1e-6), img / z, np.nan)
        return eye + (p - eye) * scale[:, None]


def hidden_mask(view: DepthView, points: ArrayLike, margin_m: float = HIDE_MARGIN_M) -> NDArray:
    """Points whose place ``view``'s camera does not see, shape (n,) bool: outside the image or
    behind the camera, no return at their pixel, or something more than ``margin_m`` in front
    of them on their ray."""
    z, img = view.project(points)
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(img) | (img <= 0.0) | (img < z - margin_m)


def in_place_mask(view: DepthView, points: ArrayLike, margin_m: float = HIDE_MARGIN_M) -> NDArray:
    """Points that ``view``'s depth image shows where they are, shape (n,) bool: a return at
    their pixel within ``margin_m`` of their own depth."""
    z, img = view.project(points)
    with np.errstate(invalid="ignore"):
        return np.isfinite(img) & (img > 0.0) & (np.abs(img - z) <= margin_m)
