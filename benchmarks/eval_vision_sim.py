"""Vision on simulated recordings: does every frame of every built-in object give a skeleton, with a
stable topology, and do the node traces give the right joint count and axis?

For each object x seed: simulate a default recording (20 frames, 1 demo), run
``artimodel.pipeline.observe`` on every frame (robot self-filtered, camera as view point), then
``kinematics.track_nodes`` + ``kinematics.analyse_traces`` on the skeleton nodes.

Columns: frames with a skeleton / frames; topology histogram ("lines/roots/links": frames); joint
count from traces (expected: 1, phone_arm 2); vision-only axis error [deg] (each ground-truth
joint matched to the nearest estimated axis; "-" when the count is 0) and, for revolute joints, the
axis position error [mm] (line-to-line distance); median seconds per frame.

Refined columns (``kinematics.refine_joints_from_clouds`` on the per-frame object clouds, starting
from the trace joints): axis angle error [deg], axis position error [mm] (revolute), median and
maximum per-frame state error [deg or mm] (the states' changes from the first usable frame against
the ground truth's, sign aligned with the axis) and the refinement's seconds. Objects known to
have one joint (all but phone_arm) are refined with ``single_joint=True`` (node traces often
split a sliding link into two; that count is the traces' column); phone_arm is refined as a
serial chain of 2 joints (``chain_joints=2``, with the traces' frame states, which decide the
frames where only the root moves when the traces found the chain; otherwise the data do), and
its refined joint k is compared with ground-truth joint k (not the nearest axis: both axes are
vertical, so the nearest-axis angle says nothing about which joint was found).

``--partnet`` adds the PartNet-Mobility objects of ../shared/data/partnet-mobility (the
standard suite's cases, ``evaluation.suite_cases("standard")``: Microwave_7236, Faucet_148,
CabinetTall_46236 door and drawer), simulated as ``evaluation.simulate_case`` does (URDF and the
joint to model) with ``--frames`` / ``--demos``; ``--partnet-only`` runs only them. ``--demos 3``
simulates as the standard suite does (the depth frames depend on the number of demonstrations:
the seeded plans of all demonstrations are drawn first); the default 1 keeps the cached
recordings of earlier sessions. ``--no-refine`` skips the cloud refinement (vision count and
trace axes only, ~1 s per recording once the skeletons are cached).

Usage::

    .venv/bin/python benchmarks/eval_vision_sim.py [--objects drawer tap] [--seeds 0 1 2]
        [--frames 20] [--demos 1] [--noise kinect] [--partnet | --partnet-only] [--no-refine]
        [--reuse-vision] [--cache /tmp/eval_vision_sim]

Recordings are cached in ``--cache`` (re-simulated when absent); the skeleton nodes and object
clouds of every frame are written next to them (``<recording>/vision_nodes.npz``) and read
back with ``--reuse-vision`` (for iterating on kinematics; stale once vision/ changes).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

from artimodel.errors import VisionError
from artimodel.evaluation import joint_errors, suite_cases
from artimodel.geometry import axis_angle_error
from artimodel.io.recording import load_recording
from artimodel.kinematics import analyse_traces, track_nodes
from artimodel.kinematics.refine import refine_joints_from_clouds
from artimodel.pipeline import observe, robot_pose_for_frame
from artimodel.sim import simulate_recording
from artimodel.types import JointType

OBJECTS = ("car_door", "cabinet_door", "dishwasher", "drawer", "tap", "phone_arm")
EXPECTED = {"phone_arm": 2}


def partnet_cases() -> dict[str, tuple[str, str]]:
    """PartNet-Mobility cases of the standard suite: name -> (urdf, joint)."""
    return {c.object: (c.urdf, c.joint) for c in suite_cases("standard") if c.urdf and c.seed == 0}


def _recording_dir(
    name: str, seed: int, frames: int, demos: int, cache: Path, noise: str = "kinect"
) -> Path:
    tag = (
        f"{name}_s{seed}_f{frames}"
        + ("" if demos == 1 else f"_d{demos}")
        + ("" if noise == "kinect" else f"_{noise}")
    )
    path = cache / tag
    if not (path / "meta.json").exists():
        urdf, joint = partnet_cases().get(name, (None, None))
        simulate_recording(
            name,
            path,
            frames=frames,
            demos=demos,
            seed=seed,
            noise=noise,
            urdf=urdf,
            joint=joint,
        )
    return path


def _observations(rec, path: Path, reuse: bool = False) -> tuple[list, list[float]]:
    """Per-frame observations (skeleton nodes and object points only), written next to the
    recording and read back from there when ``reuse`` (then the seconds per frame are those of
    the run that wrote them)."""
    cache = path / "vision_nodes.npz"
    if reuse and cache.exists():
        z = np.load(cache, allow_pickle=True)
        obs = [
            _CachedObs(n if ok else None, p, str(e), topo=str(tp))
            for n, p, ok, e, tp in zip(
                z["nodes"], z["points"], z["ok"], z["errors"], z["topo"], strict=True
            )
        ]
        return obs, list(z["secs"])
    vp = rec.meta.T_cam2world[:3, 3]
    obs, secs = [], []
    for i in range(rec.n_frames):
        t0 = time.perf_counter()
        try:
            o = observe(rec.points(i), robot_pose_for_frame(rec, i), view_point=vp)
            sk = o.skeleton
            obs.append(_CachedObs(None if sk is None else sk.nodes, o.points, o.error, sk))
        except VisionError as exc:  # no object at all in this frame
            obs.append(_CachedObs(None, np.zeros((0, 3)), str(exc)))
        secs.append(time.perf_counter() - t0)
    nodes = np.empty(len(obs), dtype=object)
    pts = np.empty(len(obs), dtype=object)
    for i, o in enumerate(obs):
        nodes[i] = o.nodes if o.nodes is not None else np.zeros((0, 3))
        pts[i] = o.points
    np.savez(
        cache,
        nodes=nodes,
        points=pts,
        ok=np.array([o.nodes is not None for o in obs]),
        errors=np.array([o.error for o in obs]),
        topo=np.array([o.topology for o in obs]),
        secs=np.array(secs),
    )
    return obs, secs


class _CachedObs:
    """What the evaluation needs of a ``pipeline.FrameObservation``."""

    def __init__(self, nodes, points, error: str, skeleton=None, topo: str = "") -> None:
        self.nodes, self.points, self.error = nodes, points, error
        self.topology = topology(skeleton) if skeleton is not None else topo


def topology(sk) -> str:
    n_root = sum(k == "root" for k in sk.node_kinds)
    n_link = sum(k == "link" for k in sk.node_kinds)
    return f"{len(sk.lines)}/{n_root}/{n_link}"


def _joint_error(est, gt) -> tuple[float, float]:
    """Axis angle error [deg] and axis line distance [mm] (NaN unless both are revolute), as
    ``artimodel evaluate`` measures them (``evaluation.joint_errors``)."""
    je = joint_errors(est, gt)
    return float(je["axis_deg"]), float(je.get("position_mm", float("nan")))


def _axis_errors(est_joints, gt_joints) -> tuple[list[float], list[float], list[int]]:
    """Per ground-truth joint: the errors of the estimated joint with the nearest axis
    (:func:`_joint_error`), and the index of that estimated joint."""
    ang, pos, idx = [], [], []
    for gj in gt_joints:
        k = min(range(len(est_joints)), key=lambda i: axis_angle_error(est_joints[i].axis, gj.axis))
        a, d = _joint_error(est_joints[k], gj)
        ang.append(a)
        pos.append(d)
        idx.append(k)
    return ang, pos, idx


def _state_errors(est_joint, est_states, gt_joint, gt_states) -> np.ndarray:
    """|change of state from the first usable frame| errors, deg (revolute) or mm."""
    s = np.asarray(est_states, dtype=float)
    g = np.asarray(gt_states, dtype=float)
    ok = np.isfinite(s)
    if not ok.any():
        return np.full(0, np.nan)
    f = int(np.flatnonzero(ok)[0])
    sign = 1.0 if float(est_joint.axis @ gt_joint.axis) >= 0 else -1.0
    err = np.abs(sign * (s - s[f]) - (g - g[f]))[ok]
    return np.degrees(err) if gt_joint.type is JointType.REVOLUTE else 1000 * err


def _fmt(vals: list[float], nd: int = 1) -> str:
    return "/".join("-" if not np.isfinite(v) else f"{v:.{nd}f}" for v in vals) if vals else "-"


def evaluate(
    name: str,
    seed: int,
    frames: int,
    cache: Path,
    demos: int = 1,
    refine: bool = True,
    reuse_vision: bool = False,
    noise: str = "kinect",
) -> dict:
    path = _recording_dir(name, seed, frames, demos, cache, noise)
    rec = load_recording(path)
    obs, secs = _observations(rec, path, reuse_vision)
    ok = [o for o in obs if o.nodes is not None]
    hist = Counter(o.topology for o in ok)
    n_joints, err, perr = 0, [], []
    r_ang, r_pos, r_smed, r_smax, r_sec = [], [], [], [], float("nan")
    r_note = ""
    note = ""
    gt = rec.ground_truth
    if ok:
        try:
            traces = track_nodes([o.nodes for o in ok])
            ta = analyse_traces(traces)
            n_joints = ta.count.n_joints
            if ta.joints:
                err, perr, _ = _axis_errors(ta.joints, gt.joints)
            single = EXPECTED.get(name, 1) == 1
            if ta.joints and refine:
                t0 = time.perf_counter()
                n_exp = EXPECTED.get(name, 1)
                fs_tr = np.full((len(obs), len(ta.joints)), np.nan)
                ok_idx = [i for i, o in enumerate(obs) if o.nodes is not None]
                fs_tr[ok_idx] = ta.frame_states
                rj, rs, info = refine_joints_from_clouds(
                    list(ta.joints),
                    [o.points for o in obs],
                    fs_tr,
                    single_joint=single,
                    chain_joints=None if single else n_exp,
                    view_point=rec.meta.T_cam2world[:3, 3],
                    return_info=True,
                )
                r_sec = time.perf_counter() - t0
                if info.refined and not single:  # a chain: joint k against ground truth k
                    idx = list(range(len(gt.joints)))
                    for gi, gj in enumerate(gt.joints):
                        e = rj[gi]
                        a, d = _joint_error(e, gj)
                        r_ang.append(a)
                        r_pos.append(d)
                        e_s = _state_errors(e, rs[:, gi], gj, gt.frame_states[:, gi])
                        r_smed.append(float(np.median(e_s)) if len(e_s) else float("nan"))
                        r_smax.append(float(np.max(e_s)) if len(e_s) else float("nan"))
                elif info.refined:
                    r_ang, r_pos, idx = _axis_errors(rj, gt.joints)
                    for gi, k in enumerate(idx):
                        e = _state_errors(rj[k], rs[:, k], gt.joints[gi], gt.frame_states[:, gi])
                        r_smed.append(float(np.median(e)) if len(e) else float("nan"))
                        r_smax.append(float(np.max(e)) if len(e) else float("nan"))
                    if rj[0].type is not gt.joints[0].type:
                        r_note = f"refined type {rj[0].type.value}"
                else:
                    r_note = info.reason[:50]
        except Exception as exc:  # noqa: BLE001 - a table row, not a crash
            note = f"{type(exc).__name__}: {str(exc)[:60]}"
    errors = [o.error for o in obs if o.nodes is None]
    return {
        "object": name,
        "seed": seed,
        "frames": f"{len(ok)}/{len(obs)}",
        "n_ok": len(ok),
        "n": len(obs),
        "topology": " ".join(f"{k}:{v}" for k, v in hist.most_common()),
        "n_topologies": len(hist),
        "joints": n_joints,
        "expected": EXPECTED.get(name, 1),
        "axis_err": _fmt(err),
        "pos_err": _fmt(perr, 0),
        "r_axis_err": _fmt(r_ang, 2),
        "r_pos_err": _fmt(r_pos, 1),
        "r_state": _fmt(r_smed, 2),
        "r_state_max": _fmt(r_smax, 1),
        "r_sec": r_sec,
        "r_ang": r_ang,
        "r_pos": r_pos,
        "r_smed": r_smed,
        "r_note": r_note,
        "sec": float(np.median(secs)),
        "note": note or (errors[0][:70] if errors else ""),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", nargs="+", default=list(OBJECTS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--demos", type=int, default=1)
    ap.add_argument("--noise", choices=["kinect", "none"], default="kinect")
    ap.add_argument("--partnet", action="store_true", help="also the PartNet-Mobility objects")
    ap.add_argument("--partnet-only", action="store_true", help="only the PartNet objects")
    ap.add_argument("--no-refine", action="store_true", help="skip the cloud refinement")
    ap.add_argument(
        "--reuse-vision",
        action="store_true",
        help="read the skeleton nodes written by an earlier run (stale once vision/ changes)",
    )
    ap.add_argument("--cache", type=Path, default=Path("/tmp/eval_vision_sim"))
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    if args.partnet_only:
        args.objects = list(partnet_cases())
    elif args.partnet:
        args.objects = [*args.objects, *partnet_cases()]
    head = (
        f"{'object':13s} {'seed':>4s} {'frames':>6s}  {'topology (lines/roots/links:frames)':38s} "
        f"{'joints':>6s} {'axis deg':>9s} {'pos mm':>7s} {'s/frame':>7s} | "
        f"{'ref deg':>7s} {'ref mm':>6s} {'state med':>9s} {'max':>6s} {'ref s':>5s}  note"
    )
    print(head)
    print("-" * len(head))
    rows = []
    for name in args.objects:
        for seed in args.seeds:
            row = evaluate(
                name,
                seed,
                args.frames,
                args.cache,
                args.demos,
                refine=not args.no_refine,
                reuse_vision=args.reuse_vision,
                noise=args.noise,
            )
            rows.append(row)
            j = f"{row['joints']}" + ("" if row["joints"] == row["expected"] else "!")
            print(
                f"{row['object']:13s} {row['seed']:4d} {row['frames']:>6s}  {row['topology']:38s} "
                f"{j:>6s} {row['axis_err']:>9s} {row['pos_err']:>7s} {row['sec']:7.3f} | "
                f"{row['r_axis_err']:>7s} {row['r_pos_err']:>6s} {row['r_state']:>9s} "
                f"{row['r_state_max']:>6s} {row['r_sec']:5.1f}  {row['note']} {row['r_note']}",
                flush=True,
            )
    good = sum(
        r["n_ok"] == r["n"]
        and r["joints"] == r["expected"]
        and (r["n_topologies"] == 1 or r["expected"] > 1)
        for r in rows
    )
    print(
        f"\n{good}/{len(rows)} object x seed rows pass (all frames skeleton, one topology for "
        "single-joint objects, right joint count)"
    )
    print("\nrefined, median over seeds: object  axis deg  pos mm  state (deg or mm)  s/recording")
    for name in args.objects:
        rr = [r for r in rows if r["object"] == name and r["r_ang"]]
        if not rr:
            print(f"  {name:13s} -")
            continue

        def med(key: str, rr=rr) -> float:
            v = [x for r in rr for x in r[key] if np.isfinite(x)]
            return float(np.median(v)) if v else float("nan")

        secs = float(np.median([r["r_sec"] for r in rr]))
        print(
            f"  {name:13s} {med('r_ang'):8.2f} {med('r_pos'):7.1f} {med('r_smed'):8.2f} "
            f"{secs:12.1f}   ({len(rr)} refined rows)"
        )


if __name__ == "__main__":
    main()
