"""Split demonstrations into task phases (opening, closing) by the sign of the joint velocity.

The paper learns one force policy per phase. A demonstration of an open-close task moves the joint
away from its closed state, turns (often without a pause) and moves it back. Differentiating a noisy
1 kHz state and thresholding its sign flickers around every turn and every pause, so the split here
is a turning-point detector with hysteresis on the state itself (a "zig-zag" filter): the phase
turns from opening to closing only once the state has fallen ``hysteresis`` below the running
maximum, and the turn is placed at that maximum (not at the detection point). Samples at rest
before the first and after the last motion are labelled ``"still"`` (0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import HapticsError

__all__ = [
    "PHASES",
    "PhaseSegment",
    "open_direction",
    "joint_velocity",
    "joint_acceleration",
    "label_phases",
    "split_phases",
]

#: Phase names, in task order.
PHASES = ("open", "close")


@dataclass(frozen=True)
class PhaseSegment:
    """One contiguous phase of a demonstration: samples ``start`` (inclusive) to ``stop``
    (exclusive).

    Attributes
    ----------
    phase : str
        "open" or "close".
    start, stop : int
    demo : int
        Index of the demonstration it belongs to.
    """

    phase: str
    start: int
    stop: int
    demo: int = 0

    @property
    def slice(self) -> slice:
        return slice(self.start, self.stop)

    def __len__(self) -> int:
        return self.stop - self.start


def _check_states(states: ArrayLike, name: str = "joint states") -> NDArray[np.float64]:
    s = np.asarray(states, dtype=np.float64)
    if s.ndim == 2 and s.shape[1] == 1:
        s = s[:, 0]
    if s.ndim != 1:
        raise HapticsError(f"Expected {name} with shape (n_samples,), got shape {np.shape(states)}")
    if not np.all(np.isfinite(s)):
        raise HapticsError(
            f"Expected finite {name}, got {int(np.count_nonzero(~np.isfinite(s)))} NaN/Inf values; "
            "check the positions of the demonstration"
        )
    return s


def open_direction(states_list: list[ArrayLike], closed_state: float | None = None) -> int:
    """Sign (+1 or -1) of the state change that opens the object.

    The closed state is where the demonstrations start (their first samples, or ``closed_state``);
    opening moves away from it, so the sign is that of the largest excursion from it.

    Parameters
    ----------
    states_list : list of array-like, each shape (n_samples,)
    closed_state : float, optional

    Returns
    -------
    sign : int
    """
    total = 0.0
    for s in states_list:
        s = _check_states(s)
        ref = s[0] if closed_state is None else closed_state
        d = s - ref
        total += float(d[np.argmax(np.abs(d))]) if len(d) else 0.0
    return 1 if total >= 0 else -1


def _timed_states(t: ArrayLike, states: ArrayLike) -> tuple[NDArray, NDArray, float]:
    """Checked times (n,) and states (n,), and the median sample interval [s] (NaN for fewer
    than 2 samples)."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    s = _check_states(states)
    if len(t) != len(s):
        raise HapticsError(f"Expected {len(s)} times for {len(s)} states, got {len(t)}")
    if len(s) < 2:
        return t, s, math.nan
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        raise HapticsError("Expected strictly increasing times")
    return t, s, dt


def joint_velocity(t: ArrayLike, states: ArrayLike, window_s: float = 0.05) -> NDArray[np.float64]:
    """Joint velocity: slope of a local least-squares line over ``window_s`` (Savitzky-Golay).

    Parameters
    ----------
    t : array-like, shape (n_samples,)
        Time [s], uniformly sampled.
    states : array-like, shape (n_samples,)
    window_s : float
        Fit window [s].

    Returns
    -------
    velocity : ndarray, shape (n_samples,)
        [state unit / s]
    """
    t, s, dt = _timed_states(t, states)
    if len(s) < 3:
        return np.zeros_like(s)
    h = int(round(0.5 * window_s / dt))
    if h < 1 or len(s) < 2 * h + 1:
        return np.gradient(s, t)
    # slope of a local least-squares line (= Savitzky-Golay first derivative, order 1 or 2)
    k = np.arange(-h, h + 1, dtype=np.float64)
    kernel = k[::-1] / (dt * float((k * k).sum()))
    v = np.gradient(s, t)
    v[h:-h] = np.convolve(s, kernel, mode="valid")
    return v


def joint_acceleration(
    t: ArrayLike, states: ArrayLike, window_s: float = 0.1
) -> NDArray[np.float64]:
    """Joint acceleration: second derivative of a local least-squares parabola over ``window_s``
    (Savitzky-Golay, order 2).

    The window is twice the velocity's: the second derivative amplifies the noise of the state
    much more (white state noise sigma gives about sigma sqrt(720 / N^5) / dt^2 for N samples),
    while the accelerations of a hand-guided motion change over tenths of a second.

    Parameters
    ----------
    t : array-like, shape (n_samples,)
        Time [s], uniformly sampled.
    states : array-like, shape (n_samples,)
    window_s : float
        Fit window [s].

    Returns
    -------
    acceleration : ndarray, shape (n_samples,)
        [state unit / s^2]
    """
    from scipy.signal import savgol_filter

    _, s, dt = _timed_states(t, states)
    if len(s) < 5:
        return np.zeros_like(s)
    n = 2 * max(1, int(round(0.5 * window_s / dt))) + 1
    n = min(n, len(s) if len(s) % 2 else len(s) - 1)
    return savgol_filter(s, n, polyorder=2, deriv=2, delta=dt, mode="interp")


def label_phases(
    states: ArrayLike,
    hysteresis: float | None = None,
    direction: int | None = None,
    still_fraction: float = 0.01,
) -> NDArray[np.int8]:
    """Label every sample +1 (opening), -1 (closing) or 0 (at rest before / after the motion).

    Parameters
    ----------
    states : array-like, shape (n_samples,)
    hysteresis : float, optional
        State change that confirms a turn [rad or m]; default 5% of the demonstrated range.
    direction : {+1, -1}, optional
        Sign of the opening motion (see :func:`open_direction`); from the data when omitted.
    still_fraction : float
        Leading / trailing samples within this fraction of the range of the first / last sample
        are labelled 0.

    Returns
    -------
    labels : ndarray, shape (n_samples,), int8
    """
    s = _check_states(states)
    if len(s) < 2:
        raise HapticsError(f"Expected at least 2 samples to find phases, got {len(s)}")
    rng = float(s.max() - s.min())
    if rng <= 0:
        raise HapticsError(
            "Expected the joint to move during the demonstration, got a constant state "
            f"{s[0]:.4g}; the demonstration holds no motion"
        )
    sign = open_direction([s]) if direction is None else (1 if direction >= 0 else -1)
    h = 0.05 * rng if hysteresis is None else float(hysteresis)
    if not h > 0:
        raise HapticsError(f"Expected a positive hysteresis, got {hysteresis!r}")
    x = sign * s  # opening increases x
    # zig-zag turning points
    turns: list[int] = []  # indices of confirmed extrema
    mode = 0  # 0 unknown, +1 rising, -1 falling
    ext_i = 0
    lo_i = hi_i = 0
    for i in range(1, len(x)):
        xi = x[i]
        if mode == 0:
            if xi > x[hi_i]:
                hi_i = i
            if xi < x[lo_i]:
                lo_i = i
            if x[hi_i] - x[lo_i] >= h:
                if hi_i > lo_i:
                    mode, ext_i = 1, hi_i
                    turns.append(lo_i)
                else:
                    mode, ext_i = -1, lo_i
                    turns.append(hi_i)
        elif mode == 1:
            if xi > x[ext_i]:
                ext_i = i
            elif x[ext_i] - xi >= h:
                turns.append(ext_i)
                mode, ext_i = -1, i
        else:
            if xi < x[ext_i]:
                ext_i = i
            elif xi - x[ext_i] >= h:
                turns.append(ext_i)
                mode, ext_i = 1, i
    labels = np.zeros(len(x), dtype=np.int8)
    if mode == 0:
        return labels  # motion smaller than the hysteresis
    turns.append(len(x) - 1)
    # direction of the first segment
    cur = 1 if x[turns[1]] > x[turns[0]] else -1
    for a, b in zip(turns[:-1], turns[1:], strict=False):
        labels[a : b + 1] = cur
        cur = -cur
    # still before the first motion and after the last
    tol = still_fraction * rng
    first = turns[0]
    moved = np.flatnonzero(np.abs(x[first:] - x[first]) > tol)
    start = first + (int(moved[0]) - 1 if len(moved) else 0)
    labels[: max(start, 0)] = 0
    last = len(x) - 1
    moved = np.flatnonzero(np.abs(x[: last + 1] - x[last]) > tol)
    stop = int(moved[-1]) + 2 if len(moved) else 0
    labels[stop:] = 0
    return labels


def split_phases(
    states: ArrayLike,
    hysteresis: float | None = None,
    direction: int | None = None,
    demo: int = 0,
    min_samples: int = 10,
) -> list[PhaseSegment]:
    """Contiguous opening / closing segments of one demonstration.

    Parameters
    ----------
    states : array-like, shape (n_samples,)
    hysteresis, direction
        As in :func:`label_phases`.
    demo : int
        Demonstration index stored in the segments.
    min_samples : int
        Shorter segments are dropped.

    Returns
    -------
    segments : list of PhaseSegment
        In time order.
    """
    labels = label_phases(states, hysteresis=hysteresis, direction=direction)
    segs: list[PhaseSegment] = []
    if len(labels) == 0:
        return segs
    change = np.flatnonzero(np.diff(labels)) + 1
    bounds = np.concatenate([[0], change, [len(labels)]])
    for a, b in zip(bounds[:-1], bounds[1:], strict=False):
        lab = int(labels[a])
        if lab == 0 or b - a < min_samples:
            continue
        segs.append(PhaseSegment("open" if lab > 0 else "close", int(a), int(b), demo))
    return segs
