"""Recognition: which stored model does an observed skeleton (and, optionally, the object's cloud)
belong to? (Paper eq. 1: the skeleton S "is used for object recognition".)

A skeleton seen in one frame depends on the object's joint state (a door swings, a phone arm folds)
and on the viewpoint (what is occluded, where the object stands). The descriptor
(:func:`skeleton_descriptor`) keeps what stays put:

- **topology counts**: root nodes, link nodes, lines, the node-degree histogram;
- **relative line lengths**: the lines' lengths sorted and divided by their total (links are rigid,
  so a line keeps its length whatever the joint state), and the same after merging chains of
  nearly collinear lines (a line split in two by a spurious node);
- **absolute size** [m]: the total skeleton length, the longest line, the principal extents of the
  object cloud (a tap is not a car door, although both are one line with two roots);
- **plate or pipe**: ``plane_like``;
- **the main line's elevation**: the angle between the horizontal plane (world z is up) and the
  main line (the longest line of the longest chain of collinear lines). Neither the viewpoint nor
  the object's place changes it, but some joints do (a dishwasher door tilts down, a cabinet door
  stays upright), so a descriptor made from a whole model (:func:`model_descriptor`, what the
  store keeps) holds the elevation *range* the model sweeps over its joint limits, one made from
  a single skeleton a single value; they agree when the ranges overlap.

Extents must be computed the same way for stored models and observations: :func:`principal_extents`
(side lengths of the box with the cloud's second moments) changes smoothly when a near-square
plate's principal axes turn, where ranges along the principal axes jump.

Scoring
-------
:func:`match_terms` turns each difference into a squared z-score (difference / tolerance, the
``TOL_*`` constants), :func:`match_score` adds them into ``D^2`` and returns
``score = exp(-D^2 / 2)`` in (0, 1] (1: identical descriptors):

- sizes as log ratios (skeleton length; the two large extents, with a 2 cm floor); the thickness
  (smallest extent) term is bounded by ``THICKNESS_COST_CAP``, since what a view shows of it (a
  plate's edge, an open drawer's sides) varies; the extents of a multi-line (multi-link) skeleton
  change when it folds, so they count with weight ``MULTI_LINE_EXTENT_WEIGHT`` there;
- line lengths as length-weighted distributions (1-D Wasserstein distance, the smallest over the
  merged / unmerged views); lines shorter than 5 cm or than 10 % of the longest (spurious
  branches) are left out of the lengths, but count in the topology;
- an elevation outside the candidate's range costs ``(gap / TOL_ELEVATION_DEG)^2``;
- each extra or missing root or link node costs ``TOPOLOGY_COST_PER_NODE``; a plate against a pipe
  ``PLANE_MISMATCH_COST``.

Geometric verification (``points=``)
------------------------------------
One frame's skeleton is fragile: a closed dishwasher door segmented down to its top edge looks
like a pipe 9 cm wide, a faucet's lever and deck give a line of another length in every frame.
When the observed object cloud is passed (``recognize(skeleton, models, points=ob.points)``),
every candidate model with a reference cloud (``build_model`` stores one: the cloud of one
frame, labelled by the joint that moves each point) is fitted to it by :func:`geometric_fit`:

- the observation is centred and turned so that its horizontal principal axis lies along x;
  nothing else about where it stands or which way it faces is used, so a rigidly moved frame
  (rotation about the vertical, any shift) gets the same answer;
- hypotheses: the reference cloud posed on a coarse grid of joint states (9 per joint, at most
  25 poses), 12 rotations about the vertical plus the 4 that turn the two principal axes onto
  each other, centroids matched (and shifted towards either end when the observation is much
  shorter or lower than the model: a part of it in view);
- a few iterations of trimmed ICP restricted to a rotation about z and a translation (world z
  is up in both; every hypothesis at once in one k-d tree); the best hypotheses get more
  iterations on the full clouds, then the joint states a pattern search;
- the score: the distances from the observed points to the posed, placed model, each truncated
  at ``GEO_CAP_M``, averaged over the nearest ``GEO_TRIM_SCORE`` of them (what the model does
  not explain; the trimming forgives a few faces that the model's view did not show).

The ``"geometry"`` term is ``((residual_trimmed - GEO_FLOOR_M) / TOL_GEO_M)^2``; the
descriptor's terms are then capped at ``DESCRIPTOR_TERM_CAP`` each and weighted by
``DESCRIPTOR_WEIGHT`` (they break ties between models that explain the cloud equally well).
The model-to-observation distance (:attr:`GeometricFit.coverage_m`) is reported but not scored
(``GEO_COVERAGE_WEIGHT = 0``): it depends on the viewpoint (a model seen from the front against
a frame from the side) and on how much of the object the frame's segmentation kept.

Rejection threshold
-------------------
A best score below :data:`REJECT_BELOW` = 0.01 (``D^2 > 2 ln 100 = 9.2``: e.g. a skeleton 45 %
longer, or both large extents 1.6 times larger) means "none of the stored models";
:func:`best_match` raises :class:`~artimodel.errors.RecognitionError` then. From the skeleton
alone, on the synthetic views of ``tests/system/test_recognition.py`` every true match scored
above 0.02 (1st percentile 0.05) and every object left out of the store was rejected, except the
cabinet door and the dishwasher door (0.5 x 0.7 m and 0.6 x 0.7 m plates), which pass for each
other when the dishwasher is nearly closed.

With ``points=`` the same threshold applies to the combined score. Measured on the standard
suite's objects (``benchmarks/eval_recognition.py``: 10 stored models, 233 frames at random joint
states, seeds 0-2, Kinect and no noise; the constants were chosen on these frames, among many
settings within 0.5 % of the best): the true model ranks first in 98.7 % (99.3 % of the suite's
145 frames; 77 % from the skeleton alone), 99.1 % of the true models score above the threshold
(68 % from the skeleton alone), and an object left out of the store is rejected in 62 % of its
frames (77 % from the skeleton alone): the car door, drawer, microwave, faucet and tall cabinet
always, the cabinet door and the dishwasher door (similar plates), the tap and the phone arm
(small, thin) rarely. The trimmed residual of the true model is 4-13 mm (5th-95th percentile),
of the other models 9 mm (5th percentile) to 30 mm (median).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, RecognitionError
from .geometry import component_labels
from .types import ArticulatedModel, Skeleton
from .validation import check_points

__all__ = [
    "DESCRIPTOR_VERSION",
    "REJECT_BELOW",
    "SkeletonDescriptor",
    "skeleton_descriptor",
    "model_descriptor",
    "principal_extents",
    "assign_lines_to_joints",
    "joint_chain",
    "pose_points",
    "match_terms",
    "match_score",
    "GeometricFit",
    "geometric_fit",
    "Match",
    "rank",
    "recognize",
    "best_match",
    "accept",
]

#: Version of the descriptor layout / computation; stores recompute descriptors of older versions.
DESCRIPTOR_VERSION = 2

#: Best scores below this mean "not one of the stored models" (see the module docstring).
REJECT_BELOW = 0.01

# Tolerances are about 2.5 times the spread measured on synthetic views (partial, noisy clouds,
# 1.5 cm node noise; tests/system/test_recognition.py): log sd 0.02-0.07 for the skeleton
# length, 0.05 for a plate's two large extents, 0.1 for its thickness.

#: Tolerance of the log ratio of the total skeleton lengths: 0.12 ~ 13 %.
TOL_LOG_LENGTH = 0.12
#: Tolerance of the log ratios of the two largest principal extents: 0.15 ~ 16 %.
TOL_LOG_EXTENT = 0.15
#: Tolerance of the log ratio of the smallest extent (thickness, noisiest in a depth image).
TOL_LOG_THICKNESS = 0.30
#: Largest cost of a thickness difference: the smallest extent depends on what the view shows (the
#: edge of a plate, the sides of an open drawer), so it may shift a score but never decide it alone.
THICKNESS_COST_CAP = 4.0
#: Floor added to each extent before the log ratio [m] (Kinect noise is a few millimetres).
EXTENT_FLOOR_M = 0.02
#: Tolerance of the 1-D Wasserstein distance between relative-line-length distributions.
TOL_LINE_SHAPE = 0.10
#: Squared-z cost of each root or link node more or less.
TOPOLOGY_COST_PER_NODE = 0.5
#: Squared-z cost of a plate compared with a pipe.
PLANE_MISMATCH_COST = 4.0
#: Squared-z cost when one skeleton has lines and the other none.
NO_LINES_COST = 25.0
#: Weight of the extent terms when either skeleton has several lines (it may fold).
MULTI_LINE_EXTENT_WEIGHT = 0.25
#: Lines meeting within this angle [deg] at a shared degree-2 node are merged for the "merged" view.
MERGE_ANGLE_DEG = 12.0
#: ... and when their ends are this close [m] (the node between them).
MERGE_GAP_M = 0.04
#: Tolerance of the main line's elevation outside the candidate's range [deg].
TOL_ELEVATION_DEG = 10.0
#: Joint-state samples per joint when a model's elevation range is swept ...
N_ELEVATION_SAMPLES = 9
#: ... and at most this many poses in all (fewer samples per joint for long chains).
MAX_ELEVATION_POSES = 2000
#: A line end this close to a revolute axis [m] (or 15 % of the line's length) lies on it, for
#: :func:`assign_lines_to_joints` without a labelled reference cloud.
ASSIGN_TOUCH_M = 0.03
#: Lines shorter than this [m], or than ``MIN_LINE_FRACTION`` of the longest, are left out of the
#: lengths (spurious branches); they still count in the topology.
MIN_LINE_M = 0.05
MIN_LINE_FRACTION = 0.10
#: Degree-histogram bins: degree 0, 1, 2, 3, 4 or more.
N_DEGREE_BINS = 5


@dataclass(frozen=True)
class SkeletonDescriptor:
    """Viewpoint- and joint-state-invariant summary of a :class:`~artimodel.types.Skeleton`.

    Attributes
    ----------
    n_roots, n_links, n_lines : int
        Topology counts.
    degree_hist : tuple of int, length 5
        Number of nodes of degree 0, 1, 2, 3 and >= 4 in the edge graph.
    line_lengths_rel : tuple of float
        Lengths of the significant lines (at least ``MIN_LINE_M`` and ``MIN_LINE_FRACTION`` of
        the longest), sorted descending, divided by their sum (empty
        without lines).
    merged_lengths_rel : tuple of float
        The same after merging chains of nearly collinear lines that meet end to end.
    total_length : float
        Sum of the significant line lengths [m].
    longest_line : float
        Longest line [m].
    plane_like : bool
        Plate-like (True) or pipe-like (False).
    extent : tuple of float, length 3
        Principal extents of the object cloud, largest first [m]; all zero when unknown.
    elevation_deg : tuple of float, length 2
        ``(lowest, highest)`` angle [deg, 0..90] between the longest line and the horizontal plane:
        one value twice for a single skeleton, the range over the joint limits for a model;
        ``(nan, nan)`` without lines.
    version : int
        :data:`DESCRIPTOR_VERSION` it was computed with.
    """

    n_roots: int
    n_links: int
    n_lines: int
    degree_hist: tuple[int, ...]
    line_lengths_rel: tuple[float, ...]
    merged_lengths_rel: tuple[float, ...]
    total_length: float
    longest_line: float
    plane_like: bool
    extent: tuple[float, float, float]
    elevation_deg: tuple[float, float] = (math.nan, math.nan)
    version: int = DESCRIPTOR_VERSION

    @property
    def has_extent(self) -> bool:
        """Whether the extent is known (not all zero)."""
        return any(e > 0.0 for e in self.extent)

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": self.version,
            "n_roots": self.n_roots,
            "n_links": self.n_links,
            "n_lines": self.n_lines,
            "degree_hist": list(self.degree_hist),
            "line_lengths_rel": list(self.line_lengths_rel),
            "merged_lengths_rel": list(self.merged_lengths_rel),
            "total_length": self.total_length,
            "longest_line": self.longest_line,
            "plane_like": self.plane_like,
            "extent": list(self.extent),
            "elevation_deg": [None if math.isnan(x) else float(x) for x in self.elevation_deg],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SkeletonDescriptor:
        try:
            ext = [float(x) for x in d["extent"]]
            if len(ext) != 3:
                raise ValueError(f"extent has {len(ext)} values, expected 3")
            return cls(
                n_roots=int(d["n_roots"]),
                n_links=int(d["n_links"]),
                n_lines=int(d["n_lines"]),
                degree_hist=tuple(int(x) for x in d["degree_hist"]),
                line_lengths_rel=tuple(float(x) for x in d["line_lengths_rel"]),
                merged_lengths_rel=tuple(float(x) for x in d["merged_lengths_rel"]),
                total_length=float(d["total_length"]),
                longest_line=float(d["longest_line"]),
                plane_like=bool(d["plane_like"]),
                extent=(ext[0], ext[1], ext[2]),
                elevation_deg=tuple(
                    math.nan if x is None else float(x)
                    for x in d.get("elevation_deg", [None, None])
                ),
                version=int(d.get("version", DESCRIPTOR_VERSION)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(
                "Expected a skeleton descriptor dict with fields "
                f"{sorted(cls.__dataclass_fields__)}, "
                f"got {sorted(d) if isinstance(d, dict) else type(d).__name__}: {exc}"
            ) from exc


def _merge_groups(lines: NDArray[np.float64]) -> list[list[int]]:
    """Chains of lines that meet end to end at nearly the same direction (a line split in two).

    Two lines merge when an end of one lies within ``MERGE_GAP_M`` of an end of the other, no third
    line ends there, and their directions away from that point are within ``MERGE_ANGLE_DEG`` of
    opposite (they continue each other).

    Parameters
    ----------
    lines : ndarray, shape (n_lines, 2, 3)

    Returns
    -------
    groups : list of list of int
        Line indices per merged chain (every line in exactly one group).
    """
    n = len(lines)
    joined: list[tuple[int, int]] = []
    if n >= 2:
        flat = lines.reshape(-1, 3)  # end k of line i is row 2 i + k
        close = np.linalg.norm(flat[:, None, :] - flat[None, :, :], axis=2) < MERGE_GAP_M
        cos_max = -math.cos(math.radians(MERGE_ANGLE_DEG))

        def partner_lines(end: int) -> set[int]:
            return {int(b) // 2 for b in np.flatnonzero(close[end]) if b // 2 != end // 2}

        for a in range(2 * n):
            pa = partner_lines(a)
            if len(pa) != 1:
                continue  # a free end, or a junction of three or more lines
            j = pa.pop()
            ends_b = [b for b in (2 * j, 2 * j + 1) if close[a, b]]
            b = ends_b[0]
            if partner_lines(b) != {a // 2}:
                continue
            i = a // 2
            da = lines[i, 1 - a % 2] - lines[i, a % 2]  # from the shared point out along line i
            db = lines[j, 1 - b % 2] - lines[j, b % 2]
            na, nb = np.linalg.norm(da), np.linalg.norm(db)
            if na > 1e-9 and nb > 1e-9 and float(da @ db) / (na * nb) <= cos_max:
                joined.append((i, j))
    groups: dict[int, list[int]] = {}
    for i, g in enumerate(component_labels(n, joined)):
        groups.setdefault(int(g), []).append(i)
    return list(groups.values())


def _main_line(lines: NDArray[np.float64]) -> int:
    """Index of the main line: the longest line of the longest merged chain (-1 without lines)."""
    if not len(lines):
        return -1
    lengths = np.linalg.norm(lines[:, 1] - lines[:, 0], axis=1)
    groups = _merge_groups(lines)
    best = max(groups, key=lambda g: float(lengths[g].sum()))
    return int(best[int(np.argmax(lengths[best]))])


def _relative(lengths: Iterable[float]) -> tuple[float, ...]:
    arr = np.sort(np.asarray(list(lengths), dtype=np.float64))[::-1]
    total = float(arr.sum())
    if total <= 0.0:
        return ()
    return tuple(float(x) for x in arr / total)


def skeleton_descriptor(skeleton: Skeleton) -> SkeletonDescriptor:
    """Compute the invariant descriptor of a skeleton.

    Parameters
    ----------
    skeleton : Skeleton
        Nodes (n_nodes, 3), node_kinds, edges (n_edges, 2), lines (n_lines, 2, 3), plane_like,
        extent (3,), in the world frame (z up; only the longest line's elevation depends on
        the frame, and only on where "up" is).

    Returns
    -------
    descriptor : SkeletonDescriptor
    """
    if not isinstance(skeleton, Skeleton):
        raise InputError(
            f"Expected an artimodel.types.Skeleton, got {type(skeleton).__name__}; build one with "
            "artimodel.vision.extract_skeleton or Skeleton.from_dict"
        )
    lines = np.asarray(skeleton.lines, dtype=np.float64).reshape(-1, 2, 3)
    lengths = np.linalg.norm(lines[:, 1] - lines[:, 0], axis=1)
    keep = lengths > 1e-9
    lines, lengths = lines[keep], lengths[keep]
    n_nodes = len(skeleton.nodes)
    degree = np.zeros(n_nodes, dtype=np.int64)
    edges = skeleton.edges
    if edges.size:
        e = edges[edges[:, 0] != edges[:, 1]]
        np.add.at(degree, e[:, 0], 1)
        np.add.at(degree, e[:, 1], 1)
    hist = np.bincount(np.minimum(degree, N_DEGREE_BINS - 1), minlength=N_DEGREE_BINS)
    ext = np.sort(np.abs(np.asarray(skeleton.extent, dtype=np.float64)))[::-1]
    elev = math.nan if not len(lines) else _elevation_deg(lines[_main_line(lines)])
    merged = np.array([float(lengths[g].sum()) for g in _merge_groups(lines)])
    return SkeletonDescriptor(
        n_roots=int(skeleton.n_roots),
        n_links=int(skeleton.n_links),
        n_lines=int(len(lines)),
        degree_hist=tuple(int(x) for x in hist),
        line_lengths_rel=_relative(_significant(lengths)),
        merged_lengths_rel=_relative(_significant(merged)),
        total_length=float(_significant(lengths).sum()),
        longest_line=float(lengths.max()) if len(lengths) else 0.0,
        plane_like=bool(skeleton.plane_like),
        extent=(float(ext[0]), float(ext[1]), float(ext[2])),
        elevation_deg=(elev, elev),
    )


def _significant(lengths: NDArray[np.float64]) -> NDArray[np.float64]:
    """The lengths of at least ``MIN_LINE_M`` and of ``MIN_LINE_FRACTION`` of the longest."""
    if not len(lengths):
        return lengths
    return lengths[lengths >= max(MIN_LINE_M, MIN_LINE_FRACTION * float(lengths.max()))]


def _elevation_deg(line: NDArray[np.float64]) -> float:
    """Angle [deg, 0..90] between a segment, shape (2, 3), and the horizontal (x-y) plane."""
    d = line[1] - line[0]
    n = float(np.linalg.norm(d))
    return float(math.degrees(math.asin(min(1.0, abs(float(d[2])) / n)))) if n > 0 else math.nan


def principal_extents(points: ArrayLike) -> NDArray[np.float64]:
    """Principal extents of a point cloud: side lengths of the uniform box with its second moments.

    ``extent_i = sqrt(12 * lambda_i)`` for the eigenvalues ``lambda_i`` of the covariance, largest
    first. For a full, uniformly sampled box this is the box's edge lengths; unlike the range along
    the principal axes it changes smoothly when the axes turn (a near-square plate) and ignores
    a few stray points. Use it for ``Skeleton.extent`` of both models and observations.

    Parameters
    ----------
    points : array-like, shape (n_points, 3)

    Returns
    -------
    extent : ndarray, shape (3,)
        Largest first [m].
    """
    pts = check_points(points, "object points", min_points=1)
    cov = np.cov((pts - pts.mean(axis=0)).T, bias=True).reshape(3, 3)
    lam = np.clip(np.linalg.eigvalsh(cov), 0.0, None)[::-1]
    return np.sqrt(12.0 * lam)


def assign_lines_to_joints(model: ArticulatedModel) -> NDArray[np.int64]:
    """Which joint moves each skeleton line of a model (-1: the static base).

    Uses the labelled reference cloud when the model has one (majority label of the reference
    points nearest to five samples along the line); otherwise a single-joint model's lines all
    belong to its joint. With several joints, a line whose end lies on revolute axes (within
    ``ASSIGN_TOUCH_M`` or 15 % of its length) goes to the one of them nearest the base (a link
    runs from its own joint's axis to its children's); any other line to the joint whose axis
    passes nearest to its midpoint. Joint axes are taken at the model's reference state.

    Parameters
    ----------
    model : ArticulatedModel
        With a skeleton.

    Returns
    -------
    joint_of_line : ndarray, shape (n_lines,), int
    """
    if model.skeleton is None:
        return np.zeros(0, dtype=np.int64)
    lines = model.skeleton.lines
    n_lines = len(lines)
    if model.n_joints == 0:
        return np.full(n_lines, -1, dtype=np.int64)
    if (
        model.reference_points is not None
        and model.reference_link is not None
        and len(model.reference_points)
        and np.any(model.reference_link >= 0)
    ):
        from scipy.spatial import cKDTree

        tree = cKDTree(model.reference_points)
        t = np.linspace(0.1, 0.9, 5)
        out = np.empty(n_lines, dtype=np.int64)
        for i, (a, b) in enumerate(lines):
            _, idx = tree.query(a + t[:, None] * (b - a))
            labels = model.reference_link[np.atleast_1d(idx)]
            vals, counts = np.unique(labels, return_counts=True)
            out[i] = int(vals[np.argmax(counts)])
        return np.clip(out, -1, model.n_joints - 1)
    if model.n_joints == 1:
        return np.zeros(n_lines, dtype=np.int64)
    depth = [_depth(model, j) for j in range(model.n_joints)]
    ref = _reference_state(model)
    # joint axes at the reference configuration (where the skeleton is): moved by their parents
    axes_ref = []
    for j in model.joints:
        o, tip = _from_zero(model, np.array([j.origin, j.origin + j.axis]), j.parent, ref)
        axes_ref.append((o, tip - o))

    def dist(p: NDArray[np.float64], j: int) -> float:
        origin, axis = axes_ref[j]
        rel = p - origin
        if model.joints[j].type.value == "revolute":
            rel = rel - (rel @ axis) * axis
        return float(np.linalg.norm(rel))

    out = np.empty(n_lines, dtype=np.int64)
    for i, (a, b) in enumerate(lines):
        tol = max(ASSIGN_TOUCH_M, 0.15 * float(np.linalg.norm(b - a)))
        revolute = [j for j in range(model.n_joints) if model.joints[j].type.value == "revolute"]
        touched = [j for j in revolute if min(dist(a, j), dist(b, j)) < tol]
        if touched:  # a link runs from its own joint's axis to its children's
            out[i] = min(touched, key=lambda j: (depth[j], min(dist(a, j), dist(b, j))))
        else:
            mid = 0.5 * (a + b)
            out[i] = min(range(model.n_joints), key=lambda j: (dist(mid, j), depth[j]))
    return out


def _depth(model: ArticulatedModel, j: int) -> int:
    d, seen = 0, set()
    while model.joints[j].parent >= 0:
        if j in seen or model.joints[j].parent >= model.n_joints:
            raise InputError(
                f"Expected joint parents to form a tree over {model.n_joints} joints, got parent "
                f"{model.joints[j].parent} of joint {j} (a cycle or an index out of range)"
            )
        seen.add(j)
        j = model.joints[j].parent
        d += 1
    return d


def joint_chain(model: ArticulatedModel, joint: int) -> list[int]:
    """Joint indices from ``joint`` up to the base (``joint`` first); empty for -1."""
    _depth(model, joint) if joint >= 0 else None
    out = []
    while joint >= 0:
        out.append(joint)
        joint = model.joints[joint].parent
    return out


def pose_points(
    model: ArticulatedModel, points: ArrayLike, joint: int, states: ArrayLike
) -> NDArray[np.float64]:
    """Move points of the link carried by ``joint`` from the model's reference configuration to
    joint ``states``.

    Joint axes and origins are those of the all-zero configuration; the points are given at
    ``model.reference_state`` (zeros when None).

    Parameters
    ----------
    model : ArticulatedModel
    points : array-like, shape (n_points, 3)
    joint : int
        Joint that moves the points (-1: static).
    states : array-like, shape (n_joints,)

    Returns
    -------
    moved : ndarray, shape (n_points, 3)
    """
    from .geometry import move_along_joint

    pts = check_points(points)
    q = _check_states(model, states)
    ref = _reference_state(model)
    for j in reversed(joint_chain(model, joint)):  # back to the zero configuration, base first
        pts = move_along_joint(model.joints[j], pts, -ref[j])
    return _from_zero(model, pts, joint, q)


def _reference_state(model: ArticulatedModel) -> NDArray[np.float64]:
    if model.reference_state is None:
        return np.zeros(model.n_joints)
    return _check_states(model, model.reference_state, "reference_state")


def _check_states(model: ArticulatedModel, states: ArrayLike, what: str = "joint states"):
    q = np.asarray(states, dtype=np.float64).reshape(-1)
    if q.shape != (model.n_joints,):
        raise InputError(f"Expected {model.n_joints} {what}, got {q.shape[0]}")
    return q


def _from_zero(
    model: ArticulatedModel, points: NDArray[np.float64], joint: int, states: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Points of the link carried by ``joint``, given at the zero configuration, at ``states``."""
    from .geometry import move_along_joint

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    for j in joint_chain(model, joint):  # tip first
        pts = move_along_joint(model.joints[j], pts, states[j])
    return pts


def model_descriptor(
    model: ArticulatedModel, n_samples: int = N_ELEVATION_SAMPLES
) -> SkeletonDescriptor:
    """Descriptor of a model's skeleton with the main-line elevation range over its joint limits.

    Parameters
    ----------
    model : ArticulatedModel
        With a skeleton (at ``model.reference_state``).
    n_samples : int
        Joint states per joint on the grid from lower to upper limit (the grid is over the joints
        that move the longest line).

    Returns
    -------
    descriptor : SkeletonDescriptor
    """
    if model.skeleton is None:
        raise InputError(f"Expected a model with a skeleton, got {model.name!r} without one")
    desc = skeleton_descriptor(model.skeleton)
    lines = model.skeleton.lines
    if not len(lines) or model.n_joints == 0:
        return desc
    main = _main_line(lines)
    joint = int(assign_lines_to_joints(model)[main])
    chain = joint_chain(model, joint)
    if not chain:
        return desc
    ref = _reference_state(model)
    n = max(2, min(n_samples, int(MAX_ELEVATION_POSES ** (1.0 / len(chain)))))
    grids = [np.linspace(model.joints[j].lower, model.joints[j].upper, n) for j in chain]
    elev = [desc.elevation_deg[0]]
    for combo in itertools.product(*grids):
        q = ref.copy()
        q[chain] = combo
        elev.append(_elevation_deg(pose_points(model, lines[main], joint, q)))
    return dataclasses.replace(desc, elevation_deg=(float(min(elev)), float(max(elev))))


DescriptorLike = Union[Skeleton, SkeletonDescriptor, ArticulatedModel]  # noqa: UP007 (py3.10 alias)


def _as_descriptor(x: DescriptorLike, what: str) -> SkeletonDescriptor:
    if isinstance(x, SkeletonDescriptor):
        return x
    if isinstance(x, Skeleton):
        return skeleton_descriptor(x)
    if isinstance(x, ArticulatedModel):
        if x.skeleton is None:
            raise InputError(f"Expected {what} with a skeleton, got model {x.name!r} without one")
        return model_descriptor(x)
    raise InputError(
        f"Expected {what} as a Skeleton, SkeletonDescriptor or ArticulatedModel, got "
        f"{type(x).__name__}"
    )


def _weighted_wasserstein(a: Sequence[float], b: Sequence[float]) -> float:
    """1-D Wasserstein distance between the length-weighted distributions of relative lengths.

    A skeleton without lines of positive length has no distribution: two such skeletons are at
    distance 0, one such and one with lines at 1 (relative lengths lie in [0, 1]).
    """
    from scipy.stats import wasserstein_distance

    empty_a, empty_b = not len(a) or sum(a) <= 0, not len(b) or sum(b) <= 0
    if empty_a or empty_b:
        return 0.0 if empty_a and empty_b else 1.0
    return float(wasserstein_distance(a, b, u_weights=a, v_weights=b))


def _log_ratio(x: float, y: float, floor: float) -> float:
    return math.log((x + floor) / (y + floor))


def match_terms(a: DescriptorLike, b: DescriptorLike) -> dict[str, float]:
    """Squared z-scores of the differences between two skeletons, by feature.

    Parameters
    ----------
    a, b : Skeleton or SkeletonDescriptor or ArticulatedModel

    Returns
    -------
    terms : dict of str to float
        ``"total_length"``, ``"line_shape"``, ``"extent"``, ``"elevation"``, ``"topology"``,
        ``"plane_like"``; each >= 0, 0 when equal. Their sum is ``D^2`` of :func:`match_score`.
    """
    da, db = _as_descriptor(a, "a skeleton"), _as_descriptor(b, "a skeleton")
    terms: dict[str, float] = {}
    if da.n_lines and db.n_lines:
        floor = 0.01
        terms["total_length"] = (
            _log_ratio(da.total_length, db.total_length, floor) / TOL_LOG_LENGTH
        ) ** 2
        shape = min(
            _weighted_wasserstein(x, y)
            for x in (da.line_lengths_rel, da.merged_lengths_rel)
            for y in (db.line_lengths_rel, db.merged_lengths_rel)
        )
        terms["line_shape"] = (shape / TOL_LINE_SHAPE) ** 2
    else:
        terms["total_length"] = 0.0 if da.n_lines == db.n_lines else NO_LINES_COST
        terms["line_shape"] = 0.0
    if da.has_extent and db.has_extent:
        ext = sum(
            (_log_ratio(x, y, EXTENT_FLOOR_M) / TOL_LOG_EXTENT) ** 2
            for x, y in zip(da.extent[:2], db.extent[:2], strict=True)
        )
        z2 = (_log_ratio(da.extent[2], db.extent[2], EXTENT_FLOOR_M) / TOL_LOG_THICKNESS) ** 2
        ext += THICKNESS_COST_CAP * z2 / (THICKNESS_COST_CAP + z2)  # bounded: see the docstring
        if max(da.n_lines, db.n_lines) > 1:
            ext *= MULTI_LINE_EXTENT_WEIGHT
        terms["extent"] = float(ext)
    else:
        terms["extent"] = 0.0
    ea, eb = da.elevation_deg, db.elevation_deg
    if not any(math.isnan(x) for x in (*ea, *eb)):
        gap = max(0.0, ea[0] - eb[1], eb[0] - ea[1])
        terms["elevation"] = (gap / TOL_ELEVATION_DEG) ** 2
    else:
        terms["elevation"] = 0.0
    terms["topology"] = TOPOLOGY_COST_PER_NODE * (
        abs(da.n_roots - db.n_roots) + abs(da.n_links - db.n_links)
    )
    terms["plane_like"] = 0.0 if da.plane_like == db.plane_like else PLANE_MISMATCH_COST
    return terms


def match_score(a: DescriptorLike, b: DescriptorLike) -> float:
    """Similarity of two skeletons, ``exp(-D^2 / 2)`` in (0, 1] (see :func:`match_terms`)."""
    return float(math.exp(-0.5 * sum(match_terms(a, b).values())))


# ------------------------------------------------------------------ geometric verification


@dataclass(frozen=True)
class GeometricFit:
    """How well a model's reference cloud, posed and placed, explains an observed object cloud.

    Found by :func:`geometric_fit`: over the model's joint states and the rigid motions that keep
    "up" up (a rotation about the vertical and a translation), the trimmed nearest-neighbour
    distances between the observed cloud and the model's moved reference cloud.

    Attributes
    ----------
    residual_m : float
        Mean distance [m] from the observed points (``GEO_EVAL_OBSERVED`` of them) to the posed,
        placed model's reference points, each truncated at ``GEO_CAP_M``: what the model does
        not explain.
    coverage_m : float
        The same from the model's points to the observation: the model's parts the observation
        lacks (depends on the viewpoint and the segmentation; not scored by default).
    explained, covered : float
        Fractions of the observed / model points within ``GEO_INLIER_M`` of the other cloud.
    residual_trimmed_m : float
        Mean of the nearest ``GEO_TRIM_SCORE`` of the truncated observed -> model distances.
    icp_residual_m : float
        The ICP's own cost (trimmed mean over ``GEO_MAX_OBSERVED`` points).
    state : ndarray, shape (n_joints,)
        Joint states (model convention) of the best fit.
    yaw_rad : float
        Rotation about world z of the observation onto the model.
    translation : ndarray, shape (3,)
        Then this translation [m]: ``model ~ Rz(yaw) @ observed + translation``.
    """

    residual_m: float
    coverage_m: float
    explained: float
    covered: float
    residual_trimmed_m: float
    icp_residual_m: float
    state: NDArray[np.float64]
    yaw_rad: float
    translation: NDArray[np.float64]

    @property
    def cost(self) -> float:
        """Squared z-score of the fit, the ``"geometry"`` term of :func:`rank`:
        ``((residual_trimmed - GEO_FLOOR_M) / TOL_GEO_M)^2 + GEO_COVERAGE_WEIGHT * ((coverage -
        GEO_FLOOR_M) / TOL_GEO_M)^2`` (distances below the floor count as 0)."""
        r = max(0.0, self.residual_trimmed_m - GEO_FLOOR_M) / TOL_GEO_M
        c = max(0.0, self.coverage_m - GEO_FLOOR_M) / TOL_GEO_M
        return float(r * r + GEO_COVERAGE_WEIGHT * c * c)


#: Observed points used by :func:`geometric_fit` in the ICP (a random subset, fixed seed), ...
GEO_MAX_OBSERVED = 400
#: ... reference points at most (all of them as ``build_model`` stores them: 3000) ...
GEO_MAX_REFERENCE = 3000
#: ... and a subset of both for the coarse search.
GEO_MAX_MODEL = 600
GEO_COARSE_POINTS = 60
#: The state grid covers the joint limits widened by this fraction of their span on each side.
GEO_LIMIT_MARGIN = 0.1
#: Rotation hypotheses about the vertical in the coarse search (evenly spaced, starting at the
#: observation's horizontal principal axis; a multiple of 2 so the axis' sign does not matter).
GEO_N_YAW = 12
#: ... and, when the observation is shorter than the model by more than twice this [m], also
#: shifted towards either end of the model.
GEO_SHIFT_MIN_M = 0.05
#: Joint-state grid per joint in the coarse search (over the limits widened by 10 %) ...
GEO_GRID = 9
#: ... and at most this many grid poses in all.
GEO_MAX_POSES = 25
#: ICP iterations of the coarse search and of the refinement.
GEO_COARSE_ITERS = 4
GEO_FINE_ITERS = 8
#: Coarse hypotheses refined.
GEO_N_REFINE = 4
#: Fractions of the nearest distances kept (observed -> model, model -> observed): an
#: observation shows part of the object, and the model was seen from one view.
GEO_TRIM_OBSERVED = 0.8
GEO_TRIM_MODEL = 0.6
#: Distances below this [m] are noise (depth noise, the reference cloud's voxel spacing).
GEO_FLOOR_M = 0.004
#: Observed points of the final scores; distances are truncated at ``GEO_CAP_M`` [m]; a point is
#: explained / covered within ``GEO_INLIER_M`` [m].
GEO_EVAL_OBSERVED = 4000
#: Fraction of the observed points' (truncated) distances kept in ``residual_trimmed_m``.
GEO_TRIM_SCORE = 0.9
GEO_CAP_M = 0.05
GEO_INLIER_M = 0.015
#: Tolerance of the excess trimmed distance [m].
TOL_GEO_M = 0.005
#: Weight of the residual's complement, the coverage (model -> observation), in the cost.
GEO_COVERAGE_WEIGHT = 0.0
#: With the geometric verification, each descriptor term is capped at this (a partial view,
#: e.g. a closed dishwasher door segmented down to its top edge, wrecks the extents and the
#: plate / pipe decision; the cloud's fit then decides) and weighted by ``DESCRIPTOR_WEIGHT``.
DESCRIPTOR_TERM_CAP = 12.0
DESCRIPTOR_WEIGHT = 0.2
#: Geometry term of a candidate that cannot be verified (a descriptor or a model without a
#: reference cloud).
GEO_UNVERIFIED_COST = 2.0

_PREPARED: dict[int, tuple[ArticulatedModel, Any]] = {}


def _has_reference(model: Any) -> bool:
    return (
        isinstance(model, ArticulatedModel)
        and model.reference_points is not None
        and len(model.reference_points) >= 10
    )


def _pose_reference(model: ArticulatedModel, pts, lab, q) -> NDArray[np.float64]:
    """Reference points labelled by link (``reference_link``), moved to joint states ``q``."""
    from .kinematics.state import pose_points as pose_labelled_points

    return pose_labelled_points(model.joints, pts, lab, _reference_state(model), q)


#: Offset [m] along a 4th coordinate that keeps the posed clouds of one k-d tree apart.
_POSE_SEPARATION_M = 1.0e4


class _PoseSet:
    """Several posed copies of a cloud in one k-d tree (a 4th coordinate holds the pose index),
    so that ICP runs for every (pose, rotation) hypothesis with one query per iteration."""

    def __init__(self, clouds: list[NDArray[np.float64]]) -> None:
        from scipy.spatial import cKDTree

        self.points = np.concatenate(clouds)
        self.pose = np.repeat(np.arange(len(clouds)), [len(c) for c in clouds])
        self.tree = cKDTree(np.column_stack([self.points, _POSE_SEPARATION_M * self.pose]))

    def query(self, X: NDArray[np.float64], pose: NDArray[np.int64], cap: float):
        """Nearest points of pose ``pose[k]`` to ``X[k]``, shape (K, n, 3).

        Returns
        -------
        d : ndarray, shape (K, n)
            Distances, ``cap`` beyond it.
        matched : ndarray, shape (K, n, 3)
        """
        K, n, _ = X.shape
        q = np.concatenate(
            [X, np.broadcast_to((_POSE_SEPARATION_M * pose)[:, None, None], (K, n, 1))], axis=2
        )
        d, idx = self.tree.query(q.reshape(-1, 4), distance_upper_bound=cap)
        idx = np.minimum(idx, len(self.points) - 1)
        return np.minimum(d, cap).reshape(K, n), self.points[idx].reshape(K, n, 3)


def _prepared(model: ArticulatedModel):
    """The reference cloud, the coarse state grid and the posed clouds at its poses, full and
    subsampled, in :class:`_PoseSet` trees (cached per model object)."""
    hit = _PREPARED.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    n_j = model.n_joints
    full = np.asarray(model.reference_points, dtype=np.float64)
    full_lab = np.clip(np.asarray(model.reference_link, dtype=np.int64), -1, n_j - 1)
    if len(full) > GEO_MAX_REFERENCE:
        keep = np.sort(np.random.default_rng(0).choice(len(full), GEO_MAX_REFERENCE, False))
        full, full_lab = full[keep], full_lab[keep]
    sub = np.arange(len(full))
    if len(full) > GEO_MAX_MODEL:
        sub = np.sort(np.random.default_rng(1).choice(len(full), GEO_MAX_MODEL, replace=False))
    spans = []
    for jt in model.joints:
        lo, hi = float(jt.lower), float(jt.upper)
        if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
            lo, hi = 0.0, 0.0
        w = GEO_LIMIT_MARGIN * (hi - lo)
        spans.append((lo - w, hi + w))
    n = max(2, min(GEO_GRID, int(GEO_MAX_POSES ** (1.0 / max(n_j, 1)))))
    grids = [np.linspace(a, b, n) if b > a else np.array([a]) for a, b in spans]
    states = [np.array(c) for c in itertools.product(*grids)] if n_j else [np.zeros(0)]
    posed = [_pose_reference(model, full, full_lab, q) if n_j else full.copy() for q in states]
    axes = np.array([_principal_yaw(p) for p in posed])
    data = {
        "points": full,
        "link": full_lab,
        "spans": spans,
        "steps": np.array([(g[1] - g[0]) if len(g) > 1 else 0.0 for g in grids]),
        "states": states,
        "centres": np.array([p[sub].mean(axis=0) for p in posed]),
        "axes": axes,
        "lengths": np.array([_length_along(p, yaw) for p, yaw in zip(posed, axes, strict=True)]),
        "heights": np.array([math.sqrt(12.0 * float(np.var(p[:, 2]))) for p in posed]),
        "coarse": _PoseSet([p[sub] for p in posed]),
        "full": _PoseSet(posed),
    }
    if len(_PREPARED) > 64:
        _PREPARED.clear()
    _PREPARED[id(model)] = (model, data)
    return data


def _principal_yaw(points: NDArray[np.float64]) -> float:
    """Angle [rad] of the horizontal principal axis of a cloud (modulo pi)."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    w, v = np.linalg.eigh(xy.T @ xy)
    major = v[:, int(np.argmax(w))]
    return math.atan2(float(major[1]), float(major[0]))


def _length_along(points: NDArray[np.float64], yaw: float) -> float:
    """Principal extent ``sqrt(12 var)`` of a cloud along the horizontal direction ``yaw``."""
    u = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return math.sqrt(12.0 * float(np.var(points @ u)))


def _rot_z(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(np.shape(theta) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def _trimmed_mean(d: NDArray[np.float64], keep: float) -> NDArray[np.float64]:
    """Mean of the ``keep`` fraction of smallest values along the last axis."""
    k = max(1, int(round(keep * d.shape[-1])))
    return np.partition(d, k - 1, axis=-1)[..., :k].mean(axis=-1)


def _icp_yaw(obs, poses: _PoseSet, pose, theta, trans, iters: int, keep: float, cap: float):
    """Trimmed rigid ICP with rotation about z only, for K hypotheses at once.

    Parameters
    ----------
    obs : ndarray, shape (n, 3)
        Observed points, moved by ``x -> Rz(theta_k) x + trans_k`` onto pose ``pose[k]``.
    poses : _PoseSet
    pose : ndarray, shape (K,), int
    theta : ndarray, shape (K,)
    trans : ndarray, shape (K, 3)
    iters : int
    keep : float
        Fraction of the nearest correspondences used in each update and in the cost.
    cap : float
        Distances are looked up to this bound [m] (and count as ``cap`` beyond it).

    Returns
    -------
    theta, trans, cost : ndarrays, shapes (K,), (K, 3), (K,)
        Cost: trimmed mean observed -> model distance after the last update.
    """
    K, n = len(theta), len(obs)
    k_keep = max(3, int(round(keep * n)))
    rows = np.arange(K)[:, None]
    for it in range(iters + 1):
        X = np.einsum("kij,nj->kni", _rot_z(theta), obs) + trans[:, None, :]
        d, matched = poses.query(X, pose, cap)
        if it == iters:
            break
        order = np.argpartition(d, k_keep - 1, axis=1)[:, :k_keep]
        A, B = obs[order], matched[rows, order]  # (K, k, 3): observed and matched model points
        w = (d[rows, order] < cap).astype(np.float64)  # no neighbour within the cap: no pull
        n_w = w.sum(axis=1)
        ok = n_w >= 3
        n_w = np.maximum(n_w, 1.0)[:, None]
        ca = np.einsum("kn,kni->ki", w, A) / n_w
        cb = np.einsum("kn,kni->ki", w, B) / n_w
        a, b = A[..., :2] - ca[:, None, :2], B[..., :2] - cb[:, None, :2]
        cross = np.einsum("kn,kn->k", w, a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0])
        dot = np.einsum("kn,kn->k", w, (a * b).sum(axis=2))
        new_theta = np.arctan2(cross, dot)
        new_trans = cb - np.einsum("kij,kj->ki", _rot_z(new_theta), ca)
        theta = np.where(ok, new_theta, theta)
        trans = np.where(ok[:, None], new_trans, trans)
    return theta, trans, _trimmed_mean(d, keep)


def _observed_subset(points: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    if len(points) <= n:
        return points
    # indices depend only on the number of points: a rigidly moved cloud gives the same subset
    idx = np.random.default_rng(0).choice(len(points), n, replace=False)
    return points[np.sort(idx)]


def geometric_fit(model: ArticulatedModel, points: ArrayLike) -> GeometricFit:
    """Fit a model's reference cloud to an observed object cloud over joint states and placement.

    The observation is centred and turned so that its horizontal principal axis lies along x
    (so the result does not depend on where the object stands or which way it faces); then, for
    every pose of a coarse joint-state grid and ``GEO_N_YAW`` rotations about the vertical, a
    few iterations of trimmed ICP (rotation about z and translation only: world z is up in both)
    align it to the posed reference cloud; the best ``GEO_N_REFINE`` hypotheses are refined
    (more ICP iterations, then the joint states by coordinate search at half and quarter grid
    steps).

    Parameters
    ----------
    model : ArticulatedModel
        With ``reference_points`` (and ``reference_link``, ``reference_state``), as built by
        :func:`artimodel.pipeline.build_model`.
    points : array-like, shape (n_points, 3)
        The observed object's points, world frame (z up).

    Returns
    -------
    fit : GeometricFit
        In the caller's world frame (the canonicalisation is undone).
    """
    from scipy.spatial import cKDTree

    if not _has_reference(model):
        raise InputError(
            f"Expected a model with a reference cloud (reference_points), got "
            f"{getattr(model, 'name', type(model).__name__)!r} without one; build it with "
            "artimodel.pipeline.build_model"
        )
    pts = check_points(points, "observed points", min_points=10)
    data = _prepared(model)
    obs = _observed_subset(pts, GEO_MAX_OBSERVED)
    # canonical frame of the observation: centroid at 0, horizontal principal axis along x
    c = obs.mean(axis=0)
    phi = -_principal_yaw(obs)
    R0 = _rot_z(np.array(phi))
    obs_c = (obs - c) @ R0.T
    coarse = obs_c[:: max(1, len(obs_c) // GEO_COARSE_POINTS)]
    # coarse: every grid pose x GEO_N_YAW rotations, centroids matched
    # (and the 4 rotations that turn the observation's principal axis onto each pose's)
    # When the observation is much shorter than the model along the model's horizontal principal
    # axis or the vertical (a part of it segmented, or in view), it may lie at either end:
    # centroids matched, and shifted by half the difference each way.
    n_pose = len(data["states"])
    n_yaw = GEO_N_YAW + 4
    uniform = 2.0 * math.pi * np.arange(GEO_N_YAW) / GEO_N_YAW
    length_obs = _length_along(coarse, 0.0)
    height_obs = math.sqrt(12.0 * float(np.var(coarse[:, 2])))
    pose, theta, trans = [], [], []
    for g in range(n_pose):
        th_g = np.concatenate([uniform, data["axes"][g] + 0.5 * math.pi * np.arange(4)])
        u = np.array([math.cos(data["axes"][g]), math.sin(data["axes"][g]), 0.0])
        shifts = [np.zeros(3)]
        gap = 0.5 * (data["lengths"][g] - length_obs)
        if gap > GEO_SHIFT_MIN_M:
            shifts += [-gap * u, gap * u]
        gap = 0.5 * (data["heights"][g] - height_obs)
        if gap > GEO_SHIFT_MIN_M:
            shifts += [np.array([0.0, 0.0, -gap]), np.array([0.0, 0.0, gap])]
        for sh in shifts:
            pose.append(np.full(n_yaw, g))
            theta.append(th_g)
            trans.append(np.repeat((data["centres"][g] + sh)[None], n_yaw, axis=0))
    pose, theta = np.concatenate(pose), np.concatenate(theta)
    trans = np.concatenate(trans) - np.einsum("kij,j->ki", _rot_z(theta), coarse.mean(axis=0))
    theta, trans, cost = _icp_yaw(
        coarse, data["coarse"], pose, theta, trans, GEO_COARSE_ITERS, GEO_TRIM_OBSERVED, 0.15
    )
    top = np.argsort(cost, kind="stable")[:GEO_N_REFINE]
    theta, trans, cost = _icp_yaw(
        obs_c,
        data["full"],
        pose[top],
        theta[top],
        trans[top],
        GEO_FINE_ITERS,
        GEO_TRIM_OBSERVED,
        GEO_CAP_M,
    )
    k = int(np.argmin(cost))
    q = np.array(data["states"][pose[top][k]], dtype=np.float64)
    th, tr, best_cost = float(theta[k]), trans[k], float(cost[k])
    # joint states: pattern search around the best grid pose (half, quarter, eighth steps)
    steps = data["steps"]
    for frac in (0.5, 0.25, 0.125):
        trials = [
            q + sign * frac * steps[jj] * np.eye(len(q))[jj]
            for jj in range(len(q))
            if steps[jj] > 0
            for sign in (-1.0, 1.0)
        ]
        if not trials:
            break
        trial_set = _PoseSet(
            [_pose_reference(model, data["points"], data["link"], t) for t in trials]
        )
        K = len(trials)
        th2, tr2, c2 = _icp_yaw(
            obs_c,
            trial_set,
            np.arange(K),
            np.full(K, th),
            np.repeat(tr[None], K, axis=0),
            GEO_COARSE_ITERS,
            GEO_TRIM_OBSERVED,
            GEO_CAP_M,
        )
        b = int(np.argmin(c2))
        if c2[b] < best_cost:
            q, th, tr, best_cost = trials[b], float(th2[b]), tr2[b], float(c2[b])
    cost = best_cost
    # the scores on dense clouds: every reference point posed, a large subset of the observation
    dense_obs = (_observed_subset(pts, GEO_EVAL_OBSERVED) - c) @ R0.T
    posed_full = _pose_reference(model, data["points"], data["link"], q)
    Rb = _rot_z(np.array(th))
    obs_in_model = dense_obs @ Rb.T + tr
    d_fwd, _ = cKDTree(posed_full).query(obs_in_model, distance_upper_bound=GEO_CAP_M)
    d_back, _ = cKDTree(obs_in_model).query(posed_full, distance_upper_bound=GEO_CAP_M)
    d_fwd, d_back = np.minimum(d_fwd, GEO_CAP_M), np.minimum(d_back, GEO_CAP_M)
    # undo the canonicalisation: model ~ Rb (R0 (x - c)) + tr = Rz(th + phi) x + (tr - Rb R0 c)
    R_tot = Rb @ R0
    return GeometricFit(
        residual_m=float(d_fwd.mean()),
        residual_trimmed_m=float(_trimmed_mean(d_fwd, GEO_TRIM_SCORE)),
        coverage_m=float(d_back.mean()),
        explained=float(np.mean(d_fwd < GEO_INLIER_M)),
        covered=float(np.mean(d_back < GEO_INLIER_M)),
        icp_residual_m=float(cost),
        state=np.asarray(q, dtype=np.float64),
        yaw_rad=float(math.remainder(th + phi, 2 * math.pi)),
        translation=np.asarray(tr - R_tot @ c, dtype=np.float64),
    )


# ------------------------------------------------------------------------------ ranking


@dataclass(frozen=True)
class Match:
    """One candidate's score against an observation (:func:`rank`).

    Attributes
    ----------
    name : str
    score : float
        ``exp(-D^2 / 2)`` with ``D^2`` the sum of ``terms``.
    terms : dict of str to float
        The squared z-scores of :func:`match_terms`, plus ``"geometry"`` when the observed cloud
        was given (:attr:`GeometricFit.cost`, or ``GEO_UNVERIFIED_COST`` for a candidate without
        a reference cloud).
    fit : GeometricFit or None
        The geometric verification, when it ran for this candidate.
    """

    name: str
    score: float
    terms: dict[str, float]
    fit: GeometricFit | None = None


def _candidate_pairs(candidates) -> list[tuple[str, Any]]:
    out = []
    for item in candidates:
        try:
            name, ref = item
        except (TypeError, ValueError):
            raise InputError(
                f"Expected candidates as (name, skeleton or descriptor) pairs, got {item!r:.80}"
            ) from None
        out.append((str(name), ref))
    return out


def rank(
    skeleton: DescriptorLike,
    candidates: Iterable[tuple[str, DescriptorLike]],
    points: ArrayLike | None = None,
) -> list[Match]:
    """Score an observation against every candidate, best first, with the terms of each score.

    Parameters
    ----------
    skeleton : Skeleton or SkeletonDescriptor
        The observation's skeleton (one frame, any joint state, any viewpoint).
    candidates : iterable of (str, Skeleton or SkeletonDescriptor or ArticulatedModel)
    points : array-like, shape (n_points, 3), optional
        The observed object's cloud in the world frame (``FrameObservation.points``). When
        given, candidates that are models with a reference cloud are verified geometrically
        (:func:`geometric_fit`); the fit's cost joins the score as the ``"geometry"`` term and
        the descriptor's terms are capped and weighted (``DESCRIPTOR_TERM_CAP``,
        ``DESCRIPTOR_WEIGHT``). Candidates without a reference cloud get
        ``GEO_UNVERIFIED_COST``.

    Returns
    -------
    matches : list of Match
        Best first (ties by name).
    """
    query = _as_descriptor(skeleton, "the observed skeleton")
    pairs = _candidate_pairs(candidates)
    terms = [match_terms(query, _as_descriptor(ref, f"candidate {name!r}")) for name, ref in pairs]
    fits: list[GeometricFit | None] = [None] * len(pairs)
    if points is not None:
        pts = check_points(points, "observed points")
        for k, (_name, ref) in enumerate(pairs):
            if len(pts) >= 10 and _has_reference(ref):
                fits[k] = geometric_fit(ref, pts)
        for k, t in enumerate(terms):
            for key in t:
                t[key] = DESCRIPTOR_WEIGHT * min(t[key], DESCRIPTOR_TERM_CAP)
            t["geometry"] = GEO_UNVERIFIED_COST if fits[k] is None else fits[k].cost
    out = [
        Match(name, float(math.exp(-0.5 * sum(t.values()))), t, f)
        for (name, _), t, f in zip(pairs, terms, fits, strict=True)
    ]
    out.sort(key=lambda m: (-m.score, m.name))
    return out


def recognize(
    skeleton: DescriptorLike,
    candidates: Iterable[tuple[str, DescriptorLike]],
    points: ArrayLike | None = None,
) -> list[tuple[str, float]]:
    """Score an observed skeleton (and, optionally, cloud) against every candidate; rank them.

    Parameters
    ----------
    skeleton : Skeleton or SkeletonDescriptor
        The observation (one frame, any joint state, any viewpoint).
    candidates : iterable of (str, Skeleton or SkeletonDescriptor or ArticulatedModel)
        Named references, e.g. ``ModelStore.descriptors()``, or the stored models themselves
        (needed for the geometric verification).
    points : array-like, shape (n_points, 3), optional
        The observed object's cloud (world frame, z up): enables the geometric verification of
        :func:`rank` (more accurate; about 0.1 s per verified single-joint model).

    Returns
    -------
    ranking : list of (str, float)
        ``(name, score)`` for every candidate, best first (ties by name). A best score below
        :data:`REJECT_BELOW` means the object is none of them (:func:`best_match` applies it).
    """
    return [(m.name, m.score) for m in rank(skeleton, candidates, points)]


def best_match(
    skeleton: DescriptorLike,
    candidates: Iterable[tuple[str, DescriptorLike]],
    threshold: float = REJECT_BELOW,
    points: ArrayLike | None = None,
) -> tuple[str, float]:
    """The best candidate, or :class:`RecognitionError` when none scores at least ``threshold``.

    Parameters
    ----------
    skeleton : Skeleton or SkeletonDescriptor
    candidates : iterable of (str, Skeleton or SkeletonDescriptor or ArticulatedModel)
    threshold : float, default REJECT_BELOW
        Rejection threshold on the score.
    points : array-like, shape (n_points, 3), optional
        The observed object's cloud (see :func:`recognize`).

    Returns
    -------
    name : str
    score : float
    """
    return accept(recognize(skeleton, candidates, points=points), threshold)


def accept(
    ranking: Sequence[tuple[str, float]], threshold: float = REJECT_BELOW
) -> tuple[str, float]:
    """The best entry of a :func:`recognize` ranking, or :class:`RecognitionError` when it scores
    below ``threshold`` (or the ranking is empty).

    Parameters
    ----------
    ranking : sequence of (str, float)
        Best first, as :func:`recognize` returns it.
    threshold : float, default REJECT_BELOW

    Returns
    -------
    name : str
    score : float
    """
    if not ranking:
        raise RecognitionError(
            "No stored model has a skeleton to compare with; store models first "
            "(`artimodel model RECORDING --out model.json --store DB --name NAME`)"
        )
    name, score = ranking[0]
    if score < threshold:
        top = ", ".join(f"{n} {s:.3g}" for n, s in ranking[:3])
        raise RecognitionError(
            f"The observed skeleton matches no stored model: best scores {top}, all below the "
            f"rejection threshold {threshold:g}; the object may not be in the store (build its "
            "model first) or the frame shows too little of it"
        )
    return name, score
