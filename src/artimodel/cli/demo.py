"""``artimodel demo [--out DIR]``: the paper's pitstop experiment end to end (see
:mod:`artimodel.experiments`)."""

from __future__ import annotations

import argparse

from .common import Output

NAME = "demo"


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="the paper's car-door experiment, end to end in the simulator",
        description="Simulate and model the car door (and five other objects, all stored), then a "
        "new episode with the door open at 8 degrees: recognise it from one frame, estimate its "
        "state, plan open-then-close and execute it through the arm. Writes figures 3-8, "
        "summary.json and report.html.",
    )
    p.add_argument(
        "--out", default="demo-out", metavar="DIR", help="output folder (default demo-out)"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--initial-deg",
        type=float,
        default=8.0,
        help="door opening at the start of the new episode [deg] (default 8)",
    )
    return p


def run(args) -> Output:
    from ..experiments import run_demo
    from ..progress import StderrProgress

    s = run_demo(
        args.out,
        seed=args.seed,
        initial_deg=args.initial_deg,
        progress=StderrProgress(enabled=not args.quiet),
    )
    ep, car = s["episode"], s["car_door"]
    err = car["errors"]
    lines = [
        f"car door model: {err['type']} joint, axis error {err['axis_deg']:.3f} deg, "
        f"position error {err.get('position_mm', float('nan')):.1f} mm; single joint detected: "
        f"{car['single_joint_detected']}",
        "force RMSE / peak: "
        + ", ".join(
            f"{ph} {v['rmse_n']:.2f} N / {v['peak_n']:.1f} N ({100 * v['ratio']:.1f}%)"
            for ph, v in car["force_rmse"].items()
        ),
        f"stored models: {', '.join(s['stored_models'])}",
        f"new episode at {ep['initial_state_deg']:.1f} deg: recognised as {ep['recognised_as']!r} "
        f"(score {ep['recognition_score']:.3f}), estimated {ep['estimated_state_deg']:.2f} deg "
        f"(error {ep['state_error_deg']:.2f} deg)",
        f"execution: open limit {'reached' if ep['reached_open'] else 'NOT reached'} (max "
        f"{ep['max_angle_deg']:.1f} of {ep['open_target_deg']:.1f} deg), closed "
        f"{'reached' if ep['reached_closed'] else 'NOT reached'} "
        f"(final {ep['final_angle_deg']:.1f} deg)",
        f"wrote {args.out}/summary.json, {args.out}/report.html and {len(s['figures'])} figures in "
        f"{s['total_seconds']:.0f} s",
    ]
    return Output(s, "\n".join(lines))
