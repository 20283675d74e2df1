"""Haptics on the simulator: learn from a simulated car_door recording and execute the policy
through the arm (artimodel.sim). The full 20-trial check is benchmarks/eval_haptics.py."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip(
    "pybullet", reason="the simulator needs pybullet (pip install 'artimodel[sim]')"
)
sim = pytest.importorskip("artimodel.sim", reason="artimodel.sim is not available")
execution = pytest.importorskip(
    "artimodel.sim.execution", reason="artimodel.sim has no execution API yet"
)

from artimodel.haptics.control import PolicyController  # noqa: E402
from artimodel.haptics.phases import PHASES, label_phases  # noqa: E402
from artimodel.haptics.policy import fit_force_policy  # noqa: E402
from artimodel.io import load_recording  # noqa: E402


@pytest.fixture(scope="module")
def car_door(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "car_door"
    rec = load_recording(sim.simulate_recording("car_door", out, frames=1, demos=3, seed=0))
    joint = rec.ground_truth.joints[0]
    return rec, joint, fit_force_policy(joint, rec.demos)


def test_policy_matches_the_mean_required_force_within_5_percent(car_door):
    """Per phase, on a uniform state grid: the GMR mean against the mean over demonstrations of the
    ground-truth required force (the average expert behaviour the paper extracts). Against each
    demonstration's own required force the spread between demonstrations (speed, the turn) adds
    what no f(s) can follow: see benchmarks/eval_haptics.py."""
    rec, joint, policy = car_door
    from artimodel.haptics.alignment import resample_on_state_grid

    for phase in PHASES:
        segs, peak = [], 0.0
        for tr in rec.ground_truth.demos:
            s = tr.state[:, 0]
            m = label_phases(s, direction=policy.open_sign) == (1 if phase == "open" else -1)
            segs.append((s[m], tr.required_force[m]))
            peak = max(peak, float(np.linalg.norm(tr.required_force[m], axis=1).max()))
        grid = np.linspace(max(x.min() for x, _ in segs), min(x.max() for x, _ in segs), 200)
        curves = [resample_on_state_grid(x, f, grid)[1] for x, f in segs]
        mean_curve = np.mean([c for c in curves if len(c) == len(grid)], axis=0)
        err = policy.predict_batch(grid, phase)[0] - mean_curve
        rmse = float(np.sqrt((err**2).sum(axis=1).mean()))
        assert rmse <= 0.05 * peak, (phase, rmse, peak)


@pytest.mark.parametrize("start_deg", [8.0, 25.0])
def test_execution_opens_fully_then_closes(car_door, start_deg):
    rec, joint, policy = car_door
    ctrl = PolicyController(policy, joint)
    tr = execution.execute("car_door", np.deg2rad(start_deg), ctrl, 20.0, stop=ctrl.stop)
    s = np.rad2deg(tr.states[:, 0])
    top = int(np.argmax(s))
    assert np.rad2deg(tr.upper[0]) - s[top] <= 2.0
    assert s[top:].min() - np.rad2deg(tr.lower[0]) <= 2.0
    assert ctrl.done and ctrl.switch_time is not None
