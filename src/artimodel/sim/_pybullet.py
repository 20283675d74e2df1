"""Import pybullet lazily (``import artimodel`` must not import it), banner kept off stdout."""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Any

__all__ = ["pybullet", "new_client", "data_path"]

_PB: Any = None


@contextlib.contextmanager
def _stdout_to_stderr():
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError):  # no real fd 1 (some test runners)
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def pybullet() -> Any:
    """The pybullet module; raises ImportError naming the extra to install."""
    global _PB
    if _PB is None:
        try:
            with _stdout_to_stderr():
                import pybullet as pb  # noqa: PLC0415
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("The simulator needs pybullet: pip install 'artimodel[sim]'") from exc
        _PB = pb
    return _PB


class _CachedClient:
    """A ``BulletClient`` whose bound functions are looked up once (its ``__getattr__`` builds a
    new ``functools.partial`` on every call, a measurable cost at 1 kHz)."""

    def __init__(self, client: Any) -> None:
        self._client = client

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._client, name)
        if name != "disconnect":
            setattr(self, name, attr)
        return attr


def new_client() -> Any:
    """A fresh PyBullet physics server in DIRECT mode (a cached ``BulletClient``)."""
    pb = pybullet()
    from pybullet_utils import bullet_client  # noqa: PLC0415

    with _stdout_to_stderr():
        client = bullet_client.BulletClient(connection_mode=pb.DIRECT)
    return _CachedClient(client)


def data_path() -> str:
    import pybullet_data  # noqa: PLC0415

    return pybullet_data.getDataPath()
