"""Skeleton node correspondence across frames: one trace per node (paper Fig. 4 and 5(d)).

Each frame's nodes are assigned to the live tracks by the Hungarian algorithm
(``scipy.optimize.linear_sum_assignment``) on the distance to every track's *predicted* position
(last position plus its last velocity times the frames elapsed, constant-velocity model), with a
gate: a node farther than ``max_distance_m`` from every prediction starts a new track. A track that
finds no node in a frame keeps NaN there and stays alive for ``max_gap`` frames, so a node missing
in
one frame does not break its trace.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from ..errors import KinematicsError

__all__ = ["track_nodes", "default_gate"]


def _check_frames(node_positions) -> list[NDArray[np.float64]]:
    if isinstance(node_positions, np.ndarray) and node_positions.ndim == 3:
        node_positions = list(node_positions)
    if not isinstance(node_positions, (list, tuple)):
        raise KinematicsError(
            "Expected a list of node arrays (one (n_nodes_f, 3) array per frame), got "
            f"{type(node_positions).__name__}"
        )
    frames = []
    for f, nodes in enumerate(node_positions):
        a = np.asarray(nodes, dtype=np.float64)
        if a.size == 0:
            a = a.reshape(0, 3)
        if a.ndim != 2 or a.shape[1] != 3:
            raise KinematicsError(
                f"Expected the nodes of frame {f} with shape (n_nodes, 3), got shape {a.shape}"
            )
        a = a[np.all(np.isfinite(a), axis=1)]
        frames.append(a)
    return frames


def default_gate(frames: list[NDArray[np.float64]]) -> float:
    """Default gate of :func:`track_nodes` [m]: 0.5 x the median distance between a node and its
    nearest neighbour in the same frame (nodes cannot move farther than half their spacing
    between frames without being confused), at least 1 % of the object's extent. Scale-free."""
    nn = []
    ext = []
    for a in frames:
        if len(a) >= 2:
            d = cdist(a, a)
            np.fill_diagonal(d, np.inf)
            nn.append(d.min(axis=1))
            ext.append(np.linalg.norm(np.ptp(a, axis=0)))
    if not nn:
        allp = (
            np.concatenate([a for a in frames if len(a)]) if any(len(a) for a in frames) else None
        )
        if allp is None:
            return 1.0
        return max(float(np.linalg.norm(np.ptp(allp, axis=0))), 1e-3)
    return max(0.5 * float(np.median(np.concatenate(nn))), 0.01 * float(np.median(ext)))


def track_nodes(
    node_positions: list[ArrayLike],
    max_distance_m: float | None = None,
    max_gap: int = 3,
    min_length: int = 1,
) -> NDArray[np.float64]:
    """Correspond skeleton nodes from frame to frame.

    Parameters
    ----------
    node_positions : list of array-like, each shape (n_nodes_f, 3)
        Nodes of every frame, in frame order (the count may change between frames).
    max_distance_m : float, optional
        Gate: largest distance between a track's predicted position and the node assigned to it.
        Default :func:`default_gate`.
    max_gap : int
        Frames a track may miss before it ends.
    min_length : int
        Tracks with fewer observed frames are dropped.

    Returns
    -------
    traces : ndarray, shape (n_frames, n_tracks, 3)
        NaN where a track has no node in that frame. Tracks are ordered by their first frame, then
        by node index there.
    """
    frames = _check_frames(node_positions)
    n_frames = len(frames)
    if n_frames == 0:
        raise KinematicsError("Expected node positions of at least one frame, got none")
    gate = float(max_distance_m) if max_distance_m is not None else default_gate(frames)
    if not gate > 0:
        raise KinematicsError(f"Expected a positive max_distance_m, got {max_distance_m!r}")
    tracks: list[dict] = []  # {"obs": {frame: pos}, "last": pos, "vel": v, "last_f": f}
    for f, nodes in enumerate(frames):
        live = [t for t in tracks if f - t["last_f"] <= max_gap + 1]
        assigned = np.zeros(len(nodes), dtype=bool)
        if live and len(nodes):
            pred = np.array([t["last"] + t["vel"] * (f - t["last_f"]) for t in live])
            cost = cdist(pred, nodes)
            big = gate * 1e3 + 1.0
            c = np.where(cost <= gate, cost, big)
            rows, cols = linear_sum_assignment(c)
            for r, k in zip(rows, cols, strict=True):
                if c[r, k] >= big:
                    continue
                t = live[r]
                gap = f - t["last_f"]
                t["vel"] = (nodes[k] - t["last"]) / gap
                t["last"], t["last_f"] = nodes[k], f
                t["obs"][f] = nodes[k]
                assigned[k] = True
        for k in np.nonzero(~assigned)[0]:
            tracks.append({"obs": {f: nodes[k]}, "last": nodes[k], "vel": np.zeros(3), "last_f": f})
    tracks = [t for t in tracks if len(t["obs"]) >= min_length]
    traces = np.full((n_frames, len(tracks), 3), np.nan)
    for j, t in enumerate(tracks):
        for f, pos in t["obs"].items():
            traces[f, j] = pos
    return traces
