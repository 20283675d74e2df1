"""Accuracy of the kinematics on simulated recordings (issue 7 "Done when" figures).

For each object: simulate a recording with Kinect noise (cached), then

* end-effector: ``fit_joint_from_demos`` on the demonstrations' handle positions;
* skeleton traces: object cloud per depth frame (``vision.object_cloud_from_points`` with the robot
  self-filter), ``vision.extract_skeleton`` nodes, ``track_nodes``, ``analyse_traces``;
* joint state from one frame: reference from the object clouds of the recording and the traced
  frame states, then 20 random states rendered with ``sim.render_frame`` and estimated with
  ``estimate_joint_state``.

Errors as in Ditto: axis angle = arccos|a.b| [deg], axis position = line-to-line distance [mm]
(revolute), limits = |fitted range - demonstrated range| [deg or mm], state = |error| [deg or mm].

Usage::

    .venv/bin/python benchmarks/bench_kinematics.py [--objects car_door,drawer] [--cache DIR]
        [--states 20] [--seeds 1] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from artimodel.geometry import axis_angle_error, line_to_line_distance, points_from_depth
from artimodel.io import load_recording
from artimodel.kinematics import (
    analyse_traces,
    estimate_joint_state,
    fit_joint_from_demos,
    make_state_reference,
    states_at_times,
    track_nodes,
)
from artimodel.types import JointType

OBJECTS = ["car_door", "cabinet_door", "dishwasher", "drawer", "tap", "phone_arm"]
#: PartNet-Mobility objects in ../shared/data: "Category/id:joint" (run with --objects partnet)
PARTNET = [
    "Microwave/7236:joint_0",
    "CabinetTall/46236:joint_0",
    "CabinetTall/46236:joint_1",
    "Faucet/148:joint_0",
]
DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "partnet-mobility"


def sim_args(obj: str) -> dict:
    """simulate_recording / render_frame keyword arguments of a built-in or PartNet object."""
    if ":" in obj:
        path, joint = obj.split(":")
        return {"urdf": str(DATA / path / "mobility.urdf"), "joint": joint}
    return {}


def _slug(obj: str) -> str:
    return obj.replace("/", "-").replace(":", "-")


def simulate(obj: str, cache: Path, seed: int) -> Path:
    out = cache / f"{_slug(obj)}-s{seed}"
    if not (out / "meta.json").is_file():
        from artimodel.sim import simulate_recording

        simulate_recording(_slug(obj) if ":" in obj else obj, out, seed=seed, **sim_args(obj))
    return out


def frame_clouds(rec, cache_file: Path, source: str = "vision"):
    """Object clouds and skeleton nodes per frame (cached in an npz)."""
    if cache_file.is_file():
        z = np.load(cache_file, allow_pickle=True)
        return list(z["clouds"]), list(z["nodes"]), list(z["modes"])
    from artimodel.vision.robot_model import RobotPose
    from artimodel.vision.segmentation import object_cloud_from_points
    from artimodel.vision.skeleton import extract_skeleton

    clouds, nodes, modes = [], [], []
    for i in range(rec.n_frames):
        depth = rec.depth(i)
        pts, pix = points_from_depth(depth, rec.intrinsics, rec.meta.T_cam2world)
        mode = source
        oc = None
        try:
            if source != "vision":
                raise RuntimeError("mask")
            robot = None
            if rec.meta.robot and rec.robot_positions is not None:
                robot = RobotPose.from_meta(rec.meta.robot, rec.robot_positions[i])
            oc = object_cloud_from_points(pts, robot=robot)
            cloud, normal = oc.points, oc.base_normal
        except Exception:  # noqa: BLE001 - fall back on the simulator's labels, and say so
            mask = rec.mask(i)
            lab = mask[pix[:, 0], pix[:, 1]]
            cloud, normal, mode = pts[lab >= 10], None, "mask"
        try:
            sk = extract_skeleton(cloud, base_normal=normal).skeleton
            nodes.append(sk.nodes)
        except Exception:  # noqa: BLE001
            nodes.append(np.zeros((0, 3)))
        clouds.append(cloud)
        modes.append(mode)
    np.savez(
        cache_file,
        clouds=np.array(clouds, dtype=object),
        nodes=np.array(nodes, dtype=object),
        modes=np.array(modes),
    )
    return clouds, nodes, modes


def _align_sign(fit_axis, gt_axis):
    return 1.0 if float(np.dot(fit_axis, gt_axis)) >= 0 else -1.0


def joint_errors(fit, gt, demo_range):
    """(axis deg, position mm or nan, limits deg or mm)."""
    ang = math.degrees(axis_angle_error(gt.axis, fit.axis))
    pos = math.nan
    if gt.type is JointType.REVOLUTE and fit.type is JointType.REVOLUTE:
        pos = 1e3 * line_to_line_distance(gt.axis, gt.origin, fit.axis, fit.origin)
    scale = math.degrees(1) if gt.type is JointType.REVOLUTE else 1e3
    lim = abs((fit.upper - fit.lower) - demo_range) * scale
    return ang, pos, lim


def evaluate(obj: str, cache: Path, seed: int, n_states: int, source: str) -> dict:
    t0 = time.perf_counter()
    rec = load_recording(simulate(obj, cache, seed))
    gt = rec.ground_truth
    res: dict = {"object": obj, "seed": seed, "n_joints_true": len(gt.joints)}
    # --- end-effector demonstrations (single-joint objects: the handle moves with joint 0)
    if len(gt.joints) == 1:
        fit = fit_joint_from_demos([d.position for d in rec.demos])
        # demonstrated range over all demos: the union of the demo state ranges
        lo = min(float(d.state[:, 0].min()) for d in gt.demos)
        hi = max(float(d.state[:, 0].max()) for d in gt.demos)
        a, p, lim = joint_errors(fit.joint, gt.joints[0], hi - lo)
        res["ee"] = {
            "type": fit.joint.type.value,
            "type_ok": fit.joint.type is gt.joints[0].type,
            "axis_deg": a,
            "pos_mm": p,
            "limit_err": lim,
        }
        # the paper's eq. (4) and theta(n) on the demo-averaged trajectory, as written
        pf = fit_joint_from_demos([d.position for d in rec.demos], method="paper")
        _, _, plim = joint_errors(pf.joint, gt.joints[0], hi - lo)
        res["ee_paper"] = {
            "type": pf.joint.type.value,
            "type_ok": pf.joint.type is gt.joints[0].type,
            "limit_err": plim if pf.joint.type is gt.joints[0].type else None,
        }
    # --- skeleton traces of the depth frames
    clouds, nodes, modes = frame_clouds(rec, cache / f"{_slug(obj)}-s{seed}-{source}.npz", source)
    res["cloud_source"] = sorted(set(modes))
    res["nodes_per_frame"] = float(np.mean([len(n) for n in nodes]))
    res["frames_with_nodes"] = int(sum(len(n) > 0 for n in nodes))
    res["n_joints_found"] = None
    trace_joints = [None] * len(gt.joints)
    an = None
    try:
        an = analyse_traces(track_nodes(nodes))
        res["n_joints_found"] = an.count.n_joints
    except Exception as exc:  # noqa: BLE001 - report (the skeleton may fail) and go on
        res["trace_error"] = f"{type(exc).__name__}: {exc}"
    fs_true = gt.frame_states
    if an is not None and an.joints:
        # match fitted joints to true joints (Hungarian on axis + position error)
        from scipy.optimize import linear_sum_assignment

        cost = np.zeros((len(gt.joints), len(an.joints)))
        for k, gj in enumerate(gt.joints):
            for m, fj in enumerate(an.joints):
                d = line_to_line_distance(gj.axis, gj.origin, fj.axis, fj.origin)
                wrong = 10.0 * (fj.type is not gj.type)
                cost[k, m] = axis_angle_error(gj.axis, fj.axis) + d / 0.1 + wrong
        for k, m in zip(*linear_sum_assignment(cost), strict=True):
            fj, gj = an.joints[m], gt.joints[k]
            a, p, lim = joint_errors(fj, gj, float(np.ptp(fs_true[:, k])))
            trace_joints[k] = {
                "type": fj.type.value,
                "type_ok": fj.type is gj.type,
                "axis_deg": a,
                "pos_mm": p,
                "limit_err": lim,
                "fit_index": int(m),
            }
    res["traces"] = trace_joints
    # --- joint state from one frame: with the trace joints and (single joint) the demo joint
    sources = []
    if an is not None and len(an.joints) == len(gt.joints) and all(trace_joints):
        order = [tj["fit_index"] for tj in trace_joints]
        sources.append(("trace", an.joints, an.frame_states, order))
    if "ee" in res:
        fs_ee = states_at_times(fit.joint, rec.demos[0].t, rec.demos[0].position, rec.timestamps)
        sources.append(("ee", [fit.joint], fs_ee[:, None], [0]))
    if n_states:
        rng = np.random.default_rng(1000 + seed)
        lo = np.array([j.lower for j in gt.joints])
        hi = np.array([j.upper for j in gt.joints])
        tests = []
        for _ in range(n_states):
            s_true = rng.uniform(lo + 0.05 * (hi - lo), lo + 0.9 * (hi - lo))
            tests.append((s_true, observe(rec, obj, s_true, int(rng.integers(1 << 30)), source)))
        for name, joints, fs, order in sources:
            try:
                res[f"state_{name}"] = state_errors(gt, joints, fs, order, clouds, tests)
            except Exception as exc:  # noqa: BLE001
                res[f"state_{name}"] = {"error": f"{type(exc).__name__}: {exc}"}
    res["seconds"] = time.perf_counter() - t0
    return res


def observe(rec, obj, s_true, seed, source):
    """Object cloud of a new frame rendered at s_true."""
    from artimodel.sim import render_frame

    name = _slug(obj) if ":" in obj else obj
    depth, intr, T, mask, q = render_frame(name, s_true, seed=seed, **sim_args(obj))
    pts, pix = points_from_depth(depth, intr, T)
    try:
        from artimodel.vision.robot_model import RobotPose
        from artimodel.vision.segmentation import object_cloud_from_points

        if source != "vision":
            raise RuntimeError("mask")
        return object_cloud_from_points(pts, robot=RobotPose.from_meta(rec.meta.robot, q)).points
    except Exception:  # noqa: BLE001
        lab = mask[pix[:, 0], pix[:, 1]]
        return pts[lab >= 10]


def state_errors(gt, joints, fs, order, clouds, tests):
    """Median / max |state error| per true joint [deg or mm]; the model's states are mapped to the
    true ones by the sign of the axes and the median offset over the recording's frames."""
    ok = np.all(np.isfinite(fs), axis=1)
    ref, link, ref_state = make_state_reference(
        [clouds[i] for i in np.nonzero(ok)[0]], fs[ok], joints
    )
    nj = len(gt.joints)
    sign = np.array([_align_sign(joints[order[k]].axis, gt.joints[k].axis) for k in range(nj)])
    offset = np.array(
        [np.nanmedian(gt.frame_states[ok, k] - sign[k] * fs[ok, order[k]]) for k in range(nj)]
    )
    errs = []
    failed = 0
    for s_true, obs in tests:
        if obs is None or len(obs) < 10:
            failed += 1
            continue
        est = estimate_joint_state(joints, ref, link, ref_state, obs)
        pred = np.array([sign[k] * est[order[k]] + offset[k] for k in range(nj)])
        errs.append(np.abs(pred - s_true))
    if not errs:
        return {"median": [math.nan] * nj, "max": [math.nan] * nj, "no_object_cloud": failed}
    errs = np.array(errs)
    scale = np.array([math.degrees(1) if j.type is JointType.REVOLUTE else 1e3 for j in gt.joints])
    return {
        "no_object_cloud": failed,
        "median": (np.median(errs, axis=0) * scale).tolist(),
        "max": (np.max(errs, axis=0) * scale).tolist(),
    }


def _fmt(x, nd=2):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default=",".join(OBJECTS))
    ap.add_argument("--cache", default="/tmp/artimodel-bench-kinematics")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--states", type=int, default=20)
    ap.add_argument("--source", choices=["vision", "mask"], default="vision")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    rows = []
    objects = args.objects.replace("partnet", ",".join(PARTNET)).split(",")
    for obj in objects:
        for seed in range(args.seeds):
            try:
                r = evaluate(obj, cache, seed, args.states, args.source)
            except Exception as exc:  # noqa: BLE001 - report and go on
                r = {"object": obj, "seed": seed, "error": f"{type(exc).__name__}: {exc}"}
            rows.append(r)
            print(json.dumps(r), file=sys.stderr)
    hdr = (
        f"{'object':13s} {'J':>3s} | {'ee type':9s} {'axis°':>6s} {'pos mm':>7s} {'lim':>6s} "
        f"{'state':>6s} | {'trace type':10s} {'axis°':>6s} {'pos mm':>7s} {'lim':>6s} {'state':>6s}"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        if "error" in r:
            print(f"{r['object']:13s} error: {r['error'][:100]}")
            continue
        ee = r.get("ee", {})
        for k, tj in enumerate(r["traces"] or [None]):
            tj = tj or {}
            se = r.get("state_ee", {}).get("median", [math.nan])[0] if k == 0 else None
            st = r.get("state_trace", {}).get("median", [math.nan] * (k + 1))[k]
            first = k == 0
            print(
                f"{r['object'][:26] if first else '':26s} "
                f"{(str(r['n_joints_found']) + '/' + str(r['n_joints_true'])) * first:>4s} | "
                f"{(ee.get('type', '-') if first else ''):9s} "
                f"{_fmt(ee.get('axis_deg') if first else None):>6s} "
                f"{_fmt(ee.get('pos_mm') if first else None, 1):>7s} "
                f"{_fmt(ee.get('limit_err') if first else None):>6s} {_fmt(se):>6s} | "
                f"{tj.get('type', 'missing'):10s} {_fmt(tj.get('axis_deg')):>6s} "
                f"{_fmt(tj.get('pos_mm'), 1):>7s} {_fmt(tj.get('limit_err')):>6s} {_fmt(st):>6s}"
            )
    print(
        "(errors: axis deg, position mm, limits and state median: deg for revolute, mm for "
        "prismatic; J: joints found from traces / true)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
