"""``artimodel store list|show|delete --store DB [--name NAME] [--json]``: look into a model store.

- ``list``: one line per model (name, joints, last update); ``--json``:
  ``{"store", "models": [...]}``.
- ``show --name NAME``: the model's joints, skeleton and force policy; ``--json`` prints the model
  dict itself (the content of a ``model.json``, so ``... show --name X --json > model.json`` works).
- ``delete --name NAME``: removes it (one transaction); ``--json``: ``{"store", "deleted"}``.
"""

from __future__ import annotations

import argparse
import math

from ..errors import InputError
from ..store import ModelStore
from .common import Output

__all__ = ["register", "run"]

ACTIONS = ("list", "show", "delete")


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "store",
        parents=parents,
        help="list, show or delete the models of a model store",
        description=(
            "Look into a model store: list its models, show one (--json prints its model.json), "
            "or delete one. DB is a path or a URL such as sqlite:///models.db."
        ),
    )
    p.add_argument("action", choices=ACTIONS, help="what to do")
    p.add_argument("--store", required=True, metavar="DB", help="store path or sqlite:/// URL")
    p.add_argument("--name", metavar="NAME", help="model name (show, delete)")
    return p


def _fmt_vec(v) -> str:
    return "[" + ", ".join(f"{float(x):+.4f}" for x in v) + "]"


def _show_text(model, summary) -> str:
    lines = [
        f"{model.name}: {model.n_joints} joint(s); created {summary.created}, updated "
        f"{summary.updated}; {summary.size_bytes} bytes"
    ]
    for k, j in enumerate(model.joints):
        if j.unit == "rad":
            lim = f"[{math.degrees(j.lower):.1f}, {math.degrees(j.upper):.1f}] deg"
        else:
            lim = f"[{j.lower:.4f}, {j.upper:.4f}] m"
        parent = "base" if j.parent < 0 else f"joint {j.parent}"
        name = f" {j.name!r}" if j.name else ""
        lines.append(
            f"  joint {k}{name}: {j.type.value}, axis {_fmt_vec(j.axis)}, origin "
            f"{_fmt_vec(j.origin)} m, limits {lim}, on {parent}"
        )
    s = model.skeleton
    if s is None:
        lines.append("  skeleton: none (not used in recognition)")
    else:
        kind = "plate-like" if s.plane_like else "pipe-like"
        lines.append(
            f"  skeleton: {len(s.nodes)} nodes ({s.n_roots} root, {s.n_links} link), "
            f"{len(s.lines)} lines, {kind}, extent {_fmt_vec(s.extent)} m"
        )
    if model.force_policy is None:
        lines.append("  force policy: none")
    else:
        phases = sorted(model.force_policy.to_dict().get("phases", {}))
        lines.append(f"  force policy: phases {', '.join(phases)}")
    if model.provenance:
        lines.append("  provenance: " + ", ".join(f"{k}={v}" for k, v in model.provenance.items()))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> Output:
    if args.action in ("show", "delete") and not args.name:
        raise InputError(
            f"`artimodel store {args.action}` needs --name NAME; `artimodel store list --store "
            f"{args.store}` shows the names"
        )
    with ModelStore(args.store, create=False) as store:
        if args.action == "list":
            summaries = store.list()
            data = {"store": args.store, "models": [s.to_dict() for s in summaries]}
            if not summaries:
                return Output(data, f"{args.store}: no models")
            w = max(4, *(len(s.name) for s in summaries))
            rows = [f"{'name':<{w}}  joints  types{'':<22} updated"]
            for s in summaries:
                types = ",".join(s.joint_types) or "-"
                rows.append(f"{s.name:<{w}}  {s.n_joints:>6}  {types:<27} {s.updated}")
            return Output(data, "\n".join(rows))
        if args.action == "show":
            summary = store.summary(args.name)
            model = store.get(args.name)
            return Output(model.to_dict(), _show_text(model, summary))
        store.delete(args.name)
        return Output(
            {"store": args.store, "deleted": args.name}, f"deleted {args.name!r} from {args.store}"
        )
