"""GMM + GMR (haptics/gmr.py): the gmr package as oracle, BIC selection, estimator contract."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from artimodel.errors import ConvergenceWarning, HapticsError, NotFittedError
from artimodel.haptics.gmr import GaussianMixtureRegression, select_n_components_bic

gmr = pytest.importorskip("gmr", reason="the gmr package (dev dependency) is the test oracle")


def _random_mixture(rng, k, n_feat):
    priors = rng.dirichlet(np.ones(k))
    means = rng.normal(0.0, 2.0, (k, n_feat))
    covs = np.empty((k, n_feat, n_feat))
    for i in range(k):
        A = rng.normal(size=(n_feat, n_feat))
        covs[i] = A @ A.T + 0.1 * np.eye(n_feat)
    return priors, means, covs


@pytest.mark.parametrize("n_in", [1, 2])
@pytest.mark.parametrize("k", [1, 3, 6])
def test_gmr_equals_gmr_package(k, n_in):
    rng = np.random.default_rng(10 * k + n_in)
    n_out = 3
    priors, means, covs = _random_mixture(rng, k, n_in + n_out)
    est = GaussianMixtureRegression.from_params(
        priors, means, covs, n_features_in=n_in, out_of_range="extrapolate"
    )
    oracle = gmr.GMM(n_components=k, priors=priors, means=means, covariances=covs)
    X = rng.normal(0.0, 2.5, (40, n_in))
    mean, cov = est.predict(X, return_cov=True)
    assert mean.shape == (40, n_out) and cov.shape == (40, n_out, n_out)
    idx = np.arange(n_in)
    for i, x in enumerate(X):
        mvn = oracle.condition(idx, x).to_mvn()
        np.testing.assert_allclose(mean[i], mvn.mean, rtol=0, atol=1e-10)
        np.testing.assert_allclose(cov[i], mvn.covariance, rtol=0, atol=1e-10)
    np.testing.assert_allclose(mean, oracle.predict(idx, X), rtol=0, atol=1e-10)


def test_paper_covariance_is_sum_of_squared_responsibilities():
    rng = np.random.default_rng(3)
    priors, means, covs = _random_mixture(rng, 4, 4)
    est = GaussianMixtureRegression.from_params(
        priors, means, covs, covariance_type="paper", out_of_range="extrapolate"
    )
    oracle = gmr.GMM(n_components=4, priors=priors, means=means, covariances=covs)
    for x in (-1.0, 0.3, 2.0):
        cond = oracle.condition([0], [x])
        want = np.einsum("k,kij->ij", cond.priors**2, cond.covariances)
        _, cov = est.predict([x], return_cov=True)
        np.testing.assert_allclose(cov[0], want, atol=1e-10)
        np.testing.assert_allclose(est.responsibilities([x])[0], cond.priors, atol=1e-12)


def test_far_state_stays_finite_with_log_sum_exp():
    priors = np.array([0.5, 0.5])
    means = np.array([[0.0, 1.0], [1.0, -1.0]])
    covs = np.array([[[1e-4, 0.0], [0.0, 1.0]], [[1e-4, 0.0], [0.0, 1.0]]])
    est = GaussianMixtureRegression.from_params(priors, means, covs, out_of_range="extrapolate")
    mean, cov = est.predict([50.0, -50.0], return_cov=True)  # exp(-1e7) underflows without LSE
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    np.testing.assert_allclose(mean[:, 0], [-1.0, 1.0], atol=1e-12)


def test_out_of_range_modes():
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 1.0, 400)
    f = np.column_stack([2 * s, -s, s**2]) + rng.normal(0, 0.01, (400, 3))
    est = GaussianMixtureRegression(n_components=2, random_state=0).fit(s, f)
    lo, hi = est.state_range_[0]
    np.testing.assert_allclose(est.predict([hi + 5.0]), est.predict([hi]))
    assert est.in_range([0.5, hi + 1.0]).tolist() == [True, False]
    est.set_params(out_of_range="nan")
    assert np.isnan(est.predict([lo - 1.0])).all()
    est.set_params(out_of_range="raise")
    with pytest.raises(HapticsError, match="demonstrated range"):
        est.predict([lo - 1.0])


def test_fit_recovers_a_smooth_force_and_bic_picks_the_true_count():
    rng = np.random.default_rng(1)
    # three well separated clusters in (state, force) space
    centres = np.array([[0.0, 0.0, 5.0, 0.0], [1.0, 5.0, 0.0, 0.0], [2.0, 0.0, -5.0, 3.0]])
    Z = np.vstack([c + rng.normal(0, 0.1, (150, 4)) for c in centres])
    est = GaussianMixtureRegression(random_state=0).fit(Z[:, 0], Z[:, 1:])
    assert est.n_components_ == 3
    assert est.bic_ is not None and np.argmin(est.bic_) == 2
    np.testing.assert_allclose(est.predict([1.0])[0], [5.0, 0.0, 0.0], atol=0.1)
    # a smooth function
    s = np.linspace(0, 1.2, 600)
    f = np.column_stack([10 * np.sin(3 * s), 5 * np.cos(2 * s), 2 * s]) + rng.normal(
        0, 0.2, (600, 3)
    )
    est = GaussianMixtureRegression(max_components=8, random_state=0).fit(s, f)
    truth = np.column_stack([10 * np.sin(3 * s), 5 * np.cos(2 * s), 2 * s])
    rmse = np.sqrt(((est.predict(s) - truth) ** 2).sum(1).mean())
    assert rmse < 0.5, rmse
    assert est.score(s, f) > 0.98


def test_bic_on_subsample_is_bounded():
    rng = np.random.default_rng(2)
    Z = rng.normal(size=(5000, 4))
    k, bic = select_n_components_bic(Z, max_components=6, max_samples=300, random_state=0)
    assert k == 1 and len(bic) == 4  # stops 3 counts after the minimum


def test_estimator_contract():
    sklearn_base = pytest.importorskip("sklearn.base")
    est = GaussianMixtureRegression(n_components=2, reg_covar=1e-5, random_state=3)
    assert not [a for a in vars(est) if a.endswith("_")]  # __init__ only stores hyperparameters
    clone = sklearn_base.clone(est)
    assert clone.get_params() == est.get_params()
    with pytest.raises(NotFittedError, match="not fitted"):
        est.predict([0.1])
    rng = np.random.default_rng(0)
    s = rng.uniform(size=200)
    f = np.column_stack([s, s, s])
    assert est.fit(s, f) is est
    assert est.n_features_in_ == 1 and est.n_outputs_ == 3
    assert est.means_.shape == (2, 4) and est.covariances_.shape == (2, 4, 4)
    a = GaussianMixtureRegression(n_components=2, random_state=3).fit(s, f).means_
    b = GaussianMixtureRegression(n_components=2, random_state=3).fit(s, f).means_
    np.testing.assert_array_equal(a, b)


def test_bad_input_and_convergence_warning():
    rng = np.random.default_rng(0)
    s = rng.uniform(size=100)
    f = rng.normal(size=(100, 3))
    f_nan = f.copy()
    f_nan[7, 1] = np.nan
    with pytest.raises(HapticsError, match="finite forces.*sample 7"):
        GaussianMixtureRegression(n_components=2).fit(s, f_nan)
    with pytest.raises(HapticsError, match=r"shape \(100, n_out\)"):
        GaussianMixtureRegression(n_components=2).fit(s, f[:50])
    with pytest.raises(HapticsError, match="constant state"):
        GaussianMixtureRegression(n_components=2).fit(np.ones(100), f)
    with pytest.raises(HapticsError, match="at least"):
        GaussianMixtureRegression(n_components=2).fit(s[:3], f[:3])
    with pytest.raises(HapticsError, match="covariance_type"):
        GaussianMixtureRegression(covariance_type="diag").fit(s, f)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        with pytest.raises(ConvergenceWarning, match="raise max_iter"):
            GaussianMixtureRegression(n_components=4, max_iter=1, n_init=1, random_state=0).fit(
                s, f
            )


@pytest.mark.parametrize("covariance_type", ["mixture", "paper"])
def test_scalar_fast_path_equals_batch(covariance_type):
    rng = np.random.default_rng(5)
    priors, means, covs = _random_mixture(rng, 5, 4)
    est = GaussianMixtureRegression.from_params(
        priors, means, covs, state_range=[-1.0, 1.5], covariance_type=covariance_type
    )
    for x in (-3.0, -0.2, 0.7, 1.5, 9.0):
        m1, c1 = est.predict(x, return_cov=True)
        mb, cb = est.predict([x], return_cov=True)
        np.testing.assert_allclose(m1, mb, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c1, cb, rtol=0, atol=1e-12)
        np.testing.assert_allclose(est.predict(x), mb, rtol=0, atol=1e-12)
    with pytest.raises(HapticsError, match="finite"):
        est.predict(float("nan"))
