"""How the pipeline takes the clouds' word on the node traces' joints (``_refine_trace_joints``),
with ``refine_joints_from_clouds`` replaced by a stand-in that says what the clouds show."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from artimodel import pipeline
from artimodel.kinematics.refine import RefineInfo
from artimodel.types import Joint, JointType

N_FRAMES = 6


def _joint(axis, kind=JointType.REVOLUTE, parent=-1) -> Joint:
    return Joint(kind, np.asarray(axis, float), np.zeros(3), 0.0, 1.0, parent=parent)


def _report(n_trace: int) -> pipeline.BuildReport:
    rep = pipeline.BuildReport()
    rep.trace_joints = [_joint([1.0, 0.0, 0.0], JointType.PRISMATIC, k - 1) for k in range(n_trace)]
    rep.trace_analysis = SimpleNamespace(
        joints=list(rep.trace_joints), frame_states=np.zeros((N_FRAMES, n_trace))
    )
    rep.observations = [
        SimpleNamespace(points=np.random.default_rng(k).normal(size=(50, 3)))
        for k in range(N_FRAMES)
    ]
    rep.vision_joint_count = n_trace
    return rep


def _stand_in(calls, fallback: Joint, alone: list[Joint]):
    """The chain refinement finds no chain and refines one joint once (``fallback``); the search
    on the clouds alone returns ``alone`` (empty: its trials disagree)."""

    def refine(joints, clouds, frame_states=None, **kw):
        calls.append((len(joints), kw["n_trials"]))
        states = np.zeros((len(clouds), 1))
        if joints:
            info = RefineInfo(refined=True, chain_failed="chain root not refined: 1 point moves")
            return [fallback], states, info
        if not alone:
            return [], np.zeros((len(clouds), 0)), RefineInfo(reason="the trials disagree")
        return alone, states, RefineInfo(refined=True, axis_spread_deg=0.4)

    return refine


def test_a_chain_the_clouds_do_not_show_is_sought_as_one_joint_on_agreeing_trials(monkeypatch):
    """The chain's fallback joint (refined once, unchecked) is not taken: the joint is sought
    on CLOUD_TRIALS subsamples that must agree, as a single trace joint's is."""
    calls: list = []
    fallback, agreed = _joint([1.0, 0.0, 0.0]), _joint([0.0, 0.0, 1.0])
    monkeypatch.setattr(
        "artimodel.kinematics.refine_joints_from_clouds", _stand_in(calls, fallback, [agreed])
    )
    rep = _report(2)
    pipeline._refine_trace_joints(rep, np.arange(N_FRAMES), np.zeros(3), pipeline.BuildParams())
    assert calls == [(2, 1), (0, pipeline.CLOUD_TRIALS)]
    assert len(rep.trace_joints) == 1 and rep.trace_joints[0] is agreed
    assert rep.vision_joint_count == 1
    assert any("show no chain" in n for n in rep.notes)


def test_a_chain_the_clouds_do_not_show_gives_no_joint_when_the_trials_disagree(monkeypatch):
    calls: list = []
    monkeypatch.setattr(
        "artimodel.kinematics.refine_joints_from_clouds",
        _stand_in(calls, _joint([1.0, 0.0, 0.0]), []),
    )
    rep = _report(2)
    pipeline._refine_trace_joints(rep, np.arange(N_FRAMES), np.zeros(3), pipeline.BuildParams())
    assert rep.trace_joints == [] and rep.trace_analysis.joints == []
    assert rep.vision_joint_count == 1  # one moving part, its joint not confirmed
    assert any("no vision-only joint" in n for n in rep.notes)


def test_a_single_trace_joint_is_refined_on_trials(monkeypatch):
    calls: list = []
    agreed = _joint([0.0, 0.0, 1.0])

    def refine(joints, clouds, frame_states=None, **kw):
        calls.append((len(joints), kw["n_trials"]))
        return [agreed], np.zeros((len(clouds), 1)), RefineInfo(refined=True, axis_spread_deg=0.2)

    monkeypatch.setattr("artimodel.kinematics.refine_joints_from_clouds", refine)
    rep = _report(1)
    pipeline._refine_trace_joints(rep, np.arange(N_FRAMES), np.zeros(3), pipeline.BuildParams())
    assert calls == [(1, pipeline.CLOUD_TRIALS)]
    assert len(rep.trace_joints) == 1 and rep.trace_joints[0] is agreed
