"""Validators that return the cleaned value (as scikit-learn's ``check_array``).

Each raises :class:`artimodel.errors.InputError` (a ``ValueError``) with a message that names what
was expected and what was received.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

__all__ = ["check_points", "check_vector", "check_unit_vector", "check_transform", "check_finite"]


def _as_float_array(x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"Expected {name} as numbers, got {type(x).__name__}: {exc}") from exc


def check_finite(x: ArrayLike, name: str = "array") -> NDArray[np.float64]:
    """Return ``x`` as a float64 array, raising if it holds NaN or Inf."""
    arr = _as_float_array(x, name)
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise InputError(
            f"Expected finite {name}, got {bad} NaN/Inf value(s) of {arr.size}; "
            "remove or interpolate the invalid samples first"
        )
    return arr


def check_points(
    points: ArrayLike, name: str = "points", min_points: int = 0, allow_nan: bool = False
) -> NDArray[np.float64]:
    """Check a point set.

    Parameters
    ----------
    points : array-like, shape (n_points, 3)
    name : str
        Used in messages.
    min_points : int
        Minimum number of points required.
    allow_nan : bool
        Whether NaN / Inf entries are accepted.

    Returns
    -------
    points : ndarray, shape (n_points, 3), float64 (a new C-contiguous array only when needed)
    """
    arr = _as_float_array(points, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"Expected {name} with shape (n_points, 3), got shape {arr.shape}")
    if arr.shape[0] < min_points:
        raise InputError(
            f"Expected at least {min_points} {name}, got {arr.shape[0]}; "
            "the input holds too little data for this step"
        )
    if not allow_nan:
        check_finite(arr, name)
    return np.ascontiguousarray(arr)


def check_vector(v: ArrayLike, size: int = 3, name: str = "vector") -> NDArray[np.float64]:
    """Check a vector of a given size; returns ndarray, shape (size,)."""
    arr = _as_float_array(v, name).reshape(-1) if np.ndim(v) else None
    if arr is None or arr.shape != (size,):
        raise InputError(f"Expected {name} with shape ({size},), got shape {np.shape(v)}")
    return check_finite(arr, name)


def check_unit_vector(v: ArrayLike, name: str = "axis") -> NDArray[np.float64]:
    """Check a 3-vector and normalise it; raises on a (near) zero vector.

    Returns
    -------
    unit : ndarray, shape (3,)
    """
    arr = check_vector(v, 3, name)
    norm = float(np.linalg.norm(arr))
    if norm < 1e-12:
        raise InputError(f"Expected a non-zero {name}, got {arr.tolist()}")
    return arr / norm


def check_transform(
    T: ArrayLike, name: str = "transform", tol: float = 1e-5
) -> NDArray[np.float64]:
    """Check a homogeneous rigid transform.

    Parameters
    ----------
    T : array-like, shape (4, 4)

    Returns
    -------
    T : ndarray, shape (4, 4), float64
    """
    arr = _as_float_array(T, name)
    if arr.shape != (4, 4):
        raise InputError(f"Expected {name} with shape (4, 4), got shape {arr.shape}")
    check_finite(arr, name)
    R = arr[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=tol) or abs(np.linalg.det(R) - 1.0) > tol:
        raise InputError(
            f"Expected {name} with a rotation in its upper-left 3x3 block, got {R.tolist()}"
        )
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=tol):
        raise InputError(
            f"Expected the last row of {name} to be [0, 0, 0, 1], got {arr[3].tolist()}"
        )
    return arr
