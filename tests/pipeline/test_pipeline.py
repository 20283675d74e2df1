"""pipeline.build_model / plan on a simulated car door, against the simulator's ground truth."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from artimodel.errors import HapticsError, VisionError
from artimodel.geometry import axis_angle_error, line_to_line_distance
from artimodel.types import ArticulatedModel, JointType


def test_model_joint_matches_ground_truth(car_door_recording, car_door_model):
    model, report = car_door_model
    gt = car_door_recording.ground_truth.joints[0]
    assert model.n_joints == 1
    j = model.joints[0]
    assert j.type is JointType.REVOLUTE
    assert math.degrees(axis_angle_error(j.axis, gt.axis)) <= 0.5
    assert line_to_line_distance(j.axis, j.origin, gt.axis, gt.origin) <= 0.005
    demo_states = np.concatenate([d.state[:, 0] for d in car_door_recording.ground_truth.demos])
    assert abs(j.upper - demo_states.max()) <= math.radians(2.0)
    assert abs(j.lower - demo_states.min()) <= math.radians(2.0)
    assert report.trace_analysis is not None and report.trace_analysis.count.n_joints == 1


def test_model_has_policy_reference_and_round_trips(car_door_model):
    model, _ = car_door_model
    assert model.force_policy is not None
    assert model.skeleton is not None and model.skeleton.plane_like
    assert model.reference_points is not None and len(model.reference_points) > 100
    assert np.any(model.reference_link == 0)
    back = ArticulatedModel.from_dict(json.loads(json.dumps(model.to_dict())))
    assert back == model


def test_frame_states_follow_ground_truth(car_door_recording, car_door_model):
    _, report = car_door_model
    truth = car_door_recording.ground_truth.frame_states[report.frame_indices, 0]
    assert np.max(np.abs(report.frame_states[:, 0] - truth)) <= math.radians(1.0)


@pytest.mark.parametrize("state_deg", [8.0, 40.0])
def test_plan_from_one_frame(car_door_model, state_deg):
    from artimodel.episode import observe_sim_frame
    from artimodel.pipeline import plan

    model, _ = car_door_model
    s = math.radians(state_deg)
    pts, robot, *_ = observe_sim_frame("car_door", [s], seed=11)
    result = plan(model, pts, robot=robot)
    assert abs(math.degrees(result.state[0] - s)) <= 1.0
    prof = result.profile
    assert prof.states[0] == pytest.approx(result.state[0], abs=1e-9)
    assert prof.phases[0] == "open" and prof.phases[-1] == "close"
    assert prof.states.max() == pytest.approx(model.joints[0].upper, abs=1e-6)
    assert prof.states[-1] == pytest.approx(model.joints[0].lower, abs=1e-6)


def test_plan_needs_a_policy(car_door_model):
    from artimodel.pipeline import plan

    model, _ = car_door_model
    bare = ArticulatedModel(name="bare", joints=model.joints)
    with pytest.raises(HapticsError, match="has no force policy"):
        plan(bare, np.zeros((10, 3)))


def test_build_model_needs_frames(car_door_recording, tmp_path):
    from artimodel.pipeline import build_model

    class OneFrame:
        n_frames = 1
        path = tmp_path

    with pytest.raises(VisionError, match="at least 2 depth frames"):
        build_model(OneFrame())


def test_frames_without_object_fall_back_to_the_demonstrations(car_door_recording, monkeypatch):
    """When vision finds no object in any frame, the joint and the force still come from the
    demonstrations; the model says what it could not measure."""
    import artimodel.pipeline as pipeline

    def no_object(*args, **kwargs):
        raise VisionError("No object found (test)")

    monkeypatch.setattr(pipeline, "observe", no_object)
    model, report = pipeline.build_model(car_door_recording)
    gt = car_door_recording.ground_truth.joints[0]
    assert model.skeleton is None and model.reference_points is None
    assert math.degrees(axis_angle_error(model.joints[0].axis, gt.axis)) <= 0.5
    assert model.force_policy is not None
    assert any("no skeleton in frames" in n for n in report.notes)
    assert any("demonstrations alone" in n for n in report.notes)


def _assert_one_vision_hinge(report, recording):
    """The vision-only joints are one revolute joint within 1 deg of the recording's hinge."""
    gt = recording.ground_truth.joints[0]
    assert report.vision_joint_count == 1 and len(report.trace_joints) == 1
    j = report.trace_joints[0]
    assert j.type is JointType.REVOLUTE
    assert math.degrees(axis_angle_error(j.axis, gt.axis)) <= 1.0


def test_joint_from_the_clouds_when_the_node_traces_show_none(car_door_recording, monkeypatch):
    """When the skeleton node traces give no joint (a drawer below a tall cabinet's body line),
    the vision-only joint is sought on the object clouds alone: here the car door's hinge."""
    import artimodel.kinematics as kin
    from artimodel.errors import KinematicsError

    def no_joint(*args, **kwargs):
        raise KinematicsError("no joint in the node traces (test)")

    monkeypatch.setattr(kin, "analyse_traces", no_joint)
    import artimodel.pipeline as pipeline

    _model, report = pipeline.build_model(car_door_recording)
    _assert_one_vision_hinge(report, car_door_recording)
    assert any("the object clouds show one" in n for n in report.notes)


@pytest.mark.parametrize("unconfirmed", ["type changed", "child still", "trials disagree"])
def test_one_joint_from_the_clouds_when_they_do_not_confirm_the_traces(
    car_door_recording, monkeypatch, unconfirmed
):
    """When the node traces put a chain and its refinement on the clouds re-decides a joint type
    (Microwave_7236 seed 2, whose two-node skeleton gave two joints 60 deg off), or the random
    subsamples refining a single trace joint disagree (the tap), the clouds do not confirm the
    traces: one moving part is sought on the clouds alone, and the vision-only count follows it.
    A refined chain's joint that does not move (the noise-free cabinet door: a child sweeping
    0.7 deg) is dropped.
    Here the traces' analysis is made to return the car door's joint plus a child 30 deg off,
    and the chain refinement to report the type change or the still child; or the single joint's
    refinement to report trials that disagree."""
    import dataclasses

    import artimodel.kinematics as kin
    from artimodel.kinematics.refine import RefineInfo

    real_analyse, real_refine = kin.analyse_traces, kin.refine_joints_from_clouds

    def chain(*args, **kwargs):
        res = real_analyse(*args, **kwargs)
        j = res.joints[0]
        tilt = np.array([[1.0, 0.0, 0.0], [0.0, 0.866, -0.5], [0.0, 0.5, 0.866]])
        child = dataclasses.replace(j, axis=tilt @ j.axis, name="child", parent=0)
        states = np.column_stack([res.frame_states[:, 0]] * 2)
        count = dataclasses.replace(res.count, n_joints=2)
        return dataclasses.replace(res, count=count, joints=[j, child], frame_states=states)

    def refine(joints, clouds, states, **kwargs):
        if unconfirmed == "trials disagree" and len(joints) == 1:  # the trace joint's trials
            trials = [RefineInfo(refined=True), RefineInfo(refined=True), RefineInfo()]
            return joints, states, RefineInfo(reason="trials disagree (test)", trials=trials)
        if len(joints) < 2:
            return real_refine(joints, clouds, states, **kwargs)
        if unconfirmed == "type changed":  # the coarse joints come back
            return joints, states, RefineInfo(reason="types changed (test)", type_changed=True)
        root, root_states, _ = real_refine(joints[:1], clouds, states[:, :1], **kwargs)
        still = dataclasses.replace(joints[1], lower=0.0, upper=math.radians(0.7))
        both = np.column_stack([root_states, states[:, 1]])
        return [*root, still], both, RefineInfo(refined=True)

    if unconfirmed != "trials disagree":
        monkeypatch.setattr(kin, "analyse_traces", chain)
    monkeypatch.setattr(kin, "refine_joints_from_clouds", refine)
    import artimodel.pipeline as pipeline

    _model, report = pipeline.build_model(car_door_recording)
    _assert_one_vision_hinge(report, car_door_recording)
    assert report.trace_analysis.frame_states.shape[1] == 1
    why = {
        "type changed": ("re-decided a type", "show one moving part"),
        "child still": ("['child'] that do not move", "dropped, vision-only joint count 1"),
        "trials disagree": ("do not confirm the node traces' joint (", "show one moving part"),
    }[unconfirmed]
    assert any(why[0] in n and why[1] in n for n in report.notes), report.notes


def test_a_trace_joint_the_clouds_refuse_is_dropped(car_door_recording, monkeypatch):
    """When the clouds confirm neither the node traces' single joint (its trials disagree) nor
    any moving part of their own, there is no vision-only joint (measured: the refused joints
    were 26 to 82 deg off), and the model's joint comes from the demonstrations."""
    import artimodel.kinematics as kin
    from artimodel.kinematics.refine import RefineInfo

    def refuse(joints, clouds, states, **kwargs):
        trials = [RefineInfo(), RefineInfo(), RefineInfo()]
        return joints, states, RefineInfo(reason="no motion (test)", trials=trials)

    monkeypatch.setattr(kin, "refine_joints_from_clouds", refuse)
    import artimodel.pipeline as pipeline

    model, report = pipeline.build_model(car_door_recording)
    gt = car_door_recording.ground_truth.joints[0]
    assert report.trace_joints == [] and report.vision_joint_count == 1
    assert any("the node traces' joint is dropped" in n for n in report.notes), report.notes
    assert any("demonstrations alone" in n for n in report.notes)
    assert math.degrees(axis_angle_error(model.joints[0].axis, gt.axis)) <= 0.5
