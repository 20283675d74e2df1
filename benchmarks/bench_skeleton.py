"""Speed of the vision pipeline (paper section 2.1) on one core.

    .venv/bin/python benchmarks/bench_skeleton.py [--repeats 7] [--quick] [--frames-only]
        [--self-filter SEEDS] [--accuracy SEEDS] [--agreement CACHE [--objects ..] [--seeds ..]]
        [--agreement CACHE --reference PICKLE]

Prints, for object clouds of 5k, 20k and 50k points (a synthetic L of 2 cm tubes and the 1.0 x
0.9 m door plate, Kinect noise), the median time of each stage of ``extract_skeleton``, then the
whole frame from depth PNG to topology (read PNG, back-projection, voxel grid, robot self-filter,
RANSAC planes, clustering, skeleton; the segmentation's stages from ``ObjectCloud.timings``), for
both segmentation methods of ``object_cloud_from_depth`` ('image', the default, and 'points'), on a
synthetic scene and, when PyBullet is installed, on a simulated car_door / phone_arm frame with
the arm in view. Times are medians of ``--repeats`` runs;
"cpu" is process time (what one core spends), "wall" the elapsed time. The whole-frame table
times the frame as one call per repeat and takes its stage columns from the same runs (they add
up to it), prints the minimum next to the median, and clears the self-filter's per-pose cache
before every repeat (a recording's next frame has a new arm pose: its forward kinematics and link
boxes, ~0.3 ms, belong to the frame).

Why one session measured ~50 ms per frame here and ~39 ms min in an A/B script: the same work
(the A/B timed the same calls), measured differently. On this 2-vCPU VM process time is not
robust to other load: with the other core busy the same frame costs 20-40 % more CPU time
(shared caches, memory bandwidth, hypervisor steal counted as guest time), and the anchor moves
with it (7.1 ms quiet, 10.5 ms in that session's run); a median of 7 under load sits well above
the minimum of 20-30 interleaved runs. Compare runs by the ratio to the anchor of the same run,
or by the minimum. Nothing one-time is inside the timed frame (one warm-up call; numba's cache
is loaded before; the robot model is built once per URDF, as in a recording; ~1 page fault per
frame, so allocation does not reach the kernel).

The anchor is numpy sorting 1e6 floats, measured in the same run, so runs on different machines
compare as ratios. If pc-skeletor is importable its time on the same 5k cloud is
printed with the ratio. ``--agreement CACHE`` compares the two segmentation methods on the
cached simulated recordings of ``benchmarks/eval_vision_sim.py --cache CACHE``; with
``--reference PICKLE`` it saves (first run) or compares against (later runs) every cached frame's
object pixels and skeleton, the check that a speed-up leaves the results alone (it also prints
the largest point difference over the frames whose object pixels are the same). A plate's
per-point field and normals (``VectorField.directions`` / ``.normals``, shown only) are computed
on first access, so the "field" column of a plate frame leaves them out.
"""

from __future__ import annotations

import os

# one core: set before numpy loads its BLAS (multi-threaded BLAS on 3x3 products is far slower
# under load, see the report of issue 3)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from artimodel.io import depth_from_units, depth_to_units, read_depth_png, write_depth_png  # noqa: E402
from artimodel.vision import extract_skeleton, object_cloud_from_depth  # noqa: E402
from artimodel.vision import robot_filter as _robot_filter  # noqa: E402
from artimodel.vision import synthetic as sy  # noqa: E402

AGREEMENT_OBJECTS = ("car_door", "cabinet_door", "dishwasher", "drawer", "tap", "phone_arm")


def _median_times(fn, repeats: int, with_min: bool = False):
    """Median CPU and wall time of ``repeats`` calls after one warm-up call, and the last
    result (and, with ``with_min``, the minimum CPU time: the time the work takes when nothing
    else on the machine gets in its way)."""
    fn()  # warm-up
    cpu, wall, out = [], [], None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    if with_min:
        return float(np.median(cpu)), float(np.median(wall)), out, float(np.min(cpu))
    return float(np.median(cpu)), float(np.median(wall)), out


def _anchor(repeats: int) -> float:
    x = np.random.default_rng(0).random(1_000_000)
    cpu, _, _ = _median_times(lambda: np.sort(x), repeats)
    return cpu


def _object_cloud(kind: str, n: int, seed: int = 0) -> np.ndarray:
    """n object points: render at a resolution that gives at least n, then draw n at random."""
    rng = np.random.default_rng(seed)
    if kind == "L":
        shape, cam = sy.l_shape(0.5, 0.4), sy.look_at([0.3, -1.3, 1.2], [0.0, 0.0, 0.55])
    else:
        shape, cam = sy.door_plate(), sy.look_at([0.4, -1.8, 1.3], [0.0, 0.0, 0.75])
    base = sy.kinect_intrinsics()
    for f in (1.0, 1.5, 2.0, 3.0, 4.0):
        intr = sy.Intrinsics(
            int(base.width * f),
            int(base.height * f),
            base.fx * f,
            base.fy * f,
            base.cx * f,
            base.cy * f,
        )
        pts, _ = sy.synthetic_cloud(shape, cam, intr, rng)
        if len(pts) >= n:
            return pts[rng.choice(len(pts), n, replace=False)]
    return pts


def _stage_table(kind: str, sizes, repeats: int, anchor: float) -> None:
    print(f"\nextract_skeleton on a synthetic {kind} (median of {repeats}), ms")
    stages = [
        "field.scale",
        "field.working_cloud",
        "field.neighbours_normals",
        "field.cutting_planes",
        "field.smoothing",
        "clusters_skeletal_points",
        "lines",
        "topology",
    ]
    short = ["scale", "work", "nbrs+nrm", "cut", "smooth", "clus+skel", "lines", "topo"]
    print(
        f"{'points':>7} {'n_work':>6} "
        + " ".join(f"{s:>9}" for s in short)
        + f" {'total cpu':>9} {'wall':>7} {'x anchor':>8}  result"
    )
    for n in sizes:
        pts = _object_cloud(kind, n)
        runs = []
        for _ in range(repeats):
            c0 = time.process_time()
            res = extract_skeleton(pts)
            runs.append((time.process_time() - c0, res.timings))
        cpu = float(np.median([r[0] for r in runs]))
        wall = float(np.median([r[1]["total"] for r in runs]))
        med = {s: float(np.median([r[1].get(s, 0.0) for r in runs])) for s in stages}
        sk = res.skeleton
        print(
            f"{len(pts):>7} {len(res.field.points):>6} "
            + " ".join(f"{1e3 * med[s]:>9.1f}" for s in stages)
            + f" {1e3 * cpu:>9.1f} {1e3 * wall:>7.1f} {cpu / anchor:>8.2f}  "
            f"{len(sk.lines)} lines {sk.n_roots} roots {sk.n_links} links"
        )
    return pts


SEG_STAGES = {
    # column: (ObjectCloud.timings key of the image path, of the points path)
    "samples": ("voxels", "voxels"),
    "robot": ("robot_filter", "robot_filter"),
    "planes": ("planes", "planes"),
    "clust": ("clusters", "clusters"),
    "full-res": ("full_resolution", None),
}

SKEL_STAGES = {
    # column: extract_skeleton timings keys summed
    "scale": ("field.scale",),
    "field": (
        "field.working_cloud",
        "field.neighbours_normals",
        "field.cutting_planes",
        "field.smoothing",
    ),
    "lines": ("clusters_skeletal_points", "lines", "topology"),
}


def _frame_rows(repeats: int, anchor: float) -> None:
    """The whole frame, depth PNG -> topology, timed as one call per repeat; the per-stage
    columns come from the same runs (``ObjectCloud.timings``, ``SkeletonResult.timings``), so
    that they add up to the frame (a stage timed in a loop of its own runs warmer and hides
    nothing but costs the same)."""
    print(
        f"\nwhole frame, depth PNG -> topology ({repeats} repeats after a warm-up), ms cpu; "
        "segmentation by method: 'image' (default: decided on a strided sample of the organised "
        "image) and 'points' (the voxel-grid path on every pixel); stage columns: medians over "
        "the same runs (read: PNG decode + metres; segmentation stages from ObjectCloud.timings; "
        "scale: object scale r; field: working cloud, neighbourhoods, cutting planes, smoothing; "
        "lines: clusters, skeletal points, lines, topology); frame: median and min of the whole; "
        "'x anc': the median / the anchor"
    )
    print(
        f"{'frame':<22} {'method':<6} {'n_obj':>6} {'read':>5} "
        + " ".join(f"{c:>8}" for c in SEG_STAGES)
        + f" {'segment':>8} "
        + " ".join(f"{c:>6}" for c in SKEL_STAGES)
        + f" {'skeleton':>8} {'frame':>6} {'min':>6} {'wall':>6} {'x anc':>6}  result"
    )
    frames = []
    with tempfile.TemporaryDirectory() as tmp:
        intr = sy.kinect_intrinsics()
        cam = sy.look_at([0.3, -1.4, 1.3], [0.0, 0.0, 0.5])
        bg = sy.floor_and_wall(floor_z=0.0, wall_y=1.0, half=2.0, spacing=0.004)
        _, depth = sy.synthetic_cloud(
            sy.l_shape(elbow=(0.0, 0.0, 0.6)), cam, intr, np.random.default_rng(1), background=bg
        )
        png = Path(tmp) / "synthetic.png"
        write_depth_png(png, depth_to_units(depth))
        frames.append(("synthetic L+floor+wall", png, intr, cam, None))
        try:
            from artimodel.sim import render_frame
            from artimodel.vision import RobotPose

            for name, states in (("car_door", [0.3]), ("phone_arm", [0.3, 0.3])):
                d, intr_s, T, _, q = render_frame(name, states, seed=1)
                p = Path(tmp) / f"{name}.png"
                write_depth_png(p, depth_to_units(d))
                robot = RobotPose.from_meta({"urdf": "kuka_iiwa/model.urdf"}, q)
                frames.append((f"sim {name} (arm)", p, intr_s, T, robot))
        except Exception as exc:  # noqa: BLE001 - the simulator is optional here
            print(f"  (simulated frames skipped: {type(exc).__name__}: {exc})")
        for label, p, intr_f, T, robot in frames:
            vp = np.asarray(T)[:3, 3]
            for method in ("image", "points"):
                runs = []

                def whole(p=p, intr_f=intr_f, T=T, robot=robot, method=method, vp=vp, runs=runs):
                    # every repeat is a new frame: its robot pose's forward kinematics and link
                    # boxes are computed again (the self-filter caches them per pose, and the
                    # repeats share one pose; a recording's next frame has another)
                    _robot_filter._POSES.clear()
                    c0 = time.process_time()
                    d = depth_from_units(read_depth_png(p), intr_f.depth_scale)
                    c1 = time.process_time()
                    c = object_cloud_from_depth(d, intr_f, T, robot=robot, method=method)
                    c2 = time.process_time()
                    res = extract_skeleton(c.points, base_normal=c.base_normal, view_point=vp)
                    c3 = time.process_time()
                    runs.append((c1 - c0, c2 - c1, c3 - c2, c.timings, res.timings))
                    return c, res

                c_all, w_all, (cloud, res), c_min = _median_times(whole, repeats, with_min=True)
                runs = runs[1:]  # the warm-up
                k = 0 if method == "image" else 1
                med = lambda v: float(np.median(v))  # noqa: E731
                st = {
                    col: med([r[3].get(keys[k], np.nan) for r in runs]) if keys[k] else np.nan
                    for col, keys in SEG_STAGES.items()
                }
                sk_st = {
                    col: med([sum(r[4].get(x, 0.0) for x in keys) for r in runs])
                    for col, keys in SKEL_STAGES.items()
                }
                sk = res.skeleton
                cells = " ".join(
                    f"{'-':>8}" if np.isnan(v) else f"{1e3 * v:>8.1f}" for v in st.values()
                )
                sk_cells = " ".join(f"{1e3 * v:>6.1f}" for v in sk_st.values())
                print(
                    f"{label:<22} {method:<6} {len(cloud.points):>6} "
                    f"{1e3 * med([r[0] for r in runs]):>5.1f} {cells} "
                    f"{1e3 * med([r[1] for r in runs]):>8.1f} {sk_cells} "
                    f"{1e3 * med([r[2] for r in runs]):>8.1f} {1e3 * c_all:>6.1f} "
                    f"{1e3 * c_min:>6.1f} {1e3 * w_all:>6.1f} {c_all / anchor:>6.2f}  "
                    f"{len(sk.lines)} lines {sk.n_roots} roots {sk.n_links} links"
                )


def _agreement(cache: str, objects: list[str], seeds: list[int]) -> None:
    """The image path against the points path on cached simulated recordings: Jaccard index of
    the kept object pixels, robot pixels, and whether the skeleton topology is the same."""
    from artimodel.errors import VisionError
    from artimodel.io.recording import load_recording
    from artimodel.pipeline import robot_pose_for_frame

    print(
        f"\nagreement of method='image' with method='points' on {cache} "
        "(Jaccard index of the object pixels; topology = lines/roots/links of extract_skeleton)"
    )
    print(
        f"{'recording':<22} {'frames':>6} {'J min':>6} {'J med':>6} {'>=0.98':>7} "
        f"{'robot J':>7} {'same topo':>9} {'errors':>6} {'ms image':>8} {'ms points':>9}"
    )
    allj, alltopo, alln = [], 0, 0
    for obj in objects:
        for seed in seeds:
            path = Path(cache) / f"{obj}_s{seed}_f20"
            if not path.exists():
                print(f"{path.name:<22} (not cached: run eval_vision_sim.py --cache {cache})")
                continue
            rec = load_recording(path)
            T = rec.meta.T_cam2world
            js, rj, same, errs, ti, tp = [], [], 0, 0, [], []
            for i in range(rec.n_frames):
                d = rec.depth(i)
                robot = robot_pose_for_frame(rec, i)
                out = {}
                for method, times in (("image", ti), ("points", tp)):
                    c0 = time.process_time()
                    try:
                        out[method] = object_cloud_from_depth(
                            d, rec.intrinsics, T, robot=robot, method=method
                        )
                    except VisionError:
                        out[method] = None
                    times.append(time.process_time() - c0)
                a, b = out["image"], out["points"]
                if a is None or b is None:
                    errs += (a is None) != (b is None)
                    continue
                inter = np.count_nonzero(a.input_mask & b.input_mask)
                js.append(inter / max(np.count_nonzero(a.input_mask | b.input_mask), 1))
                inter = np.count_nonzero(a.robot_mask & b.robot_mask)
                rj.append(inter / max(np.count_nonzero(a.robot_mask | b.robot_mask), 1))
                topo = []
                for c in (a, b):
                    try:
                        sk = extract_skeleton(
                            c.points, base_normal=c.base_normal, view_point=T[:3, 3]
                        ).skeleton
                        topo.append((len(sk.lines), sk.n_roots, sk.n_links))
                    except VisionError:
                        topo.append(None)
                same += topo[0] == topo[1]
            if not js:
                continue
            js_a = np.array(js)
            allj += js
            alltopo += same
            alln += len(js)
            print(
                f"{path.name:<22} {len(js):>6} {js_a.min():>6.3f} {np.median(js_a):>6.3f} "
                f"{int((js_a >= 0.98).sum()):>3}/{len(js):<3} {np.median(rj):>7.3f} "
                f"{same:>4}/{len(js):<4} {errs:>6} {1e3 * np.median(ti):>8.1f} "
                f"{1e3 * np.median(tp):>9.1f}"
            )
    if allj:
        j = np.array(allj)
        print(
            f"{'all':<22} {len(j):>6} {j.min():>6.3f} {np.median(j):>6.3f} "
            f"{int((j >= 0.98).sum()):>3}/{len(j):<3} {'':>7} {alltopo:>4}/{alln:<4}  "
            f"mean J {j.mean():.4f}"
        )


def _reference(cache: str, path: str) -> None:
    """Save (when ``path`` does not exist) or compare against (when it does) every cached frame's
    object pixels and skeleton (``object_cloud_from_depth`` defaults, then ``extract_skeleton``):
    the check that a speed-up leaves the results alone. Run it once with the old code, then with
    the new; the comparison also runs the new skeleton on the saved (old) object clouds."""
    import pickle

    from artimodel.errors import VisionError
    from artimodel.io.recording import load_recording
    from artimodel.pipeline import robot_pose_for_frame

    def skeleton_of(points, base_normal, view_point):
        try:
            sk = extract_skeleton(points, base_normal=base_normal, view_point=view_point).skeleton
        except VisionError:
            return None
        return (len(sk.lines), sk.n_roots, sk.n_links), sk.nodes.copy()

    out = {}
    for rec_path in sorted(Path(cache).iterdir()):
        if not (rec_path / "meta.json").exists():
            continue
        rec = load_recording(rec_path)
        T = rec.meta.T_cam2world
        for i in range(rec.n_frames):
            try:
                c = object_cloud_from_depth(
                    rec.depth(i), rec.intrinsics, T, robot=robot_pose_for_frame(rec, i)
                )
            except VisionError:
                out[(rec_path.name, i)] = None
                continue
            sk = skeleton_of(c.points, c.base_normal, T[:3, 3])
            out[(rec_path.name, i)] = (c.input_mask, c.points, c.base_normal, T[:3, 3], sk)
    ref = Path(path)
    if not ref.exists():
        with ref.open("wb") as f:
            pickle.dump(out, f)
        print(f"\nreference of {len(out)} frames saved to {ref}")
        return
    with ref.open("rb") as f:
        base = pickle.load(f)

    def node_err(a, b):
        if a is None or b is None or a[0] != b[0] or len(a[1]) == 0:
            return None
        d = np.linalg.norm(a[1][:, None] - b[1][None], axis=2)
        return float(max(d.min(axis=1).max(), d.min(axis=0).max()))

    n = same = same_alone = bits = bits_alone = 0
    js, errs, errs_alone, dpts = [], [], [], []
    for key, a in base.items():
        b = out.get(key)
        if a is None or b is None:
            bits += a is None and b is None
            continue
        n += 1
        js.append(np.count_nonzero(a[0] & b[0]) / max(np.count_nonzero(a[0] | b[0]), 1))
        if np.array_equal(a[0], b[0]) and len(a[1]):
            dpts.append(float(np.abs(a[1] - b[1]).max()))  # the same pixels: their points
        same += (a[4] and a[4][0]) == (b[4] and b[4][0])
        alone = skeleton_of(a[1], a[2], a[3])
        same_alone += (a[4] and a[4][0]) == (alone and alone[0])
        # bit for bit: the object pixels, their points and the skeleton's nodes
        node_bits = (a[4] is None) == (b[4] is None) and (
            a[4] is None or (a[4][0] == b[4][0] and np.array_equal(a[4][1], b[4][1]))
        )
        bits += bool(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and node_bits)
        bits_alone += bool(
            (a[4] is None) == (alone is None)
            and (a[4] is None or (a[4][0] == alone[0] and np.array_equal(a[4][1], alone[1])))
        )
        for e, acc in ((node_err(a[4], b[4]), errs), (node_err(a[4], alone), errs_alone)):
            if e is not None:
                acc.append(e)
    js = np.array(js)

    def mm(v):
        if not v:
            return "-"
        q = 1e3 * np.percentile(v, [50, 90, 100])
        return f"{q[2]:.3f} (median {q[0]:.3f}, 90 % {q[1]:.3f})"

    print(f"\nagreement with the reference {ref} ({n} frames of {cache})")
    print(
        f"  object pixels: Jaccard median {np.median(js):.4f}, min {js.min():.4f}, "
        f"{int((js == 1.0).sum())}/{n} identical; largest point difference on those "
        f"{max(dpts, default=0.0):.3g} m"
    )
    print(f"  whole frame:  same topology {same}/{n}; largest node shift {mm(errs)} mm")
    print(
        f"  skeleton on the reference clouds: same topology {same_alone}/{n}; largest node "
        f"shift {mm(errs_alone)} mm"
    )
    print(
        f"  bit for bit (object pixels, points and skeleton nodes): {bits}/{len(base)} frames "
        f"(the frames without an object included); skeleton alone {bits_alone}/{n}"
    )


def _accuracy(seeds: int) -> None:
    """Accuracy figures of issue 3 (median over seeded synthetic frames)."""
    from artimodel.geometry import rotation_about_axis
    from artimodel.vision import FieldParams, compute_vector_field

    cam = sy.look_at([0.3, -1.3, 1.2], [0.0, 0.0, 0.55])
    cam_door = sy.look_at([0.4, -1.8, 1.3], [0.0, 0.0, 0.75])
    tube = sy.tube(0.6, 0.02, center=(0.0, 0.0, 0.55), direction=(1.0, 0.3, 0.2))
    axis = (tube.axes[0][1] - tube.axes[0][0]) / np.linalg.norm(tube.axes[0][1] - tube.axes[0][0])

    def err(field, a):
        return float(np.median(np.degrees(np.arccos(np.clip(np.abs(field @ a), 0, 1)))))

    print(f"\naccuracy (median over {seeds} noise seeds; Kinect noise; degrees / mm)")
    variants = [
        ("cutting plane, tangent candidates (default)", FieldParams()),
        ("cutting plane, T_c=90 normals on the sphere", FieldParams(candidates="sphere")),
        ("cutting plane, vector (eq. 2) smoothing", FieldParams(smoothing="vector")),
        ("ROSA (least-represented normal direction)", FieldParams(method="rosa")),
        ("trap: ball of 0.6 r (~30 nearest points)", FieldParams(ball_factor=0.6)),
    ]
    clouds = [sy.synthetic_cloud(tube, cam, rng=np.random.default_rng(s))[0] for s in range(seeds)]
    doors = [
        sy.synthetic_cloud(sy.door_plate(), cam_door, rng=np.random.default_rng(s))[0]
        for s in range(seeds)
    ]
    print(
        f"{'field on a 2 cm tube / 1.0 x 0.9 m door':<46} {'tube raw':>8} {'tube sm':>8} "
        f"{'door sm':>8}"
    )
    for label, fp in variants:
        raw, sm, door = [], [], []
        for pts, dpts in zip(clouds, doors, strict=True):
            vf = compute_vector_field(pts, fp)
            raw.append(err(vf.directions, axis))
            sm.append(err(vf.smoothed, axis))
            door.append(err(compute_vector_field(dpts, fp).smoothed, np.array([1.0, 0.0, 0.0])))
        print(f"{label:<46} {np.median(raw):>8.1f} {np.median(sm):>8.1f} {np.median(door):>8.1f}")
    print(
        f"{'topology (synthetic)':<28} {'ok/frames':>9} {'link err':>9} {'root err':>9} "
        f"{'rigid':>7}"
    )
    for name, shape, want in (
        ("L of two tubes", sy.l_shape(), (2, 2, 1)),
        ("T of two tubes", sy.t_shape(), (2, 3, 1)),
        ("door plate + window", sy.door_plate(), (1, 2, 0)),
    ):
        c = cam_door if "door" in name else cam
        ok, le, re, rig = 0, [], [], []
        R = rotation_about_axis([0.3, -0.5, 0.8], 0.7)
        t = np.array([0.4, -0.2, 0.3])
        for s in range(seeds):
            pts = sy.synthetic_cloud(shape, c, rng=np.random.default_rng(10 + s))[0]
            sk = extract_skeleton(pts, view_point=c[:3, 3]).skeleton
            got = (len(sk.lines), sk.n_roots, sk.n_links)
            ok += got == want
            for p, k in zip(sk.nodes, sk.node_kinds, strict=True):
                gt = shape.links if k == "link" else shape.roots
                if len(gt):
                    (le if k == "link" else re).append(np.min(np.linalg.norm(gt - p, axis=1)))
            moved = extract_skeleton(pts @ R.T + t).skeleton
            base = extract_skeleton(pts).skeleton
            if len(moved.nodes) == len(base.nodes):
                exp = base.nodes @ R.T + t
                rig.append(max(np.min(np.linalg.norm(moved.nodes - e, axis=1)) for e in exp))
        f = lambda v: f"{1e3 * np.median(v):.1f}" if len(v) else "-"  # noqa: E731
        print(f"{name:<28} {ok:>4}/{seeds:<4} {f(le):>9} {f(re):>9} {f(rig):>7}")
    print(
        "  (root errors of the door are to the plate's mid-plane ends: the nodes lie on the "
        "visible face, 2 cm in front; window doors centre lower, see the tests)"
    )


def _self_filter(seeds: int) -> None:
    """Self-filter against the simulator's mask: robot points removed, object points lost (the
    points path with and without the camera as view point, and the image path)."""
    try:
        from artimodel.geometry import points_from_depth
        from artimodel.sim import BUILTIN_OBJECTS, make_world, render_frame
        from artimodel.vision import RobotPose, object_cloud_from_points
    except Exception as exc:  # noqa: BLE001 - the simulator is optional here
        print(f"\nself-filter: simulator not available ({type(exc).__name__}: {exc})")
        return
    print(
        f"\nself-filter on simulated frames (arm grasping the handle; seeds 0..{seeds - 1}); "
        "state = fraction of the joint range (0 = grasp onset)"
    )
    print(
        f"{'object':<14} {'state':>5} {'seed':>4} {'robot removed %':>16} {'object lost %':>14} "
        f"{'lost, no view_point %':>22} {'image: removed %':>16} {'lost %':>7}"
    )
    for name in BUILTIN_OBJECTS:
        world = make_world(name, None, None)
        lo, hi = world.state_limits()
        world.close()
        for frac in (0.0, 0.3):
            for seed in range(seeds):
                depth, intr, T, mask, q = render_frame(name, list(lo + frac * (hi - lo)), seed=seed)
                pts, pix = points_from_depth(depth, intr, T)
                lab = mask[pix[:, 0], pix[:, 1]]
                robot = RobotPose.from_meta({"urdf": "kuka_iiwa/model.urdf"}, q)
                c = object_cloud_from_points(pts, robot=robot, view_point=T[:3, 3])
                iso = object_cloud_from_points(pts, robot=robot)
                img = object_cloud_from_depth(depth, intr, T, robot=robot, method="image")
                rob, obj = lab == 1, lab >= 10
                print(
                    f"{name:<14} {frac:>5.1f} {seed:>4} {100 * c.robot_mask[rob].mean():>16.2f} "
                    f"{100 * c.robot_mask[obj].mean():>14.2f} "
                    f"{100 * iso.robot_mask[obj].mean():>22.2f} "
                    f"{100 * img.robot_mask[rob].mean():>16.2f} "
                    f"{100 * img.robot_mask[obj].mean():>7.2f}"
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="5k points only, 3 repeats")
    ap.add_argument(
        "--self-filter",
        type=int,
        default=0,
        metavar="SEEDS",
        help="only the self-filter table on simulated frames over SEEDS noise seeds",
    )
    ap.add_argument(
        "--frames-only",
        action="store_true",
        help="only the whole-frame table (depth PNG -> topology)",
    )
    ap.add_argument(
        "--agreement",
        metavar="CACHE",
        default="",
        help="only the agreement of the image and points segmentation on the cached recordings "
        "of benchmarks/eval_vision_sim.py in CACHE (e.g. /tmp/eval_vision_sim)",
    )
    ap.add_argument(
        "--reference",
        metavar="PICKLE",
        default="",
        help="with --agreement CACHE: save every cached frame's object pixels and skeleton to "
        "PICKLE, or compare with it when it exists (old code vs new)",
    )
    ap.add_argument("--objects", nargs="+", default=list(AGREEMENT_OBJECTS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument(
        "--accuracy",
        type=int,
        default=0,
        metavar="SEEDS",
        help="also print the accuracy figures over SEEDS noise seeds",
    )
    args = ap.parse_args()
    repeats = 3 if args.quick else args.repeats
    anchor = _anchor(repeats)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    try:
        from artimodel.vision.organised import get_kernels
    except ImportError:  # (an older checkout, for a reference)
        get_kernels = lambda: None  # noqa: E731
    kern = get_kernels()
    if kern is not None:
        import numba

        t_nb = time.process_time()
        kern.components(2, np.zeros(0, np.int64), np.zeros(0, np.int64))  # loads (or compiles) one
        nb_info = f"numba {numba.__version__} kernels ({time.process_time() - t_nb:.2f} s to load)"
    else:
        nb_info = "numpy only (numba missing or ARTIMODEL_NO_NUMBA=1)"
    try:
        import deflate  # noqa: F401

        png_info = "PNG inflate: libdeflate (the deflate package)"
    except ImportError:
        try:
            from artimodel.io.depth_png import _libdeflate
        except ImportError:  # (an older checkout)
            _libdeflate = lambda: None  # noqa: E731
        png_info = (
            "PNG inflate: libdeflate (the system library, through ctypes)"
            if _libdeflate() is not None
            else "PNG inflate: zlib (pip install deflate: ~1.5 ms less per 640 x 480 frame)"
        )
    print(
        f"anchor: numpy sort of 1e6 floats = {1e3 * anchor:.1f} ms cpu; load average {load:.1f} "
        f"on {os.cpu_count()} cores; BLAS threads {os.environ.get('OPENBLAS_NUM_THREADS')}; "
        f"{nb_info}; {png_info}"
    )
    sizes = [5000] if args.quick else [5000, 20000, 50000]
    if args.agreement and args.reference:
        _reference(args.agreement, args.reference)
        return
    if args.agreement:
        _agreement(args.agreement, args.objects, args.seeds)
        return
    if args.self_filter:
        _self_filter(args.self_filter)
        return
    if args.frames_only:
        _frame_rows(repeats, anchor)
        return
    pts5k = _stage_table("L", sizes, repeats, anchor)
    _stage_table("door", sizes, repeats, anchor)
    _frame_rows(repeats, anchor)
    try:
        import pc_skeletor  # noqa: F401
    except ImportError:
        print(
            "\npc-skeletor: not importable (pip install pc-skeletor to compare); issue 3 "
            "measured 5.5 s for 5k points"
        )
    else:  # pragma: no cover - optional comparison
        from pc_skeletor import LBC

        pts = _object_cloud("L", 5000)
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        t0 = time.process_time()
        LBC(point_cloud=pcd).extract_skeleton()
        t_pc = time.process_time() - t0
        c5, _, _ = _median_times(lambda: extract_skeleton(pts), repeats)
        print(f"\npc-skeletor LBC on the same 5k cloud: {t_pc:.2f} s cpu, ratio {t_pc / c5:.0f}x")
    del pts5k
    if args.accuracy:
        _accuracy(args.accuracy)


if __name__ == "__main__":
    main()
