"""Exceptions of artimodel: one class per subsystem, all derived from :class:`ArtimodelError`.

``InputError`` and its subclasses mean the caller gave something wrong (a file, an argument, a cloud
that holds no object): the command line maps them to exit code 2 with the message alone. Every other
exception is a failure of ours (exit code 1). Messages say what was expected, what was received and
what to do.
"""

from __future__ import annotations

__all__ = [
    "ArtimodelError",
    "InputError",
    "RecordingError",
    "ModelFormatError",
    "VisionError",
    "KinematicsError",
    "HapticsError",
    "SimulationError",
    "StoreError",
    "RecognitionError",
    "NotFittedError",
    "ConvergenceWarning",
]


class ArtimodelError(Exception):
    """Base class of every error raised by artimodel on purpose."""


class InputError(ArtimodelError, ValueError):
    """Bad input from the caller: a file, an argument or data that cannot be used as given."""


class RecordingError(InputError):
    """A recording directory (or one of its files) is missing, malformed or inconsistent."""


class ModelFormatError(InputError):
    """A model dict / JSON file does not follow the model schema (or has an unknown
    schema_version)."""


class VisionError(InputError):
    """A depth frame or point cloud from which no object / skeleton can be extracted."""


class KinematicsError(InputError):
    """A trajectory or set of node traces from which no joint can be estimated."""


class HapticsError(InputError):
    """Demonstrations from which no force policy can be learned."""


class SimulationError(InputError):
    """A simulation request that cannot be carried out (unknown object, URDF without the joint,
    ...)."""


class StoreError(InputError):
    """A model store that cannot be opened or does not hold what was asked for."""


class RecognitionError(InputError):
    """An observation that matches no stored model."""


class NotFittedError(ArtimodelError, AttributeError):
    """An estimator was used before ``fit``."""


class ConvergenceWarning(UserWarning):
    """A numerical procedure (EM, least squares) stopped before converging."""
