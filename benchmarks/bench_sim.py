"""Simulator speed: real-time factor of kinesthetic teaching and render time per depth frame.

Run: .venv/bin/python benchmarks/bench_sim.py [--repeats 3]

Prints one table; each figure is the median of the repeats, with its ratio to an anchor measured in
the same run (bare ``stepSimulation`` of the same world for the teaching rows, one
``getCameraImage`` for the camera rows).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _teach_once(name: str, seconds: float, seed: int) -> tuple[float, float]:
    from artimodel.sim import make_world
    from artimodel.sim.teaching import make_plan, teach

    world = make_world(name)
    try:
        lo, hi = world.state_limits()
        plan = make_plan(
            lo,
            hi,
            lo.copy(),
            np.random.default_rng(seed),
            [jp.demo_fraction for jp in world.spec.joints],
            world.spec.phased,
            seconds,
            0.05,
        )
        world.set_object_state(plan.waypoints[0])
        world.set_arm(world.ik_to_handle(plan.slide(0.0)))
        world.grasp(plan.slide(0.0))
        t0 = time.perf_counter()
        teach(world, plan, settle_s=0.0)
        wall = time.perf_counter() - t0
        # anchor: the same number of bare physics steps
        n = int(round(plan.duration / world.dt))
        t0 = time.perf_counter()
        for _ in range(n):
            world.pb.stepSimulation()
        bare = time.perf_counter() - t0
        return plan.duration / wall, plan.duration / bare
    finally:
        world.close()


def _render_once(name: str, seed: int) -> tuple[float, float]:
    from artimodel.sim import make_world
    from artimodel.sim.camera import apply_kinect_noise
    from artimodel.sim.recorder import label_mask, place_camera

    world = make_world(name)
    try:
        cam = place_camera(world)
        world.set_arm(world.ik_to_handle(0.0))
        t0 = time.perf_counter()
        depth, seg = cam.render(world.pb)
        t_render = time.perf_counter() - t0
        t0 = time.perf_counter()
        label_mask(world, seg)
        apply_kinect_noise(depth, cam.intrinsics, np.random.default_rng(seed))
        t_noise = time.perf_counter() - t0
        return t_render, t_noise
    finally:
        world.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--demo-s", type=float, default=6.0)
    args = ap.parse_args()
    rows = []
    for name in ("car_door", "drawer", "phone_arm"):
        runs = [_teach_once(name, args.demo_s, r) for r in range(args.repeats)]
        rtf = statistics.median(r[0] for r in runs)
        bare = statistics.median(r[1] for r in runs)
        rows.append(
            (
                f"teaching {name} ({args.demo_s:.0f} s demo, 1 kHz)",
                f"{rtf:6.2f} x real time",
                f"{rtf / bare:6.3f} of bare stepping ({bare:.1f} x)",
            )
        )
    for name in ("car_door", "drawer"):
        runs = [_render_once(name, r) for r in range(args.repeats)]
        tr = statistics.median(r[0] for r in runs)
        tn = statistics.median(r[1] for r in runs)
        rows.append(
            (
                f"render {name} 640x480 (tiny renderer)",
                f"{1000 * tr:6.1f} ms/frame",
                "1.000 (anchor)",
            )
        )
        rows.append(
            (
                "  + Kinect noise and label mask",
                f"{1000 * tn:6.1f} ms/frame",
                f"{tn / tr:6.3f} of render",
            )
        )
    from artimodel.sim import simulate_recording

    times = []
    for r in range(max(1, args.repeats // 2)):
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            simulate_recording("car_door", Path(d) / "rec", seed=r)
            times.append(time.perf_counter() - t0)
    rows.append(
        (
            "simulate_recording car_door (30 frames, 3 demos)",
            f"{statistics.median(times):6.1f} s",
            "",
        )
    )
    w = max(len(r[0]) for r in rows)
    print(f"{'benchmark':<{w}}  {'median':>20}  ratio")
    for a, b, c in rows:
        print(f"{a:<{w}}  {b:>20}  {c}")


if __name__ == "__main__":
    main()
