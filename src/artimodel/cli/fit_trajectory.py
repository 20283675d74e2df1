"""``artimodel fit-trajectory FILE... [--method bic|paper] [--json]``: one joint fit per log file.

With ``--json``: the joint JSON of DESIGN.md plus ``"bic": {"rigid", "prismatic", "revolute"}``,
``"residual_m"`` and diagnostics (``file``, ``method``, ``reason``, ``radius_m``, ``sweep_rad``,
``travel_m``, ``noise_m``); one object for one file, a list (in argument order) for several.
"""

from __future__ import annotations

import argparse
import math

from ..io.trajectory import read_trajectory
from ..kinematics.joints import METHODS, fit_joint
from ..progress import StderrProgress, report
from .common import Output

NAME = "fit-trajectory"


def register(subparsers, parents) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        NAME,
        parents=parents,
        help="fit a joint (type, axis, limits) to handle trajectories",
        description=(
            "Fit one joint to each trajectory log (Sturm's format: 'x y z' or 'x y z qx qy qz qw' "
            "per line, extra columns ignored). --method bic (default) selects rigid / prismatic / "
            "revolute by BIC of robust fits with a minimum sweep for revolute joints; --method "
            "paper applies eq. (4) of the paper as written (frame-aligned motion only)."
        ),
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="trajectory log(s)")
    p.add_argument(
        "--method", choices=METHODS, default="bic", help="model selection (default: bic)"
    )
    p.add_argument(
        "--min-sweep-deg",
        type=float,
        default=15.0,
        help="smallest sweep accepted as revolute (bic; default 15)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the sample consensus (default 0)")
    return p


def _line(path: str, d: dict) -> str:
    kind = d["type"]
    axis = ", ".join(f"{x:+.3f}" for x in d["axis"])
    if kind == "revolute":
        extra = (
            f"radius {d.get('radius_m', math.nan):.3f} m, range "
            f"[{math.degrees(d['lower']):.1f}, {math.degrees(d['upper']):.1f}] deg"
        )
    elif kind == "prismatic":
        extra = f"range [{d['lower']:.3f}, {d['upper']:.3f}] m"
    else:
        extra = "no motion"
    return (
        f"{path}: {kind:9s} axis [{axis}] {extra}, residual {1e3 * d['residual_m']:.2f} mm "
        f"({d['reason']})"
    )


def run(args) -> Output:
    progress = StderrProgress(enabled=not args.quiet)
    results = []
    lines = []
    for k, path in enumerate(args.files):
        report(progress, "fitting trajectories", k / len(args.files))
        pos = read_trajectory(path)
        fit = fit_joint(
            pos, method=args.method, min_sweep_deg=args.min_sweep_deg, random_state=args.seed
        )
        d = {"file": str(path)}
        d.update(fit.to_dict())
        results.append(d)
        lines.append(_line(str(path), d))
    report(progress, "fitting trajectories", 1.0)
    data = results[0] if len(results) == 1 else results
    return Output(data=data, text="\n".join(lines))
