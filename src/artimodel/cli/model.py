"""``artimodel model RECORDING --out model.json [--store DB --name NAME]``: build the model
Obj = (S, J, f) of a recording (skeletons, joints, force policy) and save it."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ..io import atomic_write_json, load_recording
from ..progress import StderrProgress
from .common import Output, positive_int

NAME = "model"


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="build an articulated-object model from a recording",
        description="Recording -> skeleton per frame -> joints (count, type, axis, limits) -> "
        "force policy per phase (DTW + GMM/GMR) -> model.json (and optionally the store).",
    )
    p.add_argument("recording", metavar="RECORDING", help="recording directory")
    p.add_argument("--out", required=True, metavar="MODEL_JSON", help="model file to write")
    p.add_argument("--store", metavar="DB", help="also put the model into this store")
    p.add_argument("--name", help="model name (default: the recording's object)")
    p.add_argument(
        "--method",
        choices=("bic", "paper"),
        default="bic",
        help="joint characterisation (default: bic)",
    )
    p.add_argument("--max-frames", type=positive_int, help="use at most N frames, evenly spread")
    return p


def describe_model(model, report=None) -> list[str]:
    """Human-readable lines about a model (shared by model / demo output)."""
    lines = [f"model {model.name!r}: {model.n_joints} joint(s)"]
    for j in model.joints:
        rng = f"[{j.lower:.3f}, {j.upper:.3f}] {j.unit}"
        lines.append(
            f"  {j.name or 'joint'}: {j.type.value}, "
            f"axis [{', '.join(f'{x:+.3f}' for x in j.axis)}], "
            f"origin [{', '.join(f'{x:+.3f}' for x in j.origin)}] m, range {rng}"
        )
    if model.skeleton is not None:
        s = model.skeleton
        lines.append(
            f"  skeleton: {len(s.lines)} line(s), {s.n_roots} root(s), {s.n_links} link(s), "
            f"{'plate' if s.plane_like else 'pipe'}-like"
        )
    lines.append(f"  force policy: {'yes' if model.force_policy is not None else 'no'}")
    if report is not None:
        lines.append("  time: " + ", ".join(f"{k} {v:.1f}s" for k, v in report.timings.items()))
        lines.extend(f"  note: {n}" for n in report.notes)
    return lines


def run(args) -> Output:
    from ..pipeline import BuildParams, build_model

    rec = load_recording(args.recording)
    if args.store:
        from ..store import open_store

        open_store(args.store).close()  # fail early on a bad store, before minutes of work
    out_dir = Path(args.out).resolve().parent
    if not out_dir.is_dir():
        raise InputError(
            f"Cannot write {args.out}: folder {out_dir} does not exist; create it first"
        )
    model, report = build_model(
        rec,
        name=args.name,
        params=BuildParams(joint_method=args.method, max_frames=args.max_frames),
        progress=StderrProgress(enabled=not args.quiet),
    )
    atomic_write_json(args.out, model.to_dict())
    if args.store:
        from ..store import open_store

        with open_store(args.store) as store:
            store.put(model)
    data = {
        "name": model.name,
        "out": str(args.out),
        "store": args.store,
        "joints": [j.to_dict() for j in model.joints],
        "skeleton": None
        if model.skeleton is None
        else {
            "n_lines": len(model.skeleton.lines),
            "n_roots": model.skeleton.n_roots,
            "n_links": model.skeleton.n_links,
            "plane_like": model.skeleton.plane_like,
        },
        "force_policy": model.force_policy is not None,
        "n_frames": int(len(report.frame_indices)),
        "n_demos": len(rec.demos),
        "joint_count": None
        if report.trace_analysis is None
        else int(report.trace_analysis.count.n_joints),
        "demo_path_score": report.demo_path_score,
        "timings_s": report.timings,
        "notes": report.notes,
    }
    text = "\n".join([*describe_model(model, report), f"wrote {args.out}"])
    return Output(data, text)
