"""The optional numba kernel modules of the vision pipeline, imported on first use.

``import artimodel`` must not import numba (~0.6 s); :func:`numba_module` imports a kernel module
the first time it is asked for and remembers it (None when numba is missing).
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

_MODULES: dict[str, ModuleType | None] = {}


def numba_module(name: str) -> ModuleType | None:
    """The kernel module ``artimodel.vision.<name>`` (e.g. ``"_numba_kernels"``), or None when
    numba is not importable or ``ARTIMODEL_NO_NUMBA=1`` is set."""
    if os.environ.get("ARTIMODEL_NO_NUMBA", "") not in ("", "0"):
        return None
    if name not in _MODULES:
        try:
            _MODULES[name] = importlib.import_module(f"{__package__}.{name}")
        except ImportError:
            _MODULES[name] = None
    return _MODULES[name]
