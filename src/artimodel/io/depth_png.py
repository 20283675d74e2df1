"""16-bit depth PNG (TUM RGB-D / Kinect convention): depth_scale units per metre, 0 = no return."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from .atomic import atomic_write_bytes

__all__ = ["read_depth_png", "write_depth_png", "depth_to_units", "depth_from_units"]


def depth_to_units(depth_m: ArrayLike, depth_scale: float = 1000.0) -> NDArray[np.uint16]:
    """Metric depth, shape (height, width), to uint16 units (rounded); invalid or out of range:
    0."""
    d = np.asarray(depth_m, dtype=np.float64)
    units = np.round(np.where(np.isfinite(d) & (d > 0), d, 0.0) * depth_scale)
    units[(units < 0) | (units > 65535)] = 0
    return units.astype(np.uint16)


def depth_from_units(units: ArrayLike, depth_scale: float = 1000.0) -> NDArray[np.float64]:
    """uint16 depth units, shape (height, width), to metres (0 stays 0)."""
    return np.asarray(units, dtype=np.float64) / depth_scale


def write_depth_png(path: str | os.PathLike[str], units: ArrayLike) -> Path:
    """Write a uint16 depth image, shape (height, width), as a 16-bit greyscale PNG, atomically."""
    from PIL import Image

    arr = np.asarray(units)
    if arr.ndim != 2 or arr.dtype != np.uint16:
        raise InputError(
            "Expected depth units as uint16 with shape (height, width), got "
            f"{arr.dtype} {arr.shape}"
        )
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", compress_level=6)
    return atomic_write_bytes(path, buf.getvalue())


def read_depth_png(
    path: str | os.PathLike[str], expected_shape: tuple[int, int] | None = None
) -> NDArray[np.uint16]:
    """Read a 16-bit depth PNG.

    Parameters
    ----------
    path : path
    expected_shape : (height, width), optional
        Checked from the PNG header, before any pixel is decoded.

    Returns
    -------
    units : ndarray, shape (height, width), uint16

    Raises
    ------
    InputError
        Naming the file, for a missing, empty, truncated, non-PNG, 8-bit, colour or wrongly
        sized image.
    """
    from PIL import Image

    path = Path(path)
    if not path.is_file():
        raise InputError(f"Depth image {path} does not exist; check the path")
    try:
        with Image.open(path) as img:
            if img.format != "PNG":
                raise InputError(f"Expected {path} to be a PNG depth image, got {img.format} data")
            mode = img.mode
            if mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise InputError(
                    f"Expected a 16-bit greyscale depth PNG in {path}, got mode {mode!r} "
                    "(an 8-bit or colour image); save depth as 16-bit millimetres"
                )
            w, h = img.size
            if expected_shape is not None and (h, w) != tuple(expected_shape):
                raise InputError(
                    f"Expected {expected_shape[0]} x {expected_shape[1]} px in {path} (from "
                    f"meta.json), got {h} x {w}"
                )
            arr = np.array(img)
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever Pillow raises on a damaged file
        raise InputError(
            f"Cannot read depth PNG {path}: {type(exc).__name__}: {exc}; the file is truncated "
            "or not a PNG"
        ) from exc
    if arr.ndim != 2:
        raise InputError(f"Expected a single-channel depth image in {path}, got shape {arr.shape}")
    if arr.dtype != np.uint16:
        if arr.min(initial=0) < 0 or arr.max(initial=0) > 65535:
            raise InputError(f"Depth values in {path} are outside the 16-bit range")
        arr = arr.astype(np.uint16)
    return arr
