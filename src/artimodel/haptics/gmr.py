"""Gaussian Mixture Modelling and Regression (paper section 2.3; Calinon et al. 2007).

A Gaussian mixture is fitted by EM (scikit-learn's :class:`~sklearn.mixture.GaussianMixture`) to the
joint data ``d_i = {s_i, f_i}`` (joint state and force); Gaussian Mixture Regression then gives, for
any state ``s``, the conditional force distribution. With component ``l`` split as

    mu_l = (mu_s,l, mu_f,l),   Sigma_l = [[Sigma_s,l, Sigma_sf,l], [Sigma_fs,l, Sigma_f,l]]

the paper's formulas are

    f_l(s)     = mu_f,l + Sigma_fs,l Sigma_s,l^-1 (s - mu_s,l)
    Sigma_f|s,l = Sigma_f,l - Sigma_fs,l Sigma_s,l^-1 Sigma_sf,l
    beta_l(s)  = pi_l N(s; mu_s,l, Sigma_s,l) / sum_j pi_j N(s; mu_s,j, Sigma_s,j)
    f(s)       = sum_l beta_l f_l(s)

and for the covariance two forms are offered (``covariance_type``):

- ``"mixture"`` (default): the exact covariance of the conditional mixture (law of total variance),
  ``sum_l beta_l (Sigma_f|s,l + f_l f_l^T) - f f^T``; it equals ``gmr``'s
  ``GMM.condition(...).to_mvn().covariance``.
- ``"paper"``: ``sum_l beta_l^2 Sigma_f|s,l``, the formula printed in the paper (and in Calinon et
  al. 2007), which treats the components as independent estimates and ignores the spread of the
  component means.

Everything is vectorised over queries and components; the responsibilities use log-sum-exp so that a
state far from every component still gets finite, normalised weights.

The number of components is chosen (``selection``) by BIC of the joint density on a subsample, or
by Mallows' Cp of the GMR mean (:func:`select_n_components_cp`), which estimates the error of the
predicted force at the training states from the measured noise: the criterion of a regression,
where BIC scores the density of the (state, force) samples, including that of the state grid.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConvergenceWarning, HapticsError, NotFittedError

__all__ = [
    "GaussianMixtureRegression",
    "gmr_predict",
    "select_n_components_bic",
    "select_n_components_cp",
    "noise_variance",
    "candidate_counts",
    "mean_parameter_count",
    "cp_scorer",
]

_OUT_OF_RANGE = ("clamp", "extrapolate", "nan", "raise")
_COV_TYPES = ("mixture", "paper")
_SELECTIONS = ("bic", "cp")


def _as_inputs(x: ArrayLike, n_in: int | None = None, name: str = "states") -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1:
        arr = arr[:, None] if (n_in is None or n_in == 1) else arr[None, :]
    if arr.ndim != 2 or (n_in is not None and arr.shape[1] != n_in):
        want = "(n_samples,) or (n_samples, 1)" if n_in in (None, 1) else f"(n_samples, {n_in})"
        raise HapticsError(f"Expected {name} with shape {want}, got shape {np.shape(x)}")
    return arr


def _check_finite(arr: NDArray[np.float64], name: str) -> None:
    if not np.all(np.isfinite(arr)):
        rows = np.flatnonzero(~np.all(np.isfinite(arr.reshape(len(arr), -1)), axis=1))
        raise HapticsError(
            f"Expected finite {name}, got NaN/Inf in {len(rows)} of {len(arr)} samples "
            f"(first at sample {int(rows[0])}); drop or interpolate those samples first"
        )


def _prepare(
    priors: NDArray[np.float64],
    means: NDArray[np.float64],
    covariances: NDArray[np.float64],
    n_in: int,
) -> dict[str, NDArray[np.float64]]:
    """Precompute the per-component conditioning terms of a mixture over (inputs, outputs)."""
    priors = np.asarray(priors, dtype=np.float64)
    means = np.asarray(means, dtype=np.float64)
    covs = np.asarray(covariances, dtype=np.float64)
    S_ss = covs[:, :n_in, :n_in]
    S_sf = covs[:, :n_in, n_in:]
    S_fs = covs[:, n_in:, :n_in]
    S_ff = covs[:, n_in:, n_in:]
    L = np.linalg.cholesky(S_ss)  # raises LinAlgError when not positive definite
    S_ss_inv = np.linalg.inv(S_ss)
    # regression coefficients A_l = Sigma_fs Sigma_ss^-1, shape (K, n_out, n_in)
    A = S_fs @ S_ss_inv
    cond_cov = S_ff - A @ S_sf
    cond_cov = 0.5 * (cond_cov + np.swapaxes(cond_cov, 1, 2))
    log_det = 2.0 * np.sum(np.log(np.diagonal(L, axis1=1, axis2=2)), axis=1)
    with np.errstate(divide="ignore"):
        log_w = np.log(priors) - 0.5 * (n_in * math.log(2.0 * math.pi) + log_det)
    return {
        "mu_s": means[:, :n_in],
        "mu_f": means[:, n_in:],
        "S_ss_inv": S_ss_inv,
        "A": A,
        "cond_cov": cond_cov,
        "log_w": log_w,
    }


def gmr_predict(
    prep: dict[str, NDArray[np.float64]],
    X: NDArray[np.float64],
    return_cov: bool = False,
    covariance_type: str = "mixture",
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64]]:
    """Condition a prepared mixture on inputs (vectorised GMR).

    Parameters
    ----------
    prep : dict
        Output of the module's ``_prepare`` (per-component conditioning terms).
    X : ndarray, shape (n_samples, n_in)
    return_cov : bool
    covariance_type : {"mixture", "paper"}

    Returns
    -------
    mean : ndarray, shape (n_samples, n_out)
    cov : ndarray, shape (n_samples, n_out, n_out) or None
    beta : ndarray, shape (n_samples, n_components)
        Responsibilities of the components.
    """
    mu_s, S_inv = prep["mu_s"], prep["S_ss_inv"]
    n_in = mu_s.shape[1]
    if n_in == 1:
        diff = X[:, None, 0] - mu_s[None, :, 0]  # (n, K)
        maha = diff * diff * S_inv[None, :, 0, 0]
        f_l = prep["mu_f"][None] + prep["A"][None, :, :, 0] * diff[:, :, None]  # (n, K, n_out)
    else:
        d = X[:, None, :] - mu_s[None]  # (n, K, n_in)
        maha = np.einsum("nki,kij,nkj->nk", d, S_inv, d)
        f_l = prep["mu_f"][None] + np.einsum("koi,nki->nko", prep["A"], d)
    log_p = prep["log_w"][None] - 0.5 * maha
    log_p -= log_p.max(axis=1, keepdims=True)
    beta = np.exp(log_p)
    beta /= beta.sum(axis=1, keepdims=True)
    # (matmul rather than einsum: a fraction of the overhead on small arrays)
    mean = np.matmul(beta[:, None, :], f_l)[:, 0, :]
    if not return_cov:
        return mean, None, beta
    n_out = f_l.shape[2]
    cc = prep["cond_cov"].reshape(len(beta[0]), n_out * n_out)
    w = beta * beta if covariance_type == "paper" else beta
    cov = np.matmul(w, cc).reshape(-1, n_out, n_out)
    if covariance_type != "paper":
        cov += np.matmul(np.swapaxes(f_l, 1, 2) * beta[:, None, :], f_l)
        cov -= mean[:, :, None] * mean[:, None, :]
    return mean, cov, beta


def _state_bin_init(Z: NDArray[np.float64], k: int, n_in: int, reg_covar: float):
    """Initial mixture from k equal-count bins of the first input (Calinon's time-based init)."""
    order = np.argsort(Z[:, 0], kind="stable")
    chunks = np.array_split(order, k)
    if min(len(c) for c in chunks) < 2:
        return None
    means = np.array([Z[c].mean(axis=0) for c in chunks])
    precisions = []
    for c in chunks:
        cov = np.cov(Z[c].T) + (reg_covar + 1e-6) * np.eye(Z.shape[1])
        precisions.append(np.linalg.inv(cov))
    weights = np.array([len(c) for c in chunks], dtype=float) / len(Z)
    return weights, means, np.array(precisions)


def _fit_gmm(
    Z: NDArray[np.float64],
    n_components: int,
    reg_covar: float,
    n_init: int,
    max_iter: int,
    tol: float,
    random_state: Any,
    state_init: bool = False,
    score_fn: Any = None,
):
    """EM fits: ``n_init`` k-means starts (and, with ``state_init``, one more from equal-count
    state bins); the highest likelihood wins, or with ``score_fn`` (fitted mixture -> float) the
    lowest score (every k-means start is then its own candidate)."""
    from sklearn.exceptions import ConvergenceWarning as SkConvergenceWarning
    from sklearn.mixture import GaussianMixture
    from sklearn.utils import check_random_state
    from threadpoolctl import threadpool_limits

    if score_fn is None:
        starts = [(n_init, random_state)]
    else:
        rs = check_random_state(random_state)
        starts = [(1, int(rs.randint(np.iinfo(np.int32).max))) for _ in range(n_init)]
    candidates = [
        GaussianMixture(
            n_components=n_components,
            covariance_type="full",
            reg_covar=reg_covar,
            n_init=ni,
            max_iter=max_iter,
            tol=tol,
            random_state=seed,
        )
        for ni, seed in starts
    ]
    init = _state_bin_init(Z, n_components, 1, reg_covar) if state_init else None
    if init is not None:
        candidates.append(
            GaussianMixture(
                n_components=n_components,
                covariance_type="full",
                reg_covar=reg_covar,
                max_iter=max_iter,
                tol=tol,
                weights_init=init[0],
                means_init=init[1],
                precisions_init=init[2],
            )
        )
    best, best_ll, best_bad = None, -np.inf, True
    for gm in candidates:
        # tiny (4 x 4) LAPACK calls: BLAS threads only add contention (100x slower when loaded)
        with warnings.catch_warnings(record=True) as caught, threadpool_limits(limits=1):
            warnings.simplefilter("always", SkConvergenceWarning)
            gm.fit(Z)
        bad = any(issubclass(w.category, SkConvergenceWarning) for w in caught)
        for w in caught:
            if not issubclass(w.category, SkConvergenceWarning):
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        ll = float(gm.lower_bound_) if score_fn is None else -float(score_fn(gm))
        if best is None or ll > best_ll:
            best, best_ll, best_bad = gm, ll, bad or not gm.converged_
    return best, best_bad


def select_n_components_bic(
    Z: ArrayLike,
    max_components: int = 10,
    max_samples: int = 400,
    reg_covar: float = 1e-6,
    n_init: int = 1,
    random_state: Any = None,
    patience: int = 3,
    state_init: bool = False,
) -> tuple[int, NDArray[np.float64]]:
    """Choose the number of mixture components by BIC on a subsample.

    On all 1 kHz samples BIC keeps falling with more components (the samples are strongly
    correlated, so the likelihood term grows with n while the effective sample size does not); an
    evenly spaced subsample of at most ``max_samples`` points keeps the penalty meaningful.

    Parameters
    ----------
    Z : array-like, shape (n_samples, n_features)
        Data, already standardised.
    max_components : int
    max_samples : int
    reg_covar : float
    n_init : int
    random_state : int, RandomState or None
    patience : int
        Stop once BIC has not improved for this many successive component counts.
    state_init : bool
        Also start EM from equal-count bins of the first column (see GaussianMixtureRegression).

    Returns
    -------
    n_components : int
    bic : ndarray, shape (n_candidates,)
        BIC of 1..n_candidates components (n_candidates <= max_components).
    """
    from sklearn.utils import check_random_state

    Z = np.asarray(Z, dtype=np.float64)
    rs = check_random_state(random_state)
    if len(Z) > max_samples:
        idx = np.sort(rs.choice(len(Z), size=max_samples, replace=False))
        Z = Z[idx]
    n_feat = Z.shape[1]
    params_per = n_feat + n_feat * (n_feat + 1) / 2 + 1
    top = int(max(1, min(max_components, (len(Z) - 1) // params_per)))
    bics: list[float] = []
    for k in range(1, top + 1):
        gm, _ = _fit_gmm(Z, k, reg_covar, n_init, 200, 1e-3, rs, state_init)
        bics.append(gm.bic(Z))
        if k - (int(np.argmin(bics)) + 1) >= patience:
            break  # BIC has not improved for `patience` component counts
    bics_arr = np.asarray(bics)
    return int(np.argmin(bics_arr)) + 1, bics_arr


def noise_variance(Y: ArrayLike) -> NDArray[np.float64]:
    """Noise variance of each output of a sequence of samples, from second differences.

    The pseudo-residuals ``(y[i-1] - 2 y[i] + y[i+1]) / sqrt(6)`` of consecutive samples (Gasser,
    Sroka and Jennen-Steinmetz 1986) cancel any locally linear signal and have the noise variance
    for white noise; their median absolute value (/ 0.6745) makes the estimate robust to the few
    pseudo-residuals that straddle a sharp feature or the join of two demonstrations.

    Parameters
    ----------
    Y : array-like, shape (n_samples, n_out)
        Samples in sequence order (a demonstration's trajectory or state grid, demonstrations one
        after the other).

    Returns
    -------
    var : ndarray, shape (n_out,)
    """
    Y = np.asarray(Y, dtype=np.float64)
    Y = Y[:, None] if Y.ndim == 1 else Y
    if len(Y) < 5:
        raise HapticsError(f"Expected at least 5 samples to estimate the noise, got {len(Y)}")
    e = (Y[:-2] - 2.0 * Y[1:-1] + Y[2:]) / math.sqrt(6.0)
    sd = np.median(np.abs(e), axis=0) / 0.6744897501960817
    floor = 1e-12 * np.maximum(Y.std(axis=0), 1e-300)
    return np.maximum(sd, floor) ** 2


def candidate_counts(max_components: int) -> list[int]:
    """Component counts tried by :func:`select_n_components_cp`: every count up to 6, then steps of
    about 25 % (8, 10, 12, 15, 19, 24, 30, 38, 48, ...), ending at ``max_components`` (which
    replaces the last step when within 10 % of it)."""
    out = list(range(1, min(6, max_components) + 1))
    k = 6
    while True:
        k = max(k + 2, int(round(k * 1.25)))
        if k > max_components:
            break
        out.append(k)
    if out[-1] != max_components and max_components > 6:
        if out[-1] >= 0.9 * max_components and out[-1] > 6:
            out[-1] = int(max_components)
        else:
            out.append(int(max_components))
    return out


def mean_parameter_count(k: int, n_in: int, n_out: int) -> int:
    """Free parameters of a k-component mixture that the GMR mean depends on: per component the
    force mean and regression matrix (n_out (1 + n_in)), the state mean and covariance (gating)
    and the prior; minus one (priors sum to 1). The force covariances do not enter the mean."""
    return k * (n_out * (1 + n_in) + n_in + n_in * (n_in + 1) // 2 + 1) - 1


def cp_scorer(Z: ArrayLike, n_in: int, noise_var: ArrayLike) -> Any:
    """Mallows' Cp of a fitted scikit-learn GaussianMixture's GMR mean on ``Z`` (see
    :func:`select_n_components_cp`): a function mixture -> float (inf when a state covariance is
    singular)."""
    Z = np.asarray(Z, dtype=np.float64)
    X, Y = Z[:, :n_in], Z[:, n_in:]
    s2 = np.asarray(noise_var, dtype=np.float64)
    n_out = Y.shape[1]

    def cp_of(gm: Any) -> float:
        try:
            prep = _prepare(gm.weights_, gm.means_, gm.covariances_, n_in)
        except np.linalg.LinAlgError:
            return np.inf
        rss = ((Y - gmr_predict(prep, X)[0]) ** 2).sum(axis=0)
        return float((rss / s2).sum() + 2 * mean_parameter_count(gm.n_components, n_in, n_out))

    return cp_of


def _cp_noise(Y: NDArray, reg_covar: float, noise_var: ArrayLike | None = None) -> NDArray:
    """Noise variance per output for Cp, shape (n_out,): ``noise_var`` or the one measured from
    ``Y`` (:func:`noise_variance`), floored at ``reg_covar`` (the mixture cannot resolve finer
    than the variance EM adds to every covariance)."""
    n_out = Y.shape[1]
    s2 = noise_variance(Y) if noise_var is None else np.asarray(noise_var, dtype=np.float64)
    if s2.shape != (n_out,) or not np.all(s2 >= 0):
        raise HapticsError(
            f"Expected a non-negative noise variance per output, shape ({n_out},), got {s2!r}"
        )
    return np.maximum(s2, max(float(reg_covar), 1e-12))


def select_n_components_cp(
    Z: ArrayLike,
    n_in: int,
    max_components: int = 40,
    noise_var: ArrayLike | None = None,
    reg_covar: float = 1e-6,
    n_init: int = 1,
    random_state: Any = None,
    patience: int = 3,
    state_init: bool = True,
    max_iter: int = 500,
    tol: float = 1e-4,
) -> tuple[int, NDArray[np.float64], NDArray[np.int64], Any, bool]:
    """Choose the number of mixture components by Mallows' Cp of the GMR mean.

    The force policy is judged by how well its mean follows the force at the demonstrated states,
    i.e. by the in-sample prediction risk ``sum_i ||f_hat(x_i) - f(x_i)||^2`` of the regression,
    not by the joint density of (state, force) that BIC scores (whose input part is the
    resampling grid, a design choice, and which, being consistent for a finite mixture, under-fits
    a force curve that no finite mixture represents exactly). Mallows' Cp is the unbiased estimate
    of that risk in units of the noise variance:

        Cp(k) = sum_d RSS_d(k) / sigma_d^2 + 2 p(k)

    with RSS_d the residual sum of squares of output d of the k-component GMR mean at the
    training inputs, sigma_d^2 the noise variance (:func:`noise_variance`, from second
    differences of consecutive samples, so the samples must be in sequence order) and p(k)
    the parameters the mean depends on (:func:`mean_parameter_count`). Nothing is tuned: the
    penalty is the variance a parameter adds, the noise is measured. Bin-averaged samples (a
    state grid) give the same criterion for any grid size, as the noise variance of a bin
    mean falls as the bins widen. The count is capped so that p(k) stays at most half of the
    n * n_out observations.

    Parameters
    ----------
    Z : array-like, shape (n_samples, n_in + n_out)
        Inputs then outputs, standardised, samples in sequence order.
    n_in : int
    max_components : int
    noise_var : array-like, shape (n_out,), optional
        Noise variance of each output (standardised units); estimated when omitted. Floored at
        ``reg_covar`` (noise-free data: the mixture resolves no finer than that).
    reg_covar, n_init, random_state, state_init, max_iter, tol
        EM settings of each candidate fit (see :class:`GaussianMixtureRegression`). Every EM
        start (``n_init`` k-means starts and the state-bin start) is scored by Cp and the lowest
        wins, for a given count as across counts: EM optima of equal likelihood can differ much
        in how well their mean follows the force.
    patience : int
        Stop once Cp has not improved for this many successive candidates.

    Returns
    -------
    n_components : int
    cp : ndarray, shape (n_tried,)
        Lowest Cp of each tried count.
    counts : ndarray, shape (n_tried,)
        The counts tried (:func:`candidate_counts`).
    mixture : sklearn.mixture.GaussianMixture
        The fit with the lowest Cp (standardised units).
    not_converged : bool
        Whether EM of that fit stopped at ``max_iter``.
    """
    from sklearn.utils import check_random_state

    Z = np.asarray(Z, dtype=np.float64)
    n, n_out = Z[:, n_in:].shape
    s2 = _cp_noise(Z[:, n_in:], reg_covar, noise_var)
    rs = check_random_state(random_state)
    cap = max(1, (n * n_out // 2 + 1) // (mean_parameter_count(1, n_in, n_out) + 1))
    cap = min(cap, n // 2)
    counts = [k for k in candidate_counts(int(max_components)) if k <= cap] or [1]
    cp_of = cp_scorer(Z, n_in, s2)
    cps: list[float] = []
    best: tuple[Any, bool] | None = None
    for k in counts:
        gm, bad = _fit_gmm(Z, k, reg_covar, n_init, max_iter, tol, rs, state_init, cp_of)
        cps.append(cp_of(gm))
        if best is None or cps[-1] < min(cps[:-1]):
            best = (gm, bad)
        if len(cps) - 1 - int(np.argmin(cps)) >= patience:
            break
    cp_arr = np.asarray(cps)
    tried = np.asarray(counts[: len(cps)], dtype=np.int64)
    assert best is not None
    return int(tried[int(np.argmin(cp_arr))]), cp_arr, tried, best[0], best[1]


class GaussianMixtureRegression:
    """GMM (EM, scikit-learn) + GMR from joint states to forces, scikit-learn estimator contract.

    Parameters
    ----------
    n_components : int or None
        Number of Gaussians L; None chooses it by ``selection``.
    max_components : int
        Largest L tried by the selection.
    reg_covar : float
        Added to the diagonal of every covariance during EM, in standardised units (the data are
        scaled to unit variance per column before EM, and the mixture is mapped back exactly).
    n_init : int
        EM restarts (the best likelihood wins); at least 3 recommended.
    max_iter, tol : int, float
        EM stopping rule (scikit-learn's).
    bic_max_samples : int
        Size of the subsample for the BIC selection.
    covariance_type : {"mixture", "paper"}
        Form of the predicted covariance (module docstring).
    out_of_range : {"clamp", "extrapolate", "nan", "raise"}
        What ``predict`` does with states outside the fitted range ``state_range_``: clamp them to
        it (default), use the mixture as is, return NaN, or raise.
    state_init : bool
        Besides the ``n_init`` k-means starts, run EM once from equal-count bins of the state
        (Calinon's time-based initialisation, suited to data lying along a curve); the fit with
        the highest likelihood wins.
    selection : {"bic", "cp"}
        How ``n_components=None`` is chosen: BIC of the joint density on a subsample
        (:func:`select_n_components_bic`), or Mallows' Cp of the GMR mean
        (:func:`select_n_components_cp`; the samples must then be in sequence order, e.g. the
        demonstrations' state grids one after the other), which targets the accuracy of the
        predicted force.
    random_state : int, RandomState or None

    Attributes
    ----------
    n_components_ : int
    priors_ : ndarray, shape (n_components,)
    means_ : ndarray, shape (n_components, n_in + n_out)
    covariances_ : ndarray, shape (n_components, n_in + n_out, n_in + n_out)
    n_features_in_ : int
        n_in (1 for a single joint state).
    n_outputs_ : int
        n_out (3 for a force).
    state_range_ : ndarray, shape (n_in, 2)
        Smallest and largest training input.
    bic_ : ndarray or None
        BIC per candidate component count when chosen by BIC.
    selection_counts_, selection_scores_ : ndarray or None
        Component counts tried by the selection and their BIC or Cp (None for a fixed count).
    converged_ : bool
    """

    def __init__(
        self,
        n_components: int | None = None,
        max_components: int = 10,
        reg_covar: float = 1e-6,
        n_init: int = 3,
        max_iter: int = 500,
        tol: float = 1e-4,
        bic_max_samples: int = 400,
        covariance_type: str = "mixture",
        out_of_range: str = "clamp",
        state_init: bool = True,
        selection: str = "bic",
        random_state: Any = None,
    ) -> None:
        self.n_components = n_components
        self.max_components = max_components
        self.reg_covar = reg_covar
        self.n_init = n_init
        self.max_iter = max_iter
        self.tol = tol
        self.bic_max_samples = bic_max_samples
        self.covariance_type = covariance_type
        self.out_of_range = out_of_range
        self.state_init = state_init
        self.selection = selection
        self.random_state = random_state

    # -- scikit-learn helpers -------------------------------------------------------------------
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {
            k: getattr(self, k)
            for k in (
                "n_components",
                "max_components",
                "reg_covar",
                "n_init",
                "max_iter",
                "tol",
                "bic_max_samples",
                "covariance_type",
                "out_of_range",
                "state_init",
                "selection",
                "random_state",
            )
        }

    def set_params(self, **params: Any) -> GaussianMixtureRegression:
        valid = self.get_params()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(
                    f"Invalid parameter {k!r} for GaussianMixtureRegression; valid: {sorted(valid)}"
                )
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        defaults = GaussianMixtureRegression().get_params()
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items() if v != defaults[k])
        return f"GaussianMixtureRegression({args})"

    def _check_params(self) -> None:
        if self.n_components is not None and (
            not isinstance(self.n_components, (int, np.integer)) or self.n_components < 1
        ):
            raise HapticsError(
                f"Expected n_components a positive integer or None, got {self.n_components!r}"
            )
        if not isinstance(self.max_components, (int, np.integer)) or self.max_components < 1:
            raise HapticsError(
                f"Expected max_components a positive integer, got {self.max_components!r}"
            )
        if not (isinstance(self.reg_covar, (int, float)) and self.reg_covar >= 0):
            raise HapticsError(f"Expected reg_covar >= 0, got {self.reg_covar!r}")
        if not isinstance(self.n_init, (int, np.integer)) or self.n_init < 1:
            raise HapticsError(f"Expected n_init a positive integer, got {self.n_init!r}")
        if self.covariance_type not in _COV_TYPES:
            raise HapticsError(
                f"Expected covariance_type in {_COV_TYPES}, got {self.covariance_type!r}"
            )
        if self.selection not in _SELECTIONS:
            raise HapticsError(f"Expected selection in {_SELECTIONS}, got {self.selection!r}")
        if self.out_of_range not in _OUT_OF_RANGE:
            raise HapticsError(
                f"Expected out_of_range in {_OUT_OF_RANGE}, got {self.out_of_range!r}"
            )

    # -- fitting --------------------------------------------------------------------------------
    def fit(self, states: ArrayLike, forces: ArrayLike) -> GaussianMixtureRegression:
        """Fit the mixture to (state, force) pairs by EM.

        Parameters
        ----------
        states : array-like, shape (n_samples,) or (n_samples, n_in)
        forces : array-like, shape (n_samples, n_out)

        Returns
        -------
        self
        """
        from sklearn.utils import check_random_state

        self._check_params()
        X = _as_inputs(states)
        Y = np.asarray(forces, dtype=np.float64)
        if Y.ndim == 1:
            Y = Y[:, None]
        if Y.ndim != 2 or len(Y) != len(X):
            raise HapticsError(
                f"Expected forces with shape ({len(X)}, n_out) to match {len(X)} states, got "
                f"shape {np.shape(forces)}"
            )
        _check_finite(X, "states")
        _check_finite(Y, "forces")
        n_in, n_out = X.shape[1], Y.shape[1]
        Z = np.column_stack([X, Y])
        n_feat = Z.shape[1]
        min_samples = max(2 * n_feat, 10)
        if len(Z) < min_samples:
            raise HapticsError(
                f"Expected at least {min_samples} samples to fit a force model, got {len(Z)}; "
                "record longer demonstrations or more of them"
            )
        loc = Z.mean(axis=0)
        scale = Z.std(axis=0)
        if np.any(scale[:n_in] <= 1e-12 * max(1.0, float(np.abs(loc[:n_in]).max()))):
            raise HapticsError(
                "Expected the joint state to vary over the samples, got a constant state "
                f"({loc[:n_in].tolist()}); the demonstrations show no motion of the joint"
            )
        scale = np.where(scale > 1e-12, scale, 1.0)
        Zs = (Z - loc) / scale
        rs = check_random_state(self.random_state)
        self.bic_ = None
        self.selection_counts_ = self.selection_scores_ = None
        gm = None
        if self.n_components is None and self.selection == "cp":
            s2 = _cp_noise(Zs[:, n_in:], self.reg_covar)
            k, self.selection_scores_, self.selection_counts_, gm, not_converged = (
                select_n_components_cp(
                    Zs,
                    n_in,
                    max_components=self.max_components,
                    noise_var=s2,
                    reg_covar=self.reg_covar,
                    n_init=1,
                    random_state=rs,
                    state_init=self.state_init,
                    max_iter=min(self.max_iter, 200),
                    tol=max(self.tol, 1e-3),
                )
            )
            # the chosen count again with the full EM settings and all starts; lowest Cp wins
            cp_of = cp_scorer(Zs, n_in, s2)
            gm2, bad2 = _fit_gmm(
                Zs,
                k,
                self.reg_covar,
                self.n_init,
                self.max_iter,
                self.tol,
                rs,
                self.state_init,
                cp_of,
            )
            if cp_of(gm2) <= cp_of(gm) or not_converged:
                gm, not_converged = gm2, bad2
        elif self.n_components is None:
            k, self.bic_ = select_n_components_bic(
                Zs,
                max_components=self.max_components,
                max_samples=self.bic_max_samples,
                reg_covar=self.reg_covar,
                n_init=1,
                random_state=rs,
                state_init=self.state_init,
            )
            self.selection_scores_ = self.bic_
            self.selection_counts_ = np.arange(1, len(self.bic_) + 1)
        else:
            k = int(self.n_components)
        if k > len(Z) // 2:
            raise HapticsError(
                f"Expected at most {len(Z) // 2} components for {len(Z)} samples, got "
                f"n_components={k}; lower n_components"
            )
        if gm is None:
            gm, not_converged = _fit_gmm(
                Zs, k, self.reg_covar, self.n_init, self.max_iter, self.tol, rs, self.state_init
            )
        self.converged_ = not not_converged
        if not_converged:
            warnings.warn(
                f"EM for the {k}-component force mixture did not converge in max_iter="
                f"{self.max_iter} iterations (tol={self.tol}); raise max_iter, loosen tol, or "
                "raise "
                f"reg_covar (now {self.reg_covar}) if components collapse",
                ConvergenceWarning,
                stacklevel=2,
            )
        D = np.diag(scale)
        self.priors_ = np.asarray(gm.weights_, dtype=np.float64).copy()
        self.means_ = gm.means_ * scale + loc
        self.covariances_ = D @ gm.covariances_ @ D
        self.n_components_ = k
        self.n_features_in_ = n_in
        self.n_outputs_ = n_out
        self.state_range_ = np.column_stack([X.min(axis=0), X.max(axis=0)])
        self.n_iter_ = int(gm.n_iter_)
        self._prep = _prepare(self.priors_, self.means_, self.covariances_, n_in)
        return self

    @classmethod
    def from_params(
        cls,
        priors: ArrayLike,
        means: ArrayLike,
        covariances: ArrayLike,
        state_range: ArrayLike | None = None,
        n_features_in: int = 1,
        **kwargs: Any,
    ) -> GaussianMixtureRegression:
        """Build a fitted estimator from mixture parameters (e.g. read back from a model file).

        Parameters
        ----------
        priors : array-like, shape (n_components,)
        means : array-like, shape (n_components, n_in + n_out)
        covariances : array-like, shape (n_components, n_in + n_out, n_in + n_out)
        state_range : array-like, shape (n_in, 2) or (2,), optional
            Fitted input range (unbounded when omitted).
        n_features_in : int
        **kwargs
            Estimator hyperparameters (covariance_type, out_of_range, ...).
        """
        est = cls(**kwargs)
        est._check_params()
        priors = np.asarray(priors, dtype=np.float64).reshape(-1)
        k = len(priors)
        means = np.asarray(means, dtype=np.float64)
        covs = np.asarray(covariances, dtype=np.float64)
        if (
            k == 0
            or means.ndim != 2
            or means.shape[0] != k
            or covs.shape != (k, means.shape[1], means.shape[1])
        ):
            raise HapticsError(
                "Expected priors (n_components,), means (n_components, n_features) and covariances "
                f"(n_components, n_features, n_features), got {priors.shape}, {means.shape}, "
                f"{covs.shape}"
            )
        if means.shape[1] <= n_features_in:
            raise HapticsError(
                f"Expected more than {n_features_in} features per mean, got {means.shape[1]}"
            )
        if not (
            np.all(np.isfinite(priors)) and np.all(np.isfinite(means)) and np.all(np.isfinite(covs))
        ):
            raise HapticsError("Expected finite mixture parameters, got NaN/Inf")
        if np.any(priors < 0) or not np.isclose(priors.sum(), 1.0, atol=1e-6):
            raise HapticsError(f"Expected non-negative priors summing to 1, got sum {priors.sum()}")
        est.priors_, est.means_, est.covariances_ = priors, means, covs
        est.n_components_ = k
        est.n_features_in_ = int(n_features_in)
        est.n_outputs_ = means.shape[1] - int(n_features_in)
        if state_range is None:
            est.state_range_ = np.tile([-np.inf, np.inf], (n_features_in, 1))
        else:
            est.state_range_ = np.asarray(state_range, dtype=np.float64).reshape(n_features_in, 2)
        est.bic_ = None
        est.selection_counts_ = est.selection_scores_ = None
        est.converged_ = True
        try:
            est._prep = _prepare(priors, means, covs, int(n_features_in))
        except np.linalg.LinAlgError as exc:
            raise HapticsError(
                f"Expected positive definite state covariances in the mixture: {exc}"
            ) from exc
        return est

    # -- prediction -----------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "_prep"):
            raise NotFittedError(
                "This GaussianMixtureRegression is not fitted yet; call fit(states, forces) first"
            )

    def in_range(self, states: ArrayLike) -> NDArray[np.bool_]:
        """Whether each state lies inside the fitted range, shape (n_samples,)."""
        self._check_fitted()
        X = _as_inputs(states, self.n_features_in_)
        lo, hi = self.state_range_[:, 0], self.state_range_[:, 1]
        return np.all((lo <= X) & (hi >= X), axis=1)

    def predict(
        self, states: ArrayLike, return_cov: bool = False
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Conditional mean force (and covariance) at each state.

        Parameters
        ----------
        states : array-like, shape (n_samples,) or (n_samples, n_in)
        return_cov : bool

        Returns
        -------
        mean : ndarray, shape (n_samples, n_out)
        cov : ndarray, shape (n_samples, n_out, n_out)
            Only when ``return_cov``.
        """
        self._check_fitted()
        if self.n_features_in_ == 1 and np.ndim(states) == 0 and self.out_of_range == "clamp":
            return self._predict_one(float(states), return_cov)
        X = _as_inputs(states, self.n_features_in_)
        _check_finite(X, "states")
        outside = None
        if self.out_of_range != "extrapolate":
            lo, hi = self.state_range_[:, 0], self.state_range_[:, 1]
            if self.out_of_range == "clamp":
                X = np.clip(X, lo, hi)
            else:
                outside = np.any((lo > X) | (hi < X), axis=1)
                if self.out_of_range == "raise" and outside.any():
                    i = int(np.flatnonzero(outside)[0])
                    raise HapticsError(
                        f"Expected states inside the demonstrated range "
                        f"{self.state_range_.tolist()}, "
                        f"got {X[i].tolist()} (sample {i}); pass out_of_range='clamp' to clamp"
                    )
        mean, cov, _ = gmr_predict(self._prep, X, return_cov, self.covariance_type)
        if outside is not None and outside.any():
            mean[outside] = np.nan
            if cov is not None:
                cov[outside] = np.nan
        return (mean, cov) if return_cov else mean

    def _predict_one(self, x: float, return_cov: bool):
        """Fast path of :meth:`predict` for one scalar state (clamped): same numbers, less numpy
        call overhead (a control loop queries one state per step)."""
        if not math.isfinite(x):
            raise HapticsError(f"Expected a finite state, got {x!r}")
        fast = self.__dict__.get("_fast")
        if fast is None:
            p = self._prep
            n_out = p["mu_f"].shape[1]
            fast = self._fast = (
                p["mu_s"][:, 0].copy(),
                p["S_ss_inv"][:, 0, 0].copy(),
                p["log_w"].copy(),
                p["mu_f"],
                p["A"][:, :, 0].copy(),
                p["cond_cov"].reshape(len(p["log_w"]), n_out * n_out),
                float(self.state_range_[0, 0]),
                float(self.state_range_[0, 1]),
            )
        mu_s, inv_var, log_w, mu_f, A, cc, lo, hi = fast
        x = min(max(x, lo), hi)
        d = x - mu_s
        log_p = log_w - 0.5 * d * d * inv_var
        beta = np.exp(log_p - log_p.max())
        beta /= beta.sum()
        f_l = mu_f + A * d[:, None]
        mean = beta @ f_l
        if not return_cov:
            return mean[None]
        n_out = len(mean)
        if self.covariance_type == "paper":
            cov = ((beta * beta) @ cc).reshape(n_out, n_out)
        else:
            cov = (beta @ cc).reshape(n_out, n_out) + (f_l.T * beta) @ f_l - np.outer(mean, mean)
        return mean[None], cov[None]

    def responsibilities(self, states: ArrayLike) -> NDArray[np.float64]:
        """beta_l(s) of every component, shape (n_samples, n_components)."""
        self._check_fitted()
        X = _as_inputs(states, self.n_features_in_)
        return gmr_predict(self._prep, X, False)[2]

    def score(self, states: ArrayLike, forces: ArrayLike) -> float:
        """Coefficient of determination R^2 of the mean prediction (scikit-learn regressor)."""
        Y = np.asarray(forces, dtype=np.float64).reshape(len(_as_inputs(states)), -1)
        P = self.predict(states)
        ss_res = float(((Y - P) ** 2).sum())
        ss_tot = float(((Y - Y.mean(axis=0)) ** 2).sum())
        return 1.0 - ss_res / ss_tot if ss_tot > 0 else 0.0
