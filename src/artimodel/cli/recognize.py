"""``artimodel recognize DEPTH_PNG --meta META_JSON --store DB``: which stored object is this, and
what is its current joint state?"""

from __future__ import annotations

import argparse
import math

from .common import Output
from .frames import add_frame_arguments, load_frame

NAME = "recognize"


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="recognise the object in a depth frame and estimate its state",
        description="Depth frame -> skeleton and object cloud -> skeleton descriptor and the "
        "fit of each stored model's reference cloud (any placement about the vertical, any joint "
        "state) scored against every stored model -> the best model's joint state from the frame "
        "(1-D/n-D fit of its reference cloud).",
    )
    add_frame_arguments(p)
    p.add_argument(
        "--store", required=True, metavar="DB", help="model store (path or sqlite:///path)"
    )
    return p


def recognize_frame(store, points, robot=None, view_point=None) -> dict:
    """Recognise the object in one frame's points and estimate its joint state.

    Returns
    -------
    dict
        name, score, ranking [(name, score)...], state (list), unit(s), degrees for revolute.
    """
    from ..pipeline import estimate_state, observe
    from ..recognition import accept, recognize

    obs = observe(points, robot, view_point=view_point)
    if obs.skeleton is None:
        from ..errors import RecognitionError

        raise RecognitionError(f"No skeleton in the frame, nothing to recognise: {obs.error}")
    candidates = [(n, store.get(n)) for n, _ in store.descriptors()]
    ranking = recognize(obs.skeleton, candidates, points=obs.points)
    name, score = accept(ranking)
    model = dict(candidates)[name]
    state = estimate_state(model, obs.points) if model.reference_points is not None else None
    return {
        "name": name,
        "score": score,
        "ranking": [{"name": n, "score": s} for n, s in ranking],
        "state": None if state is None else [float(x) for x in state],
        "units": [j.unit for j in model.joints],
        "state_deg": None
        if state is None
        else [
            math.degrees(float(x)) if j.unit == "rad" else None
            for x, j in zip(state, model.joints, strict=False)
        ],
        "skeleton": {
            "n_lines": len(obs.skeleton.lines),
            "n_roots": obs.skeleton.n_roots,
            "n_links": obs.skeleton.n_links,
            "plane_like": obs.skeleton.plane_like,
        },
    }


def run(args) -> Output:
    from ..store import open_store

    frame = load_frame(args)
    with open_store(args.store, create=False) as store:
        data = recognize_frame(store, frame.points, frame.robot, frame.meta.T_cam2world[:3, 3])
    lines = [f"recognised {data['name']!r} (score {data['score']:.3f})"]
    if data["state"] is not None:
        for x, u, deg in zip(data["state"], data["units"], data["state_deg"], strict=False):
            lines.append(
                f"  joint state {x:.4f} {u}" + (f" ({deg:.2f} deg)" if deg is not None else "")
            )
    lines.append(
        "  ranking: " + ", ".join(f"{r['name']} {r['score']:.3f}" for r in data["ranking"])
    )
    return Output(data, "\n".join(lines))
