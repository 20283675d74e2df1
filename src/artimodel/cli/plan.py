"""``artimodel plan --store DB --name NAME --depth DEPTH_PNG --meta META_JSON --goal open-close
--out profile.csv``: the current joint state from one frame, then the force profile of the task."""

from __future__ import annotations

import argparse
import math

from ..haptics import GOALS
from ..io import write_csv_table
from .common import Output
from .frames import add_frame_arguments, load_frame

NAME = "plan"


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="force profile of a task from the object's current state",
        description="Estimate the current joint state of a stored model's object from one depth "
        "frame, then generalise its force policy to the goal (paper Fig. 8). The profile CSV has "
        "columns state, phase (+1 open, -1 close), fx, fy, fz and the upper triangle of the force "
        "covariance.",
    )
    p.add_argument("--store", required=True, metavar="DB")
    p.add_argument("--name", required=True, help="stored model name")
    add_frame_arguments(p, depth_flag="--depth")
    p.add_argument("--goal", choices=GOALS, default="open-close")
    p.add_argument("--out", required=True, metavar="PROFILE_CSV")
    p.add_argument("--points", type=int, default=200, help="profile length (default 200)")
    return p


def run(args) -> Output:
    from ..pipeline import plan
    from ..store import open_store

    frame = load_frame(args)
    with open_store(args.store, create=False) as store:
        model = store.get(args.name)
    result = plan(
        model,
        frame.points,
        goal=args.goal,
        robot=frame.robot,
        n_points=args.points,
        view_point=frame.meta.T_cam2world[:3, 3],
    )
    cols, table = result.profile.to_table()
    write_csv_table(args.out, cols, table)
    prof = result.profile
    unit = prof.unit
    state = [float(x) for x in result.state]
    data = {
        "name": model.name,
        "goal": args.goal,
        "state": state,
        "unit": unit,
        "state_deg": [math.degrees(x) for x in state] if unit == "rad" else None,
        "n_points": len(prof),
        "start_state": float(prof.states[0]),
        "end_state": float(prof.states[-1]),
        "max_force_n": float(abs(prof.forces).max()) if len(prof) else 0.0,
        "out": str(args.out),
    }
    show = (lambda x: f"{math.degrees(x):.2f} deg") if unit == "rad" else (lambda x: f"{x:.4f} m")
    text = (
        f"{model.name}: current state {show(state[0])}; {args.goal} profile of {len(prof)} points "
        f"from {show(data['start_state'])} to {show(data['end_state'])}, peak force "
        f"{data['max_force_n']:.1f} N\nwrote {args.out}"
    )
    return Output(data, text)
