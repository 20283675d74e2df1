"""Figures of merit against the simulator's ground truth, and the `artimodel evaluate` suites.

Metrics (as in Ditto): axis angle error = arccos|a . b|; axis position error = line-to-line
distance (revolute only); joint state error = |estimate - truth| in degrees or millimetres; force
RMSE per phase of the policy's mean against the force the object's dynamics demand (ground truth)
along the demonstrations, relative to the peak of that force; execution success = reaching within
2 deg / 1 cm of the open limit and then of the closed limit; recognition top-1 among every model
built in the same run.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ArtimodelError, InputError
from .geometry import axis_angle_error, joint_state_from_points, line_to_line_distance
from .progress import ProgressFn, report
from .types import ArticulatedModel, Joint, JointType

__all__ = [
    "Case",
    "SUITES",
    "joint_errors",
    "force_rmse_per_phase",
    "suite_cases",
    "simulate_case",
    "query_state_bounds",
    "render_query_frame",
    "evaluate_case",
    "aggregate",
    "format_table",
    "run_suite",
]

PARTNET = {
    "Microwave/7236": "joint_0",
    "Faucet/148": "joint_0",
    "CabinetTall/46236": "joint_0",
    "CabinetTall/46236#drawer": "joint_1",
}


def _state_scale(unit: str) -> tuple[float, str]:
    return (math.degrees(1.0), "deg") if unit == "rad" else (1000.0, "mm")


def joint_errors(
    est: Joint, gt: Joint, demo_range: tuple[float, float] | None = None
) -> dict[str, Any]:
    """Compare an estimated joint with the ground truth.

    Parameters
    ----------
    est, gt : Joint
    demo_range : (float, float), optional
        Ground-truth state range covered by the demonstrations; the estimated limits are compared
        with it (the model can only know the range it saw).

    Returns
    -------
    dict
        type_correct, axis_deg, position_mm (revolute), limit_error (deg or mm), unit.
    """
    out: dict[str, Any] = {
        "type": est.type.value,
        "true_type": gt.type.value,
        "type_correct": est.type is gt.type,
        "axis_deg": math.degrees(axis_angle_error(est.axis, gt.axis)),
    }
    if gt.type is JointType.REVOLUTE and est.type is JointType.REVOLUTE:
        out["position_mm"] = 1000.0 * line_to_line_distance(
            est.axis, est.origin, gt.axis, gt.origin
        )
    if demo_range is not None and est.type is gt.type:
        scale, unit = _state_scale(gt.unit)
        lo, hi = demo_range
        out["limit_error"] = scale * max(abs(est.lower - lo), abs(est.upper - hi))
        out["limit_unit"] = unit
    return out


def force_rmse_per_phase(
    model: ArticulatedModel, recording, moving_fraction: float = 0.1
) -> dict[str, dict[str, float]]:
    """RMSE of the policy's mean force against the ground-truth required force, per phase.

    The state of every demonstration sample is computed through the model's joint (as the policy
    sees it), its velocity from those states (``haptics.joint_velocity``); phases are labelled as
    the policy learned them. "ratio" counts every sample of the phase, "ratio_moving" only those
    where the object moves (true joint speed above ``moving_fraction`` of that demonstration's
    peak): at rest the required force is not defined (static friction holds the object against
    any force below it, a limit stop against any force into it), while the ground truth's
    smoothed friction model says about zero there.

    Returns
    -------
    dict
        {phase: {"rmse_n", "peak_n", "ratio", "rmse_moving_n", "ratio_moving"}}
    """
    from .haptics import PHASES, joint_acceleration, joint_velocity, label_phases

    policy = model.force_policy
    gt = recording.ground_truth
    if policy is None or gt is None or not gt.demos:
        return {}
    joint = model.joints[policy.joint]
    out = {}
    for phase in PHASES:
        errs, moving, peak = [], [], 0.0
        for demo, truth in zip(recording.demos, gt.demos, strict=False):
            s = joint_state_from_points(joint, demo.position)
            lab = label_phases(s, direction=policy.open_sign)
            m = lab == (1 if phase == "open" else -1)
            if not np.any(m):
                continue
            v = joint_velocity(demo.t, s)[m] if policy.velocity_input else None
            a = joint_acceleration(demo.t, s)[m] if policy.acceleration_input else None
            pred, _ = policy.predict_batch(s[m], phase, v, a)
            errs.append(pred - truth.required_force[m])
            speed = np.abs(np.gradient(truth.state[:, policy.joint], demo.t))
            moving.append(speed[m] > moving_fraction * speed.max())
            peak = max(peak, float(np.linalg.norm(truth.required_force[m], axis=1).max()))
        if errs:
            e2 = (np.concatenate(errs) ** 2).sum(axis=1)
            mv = np.concatenate(moving)
            rmse = float(np.sqrt(e2.mean()))
            rmse_mv = float(np.sqrt(e2[mv].mean())) if mv.any() else math.nan
            out[phase] = {
                "rmse_n": rmse,
                "peak_n": peak,
                "ratio": rmse / peak if peak > 0 else math.nan,
                "rmse_moving_n": rmse_mv,
                "ratio_moving": rmse_mv / peak if peak > 0 else math.nan,
            }
    return out


@dataclass(frozen=True)
class Case:
    """One evaluation case: an object, a seed, a noise level."""

    object: str
    seed: int
    noise: str = "kinect"
    urdf: str | None = None
    joint: str | None = None
    camera: str = "framed"

    @property
    def label(self) -> str:
        return f"{self.object}/s{self.seed}/{self.noise}"

    @property
    def sim_object(self) -> str | None:
        """The simulator's object name (None for a URDF case: the simulator takes the file)."""
        return None if self.urdf else self.object


SUITES = {
    "quick": {
        "objects": ["car_door", "drawer"],
        "seeds": [0],
        "noise": ["kinect"],
        "partnet": False,
        "frames": 20,
        "demos": 3,
        "states": 3,
        "executions": 1,
    },
    "standard": {
        "objects": None,
        "seeds": [0, 1, 2],
        "noise": ["kinect", "none"],
        "none_seeds": [0],
        "partnet": True,
        "frames": 20,
        "demos": 3,
        "states": 5,
        "executions": 2,
    },
}


def _partnet_root() -> Path:
    return Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "partnet-mobility"


def suite_cases(
    suite: str, data_root: str | os.PathLike[str] | None = None, camera: str = "framed"
) -> list[Case]:
    """The cases of a suite (standard: every built-in object, the PartNet-Mobility objects of
    ``data_root`` (default ../shared/data/partnet-mobility) when present, several seeds and noise
    levels), each recorded with the ``camera`` placement (``artimodel.sim.place_camera``)."""
    from .errors import InputError
    from .sim import BUILTIN_OBJECTS
    from .sim.recorder import CAMERAS

    if suite not in SUITES:
        raise InputError(f"Expected --suite one of {sorted(SUITES)}, got {suite!r}")
    cfg = SUITES[suite]
    objects = cfg["objects"] or list(BUILTIN_OBJECTS)
    if camera not in CAMERAS:
        raise InputError(
            f"Expected --camera one of {list(CAMERAS)}, got {camera!r}; use framed (the "
            "default) or near"
        )
    cases = [
        Case(o, s, n, camera=camera)
        for o in objects
        for n in cfg["noise"]
        for s in (cfg.get("none_seeds", cfg["seeds"]) if n == "none" else cfg["seeds"])
    ]
    root = Path(data_root) if data_root else _partnet_root()
    if cfg["partnet"] and root.is_dir():
        for key, joint in PARTNET.items():
            folder = key.split("#")[0]
            urdf = root / folder / "mobility.urdf"
            if urdf.is_file():
                name = key.replace("/", "_").replace("#", "_")
                cases += [Case(name, s, "kinect", str(urdf), joint, camera) for s in cfg["seeds"]]
    return cases


def simulate_case(case: Case, suite: str, workdir: Path) -> Path:
    """Simulate a case's recording as the suite does (its frames, demonstrations, seed, noise).

    Returns
    -------
    Path
        The recording directory, under ``workdir``.
    """
    from .sim import simulate_recording

    cfg = SUITES[suite]
    return simulate_recording(
        case.object,
        workdir / case.label.replace("/", "_"),
        frames=cfg["frames"],
        demos=cfg["demos"],
        seed=case.seed,
        noise=case.noise,
        urdf=case.urdf,
        joint=case.joint,
        camera=case.camera,
    )


def query_state_bounds(ground_truth) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range the suite draws new joint states from: the joint limits within the demonstrated
    range (the model knows no more: a faucet lever demonstrated from 0 to +90 deg is not asked
    about -60 deg).

    Returns
    -------
    lo, hi : ndarray, shape (n_joints,)
    """
    lo = np.array([j.lower for j in ground_truth.joints])
    hi = np.array([j.upper for j in ground_truth.joints])
    if ground_truth.demos:
        demo_states = np.concatenate([d.state for d in ground_truth.demos])
        lo = np.maximum(lo, demo_states.min(axis=0))
        hi = np.minimum(hi, demo_states.max(axis=0))
    return lo, hi


def render_query_frame(case: Case, states: NDArray[np.float64], i: int, grasp: bool = True):
    """The suite's ``i``-th new frame of a case at joint ``states`` (render seed
    ``10000 + 97 seed + i``), the arm holding the handle or (``grasp=False``) parked out of view;
    returns ``(points, robot, T_cam2world)`` as :func:`artimodel.episode.observe_sim_frame` gives
    them."""
    from .episode import observe_sim_frame

    pts, robot, _depth, _intr, T = observe_sim_frame(
        case.sim_object,
        states,
        seed=10_000 + 97 * case.seed + i,
        noise=case.noise,
        urdf=case.urdf,
        joint=case.joint,
        grasp=grasp,
        camera=case.camera,
    )
    return pts, robot, T


def evaluate_case(case: Case, suite: str, workdir: Path) -> dict[str, Any]:
    """Simulate, model and test one case; returns its metrics (errors are recorded, not raised)."""
    from .io import load_recording
    from .pipeline import BuildParams, build_model, estimate_state, observe

    cfg = SUITES[suite]
    res: dict[str, Any] = {
        "case": case.label,
        "object": case.object,
        "seed": case.seed,
        "noise": case.noise,
        "timings_s": {},
    }
    try:
        t0 = time.perf_counter()
        rec_dir = simulate_case(case, suite, workdir)
        res["timings_s"]["simulate"] = time.perf_counter() - t0
        rec = load_recording(rec_dir)
        model, rep = build_model(rec, name=case.object, params=BuildParams(random_state=case.seed))
        res["timings_s"].update(rep.timings)
        res["model"] = model
        gt_joints = rec.ground_truth.joints
        res["n_joints"] = model.n_joints
        res["true_n_joints"] = len(gt_joints)
        res["joint_count_correct"] = model.n_joints == len(gt_joints)
        res["vision_joint_count"] = rep.vision_joint_count
        res["vision_joint_count_correct"] = res["vision_joint_count"] == len(gt_joints)
        demo_states = (
            np.concatenate([d.state for d in rec.ground_truth.demos])
            if rec.ground_truth.demos
            else None
        )
        joints = []
        for k, gtj in enumerate(gt_joints):
            if k >= model.n_joints:
                joints.append({"type_correct": False, "missing": True})
                continue
            rng = None
            if demo_states is not None and len(gt_joints) == 1:
                rng = (float(demo_states[:, k].min()), float(demo_states[:, k].max()))
            joints.append(joint_errors(model.joints[k], gtj, rng))
        res["joints"] = joints
        # vision-only joints (skeleton node traces) for the single-joint objects
        if rep.trace_joints and len(gt_joints) == 1:
            res["trace_joint"] = joint_errors(rep.trace_joints[0], gt_joints[0])
        res["force"] = force_rmse_per_phase(model, rec)
        # joint state from one frame at random states, seen as the robot sees the object before
        # it reaches for the handle (arm parked out of view: "state_errors") and while it holds
        # it (the arm hides part of the moving link: "state_errors_held")
        rng = np.random.default_rng(1000 + case.seed)
        lo, hi = query_state_bounds(rec.ground_truth)
        errs: dict[str, list] = {"state_errors": [], "state_errors_held": []}
        recog_frames = []
        t0 = time.perf_counter()
        for i in range(cfg["states"]):
            s = lo + rng.uniform(0.05, 0.95, size=len(lo)) * (hi - lo)
            for key, grasp in (("state_errors", False), ("state_errors_held", True)):
                pts, robot, T = render_query_frame(case, s, i, grasp=grasp)
                try:
                    ob = observe(pts, robot, view_point=T[:3, 3])
                except ArtimodelError as exc:  # no object in this frame: counted, not fatal
                    res.setdefault("frame_failures", []).append(f"{type(exc).__name__}: {exc}")
                    continue
                if grasp and ob.skeleton is not None:
                    recog_frames.append((ob.skeleton, ob.points))
                if model.reference_points is not None:
                    est = estimate_state(model, ob.points)
                    errs[key].append(np.abs(est - s))
        res["timings_s"]["state_estimation"] = (time.perf_counter() - t0) / max(
            2 * cfg["states"], 1
        )
        units = [j.unit for j in gt_joints]
        for key, rows in errs.items():
            if rows:
                res[key] = [
                    [float(_state_scale(u)[0] * x) for x, u in zip(row, units, strict=False)]
                    for row in np.vstack(rows)
                ]
        res["recognition_skeletons"] = recog_frames
        # execution through the arm from random initial states
        if model.force_policy is not None and len(gt_joints) == 1:
            from .episode import run_episode

            succ = []
            t0 = time.perf_counter()
            for i in range(cfg["executions"]):
                s0 = float(lo[0] + rng.uniform(0.0, 0.4) * (hi[0] - lo[0]))
                try:
                    ep = run_episode(
                        model,
                        case.sim_object,
                        s0,
                        seed=20_000 + i,
                        noise=case.noise,
                        urdf=case.urdf,
                        joint=case.joint,
                        closed_target=float(lo[0]),
                    )
                except ArtimodelError as exc:  # e.g. no object in the episode's frame: a failure
                    res.setdefault("execution_errors", []).append(f"{type(exc).__name__}: {exc}")
                    succ.append(False)
                    continue
                succ.append(ep.success)
            res["timings_s"]["execution"] = (time.perf_counter() - t0) / max(len(succ), 1)
            res["executions"] = succ
    except Exception as exc:  # noqa: BLE001 - an evaluation records failures instead of stopping
        res["error"] = f"{type(exc).__name__}: {exc}"
    return res


def _median(x: list[float]) -> float:
    return float(np.median(x)) if x else math.nan


def aggregate(results: list[dict[str, Any]], recognition: dict[str, Any]) -> dict[str, Any]:
    """Aggregate per-case results into the suite's figures of merit."""
    types, axes, pos, trace_axes, trace_pos, execs = [], [], [], [], [], []
    st: dict[str, tuple[list[float], list[float]]] = {
        "state_errors": ([], []),
        "state_errors_held": ([], []),
    }
    lim_deg, lim_mm = [], []
    force_ratio, force_moving = [], []
    count_ok, vision_count_ok = [], []
    for r in results:
        if "error" in r:
            types.append(False)
            continue
        count_ok.append(bool(r["joint_count_correct"]))
        vision_count_ok.append(bool(r["vision_joint_count_correct"]))
        for j in r["joints"]:
            types.append(bool(j.get("type_correct")))
            if "axis_deg" in j:
                axes.append(j["axis_deg"])
            if "position_mm" in j:
                pos.append(j["position_mm"])
            if "limit_error" in j:
                (lim_deg if j.get("limit_unit") == "deg" else lim_mm).append(j["limit_error"])
        if "trace_joint" in r:
            trace_axes.append(r["trace_joint"]["axis_deg"])
            if "position_mm" in r["trace_joint"]:
                trace_pos.append(r["trace_joint"]["position_mm"])
        units = ["rad" if j.get("true_type") == "revolute" else "m" for j in r["joints"]]
        for key, (st_deg, st_mm) in st.items():
            for row in r.get(key, []):
                for x, u in zip(row, units, strict=False):
                    (st_deg if u == "rad" else st_mm).append(x)
        for ph in r.get("force", {}).values():
            force_ratio.append(ph["ratio"])
            force_moving.append(ph["ratio_moving"])
        execs.extend(r.get("executions", []))
    return {
        "n_cases": len(results),
        "n_failed": sum("error" in r for r in results),
        "type_accuracy": float(np.mean(types)) if types else math.nan,
        "joint_count_accuracy": float(np.mean(count_ok)) if count_ok else math.nan,
        "vision_joint_count_accuracy": (
            float(np.mean(vision_count_ok)) if vision_count_ok else math.nan
        ),
        "axis_deg_median": _median(axes),
        "axis_deg_max": float(max(axes)) if axes else math.nan,
        "trace_axis_deg_median": _median(trace_axes),
        "trace_position_mm_median": _median(trace_pos),
        "position_mm_median": _median(pos),
        "limit_deg_median": _median(lim_deg),
        "limit_deg_max": float(max(lim_deg)) if lim_deg else math.nan,
        "limit_mm_median": _median(lim_mm),
        "limit_mm_max": float(max(lim_mm)) if lim_mm else math.nan,
        "state_deg_median": _median(st["state_errors"][0]),
        "state_mm_median": _median(st["state_errors"][1]),
        "state_held_deg_median": _median(st["state_errors_held"][0]),
        "state_held_mm_median": _median(st["state_errors_held"][1]),
        "force_rmse_ratio_median": _median(force_ratio),
        "force_rmse_ratio_max": float(max(force_ratio)) if force_ratio else math.nan,
        "force_rmse_moving_ratio_median": _median(force_moving),
        "force_rmse_moving_ratio_max": float(max(force_moving)) if force_moving else math.nan,
        "execution_success": float(np.mean(execs)) if execs else math.nan,
        "n_executions": len(execs),
        **recognition,
    }


def _recognition(results: list[dict[str, Any]], only: str | None = None) -> dict[str, Any]:
    """Top-1 recognition: every frame (skeleton and object cloud) against one model per object
    (the first seed's model with a skeleton of each object built in this run); ``only``
    restricts the queries to one object. Each frame is ranked once (``recognised_as``)."""
    from .recognition import recognize

    refs: dict[str, Any] = {}
    for r in results:
        if "model" in r and r["model"].skeleton is not None and r["object"] not in refs:
            refs[r["object"]] = r["model"]
    candidates = list(refs.items())
    hits = total = 0
    for r in results:
        if only is not None and r["object"] != only:
            continue
        if "recognised_as" not in r:
            r["recognised_as"] = [
                (recognize(sk, candidates, points=pts) or [(None, 0.0)])[0][0]
                for sk, pts in r.get("recognition_skeletons", [])
            ]
        total += len(r["recognised_as"])
        hits += sum(name == r["object"] for name in r["recognised_as"])
    return {
        "recognition_top1": hits / total if total else math.nan,
        "n_recognition": total,
        "n_stored_models": len(refs),
    }


def _stage_times(results: list[dict[str, Any]]) -> dict[str, float]:
    keys = sorted({k for r in results for k in r.get("timings_s", {})})
    return {
        k: _median([r["timings_s"][k] for r in results if k in r.get("timings_s", {})])
        for k in keys
    }


def format_table(per_object: dict[str, dict[str, Any]], overall: dict[str, Any]) -> str:
    """The evaluation table (one row per object, then all)."""
    cols = [
        ("type acc", "type_accuracy", "{:.0%}"),
        ("count acc", "joint_count_accuracy", "{:.0%}"),
        ("vision count acc", "vision_joint_count_accuracy", "{:.0%}"),
        ("axis deg", "axis_deg_median", "{:.3f}"),
        ("vision axis deg", "trace_axis_deg_median", "{:.2f}"),
        ("pos mm", "position_mm_median", "{:.2f}"),
        ("vision pos mm", "trace_position_mm_median", "{:.1f}"),
        ("limit deg", "limit_deg_median", "{:.2f}"),
        ("limit mm", "limit_mm_median", "{:.1f}"),
        ("state deg", "state_deg_median", "{:.2f}"),
        ("state mm", "state_mm_median", "{:.1f}"),
        ("held state deg", "state_held_deg_median", "{:.2f}"),
        ("held state mm", "state_held_mm_median", "{:.1f}"),
        ("force rmse/peak", "force_rmse_ratio_median", "{:.1%}"),
        ("force moving", "force_rmse_moving_ratio_median", "{:.1%}"),
        ("exec ok", "execution_success", "{:.0%}"),
        ("recog top1", "recognition_top1", "{:.0%}"),
    ]
    head = ["object", *[c[0] for c in cols]]
    rows = []
    for name, agg in [*per_object.items(), ("ALL", overall)]:
        row = [name]
        for _, key, fmt in cols:
            v = agg.get(key, math.nan)
            row.append(
                "-" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)
            )
        rows.append(row)
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=False)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(head), sep, *[line(r) for r in rows]])


def _one_thread_worker() -> None:
    """Initialiser of an evaluation worker process: one BLAS / OpenMP thread (the cases run side
    by side, one per core, and their stage times stay comparable with a serial run)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def run_suite(
    suite: str = "quick",
    workdir: str | os.PathLike[str] | None = None,
    data_root: str | os.PathLike[str] | None = None,
    progress: ProgressFn | None = None,
    jobs: int = 1,
    camera: str = "framed",
) -> dict[str, Any]:
    """Run an evaluation suite.

    Parameters
    ----------
    jobs : int
        Cases evaluated at once, each in its own process (cases are independent: each simulates
        its own recording and builds its own model; recognition is scored afterwards over all
        of them). The results do not depend on it.
    camera : {"framed", "near"}
        The camera placement of every case's recording and new frames
        (``artimodel.sim.place_camera``).

    Returns
    -------
    dict
        {"suite", "camera", "overall": {...}, "per_object": {name: {...}}, "stage_seconds":
        {...}, "cases": [per-case metrics], "table": str}
    """
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise InputError(
            f"Expected jobs (--jobs) to be a positive integer, the number of cases evaluated at "
            f"once, got {jobs!r}; pass e.g. --jobs 2 on a 2-core machine"
        )
    cases = suite_cases(suite, data_root, camera)
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="artimodel-eval-") as tmp:
        wd = Path(workdir) if workdir else Path(tmp)
        wd.mkdir(parents=True, exist_ok=True)

        def done(i: int, r: dict[str, Any]) -> None:
            failed = " FAILED" if "error" in r else ""
            report(progress, f"case {i + 1}/{len(cases)} {cases[i].label}{failed}", 1.0)

        if jobs == 1 or len(cases) <= 1:
            for i, case in enumerate(cases):
                results.append(evaluate_case(case, suite, wd))
                done(i, results[-1])
        else:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            ctx = multiprocessing.get_context("spawn")  # PyBullet and BLAS state are per process
            with ProcessPoolExecutor(
                max_workers=min(int(jobs), len(cases)),
                mp_context=ctx,
                initializer=_one_thread_worker,
            ) as pool:
                futures = [pool.submit(evaluate_case, c, suite, wd) for c in cases]
                for i, fut in enumerate(futures):
                    results.append(fut.result())
                    done(i, results[-1])
    recog = _recognition(results)
    per_object = {}
    for name in dict.fromkeys(r["object"] for r in results):
        sub = [r for r in results if r["object"] == name]
        per_object[name] = aggregate(sub, _recognition(results, only=name))
    overall = aggregate(results, recog)
    clean = []
    for r in results:
        c = {k: v for k, v in r.items() if k not in ("model", "recognition_skeletons")}
        clean.append(c)
    return {
        "suite": suite,
        "camera": camera,
        "overall": overall,
        "per_object": per_object,
        "stage_seconds": _stage_times(results),
        "cases": clean,
        "table": format_table(per_object, overall),
    }
