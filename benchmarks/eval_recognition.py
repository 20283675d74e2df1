"""Recognition on the standard suite's objects and frames, from a cache (fast to iterate on).

Build phase (minutes; once): for every case of ``artimodel.evaluation.suite_cases("standard")``
(built-in objects x seeds x noise levels, the PartNet-Mobility objects of ../shared/data), simulate
the recording exactly as ``evaluation.evaluate_case`` does, build its model, and observe
``--frames`` new frames at random joint states drawn as the suite draws them (same generator,
same render seeds: the first 5 frames of a case are the suite's 5 frames). Each case is pickled to
``--cache/case_<label>.pkl``: the model, the true states, and per frame the object points
(``FrameObservation.points``), the skeleton and the camera position.

Eval phase (minutes with the clouds, seconds without): one stored model per object (the first
model with a skeleton in the suite's case order, as ``evaluation._recognition`` takes it) and
every cached frame of every case as a query; prints top-1 per object, the confusion pairs, and
the time per query.

Usage::

    nice -n 10 .venv/bin/python benchmarks/eval_recognition.py --build --cache /tmp/recog_cache
    .venv/bin/python benchmarks/eval_recognition.py --cache /tmp/recog_cache [--no-points]
        [--suite-frames 5] [--ref-seed 0] [--moved]

``--no-points`` scores the skeleton descriptor alone (what ``evaluation._recognition`` measured
before); ``--suite-frames 5`` keeps the suite's frames only; ``--ref-seed 1`` stores the seed-1
models instead; ``--moved`` moves every query rigidly (a random rotation about z and a shift)
before recognising it: the answers must not change.
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np


def _case_file(cache: Path, case) -> Path:
    return cache / f"case_{case.label.replace('/', '_')}.pkl"


def build_case(case, cache: Path, n_frames: int, workdir: Path) -> None:
    """Simulate, model and observe one case as ``evaluation.evaluate_case`` does; pickle it."""
    from artimodel.errors import ArtimodelError
    from artimodel.evaluation import query_state_bounds, render_query_frame, simulate_case
    from artimodel.io import load_recording
    from artimodel.pipeline import BuildParams, build_model, observe

    out: dict = {"case": case, "frames": []}
    t0 = time.perf_counter()
    rec = load_recording(simulate_case(case, "standard", workdir))
    try:
        model, _rep = build_model(rec, name=case.object, params=BuildParams(random_state=case.seed))
        out["model"] = model
    except ArtimodelError as exc:
        out["model_error"] = f"{type(exc).__name__}: {exc}"
    rng = np.random.default_rng(1000 + case.seed)  # the suite's generator: same states
    lo, hi = query_state_bounds(rec.ground_truth)
    for i in range(n_frames):
        s = lo + rng.uniform(0.05, 0.95, size=len(lo)) * (hi - lo)
        pts, robot, T = render_query_frame(case, s, i)
        frame = {"index": i, "state": s, "view_point": T[:3, 3].copy()}
        try:
            ob = observe(pts, robot, view_point=T[:3, 3])
            frame["points"] = np.asarray(ob.points, dtype=np.float64)
            frame["skeleton"] = ob.skeleton
            frame["error"] = ob.error
        except ArtimodelError as exc:
            frame["points"], frame["skeleton"] = np.zeros((0, 3)), None
            frame["error"] = f"{type(exc).__name__}: {exc}"
        out["frames"].append(frame)
    out["seconds"] = time.perf_counter() - t0
    tmp = _case_file(cache, case).with_suffix(".tmp")
    with open(tmp, "wb") as fh:
        pickle.dump(out, fh)
    tmp.replace(_case_file(cache, case))


def build(cache: Path, n_frames: int) -> None:
    from artimodel.evaluation import suite_cases

    cache.mkdir(parents=True, exist_ok=True)
    cases = suite_cases("standard")
    # the stored models first (seed 0, kinect: the first case of every object), then the rest
    first = [
        next(c for c in cases if c.object == o) for o in dict.fromkeys(c.object for c in cases)
    ]
    # a PartNet-Mobility object's seed-0 model may lack a skeleton: then seed 1's is stored
    second = [c for c in cases if c.urdf and c.seed == 1]
    order = first + second + [c for c in cases if c not in first and c not in second]
    with tempfile.TemporaryDirectory(prefix="recog-cache-") as tmp:
        for k, case in enumerate(order):
            if _case_file(cache, case).exists():
                continue
            t0 = time.perf_counter()
            try:
                build_case(case, cache, n_frames, Path(tmp))
                status = "ok"
            except Exception as exc:  # noqa: BLE001 - record and go on
                status = f"FAILED {type(exc).__name__}: {exc}"
            print(
                f"[{k + 1}/{len(order)}] {case.label}: {status} ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )


def load(cache: Path) -> list[dict]:
    from artimodel.evaluation import suite_cases

    out = []
    for case in suite_cases("standard"):
        f = _case_file(cache, case)
        if f.exists():
            with open(f, "rb") as fh:
                out.append(pickle.load(fh))
    return out


def stored_models(cases: list[dict], ref_seed: int = 0) -> dict:
    """One model per object, as ``evaluation._recognition`` picks them: the first model with a
    skeleton in the suite's case order (seed ``ref_seed``'s when it has one)."""
    refs: dict = {}
    ok = [c for c in cases if "model" in c and c["model"].skeleton is not None]
    for c in sorted(ok, key=lambda c: c["case"].seed != ref_seed):  # stable: suite order kept
        refs.setdefault(c["case"].object, c["model"])
    order = list(dict.fromkeys(c["case"].object for c in cases))
    return {o: refs[o] for o in order if o in refs}


def _moved(points, skeleton, rng):
    """The same frame with the whole world rotated about z and shifted."""
    from artimodel.geometry import rotation_about_axis

    R = rotation_about_axis([0, 0, 1], rng.uniform(0, 2 * math.pi))
    t = rng.uniform([-2, -2, -0.5], [2, 2, 0.5])
    return points @ R.T + t, skeleton.moved(R, t)


def evaluate(
    cache: Path,
    use_points: bool = True,
    suite_frames: int | None = None,
    ref_seed: int = 0,
    moved: bool = False,
    verbose: bool = False,
) -> dict:
    from artimodel.recognition import recognize

    cases = load(cache)
    if not cases:
        sys.exit(f"no cached cases in {cache}; run with --build first")
    refs = stored_models(cases, ref_seed)
    ref_list = list(refs.items())
    per = defaultdict(lambda: [0, 0])
    confusion: Counter = Counter()
    secs, true_scores, margins = [], [], []
    rng = np.random.default_rng(7)
    for c in cases:
        case = c["case"]
        for fr in c["frames"][: suite_frames or None]:
            sk = fr.get("skeleton")
            if sk is None:
                continue
            pts = fr["points"]
            if moved:
                pts, sk = _moved(pts, sk, rng)
            t0 = time.perf_counter()
            ranking = recognize(sk, ref_list, points=pts if use_points else None)
            secs.append(time.perf_counter() - t0)
            top = ranking[0][0]
            per[case.object][0] += top == case.object
            per[case.object][1] += 1
            sc = dict(ranking)
            true_scores.append(sc.get(case.object, math.nan))
            if top != case.object:
                confusion[(case.object, top)] += 1
                if verbose:
                    print(f"  {case.label} #{fr['index']}: {ranking[:3]}")
            else:
                margins.append(ranking[0][1] - (ranking[1][1] if len(ranking) > 1 else 0.0))
    hits = sum(h for h, _ in per.values())
    total = sum(n for _, n in per.values())
    print(
        f"{len(ref_list)} stored models (first with a skeleton, seed {ref_seed} preferred); "
        f"{total} queries "
        f"({'points + skeleton' if use_points else 'skeleton only'}"
        f"{', moved rigidly' if moved else ''})"
    )
    print(f"{'object':28s} {'top-1':>7s} {'n':>4s}")
    for name, (h, n) in per.items():
        print(f"{name:28s} {100 * h / n:6.1f}% {n:4d}")
    print(f"{'ALL':28s} {100 * hits / total:6.1f}% {total:4d}")
    if confusion:
        print("confusions (true -> chosen: count):")
        for (a, b), k in confusion.most_common():
            print(f"  {a} -> {b}: {k}")
    ts = np.array(true_scores)
    print(
        f"true model's score: median {np.nanmedian(ts):.3f}, 1st percentile "
        f"{np.nanpercentile(ts, 1):.3g}, min {np.nanmin(ts):.3g}"
    )
    print(
        f"time per query ({len(ref_list)} models): median {1000 * np.median(secs):.0f} ms, "
        f"max {1000 * np.max(secs):.0f} ms"
    )
    return {"top1": hits / total, "per_object": {k: v[0] / v[1] for k, v in per.items()}}


def dump_pairs(cache: Path, out: Path, ref_seed: int = 0) -> None:
    """Every (query, stored model) pair's descriptor terms and geometric fit, pickled to ``out``
    (to tune how the terms combine without re-fitting). Per-case parts are kept in
    ``out.parts/`` and reused when present (delete them after changing the fit)."""
    from artimodel.recognition import geometric_fit, match_terms, model_descriptor

    cases = load(cache)
    refs = stored_models(cases, ref_seed)
    descs = {n: model_descriptor(m) for n, m in refs.items()}
    parts = out.with_suffix(".parts")
    parts.mkdir(parents=True, exist_ok=True)
    rows = []
    for c in cases:
        case = c["case"]
        part = parts / f"{case.label.replace('/', '_')}_{len(refs)}models.pkl"
        if part.exists():
            with open(part, "rb") as fh:
                rows += pickle.load(fh)
            continue
        mine = []
        for fr in c["frames"]:
            if fr.get("skeleton") is None or len(fr["points"]) < 10:
                continue
            for n, m in refs.items():
                t0 = time.perf_counter()
                fit = geometric_fit(m, fr["points"])
                mine.append(
                    {
                        "case": case.label,
                        "object": case.object,
                        "frame": fr["index"],
                        "model": n,
                        "terms": match_terms(fr["skeleton"], descs[n]),
                        "fit": fit,
                        "seconds": time.perf_counter() - t0,
                    }
                )
        with open(part, "wb") as fh:
            pickle.dump(mine, fh)
        rows += mine
        print(f"{case.label}: {len(mine)} pairs", flush=True)
    with open(out, "wb") as fh:
        pickle.dump(rows, fh)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cache", type=Path, default=Path("/tmp/recog_cache"))
    p.add_argument("--build", action="store_true", help="simulate and cache the cases first")
    p.add_argument("--frames", type=int, default=8, help="frames per case (build phase)")
    p.add_argument("--no-points", action="store_true", help="skeleton descriptor only")
    p.add_argument("--suite-frames", type=int, default=None, help="first N frames per case")
    p.add_argument("--ref-seed", type=int, default=0)
    p.add_argument("--moved", action="store_true", help="move every query rigidly")
    p.add_argument("--dump", type=Path, default=None, help="pickle every pair's terms and fit")
    p.add_argument("-v", "--verbose", action="store_true", help="print every wrong ranking")
    a = p.parse_args()
    if a.build:
        build(a.cache, a.frames)
    if a.dump is not None:
        dump_pairs(a.cache, a.dump, a.ref_seed)
        return
    evaluate(a.cache, not a.no_points, a.suite_frames, a.ref_seed, a.moved, a.verbose)


if __name__ == "__main__":
    main()
