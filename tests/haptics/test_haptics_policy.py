"""Force policy (haptics/policy.py): accuracy on known dynamics, profiles, round trip, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from artimodel.errors import HapticsError, ModelFormatError
from artimodel.haptics.phases import PHASES, label_phases
from artimodel.haptics.policy import (
    PROFILE_COLUMNS,
    ForcePolicy,
    fit_force_policy,
    fit_force_policy_from_states,
)
from artimodel.haptics.synthetic import door_mechanism, drawer_mechanism, synthetic_demonstrations
from artimodel.io.recording import Demonstration
from artimodel.types import ArticulatedModel


def _phase_rmse(policy, truths, moving_only=False):
    """RMSE of the policy mean against the true required force, and the peak, per phase (a
    velocity-conditioned policy is queried at the true velocity)."""
    out = {}
    for phase in PHASES:
        err, peak = [], 0.0
        for tr in truths:
            s = tr.state[:, 0]
            v = np.gradient(s, tr.t)
            m = label_phases(s) == (1 if phase == "open" else -1)
            if moving_only:
                m &= np.abs(v) > 0.1 * np.abs(v).max()
            pred, _ = policy.predict_batch(s[m], phase, v[m] if policy.velocity_input else None)
            err.append(pred - tr.required_force[m])
            peak = max(peak, float(np.linalg.norm(tr.required_force[m], axis=1).max()))
        e = np.concatenate(err)
        out[phase] = (float(np.sqrt((e**2).sum(axis=1).mean())), peak)
    return out


# Mechanisms whose required force is a function of the state alone (gravity, detents; no inertia,
# damping or friction): the policy must reproduce it within 5% of the peak. With inertia, damping
# and Coulomb friction the demonstrations differ at the same state (speed, turn) and no f(s) can
# follow them all: there the test compares with the best state-only fit to the true forces.
DOOR = dict(inertia=0.0, damping=0.0, friction=0.0, gravity=6.0)
DRAWER = dict(inertia=0.0, damping=0.0, friction=0.0, gravity=10.0)


@pytest.fixture(scope="module")
def door():
    mech = door_mechanism(**DOOR)
    demos, truths = synthetic_demonstrations(mech, n_demos=3, seed=4)
    return mech, demos, truths, fit_force_policy(mech.joint, demos)


@pytest.mark.parametrize("which", ["door", "drawer"])
def test_policy_matches_required_force_within_5_percent_of_peak(which, door):
    if which == "door":
        mech, demos, truths, policy = door
    else:
        mech = drawer_mechanism(**DRAWER)
        demos, truths = synthetic_demonstrations(mech, n_demos=3, seed=5)
        policy = fit_force_policy(mech.joint, demos)
    assert policy.unit == mech.joint.unit
    for phase, (rmse, peak) in _phase_rmse(policy, truths).items():
        assert rmse <= 0.05 * peak, f"{which} {phase}: RMSE {rmse:.3f} N, peak {peak:.3f} N"


def test_policy_on_dynamic_demos_is_near_the_best_state_only_fit():
    mech = door_mechanism()  # inertia, damping, friction, gravity, detents; speeds 0.8..1.3
    demos, truths = synthetic_demonstrations(mech, n_demos=3, seed=2)
    policy = fit_force_policy(mech.joint, demos)
    # (noise-free forces: the Cp selection would go to max_components; 20 is plenty for f(s))
    floor = fit_force_policy_from_states(
        [t.state[:, 0] for t in truths], [t.required_force for t in truths], max_components=20
    )
    got, best = _phase_rmse(policy, truths), _phase_rmse(floor, truths)
    for phase in PHASES:
        assert got[phase][0] <= 1.4 * best[phase][0] + 0.01 * got[phase][1], (phase, got, best)


def test_velocity_conditioned_policy_follows_the_speed_of_each_demonstration():
    """Damping and inertia make the force depend on the speed; demonstrations at speeds 0.8..1.3
    differ at the same state. The (state, velocity) policy follows each one while the object
    moves, within 5% of the peak, where the state-only policy cannot (it learns their average)."""
    mech = door_mechanism(damping=12.0)
    demos, truths = synthetic_demonstrations(mech, n_demos=3, seed=3)
    state_only = fit_force_policy(mech.joint, demos)
    with_v = fit_force_policy(mech.joint, demos, velocity_input=True)
    assert with_v.velocity_input and not state_only.velocity_input
    got = _phase_rmse(with_v, truths, moving_only=True)
    base = _phase_rmse(state_only, truths, moving_only=True)
    for phase in PHASES:
        rmse, peak = got[phase]
        assert rmse <= 0.05 * peak, (phase, got)
        assert rmse < 0.7 * base[phase][0], (phase, got, base)
    # faster -> more force along the motion, at the same state
    s = 0.5 * (mech.joint.lower + mech.joint.upper)
    v_demo = with_v.info["open_speed"] * with_v.phase_sign("open")
    slow, _ = with_v.predict(s, "open", 0.7 * v_demo)
    fast, _ = with_v.predict(s, "open", 1.2 * v_demo)
    assert np.linalg.norm(fast) > np.linalg.norm(slow)
    # without a velocity: the marginal over (state, force), close to the state-only policy
    avg, _ = with_v.predict_batch(np.linspace(0.2, 1.0, 9), "open")
    ref, _ = state_only.predict_batch(np.linspace(0.2, 1.0, 9), "open")
    assert np.sqrt(((avg - ref) ** 2).sum(axis=1).mean()) < 0.05 * got["open"][1]
    # the profile uses the demonstrated speed unless told; round trip stays exact
    prof = with_v.profile(0.14, "open-close", speed=0.5)
    assert prof.states[0] == pytest.approx(0.14)
    back = ForcePolicy.from_dict(json.loads(json.dumps(with_v.to_dict())))
    assert back == with_v and back.velocity_input
    with pytest.raises(HapticsError, match="times_list"):
        fit_force_policy_from_states(
            [t.state[:, 0] for t in truths], [t.required_force for t in truths], velocity_input=True
        )
    with pytest.raises(HapticsError, match="positive finite speed"):
        with_v.profile(0.14, speed=-1.0)


def test_covariance_is_positive_definite_and_reflects_noise(door):
    mech, demos, truths, policy = door
    s = np.linspace(*policy.state_range, 50)
    for phase in PHASES:
        _, cov = policy.predict_batch(s, phase)
        assert np.all(np.linalg.eigvalsh(cov) > 0)
        # force noise is 0.3 N per axis: the band is of that order, not 0 and not 10x
        sd = np.sqrt(np.median(cov[:, 0, 0]))
        assert 0.05 < sd < 3.0, sd


def test_profile_from_8_degrees(door):
    mech, demos, truths, policy = door
    s0 = np.deg2rad(8.0)
    prof = policy.profile(s0, "open-close", n_points=200)
    assert len(prof) == 200
    assert prof.states[0] == pytest.approx(s0)
    top = int(np.argmax(prof.states))
    assert prof.states[top] == pytest.approx(policy.open_state)
    assert prof.states[-1] == pytest.approx(policy.closed_state)
    assert np.all(prof.phases[:top] == "open") and np.all(prof.phases[top + 1 :] == "close")
    assert np.all(np.diff(prof.states[:top]) > 0) and np.all(np.diff(prof.states[top + 1 :]) < 0)
    cols, tab = prof.to_table()
    assert cols == list(PROFILE_COLUMNS) and tab.shape == (200, 11)
    # the generalised profile is the policy evaluated along the way
    mean, _ = policy.predict(float(prof.states[10]), "open")
    np.testing.assert_allclose(prof.forces[10], mean)
    # explicit targets (the joint's limits)
    prof = policy.profile(s0, "open-close", open_state=mech.joint.upper, closed_state=0.0)
    assert prof.states.max() == pytest.approx(mech.joint.upper)
    assert policy.profile(0.5, "close").phases.tolist() == ["close"] * 200
    with pytest.raises(HapticsError, match="goal"):
        policy.profile(s0, "wiggle")


def test_round_trip_exact_and_inside_the_model(door):
    policy = door[3]
    d = policy.to_dict()
    assert json.loads(json.dumps(d)) == d  # plain JSON types
    back = ForcePolicy.from_dict(json.loads(json.dumps(d)))
    assert back.to_dict() == d and back == policy
    for phase in PHASES:
        for s in (0.0, 0.3, 0.9):
            a, b = policy.predict(s, phase), back.predict(s, phase)
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
    model = ArticulatedModel(name="door", joints=[door[0].joint], force_policy=policy)
    again = ArticulatedModel.from_dict(json.loads(json.dumps(model.to_dict())))
    assert again == model
    bad = json.loads(json.dumps(d))
    del bad["phases"]["close"]["means"]
    with pytest.raises(ModelFormatError, match="means"):
        ForcePolicy.from_dict(bad)
    bad = json.loads(json.dumps(d))
    bad["phases"]["open"]["covariances"][0][0][0] = -1.0
    with pytest.raises(ModelFormatError, match="positive definite"):
        ForcePolicy.from_dict(bad)


def test_bad_demonstrations_get_clear_errors(door):
    mech, demos, _, _ = door
    with pytest.raises(HapticsError, match="at least 2 demonstrations"):
        fit_force_policy(mech.joint, demos[:1])
    still = Demonstration(
        t=demos[0].t,
        position=np.tile(demos[0].position[0], (len(demos[0].t), 1)),
        force=demos[0].force,
    )
    with pytest.raises(HapticsError, match="no motion in any"):
        fit_force_policy(mech.joint, [still, still])
    with pytest.raises(HapticsError, match=r"no motion in demonstration\(s\) \[1\]"):
        fit_force_policy(mech.joint, [demos[0], still])
    s = [np.linspace(0, 1, 100)] * 2
    with pytest.raises(HapticsError, match=r"shape \(100, 3\)"):
        fit_force_policy_from_states(s, [np.zeros((100, 2))] * 2)
    f_nan = np.zeros((100, 3))
    f_nan[42, 2] = np.nan
    with pytest.raises(HapticsError, match="finite forces in demonstration 1.*sample 42"):
        fit_force_policy_from_states(s, [np.zeros((100, 3)), f_nan])
    with pytest.raises(HapticsError, match="'close' phase"):
        fit_force_policy_from_states(s, [np.zeros((100, 3))] * 2)
    with pytest.raises(HapticsError, match="phase one of"):
        door[3].predict(0.1, "push")
