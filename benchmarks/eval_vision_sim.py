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

Usage::

    .venv/bin/python benchmarks/eval_vision_sim.py [--objects drawer tap] [--seeds 0 1 2]
        [--frames 20] [--cache /tmp/eval_vision_sim]

Recordings are cached in ``--cache`` (re-simulated when absent).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

from artimodel.errors import VisionError
from artimodel.evaluation import joint_errors
from artimodel.geometry import axis_angle_error
from artimodel.io.recording import load_recording
from artimodel.kinematics import analyse_traces, track_nodes
from artimodel.kinematics.refine import refine_joints_from_clouds
from artimodel.pipeline import FrameObservation, observe, robot_pose_for_frame
from artimodel.sim import simulate_recording
from artimodel.types import JointType

OBJECTS = ("car_door", "cabinet_door", "dishwasher", "drawer", "tap", "phone_arm")
EXPECTED = {"phone_arm": 2}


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


def evaluate(name: str, seed: int, frames: int, cache: Path) -> dict:
    path = cache / f"{name}_s{seed}_f{frames}"
    if not (path / "meta.json").exists():
        simulate_recording(name, path, frames=frames, demos=1, seed=seed)
    rec = load_recording(path)
    vp = rec.meta.T_cam2world[:3, 3]
    obs, secs = [], []
    for i in range(rec.n_frames):
        t0 = time.perf_counter()
        try:
            obs.append(observe(rec.points(i), robot_pose_for_frame(rec, i), view_point=vp))
        except VisionError as exc:  # no object at all in this frame
            obs.append(FrameObservation(None, None, str(exc)))
        secs.append(time.perf_counter() - t0)
    ok = [o for o in obs if o.skeleton is not None]
    hist = Counter(topology(o.skeleton) for o in ok)
    n_joints, err, perr = 0, [], []
    r_ang, r_pos, r_smed, r_smax, r_sec = [], [], [], [], float("nan")
    r_note = ""
    note = ""
    gt = rec.ground_truth
    if ok:
        try:
            traces = track_nodes([o.skeleton.nodes for o in ok])
            ta = analyse_traces(traces)
            n_joints = ta.count.n_joints
            if ta.joints:
                err, perr, _ = _axis_errors(ta.joints, gt.joints)
            single = EXPECTED.get(name, 1) == 1
            if ta.joints:
                t0 = time.perf_counter()
                n_exp = EXPECTED.get(name, 1)
                fs_tr = np.full((len(obs), len(ta.joints)), np.nan)
                ok_idx = [i for i, o in enumerate(obs) if o.skeleton is not None]
                fs_tr[ok_idx] = ta.frame_states
                rj, rs, info = refine_joints_from_clouds(
                    list(ta.joints),
                    [o.points for o in obs],
                    fs_tr,
                    single_joint=single,
                    chain_joints=None if single else n_exp,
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
            elif ta.joints:
                r_note = "chain"
        except Exception as exc:  # noqa: BLE001 - a table row, not a crash
            note = f"{type(exc).__name__}: {str(exc)[:60]}"
    errors = [o.error for o in obs if o.skeleton is None]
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
    ap.add_argument("--cache", type=Path, default=Path("/tmp/eval_vision_sim"))
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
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
            row = evaluate(name, seed, args.frames, args.cache)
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
