"""Kinematics figures: skeleton node traces (paper Fig. 4 / 5(d)) and the DIF cost of eq. (3) per
frame. matplotlib with the Agg backend; every function returns the Figure and writes it when
``path`` is given."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["plot_node_traces", "plot_dif", "plot_joint_count"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _project(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two principal directions of all finite points (the view that shows the motion best)."""
    p = points.reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return np.zeros(3), np.eye(3)[:2]
    c = p.mean(axis=0)
    vt = np.linalg.svd(p - c, full_matrices=False)[2]
    return c, vt[:2]


def plot_node_traces(
    traces: ArrayLike,
    edges: ArrayLike | None = None,
    ax=None,
    path: str | os.PathLike[str] | None = None,
    title: str = "Skeleton node traces",
    every: int = 1,
):
    """Fig. 4 / 5(d): each node's trace as a coloured line, the skeleton topology of every
    ``every``-th frame as black dashed lines.

    Parameters
    ----------
    traces : array-like, shape (n_frames, n_tracks, 3)
    edges : array-like, shape (n_edges, 2), optional
        Pairs of track indices joined by a skeleton line (drawn per frame).
    ax : matplotlib Axes, optional
    path : path-like, optional
    title : str
    every : int

    Returns
    -------
    fig : matplotlib Figure
    """
    plt = _pyplot()
    t = np.asarray(traces, dtype=float)
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 5))
    else:
        fig = ax.figure
    c, basis = _project(t)
    uv = (t - c) @ basis.T  # (n_frames, n_tracks, 2)
    if edges is not None:
        for f in range(0, len(t), max(every, 1)):
            for a, b in np.asarray(edges, dtype=int).reshape(-1, 2):
                ax.plot(uv[f, [a, b], 0], uv[f, [a, b], 1], "k--", lw=0.6, alpha=0.6)
    cmap = plt.get_cmap("tab10")
    for j in range(t.shape[1]):
        ax.plot(uv[:, j, 0], uv[:, j, 1], "-", color=cmap(j % 10), lw=1.8, label=f"node {j + 1}")
        ok = np.isfinite(uv[:, j, 0])
        if ok.any():
            k = np.nonzero(ok)[0]
            ax.plot(uv[k[0], j, 0], uv[k[0], j, 1], "o", color=cmap(j % 10), ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("principal direction 1 [m]")
    ax.set_ylabel("principal direction 2 [m]")
    ax.set_title(title)
    if t.shape[1] <= 12:
        ax.legend(fontsize=7, loc="best")
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def plot_dif(
    dif: ArrayLike,
    ax=None,
    path: str | os.PathLike[str] | None = None,
    title: str = "DIF cost, eq. (3)",
):
    """DIF_j per frame (bars), as the paper reads the joint number from its jump.

    Parameters
    ----------
    dif : array-like, shape (n_frames,)

    Returns
    -------
    fig : matplotlib Figure
    """
    plt = _pyplot()
    d = np.asarray(dif, dtype=float).reshape(-1)
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 3))
    else:
        fig = ax.figure
    frames = np.arange(1, len(d) + 1)
    ax.bar(frames, d, color="tab:blue")
    ax.set_xlabel("frame j")
    ax.set_ylabel("DIF_j")
    ax.set_title(title)
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig


def plot_joint_count(
    traces: ArrayLike,
    result,
    edges: ArrayLike | None = None,
    path: str | os.PathLike[str] | None = None,
):
    """Traces and DIF side by side, titled with the decision of
    :func:`artimodel.kinematics.estimate_joint_count`.

    Parameters
    ----------
    traces : array-like, shape (n_frames, n_tracks, 3)
    result : JointCountResult

    Returns
    -------
    fig : matplotlib Figure
    """
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    plot_node_traces(traces, edges=edges, ax=a1)
    plot_dif(result.dif, ax=a2, title=f"DIF, base node {result.base + 1}")
    kind = (
        "multi-joint" if result.n_joints > 1 else ("single joint" if result.n_joints else "rigid")
    )
    fig.suptitle(f"{kind}: {result.n_joints} moving link(s)")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig
