"""Vision on simulated recordings: does every frame of every built-in object give a skeleton, with a
stable topology, and do the node traces give the right joint count and axis?

For each object x seed: simulate a default recording (20 frames, 1 demo), run
``artimodel.pipeline.observe`` on every frame (robot self-filtered, camera as view point), then
``kinematics.track_nodes`` + ``kinematics.analyse_traces`` on the skeleton nodes.

Columns: frames with a skeleton / frames; topology histogram ("lines/roots/links": frames); joint
count from traces (expected: 1, phone_arm 2); vision-only axis error [deg] (each ground-truth
joint matched to the nearest estimated axis; "-" when the count is 0); median seconds per frame.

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
from artimodel.geometry import axis_angle_error
from artimodel.io.recording import load_recording
from artimodel.kinematics import analyse_traces, track_nodes
from artimodel.pipeline import FrameObservation, observe, robot_pose_for_frame
from artimodel.sim import simulate_recording

OBJECTS = ("car_door", "cabinet_door", "dishwasher", "drawer", "tap", "phone_arm")
EXPECTED = {"phone_arm": 2}


def topology(sk) -> str:
    n_root = sum(k == "root" for k in sk.node_kinds)
    n_link = sum(k == "link" for k in sk.node_kinds)
    return f"{len(sk.lines)}/{n_root}/{n_link}"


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
    n_joints, err = 0, []
    note = ""
    if ok:
        try:
            traces = track_nodes([o.skeleton.nodes for o in ok])
            ta = analyse_traces(traces)
            n_joints = ta.count.n_joints
            est = [j.axis for j in ta.joints]
            for gj in rec.ground_truth.joints:
                if est:
                    err.append(min(np.degrees(axis_angle_error(e, gj.axis)) for e in est))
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
        "axis_err": "/".join(f"{e:.1f}" for e in err) if err else "-",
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
        f"{'joints':>6s} {'axis err deg':>12s} {'s/frame':>7s}  note"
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
                f"{j:>6s} {row['axis_err']:>12s} {row['sec']:7.3f}  {row['note']}",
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


if __name__ == "__main__":
    main()
