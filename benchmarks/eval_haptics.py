"""Accuracy of the haptics pipeline on simulated recordings (issue 4 "Done when"):

1. per object (car_door, drawer, cabinet_door) and phase: RMSE of the GMR mean force against the
   simulator's ground-truth required force, relative to its peak, for the paper's f(s) and for
   the velocity-conditioned f(s, ds/dt) (``--policy``), over every sample of the phase and over
   the samples where the object moves (at rest the required force is not defined); and, for
   reference, the RMSE of the recorded (wrist-sensor) force itself against the same ground truth;
2. generalisation: the car_door policy executed through the arm in the simulator
   (``artimodel.sim.execution.execute``) from random initial states (trial 0 starts at the paper's
   8 degrees): success = the door gets within 2 degrees of fully open and then of closed.

Run:  .venv/bin/python benchmarks/eval_haptics.py [--trials 20]
      [--objects car_door drawer cabinet_door] [--seed 0 1 2 5] [--cache DIR]
      [--selection cp|bic] [--policy velocity|state|acceleration]

Uses the ground-truth joint of each recording (``recording.ground_truth.joints[0]``), or with
``--joint fitted`` the joint fitted to the demonstrations by ``kinematics.joints``. The per-sample
and per-state errors are taken at the ground-truth states either way.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def phase_rmse(policy, rec, forces=None, moving=False, use_acceleration=True):
    """{phase: (rmse, peak)} of the policy mean (or of ``forces``) against the required force; a
    velocity-conditioned policy is queried at the true velocity (and an acceleration-conditioned
    one at the true acceleration, unless ``use_acceleration=False``: then it averages over the
    accelerations, as a controller that gives only the velocity gets); ``moving``: only the
    samples whose speed exceeds 10 % of the demonstration's peak speed."""
    from artimodel.haptics.phases import PHASES, joint_acceleration, label_phases

    out = {}
    for phase in PHASES:
        err, peak = [], 0.0
        for k, (d, tr) in enumerate(zip(rec.demos, rec.ground_truth.demos, strict=True)):
            s = tr.state[:, 0]
            v = np.gradient(s, d.t)
            m = label_phases(s, direction=policy.open_sign) == (1 if phase == "open" else -1)
            peak = max(peak, float(np.linalg.norm(tr.required_force[m], axis=1).max()))
            if moving:
                m &= np.abs(v) > 0.1 * np.abs(v).max()
            if forces is not None:
                pred = forces[k][m]
            else:
                vel = v[m] if policy.velocity_input else None
                acc = None
                if use_acceleration and policy.acceleration_input:
                    acc = joint_acceleration(d.t, s)[m]
                pred = policy.predict_batch(s[m], phase, vel, acc)[0]
            err.append(pred - tr.required_force[m])
        e = np.concatenate(err)
        out[phase] = (float(np.sqrt((e**2).sum(axis=1).mean())), peak)
    return out


def state_rmse(policy, rec, n_grid=200):
    """{phase: (rmse_state_weighted, rmse_vs_mean_curve, peak)}.

    state-weighted: each demonstration's required force and the policy compared on a uniform state
    grid (each degree counts the same, however long the demonstrator lingered there, e.g. at the
    turn); vs mean curve: the policy against the mean over demonstrations of the required force
    at each state (the "average expert behaviour" the paper extracts), i.e. the learning error
    without the spread between demonstrations that no f(s) can follow.
    """
    from artimodel.haptics.alignment import resample_on_state_grid
    from artimodel.haptics.phases import PHASES, label_phases

    out = {}
    for phase in PHASES:
        segs, peak = [], 0.0
        for tr in rec.ground_truth.demos:
            s = tr.state[:, 0]
            m = label_phases(s, direction=policy.open_sign) == (1 if phase == "open" else -1)
            segs.append((s[m], tr.required_force[m]))
            peak = max(peak, float(np.linalg.norm(tr.required_force[m], axis=1).max()))
        lo = max(float(x.min()) for x, _ in segs)
        hi = min(float(x.max()) for x, _ in segs)
        grid = np.linspace(lo, hi, n_grid)
        per_demo, curves = [], []
        for x, f in segs:
            g, req = resample_on_state_grid(x, f, grid)
            per_demo.append(policy.predict_batch(g, phase)[0] - req)
            if len(g) == n_grid:
                curves.append(req)
        e = np.concatenate(per_demo)
        mean_curve = np.mean(curves, axis=0)
        e2 = policy.predict_batch(grid, phase)[0] - mean_curve
        out[phase] = (
            float(np.sqrt((e**2).sum(axis=1).mean())),
            float(np.sqrt((e2**2).sum(axis=1).mean())),
            peak,
        )
    return out


def run_trial(policy, joint, initial_deg, duration_s=25.0, feedback=True, tol_deg=2.0):
    from artimodel.haptics.control import PolicyController
    from artimodel.sim.execution import execute

    ctrl = PolicyController(policy, joint, feedback=feedback)
    tr = execute("car_door", np.deg2rad(initial_deg), ctrl, duration_s, stop=ctrl.stop)
    s = np.rad2deg(tr.states[:, 0])
    upper, lower = float(np.rad2deg(tr.upper[0])), float(np.rad2deg(tr.lower[0]))
    i_open = int(np.argmax(s))
    opened = upper - s[i_open] <= tol_deg
    closed = bool(np.any(s[i_open:] - lower <= tol_deg))
    return opened and closed, float(s[i_open]), float(s[-1]), float(tr.t[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="haptics accuracy on simulated recordings")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--objects", nargs="*", default=["car_door", "drawer", "cabinet_door"])
    ap.add_argument(
        "--seed",
        type=int,
        nargs="+",
        default=[0],
        help="recording seed(s); with several, a summary (median and worst over the seeds) "
        "follows; the execution trials use the first",
    )
    ap.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="keep the simulated recordings in DIR/s<seed>/<object> and reuse them",
    )
    ap.add_argument(
        "--feed-forward", action="store_true", help="no feedback term (paper's pure f(s))"
    )
    ap.add_argument(
        "--policy",
        choices=["velocity", "state", "acceleration"],
        default="velocity",
        help="policy executed: f(s, ds/dt) (build_model's default), the paper's f(s), or "
        "f(s, ds/dt, d2s/dt2)",
    )
    ap.add_argument(
        "--joint",
        choices=["truth", "fitted"],
        default="truth",
        help="joint model: the simulator's ground truth, or kinematics.joints.fit_joint_from_demos",
    )
    ap.add_argument(
        "--selection",
        choices=["cp", "bic"],
        default="cp",
        help="component count selection (bic: the former rule, with max 12 components)",
    )
    args = ap.parse_args(argv)

    from artimodel.haptics.policy import fit_force_policy, fit_force_policy_from_states
    from artimodel.io import load_recording
    from artimodel.sim import simulate_recording

    sel = {"selection": args.selection}
    if args.selection == "bic":
        sel["max_components"] = 12
    names = ["f(s) all", "moving", "f(s,v) all", "moving", "f(s,v,a) mov", "vs mean", "floor"]
    names.append("sensor")
    results: dict[tuple[str, str], list[list[float]]] = {}
    policies = {}
    with tempfile.TemporaryDirectory() as tmp:
        print("RMSE of the GMR mean force against the ground-truth required force, % of its peak:")
        print("  f(s): the paper's policy; f(s,v): conditioned on the joint velocity as well;")
        print("  f(s,v,a): on the joint velocity and acceleration (queried at the true ones)")
        print("  all: every sample of the phase; moving: the object moves (>10% of peak speed)")
        print("  vs mean: f(s) against the demos' mean required force per state (uniform grid)")
        print("  floor: a state-only GMR fitted to the ground-truth forces themselves (moving)")
        print("  sensor: the recorded wrist-sensor force itself (moving)")
        print(f"  component count selection: {args.selection}\n")
        print(
            f"{'object':<14}{'seed':>4} {'phase':<7}{'peak [N]':>9}"
            + "".join(f"{n:>{max(len(n) + 1, 8)}}" for n in names)
        )
        for obj in args.objects:
            for seed in args.seed:
                if args.cache is not None:
                    rec_dir = args.cache / f"s{seed}" / obj
                    if not (rec_dir / "meta.json").exists():
                        rec_dir.parent.mkdir(parents=True, exist_ok=True)
                        simulate_recording(obj, rec_dir, frames=1, demos=3, seed=seed)
                else:
                    rec_dir = simulate_recording(
                        obj, Path(tmp) / f"{obj}_{seed}", frames=1, demos=3, seed=seed
                    )
                rec = load_recording(rec_dir)
                joint = rec.ground_truth.joints[0]
                if args.joint == "fitted":
                    from artimodel.kinematics.joints import fit_joint_from_demos

                    joint = fit_joint_from_demos([d.position for d in rec.demos]).joint
                state_only = fit_force_policy(joint, rec.demos, **sel)
                with_v = fit_force_policy(joint, rec.demos, velocity_input=True, **sel)
                with_a = fit_force_policy(
                    joint, rec.demos, velocity_input=True, acceleration_input=True, **sel
                )
                if seed == args.seed[0]:
                    executed = {"velocity": with_v, "state": state_only, "acceleration": with_a}
                    policies[obj] = (executed[args.policy], joint)
                gt = rec.ground_truth.demos
                floor_policy = fit_force_policy_from_states(
                    [t.state[:, 0] for t in gt], [t.required_force for t in gt], **sel
                )
                cols = [
                    phase_rmse(state_only, rec),
                    phase_rmse(state_only, rec, moving=True),
                    phase_rmse(with_v, rec),
                    phase_rmse(with_v, rec, moving=True),
                    phase_rmse(with_a, rec, moving=True),
                ]
                by_state = state_rmse(state_only, rec)
                floor = phase_rmse(floor_policy, rec, moving=True)
                forces = [d.force for d in rec.demos]
                sensor = phase_rmse(state_only, rec, forces=forces, moving=True)
                for phase in cols[0]:
                    p = cols[0][phase][1]
                    vals = [100 * col[phase][0] / p for col in cols]
                    vals += [100 * by_state[phase][1] / p, 100 * floor[phase][0] / p]
                    vals.append(100 * sensor[phase][0] / p)
                    results.setdefault((obj, phase), []).append(vals)
                    print(
                        f"{obj:<14}{seed:>4} {phase:<7}{p:9.2f}"
                        + "".join(
                            f"{v:{max(len(n) + 1, 8) - 1}.1f}%"
                            for n, v in zip(names, vals, strict=True)
                        ),
                        flush=True,
                    )
    if len(args.seed) > 1:
        print(f"\nover recording seeds {args.seed}: median / worst (moving columns)")
        heads = ("f(s) moving", "f(s,v) moving", "f(s,v,a) moving")
        print(f"{'object':<14}{'phase':<7}" + "".join(f"{h:>17}" for h in heads))
        for (obj, phase), rows in results.items():
            arr = np.array(rows)
            cells = []
            for c in (1, 3, 4):
                cells.append(f"{np.median(arr[:, c]):9.1f} / {arr[:, c].max():4.1f}")
            print(f"{obj:<14}{phase:<7}" + "".join(f"{c:>17}" for c in cells))
    if "car_door" not in policies or args.trials <= 0:
        return 0
    policy, joint = policies["car_door"]
    rng = np.random.default_rng(args.seed[0])
    starts = [8.0] + list(rng.uniform(0.0, 40.0, args.trials - 1))
    ok = 0
    print(
        f"\n{'trial':<6}{'start [deg]':>12}{'max [deg]':>10}{'end [deg]':>10}{'t [s]':>7}  result"
    )
    for i, s0 in enumerate(starts):
        t0 = time.perf_counter()
        success, smax, send, T = run_trial(policy, joint, s0, feedback=not args.feed_forward)
        ok += success
        print(
            f"{i:<6}{s0:12.2f}{smax:10.2f}{send:10.2f}{T:7.2f}  {'ok' if success else 'FAIL'}"
            f"  ({time.perf_counter() - t0:.1f} s wall)",
            flush=True,
        )
    print(
        f"\ncar_door execution: {ok} / {len(starts)} trials reached within 2 deg of open, "
        "then of closed"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
