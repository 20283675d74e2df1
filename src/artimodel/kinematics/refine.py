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
   frames' moving candidates leave out is taken at full density (:func:`_static_points`).
2. **Tracking** (joint-free): the moving points are registered to every frame by rigid
   point-to-plane ICP (Huber weights, trimmed correspondences), frame after frame in time order
   from the reference with a constant-velocity prediction, against the frame's points that the
   static part does not explain; frames whose moving part has less than a quarter of the
   reference's points (a door seen edge-on), or none, are left to stage 3. They are also
   tracked by translations alone (:func:`_track_translation`). Each tracking gives a joint:
   the screw axis of the rigid poses (the principal direction of the rotation vectors and the
   least-squares rotation centre, revolute when the rotations reach ``min_sweep_deg``; of all
   frames, or only of those whose rotations agree, :func:`_screw`), or the principal direction
   of the translations (prismatic); every frame's state is then searched along it, and the
   joint whose motion explains the frames' moving candidates best (median symmetric trimmed
   distance) is taken, the slide on a tie (fewer parameters). The moving points are then
   re-chosen with that joint's motion (the points it explains better than staying put) and
   tracked once more (``retrack``); when it explains fewer than 10, nothing is refined ("no
   moving part": points that leave the frames without moving, hidden by the arm or dropped by
   the segmentation). This stage does not use the coarse joint, so it recovers from a coarse
   axis that is far off, or of the wrong type, or from none (``joints=[]``).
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

**What the frames' depth images show** (``views``). A reference point missing from the clouds
of the frames that differ most is no evidence that it moved where that frame's camera does not
see its place (the arm in front of it), nor where the depth image shows a surface in its place
that the object cloud lacks (the segmentation dropped a piece the arm cut off); a surface the
object cloud holds is left to the cloud distance (a thin lever lying on its body, turned away,
leaves its place at the body's surface). Both tests (:func:`_sighted`, :mod:`.visibility`,
margin ``HIDE_MARGIN_M``) decide stage 1 and the moving points' re-choices. Faucet_148, seeds
0-2, its rest frame (the arm parked) the reference, moving reference points of stage 1 by
ground-truth label (one-off ``/tmp/lead9/stage1.py``): body 800-831 and lever 9-24 without the
images, body 0 and lever 278-283 with them. A synthetic lever on a box whose front an arm-like
plate hides, or the segmentation drops, in the frames that differ most (seeds 0-2, one-off
``/tmp/lead9/t/masks.py``; the tests assert seed 0): box points of stage 1 643-880 -> 0-2, of
the re-choice with the true joint 21-22 -> 2-3, the lever's kept. The pipeline asks for them
only where the clouds alone show no moving part (``artimodel.pipeline._joint_from_clouds``: in
every search they moved joints found without them).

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
from ..geometry import rotation_about_axis, voxel_downsample
from ..types import Joint, JointType
from ..validation import check_points
from .visibility import DepthView, hidden_mask, in_place_mask

__all__ = ["RefineInfo", "refine_joints_from_clouds"]

#: Raw reference-cloud neighbours of each moving reference point whose PCA gives its normal. The
#: residuals are point-to-plane along the moved reference normals and the frames' normals
#: together (``SYM_AGREE_DEG``): normals of the downsampled frames (10 neighbours) alone carry the
#: Kinect depth terraces (disparity steps of 15 mm at 2.3 m) and biased the axis by 0.5 to 0.9
#: degrees on the simulated doors (0.2 to 0.5 with these).
SRC_NORMAL_K = 30

#: The joint optimisation measures each residual along the unit sum of the moved reference normal
#: and the frame's normal at the correspondence (symmetric point-to-plane,
#: :func:`_symmetric_normals`) where the two lie within this many degrees of each other; the
#: reference's alone elsewhere. Each normal carries its own cloud's errors, and errors that
#: differ over the link bias the axis (a uniform tilt does not): on the CabinetTall_46236 door
#: (a 0.18 x 0.3 m face seen at 50 degrees of incidence) the reference normals lie 7 degrees
#: (rms) off the door's plane, 10 degrees along its top edge, which the cabinet's top plate
#: adjoins in the reference frame (the closed door); the frames' normals 13 degrees, other
#: errors in other frames. Started from the true joint, the optimum along the reference normals
#: lay 0.65 to 1.2 degrees off (4 runs; 0.2 along the door plane's normal), the refined axis 0.06
#: to 3.0 degrees (9 runs: seeds 0-2, random states 0-2); with the sum, 0.06 to 1.2 (the test
#: with normals tilted along one edge: 0.30-0.92 -> 0.06-0.48). Where they disagree by more,
#: one straddles two faces (a narrow strip, a 3 cm beam: the frames' 10 downsampled neighbours
#: span 2 voxels); the sum everywhere moved the synthetic phone arm's distal axis point by 3 to
#: 7 mm (the test's seeds 1 and 5: 0.4 / 2.7 -> 7.5 / 5.2 mm; 3.1 / 0.9 mm with this limit).
#: Revolute joints only: a slide's direction is seen only through the few faces not parallel to
#: it (the CabinetTall_46236 drawer's 4 cm front strip), and the sum took that drawer's seed 0
#: from 0.3-0.5 to 1.7-1.8 degrees (random states 0-2). The plates' weakly observed axis
#: position (module docstring) moved with it (measured before ``SECOND_REF_SHARE``, which took
#: the cabinet door to 2.1 mm), 9 runs each, median (max) mm: cabinet door 7.6 (21.5) -> 11.6
#: (33.3), car door 1.0 (7.2) -> 3.6 (5.3), dishwasher 3.8 (7.3) -> 1.8 (2.6),
#: Microwave_7236 8.0 (46.9) -> 7.6 (31.5); the axes' medians within 0.08 degrees.
SYM_AGREE_DEG = 60.0

#: A frame moves the links of a chain rigidly with the reference frame when the tracked moving
#: points find a frame point within 1.5 voxels at least this share as often as in the frames
#: next to the reference (simulated phone arm: 0.8 to 0.95 of that level while only the root
#: moves, below 0.6 once the distal link has turned by 10 degrees).
CHAIN_RIGID = 0.8

#: ... and when a second rigid motion of the points the first leaves unexplained explains at most
#: this share of all points (phone arm: 0.01 to 0.10 while only the root moves, 0.12 to 0.27 at
#: the distal link's fastest steps; a link turning within its own plane gains little).
CHAIN_SECOND = 0.11

#: With coarse states of a chain, a step between frames is rigid while no child joint's coarse
#: state changes by more than this share of its range.
COARSE_STILL = 0.02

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

#: Rounds of correspondences at the last radius that the joint optimisation adds to its radius
#: schedule while the axis still turns by more than ``OPT_SETTLED_DEG`` (or the axis point moves
#: by more than 0.05 voxel) from one round to the next.
OPT_EXTRA_ROUNDS = 8
OPT_SETTLED_DEG = 0.02

#: Tracked rotations whose axes lie within this many degrees of each other agree on the joint
#: (:func:`_screw`); a frame left out is taken as lost by the tracking (NaN state: followed
#: along the joint from its neighbours).
SCREW_AGREE_DEG = 15.0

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

#: The pool of reference points that the moving points are drawn from holds at most this many
#: times ``max_points`` (:func:`_reference_points`); when fewer than ``max_points`` of them
#: move, at most ``REF_POOL_MAX`` times. A small link on a large object (the CabinetTall_46236
#: drawer, 5 % of the cloud) kept 140 to 230 moving points of the small pool and came out 2 to
#: 66 degrees off; with all 7400 reference points, 540 to 600 and 0.2 to 4.7 degrees. The large
#: pool for every object moved the dishwasher's axis from 0.1-1.6 to 1.2-3.7 degrees (seeds
#: 0-1, random states 0-1).
REF_POOL = 4
REF_POOL_MAX = 20

#: With the link's other face (``view_point``, and a frame sees it) the joint optimisation also
#: moves the moving points of a second reference frame to every other frame, the reference
#: frame included (:func:`_second_reference`), this share of ``max_points`` of them. Why: a
#: door's reference frame is its closed one, which sees only faces parallel to the door (its
#: front, the handle's front); their point-to-plane distances see a shift d of the axis only
#: through the plane offsets (n(t) - n(0)) . d, and with the thickness a free parameter the
#: frames that see the back face say little about d: along the direction that the front-face
#: frames leave free (near the closed door's normal) axis point and thickness trade off (the
#: cabinet door: module docstring). A frame opened part way sees faces across the door (its
#: free edge, the handle's sides), whose distances see the axis's in-plane shift (R(t) - I) d
#: in the other frames. Measured in the module docstring.
SECOND_REF_SHARE = 0.5

#: The second reference frame is the one farthest in state from the reference of those that see
#: directly (not edge-on, not the other face) at least this share of the reference's moving
#: points and show at least a quarter as many moving candidates. Among all frames (an 80-degree
#: frame that sees the cabinet door's back face) it helped less: cabinet door seed 2, 28, 7
#: and 10 mm (random states 0-2) against 0.4, 2.1 and 5.9.
SECOND_REF_DIRECT = 0.5

#: Largest link thickness (distance between a face and the face behind it) searched [m].
MAX_THICKNESS_M = 0.1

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


# ----------------------------------------------------------------------------------------------
# small helpers


def _normals(
    pts: NDArray, k: int = 10, cloud: NDArray | None = None, tree: cKDTree | None = None
) -> NDArray:
    """Unit normals at ``pts`` by PCA of their k nearest neighbours in ``cloud`` (default
    ``pts`` itself; ``tree``: its k-d tree, when already built), shape (n_points, 3)."""
    cloud = pts if cloud is None else cloud
    k = min(k, len(cloud))
    if k < 3:
        return np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    _, idx = (tree if tree is not None else cKDTree(cloud)).query(pts, k=k)
    nb = cloud[idx] - cloud[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vec = np.linalg.eigh(cov)
    return vec[:, :, 0]


def _skew(v: NDArray) -> NDArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _perp_basis(a: NDArray) -> tuple[NDArray, NDArray]:
    t = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(a, t)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def _apply(T: NDArray, pts: NDArray) -> NDArray:
    return pts @ T[:3, :3].T + T[:3, 3]


@dataclass
class _Frame:
    pts: NDArray  # downsampled cloud, (n, 3)
    nrm: NDArray  # its normals, (n, 3)
    tree: cKDTree


def _reference_points(
    frame: _Frame, rng: np.random.Generator, max_points: int, pool: int = REF_POOL
) -> NDArray:
    """The reference frame's (downsampled) points, at most ``pool * max_points`` of them."""
    pts = frame.pts
    if len(pts) > pool * max_points:
        pts = pts[np.sort(rng.choice(len(pts), pool * max_points, replace=False))]
    return pts


def _icp(
    src: NDArray,
    frame_pts: NDArray,
    frame_nrm: NDArray,
    tree: cKDTree,
    T0: NDArray,
    radii: list[float],
    huber: float,
    w_point: float = 0.1,
) -> tuple[NDArray, float]:
    """Rigid point-to-plane ICP (with a small point-to-point term so that a plate does not slide
    within its plane). Returns the pose and the inlier fraction at the last radius."""
    T = T0.copy()
    frac = 0.0
    for rad in radii:
        for _ in range(3):
            p = _apply(T, src)
            d, j = tree.query(p, k=1, distance_upper_bound=rad)
            ok = np.isfinite(d)
            frac = float(ok.mean())
            if ok.sum() < 6:
                return T, frac
            p, q, n = p[ok], frame_pts[j[ok]], frame_nrm[j[ok]]
            r_pl = np.einsum("ij,ij->i", n, p - q)
            w = np.minimum(1.0, huber / np.maximum(np.abs(r_pl), 1e-12))
            A = np.hstack([np.cross(p, n), n])  # d r / d (omega, t)
            H = (A * w[:, None]).T @ A
            g = (A * w[:, None]).T @ r_pl
            # point-to-point term (weight w_point): r = p - q, J = [-[p]x, I]
            dq = p - q
            Hp = np.zeros((6, 6))
            gp = np.zeros(6)
            S = np.einsum("ni,nj->ij", p, p)
            sp = p.sum(axis=0)
            m = len(p)
            # sum over points of J^T J and J^T r with J = [-[p]x, I]
            Hp[:3, :3] = np.trace(S) * np.eye(3) - S
            Hp[:3, 3:] = _skew(sp)
            Hp[3:, :3] = -_skew(sp)
            Hp[3:, 3:] = m * np.eye(3)
            gp[:3] = np.cross(p, dq).sum(axis=0)
            gp[3:] = dq.sum(axis=0)
            H = H + w_point * Hp + 1e-9 * np.eye(6)
            g = g + w_point * gp
            x = -np.linalg.solve(H, g)
            dT = np.eye(4)
            dT[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
            dT[:3, 3] = x[3:]
            T = dT @ T
            if np.linalg.norm(x[:3]) < 1e-5 and np.linalg.norm(x[3:]) < 1e-5:
                break
    return T, frac


def _wrap(jtype: JointType, s: NDArray, ref: int) -> NDArray:
    """Revolute states relative to the reference frame's, wrapped to (-pi, pi]."""
    if jtype is not JointType.REVOLUTE:
        return s
    rel = s - s[ref]
    return s[ref] + (rel + math.pi) % (2 * math.pi) - math.pi


def _irls(resid, jac, x0: NDArray, scale: float, n_iter: int = 12) -> tuple[NDArray, NDArray]:
    """Levenberg-Marquardt on Huber-weighted (iteratively reweighted) least squares.

    Returns the parameters and the residuals there. The normal equations are tiny (a few axis
    parameters plus one state per frame), so this costs about one residual evaluation per step
    (``scipy.optimize.least_squares`` spends most of its time in an SVD of the tall Jacobian).
    ``jac(x, r)`` gets the residuals at ``x`` as well (for its finite differences).
    """

    def huber_cost(r: NDArray) -> float:
        a = np.abs(r)
        return float(np.sum(np.where(a <= scale, 0.5 * r**2, scale * (a - 0.5 * scale))))

    x = x0.copy()
    r = resid(x)
    cost = huber_cost(r)
    lam = 1e-3
    for _ in range(n_iter):
        J = jac(x, r)
        w = np.minimum(1.0, scale / np.maximum(np.abs(r), 1e-12))
        Jw = J * w[:, None]
        H = Jw.T @ J
        g = Jw.T @ r
        improved = False
        for _try in range(6):
            dx = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            xn = x + dx
            rn = resid(xn)
            cn = huber_cost(rn)
            if cn < cost:
                x, r, cost = xn, rn, cn
                lam = max(lam / 3.0, 1e-7)
                improved = True
                break
            lam *= 10.0
        if not improved or np.max(np.abs(dx)) < 1e-7:
            break
    return x, r


def _rodrigues(a: NDArray, angle: float) -> NDArray:
    """Rotation matrix about unit ``a`` (no input checks: the inner loop)."""
    K = _skew(a)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _move(jtype: JointType, a: NDArray, o: NDArray, s: float, pts: NDArray) -> NDArray:
    if jtype is JointType.REVOLUTE:
        return (pts - o) @ _rodrigues(a, s).T + o
    return pts + s * a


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


def _symmetric_normals(n_src: NDArray, n_frame: NDArray) -> NDArray:
    """The point-to-plane directions of the joint optimisation, shape (n, 3): the unit sum of
    the moved reference normals ``n_src`` and the frame's normals at the correspondences
    ``n_frame`` (turned to the reference's side: PCA normals have no sign), the symmetric
    objective of Rusinkiewicz (2019, "A symmetric objective function for ICP"); the reference's
    alone where the two lie more than ``SYM_AGREE_DEG`` apart (one of them straddles two faces:
    an edge, a narrow strip)."""
    dot = np.einsum("ij,ij->i", n_src, n_frame)
    m = n_src + np.where(dot < 0.0, -1.0, 1.0)[:, None] * n_frame
    m /= np.linalg.norm(m, axis=1, keepdims=True)  # two unit vectors within 90 deg: >= sqrt(2)
    agree = np.abs(dot) >= math.cos(math.radians(SYM_AGREE_DEG))
    return np.where(agree[:, None], m, n_src)


def _orient(nrm: NDArray, pts: NDArray, eye: NDArray | None) -> NDArray:
    """Normals turned towards ``eye`` (unchanged without one)."""
    if eye is None:
        return nrm
    sign = np.sign(np.einsum("ij,ij->i", nrm, eye - pts))
    return nrm * np.where(sign == 0, 1.0, sign)[:, None]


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


def _trim_cost(p: NDArray, tree: cKDTree, tau: float, keep: float = 0.7) -> float:
    """Symmetric trimmed distance between moved points ``p`` and a target (its tree): the mean of
    the smallest ``keep`` share of the nearest-neighbour distances (capped at tau) both ways, so
    that a state which leaves much of the target unexplained costs as much as one that leaves
    the moved points unmatched."""

    def trim(d: NDArray) -> float:
        d = np.minimum(d, tau)
        m = max(1, int(keep * len(d)))
        return float(np.mean(np.partition(d, m - 1)[:m]))

    d1 = tree.query(p, k=1, distance_upper_bound=tau)[0]
    tgt = tree.data
    if len(tgt) > 2 * len(p):
        tgt = tgt[:: len(tgt) // len(p)]
    d2 = cKDTree(p).query(tgt, k=1, distance_upper_bound=tau)[0]
    return 0.5 * (trim(d1) + trim(d2))


def _screw(
    poses: NDArray,
    ks: list[int],
    ref: int,
    src: NDArray,
    min_sweep_deg: float,
    force: bool = False,
    mode: str = "all",
):
    """Joint (type, axis, point, states of ``ks``) from tracked poses; None when the motion is
    still too small to tell (unless ``force``).

    Frames where the tracking lost the link (a door seen edge-on registered onto what its
    opening reveals, and the frames after it; or the first frames, held back by points that
    vanish without moving) turn about other axes. ``mode`` says which frames' rotations give
    the axis: ``"all"``; ``"sequential"``, in tracking order (outward from the reference, as
    the errors pile up), each big rotation that agrees with the axis of those taken before it
    (within ``SCREW_AGREE_DEG``); ``"consensus"``, the largest set of big rotations that agree
    with one of them. The states of the frames left out are NaN. (Measured: Microwave_7236
    seed 0, frames 12-19 of 20 tracked 75-86 degrees off, the axis of all 77 degrees off;
    seed 2, a drift of 10 to 45 degrees from frame 7 on, where the largest agreeing set is the
    drifted frames'; no rule fits every case, the caller compares the joints they give.)
    """
    ks = [k for k in ks if np.all(np.isfinite(poses[k]))]
    rotvecs = np.array([Rotation.from_matrix(poses[k][:3, :3]).as_rotvec() for k in ks])
    trans = np.array([poses[k][:3, 3] for k in ks])
    angles = np.linalg.norm(rotvecs, axis=1)
    c = src.mean(axis=0)
    big = np.flatnonzero(angles > math.radians(0.5 * min_sweep_deg))
    inl = np.ones(len(ks), bool)
    cos_agree = math.cos(math.radians(SCREW_AGREE_DEG))
    if mode == "sequential":
        acc: list[int] = []
        for i in sorted(big, key=lambda i: (abs(ks[i] - ref), ks[i])):
            if acc:
                a_acc = np.linalg.svd(rotvecs[acc], full_matrices=False)[2][0]
                if abs(rotvecs[i] @ a_acc) < angles[i] * cos_agree:
                    inl[i] = False
                    continue
            acc.append(i)
    elif mode == "consensus" and len(big) >= 2:
        dirs = rotvecs[big] / angles[big, None]
        agree = np.abs(dirs @ dirs.T) >= cos_agree
        inl[big[~agree[int(np.argmax(agree.sum(axis=1) + 1e-3 * angles[big]))]]] = False
    if np.degrees(angles[inl].max()) >= min_sweep_deg:
        a = np.linalg.svd(rotvecs[inl], full_matrices=False)[2][0]
        if rotvecs[inl][np.argmax(angles[inl])] @ a < 0:
            a = -a
        big = [
            i for i in range(len(ks)) if inl[i] and angles[i] > math.radians(0.5 * min_sweep_deg)
        ]
        A = [np.eye(3) - poses[ks[i]][:3, :3] for i in big] + [a[None, :]]
        b = [trans[i] for i in big] + [np.array([a @ c])]
        o = np.linalg.lstsq(np.vstack(A), np.concatenate(b), rcond=None)[0]
        return JointType.REVOLUTE, a, o, np.where(inl, rotvecs @ a, np.nan)
    # displacement of the moving points' centroid (a small rotation adds to it)
    disp = np.array([poses[k][:3, :3] @ c + poses[k][:3, 3] - c for k in ks])
    if not force and np.linalg.norm(disp, axis=1).max() < 1e-3:
        return None
    a = np.linalg.svd(disp, full_matrices=False)[2][0]
    if disp[np.argmax(np.abs(disp @ a))] @ a < 0:
        a = -a
    return JointType.PRISMATIC, a, c, disp @ a


def _best_along_screw(
    screw, src: NDArray, tree: cKDTree, T0: NDArray, voxel: float, tau: float
) -> NDArray:
    """The pose on the provisional joint (grid of states around the prediction ``T0``) whose
    moved points lie nearest the target: a 1-D search that survives frames where tracking lost
    the link."""
    jtype, a, o, st = screw
    c = src.mean(axis=0)
    if jtype is JointType.REVOLUTE:
        s_pred = Rotation.from_matrix(T0[:3, :3]).as_rotvec() @ a
        grid = s_pred + np.radians(np.arange(-40.0, 40.1, 2.0))
    else:
        s_pred = (T0[:3, :3] @ c + T0[:3, 3] - c) @ a
        span = max(float(np.nanmax(st) - np.nanmin(st)), 10 * voxel)
        grid = s_pred + np.linspace(-0.5 * span, 0.5 * span, 41)
    sub = src[:: max(1, len(src) // 200)]
    costs = [_trim_cost(_move(jtype, a, o, g, sub), tree, tau) for g in grid]
    g = grid[int(np.argmin(costs))]
    T = np.eye(4)
    if jtype is JointType.REVOLUTE:
        R = rotation_about_axis(a, g)
        T[:3, :3], T[:3, 3] = R, o - R @ o
    else:
        T[:3, 3] = g * a
    return T


def _local_states(
    jtype,
    a,
    o,
    s,
    src,
    frames,
    ref,
    voxel,
    tau,
    orders,
    window,
    predict: frozenset = frozenset(),
    sight: tuple | None = None,
) -> NDArray:
    """Search every frame's state on a 1-D grid within ``window`` of a centre, frame after frame
    in time order outward from the reference: the centre is the frame's current state, or for
    the frames in ``predict`` (and unknown ones) the previous frame's state plus its last step.
    A local window, not a global grid: a frame that shows little of the link (a door seen edge-on)
    matches many states, and only continuity in time tells them apart. ``sight``: (normals of
    ``src``, per-frame eyes, thickness) for :func:`_as_seen`, or None."""
    s = s.copy()
    step = math.radians(0.5) if jtype is JointType.REVOLUTE else voxel / 4
    sub = src[:: max(1, len(src) // 150)]
    nsub, eyes, thick = (None, None, 0.0) if sight is None else sight
    if nsub is not None:
        nsub = nsub[:: max(1, len(src) // 150)]
    for order in orders:
        hist = [ref]
        for k in order:
            f = frames[k]
            if f is None:
                continue
            if k in predict or not np.isfinite(s[k]):
                vel = s[hist[-1]] - s[hist[-2]] if len(hist) >= 2 else 0.0
                centre = s[hist[-1]] + vel
            else:
                centre = s[k]

            eye = None if eyes is None else eyes[k]

            def cost(g: float, f=f, eye=eye) -> float:
                m = _as_seen(jtype, a, o, g - s[ref], sub, nsub, eye, thick)[0]
                return _trim_cost(m, f.tree, tau) if len(m) else tau

            coarse = centre + np.arange(-window, window + step, 4 * step)
            c = np.array([cost(g) for g in coarse])
            g0 = coarse[int(np.argmin(c))]
            fine = g0 + np.arange(-4 * step, 4.5 * step, step)
            c = np.array([cost(g) for g in fine])
            s[k] = fine[int(np.argmin(c))]
            hist.append(k)
    return s


# ----------------------------------------------------------------------------------------------
# stage 3: joint optimisation


def _optimise(
    jtype: JointType,
    a0: NDArray,
    o0: NDArray,
    s0: NDArray,
    src: NDArray,
    frames: list[_Frame | None],
    ref: int,
    voxel: float,
    radii: list[float],
    src_nrm: NDArray | None = None,
    eyes: NDArray | None = None,
    thick: float | None = 0.0,
    second: tuple[int, NDArray, NDArray] | None = None,
) -> tuple[NDArray, NDArray, NDArray, float, float, float | None]:
    """Axis, origin and states (``s[ref]`` fixed) minimising the robust point-to-plane distance
    of the moved reference points to every frame, along ``src_nrm`` (the reference points'
    normals, moved with them) or else the frame's normals at the correspondences.

    With ``eyes`` (camera position per frame, shape (n_frames, 3)) and ``src_nrm`` (oriented
    towards the reference frame's camera), each frame sees each moved point as
    :func:`_as_seen` says: points seen edge-on are left out, and points whose face has turned
    away are matched to the face behind, ``thick`` farther, with ``thick`` optimised with the
    joint (a door's front face registered onto its back face, one thickness away, biased the
    axis position by 20 to 45 mm); with ``thick=None`` they are left out.

    ``second``: (frame index ``r2``, points shape (n2, 3), normals shape (n2, 3) oriented
    towards ``eyes[r2]``), the moving points of a second reference frame (``SECOND_REF_SHARE``),
    moved from ``r2`` to every other frame (the reference frame included) by ``s[k] - s[r2]``
    with the same joint; ``s[r2]`` is then a parameter of both sets of residuals. Returns (axis,
    origin, states, rms, inliers, thickness)."""
    K = len(frames)
    a, o, s = a0.copy(), o0.copy(), s0.copy()
    rev = jtype is JointType.REVOLUTE
    n_geo = 4 if rev else 2
    rms = inl = math.nan
    sighted = eyes is not None and src_nrm is not None
    sources = [(ref, src, src_nrm)]
    if second is not None and sighted and np.isfinite(s0[second[0]]) and second[0] != ref:
        sources.append(second)
    # the radius schedule, then the last radius again until the joint settles: each round
    # re-finds the correspondences once, and a tilted start needs more rounds than the schedule
    # has (CabinetTall_46236 door: 3.9 degrees after the schedule, 1.5 after 4 more rounds)
    sched = list(radii) + [radii[-1]] * OPT_EXTRA_ROUNDS
    for i_rad, rad in enumerate(sched):
        a_prev, o_prev = a.copy(), o.copy()
        e1, e2 = _perp_basis(a)
        # correspondences at the current estimate: (frame k, source frame j, moved points'
        # reference positions, frame points, directions, flipped)
        pairs = []
        n_in = n_all = 0
        for j, pts_j, nrm_j in sources:
            use = [k for k in range(K) if frames[k] is not None and k != j and np.isfinite(s[k])]
            for k in use:
                p, nk, keep, flip = _as_seen(
                    jtype, a, o, s[k] - s[j], pts_j, nrm_j, eyes[k] if sighted else None, thick
                )
                d, jj = frames[k].tree.query(p, k=1, distance_upper_bound=rad)
                ok = np.isfinite(d)
                n_in += int(ok.sum())
                n_all += len(p)
                if ok.sum() >= 3:
                    kidx = np.flatnonzero(keep) if keep is not None else np.arange(len(p))
                    fl_all = flip.astype(np.float64) if flip is not None else np.zeros(len(p))
                    if nrm_j is None:  # the frame's normals
                        nt = frames[k].nrm[jj[ok]]
                    else:  # the reference's, moved with the link (and the frame's: a turn)
                        if nk is None:
                            nk = nrm_j @ _rodrigues(a, s[k] - s[j]).T if rev else nrm_j
                        nt = _symmetric_normals(nk[ok], frames[k].nrm[jj[ok]]) if rev else nk[ok]
                    q, fl = frames[k].pts[jj[ok]], fl_all[ok]
                    pairs.append((k, j, pts_j[kidx[ok]], q, nt, fl))
        inl = n_in / max(n_all, 1)
        if not pairs:
            break
        # one state parameter per frame (relative to the reference's), in order of appearance
        col: dict[int, int] = {}
        for k, j, *_r in pairs:
            for f in (k, j):
                if f != ref and f not in col:
                    col[f] = n_geo + len(col)
        # the thickness is a parameter when enough matched points see the other face
        fit_t = sighted and thick is not None and sum(float(pr[5].sum()) for pr in pairs) >= 20
        n_par = n_geo + len(col) + int(fit_t)
        rows = np.cumsum([0] + [len(pr[2]) for pr in pairs])
        blocks = [(col.get(k, -1), col.get(j, -1), p, q, n, fl) for k, j, p, q, n, fl in pairs]

        def unpack(x: NDArray, a=a, o=o, e1=e1, e2=e2) -> tuple[NDArray, NDArray]:
            ax = a + x[0] * e1 + x[1] * e2
            ax = ax / np.linalg.norm(ax)
            org = o + (x[2] * e1 + x[3] * e2 if rev else 0.0)
            return ax, org

        def state(x: NDArray, c: int) -> float:
            return x[c] if c >= 0 else 0.0  # -1: the reference frame

        def resid(
            x: NDArray, blocks=blocks, unpack=unpack, fit_t=fit_t, th0=thick or 0.0
        ) -> NDArray:
            ax, org = unpack(x)
            th = x[-1] if fit_t else th0
            out = []
            for ck, cj, p, q, n, fl in blocks:
                m = _move(jtype, ax, org, state(x, ck) - state(x, cj), p)
                # a point matched to the face behind lies ``th`` farther along -n
                out.append(np.einsum("ij,ij->i", n, m - q) - th * fl)
            return np.concatenate(out)

        def jac(
            x: NDArray,
            r0: NDArray,
            blocks=blocks,
            unpack=unpack,
            rows=rows,
            e1=e1,
            e2=e2,
            n_par=n_par,
            fit_t=fit_t,
        ) -> NDArray:
            J = np.zeros((rows[-1], n_par))
            for c in (0, 1):  # axis direction: forward differences
                xh = x.copy()
                xh[c] += 1e-6
                J[:, c] = (resid(xh) - r0) / 1e-6
            ax, org = unpack(x)
            for i, (ck, cj, p, _q, n, fl) in enumerate(blocks):
                sl = slice(rows[i], rows[i + 1])
                if fit_t:
                    J[sl, -1] = -fl
                if rev:
                    R = _rodrigues(ax, state(x, ck) - state(x, cj))
                    v = (p - org) @ R.T
                    d_s = np.einsum("ij,ij->i", n, np.cross(ax, v))
                    J[sl, 2] = n @ (e1 - R @ e1)
                    J[sl, 3] = n @ (e2 - R @ e2)
                else:
                    d_s = n @ ax
                if ck >= 0:
                    J[sl, ck] += d_s
                if cj >= 0:
                    J[sl, cj] -= d_s
            return J

        x0 = np.zeros(n_par)
        for f, c in col.items():
            x0[c] = s[f] - s[ref]
        if fit_t:
            x0[-1] = thick
        xs, r = _irls(resid, jac, x0, voxel)
        a, o = unpack(xs)
        for f, c in col.items():
            s[f] = s[ref] + xs[c]
        if fit_t:
            thick = float(np.clip(xs[-1], 0.0, MAX_THICKNESS_M))
        s = _wrap(jtype, s, ref)
        rms = float(np.sqrt(np.mean(r**2))) if len(r) else math.nan
        moved = math.degrees(math.acos(min(1.0, abs(float(a @ a_prev)))))
        shift = float(np.linalg.norm(np.cross(o - o_prev, a))) if rev else 0.0
        if i_rad >= len(radii) - 1 and moved < OPT_SETTLED_DEG and shift < 0.05 * voxel:
            break
    return a, o, s, rms, inl, thick


# ----------------------------------------------------------------------------------------------


#: Tracking a frame, a start other than the constant-velocity prediction wins only when its
#: trimmed cost is below this fraction of the prediction's (continuity: the prediction wins
#: unless clearly worse).
PREDICTION_MARGIN = 0.8


def _outward(usable: list[int], ref: int, small: set[int]):
    """The frames to track one after the other: the ``usable`` ones not in ``small``, in time
    order outward from ``ref`` on each side, each with ``hist``, the frames tracked before it on
    its side (``ref`` first; the frame is appended once the caller has tracked it)."""
    pos = usable.index(ref)
    for order in (usable[pos + 1 :], usable[:pos][::-1]):
        hist = [ref]
        for k in order:
            if k not in small:
                yield k, hist
                hist.append(k)


def _track(
    poses: NDArray,
    src: NDArray,
    targets: list[_Frame | None],
    usable: list[int],
    ref: int,
    small: set[int],
    voxel: float,
    tau: float,
    min_sweep_deg: float,
    radii_track: list[float],
) -> None:
    """Stage 2: register ``src`` (reference frame) to every usable frame not in ``small`` by
    rigid ICP, frame after frame in time order outward from ``ref`` with a constant-velocity
    prediction (and a pose on the provisional screw axis as a further start). Fills ``poses``
    (shape (n_frames, 4, 4)) in place; ``poses[ref]`` must be the identity."""
    for k, hist in _outward(usable, ref, small):
        prev = poses[hist[-1]]
        if len(hist) >= 2:  # constant velocity per frame index
            prev2 = poses[hist[-2]]
            step = prev @ np.linalg.inv(prev2)
            n_step = abs(k - hist[-1]) / max(abs(hist[-1] - hist[-2]), 1)
            rv = Rotation.from_matrix(step[:3, :3]).as_rotvec() * n_step
            dT = np.eye(4)
            dT[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
            dT[:3, 3] = step[:3, 3] * n_step
            T0 = dT @ prev
        else:
            T0 = prev
        screw = _screw(poses, hist, ref, src, min_sweep_deg) if len(hist) >= 3 else None
        inits = [T0, prev]
        if screw is not None:
            inits.append(_best_along_screw(screw, src, targets[k].tree, T0, voxel, tau))
        best = None
        for i_init, init in enumerate(inits):
            T, _frac = _icp(
                src,
                targets[k].pts,
                targets[k].nrm,
                targets[k].tree,
                init,
                radii_track,
                huber=voxel,
            )
            cost = _trim_cost(_apply(T, src), targets[k].tree, tau)
            if i_init > 0:
                cost = cost / PREDICTION_MARGIN
            if best is None or cost < best[1]:
                best = (T, cost)
        poses[k] = best[0]


def _icp_translation(
    src: NDArray, frame: _Frame, t0: NDArray, radii: list[float], huber: float, w_point: float = 0.1
) -> NDArray:
    """Translation-only ICP (point-to-plane, Huber weights, the small point-to-point term of
    :func:`_icp`), from ``t0``; returns the translation, shape (3,)."""
    t = np.asarray(t0, dtype=np.float64).copy()
    for rad in radii:
        for _ in range(5):
            p = src + t
            d, j = frame.tree.query(p, k=1, distance_upper_bound=rad)
            ok = np.isfinite(d)
            if ok.sum() < 6:
                return t
            p, q, n = p[ok], frame.pts[j[ok]], frame.nrm[j[ok]]
            r = np.einsum("ij,ij->i", n, p - q)
            w = np.minimum(1.0, huber / np.maximum(np.abs(r), 1e-12))
            H = (n * w[:, None]).T @ n + (w_point * len(p) + 1e-9) * np.eye(3)
            g = (n * w[:, None]).T @ r + w_point * (p - q).sum(axis=0)
            dt = -np.linalg.solve(H, g)
            t = t + dt
            if np.linalg.norm(dt) < 1e-5:
                break
    return t


def _track_translation(
    poses: NDArray,
    src: NDArray,
    targets: list[_Frame | None],
    usable: list[int],
    ref: int,
    small: set[int],
    voxel: float,
    tau: float,
    radii_track: list[float],
) -> None:
    """Stage 2 for a link that slides: as :func:`_track`, with translations only (from the
    constant-velocity prediction and from the previous frame's; the lower symmetric trimmed
    cost wins, the prediction unless clearly worse). Fills ``poses`` in place."""
    for k, hist in _outward(usable, ref, small):
        prev = poses[hist[-1]][:3, 3]
        inits = [prev]
        if len(hist) >= 2:
            n_step = abs(k - hist[-1]) / max(abs(hist[-1] - hist[-2]), 1)
            inits.insert(0, prev + (prev - poses[hist[-2]][:3, 3]) * n_step)
        best = None
        for i_init, t0 in enumerate(inits):
            t = _icp_translation(src, targets[k], t0, radii_track, huber=voxel)
            cost = _trim_cost(src + t, targets[k].tree, tau)
            if i_init > 0:
                cost = cost / PREDICTION_MARGIN
            if best is None or cost < best[1]:
                best = (t, cost)
        poses[k] = np.eye(4)
        poses[k][:3, 3] = best[0]


def _static_points(ref_all: NDArray, pool: NDArray, moving: NDArray) -> NDArray:
    """The reference frame's points (all of them, ``ref_all``) whose nearest pool point is not
    moving: the static part at full density. (The pool is a subsample, about one voxel in three:
    frame points farther than 1.5 voxels from every static pool point stayed moving candidates,
    and a part that vanished without moving was slid onto the static plates around it.)"""
    if len(pool) == 0:
        return pool
    return ref_all[~moving[cKDTree(pool).query(ref_all, k=1)[1]]]


def _moving_targets(
    frames: list[_Frame | None], ref: int, static: NDArray, voxel: float, empty_none: bool = False
):
    """Each frame's points that the reference's static points do not explain (the moving link's
    candidates): correspondences to the static base would pull the link towards staying put.
    A frame with fewer than 10 candidates gets all its points, or None with ``empty_none`` (it
    shows nothing of the link: with all its points, a part that vanished without moving, slid
    within the static surfaces around it, looked like a slide)."""
    tree = cKDTree(static) if len(static) else None
    out: list[_Frame | None] = []
    for k, f in enumerate(frames):
        if f is None:
            out.append(None)
            continue
        keep = np.ones(len(f.pts), bool)
        if tree is not None:
            keep = tree.query(f.pts, k=1)[0] > 1.5 * voxel
        if keep.sum() < 10 and empty_none and k != ref:
            out.append(None)
            continue
        if keep.sum() < 10:
            keep[:] = True
        out.append(_Frame(f.pts[keep], f.nrm[keep], cKDTree(f.pts[keep])))
    return out


def _sighted(
    d: NDArray, view: DepthView | None, pts: NDArray, frame: _Frame, tol: float
) -> NDArray:
    """Distances ``d`` (shape (n,)) of ``pts`` to a frame's object cloud (``frame``), corrected
    by what the frame's depth image shows at their places (:mod:`.visibility`): NaN where it
    does not see their place (hidden: no evidence); 0 where it shows a surface in their place
    that the object cloud lacks (farther than ``tol`` from it: the segmentation dropped it). A
    surface the object cloud holds is left to ``d``: a thin lever lying on its body would
    otherwise count as in place once it has turned away. ``d`` itself without a view."""
    if view is None:
        return d
    d = d.copy()
    place = np.flatnonzero(in_place_mask(view, pts) & (d > tol))
    if len(place):
        q = view.surface_points(pts[place])
        d[place[frame.tree.query(q, k=1)[0] > tol]] = 0.0
    d[hidden_mask(view, pts)] = np.nan
    return d


def _nanmedian(D: NDArray) -> NDArray:
    """Median over axis 0 of the finite entries, NaN where a column has none."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
        return np.nanmedian(D, axis=0)


def _moving_mask_free(
    ref_pts: NDArray,
    frames: list[_Frame | None],
    ref: int,
    tau: float,
    views: list[DepthView | None] | None = None,
) -> NDArray:
    """Reference points far from the clouds of the frames that differ most (median of three).

    With ``views`` (one :class:`DepthView` or None per frame) the distances are
    :func:`_sighted`: a point counts in a frame only where its depth image sees the point's
    place empty; a point no frame of the three sees is not moving."""
    D = []
    for k, f in enumerate(frames):
        if f is None or k == ref:
            continue
        d = f.tree.query(ref_pts, k=1)[0]
        D.append(d if views is None else _sighted(d, views[k], ref_pts, f, tau))
    if not D:
        return np.zeros(len(ref_pts), bool)
    D = np.asarray(D)
    diff = (tau < D).mean(axis=1)  # NaN (no evidence) compares False
    far = np.argsort(-diff)[: min(3, len(D))]
    return (np.median(D[far], axis=0) if views is None else _nanmedian(D[far])) > tau


def _moving_mask_joint(
    jtype,
    a,
    o,
    s,
    ref_pts: NDArray,
    frames,
    ref: int,
    voxel: float,
    n_test: int = 4,
    sight: tuple | None = None,
    views: list[DepthView | None] | None = None,
) -> NDArray:
    """Reference points the joint's motion explains better than staying static (median over the
    frames whose states differ most from the reference's), by half a voxel. ``sight``: (normals
    of ``ref_pts``, per-frame eyes, thickness): moved points are placed as :func:`_as_seen`
    says (points seen edge-on are not moved). ``views`` (one :class:`DepthView` or None per
    frame): the static distances are :func:`_sighted`, and a moved point whose place a frame
    does not see is no evidence in that frame; a point without evidence is not moving."""
    cand = [
        k for k in range(len(frames)) if frames[k] is not None and k != ref and np.isfinite(s[k])
    ]
    if not cand:
        return np.zeros(len(ref_pts), bool)
    cand = sorted(cand, key=lambda k: -abs(s[k] - s[ref]))[:n_test]
    d_st, d_mv = [], []
    for k in cand:
        d_st.append(frames[k].tree.query(ref_pts, k=1)[0])
        m = _move(jtype, a, o, s[k] - s[ref], ref_pts)
        if sight is not None:
            seen, _nk, keep, _fl = _as_seen(
                jtype, a, o, s[k] - s[ref], ref_pts, sight[0], sight[1][k], sight[2]
            )
            if keep is not None:
                m[keep] = seen
        d_mv.append(frames[k].tree.query(m, k=1)[0])
        if views is not None and views[k] is not None:
            d_st[-1] = _sighted(d_st[-1], views[k], ref_pts, frames[k], 3.0 * voxel)
            d_mv[-1][hidden_mask(views[k], m)] = np.nan
    med = (lambda D: np.median(D, axis=0)) if views is None else _nanmedian
    return med(np.asarray(d_st)) - med(np.asarray(d_mv)) > 0.5 * voxel


def _second_reference(
    jtype, a, o, s, frames, targets, ref, voxel, raw, eyes, thick, n_max, gen, src, exclude=()
) -> tuple[int, NDArray, NDArray] | None:
    """The second reference frame of the joint optimisation (``SECOND_REF_SHARE``): of the
    frames whose moving candidates (``targets``) hold at least a quarter of the reference's, the
    one whose state lies farthest from the reference's (frames in ``exclude`` left out); its
    points that the joint's motion explains better than staying put (:func:`_moving_mask_joint`,
    as seen from ``eyes``) and that lie within 3 voxels of the reference's moving points ``src``
    (shape (n_src, 3)) moved there, at most ``n_max`` of them (random, ``gen``), with their
    normals (PCA of ``SRC_NORMAL_K`` raw points of that frame, ``raw[r2]``, oriented towards
    ``eyes[r2]``). Returns (r2, points shape (n2, 3), normals shape (n2, 3)), or None (no such
    frame, or fewer than 10 such points)."""
    if targets[ref] is None:
        return None
    n_ref = len(targets[ref].pts)
    cand = [
        k
        for k in range(len(frames))
        if k != ref
        and k not in exclude
        and frames[k] is not None
        and targets[k] is not None
        and np.isfinite(s[k])
        and len(targets[k].pts) >= 0.25 * n_ref
    ]
    if not cand:
        return None
    r2 = max(cand, key=lambda k: abs(s[k] - s[ref]))
    pts = targets[r2].pts
    nrm = _orient(_normals(pts, SRC_NORMAL_K, raw[r2]), pts, eyes[r2])
    mov = _moving_mask_joint(jtype, a, o, s, pts, frames, r2, voxel, sight=(nrm, eyes, thick))
    # ... and near the reference's moving points moved there (the same link: its faces that the
    # reference frame does not see adjoin those it sees; what the opening reveals need not).
    # Without it the last optimisation took the Microwave_7236's axis (seed 1, random state 2)
    # from 5 to 68 mm off
    near = cKDTree(_move(jtype, a, o, s[r2] - s[ref], src)).query(pts, k=1)[0] <= 3.0 * voxel
    idx = np.flatnonzero(mov & near)
    if len(idx) < 10:
        return None
    if len(idx) > n_max:
        idx = np.sort(gen.choice(idx, n_max, replace=False))
    return r2, pts[idx], nrm[idx]


# ----------------------------------------------------------------------------------------------
# serial chains


def _serial_chain(joints: list[Joint]) -> bool:
    """True when ``joints`` is a serial chain in order (root first, each the previous's child)."""
    return joints[0].parent == -1 and all(j.parent == i for i, j in enumerate(joints[1:]))


def _state_cost(jtype, a, o, g: float, pts: NDArray, tree: cKDTree, tau: float, keep: float):
    """One-sided trimmed distance of the points moved by ``g`` to a frame (its tree): the
    points of one link only, while the frame also shows the other links."""
    d = np.minimum(tree.query(_move(jtype, a, o, g, pts), k=1, distance_upper_bound=tau)[0], tau)
    m = max(1, int(keep * len(d)))
    return float(np.mean(np.partition(d, m - 1)[:m]))


def _search_state(jtype, a, o, centre, window, pts, frame: _Frame, voxel, tau, keep) -> float:
    """Grid search of one frame's state (relative to the points' frame) then a few Gauss-Newton
    steps on the Huber-weighted point-to-plane distances."""
    rev = jtype is JointType.REVOLUTE
    step = math.radians(0.5) if rev else voxel / 4
    sub = pts[:: max(1, len(pts) // 200)]
    grid = centre + np.arange(-window, window + step, 4 * step)
    g0 = grid[
        int(np.argmin([_state_cost(jtype, a, o, g, sub, frame.tree, tau, keep) for g in grid]))
    ]
    fine = g0 + np.arange(-4 * step, 4.5 * step, step)
    g = fine[
        int(np.argmin([_state_cost(jtype, a, o, x, sub, frame.tree, tau, keep) for x in fine]))
    ]
    for _ in range(6):
        p = _move(jtype, a, o, g, pts)
        d, j = frame.tree.query(p, k=1, distance_upper_bound=2 * voxel)
        ok = np.isfinite(d)
        if ok.sum() < 6:
            break
        p, q, n = p[ok], frame.pts[j[ok]], frame.nrm[j[ok]]
        r = np.einsum("ij,ij->i", n, p - q)
        jac = np.einsum("ij,ij->i", n, np.cross(a, p - o)) if rev else n @ a
        w = np.minimum(1.0, voxel / np.maximum(np.abs(r), 1e-12))
        h = float(np.sum(w * jac * jac))
        if h <= 1e-12:
            break
        dg = -float(np.sum(w * jac * r)) / h
        g += float(np.clip(dg, -step, step))
        if abs(dg) < 1e-6:
            break
    return g


def _longest_run(rigid_step: NDArray[np.bool_]) -> tuple[int, int]:
    """First and last index of the longest run of items joined by rigid steps (``rigid_step[i]``:
    item i - 1 to item i is rigid; the earliest run wins a tie)."""
    runs, start = [], None
    for i in range(len(rigid_step)):
        if i > 0 and rigid_step[i]:
            continue
        if start is not None:
            runs.append((start, i - 1))
        start = i
    runs.append((start, len(rigid_step) - 1))
    return max(runs, key=lambda r: (r[1] - r[0], -r[0]))


def _child_moved_frames(
    t0: JointType,
    a0: NDArray,
    o0: NDArray,
    s0: NDArray,
    targets: list,
    rigid: list[int],
    others: list[int],
    voxel: float,
    max_points: int,
) -> list[int]:
    """The frames of ``others`` where a child link has moved relative to the root's link.

    Each frame's moving candidates are compared with those of the nearest frame of the run
    moved by the root's motion between the two: the share that finds a frame point within 1.5
    voxels is below ``CHAIN_RIGID`` times its median over the run's consecutive frames when a
    child link has moved. (Against the reference frame instead, a root that turned far shows
    other faces of its link, and frames of the root alone looked like frames where a child
    moved.)

    Parameters
    ----------
    t0, a0, o0 : JointType, ndarray shape (3,), ndarray shape (3,)
        The refined root joint (type, unit axis, origin).
    s0 : ndarray, shape (n_frames,)
        Root state of every frame (NaN where unknown).
    targets : list of _Frame or None, length n_frames
        Each frame's moving candidates (static part removed).
    rigid, others : list of int
        The frames where the links move rigidly together (the run, in time order) and the rest.
    voxel : float
    max_points : int
        Moving candidates compared per frame (every n-th).

    Returns
    -------
    list of int
        The frames of ``others`` where a child link has moved; empty when the test is not
        possible or finds none (the caller then keeps ``others``).
    """

    def share(r: int, k: int) -> float:
        p = targets[r].pts
        p = p[:: len(p) // max_points + 1]
        d = targets[k].tree.query(_move(t0, a0, o0, s0[k] - s0[r], p), k=1)[0]
        return float(np.mean(d < 1.5 * voxel))

    ok = [k for k in rigid if np.isfinite(s0[k]) and targets[k] is not None]
    level = [share(r, k) for r, k in zip(ok[:-1], ok[1:], strict=True)]
    if not level:
        return []
    cut = CHAIN_RIGID * float(np.median(level))
    moved = []
    for k in others:
        if not np.isfinite(s0[k]) or targets[k] is None:
            continue
        near = min(ok, key=lambda r, k=k: abs(r - k))
        if share(near, k) < cut:
            moved.append(k)
    return moved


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
        Each frame's whole depth image and camera pose (:class:`.visibility.DepthView`; None for
        a frame without one). With them, which reference points move is decided on what each
        frame's camera sees (:func:`_sighted`): a point that the arm hides is no evidence of
        motion, nor one that the depth image shows in place though the segmentation dropped it
        from the object cloud (stage 1 and the moving points' re-choices). Not used by the chain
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
            """The second reference frame's points for :func:`_optimise` (``SECOND_REF_SHARE``),
            chosen among the frames that see the reference's moving points directly; None
            without the view point, for a slide, or when no frame qualifies."""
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
