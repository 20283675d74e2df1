"""Paper Fig. 3 (phone arm) and Fig. 5 (car door) panels: object cloud, cutting-plane field,
smoothed field, lines and skeletal points, nodes and topology.

Every panel is a 2-D view of the object in its own principal plane (the two largest principal
axes of the object cloud), so a pipe-like or plate-like object is seen face-on.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["plot_skeleton_panels"]


def _axes_2d(result) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    frame = result.field.scale.frame
    centre = result.field.points.mean(axis=0)
    return frame[:2], centre


def plot_skeleton_panels(
    result,
    out: str | os.PathLike[str] | None = None,
    object_points: NDArray[np.float64] | None = None,
    title: str = "",
    max_arrows: int = 400,
):
    """Draw the five panels of paper Fig. 3 / Fig. 5 for one frame.

    Parameters
    ----------
    result : artimodel.vision.SkeletonResult
    out : path, optional
        PNG to write (the figure is returned either way).
    object_points : ndarray, shape (n_points, 3), optional
        The full object cloud for panel (a) (defaults to the working cloud).
    title : str
    max_arrows : int
        Field arrows drawn at most per panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    E, c = _axes_2d(result)

    def P(x):
        return (np.asarray(x, dtype=float).reshape(-1, 3) - c) @ E.T

    vf = result.field
    W = vf.points
    w2 = P(W)
    full = P(object_points) if object_points is not None else w2
    sk = result.skeleton
    r = vf.scale.radius_m
    rng = np.random.default_rng(0)
    sel = (
        np.arange(len(W)) if len(W) <= max_arrows else rng.choice(len(W), max_arrows, replace=False)
    )
    L = 1.5 * r if not vf.scale.plane_like else 0.15 * r

    fig, axs = plt.subplots(1, 5, figsize=(22, 4.8))
    titles = [
        "(a) object cloud",
        "(b) cutting-plane field",
        "(c) smoothed field",
        "(d) lines and skeletal points",
        "(e) nodes and topology",
    ]
    for ax, t in zip(axs, titles, strict=True):
        ax.set_title(t)
        ax.set_aspect("equal")
        ax.set_xlabel("principal axis 1 [m]")
        ax.scatter(full[:, 0], full[:, 1], s=1, c="0.75", lw=0)
    axs[0].set_ylabel("principal axis 2 [m]")
    axs[0].scatter(full[:, 0], full[:, 1], s=2, c="tab:blue", lw=0)
    for ax, field, col in ((axs[1], vf.directions, "tab:red"), (axs[2], vf.smoothed, "tab:green")):
        d2 = field[sel] @ E.T
        ax.quiver(
            w2[sel, 0],
            w2[sel, 1],
            d2[:, 0] * L,
            d2[:, 1] * L,
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.002,
            color=col,
            headwidth=0,
            headlength=0,
            headaxislength=0,
            pivot="middle",
        )
    ok = np.all(np.isfinite(result.skeletal_points), axis=1) & (result.labels >= 0)
    sp = P(result.skeletal_points[ok])
    cmap = plt.get_cmap("tab10")
    axs[3].scatter(sp[:, 0], sp[:, 1], s=3, c=[cmap(int(k) % 10) for k in result.labels[ok]], lw=0)
    for k, ln in enumerate(result.lines):
        seg = P(ln.segment)
        axs[3].plot(seg[:, 0], seg[:, 1], "-", color=cmap(k % 10), lw=2)
    nodes = P(sk.nodes)
    for a, b in sk.edges:
        axs[4].plot(nodes[[a, b], 0], nodes[[a, b], 1], "k--", lw=1.5)
    for i, (p, kind) in enumerate(zip(nodes, sk.node_kinds, strict=True)):
        axs[4].scatter(
            [p[0]],
            [p[1]],
            s=80,
            marker="o" if kind == "root" else "s",
            color=cmap(i % 10),
            edgecolor="k",
            zorder=3,
        )
        axs[4].annotate(f"{i + 1} {kind}", p, textcoords="offset points", xytext=(6, 6), fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=90)
        plt.close(fig)
    return fig
