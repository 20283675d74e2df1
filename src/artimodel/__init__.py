"""artimodel: model articulated objects from what a robot sees and feels, then manipulate them.

Implements Obj = (S, J_m(T, P, C), f) of "Articulated Object Modeling based on Visual and Haptic
Observations". ``import artimodel`` imports neither pybullet nor rosbags.
"""

from __future__ import annotations

__version__ = "0.1.0"

from . import errors
from .types import SCHEMA_VERSION, ArticulatedModel, Intrinsics, Joint, JointType, Skeleton

__all__ = [
    "__version__",
    "errors",
    "SCHEMA_VERSION",
    "ArticulatedModel",
    "Intrinsics",
    "Joint",
    "JointType",
    "Skeleton",
]
