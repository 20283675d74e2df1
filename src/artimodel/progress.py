"""Progress reporting for long stages. Library functions take ``progress=None`` or a callable
``progress(stage: str, fraction: float)``; the command line passes a bar that writes to stderr."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["ProgressFn", "StderrProgress", "report"]

ProgressFn = Callable[[str, float], None]


def report(progress: ProgressFn | None, stage: str, fraction: float) -> None:
    """Call ``progress`` if given (fraction clipped to [0, 1])."""
    if progress is not None:
        progress(stage, min(max(float(fraction), 0.0), 1.0))


class StderrProgress:
    """A one-line text bar per stage on stderr (redrawn in place on a terminal, else one line per
    stage at its end). Keeps stdout clean for ``--json``."""

    def __init__(self, stream: TextIO | None = None, width: int = 30, enabled: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.width = width
        self.enabled = enabled
        self._stage: str | None = None
        self._t0 = time.perf_counter()
        self._last = 0.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, stage: str, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if stage != self._stage:
            if self._stage is not None:
                self._draw(self._stage, 1.0, final=True)
            self._stage, self._t0 = stage, now
        if fraction >= 1.0:
            self._draw(stage, 1.0, final=True)
            self._stage = None
        elif self._tty and now - self._last > 0.1:
            self._draw(stage, fraction, final=False)
            self._last = now

    def _draw(self, stage: str, fraction: float, final: bool) -> None:
        n = int(round(fraction * self.width))
        bar = "#" * n + "-" * (self.width - n)
        elapsed = time.perf_counter() - self._t0
        line = f"{stage:<28} [{bar}] {100 * fraction:5.1f}% {elapsed:6.1f}s"
        if self._tty:
            self.stream.write("\r" + line + ("\n" if final else ""))
        elif final:
            self.stream.write(line + "\n")
        self.stream.flush()
