"""Component-count selection by Mallows' Cp of the GMR mean (haptics/gmr.py), its effect on a
car-door-like policy, and the policy of (state, velocity, acceleration) (haptics/policy.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from artimodel.errors import HapticsError
from artimodel.haptics.gmr import (
    GaussianMixtureRegression,
    candidate_counts,
    mean_parameter_count,
    noise_variance,
    select_n_components_cp,
)
from artimodel.haptics.phases import PHASES, joint_acceleration, label_phases
from artimodel.haptics.policy import ForcePolicy, fit_force_policy
from artimodel.haptics.synthetic import door_mechanism, synthetic_demonstrations


def _curve(s):
    """A force with a smooth trend and two narrow bumps (detents), shape (n, 2)."""
    bumps = 3.0 * np.exp(-((s - 0.3) ** 2) / (2 * 0.03**2)) - 2.0 * np.exp(
        -((s - 0.7) ** 2) / (2 * 0.04**2)
    )
    return np.column_stack([2.0 * s + bumps, np.cos(3.0 * s)])


def test_noise_variance_from_second_differences_is_robust_to_joins_and_features():
    rng = np.random.default_rng(0)
    s = np.linspace(0.0, 1.0, 400)
    sd = np.array([0.05, 0.2])
    demo = _curve(s) + rng.normal(0.0, 1.0, (400, 2)) * sd
    other = _curve(s)[::-1] + 10.0 + rng.normal(0.0, 1.0, (400, 2)) * sd  # a jump at the join
    var = noise_variance(np.vstack([demo, other]))
    np.testing.assert_allclose(np.sqrt(var), sd, rtol=0.12)
    with pytest.raises(HapticsError, match="at least 5 samples"):
        noise_variance(np.zeros((3, 2)))


def test_candidate_counts_and_parameter_count():
    assert candidate_counts(4) == [1, 2, 3, 4]
    c = candidate_counts(40)
    assert c[:6] == [1, 2, 3, 4, 5, 6] and c[-1] == 40 and np.all(np.diff(c) > 0)
    assert np.all(np.diff(c[6:]) <= 0.3 * np.array(c[7:]))  # steps of at most ~25-30 %
    # (state, velocity) -> 3 forces: 3 x 3 regression, 2 + 3 gating, 1 prior per component
    assert mean_parameter_count(1, 2, 3) == 14
    assert mean_parameter_count(10, 2, 3) == 10 * 15 - 1


def test_cp_picks_a_count_near_the_best_in_sample_risk():
    """Cp estimates the in-sample risk of the GMR mean: the fit it picks must be about as good
    (against the noise-free truth) as the best of the fixed counts, and BIC of the joint density,
    which under-fits the narrow bumps, is clearly worse."""
    rng = np.random.default_rng(1)
    s = np.linspace(0.0, 1.0, 600)
    truth = _curve(s)
    f = truth + rng.normal(0.0, 0.1, truth.shape)

    def risk(est):
        return float(np.sqrt(((est.predict(s) - truth) ** 2).sum(axis=1).mean()))

    est = GaussianMixtureRegression(selection="cp", max_components=24, random_state=0).fit(s, f)
    k = est.n_components_
    counts, scores = est.selection_counts_, est.selection_scores_
    assert counts.tolist() == candidate_counts(24)[: len(counts)]
    assert counts[int(np.argmin(scores))] == k
    fixed = {
        c: risk(GaussianMixtureRegression(n_components=c, random_state=0).fit(s, f))
        for c in (4, 8, 12, 19, 24)
    }
    assert risk(est) <= 1.3 * min(fixed.values()), (k, risk(est), fixed)
    assert risk(est) < 0.6 * 0.1  # well below the noise: it denoises
    bic = GaussianMixtureRegression(selection="bic", max_components=24, random_state=0).fit(s, f)
    assert bic.n_components_ < k and risk(bic) > 1.3 * risk(est), (bic.n_components_, k)
    # the direct call agrees on the scores of the counts it tried
    Z = np.column_stack([s, f])
    k2, cp, counts2, gm, _ = select_n_components_cp(
        (Z - Z.mean(axis=0)) / Z.std(axis=0), 1, max_components=24, random_state=0
    )
    assert k2 == counts2[int(np.argmin(cp))] and gm.n_components == k2


def test_selection_parameter_is_validated():
    s = np.linspace(0, 1, 50)
    with pytest.raises(HapticsError, match="selection"):
        GaussianMixtureRegression(selection="aic").fit(s, np.column_stack([s, s, s]))


def _moving_rmse(policy, truths, with_acceleration=False):
    """RMSE / peak per phase while the door moves, the policy queried at the true velocity (and
    acceleration)."""
    out = {}
    for phase in PHASES:
        err, peak = [], 0.0
        for tr in truths:
            s = tr.state[:, 0]
            v = np.gradient(s, tr.t)
            m = label_phases(s) == (1 if phase == "open" else -1)
            peak = max(peak, float(np.linalg.norm(tr.required_force[m], axis=1).max()))
            m &= np.abs(v) > 0.1 * np.abs(v).max()
            a = joint_acceleration(tr.t, s)[m] if with_acceleration else None
            pred, _ = policy.predict_batch(s[m], phase, v[m], a)
            err.append(pred - tr.required_force[m])
        e = np.concatenate(err)
        out[phase] = float(np.sqrt((e**2).sum(axis=1).mean())) / peak
    return out


@pytest.fixture(scope="module")
def heavy_door():
    """A heavy door like the simulated car_door (inertia 6 kg m^2, gravity, two 4.2 N m check-strap
    detents), 3 noisy demonstrations, and its (state, velocity) policy with the Cp selection."""
    mech = door_mechanism(inertia=6.0, gravity=6.0, detents=[(0.38, 0.05, 4.2), (0.79, 0.05, 4.2)])
    demos, truths = synthetic_demonstrations(mech, n_demos=3, seed=2)
    policy = fit_force_policy(mech.joint, demos, velocity_input=True)
    return mech, demos, truths, policy


def test_cp_selection_meets_5_percent_on_a_car_door_like_mechanism(heavy_door):
    """The (state, velocity) policy with the Cp selection follows the required force within 5 %
    of the peak in each phase while the door moves; the former BIC selection (max 12
    components) does not in the closing phase."""
    mech, demos, truths, policy = heavy_door
    got = _moving_rmse(policy, truths)
    for phase in PHASES:
        assert got[phase] <= 0.05, (phase, got, policy.info)
    old = fit_force_policy(
        mech.joint, demos, velocity_input=True, selection="bic", max_components=12
    )
    assert _moving_rmse(old, truths)["close"] > 0.05


def test_acceleration_input_learns_the_inertial_force(heavy_door):
    """With the acceleration as a third input the policy follows the inertial part of the force
    (linear in the acceleration) that a function of (state, velocity) can only guess; without
    an acceleration the query is the exact marginal, as good as the (state, velocity) policy;
    the round trip stays exact."""
    mech, demos, truths, with_v = heavy_door
    with_a = fit_force_policy(mech.joint, demos, velocity_input=True, acceleration_input=True)
    assert with_a.acceleration_input and with_a.velocity_input
    assert with_a.phases["open"].n_inputs == 3 and with_a.phases["open"].means.shape[1] == 6
    got = _moving_rmse(with_a, truths, with_acceleration=True)
    base = _moving_rmse(with_v, truths)
    marginal = _moving_rmse(with_a, truths)
    for phase in PHASES:
        assert got[phase] <= 0.025, (phase, got)
        assert got[phase] < 0.75 * base[phase], (phase, got, base)
        assert marginal[phase] <= 1.3 * base[phase] + 0.005, (phase, marginal, base)
    s, v = 0.6, with_a.info["open_speed"]
    back = ForcePolicy.from_dict(json.loads(json.dumps(with_a.to_dict())))
    assert back == with_a and back.acceleration_input
    np.testing.assert_array_equal(
        back.predict(s, "close", -v, 0.2)[0], with_a.predict(s, "close", -v, 0.2)[0]
    )
    with pytest.raises(HapticsError, match="velocity with the joint acceleration"):
        with_a.predict(s, "open", acceleration=0.1)
    with pytest.raises(HapticsError, match="velocity_input=True with acceleration_input"):
        fit_force_policy(mech.joint, demos, acceleration_input=True)
