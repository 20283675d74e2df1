"""Trajectory logs in Sturm's text format (``artimodel fit-trajectory``).

One sample a line: ``x y z`` or ``x y z qx qy qz qw`` (positions in metres), separated by spaces,
tabs or commas; extra columns are ignored, blank lines and lines starting with ``#`` are skipped.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError

__all__ = ["TrajectoryFileError", "read_trajectory", "MIN_SAMPLES"]

#: Fewest samples a trajectory file must hold (three points define a circle).
MIN_SAMPLES = 3

_SPLIT = re.compile(r"[\s,;]+")


class TrajectoryFileError(InputError):
    """A trajectory file that cannot be read as positions (names the file and the line)."""


def read_trajectory(
    path: str | os.PathLike[str], min_samples: int = MIN_SAMPLES, with_orientation: bool = False
) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Read a trajectory log.

    Parameters
    ----------
    path : path-like
    min_samples : int
        Fewest samples accepted.
    with_orientation : bool
        Also return the quaternions when every line has them.

    Returns
    -------
    positions : ndarray, shape (n_samples, 3)
        [m], in file order.
    quaternions : ndarray, shape (n_samples, 4) or None
        ``qx qy qz qw`` (only with ``with_orientation``; None when a line has fewer than 7 columns).

    Raises
    ------
    TrajectoryFileError
        Missing file, text in a numeric column, NaN / Inf, fewer than 3 columns or
        ``min_samples`` samples.
    """
    p = Path(path)
    if not p.is_file():
        raise TrajectoryFileError(f"Expected a trajectory file, got {str(p)!r} (no such file)")
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise TrajectoryFileError(
            f"Expected a text trajectory file ('x y z [qx qy qz qw]' per line), got binary data in "
            f"{p} ({exc.reason} at byte {exc.start})"
        ) from None
    rows: list[list[float]] = []
    quats: list[list[float]] | None = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f for f in _SPLIT.split(line) if f]
        if len(fields) < 3:
            raise TrajectoryFileError(
                f"Expected at least 3 numeric columns (x y z) on line {lineno} of {p}, got "
                f"{len(fields)}: {line[:80]!r}"
            )
        ncol = 7 if len(fields) >= 7 else 3
        values = []
        for col, f in enumerate(fields[:ncol]):
            try:
                v = float(f)
            except ValueError:
                if col >= 3:  # quaternions are optional: a non-number there drops them
                    ncol = 3
                    break
                raise TrajectoryFileError(
                    f"Expected a number in column {col + 1} of line {lineno} of {p}, got {f!r}; "
                    "the file must hold 'x y z' or 'x y z qx qy qz qw' per line (a header line "
                    "must start with '#')"
                ) from None
            if not math.isfinite(v):
                raise TrajectoryFileError(
                    f"Expected a finite number in column {col + 1} of line {lineno} of {p}, got "
                    f"{f!r}; remove or interpolate the invalid samples"
                )
            values.append(v)
        rows.append(values[:3])
        if quats is not None:
            if ncol == 7 and len(values) == 7:
                quats.append(values[3:7])
            else:
                quats = None
    if len(rows) < min_samples:
        raise TrajectoryFileError(
            f"Expected at least {min_samples} samples in {p}, got {len(rows)}; a joint needs a "
            "longer recorded motion"
        )
    pos = np.asarray(rows, dtype=np.float64)
    if not with_orientation:
        return pos
    q = None if not quats else np.asarray(quats, dtype=np.float64)
    return pos, q
