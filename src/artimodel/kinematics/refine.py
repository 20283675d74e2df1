"""Refine a joint from the per-frame object clouds (vision only, no demonstrations).

Skeleton nodes slide along their link by several centimetres from frame to frame, so a node trace
is a poor sample of a rigid point's motion and the joint fitted to it can be tens of degrees off.
The moving link itself is rigid: frame k's moving points are the reference frame's moving points
rotated about (or slid along) the joint by ``s_k - s_ref``. :func:`refine_joints_from_clouds`
uses that in three stages:

1. **Moving points of the reference frame** (the frame with the most points): a reference point
   is *moving* when it lies farther than ``3 voxels`` from the clouds of the frames that differ most
   from the reference (median over three of them, so one frame's occlusion by the arm does not
   decide). Points that no motion moves (on a revolute axis, on a drawer's side walls that slide
   within themselves) stay static; they carry no information on the joint. The points are a
   pool of at most ``REF_POOL * max_points`` reference points (``REF_POOL_MAX`` when fewer than
   ``max_points`` of those move: a small link on a large object); the static part that the
   frames' moving candidates leave out is taken at full density
   (:func:`.moving_points._static_points`).
2. **Tracking** (joint-free): the moving points are registered to every frame by rigid
   point-to-plane ICP (Huber weights, trimmed correspondences), frame after frame in time order from
   the reference with a constant-velocity prediction, against the frame's points that the static
   part does not explain; frames whose moving part has less than a quarter of the reference's points
   (a door seen edge-on), or none, are left to stage 3. They are also tracked by translations alone
   (:func:`.link_tracking._track_translation`). Each tracking gives a joint: the screw axis of the
   rigid poses (the principal direction of the rotation vectors and the least-squares rotation
   centre, revolute when the rotations reach ``min_sweep_deg``; of all frames, or only of those
   whose rotations agree, :func:`.link_tracking._screw`), or the principal direction of the
   translations (prismatic); every frame's state is then searched along it, and the joint whose
   motion explains the frames' moving candidates best (median symmetric trimmed distance) is taken,
   the slide on a tie (fewer parameters). The moving points are then re-chosen with that joint's
   motion (the points it explains better than staying put) and tracked once more (``retrack``); when
   it explains fewer than 10, nothing is refined ("no moving part": points that leave the frames
   without moving, hidden by the arm or dropped by the segmentation). This stage does not use the
   coarse joint, so it recovers from a coarse axis that is far off, or of the wrong type, or from
   none (``joints=[]``).
3. **Joint optimisation**: axis direction, axis point (revolute) and every frame's state are
   optimised together (Levenberg-Marquardt on Huber-weighted least squares, scale one voxel;
   ``scipy.optimize.least_squares`` gave the same optimum but spent 90 % of its time in an SVD
   of the tall Jacobian) on the point-to-plane distances of the moved reference points to each
   frame's cloud, along the reference points' normals (PCA of ``SRC_NORMAL_K`` raw points)
   moved with them, summed with the frame's normals where the two agree (symmetric
   point-to-plane, ``SYM_AGREE_DEG``: the CabinetTall_46236 door's axis 0.98 (3.0) -> 0.5
   (1.2) degrees median (max) over 9 runs); correspondences are re-found
   (``scipy.spatial.cKDTree``) and trimmed at a shrinking radius in an ICP loop, then at the
   last radius until the axis settles (``OPT_EXTRA_ROUNDS``). Between rounds every frame's
   state is searched again on a 1-D grid within a window of its current value, frame after
   frame in time order (a frame that shows little of the link, a door seen edge-on, is
   followed from its neighbours and does not fall into an alias). The moving points are then
   re-chosen with the refined motion (a point is moving when the motion explains the other
   frames better than staying put, by half a voxel) and the optimisation is run once more.

**The joint from the clouds alone** (a placeholder coarse joint, as ``joints=[]``; the standard
evaluation's cached clouds, seeds 0-2 x random states 0-2, 9 runs per object; median (max) axis
error in degrees / axis position error in mm; before -> after the changes below and the
other face's start from the frames that see the reference's face)::

    car_door            0.12 (0.2) / 3.6 (8.2)     ->  0.15 (0.4) / 1.0 (7.2)
    cabinet_door        0.20 (0.3) / 4.6 (11.5)    ->  0.16 (0.4) / 7.6 (21.5)
    dishwasher          0.80 (1.6) / 17.2 (36.5)   ->  0.43 (0.9) / 3.8 (7.3)
    drawer              0.10 (0.2)                 ->  0.14 (0.4)
    Microwave_7236      1.53 (33.2) / 2.0 (211)    ->  0.35 (1.4) / 8.0 (46.9)
    CabinetTall door    6.27 (9.1) / 1.0 (1.7)     ->  0.98 (3.0) / 0.7 (2.3)
    CabinetTall drawer  74 (90), 9 of 9 revolute   ->  0.98 (89), 1 of 9 revolute
    Faucet_148 lever    46 (89)                    ->  74 (81): not found (the arm hides it)

**What the CabinetTall_46236 door, drawer and the Microwave_7236 taught** (the standard
evaluation's recordings, seeds 0-2, random states 0-2, the joint from the clouds alone with a
placeholder coarse joint; ground-truth link labels used to diagnose only):

- *Door tilted by 4.5 to 9 degrees.* Stage 1 took 1308 reference points as moving, 873 of them
  the cabinet's static lower part: the arm hides it, or cuts it off so that the segmentation drops
  it, in the frames that differ most. Tracked with the door they held it back (rotations 25 %
  short) and tilted the screw axis by 8 degrees; stage 3 then moved the axis by only 1 to 2
  degrees, because its ICP loop stopped after the five radii while the axis still turned (4 more
  rounds: 3.9 -> 1.5 degrees). The re-chosen moving points after a first tracking (78 % door,
  98 % after stage 3) and the extra rounds give 0.1 to 1.3 degrees. With the arm's points
  (``robot_mask`` of the segmentation) as occluders a ray test took 36 % of the false moving
  points out (and 14 of 15 on the Microwave's seed 0); not used: the retracking does it without
  them. Free-space evidence (the frame sees something behind a point's place) marks moving points
  without a single false one, but a door that reveals the floor or the wall (not in the object
  cloud) shows none: recall 0 on the simulated doors.
- *Door still 1.2 to 3 degrees off* (seeds 0 and 2, 4 of 9 runs above 1 degree): the reference
  normals (``SYM_AGREE_DEG``; 0.06 to 1.2 degrees with the symmetric normals). What remains: the
  retracked moving points still hold parts of the cabinet's lower part (201 of 600 in seed 0,
  random state 2; 27 of 564 after stage 3's re-choice, 0.4 to 0.6 m below the door near the
  hinge line): the segmentation drops it in the frames that differ most (150 to 280 mm from
  every frame point) and the motion moves it 5 to 20 mm nearer some other point, more than half
  a voxel. Capping both distances at 3 voxels (no evidence where neither place is seen) takes
  them out, but also the cabinet door's points where a frame shows its other face (20 mm, 2.6
  voxels, behind: the joint 13.5 degrees off on one run) and the CabinetTall drawer's (2 of 9
  runs revolute): not used.
- *Door tracked astray* (the Microwave's door seen edge-on from frame 11 of 20 on registered onto
  the oven's inside; 20 to 73 degrees off on some random states before): the joint from only the
  frames whose rotations agree, chosen by how well it explains the frames.
- *Drawer tracked as a turn.* The drawer (5 % of the cloud: a 4 cm front strip and the bottom,
  which slides within itself and hides inside the cabinet as it closes) came out revolute 57 to 90
  degrees off: rigid ICP turned and slipped it even when started from the true poses (the
  partial overlap), translations alone follow it within 2 mm. The pool of ``4 * max_points``
  reference points kept only 140 to 230 of its points (2 to 66 degrees off once tracked as a
  slide); the larger pool 540 to 600. What remains weak: taken as static, the moving points that
  the first joint does not explain (a bottom hidden in the frames that differ most) take the
  drawer's visible bottom out of the frames' moving candidates in the retracking (the tests'
  synthetic hidden drawer, seeds 0 and 2; keeping stage 1's candidates instead cost the
  dishwasher's axis position, see the retracking's comment); one run of 9 of the CabinetTall
  drawer comes out revolute (seed 2; ``n_trials=3`` refuses that seed). Stage 3 turned its seed
  1 from 1.0 to 4.8 degrees (point-to-plane distances do not see a slide's direction within the
  planes it slides along): a slide keeps its stage 2 joint when that explains the frames better
  (``info.stage2_kept``; the simulated drawer's states then 0.5 -> 1.0 mm median).

Measured with ``benchmarks/eval_vision_sim.py --objects car_door
cabinet_door dishwasher drawer phone_arm --reuse-vision`` (trace joints refined, medians over
seeds 0-2, axis deg / position mm, before -> after): car door 0.33 / 0.3 -> 0.27 / 0.2, cabinet
door 0.07 / 9.2 -> 0.13 / 3.7, dishwasher 0.12 / 1.4 -> 0.16 / 0.3, drawer 0.21 -> 0.17 (states
1.3 -> 1.4 mm), phone arm 0.61 / 7.9 -> 0.69 / 18.1 (its distal joint 0.36-1.30 deg / 7-28 mm ->
0.78-1.37 deg / 17-69 mm: worse, not understood).

Measured (``benchmarks/eval_vision_sim.py``, Kinect noise): on noise-free frames with perfect
segmentation the car door comes out within 0.02 degrees / 0.1 mm, so what remains with noise
is the sensor's (depth terraces, edge blur).

**The link's other face** (``view_point``, the camera position). A door that opens past the
camera's line of sight (simulated: the dishwasher past 24 degrees, the cabinet door past 61)
shows its back face, one door thickness (50 / 20 mm) behind the front face of the reference
frame; nearest-surface matching registers one onto the other and moved the fitted axis by 20 to
45 mm. With the camera position, every moved reference point is tested against each frame's
camera: the sign of its moved normal (PCA normal oriented towards the reference frame's camera)
against the direction to the camera. Points seen edge-on (``|cos| <= VIS_MARGIN``) are left out;
in a frame where at least ``FLIP_SHARE`` of the points have turned well away (``cos <
-FLIP_MARGIN``) the camera sees the link's other side, and those points are matched to the face
behind them, one thickness farther along the normal: the thickness is one more parameter of
the joint optimisation (started from a grid search that also re-searches those frames'
states). Frames with fewer turned-away points (details that hide themselves) leave those points
out. When no frame sees the other side, the view point is not used at all (leaving out what is
seen edge-on measured no better on the car door).

*The other face at grazing incidence* (``FLIP_MARGIN``). The simulated cabinet door opens to
80-82.5 degrees only, so its back face shows, 20 mm behind the front face, at cosines of 0.07 to
0.38 to the camera (7 of its 20 frames); with the former margin of 0.34 fewer than a quarter of
any noise-free frame's points turned away that far, no frame was taken to see the other face, and
the front face registered onto the back face put the axis 25 to 44 mm off (the Kinect's frames
happened to pass the test).

*Axis position and thickness trade off* (``SECOND_REF_SHARE``). The reference frame of a door is
its closed frame, which sees only faces parallel to the door; their point-to-plane distances see
an axis shift d through the plane offsets (n(t) - n(0)) . d alone, and with the thickness free
the back-face frames (near 80 degrees) say little about d. Along the direction that the
front-face frames (0 to 52 degrees) leave free, near the closed door's normal, the optimum is a
valley: cabinet door seed 1 (random state 0, states and thickness optimised at each axis point
of a 10 mm grid), cost within 2 % of its minimum at axis points up to 22 mm from the hinge, with
thicknesses of 3 to 29 mm, and the Kinect noise picks the point (with ``FLIP_MARGIN`` 0.15 alone,
9 runs: thickness 3.7 to 22 mm, axis 1.8 to 22 mm off, median 6.0; with the thickness fixed at
the true 20 mm, 0.1 to 9.3 mm, median 2.4). The second reference frame, opened part way, sees
faces across the door (its free edge, the handle's sides), whose distances in the other frames
see the axis's in-plane shift (R(t) - I) d. Both changes, 9 runs each (seeds 0-2 x random
states 0-2, the joint from the clouds alone), median (max) axis degrees / position mm, before ->
after::

    cabinet_door       0.17 (0.4) / 11.6 (33.3)   ->  0.07 (0.1) / 2.1 (5.9)
    dishwasher         0.36 (0.5) / 1.8 (2.6)     ->  0.26 (0.4) / 0.7 (1.5)
    Microwave_7236     0.43 (1.5) / 7.6 (31.5)    ->  0.29 (0.6) / 1.9 (9.8)

and the noise-free cabinet door 25 to 44 mm -> 0.2 to 1.1 mm (random states 0-2). Unchanged:
the objects whose frames are not taken to see the other face (car door, CabinetTall_46236 door
and drawer, drawer, Faucet_148, the phone arm's chains), but for one CabinetTall_46236 drawer run
that came out revolute before and after (82 -> 77 degrees); the tap fails before and after (77
degrees median, 2 of 9 runs moved). Not re-measured: the dishwasher's seeds 4-5 (the reference
among the back-face frames; 35 mm before). Tried before and not used: a point-to-point term (the
door's outline), normal-space sampling of the reference points (handle, edges) and symmetric
correspondences each fixed some seeds and broke others.

Whether a frame sees the link's other face is judged on the joint refined as one face (stage 3
without the view point), not on the stage 2 states: a poorly tracked link (the
Microwave_7236's door, whose opening reveals the oven's inside, states 20 to 50 degrees off after
stage 2) seemed to see its other side, and the fitted thickness (80 to 100 mm) took the axis 20
to 230 mm off. The one-face pass draws its points from its own generator, so that the refinement
with the other face, when a frame sees it, draws what it drew before.

**What the frames' depth images show** (``views``). A reference point missing from the clouds of the
frames that differ most is no evidence that it moved where that frame's camera does not see its
place (the arm in front of it), nor where the depth image shows a surface in its place that the
object cloud lacks (the segmentation dropped a piece the arm cut off); a surface the object cloud
holds is left to the cloud distance (a thin lever lying on its body, turned away, leaves its place
at the body's surface). Both tests (:func:`.moving_points._sighted`, :mod:`.visibility`, margin
``HIDE_MARGIN_M``) decide stage 1 and the moving points' re-choices. Faucet_148, seeds 0-2, its rest
frame (the arm parked) the reference, moving reference points of stage 1 by ground-truth label
(one-off ``/tmp/lead9/stage1.py``): body 800-831 and lever 9-24 without the images, body 0 and lever
278-283 with them. A synthetic lever on a box whose front an arm-like plate hides, or the
segmentation drops, in the frames that differ most (seeds 0-2, one-off ``/tmp/lead9/t/masks.py``;
the tests assert seed 0): box points of stage 1 643-880 -> 0-2, of the re-choice with the true joint
21-22 -> 2-3, the lever's kept. The pipeline asks for them only where the clouds alone show no
moving part (``artimodel.pipeline._joint_from_clouds``: in every search they moved joints found
without them).

*The trials of a small link* (``trial_share``, ``TRIAL_SHARE``). When fewer than ``max_points``
points move, the subsample of ``max_points`` takes all of them, and trials that differ only in
their random state repeat one computation: on the standard tap recordings (seeds 0-2, rest frame
and depth images) they agreed to 0.00 degrees on joints 42 to 89 degrees off. With
``trial_share=TRIAL_SHARE`` the trials after the first take 70 % of the moving points at random,
and the three taps are refused (trials 81 to 82 degrees apart, or of two types; one-off
``/tmp/lead9/share1.py``).

**Frames that show something else** (a frame whose cloud is much larger than the others',
``MAX_DIAG_RATIO``: the floor segmented instead of the object) are left out, and **a chain that
the clouds do not show** (``chain_fallback``) is refined as one joint.

**Axis position of a plate, even without the other face.** A flat link's points constrain its
axis position through the planes it sweeps: moving the axis by d changes the plane at state t by
(n(t) - n(0)) . d, and over a sweep of T those chord directions fan out by only T / 2, so d along
the link's mid-sweep normal is weakly observed (the outline and details carry the rest). With Kinect
noise the car door's vision-only axis position then depends on the random subsample of moving
points: 1.7 to 28 mm over five ``random_state`` values on one recording (seed 0; axis direction
0.10 to 0.27 deg, states within 0.3 deg). Every moving point (``max_points=2000``) brought the
car door's three seeds to 2.0 / 2.2 / 6.9 mm median (from 9.0 / 6.2 / 10.1) but moved the
dishwasher's seed 0 from 4.4 to 34 mm (the face-flip trade-off above) and the cabinet door's
seed 1 from 15.5 to 16.9 mm, and it doubles the time, so the default stays 600; a 2-D search of
the axis position on symmetric point-to-point distances (the states fixed) was as mixed (car door
seed 0 20 -> 7 mm, seed 2 4 -> 6 mm, cabinet door seed 0 16 -> 29 mm). The joint from the
demonstrations does not have this weakness (the handle's circle fixes the axis).

Serial chains (``joints[i].parent == i - 1``, e.g. the phone arm; ``single_joint=False``,
``refine_chains=True``, or ``chain_joints=n`` when the traces found fewer joints than the
caller knows) are refined level by level: (a) the frames where the whole moving part moves
rigidly with the root (the child links still): with coarse chain states, the longest run of
frames where no child state changes by more than ``COARSE_STILL`` of its range; without them,
the longest run of frame-to-frame steps whose rigid ICP explains ``CHAIN_RIGID`` of the best
step's share of points and where a second rigid motion explains no more than ``CHAIN_SECOND``
of them; (b) the root refined as one joint on those frames only; (c) the root's
state in the other frames by a 1-D search (then Gauss-Newton) on the moving points its motion
explains (its link, re-chosen once); (d) the static part removed and the root's motion undone
in every frame, and the rest of the chain refined on those clouds (recursively), which puts the
child joints in the chain convention (geometry with the ancestors at state 0, the first usable
frame). The children are fitted on the frames whose root state is within
``CHILD_ROOT_TOL_DEG`` of a frame where they move: with the root undone, the parent link seen
from another side in the other frames looks like moving points (that tilted the phone arm's
distal axis by 7 to 30 degrees). A frame outside the run of (a) whose moving points the root's
motion explains, from the run's nearest frame, as well as the run's steps do (``CHAIN_RIGID``
of their median share) is no frame where a child moves: the run can stop short of frames where
only the root moves (noise-free phone arm: the run began at frame 3, frames 0 to 2 with the
root at 0 to 13 degrees were taken for frames of link 2, the child was fitted with the root at
0 and at 70 degrees and came out 1.9 degrees / 491 mm off; 0.03 degrees / 9 mm now). Measured
(``benchmarks/eval_vision_sim.py --objects phone_arm``, Kinect noise, seeds 0-2, without coarse
states for seeds 0 and 1, whose traces found one joint): root 0.4 to 0.9 degrees / 4 to 12 mm,
distal joint 0.8 to 1.0 degrees / 11 to 46 mm; noise-free 0.1 degrees / 2 mm and 0.05 degrees /
3 mm. The distal joint's position is the weak part, and it is the sensor's: fitted on the
ground-truth link-2 points with the ground-truth root undone it is still 21 to 27 mm off (1 mm
noise-free). Without coarse states the rigid-step test is weak: a link turning within its own
plane (a horizontal plate on a vertical axis) slides within itself and its step looks rigid.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..errors import ConvergenceWarning, KinematicsError
from ..geometry import voxel_downsample
from ..types import Joint, JointType
from ..validation import check_points
from .chains import (
    CHAIN_RIGID,
    CHAIN_SECOND,
    _child_moved_frames,
    _longest_run,
    _search_state,
    _serial_chain,
)
from .joint_optimisation import _optimise, _wrap
from .link_faces import _as_seen, _thickness
from .link_tracking import SCREW_AGREE_DEG, _local_states, _screw, _track, _track_translation
from .moving_points import (
    REF_POOL_MAX,
    SRC_NORMAL_K,
    _moving_mask_free,
    _moving_mask_joint,
    _moving_targets,
    _reference_points,
    _second_reference,
    _static_points,
)
from .registration import _apply, _Frame, _icp, _move, _normals, _orient, _trim_cost
from .visibility import DepthView

__all__ = ["RefineInfo", "refine_joints_from_clouds"]

#: With coarse states of a chain, a step between frames is rigid while no child joint's coarse
#: state changes by more than this share of its range.
COARSE_STILL = 0.02

#: With ``n_trials > 1`` the trials (other random subsamples of the moving points) must give the
#: same joint types and axes within this many degrees of each other, or nothing is refined.
#: Measured (the standard evaluation's recordings, seeds 0-2, three random states each): trials
#: that found the joint agree within 0.1 to 2 degrees; failed ones (the CabinetTall_46236
#: drawer, the Faucet_148 lever) scatter by 20 to 90 degrees.
TRIAL_AGREE_DEG = 5.0

#: ``trial_share`` for a small link: the trials after the first refine on this share of the
#: moving points when fewer than ``max_points`` move (the subsample of ``max_points`` then takes
#: all of them, and trials that differ only in their random state repeat one computation; module
#: docstring). The default ``trial_share`` of 1.0 keeps the former behaviour.
TRIAL_SHARE = 0.7

#: With the link's other face (``view_point``, and a frame sees it) the joint optimisation also
#: moves the moving points of a second reference frame to every other frame, the reference frame
#: included (:func:`.moving_points._second_reference`), this share of ``max_points`` of them. Why: a
#: door's reference frame is its closed one, which sees only faces parallel to the door (its front,
#: the handle's front); their point-to-plane distances see a shift d of the axis only through the
#: plane offsets (n(t) - n(0)) . d, and with the thickness a free parameter the frames that see the
#: back face say little about d: along the direction that the front-face frames leave free (near the
#: closed door's normal) axis point and thickness trade off (the cabinet door: module docstring). A
#: frame opened part way sees faces across the door (its free edge, the handle's sides), whose
#: distances see the axis's in-plane shift (R(t) - I) d in the other frames. Measured in the module
#: docstring.
SECOND_REF_SHARE = 0.5

#: The second reference frame is the one farthest in state from the reference of those that see
#: directly (not edge-on, not the other face) at least this share of the reference's moving
#: points and show at least a quarter as many moving candidates. Among all frames (an 80-degree
#: frame that sees the cabinet door's back face) it helped less: cabinet door seed 2, 28, 7
#: and 10 mm (random states 0-2) against 0.4, 2.1 and 5.9.
SECOND_REF_DIRECT = 0.5

#: The rest of a chain is refined on the frames whose root state lies within this many degrees
#: (2 voxels for a prismatic root) of a frame where a child link moves.
CHILD_ROOT_TOL_DEG = 3.0

#: A frame whose cloud's bounding-box diagonal exceeds this multiple of the median diagonal over
#: the frames holds something else than the object (measured once: cabinet door seed 2, one
#: frame segmented the floor, 83k points over 2.1 m against 2k to 30k points over 0.9 to 1.25 m
#: in the others); it is left out (NaN state). It had been taken as the reference frame (the
#: most points), no point of the floor found a match in the other frames, and the joint was not
#: refined at all (0.67 deg / 84 mm). Opening a door changes the diagonal by far less (the
#: simulated doors: at most 1.4 times the median).
MAX_DIAG_RATIO = 1.5


@dataclass
class RefineInfo:
    """What :func:`refine_joints_from_clouds` did (for reports and debugging).

    Attributes
    ----------
    refined : bool
        False when the input was returned unchanged (``reason`` says why).
    reason : str
    reference_frame : int
        Index (into ``clouds``) of the frame whose moving points were registered to the others.
    n_moving : int
        Moving reference points used in the last optimisation.
    voxel_m : float
    rms_m : float
        RMS of the trimmed point-to-plane residuals at the end.
    inlier_fraction : float
        Fraction of (moved reference point, frame) pairs within the final trimming radius.
    explained_fraction : float
        Share of the moving reference points (stage 1) that the refined joint's motion explains.
    type_changed : bool
        True when the tracked motion gave another joint type than the coarse joint's.
    poses : ndarray, shape (n_frames, 4, 4)
        Tracked rigid poses of the moving link (reference frame to each frame); NaN where a frame
        was unusable. For a chain: the root's.
    chain : list of RefineInfo
        For a chain: the root's refinement, then the rest's (on the root-undone clouds).
    chain_fraction : ndarray, shape (n_frames,)
        For a chain: share of the previous frame's moving points that one rigid motion moves
        onto frame k (NaN for the first usable frame and unusable ones); the rigid-step test.
    child_frames : list of int
        For a chain: the frames where a child link was found to move relative to the root's
        link (the children are fitted on the frames whose root state is near theirs).
    chain_failed : str
        Why the chain refinement failed when the moving part was then refined as one joint
        (``chain_fallback``); empty otherwise.
    thickness_m : float
        With ``view_point``: the fitted distance from the reference face to the face behind it
        (0 when no frame sees the link's other face); NaN without ``view_point`` or for a chain.
    slide_cost_ratio : float
        Stage 2: median symmetric trimmed distance of the moving points tracked as a slide
        (translations only) over that of the rigid tracking; at most 1 the slide was taken.
    stage2_kept : bool
        A slide whose stage 2 direction explained the frames better than stage 3's (the
        stage 2 joint was returned).
    trials : list of RefineInfo
        With ``n_trials > 1``: every trial's info (the returned result is one of them).
    axis_spread_deg : float
        With ``n_trials > 1``: the largest angle between two trials' axes (over the joints);
        NaN otherwise, or when a trial was not refined.
    """

    refined: bool = False
    reason: str = ""
    reference_frame: int = -1
    n_moving: int = 0
    voxel_m: float = math.nan
    rms_m: float = math.nan
    inlier_fraction: float = math.nan
    explained_fraction: float = math.nan
    type_changed: bool = False
    poses: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4, 4)))
    chain: list[RefineInfo] = field(default_factory=list)
    chain_fraction: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    child_frames: list[int] = field(default_factory=list)
    thickness_m: float = math.nan
    chain_failed: str = ""
    trials: list[RefineInfo] = field(default_factory=list)
    axis_spread_deg: float = math.nan
    slide_cost_ratio: float = math.nan
    stage2_kept: bool = False


def _refine_chain(
    joints: list[Joint],
    cl: list[NDArray],
    frames: list[_Frame | None],
    usable: list[int],
    voxel: float,
    info: RefineInfo,
    kw: dict,
    rng: np.random.Generator,
    max_points: int,
    coarse_states: NDArray | None = None,
) -> tuple[list[Joint], NDArray] | None:
    """Refine a serial chain (root first): the root on the frames where everything it carries
    moves rigidly with it, then the rest on the clouds with the root's motion undone. Returns
    None (and sets ``info.reason``) when that is not possible."""
    K = len(cl)
    tau = 3.0 * voxel
    # --- frames where the moving part is one rigid body (the child links still) -------------
    # Each frame's moving candidates (points the static part of the frame with the most points
    # does not explain) registered to the next frame by rigid ICP:
    # while only the root moves, the step is rigid and most points find a partner; once a child
    # link moves, its points do not. The longest run of rigid steps gives the root's frames.
    ref0 = max(usable, key=lambda k: len(frames[k].pts))
    ref_pts = _reference_points(frames[ref0], rng, max_points)
    mov = _moving_mask_free(ref_pts, frames, ref0, tau)
    if mov.sum() < 10:
        info.reason = f"only {int(mov.sum())} reference points move (need 10)"
        return None
    static = ref_pts[~mov]
    targets = _moving_targets(frames, ref0, static, voxel)
    radii = [6 * voxel, 4 * voxel, 2.5 * voxel, 1.5 * voxel]
    step_frac = np.full(len(usable), np.nan)  # step from usable[i - 1] to usable[i]
    step_gain = np.zeros(len(usable))
    T_prev = np.eye(4)
    for i in range(1, len(usable)):
        a_f, b_f = targets[usable[i - 1]], targets[usable[i]]
        p = a_f.pts
        if len(p) > max_points:
            p = p[:: len(p) // max_points + 1]
        best_T, best_c = None, math.inf
        for init in (T_prev, np.eye(4)):
            T, _ = _icp(p, b_f.pts, b_f.nrm, b_f.tree, init, radii, huber=voxel)
            c = _trim_cost(_apply(T, p), b_f.tree, tau)
            if c < best_c:
                best_T, best_c = T, c
        T_prev = best_T
        d = b_f.tree.query(_apply(best_T, p), k=1)[0]
        step_frac[i] = float(np.mean(d < 1.5 * voxel))
        # a second rigid motion for the points the first leaves unexplained
        u = d >= 1.5 * voxel
        if u.sum() >= 10:
            gain = 0.0
            for init in (best_T, np.eye(4)):
                T2, _ = _icp(p[u], b_f.pts, b_f.nrm, b_f.tree, init, radii, huber=voxel)
                d2 = b_f.tree.query(_apply(T2, p[u]), k=1)[0]
                gain = max(gain, float(np.sum(d2 < 1.5 * voxel)) / len(p))
            step_gain[i] = gain
    fin = step_frac[np.isfinite(step_frac)]
    level = float(np.percentile(fin, 90)) if len(fin) else 1.0
    rigid_step = (
        np.isfinite(step_frac) & (step_frac >= CHAIN_RIGID * level) & (step_gain <= CHAIN_SECOND)
    )
    info.chain_fraction = np.full(K, np.nan)
    info.chain_fraction[usable] = step_frac
    lo, hi = _longest_run(rigid_step)
    if coarse_states is not None and np.isfinite(coarse_states[usable]).all():
        # the coarse (node-trace) states of the child joints, when given, decide instead: a
        # step is rigid while no child state changes by more than 2 % of its range; unless the
        # root barely moves over their run (less than the data's run and a sweep too small to
        # type a revolute root: coarse child states that wander while the child rests, as a
        # misplaced coarse axis makes them, cut the root's frames short)
        c = coarse_states[usable]
        rng_c = np.maximum(np.ptp(c[:, 1:], axis=0), 1e-9)
        dc = np.abs(np.diff(c[:, 1:], axis=0)) / rng_c
        c_lo, c_hi = _longest_run(np.concatenate([[False], np.all(dc <= COARSE_STILL, axis=1)]))
        root_move = np.ptp(c[c_lo : c_hi + 1, 0]), np.ptp(c[lo : hi + 1, 0])
        small = (
            joints[0].type is JointType.REVOLUTE
            and math.degrees(root_move[0]) < kw["min_sweep_deg"]
            and root_move[1] > root_move[0]
            and hi - lo + 1 < len(usable)  # the data's run leaves frames where a child moves
        )
        if not small:
            lo, hi = c_lo, c_hi
    rigid = usable[lo : hi + 1]
    others = [k for k in usable if k not in set(rigid)]
    if len(rigid) < 3 or not others:
        info.reason = (
            f"chain: the links move rigidly together in {len(rigid)} of {len(usable)} frames "
            "(need 3 or more, and at least one frame where a child link moves)"
        )
        return None
    ref = max(rigid, key=lambda k: len(frames[k].pts))
    ref_pts = _reference_points(frames[ref], rng, max_points)
    src = ref_pts[_moving_mask_free(ref_pts, frames, ref, tau)]
    if len(src) > max_points:
        src = src[np.sort(rng.choice(len(src), max_points, replace=False))]
    empty = np.zeros((0, 3))
    (j0,), s0, i0 = refine_joints_from_clouds(
        [joints[0]], [cl[k] if k in set(rigid) else empty for k in range(K)], None, **kw
    )
    info.chain.append(i0)
    if not i0.refined:
        info.reason = f"chain root not refined: {i0.reason}"
        return None
    s0 = s0[:, 0].copy()
    t0, a0, o0 = j0.type, j0.axis, j0.origin
    # --- the root's state where a child moves: from the points its motion explains ----------
    pts = src
    rev = t0 is JointType.REVOLUTE
    span = float(np.nanmax(s0) - np.nanmin(s0))
    win = math.radians(20.0) if rev else 0.3 * span + 3 * voxel
    for keep in (0.5, 0.9):
        for k in others:
            near_k = min(rigid, key=lambda r, k=k: abs(r - k))
            centre = (s0[k] if np.isfinite(s0[k]) and keep > 0.5 else s0[near_k]) - s0[ref]
            s0[k] = s0[ref] + _search_state(
                t0, a0, o0, centre, win, pts, targets[k], voxel, tau, keep
            )
        win = math.radians(3.0) if rev else 2 * voxel
        # link of the root: the moving points its motion explains in the frames that differ
        test = sorted(others, key=lambda k: -min(abs(k - r) for r in rigid))[:4]
        d = np.median(
            [targets[k].tree.query(_move(t0, a0, o0, s0[k] - s0[ref], src), k=1)[0] for k in test],
            axis=0,
        )
        on_root = d < 1.5 * voxel
        if on_root.sum() < 10:
            info.reason = f"chain: only {int(on_root.sum())} points follow the root joint"
            return None
        pts = src[on_root]
    first = usable[0]
    s0 = s0 - s0[first]
    # --- the rest of the chain on the clouds with the root's motion undone -------------------
    st_tree = cKDTree(static) if len(static) else None
    # The child links are fitted on the frames where the root rests near where the children
    # move (when there are 3 such frames): with the root's motion undone, the parent link seen
    # from another side in the other frames would look like moving points.
    # ... of the frames where a child link has moved: the frames outside the rigid run whose
    # moving points the root's motion explains (from the run's nearest frame) as well as in the
    # run are frames of the root alone that the run stopped short of (module docstring)
    moved = _child_moved_frames(t0, a0, o0, s0, targets, rigid, others, voxel, max_points)
    s_oth = np.array([s0[k] for k in (moved or others)])
    info.child_frames = moved or list(others)
    tol = math.radians(CHILD_ROOT_TOL_DEG) if rev else 2 * voxel
    keep_k = {k for k in usable if np.isfinite(s0[k]) and np.min(np.abs(s_oth - s0[k])) <= tol}
    if len(keep_k) < 3:
        keep_k = set(usable)
    unrooted = []
    for k in range(K):
        if k not in keep_k or not np.isfinite(s0[k]):
            unrooted.append(empty)
            continue
        c = cl[k]
        if st_tree is not None:
            c = c[st_tree.query(c, k=1)[0] > 1.5 * voxel]
        unrooted.append(_move(t0, a0, o0, -s0[k], c) if len(c) else empty)
    sub = [dataclasses.replace(j, parent=j.parent - 1) for j in joints[1:]]
    kw_rest = dict(kw)
    if kw.get("view_point") is not None:  # the cameras with the root's motion undone as well
        eyes = np.asarray(kw["view_point"], dtype=np.float64)
        kw_rest["view_point"] = np.array(
            [
                _move(t0, a0, o0, -s0[k], eyes[k][None])[0] if np.isfinite(s0[k]) else eyes[k]
                for k in range(K)
            ]
        )
    rest, s_rest, i_rest = refine_joints_from_clouds(sub, unrooted, None, **kw_rest)
    info.chain.append(i_rest)
    if not i_rest.refined:
        info.reason = (
            f"chain: child joint(s) not refined on the root-undone clouds: {i_rest.reason}"
        )
        return None
    # the root's frames left out of the children's fit: the children rest there (at the state
    # of the root's frames that were fitted); then zero at the first usable frame again
    s_rest = s_rest.copy()
    fitted = [k for k in rigid if k in keep_k and np.all(np.isfinite(s_rest[k]))]
    if fitted:
        still = np.median(s_rest[fitted], axis=0)
        for k in rigid:
            if k not in keep_k:
                s_rest[k] = still
    off = s_rest[first]
    out = [j0]
    for i_j, (j, orig) in enumerate(zip(rest, joints[1:], strict=True)):
        j.name, j.parent = orig.name, orig.parent
        if np.isfinite(off[i_j]) and off[i_j] != 0.0:
            s_rest[:, i_j] -= off[i_j]
            j.lower, j.upper = j.lower - off[i_j], j.upper - off[i_j]
            if j.reference_point is not None:
                j.reference_point = _move(
                    j.type, j.axis, j.origin, off[i_j], j.reference_point[None]
                )[0]
        out.append(j)
    info.reference_frame = ref
    info.n_moving = i0.n_moving + i_rest.n_moving
    info.rms_m = i0.rms_m
    info.inlier_fraction = i0.inlier_fraction
    info.poses = i0.poses
    return out, np.column_stack([s0, s_rest])


def _mean_joint(medoid: Joint, trials: list[Joint]) -> Joint:
    """``medoid`` (one of ``trials``, the same joint refined on other random subsamples, axes
    within ``agree_deg`` of each other) with the mean of the trials' axes (each turned to the
    medoid's sense); a revolute joint's origin is the mean of the trials' origins, moved along
    the axis to the point nearest the medoid's reference point. States and limits stay the
    medoid's: the axes differ by a degree or two, which changes an angle about them or a travel
    along them by a small fraction of that.

    The trials' errors are partly independent (other subsamples of the moving points), and
    their mean uses all of them where the medoid keeps one. Measured against the medoid:

    - Faucet_148, the second search on seeds 0-8: axis error median 0.80 -> 0.56 deg, mean
      0.87 -> 0.71 deg, lower on 7 of the 9 (one-off ``/tmp/lead10/ens.py``);
    - the standard evaluation's 33 sets of agreeing trials: lower on 22, higher on 11, mean
      error 0.42 -> 0.37 deg (one-off ``/tmp/lead10/tri.py``, ``est.py``). The vision axis
      median fell for 7 of the 8 objects with a vision-only joint; it rose for the
      CabinetTall_46236 door, 0.50 -> 0.57 deg, whose seed 2 has one trial 3.4 deg off
      (0.72, 3.35, 0.52 deg: the mean 1.18). The trials' geometric median was lower on only
      13 and the componentwise median on 12."""
    axes = np.array([t.axis * (1.0 if float(t.axis @ medoid.axis) >= 0 else -1.0) for t in trials])
    a = axes.mean(axis=0)
    a = a / np.linalg.norm(a)
    if medoid.type is not JointType.REVOLUTE:
        return dataclasses.replace(medoid, axis=a)
    o = np.mean([t.origin for t in trials], axis=0)
    near = medoid.reference_point if medoid.reference_point is not None else medoid.origin
    return dataclasses.replace(medoid, axis=a, origin=o + ((near - o) @ a) * a)


def _trials(joints, cl, fs_in, n_trials, agree_deg, return_info, kw, random_state, share=1.0):
    """:func:`refine_joints_from_clouds` with ``n_trials`` random states (``random_state + i``):
    when every trial refined the same joint types with axes within ``agree_deg``, the result of
    the trial whose axes lie nearest the others' (the medoid) with the trials' mean axes
    (:func:`_mean_joint`); else nothing refined. The trials after the first refine on ``share``
    of the moving points (``point_share``)."""
    runs = []
    for i in range(n_trials):
        rs = None if random_state is None else int(random_state) + i
        runs.append(
            refine_joints_from_clouds(
                joints,
                cl,
                fs_in,
                random_state=rs,
                return_info=True,
                n_trials=1,
                **kw,
                point_share=1.0 if i == 0 else share,
            )
        )
    infos = [r[2] for r in runs]
    K = len(cl)
    fail = next((i for i, inf in enumerate(infos) if not inf.refined), None)
    info = RefineInfo(poses=np.full((K, 4, 4), np.nan), trials=infos)
    if fail is None:
        types = [[j.type for j in r[0]] for r in runs]
        if any(t != types[0] for t in types):
            names = [[t.value for t in ty] for ty in types]
            info.reason = f"the {n_trials} trials disagree on the joint type(s): {names}"
        else:
            ang = np.zeros((n_trials, n_trials))
            for i in range(n_trials):
                for k in range(n_trials):
                    ang[i, k] = max(
                        math.degrees(math.acos(min(1.0, abs(float(a.axis @ b.axis)))))
                        for a, b in zip(runs[i][0], runs[k][0], strict=True)
                    )
            info.axis_spread_deg = float(ang.max())
            if info.axis_spread_deg > agree_deg:
                info.reason = (
                    f"the {n_trials} trials' axes differ by up to {info.axis_spread_deg:.1f} "
                    f"degrees (more than {agree_deg:g}): the clouds show no consistent motion"
                )
            else:
                best = int(np.argmin(ang.sum(axis=1)))
                js, fs, chosen = runs[best]
                js = [_mean_joint(m, [r[0][i] for r in runs]) for i, m in enumerate(js)]
                out = dataclasses.replace(chosen, trials=infos)
                out.axis_spread_deg = info.axis_spread_deg
                return (js, fs, out) if return_info else (js, fs)
    else:
        info.reason = f"trial {fail} not refined: {infos[fail].reason}"
    js = list(joints)
    fs = np.zeros((K, 0)) if not joints else fs_in
    return (js, fs, info) if return_info else (js, fs)


def refine_joints_from_clouds(
    joints: list[Joint],
    clouds: list[ArrayLike],
    frame_states: ArrayLike | None = None,
    *,
    voxel_m: float | None = None,
    max_points: int = 600,
    min_sweep_deg: float = 10.0,
    min_frame_points: int = 30,
    single_joint: bool = False,
    random_state: int | None = 0,
    return_info: bool = False,
    refine_chains: bool = True,
    chain_joints: int | None = None,
    view_point: ArrayLike | None = None,
    chain_fallback: bool = True,
    retrack: bool = True,
    n_trials: int = 1,
    agree_deg: float = TRIAL_AGREE_DEG,
    views: list[DepthView | None] | None = None,
    point_share: float = 1.0,
    trial_share: float = 1.0,
) -> tuple[list[Joint], NDArray[np.float64]] | tuple[list[Joint], NDArray[np.float64], RefineInfo]:
    """Refine a coarse (node-trace) joint on the per-frame object clouds.

    Parameters
    ----------
    joints : list of Joint, length n_joints
        Coarse joints (``TraceAnalysis.joints``). A single non-rigid joint is refined; several
        only with ``single_joint=True``; otherwise the input is returned unchanged. An empty
        list: no coarse joint (the node traces found none); one joint is found from the clouds
        alone (stages 1 and 2 do not use the coarse joint), named ``"joint_0"``, parent -1,
        its type from the tracking (``info.type_changed`` stays False). Nothing refined then
        returns ``[]`` and states of shape (n_frames, 0). Use ``n_trials=3`` with it.
    clouds : list of array-like, each shape (n_points_f, 3)
        The object's points per frame, world frame, robot filtered, in time order (frames with
        fewer than ``min_frame_points`` points are skipped and get a NaN state).
    frame_states : array-like, shape (n_frames, n_joints), optional
        Coarse states of the frames (``TraceAnalysis.frame_states``); returned when nothing is
        refined. The refined states do not start from them (the tracking gives its own).
    voxel_m : float, optional
        Working resolution [m]; default 1/120 of the median cloud diagonal (at least 3 mm).
    max_points : int
        Moving reference points used (random subsample).
    min_sweep_deg : float
        The tracked link is called revolute when its rotation reaches this many degrees, else
        prismatic (a drawer's tracked rotations stay within 1 to 2 degrees).
    min_frame_points : int
    single_joint : bool
        Refine the moving part as one joint even when ``joints`` holds several (node traces
        often split one sliding link into two; the caller knows better, e.g. from the
        demonstrations' path score or the recognised object class). The result then holds one
        joint (the first non-rigid one's name and parent).
    random_state : int or None
    return_info : bool
        Also return a :class:`RefineInfo`.
    refine_chains : bool
        Refine several joints that form a serial chain (``joints[i].parent == i - 1``): the root
        on the frames where the whole moving part moves rigidly (the child links still), the
        root's state of the other frames from the points its motion explains, then the rest of
        the chain on the clouds with the root's motion undone (recursively). False returns a
        chain unchanged.
    chain_joints : int, optional
        Refine as a serial chain of this many joints even when ``joints`` holds fewer (the node
        traces often miss a link; the caller may know better). The missing joints are copies of
        the last one, children of the previous.
    view_point : array-like, shape (3,) or (n_frames, 3), optional
        Camera position in the clouds' frame (``T_cam2world[:3, 3]``), one for all frames or one
        per frame. With it, each frame is matched only with the reference points whose face it
        sees (by the sign of the moved normal against the direction to the camera); points whose
        face has turned away (a door opened past the camera's line of sight shows its back face)
        are matched to the face behind them, one fitted thickness away, and points seen edge-on
        are left out. Without it (the former behaviour) every point is matched to the nearest
        surface, which registers a door's front face onto its back face and moves the axis by
        up to a thickness (measured: 20 to 45 mm on the simulated cabinet door and dishwasher).

    chain_fallback : bool
        When the chain refinement fails (the clouds show no chain: no run of frames where the
        links move rigidly together, or too few points follow the root's motion), refine the
        moving part as one joint (``single_joint=True``); the result then holds one joint and
        ``info.chain_failed`` says why. False returns the coarse chain unchanged (the former
        behaviour). Measured on the standard evaluation's recordings: Microwave_7236 seed 1,
        whose skeleton line flips across the object as the door opens (two trace joints),
        32.6 deg / 358 mm -> 0.25 deg / 1.5 mm; the phone arm's chains all refine as chains.

    retrack : bool
        Re-choose the moving points with the first tracked joint's motion and track them again
        (stage 2, module docstring); when that motion explains fewer than 10 reference points
        nothing is refined ("no moving part"). False: the behaviour before.
    n_trials : int
        Refine this many times, with ``random_state + i`` (other random subsamples of the
        moving points), and return the result of the trial whose axes lie nearest the others',
        with the mean of the trials' axes (:func:`_mean_joint`), only when every trial refined
        the same joint types with axes within ``agree_deg`` of each other; otherwise nothing
        is refined (``info.reason`` says why, ``info.trials`` holds each trial's info,
        ``info.axis_spread_deg`` the largest angle between two trials' axes). A result that depends
        on the subsample is no result: measured on the standard evaluation's recordings, trials that
        found the joint agree within 0.1 to 2 degrees, failed ones scatter by 20 to 90 degrees.
        Costs ``n_trials`` times the time.
    agree_deg : float
        See ``n_trials`` (``TRIAL_AGREE_DEG``).
    views : list of DepthView or None, length n_frames, optional
        Each frame's whole depth image and camera pose (:class:`.visibility.DepthView`; None for a
        frame without one). With them, which reference points move is decided on what each frame's
        camera sees (:func:`.moving_points._sighted`): a point that the arm hides is no evidence of
        motion, nor one that the depth image shows in place though the segmentation dropped it from
        the object cloud (stage 1 and the moving points' re-choices). Not used by the chain
        refinement (its child levels see clouds with the root's motion undone). See the module
        docstring for what they changed.
    point_share : float
        Share of the moving points refined on (a random subsample) when fewer than
        ``max_points`` move, in (0, 1].
    trial_share : float
        ``point_share`` of the trials after the first (``n_trials``), in (0, 1]; with a small
        link pass ``TRIAL_SHARE``, or the trials repeat one computation and their agreement
        tests nothing (module docstring).

    Returns
    -------
    joints : list of Joint
        Refined copies (axis, origin, limits, reference_point; name and parent kept).
    frame_states : ndarray, shape (n_frames, n_joints)
        State of every frame, zero at the first usable frame (as for node traces); NaN for
        unusable frames.
    info : RefineInfo
        Only with ``return_info=True``.
    """
    if not isinstance(clouds, (list, tuple)) or len(clouds) < 2:
        raise KinematicsError(
            f"Expected a list of at least 2 per-frame object clouds, got "
            f"{len(clouds) if isinstance(clouds, (list, tuple)) else type(clouds).__name__}"
        )
    joints = list(joints)
    K = len(clouds)
    n_j = len(joints)
    if frame_states is None:
        fs_in = np.full((K, n_j), np.nan)
    else:
        fs_in = np.asarray(frame_states, dtype=np.float64)
        if fs_in.ndim == 1 and n_j == 1:
            fs_in = fs_in[:, None]
        if fs_in.shape != (K, n_j):
            raise KinematicsError(
                f"Expected frame_states with shape ({K}, {n_j}), got {np.shape(frame_states)}"
            )
    cl = [check_points(c, f"object cloud of frame {i}") for i, c in enumerate(clouds)]
    eyes = None
    if view_point is not None:
        vp = np.asarray(view_point, dtype=np.float64)
        if vp.shape == (3,):
            vp = np.tile(vp, (K, 1))
        if vp.shape != (K, 3) or not np.isfinite(vp).all():
            raise KinematicsError(
                f"Expected view_point with shape (3,) or ({K}, 3), finite, got shape "
                f"{np.shape(view_point)}; pass the camera position T_cam2world[:3, 3]"
            )
        eyes = vp
    for name, share in (("point_share", point_share), ("trial_share", trial_share)):
        if not (isinstance(share, (int, float)) and 0.0 < share <= 1.0):
            raise KinematicsError(f"Expected {name} in (0, 1], got {share!r}")
    if views is not None:
        if not isinstance(views, (list, tuple)) or len(views) != K:
            got = f"length {len(views)}" if hasattr(views, "__len__") else "no length"
            raise KinematicsError(
                f"Expected views as a list of {K} DepthView (or None), one per cloud, got "
                f"{type(views).__name__} of {got}; pass one entry per cloud, None where a frame "
                "has no depth image"
            )
        bad = [i for i, v in enumerate(views) if v is not None and not isinstance(v, DepthView)]
        if bad:
            raise KinematicsError(
                f"Expected views[{bad[0]}] to be a DepthView or None, got "
                f"{type(views[bad[0]]).__name__}; wrap the depth image with "
                "artimodel.kinematics.DepthView(depth, intrinsics, T_cam2world)"
            )
        views = list(views)
    info = RefineInfo(poses=np.full((K, 4, 4), np.nan))

    no_coarse = n_j == 0

    def done(js, fs):
        if no_coarse and not info.refined:
            js, fs = [], np.zeros((K, 0))
        return (js, fs, info) if return_info else (js, fs)

    if n_trials > 1:
        return _trials(
            joints,
            cl,
            fs_in,
            n_trials,
            agree_deg,
            return_info,
            dict(
                voxel_m=voxel_m,
                max_points=max_points,
                min_sweep_deg=min_sweep_deg,
                min_frame_points=min_frame_points,
                single_joint=single_joint,
                refine_chains=refine_chains,
                chain_joints=chain_joints,
                view_point=eyes,
                chain_fallback=chain_fallback,
                retrack=retrack,
                views=views,
            ),
            random_state,
            trial_share,
        )
    if no_coarse:
        # no coarse joint: stages 1 and 2 do not need one; the type comes from the tracking
        joints = [Joint(JointType.REVOLUTE, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.0, 0.0, "joint_0")]
        n_j = 1
    movable = [j for j in joints if j.type is not JointType.RIGID]
    if not movable:
        info.reason = "no non-rigid joint to refine"
        return done(joints, fs_in)
    n_chain = chain_joints if chain_joints is not None else n_j
    want_chain = refine_chains and not single_joint and n_chain > 1
    if want_chain:
        chain_in = list(joints)
        while len(chain_in) < n_chain:
            chain_in.append(
                dataclasses.replace(
                    chain_in[-1], name=f"joint_{len(chain_in)}", parent=len(chain_in) - 1
                )
            )
        chain_in = chain_in[:n_chain]
        if not _serial_chain(chain_in) or any(j.type is JointType.RIGID for j in chain_in):
            info.reason = "the coarse joints do not form a serial chain of non-rigid joints"
            return done(joints, fs_in)
    elif n_j > 1 and not single_joint:
        info.reason = (
            f"{n_j} coarse joints: chains are not refined (pass single_joint=True when the object "
            "is known to have one joint)"
        )
        return done(joints, fs_in)
    coarse = movable[0]
    usable = [k for k in range(K) if len(cl[k]) >= min_frame_points]
    if len(usable) < 3:
        info.reason = f"only {len(usable)} frames with >= {min_frame_points} points (need 3)"
        return done(joints, fs_in)
    rng = np.random.default_rng(random_state)
    diags = [float(np.linalg.norm(np.ptp(cl[k], axis=0))) for k in usable]
    # a frame much larger than the others shows something else (MAX_DIAG_RATIO)
    usable = [
        k for k, d in zip(usable, diags, strict=True) if d <= MAX_DIAG_RATIO * np.median(diags)
    ]
    if len(usable) < 3:
        info.reason = f"only {len(usable)} frames with a plausible object cloud (need 3)"
        return done(joints, fs_in)
    voxel = voxel_m if voxel_m is not None else max(float(np.median(diags)) / 120.0, 0.003)
    info.voxel_m = voxel
    tau = 3.0 * voxel

    frames: list[_Frame | None] = [None] * K
    for k in usable:
        pts, _ = voxel_downsample(cl[k], voxel)
        if len(pts) < 10:
            continue
        frames[k] = _Frame(pts, _normals(pts), cKDTree(pts))
    usable = [k for k in usable if frames[k] is not None]
    if len(usable) < 3:
        info.reason = "fewer than 3 frames after downsampling"
        return done(joints, fs_in)
    if want_chain:
        kw = dict(
            voxel_m=voxel,
            max_points=max_points,
            min_sweep_deg=min_sweep_deg,
            min_frame_points=min_frame_points,
            random_state=random_state,
            return_info=True,
            view_point=eyes,
        )
        cs = fs_in if fs_in.shape[1] == n_chain else None
        res = _refine_chain(chain_in, cl, frames, usable, voxel, info, kw, rng, max_points, cs)
        if res is None and not chain_fallback:
            return done(joints, fs_in)
    if want_chain and res is None:
        # the clouds show no chain where the node traces put one (a skeleton whose line flips
        # across a microwave as its door opens gave two joints): the moving part refined as one
        # joint, as with single_joint=True
        info.chain_failed = info.reason
        info.reason = ""
        info.chain = []
        info.chain_fraction = np.zeros(0)
        info.child_frames = []
        info.poses = np.full((K, 4, 4), np.nan)
        rng = np.random.default_rng(random_state)  # the same subsample as a one-joint call
        want_chain = False
    if want_chain:
        before = [j.type.value for j in joints]
        after = [j.type.value for j in res[0][: len(joints)]]
        if after != before:
            # each level re-decides its type from screw axes; in a chain, where that disagrees
            # with the node traces' BIC fit it was wrong (noise-free phone_arm: 1 of 8 joints)
            info.type_changed = True
            info.reason = (
                f"the chain refinement changed the joint types {before} -> {after}; the coarse "
                "joints are kept"
            )
            return done(joints, fs_in)
        info.refined = True
        return done(*res)
    ref = max(usable, key=lambda k: len(frames[k].pts))
    info.reference_frame = ref
    ref_pts = _reference_points(frames[ref], rng, max_points)

    # --- stage 1: moving points without a joint -----------------------------------------------
    mov = _moving_mask_free(ref_pts, frames, ref, tau, views)
    if mov.sum() < max_points and len(frames[ref].pts) > len(ref_pts):
        # a small link on a large object: the moving points from a larger pool (REF_POOL_MAX)
        ref_pts = _reference_points(frames[ref], rng, max_points, REF_POOL_MAX)
        mov = _moving_mask_free(ref_pts, frames, ref, tau, views)
    if mov.sum() < 10:
        info.reason = f"only {int(mov.sum())} reference points move (need 10)"
        return done(joints, fs_in)

    raw_tree = cKDTree(cl[ref])

    def pick(mask: NDArray, n_max: int = max_points, pool=None, gen=None) -> NDArray:
        pool = ref_pts if pool is None else pool
        gen = rng if gen is None else gen
        idx = np.flatnonzero(mask)
        if len(idx) > n_max:
            idx = gen.choice(idx, n_max, replace=False)
        elif point_share < 1.0 and len(idx) >= 20:
            idx = np.sort(gen.choice(idx, int(point_share * len(idx)), replace=False))
        return pool[idx]

    src = pick(mov)
    static = _static_points(frames[ref].pts, ref_pts, mov)

    # --- stage 2: track the moving points frame after frame ----------------------------------
    poses = info.poses
    poses[ref] = np.eye(4)
    radii_track = [6 * voxel, 4 * voxel, 2.5 * voxel, 1.5 * voxel]
    pos = usable.index(ref)
    orders = (usable[pos + 1 :], usable[:pos][::-1])

    def split(static: NDArray):
        """Each frame's moving candidates; the frames whose moving part is much smaller than
        the reference's (a door seen edge-on) fit many states: they are not tracked (their
        states come from the 1-D searches), the others are (``ok``)."""
        targets = _moving_targets(frames, ref, static, voxel, empty_none=True)
        n_ref = len(targets[ref].pts)
        small = {
            k
            for k in usable
            if k != ref and (targets[k] is None or len(targets[k].pts) < 0.25 * n_ref)
        }
        return targets, small, [k for k in usable if k != ref and k not in small]

    targets, small, ok = split(static)
    if not ok:
        info.reason = "no frame could be tracked"
        return done(joints, fs_in)

    def track_stage(src: NDArray):
        """Stage 2 on the moving points ``src``: tracked poses, their screw axis, and every
        frame's state (untracked frames followed along the joint from their neighbours)."""
        rigid = np.full_like(poses, np.nan)
        rigid[ref] = np.eye(4)
        _track(rigid, src, targets, usable, ref, small, voxel, tau, min_sweep_deg, radii_track)
        # ... and as a slide: a drawer's visible parts slide within themselves (its bottom, its
        # side walls) and hide as it closes, and rigid ICP turned and slipped it (the
        # CabinetTall_46236 drawer, 0.18 m: tracked as turns of 30 to 160 degrees, even from the
        # true poses), while translations alone follow it within 2 mm
        slide = np.full_like(poses, np.nan)
        slide[ref] = np.eye(4)
        _track_translation(slide, src, targets, usable, ref, small, voxel, tau, radii_track)

        def joint_along(screw):
            jtype, a, o, s_ok = screw
            s = np.full(K, np.nan)
            s[ref] = 0.0
            s[ok] = s_ok[1:]
            rev = jtype is JointType.REVOLUTE
            fin = s[np.isfinite(s)]
            win = math.radians(15.0) if rev else max(0.1 * np.ptp(fin), 3 * voxel)
            s = _local_states(
                jtype, a, o, s, src, targets, ref, voxel, tau, orders, win, frozenset(small)
            )
            c = [
                _trim_cost(_move(jtype, a, o, s[k] - s[ref], src), targets[k].tree, tau)
                for k in ok
                if np.isfinite(s[k])
            ]
            return (jtype, a, o, s, win), float(np.median(c)) if c else math.inf

        # The joint each tracking gives, judged on the frames' moving candidates: the rigid
        # poses of a slide tracked astray (turns about axes that differ from frame to frame)
        # give a joint that explains the frames poorly. Of the rigid poses' joints (every
        # frame's rotation, or only those that agree: see _screw) the one that explains the
        # frames best; of it and the slide, the slide on a tie (fewer parameters: no axis point)
        screws = []
        for m in ("all", "sequential", "consensus"):
            sc = _screw(rigid, [ref, *ok], ref, src, min_sweep_deg, True, m)
            if not any(
                sc[0] is o_[0] and np.array_equal(np.isnan(sc[3]), np.isnan(o_[3])) for o_ in screws
            ):  # the same frames give the same joint
                screws.append(sc)
        j_rigid, c_rigid = min((joint_along(sc) for sc in screws), key=lambda jc: jc[1])
        j_slide, c_slide = joint_along(_screw(slide, [ref, *ok], ref, src, min_sweep_deg, True))
        info.slide_cost_ratio = c_slide / max(c_rigid, 1e-12)
        take_slide = info.slide_cost_ratio <= 1.0
        poses[:] = slide if take_slide else rigid
        return j_slide if take_slide else j_rigid

    jtype, a, o, s, win = track_stage(src)
    if retrack:
        # the moving points re-chosen with the tracked motion, and tracked again: reference
        # points that vanish from the frames that differ most without having moved (parts the
        # arm hides, or that the segmentation drops once the arm cuts them off) are no moving
        # points; tracked with the link they held it back (CabinetTall_46236 door: 873 of the
        # 1308 first moving points, the tracked axis 8 degrees off)
        mov1 = _moving_mask_joint(jtype, a, o, s, ref_pts, frames, ref, voxel, views=views)
        if mov1.sum() < 10:
            info.reason = (
                f"the tracked motion explains only {int(mov1.sum())} of the {int(mov.sum())} "
                "reference points that other frames do not show (need 10): no moving part "
                "(parts hidden or dropped by the segmentation, not moved)"
            )
            return done(joints, fs_in)
        # The frames' moving candidates are re-chosen with them (the rest of the pool taken as
        # static). Not all of that rest is static: a drawer's bottom that slides into the
        # cabinet is hidden in the frames that differ most, and taken as static it takes the
        # drawer's visible bottom out of every frame's candidates (the synthetic drawer of the
        # tests, seeds 0 and 2: revolute, 89 degrees off). Keeping stage 1's candidates fixed
        # that but moved the dishwasher's axis by 34 to 38 mm in 7 of 9 runs (4 of 9 before;
        # 2 to 3 mm with re-chosen candidates on the runs that moved), and left the
        # CabinetTall_46236 drawer as it was: the candidates are re-chosen.
        mov = mov1
        t_, sm_, ok_ = split(ref_pts[~mov1])
        if ok_:
            targets, small, ok = t_, sm_, ok_
        src = pick(mov)
        jtype, a, o, s, win = track_stage(src)
    info.type_changed = jtype is not coarse.type and not no_coarse
    rev = jtype is JointType.REVOLUTE

    # --- stage 3: joint optimisation, moving points re-chosen once ----------------------------
    radii = [4 * voxel, 3 * voxel, 2 * voxel, 1.5 * voxel, 1.5 * voxel]
    win2 = math.radians(8.0) if rev else 2 * voxel
    targets0 = targets

    def stage3(a, o, s, win, src, eyes, n_src, pool, mov_pool, gen):
        targets = targets0
        s = _wrap(jtype, s, ref)
        eye_ref = None if eyes is None else eyes[ref]

        def src_normals(p: NDArray) -> NDArray:
            return _orient(_normals(p, SRC_NORMAL_K, cl[ref], raw_tree), p, eye_ref)

        sn = src_normals(src)
        thick = 0.0
        if eyes is not None:
            # the other face's offset (and the states of the frames that see it: free rigid ICP
            # registered the reference face onto the other face there), so that their first
            # correspondences fall within the search radius
            thick, s = _thickness(jtype, a, o, s, src, sn, eyes, targets, ref, voxel, tau)
            s = _local_states(
                jtype, a, o, s, src, targets, ref, voxel, tau, orders, win, sight=(sn, eyes, thick)
            )

        def second_ref(a, o, s, targets, thick):
            """The second reference frame's points for :func:`.joint_optimisation._optimise`
            (``SECOND_REF_SHARE``), chosen among the frames that see the reference's moving
            points directly; None without the view point, for a slide, or when no frame
            qualifies."""
            if eyes is None or not rev or SECOND_REF_SHARE <= 0:
                return None

            def direct(k: int) -> float:
                _m, _n, keep, flip = _as_seen(jtype, a, o, s[k] - s[ref], src, sn, eyes[k], thick)
                return float(keep.sum() - flip.sum()) / len(src)

            other = [
                k
                for k in range(K)
                if frames[k] is not None
                and k != ref
                and np.isfinite(s[k])
                and direct(k) < SECOND_REF_DIRECT
            ]
            n2 = max(10, int(SECOND_REF_SHARE * n_src))
            return _second_reference(
                jtype, a, o, s, frames, targets, ref, voxel, cl, eyes, thick, n2, gen, src, other
            )

        second = second_ref(a, o, s, targets, thick)
        a, o, s, rms, inl, thick = _optimise(
            jtype, a, o, s, src, targets, ref, voxel, radii, sn, eyes, thick, second
        )
        sight = None if eyes is None else (sn, eyes, thick)
        s = _local_states(jtype, a, o, s, src, targets, ref, voxel, tau, orders, win2, sight=sight)
        a, o, s, rms, inl, thick = _optimise(
            jtype, a, o, s, src, targets, ref, voxel, radii[2:], sn, eyes, thick, second
        )
        sight_ref = None if eyes is None else (src_normals(pool), eyes, thick)
        mov2 = _moving_mask_joint(
            jtype, a, o, s, pool, frames, ref, voxel, sight=sight_ref, views=views
        )
        if mov2.sum() >= 10:
            src = pick(mov2, n_src, pool, gen)
            static2 = _static_points(frames[ref].pts, pool, mov2)
            targets = _moving_targets(frames, ref, static2, voxel, empty_none=True)
            sn = src_normals(src)
            sight = None if eyes is None else (sn, eyes, thick)
            s = _local_states(
                jtype, a, o, s, src, targets, ref, voxel, tau, orders, win2, sight=sight
            )
            second = second_ref(a, o, s, targets, thick)
            a, o, s, rms, inl, thick = _optimise(
                jtype,
                a,
                o,
                s,
                src,
                targets,
                ref,
                voxel,
                [2 * voxel, 1.5 * voxel, 1.5 * voxel],
                sn,
                eyes,
                thick,
                second,
            )
        explained = float((mov_pool & mov2).sum() / max(mov_pool.sum(), 1))
        return a, o, s, rms, inl, thick, src, explained

    # First as one face seen in every frame; then, with the camera position, whether a frame
    # sees the link's other face (a door past the camera's line of sight) is judged on that
    # joint, and only then is the link refined with its other face (from the stage 2 start).
    # Judged on the stage 2 states, as before, the frames of a poorly tracked link (the
    # Microwave_7236's door, whose opening reveals the oven's inside: states 20 to 50 degrees
    # off) seemed to see the other side, and the fitted thickness (80 to 100 mm) took the axis
    # 20 to 230 mm off for 2 of 3 random_state values (2 mm as one face). Elsewhere, leaving out
    # what a frame sees edge-on or what hides itself measured no better (car door, 6 seeds: 2.5
    # -> 5.3 mm median), so the view point is not used when no frame sees the other face.
    start = (a, o, s, win, src)

    def same_side_start(start, other_side: list[int]):
        """The start of the refinement with the other face: the screw axis of the tracked poses
        of the frames that see the reference frame's face. In the frames that see the other face
        stage 2's rigid ICP registered the reference face onto it, one thickness along the
        normal, which moved the axis point; from that start the thickness search fitted the
        dishwasher's 50 mm door as 5 to 7 mm thick and put the axis 34 to 37 mm off (8 of 12
        runs: 12-frame recordings, seeds 0-3, random states 0-2; 0.0 to 8.4 mm from this start,
        the thickness 55 to 62 mm).
        Every tracked frame's state is the rotation of its pose about the new axis. The start is
        kept when those frames alone do not show the rotation."""
        a0, _o0, _s0, win0, src0 = start
        seen_other = set(other_side)
        same = [k for k in ok if k not in seen_other]
        sc = _screw(poses, [ref, *same], ref, src0, min_sweep_deg)
        if sc is None or sc[0] is not JointType.REVOLUTE:
            return start
        a_s, o_s = (sc[1], sc[2]) if sc[1] @ a0 >= 0 else (-sc[1], sc[2])
        # the same-side frames' screw axis must agree with the start's (SCREW_AGREE_DEG): a few
        # same-side frames whose rotations barely differ gave an axis 69 degrees off (the
        # Microwave_7236's seed 1, random state 1). Without this test 4 of the Microwave_7236's
        # 9 runs changed: 0.25 to 0.62 degrees / 1.6 to 22.2 mm (0.22 to 0.29 / 0.1 to 6.6 mm)
        if abs(float(a_s @ a0)) < math.cos(math.radians(SCREW_AGREE_DEG)):
            return start
        s_s = np.full(K, np.nan)
        s_s[ref] = 0.0
        for k in ok:
            if np.all(np.isfinite(poses[k])):
                s_s[k] = Rotation.from_matrix(poses[k][:3, :3]).as_rotvec() @ a_s
        s_s = _local_states(
            jtype, a_s, o_s, s_s, src0, targets, ref, voxel, tau, orders, win0, frozenset(small)
        )
        return a_s, o_s, s_s, win0, src0

    # its own generator, so that the refinement with the other face draws what it drew before
    gen = np.random.default_rng(None if random_state is None else [random_state, 1])
    a3, o3, s3, rms, inl, thick, src3, explained = stage3(
        *start, None, max_points, ref_pts, mov, gen
    )
    if eyes is not None:
        sn0 = _orient(_normals(src3, SRC_NORMAL_K, cl[ref]), src3, eyes[ref])
        other_side = [
            k
            for k in usable
            if k != ref
            and np.isfinite(s3[k])
            and _as_seen(jtype, a3, o3, s3[k] - s3[ref], src3, sn0, eyes[k], 0.0)[3].any()
        ]
        if other_side:
            if rev:
                start = same_side_start(start, other_side)
            a3, o3, s3, rms, inl, thick, src3, explained = stage3(
                *start, eyes, max_points, ref_pts, mov, rng
            )
        else:
            eyes = None
            info.thickness_m = 0.0
    if jtype is JointType.PRISMATIC:
        # Stage 3's point-to-plane distances do not see a slide's direction within the planes
        # the link slides along (a drawer's bottom, and its front's width when no side wall
        # shows); stage 2's slide tracking does (its point-to-point term). Of the two joints,
        # the one whose motion explains the frames' moving candidates better is kept
        # (CabinetTall_46236 drawer seed 1: 1.0 degrees after stage 2, 4.8 after stage 3).
        def slide_cost(ax, st):
            c = [
                _trim_cost(_move(jtype, ax, o, st[k] - st[ref], src), targets[k].tree, tau)
                for k in ok
                if np.isfinite(st[k])
            ]
            return float(np.median(c)) if c else math.inf

        if slide_cost(a, s) < slide_cost(a3, s3):
            a3, s3 = a, s
            info.stage2_kept = True
    a, o, s, src = a3, o3, s3, src3
    if eyes is not None:
        info.thickness_m = thick
    info.n_moving = len(src)
    info.explained_fraction = explained
    info.rms_m, info.inlier_fraction = rms, inl
    if not np.isfinite(rms):
        warnings.warn(
            "Joint refinement found no correspondences; keeping the coarse joint",
            ConvergenceWarning,
            stacklevel=2,
        )
        info.reason = "no correspondences"
        return done(joints, fs_in)

    # --- output in the node-trace convention: state 0 at the first usable frame ---------------
    first = usable[0]
    s = s - s[first]
    fin = s[np.isfinite(s)]
    if np.median(fin) < 0:  # opening direction positive
        a, s = -a, -s
        fin = -fin
    ref_point = _move(
        jtype, a, o, s[first] - s[ref] if np.isfinite(s[ref]) else 0.0, src.mean(axis=0)[None, :]
    )[0]
    # revolute origin: the axis point nearest the moving points' centroid
    origin = o + ((ref_point - o) @ a) * a if jtype is JointType.REVOLUTE else ref_point
    out = Joint(
        type=jtype,
        axis=a,
        origin=origin,
        lower=float(fin.min()),
        upper=float(fin.max()),
        name=coarse.name,
        parent=coarse.parent,
        reference_point=ref_point,
    )
    info.refined = True
    return done([out], s[:, None])
