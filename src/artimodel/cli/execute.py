"""``artimodel execute --store DB --name NAME --object OBJECT --initial-state X``: in the simulator,
start the object at X, see one frame, estimate the state, plan the goal and execute it through the
arm; report whether the goal was reached (against the simulator's ground truth)."""

from __future__ import annotations

import argparse
import math

from ..haptics import GOALS
from .common import Output

NAME = "execute"


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="simulator: run a plan through the arm and check the goal",
        description="Simulated episode: the object starts at --initial-state; the robot sees one "
        "Kinect frame, estimates the joint state with the stored model, generates the force "
        "profile of --goal and applies it through the arm (tau = g + J^T f). Success: within "
        "2 deg / 1 cm of the open limit, then of the closed limit.",
    )
    p.add_argument("--store", required=True, metavar="DB")
    p.add_argument("--name", required=True, help="stored model name")
    p.add_argument("--object", help="simulated object (default: the model name)")
    p.add_argument("--urdf", help="URDF of the simulated object (with --joint)")
    p.add_argument("--joint", help="joint name in --urdf")
    p.add_argument(
        "--initial-state", type=float, required=True, help="true initial joint state [rad or m]"
    )
    p.add_argument("--goal", choices=GOALS, default="open-close")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", choices=("kinect", "none"), default="kinect")
    p.add_argument("--duration", type=float, default=25.0, help="time limit [s] (default 25)")
    p.add_argument(
        "--feed-forward-only",
        action="store_true",
        help="no feedback term: the paper's pure feed-forward force",
    )
    return p


def run(args) -> Output:
    from ..episode import run_episode
    from ..store import open_store

    with open_store(args.store, create=False) as store:
        model = store.get(args.name)
    res = run_episode(
        model,
        None if args.urdf else (args.object or args.name),
        args.initial_state,
        seed=args.seed,
        goal=args.goal,
        noise=args.noise,
        urdf=args.urdf,
        joint=args.joint,
        duration_s=args.duration,
        feedback=not args.feed_forward_only,
    )
    data = res.summary()
    data["name"] = model.name
    rad = res.unit == "rad"
    show = (lambda x: f"{math.degrees(x):.2f} deg") if rad else (lambda x: f"{1000 * x:.1f} mm")
    text = "\n".join(
        [
            f"{model.name}: true state {show(res.true_state)}, "
            f"estimated {show(res.estimated_state)}",
            f"  open limit {show(res.open_target)}: closest {show(res.max_open_error)} away -> "
            f"{'reached' if res.reached_open else 'NOT reached'}",
            f"  closed limit {show(res.closed_target)}: "
            f"final {show(res.final_close_error)} away -> "
            f"{'reached' if res.reached_closed else 'NOT reached'}",
            f"  {'SUCCESS' if res.success else 'FAILURE'} in {data['duration_s']:.1f} s simulated",
        ]
    )
    return Output(data, text)
