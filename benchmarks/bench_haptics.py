"""Speed of the haptics core (paper section 2.3): GMR queries, DTW, GMM fit with BIC selection.

Run:  .venv/bin/python benchmarks/bench_haptics.py [--repeats 7]

Prints one table; every time is the median of ``--repeats`` runs, and each row's ratio is to the
anchor measured in the same run (the gmr package for GMR, dtaidistance's own call and the numpy
dynamic programme for DTW). Goals (issue 4): a single GMR query with covariance <= 50 us and >= 12x
faster than gmr's ``GMM.condition(...).to_mvn()``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _median_time(fn, repeats: int, inner: int = 1) -> float:
    fn()  # warm up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def _fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:9.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:9.2f} ms"
    return f"{seconds:9.2f} s "


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    R = args.repeats

    from artimodel.haptics.alignment import dtw_path, dtw_reference
    from artimodel.haptics.gmr import GaussianMixtureRegression
    from artimodel.haptics.policy import fit_force_policy
    from artimodel.haptics.synthetic import door_mechanism, synthetic_demonstrations

    rows: list[tuple[str, float, str, float | None]] = []

    # a fitted mixture like a door's opening phase: (state, fx, fy, fz)
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 1.2, 600)
    f = np.column_stack([10 * np.sin(3 * s), 5 * np.cos(2 * s), 2 * s]) + rng.normal(
        0, 0.2, (600, 3)
    )
    est = GaussianMixtureRegression(n_components=8, random_state=0).fit(s, f)
    q1 = np.array([0.5])
    qs = rng.uniform(0.0, 1.2, 1000)

    try:
        import gmr

        oracle = gmr.GMM(
            n_components=est.n_components_,
            priors=est.priors_,
            means=est.means_,
            covariances=est.covariances_,
        )
        t_gmr1 = _median_time(lambda: oracle.condition([0], q1).to_mvn(), R, inner=50)
        t_gmr_batch = _median_time(lambda: oracle.predict([0], qs[:, None]), R, inner=3)
    except ImportError:  # pragma: no cover - dev dependency
        oracle = None
        t_gmr1 = t_gmr_batch = float("nan")

    t1 = _median_time(lambda: est.predict(q1, return_cov=True), R, inner=500)
    rows.append(("GMR single query + cov (K=8)", t1, "gmr condition().to_mvn()", t_gmr1))
    t1m = _median_time(lambda: est.predict(q1), R, inner=500)
    rows.append(("GMR single query, mean only", t1m, "gmr condition().to_mvn()", t_gmr1))
    tb = _median_time(lambda: est.predict(qs, return_cov=True), R, inner=5)
    rows.append(("GMR 1000 queries + cov", tb, "gmr predict (mean only)", t_gmr_batch))
    tbm = _median_time(lambda: est.predict(qs), R, inner=5)
    rows.append(("GMR 1000 queries, mean only", tbm, "gmr predict (mean only)", t_gmr_batch))

    # DTW of two 2000 x 3 series
    from dtaidistance import dtw_ndim

    a = np.cumsum(rng.normal(size=(2000, 3)), axis=0)
    b = np.cumsum(rng.normal(size=(2000, 3)), axis=0)
    t_ours = _median_time(lambda: dtw_path(a, b), R)
    t_dtai = _median_time(lambda: dtw_ndim.warping_path(a, b, use_c=True, include_distance=True), R)
    t_ref = _median_time(lambda: dtw_reference(a, b), max(1, R // 3))
    rows.append(("DTW 2 x 2000 x 3 (dtw_path, C)", t_ours, "dtaidistance warping_path", t_dtai))
    rows.append(("DTW 2 x 2000 x 3 (dtw_path, C)", t_ours, "numpy reference DP", t_ref))
    t_py = _median_time(
        lambda: dtw_ndim.warping_path(a[:400], b[:400], use_c=False, include_distance=True), 1
    )
    t_c400 = _median_time(lambda: dtw_path(a[:400], b[:400]), R)
    rows.append(("DTW 2 x 400 x 3 (dtw_path, C)", t_c400, "dtaidistance use_c=False", t_py))

    # GMM fits
    t_fit = _median_time(
        lambda: GaussianMixtureRegression(max_components=12, random_state=0).fit(s, f),
        max(1, R // 2),
    )
    rows.append(("GMM fit, BIC over 1..12, 600 pts", t_fit, "", None))
    order = np.argsort(s)  # Cp estimates the noise from consecutive samples: in state order
    t_cp = _median_time(
        lambda: GaussianMixtureRegression(max_components=40, selection="cp", random_state=0).fit(
            s[order], f[order]
        ),
        max(1, R // 2),
    )
    rows.append(("GMM fit, Cp over 1..40, 600 pts", t_cp, "BIC over 1..12", t_fit))
    mech = door_mechanism()
    demos, _ = synthetic_demonstrations(mech, n_demos=3, seed=0)
    n = sum(d.n_samples for d in demos)
    r3 = max(1, R // 3)
    t_bic = _median_time(
        lambda: fit_force_policy(mech.joint, demos, selection="bic", max_components=12), r3
    )
    rows.append((f"fit_force_policy BIC<=12, {n} samples", t_bic, "", None))
    t_pol = _median_time(lambda: fit_force_policy(mech.joint, demos), r3)
    rows.append((f"fit_force_policy Cp<=40, {n} samples", t_pol, "BIC<=12 (former default)", t_bic))
    t_v = _median_time(lambda: fit_force_policy(mech.joint, demos, velocity_input=True), r3)
    rows.append(("fit_force_policy f(s,v), Cp<=40", t_v, "BIC<=12 f(s)", t_bic))
    t_a = _median_time(
        lambda: fit_force_policy(mech.joint, demos, velocity_input=True, acceleration_input=True),
        r3,
    )
    rows.append(("fit_force_policy f(s,v,a), Cp<=40", t_a, "BIC<=12 f(s)", t_bic))

    print(f"{'benchmark':<40} {'time':>12}   {'anchor':<28} {'anchor time':>12} {'speed-up':>9}")
    # (speed-up < 1: slower than the anchor)
    print("-" * 108)
    for name, t, anchor, ta in rows:
        if ta is None:
            print(f"{name:<40} {_fmt(t)}   {'':<28} {'':>12} {'':>9}")
        else:
            print(f"{name:<40} {_fmt(t)}   {anchor:<28} {_fmt(ta)} {ta / t:8.1f}x")
    print(f"\nmedian of {R} repeats; goals: single query + cov <= 50 us and >= 12x gmr")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
