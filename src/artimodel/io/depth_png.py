"""16-bit depth PNG (TUM RGB-D / Kinect convention): depth_scale units per metre, 0 = no return.

Reading: a well-formed non-interlaced 16-bit greyscale PNG (what depth cameras, TUM RGB-D and
:func:`write_depth_png` write) is decoded by :func:`_decode_gray16`: its chunks parsed and
CRC-checked here, the image data inflated by libdeflate (the optional ``deflate`` package, in
the ``fast`` extra: 3-4x faster than zlib on a 640 x 480 frame; else zlib) and the PNG filters
undone by a numba kernel (:func:`artimodel.vision._numba_kernels.png_unfilter16`), the same
pixels as Pillow's decoder (tests/vision/test_vision_numba.py) in ~0.9 instead of ~3.0 ms
(~2.3 ms with zlib). Anything else (another mode, an interlaced or damaged file, no numba or
``ARTIMODEL_NO_NUMBA=1``) goes through Pillow, which also words every error.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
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
    # (one ufunc pass: the cast to float64 inside the division, the same values)
    return np.true_divide(np.asarray(units), depth_scale, dtype=np.float64)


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
    path = Path(path)
    if not path.is_file():
        raise InputError(f"Depth image {path} does not exist; check the path")
    fast = _decode_gray16(path, expected_shape)
    if fast is not None:
        return fast
    from PIL import Image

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


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

#: Larger images go through Pillow (its decompression-bomb check).
_FAST_MAX_PIXELS = 1 << 24


def _inflate(data: bytes, size: int) -> bytes | None:
    """The zlib stream ``data`` inflated to exactly ``size`` bytes, or None when it does not
    inflate to that: libdeflate (the ``deflate`` package: 3-4x faster than zlib on a 640 x 480
    frame), else zlib."""
    try:
        import deflate
    except ImportError:
        deflate = None
    if deflate is not None:
        try:
            out = deflate.zlib_decompress(data, size)
        except Exception:  # noqa: BLE001 - a damaged stream: Pillow words the error
            return None
        return out if len(out) == size else None
    try:
        z = zlib.decompressobj()
        out = z.decompress(data, size)
    except zlib.error:
        return None
    return out if len(out) == size and z.eof else None


def _decode_gray16(path: Path, expected_shape: tuple[int, int] | None) -> NDArray[np.uint16] | None:
    """The pixels of a well-formed non-interlaced 16-bit greyscale PNG at ``path``, shape
    (height, width) uint16 (Pillow's values), or None for anything else (other modes, a size
    other than ``expected_shape``, a bad CRC or stream, no numba kernels): the caller then
    decodes with Pillow, which words the error."""
    try:
        from ..vision.organised import get_kernels

        kern = get_kernels()
        if kern is None:
            return None
        data = path.read_bytes()
        if data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
            return None
        n = len(data)
        pos = 8
        idat: list[bytes] = []
        shape = None
        while True:
            if pos + 12 > n:
                return None
            (length,) = struct.unpack_from(">I", data, pos)
            kind = data[pos + 4 : pos + 8]
            end = pos + 8 + length
            if end + 4 > n:
                return None
            (crc,) = struct.unpack_from(">I", data, end)
            if zlib.crc32(memoryview(data)[pos + 4 : end]) != crc:
                return None
            if kind == b"IHDR":
                if shape is not None or length != 13:
                    return None
                w, h, depth, colour, comp, filt, interlace = struct.unpack_from(
                    ">IIBBBBB", data, pos + 8
                )
                if (depth, colour, comp, filt, interlace) != (16, 0, 0, 0, 0):
                    return None
                if not 0 < w * h <= _FAST_MAX_PIXELS:
                    return None
                if expected_shape is not None and (h, w) != tuple(expected_shape):
                    return None
                shape = (h, w)
            elif kind == b"IDAT":
                if shape is None:
                    return None
                idat.append(data[pos + 8 : end])
            elif kind == b"IEND":
                break
            elif shape is None or kind[0] & 0x20 == 0:
                return None  # a critical chunk other than IHDR, IDAT, IEND (PLTE: not grey)
            pos = end + 4
        if shape is None or not idat:
            return None
        h, w = shape
        raw = _inflate(b"".join(idat), h * (1 + 2 * w))
        if raw is None:
            return None
        if not isinstance(raw, np.ndarray):
            raw = np.frombuffer(raw, dtype=np.uint8)
        out, ok = kern.png_unfilter16(raw, h, w)
        return out if ok else None
    except Exception:  # noqa: BLE001 - anything unexpected: Pillow decides
        return None
