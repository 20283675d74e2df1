"""Shared pieces of the command line: result type, JSON encoding, argument helpers."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["Output", "to_jsonable", "dumps", "existing_file", "existing_dir", "positive_int"]


@dataclass
class Output:
    """What a sub-command returns: ``data`` for ``--json`` (one JSON document on stdout) and
    ``text`` for people."""

    data: Any
    text: str


def to_jsonable(x: Any) -> Any:
    """Convert numpy scalars/arrays, Paths and dataclasses with to_dict() to plain JSON types."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    if hasattr(x, "to_dict"):
        return to_jsonable(x.to_dict())
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def dumps(x: Any) -> str:
    return json.dumps(to_jsonable(x), indent=2)


def existing_file(s: str) -> Path:
    p = Path(s)
    if not p.is_file():
        raise InputError(f"Expected an existing file, got {s!r} (no such file)")
    return p


def existing_dir(s: str) -> Path:
    p = Path(s)
    if not p.is_dir():
        raise InputError(f"Expected an existing directory, got {s!r} (no such folder)")
    return p


def positive_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v
