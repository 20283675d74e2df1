"""``artimodel export-urdf MODEL --out object.urdf``: write a model as URDF (links from the
skeleton, joints with axis, origin and limits; see :mod:`artimodel.urdf_export`).

MODEL is a ``model.json`` (what ``artimodel model`` writes), or with ``--store DB`` the name of a
stored model. ``--json`` prints ``{"out", "model", "joints": [{"name", "type", "parent", "child"}],
"links"}``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ..io import read_model_json
from ..urdf_export import BASE_LINK, export_urdf, urdf_names
from .common import Output

__all__ = ["register", "run"]


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "export-urdf",
        parents=parents,
        help="write a model as URDF (loads in PyBullet, ROS, ...)",
        description=(
            "Write an articulated-object model as URDF: a fixed base link, one link per joint "
            "(shapes from the skeleton lines), joints with axis, origin and limits in the parent "
            "frame. MODEL is a model.json, or a model name with --store DB."
        ),
    )
    p.add_argument("model", metavar="MODEL", help="model.json (or a name with --store)")
    p.add_argument("--out", required=True, metavar="URDF", help="URDF file to write")
    p.add_argument("--store", metavar="DB", help="take MODEL by name from this model store")
    p.add_argument("--robot-name", metavar="NAME", help="<robot name> (default: the model's)")
    p.add_argument(
        "--link-mass",
        type=float,
        default=1.0,
        metavar="KG",
        help="mass of each moving link [kg] (default 1)",
    )
    return p


def run(args: argparse.Namespace) -> Output:
    if args.store:
        from ..store import ModelStore

        with ModelStore(args.store, create=False) as store:
            model = store.get(args.model)
    else:
        model = read_model_json(args.model)
    out = Path(args.out)
    if out.is_dir():
        raise InputError(f"Expected --out to name a file, got the folder {out}")
    export_urdf(model, out, robot_name=args.robot_name, link_mass_kg=args.link_mass)
    joint_names, link_names = urdf_names(model)
    joints = []
    for m, j in enumerate(model.joints):
        parent = BASE_LINK if j.parent < 0 else link_names[j.parent]
        joints.append(
            {
                "index": m,
                "name": joint_names[m],
                "type": j.type.value,
                "parent": parent,
                "child": link_names[m],
            }
        )
    data = {
        "out": str(out),
        "model": model.name,
        "joints": joints,
        "links": [BASE_LINK, *link_names],
    }
    text = f"wrote {out}: {model.n_joints} joint(s), {model.n_joints + 1} links"
    return Output(data, text)
