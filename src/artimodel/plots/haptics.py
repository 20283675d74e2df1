"""The paper's haptics figures (matplotlib, no pyplot: figures are built on ``Figure`` objects so
that no GUI backend is touched).

- Fig. 6 :func:`plot_joint_states`: the joint-state space of the demonstrations (angle over time).
- Fig. 7 :func:`plot_force_policy`: the demonstrated forces and the learned GMR force with its
  covariance band, per phase (opening, closing) and force component.
- Fig. 8 :func:`plot_profile`: the generalised force profile from a new current state (8 degrees
  in the paper), opening then closing.

Each function returns the Figure and, given ``path``, also writes it (PNG, PDF, SVG by suffix).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["plot_joint_states", "plot_force_policy", "plot_profile"]

_AXES = ("x", "y", "z")
_PHASE_COLOURS = {"open": "tab:blue", "close": "tab:red"}


def _figure(figsize: tuple[float, float]):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _save(fig, path: str | os.PathLike[str] | None, dpi: int = 120):
    if path is not None:
        fig.savefig(os.fspath(path), dpi=dpi)
    return fig


def _state_scale(unit: str) -> tuple[float, str]:
    return (180.0 / np.pi, "deg") if unit == "rad" else (1.0, "m")


def plot_joint_states(
    times_list: list[ArrayLike],
    states_list: list[ArrayLike],
    unit: str = "rad",
    path: str | os.PathLike[str] | None = None,
    title: str = "Joint-state space of the demonstrations",
) -> Any:
    """Paper Fig. 6: joint state of every demonstration over time.

    Parameters
    ----------
    times_list : list of array-like, each shape (n_samples_k,)
        [s]; plotted as time steps [ms] from the first sample.
    states_list : list of array-like, each shape (n_samples_k,)
        [rad or m]; angles are plotted in degrees.
    unit : {"rad", "m"}
    path : path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    k, label = _state_scale(unit)
    fig = _figure((6.4, 3.6))
    ax = fig.add_subplot()
    for i, (t, s) in enumerate(zip(times_list, states_list, strict=False)):
        t = np.asarray(t, dtype=float)
        ax.plot((t - t[0]) * 1e3, k * np.asarray(s, dtype=float), lw=1.2, label=f"demo {i + 1}")
    ax.set_xlabel("time step [ms]")
    ax.set_ylabel(f"joint {'angle' if unit == 'rad' else 'opening'} [{label}]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def plot_force_policy(
    policy: Any,
    states_list: list[ArrayLike] | None = None,
    forces_list: list[ArrayLike] | None = None,
    components: tuple[int, ...] = (0, 1),
    n_sigma: float = 2.0,
    path: str | os.PathLike[str] | None = None,
    title: str = "Learned force per phase (GMR mean and covariance band)",
) -> Any:
    """Paper Fig. 7: demonstrations and the learned force with its covariance, per phase.

    Parameters
    ----------
    policy : ForcePolicy
    states_list, forces_list : list of array-like, optional
        Demonstration joint states (n_samples_k,) and forces (n_samples_k, 3), drawn thin and
        grey, split into phases as the policy learns them.
    components : tuple of int
        Force components to draw (0 = fx, 1 = fy, 2 = fz); the paper shows two.
    n_sigma : float
        Half-width of the band in standard deviations.
    path : path, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..haptics.phases import PHASES, split_phases

    k, label = _state_scale(policy.unit)
    fig = _figure((4.2 * len(PHASES), 2.6 * len(components)))
    axes = fig.subplots(len(components), len(PHASES), squeeze=False, sharex="col")
    demo_segments: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {p: [] for p in PHASES}
    if states_list is not None and forces_list is not None:
        for s, f in zip(states_list, forces_list, strict=False):
            s = np.asarray(s, dtype=float).reshape(-1)
            f = np.asarray(f, dtype=float).reshape(-1, 3)
            for seg in split_phases(s, direction=policy.open_sign):
                demo_segments[seg.phase].append((s[seg.slice], f[seg.slice]))
    for col, phase in enumerate(PHASES):
        lo, hi = policy.phases[phase].state_range
        grid = np.linspace(lo, hi, 300)
        mean, cov = policy.predict_batch(grid, phase)
        for row, c in enumerate(components):
            ax = axes[row, col]
            for s, f in demo_segments[phase]:
                ax.plot(k * s, f[:, c], color="0.6", lw=0.5, alpha=0.6)
            sd = np.sqrt(np.maximum(cov[:, c, c], 0.0))
            colour = _PHASE_COLOURS.get(phase, "k")
            ax.fill_between(
                k * grid,
                mean[:, c] - n_sigma * sd,
                mean[:, c] + n_sigma * sd,
                color=colour,
                alpha=0.25,
                lw=0,
                label=f"±{n_sigma:g} sd",
            )
            ax.plot(k * grid, mean[:, c], color=colour, lw=2.0, label="GMR mean")
            ax.set_ylabel(f"f{_AXES[c]} [N]")
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(f"{'opening' if phase == 'open' else 'closing'}")
            if row == len(components) - 1:
                ax.set_xlabel(f"joint state [{label}]")
    axes[0, 0].legend(loc="best", fontsize="small")
    fig.suptitle(title)
    return _save(fig, path)


def plot_profile(
    profile: Any,
    components: tuple[int, ...] = (0, 1),
    n_sigma: float = 2.0,
    path: str | os.PathLike[str] | None = None,
    title: str | None = None,
) -> Any:
    """Paper Fig. 8: the generalised force profile, opening then closing.

    Parameters
    ----------
    profile : Profile
        From :meth:`ForcePolicy.profile`.
    components : tuple of int
    n_sigma : float
    path : path, optional
    title : str, optional
        Default names the start state.

    Returns
    -------
    matplotlib.figure.Figure
    """
    k, label = _state_scale(profile.unit)
    fig = _figure((7.0, 2.4 * (len(components) + 1)))
    axes = fig.subplots(len(components) + 1, 1, sharex=True, squeeze=False)[:, 0]
    idx = np.arange(len(profile))
    for phase, colour in _PHASE_COLOURS.items():
        m = profile.phases == phase
        if not m.any():
            continue
        axes[0].plot(idx[m], k * profile.states[m], color=colour, lw=2, label=phase)
        for ax, c in zip(axes[1:], components, strict=False):
            sd = np.sqrt(np.maximum(profile.covariances[m, c, c], 0.0))
            ax.fill_between(
                idx[m],
                profile.forces[m, c] - n_sigma * sd,
                profile.forces[m, c] + n_sigma * sd,
                color=colour,
                alpha=0.25,
                lw=0,
            )
            ax.plot(idx[m], profile.forces[m, c], color=colour, lw=2)
    axes[0].set_ylabel(f"state [{label}]")
    axes[0].legend(loc="best", fontsize="small")
    for ax, c in zip(axes[1:], components, strict=False):
        ax.set_ylabel(f"f{_AXES[c]} [N]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("profile step")
    if title is None:
        title = f"Generalised force profile from {k * profile.states[0]:.1f} {label}"
    fig.suptitle(title)
    return _save(fig, path)
