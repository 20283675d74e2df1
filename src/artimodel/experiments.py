"""The paper's pitstop experiment (section 3), end to end in the simulator: `artimodel demo`.

1. Simulate the car door (depth frames with the arm in view, three kinesthetic demonstrations),
   build its model Obj = (S, J, f) and store it; build and store the other built-in objects too.
2. New episode: the door is already open at 8 degrees. One Kinect frame: recognise the object among
   the stored models, estimate its joint state, plan "open fully, then close", execute the plan
   through the arm.
3. Write the paper's figures 3 to 8, ``summary.json`` (every figure of merit next to its ground
   truth) and ``report.html``.
"""

from __future__ import annotations

import html
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ArtimodelError
from .progress import ProgressFn, report

__all__ = ["DEMO_OBJECTS", "run_demo", "write_report_html"]

#: Other objects modelled and stored beside the car door (recognition among >= 6 models).
DEMO_OBJECTS = ("cabinet_door", "dishwasher", "drawer", "tap", "phone_arm")

FIGURES = {
    "fig3_phone_arm_skeletonization.png": "Fig. 3: skeletonization of a multi-joint object (phone "
    "arm): object cloud, cutting-plane vector field, smoothed field, lines, nodes and topology.",
    "fig4_phone_arm_node_traces.png": "Fig. 4: skeleton node traces of the phone arm across frames "
    "and the DIF cost of eq. (3): the pattern changes when the second joint starts moving.",
    "fig5_car_door_skeletonization.png": "Fig. 5 (a-c): skeletonization of the car door "
    "(plate-like object, single revolute joint).",
    "fig5d_car_door_node_traces.png": "Fig. 5 (d): car door node traces and DIF: one moving link.",
    "fig6_joint_states.png": "Fig. 6: joint-angle state space of the three demonstrations, from "
    "the handle positions through the fitted joint.",
    "fig7_force_policy.png": "Fig. 7: demonstrated force and learned GMR force (mean and 2-sigma "
    "band) per phase: (a) opening, (b) closing.",
    "fig8_generalised_profile.png": "Fig. 8: generalised force profile for the new task (door open "
    "at 8 degrees: open fully, then close).",
    "fig8b_execution.png": "Execution of the Fig. 8 plan through the arm: joint angle over time "
    "and the commanded force.",
}


def _deg(x: float) -> float:
    return math.degrees(float(x))


def _model_one(name: str, out: Path, seed: int, frames: int, demos: int, store, progress):
    from .io import load_recording
    from .pipeline import BuildParams, build_model
    from .sim import simulate_recording

    t0 = time.perf_counter()
    (out / "recordings").mkdir(parents=True, exist_ok=True)
    rec_dir = simulate_recording(
        name, out / "recordings" / name, frames=frames, demos=demos, seed=seed
    )
    t_sim = time.perf_counter() - t0
    rec = load_recording(rec_dir)
    model, rep = build_model(rec, name=name, params=BuildParams(random_state=seed))
    rep.timings["simulate"] = t_sim
    store.put(model)
    report(progress, f"model {name}", 1.0)
    return rec, model, rep


def _plot_execution(ep, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ms = 1000.0 * ep.t
    a1.plot(ms, np.degrees(ep.states), color="tab:blue", label="door angle (ground truth)")
    a1.axhline(math.degrees(ep.open_target), color="k", ls="--", lw=0.8, label="limits")
    a1.axhline(math.degrees(ep.closed_target), color="k", ls="--", lw=0.8)
    a1.set_ylabel("angle [deg]")
    a1.legend(loc="best", fontsize=8)
    for k, c in enumerate(("fx", "fy", "fz")):
        a2.plot(ms, ep.forces[:, k], lw=0.8, label=c)
    a2.set_xlabel("time step [ms]")
    a2.set_ylabel("commanded force [N]")
    a2.legend(loc="best", fontsize=8)
    fig.suptitle(
        f"Execution from {math.degrees(ep.true_state):.1f} deg: "
        f"{'success' if ep.success else 'failure'}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_demo(
    out: str | os.PathLike[str],
    seed: int = 0,
    initial_deg: float = 8.0,
    frames: int = 30,
    other_frames: int = 20,
    progress: ProgressFn | None = None,
) -> dict[str, Any]:
    """Run the pitstop experiment; write figures, summary.json and report.html into ``out``.

    Parameters
    ----------
    out : path
        Output folder (created). Its ``models.db`` is replaced: the demo starts from an empty
        store, so that recognition is among the models it built itself.
    seed : int
    initial_deg : float
        The door's opening at the start of the new episode [deg] (the paper: 8).
    frames, other_frames : int
        Depth frames simulated for the car door and for each other object.

    Returns
    -------
    summary : dict
        Also written to ``out/summary.json``.
    """
    from threadpoolctl import threadpool_limits

    from .cli.recognize import recognize_frame
    from .episode import observe_sim_frame, run_episode
    from .evaluation import force_rmse_per_phase, joint_errors
    from .io import atomic_write_json, atomic_write_text
    from .kinematics import estimate_joint_count
    from .plots import plot_skeleton_panels
    from .plots.haptics import plot_force_policy, plot_joint_states, plot_profile
    from .plots.kinematics import plot_joint_count
    from .store import open_store

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    summary: dict[str, Any] = {"seed": seed}
    db = out / "models.db"
    if db.exists():
        db.unlink()
    store = open_store(db)
    with threadpool_limits(1):
        # 1. model the car door and the other objects
        report(progress, "model car_door", 0.0)
        rec, model, rep = _model_one("car_door", out, seed, frames, 3, store, progress)
        atomic_write_json(out / "car_door_model.json", model.to_dict())
        gt = rec.ground_truth.joints[0]
        demo_states = np.concatenate([d.state[:, 0] for d in rec.ground_truth.demos])
        jerr = joint_errors(
            model.joints[0], gt, (float(demo_states.min()), float(demo_states.max()))
        )
        count = rep.trace_analysis.count if rep.trace_analysis is not None else None
        summary["car_door"] = {
            "joint": model.joints[0].to_dict(),
            "true_joint": gt.to_dict(),
            "errors": jerr,
            "demonstrated_range_deg": [_deg(demo_states.min()), _deg(demo_states.max())],
            "joint_count": None if count is None else int(count.n_joints),
            "single_joint_detected": None if count is None else bool(count.n_joints == 1),
            "vision_only_joint_errors": (
                joint_errors(rep.trace_joints[0], gt) if rep.trace_joints else None
            ),
            "force_rmse": force_rmse_per_phase(model, rec),
            "timings_s": rep.timings,
            "notes": rep.notes,
        }
        others = {}
        phone = None
        for name in DEMO_OBJECTS:
            report(progress, f"model {name}", 0.0)
            try:
                o_rec, o_model, o_rep = _model_one(
                    name, out, seed, other_frames, 3, store, progress
                )
            except ArtimodelError as exc:  # one object failing to model must not hide the rest
                others[name] = {"error": f"{type(exc).__name__}: {exc}"}
                report(progress, f"model {name} FAILED", 1.0)
                continue
            o_count = (
                o_rep.trace_analysis.count.n_joints if o_rep.trace_analysis is not None else None
            )
            entry = {
                "n_joints": o_model.n_joints,
                "true_n_joints": len(o_rec.ground_truth.joints),
                "joint_count": o_count,
                "joints": [
                    joint_errors(j, g)
                    for j, g in zip(o_model.joints, o_rec.ground_truth.joints, strict=False)
                ],
                "timings_s": o_rep.timings,
            }
            others[name] = entry
            if name == "phone_arm":
                phone = (o_rec, o_model, o_rep)
        summary["other_models"] = others
        summary["stored_models"] = store.names()

        # 2. the new episode: door open at 8 degrees
        s0 = math.radians(initial_deg)
        report(progress, "new episode", 0.0)
        pts, robot, depth, intr, T = observe_sim_frame("car_door", [s0], seed=seed + 4242)
        t0 = time.perf_counter()
        rec_result = recognize_frame(store, pts, robot, view_point=T[:3, 3])
        t_recog = time.perf_counter() - t0
        ep = run_episode(store.get(rec_result["name"]), "car_door", s0, seed=seed + 4242)
        summary["episode"] = {
            "initial_state_deg": initial_deg,
            "recognised_as": rec_result["name"],
            "recognised_correctly": rec_result["name"] == "car_door",
            "recognition_score": rec_result["score"],
            "ranking": rec_result["ranking"],
            "estimated_state_deg": _deg(rec_result["state"][0]) if rec_result["state"] else None,
            "state_error_deg": abs(_deg(rec_result["state"][0]) - initial_deg)
            if rec_result["state"]
            else None,
            "recognition_seconds": t_recog,
            **{k: v for k, v in ep.summary().items() if k not in ("unit",)},
            "open_target_deg": _deg(ep.open_target),
            "closed_target_deg": _deg(ep.closed_target),
            "max_open_error_deg": _deg(ep.max_open_error),
            "final_close_error_deg": _deg(ep.final_close_error),
            "max_angle_deg": _deg(ep.states.max()),
            "final_angle_deg": _deg(ep.states[-1]),
        }
        store.close()

        # 3. figures
        report(progress, "figures", 0.0)
        if phone is not None:
            p_obs = phone[2].observations
            k3 = max(
                range(len(p_obs)),
                key=lambda k: 0 if p_obs[k].skeleton is None else len(p_obs[k].points),
            )
            if p_obs[k3].skeleton_result is not None:
                plot_skeleton_panels(
                    p_obs[k3].skeleton_result,
                    out / "fig3_phone_arm_skeletonization.png",
                    object_points=p_obs[k3].points,
                    title="phone arm",
                )
            plot_joint_count(
                phone[2].traces,
                estimate_joint_count(phone[2].traces),
                path=out / "fig4_phone_arm_node_traces.png",
            )
        c_obs = rep.observations
        k5 = next(k for k, o in enumerate(c_obs) if o.skeleton is not None)
        plot_skeleton_panels(
            c_obs[k5].skeleton_result,
            out / "fig5_car_door_skeletonization.png",
            object_points=c_obs[k5].points,
            title="car door",
        )
        plot_joint_count(
            rep.traces,
            estimate_joint_count(rep.traces),
            path=out / "fig5d_car_door_node_traces.png",
        )
        plot_joint_states(
            [d.t for d in rec.demos],
            rep.demo_states,
            unit="rad",
            path=out / "fig6_joint_states.png",
        )
        plot_force_policy(
            model.force_policy,
            rep.demo_states,
            [d.force for d in rec.demos],
            path=out / "fig7_force_policy.png",
        )
        plot_profile(ep.profile, path=out / "fig8_generalised_profile.png")
        _plot_execution(ep, out / "fig8b_execution.png")
        import matplotlib.pyplot as plt

        plt.close("all")
        report(progress, "figures", 1.0)
    summary["figures"] = {k: v for k, v in FIGURES.items() if (out / k).exists()}
    summary["total_seconds"] = time.perf_counter() - t_start
    atomic_write_json(out / "summary.json", _jsonable(summary))
    atomic_write_text(out / "report.html", write_report_html(summary))
    return summary


def _jsonable(x: Any) -> Any:
    from .cli.common import to_jsonable

    return to_jsonable(x)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_fmt(w)}" for k, w in v.items())
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(w) for w in v) + "]"
    return html.escape(str(v))


def write_report_html(summary: dict[str, Any]) -> str:
    """A self-contained HTML page showing the figures and the figures of merit."""
    ep = summary.get("episode", {})
    car = summary.get("car_door", {})
    rows = [
        ("Recognised as", ep.get("recognised_as"), "car_door"),
        (
            "Estimated initial angle [deg]",
            ep.get("estimated_state_deg"),
            ep.get("initial_state_deg"),
        ),
        ("State error [deg]", ep.get("state_error_deg"), "<= 1"),
        (
            "Reached open limit",
            ep.get("reached_open"),
            f"within 2 deg of {_fmt(ep.get('open_target_deg'))}",
        ),
        (
            "Reached closed limit",
            ep.get("reached_closed"),
            f"within 2 deg of {_fmt(ep.get('closed_target_deg'))}",
        ),
        ("Joint type", car.get("errors", {}).get("type"), car.get("errors", {}).get("true_type")),
        ("Axis error [deg]", car.get("errors", {}).get("axis_deg"), "0"),
        ("Axis position error [mm]", car.get("errors", {}).get("position_mm"), "0"),
        ("Limit error vs demonstrated range [deg]", car.get("errors", {}).get("limit_error"), "0"),
        ("Single joint detected (eq. 3)", car.get("single_joint_detected"), True),
        ("Force RMSE per phase", car.get("force_rmse"), "vs ground-truth required force"),
    ]
    table = "\n".join(
        f"<tr><td>{html.escape(a)}</td><td>{_fmt(b)}</td><td>{_fmt(c)}</td></tr>"
        for a, b, c in rows
    )
    figs = "\n".join(
        f'<figure><img src="{html.escape(name)}" alt="{html.escape(name)}">'
        f"<figcaption>{html.escape(cap)}</figcaption></figure>"
        for name, cap in summary.get("figures", {}).items()
    )
    raw = html.escape(json.dumps(_jsonable(summary), indent=2))
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>artimodel demo: pitstop car door</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:4px 8px}}
figure{{margin:1.5em 0}}img{{max-width:100%;border:1px solid #eee}}
pre{{background:#f6f6f6;padding:1em;overflow:auto;font-size:12px}}</style></head>
<body><h1>Pitstop experiment: model, recognise and operate a car door</h1>
<p>Simulated Kinect frames and kinesthetic demonstrations (PyBullet, KUKA iiwa); every figure of
merit next to the simulator's ground truth. Total time {summary.get("total_seconds", 0):.0f} s.</p>
<table><tr><th>quantity</th><th>measured</th><th>ground truth / goal</th></tr>
{table}</table>
<h2>Figures</h2>{figs}
<h2>summary.json</h2><pre>{raw}</pre></body></html>
"""
