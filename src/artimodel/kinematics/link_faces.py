"""Which face of a moving link a camera sees, and the link's thickness (:mod:`.refine`).

A moved reference point whose moved normal turns away from a frame's camera lies on a face the
camera no longer sees; a frame where enough points turn away sees the link's other face (a door
opened past the camera's line of sight), one thickness behind (:func:`_as_seen`). The thickness
is started by a grid search over the frames that see the other face (:func:`_thickness`).

Shapes where the docstrings do not give them: axis ``a`` and point ``o`` shape (3,), states
``s`` shape (n_frames,), points ``pts`` / ``src`` and their normals ``nrm`` shape (n, 3), the
camera position ``eye`` shape (3,), ``eyes`` shape (n_frames, 3), ``frames`` a list of
:class:`.registration._Frame` or None, length n_frames.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..types import JointType
from .registration import _move, _rodrigues

#: A moved reference point is seen edge-on, and left out, when the cosine between its moved normal
#: and the direction to the camera is within this margin of 0; below it the point's face is turned
#: away and the camera sees the link's other face (a door past the camera's line of sight).
VIS_MARGIN = 0.1

#: ... and the camera sees the link's other face there when the cosine is below minus this,
#: in a frame where at least ``FLIP_SHARE`` of the points turn away (a door past the camera's
#: line of sight; fewer are details that hide themselves, which are left out). The other face is
#: then seen at an incidence of acos(-cos): the simulated Kinect loses returns from 70 degrees
#: on and all beyond 82 (cos 0.14), and keeps what it sees in between. Measured on the cabinet
#: door (20 frames, the back face shown from 67 to 82.5 degrees of opening at cosines of 0.07 to
#: 0.38, 20 mm behind the front face): with 0.34 (cos 70 degrees) fewer than a quarter of the
#: points of any noise-free frame turned away that far, no frame was taken to see the other
#: face, the front face was registered onto the back face and the axis came out 25 to 44 mm
#: off (random states 0-2; 0.2 to 1.1 mm now). 0.15 also flagged frames of the
#: Microwave_7236 door seen at grazing incidence (axis 16 and 66 degrees off on 2 of 9 runs);
#: 0.25 does not.
FLIP_MARGIN = 0.25

FLIP_SHARE = 0.25

#: Largest link thickness (distance between a face and the face behind it) searched [m].
MAX_THICKNESS_M = 0.1


def _as_seen(
    jtype: JointType,
    a: NDArray,
    o: NDArray,
    ds: float,
    pts: NDArray,
    nrm: NDArray | None,
    eye: NDArray | None,
    t: float | None,
) -> tuple[NDArray, NDArray | None, NDArray | None, NDArray | None]:
    """Reference points moved by ``ds`` along the joint, as a camera at ``eye`` sees the link.

    A point whose moved normal (``nrm``, oriented towards the reference frame's camera) turns away
    from ``eye`` lies on a face the camera no longer sees; what it sees there is the link's other
    face, ``t`` behind (a door of thickness ``t``): the point is moved there. Points seen edge-on
    (``|cos| <= VIS_MARGIN``) are dropped, and so are the turned-away ones when ``t`` is None.
    Returns the points (shape (n_kept, 3)), their moved
    normals, the kept mask and the flipped mask (over the kept points); without ``eye`` or
    ``nrm``, the moved points and three Nones (no visibility test: the behaviour without a view
    point).
    """
    m = _move(jtype, a, o, ds, pts)
    if eye is None or nrm is None:
        return m, None, None, None
    nk = nrm @ _rodrigues(a, ds).T if jtype is JointType.REVOLUTE else nrm
    v = eye - m
    c = np.einsum("ij,ij->i", nk, v) / np.maximum(np.linalg.norm(v, axis=1), 1e-12)
    flip = c < -FLIP_MARGIN
    if t is None or flip.sum() < FLIP_SHARE * len(c):
        flip[:] = False  # a detail turned away (self-occlusion), not the link's other side
    keep = (c > VIS_MARGIN) | flip
    flip = flip[keep]
    m, nk = m[keep], nk[keep]
    if t and flip.any():
        m[flip] -= t * nk[flip]
    return m, nk, keep, flip


def _thickness(jtype, a, o, s, src, nrm, eyes, frames, ref, voxel, tau) -> tuple[float, NDArray]:
    """The link's thickness behind its reference face, from the frames that see its other face
    (:func:`_as_seen`): the offset (grid of half voxels up to ``MAX_THICKNESS_M``) that brings
    the turned-away points nearest those frames' clouds (trimmed mean), each frame's state
    searched along with it (within 6 degrees or 2 voxels of its current value: those frames'
    states are the least certain ones before the thickness is known). Returns the thickness (0
    when no frame has 10 turned-away points) and the states (changed for those frames only)."""
    sub = src[:: max(1, len(src) // 200)]
    nsub = nrm[:: max(1, len(src) // 200)]
    grid = np.arange(0.0, MAX_THICKNESS_M + 1e-9, 0.5 * voxel)
    rev = jtype is JointType.REVOLUTE
    win = np.radians(np.arange(-6.0, 6.01, 0.5)) if rev else np.arange(-2.0, 2.01, 0.25) * voxel
    costs, best, ks = [], [], []
    for k in range(len(frames)):
        if frames[k] is None or k == ref or not np.isfinite(s[k]):
            continue
        flip0 = _as_seen(jtype, a, o, s[k] - s[ref], sub, nsub, eyes[k], 0.0)[3]
        if flip0 is None or flip0.sum() < 10:
            continue
        ck = np.full((len(grid), len(win)), np.inf)
        for i_g, dg in enumerate(win):
            m, nk, _keep, flip = _as_seen(jtype, a, o, s[k] + dg - s[ref], sub, nsub, eyes[k], 0.0)
            if flip.sum() < 10:
                continue
            for i_t, t in enumerate(grid):
                d = frames[k].tree.query(m[flip] - t * nk[flip], k=1, distance_upper_bound=tau)[0]
                d = np.minimum(d, tau)
                h = max(1, len(d) // 2)
                ck[i_t, i_g] = float(np.mean(np.partition(d, h - 1)[:h]))
        ks.append(k)
        costs.append(ck.min(axis=1))
        best.append(win[np.argmin(ck, axis=1)])
    s = s.copy()
    if not ks:
        return 0.0, s
    tot = np.sum([np.where(np.isfinite(c), c, tau) for c in costs], axis=0)
    i_t = int(np.argmin(tot))
    for k, b in zip(ks, best, strict=True):
        s[k] = s[k] + b[i_t]
    return float(grid[i_t]), s
