"""``artimodel evaluate [--suite quick|standard] --out results.json``: objects x seeds x noise
levels against the simulator's ground truth (see :mod:`artimodel.evaluation`)."""

from __future__ import annotations

import argparse

from .common import Output, to_jsonable

NAME = "evaluate"


def register(subparsers, parents) -> argparse.ArgumentParser:
    from ..sim.recorder import CAMERAS

    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="accuracy of every stage against simulator ground truth",
        description="Simulate, model and test objects x seeds x noise levels; print the table of "
        "joint type accuracy, axis angle and position error, joint state error, force RMSE per "
        "phase, execution success, recognition top-1 and time per stage.",
    )
    p.add_argument("--suite", choices=("quick", "standard"), default="quick")
    p.add_argument("--out", required=True, metavar="RESULTS_JSON")
    p.add_argument(
        "--data",
        metavar="DIR",
        help="PartNet-Mobility folder (default ../shared/data/partnet-mobility beside the project)",
    )
    p.add_argument("--workdir", metavar="DIR", help="keep the simulated recordings here")
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="evaluate N cases at once, one process each (default 1); the results do not change",
    )
    p.add_argument(
        "--camera",
        choices=CAMERAS,
        default="framed",
        help="camera placement of every recording and new frame (default framed: far enough "
        "back that the swept volume is in view; near: then brought towards the object while "
        "it stays in view, see `simulate --help`)",
    )
    return p


def run(args) -> Output:
    from ..evaluation import run_suite
    from ..io import atomic_write_json
    from ..progress import StderrProgress

    res = run_suite(
        args.suite,
        workdir=args.workdir,
        data_root=args.data,
        jobs=args.jobs,
        camera=args.camera,
        progress=StderrProgress(enabled=not args.quiet),
    )
    atomic_write_json(args.out, to_jsonable(res))
    stages = ", ".join(f"{k} {v:.2f}s" for k, v in res["stage_seconds"].items())
    text = f"{res['table']}\n\nmedian time per stage: {stages}\nwrote {args.out}"
    return Output(to_jsonable({k: v for k, v in res.items() if k != "cases"}), text)
