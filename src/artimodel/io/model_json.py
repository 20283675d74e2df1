"""Model files (``model.json``: ``ArticulatedModel.to_dict()`` as JSON), read and written safely.

:func:`read_model_json` is the one entry point for a model file given by a user: whatever the file
holds (nothing, binary bytes, JSON of the wrong shape, an unknown ``schema_version``, NaN), it
returns a model or raises :class:`artimodel.errors.ModelFormatError` naming the file, what was
expected and what was found; never a bare ``TypeError`` / ``KeyError`` from deep inside a
``from_dict``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from ..errors import ArtimodelError, ModelFormatError
from ..types import ArticulatedModel
from .atomic import atomic_write_text

__all__ = ["model_from_dict", "read_model_json", "write_model_json"]


def model_from_dict(d: Any, source: str = "model") -> ArticulatedModel:
    """``ArticulatedModel.from_dict`` that raises only :class:`ModelFormatError`.

    Parameters
    ----------
    d : object
        The parsed JSON (anything: it is checked).
    source : str
        Named in messages (the file).
    """
    if not isinstance(d, dict):
        raise ModelFormatError(
            f"Expected a JSON object (a model) in {source}, got {type(d).__name__}"
        )
    try:
        return ArticulatedModel.from_dict(d)
    except ModelFormatError as exc:
        raise ModelFormatError(f"{source}: {exc}") from exc
    except ArtimodelError as exc:
        raise ModelFormatError(f"Invalid model in {source}: {exc}") from exc
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        # A field of the wrong JSON type (a dict where numbers belong, a ragged list, ...).
        raise ModelFormatError(
            f"Invalid model in {source}: a field has the wrong type or shape "
            f"({type(exc).__name__}: {exc}); rebuild the model with `artimodel model`"
        ) from exc


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not valid JSON")


def read_model_json(path: str | os.PathLike[str]) -> ArticulatedModel:
    """Read a model file written by ``artimodel model`` (or :func:`write_model_json`)."""
    path = Path(path)
    if not path.is_file():
        raise ModelFormatError(
            f"Expected a model.json file, got {str(path)!r} (no such file, or a folder); write one "
            "with `artimodel model`"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelFormatError(f"Cannot read the model file {path} as UTF-8 text: {exc}") from exc
    if not text.strip():
        raise ModelFormatError(f"Expected a model (JSON) in {path}, got an empty file")
    try:
        d = json.loads(text, parse_constant=_reject_constant)
    except (json.JSONDecodeError, ValueError, RecursionError) as exc:
        raise ModelFormatError(
            f"Cannot parse the model file {path} as JSON: {exc}; expected the output of "
            "`artimodel model`"
        ) from exc
    return model_from_dict(d, str(path))


def write_model_json(path: str | os.PathLike[str], model: ArticulatedModel) -> Path:
    """Write a model as indented JSON, atomically (NaN / Inf refused: JSON has none)."""
    d = model.to_dict()

    def check(x: Any, where: str) -> None:
        if isinstance(x, float) and not math.isfinite(x):
            raise ModelFormatError(f"Cannot write the model: {where} is {x} (JSON has no NaN/Inf)")
        if isinstance(x, dict):
            for k, v in x.items():
                check(v, f"{where}.{k}")
        elif isinstance(x, list):
            for i, v in enumerate(x):
                check(v, f"{where}[{i}]")

    check(d, "model")
    return atomic_write_text(path, json.dumps(d, indent=2) + "\n")
