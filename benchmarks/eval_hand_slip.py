"""The demonstrated joint before and after the hand-slip refit (``kinematics.slip``), per case of
an evaluation suite.

For every single-joint case of the suite (``evaluation.suite_cases``): simulate its recording as
the suite does (cached in ``--cache``), fit the joint to the stacked demonstrations
(``kinematics.fit_joint_from_demos``), refit it for the hand sliding along the handle
(``kinematics.refit_for_hand_slip``), and print the axis angle error [deg], the axis position
error [mm] (revolute) and the limit error against the demonstrated range [deg or mm]
(``evaluation.joint_errors``), before -> after, with the medians over the cases.

Usage::

    .venv/bin/python benchmarks/eval_hand_slip.py [--suite standard] [--objects car_door ...]
        [--cache /tmp/eval_hand_slip]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from artimodel.evaluation import joint_errors, simulate_case, suite_cases
from artimodel.io.recording import load_recording
from artimodel.kinematics import fit_joint_from_demos, refit_for_hand_slip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="standard")
    ap.add_argument("--objects", nargs="+", default=None, help="only these objects")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/eval_hand_slip"))
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    rows = []
    print(f"{'case':34s} {'axis deg':>17s} {'pos mm':>15s} {'limit':>17s}")
    for case in suite_cases(args.suite):
        if args.objects and case.object not in args.objects:
            continue
        rec_dir = args.cache / case.label.replace("/", "_")
        if not (rec_dir / "meta.json").is_file():
            rec_dir = simulate_case(case, args.suite, args.cache)
        rec = load_recording(rec_dir)
        gt = rec.ground_truth
        if len(gt.joints) != 1 or len(rec.demos) < 1:
            continue
        states = np.concatenate([d.state[:, 0] for d in gt.demos])
        demo_range = (float(states.min()), float(states.max()))
        positions = [d.position for d in rec.demos]
        before = fit_joint_from_demos(positions).joint
        after, _info = refit_for_hand_slip(before, positions)
        e0 = joint_errors(before, gt.joints[0], demo_range)
        e1 = joint_errors(after, gt.joints[0], demo_range)
        rows.append((e0, e1))

        def pair(key: str, fmt: str, e0=e0, e1=e1) -> str:
            if key not in e0 or key not in e1:
                return "-"
            return f"{fmt.format(e0[key])} -> {fmt.format(e1[key])}"

        unit = e1.get("limit_unit", "")
        print(
            f"{case.label:34s} {pair('axis_deg', '{:.3f}'):>17s} "
            f"{pair('position_mm', '{:.2f}'):>15s} {pair('limit_error', '{:.2f}'):>13s} {unit}"
        )
    for key in ("axis_deg", "position_mm"):
        b = [e0[key] for e0, e1 in rows if key in e0 and key in e1]
        a = [e1[key] for e0, e1 in rows if key in e0 and key in e1]
        if b:
            print(f"median {key}: {np.median(b):.3f} -> {np.median(a):.3f} over {len(b)} cases")


if __name__ == "__main__":
    main()
