"""Standard error of a time average (simulation/statistics.py) against AR(1), whose variance of
the mean is known exactly: x_t = phi x_{t-1} + e_t, stationary variance 1 / (1 - phi^2)."""
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from filsed_mpi.simulation import statistics as st

#: Independent series per check and their length (2^14: blocks up to 4096 samples).
SERIES, LENGTH = 200, 2 ** 14


def ar1(phi, size, seed):
    """``size = (series, n)`` stationary AR(1) samples with unit innovations."""
    rng = np.random.default_rng(seed)
    variance = 1.0 / (1.0 - phi * phi)
    start = rng.normal(scale=math.sqrt(variance), size=size[0])
    return lfilter([1.0], [1.0, -phi], rng.normal(size=size), axis=1,
                   zi=(phi * start)[:, None])[0], variance


def test_exact_variance_of_the_ar1_mean_is_the_double_sum():
    for phi, n in ((0.0, 7), (0.3, 10), (0.9, 1000), (0.99, 37), (-0.5, 20)):
        brute = (n + 2 * sum((n - k) * phi ** k for k in range(1, n))) / n ** 2
        assert st.ar1_variance_of_mean(phi, 1.0, n) == pytest.approx(brute, rel=1e-12)
    assert st.ar1_variance_of_mean(0.9, 1.0, 10 ** 6) * 10 ** 6 == pytest.approx(
        2 * st.ar1_tau_int(0.9) * 1.0, rel=1e-3)  # long series: 2 tau_int var / n


def test_every_blocking_level_has_its_exact_expectation():
    """At a fixed block size m the estimate's expectation is exact:
    E[s_m^2 / n_m] = (Var(block mean) - Var(mean)) / (n_m - 1) (sample variance identity)."""
    phi = 0.9
    x, variance = ar1(phi, (SERIES, LENGTH), seed=11)
    levels = [st.blocking_levels(xi) for xi in x]
    total = st.ar1_variance_of_mean(phi, variance, LENGTH)
    for k in (0, 3, 6, 9):
        m = 2 ** k
        n_k = levels[0][k][0]
        estimates = np.array([lv[k][1] for lv in levels])
        expected = (st.ar1_variance_of_mean(phi, variance, m) - total) / (n_k - 1)
        error = estimates.std(ddof=1) / math.sqrt(SERIES)
        assert abs(estimates.mean() - expected) < 4 * error, (k, estimates.mean(), expected)
    # the bias is real at small blocks: level 0 (naive) is 2 tau_int = 19 times too small
    assert levels[0][0][1] < total / 5


@pytest.mark.parametrize("phi", [0.0, 0.5, 0.9])
@pytest.mark.parametrize("method", ["blocking", "autocorrelation"])
def test_standard_error_of_the_mean_matches_ar1(phi, method):
    """The estimated variance of the mean, averaged over independent series, is the exact one
    within 10% (blocking's residual bias ~ tau_int / m at the chosen block size m; measured
    0.95 at phi = 0.9, n = 8192), the 95% intervals cover the true mean (0) in 95 +- 4.5% of
    the series, and tau_int is the exact (1 + phi) / (2 (1 - phi)) within 10%."""
    x, variance = ar1(phi, (SERIES, LENGTH), seed=int(100 * phi) + len(method))
    exact = st.ar1_variance_of_mean(phi, variance, LENGTH)
    results = [st.standard_error(xi, method) for xi in x]
    se = np.array([r.stderr for r in results])
    means = np.array([r.mean for r in results])
    assert all(r.reliable and r.n == LENGTH for r in results)
    assert np.mean(se ** 2) / exact == pytest.approx(1.0, abs=0.10)
    coverage = np.mean(np.abs(means) < 1.96 * se)
    assert abs(coverage - 0.95) < 3 * math.sqrt(0.95 * 0.05 / SERIES)
    tau = np.mean([r.tau_int for r in results])
    assert tau == pytest.approx(st.ar1_tau_int(phi), rel=0.10)
    n_eff = np.mean([r.n_eff for r in results])
    assert n_eff == pytest.approx(LENGTH / (2 * st.ar1_tau_int(phi)), rel=0.15)


def test_the_naive_error_fails_the_same_coverage_check():
    """What the correlation time buys: std / sqrt(n) covers the mean of phi = 0.9 in about a
    third of the series only (its interval is sqrt(19) = 4.4 times too narrow)."""
    x, _ = ar1(0.9, (SERIES, LENGTH), seed=5)
    naive = x.std(axis=1, ddof=1) / math.sqrt(LENGTH)
    assert np.mean(np.abs(x.mean(axis=1)) < 1.96 * naive) < 0.5


@pytest.mark.parametrize("x", [np.full(37, 1.0 / 3.0), np.full(100, 0.54614354),
                               np.tile([1.0, 3.0, 3.0, 1.0], 64)])
def test_all_equal_and_round_off_constant_series_give_their_mean_with_error_zero(x):
    """An all-equal series whose float mean is not its value (naive variance ~1e-34, then a
    blocked level with variance 0: was a ZeroDivisionError, the crash of issue 21 with free
    draining's constant ``D_kirkwood``), and one whose pairs cancel exactly (all blocks of
    level 1 equal): the mean, error 0."""
    result = st.blocking(x)
    assert result.stderr == 0.0
    assert result.mean == (x[0] if np.all(x == x[0]) else pytest.approx(x.mean()))


def test_short_constant_and_bad_series():
    assert math.isnan(st.standard_error([1.0, 2.0]).stderr)
    assert st.standard_error(np.ones(100)).stderr == 0.0
    r = st.standard_error(np.ones(100), "autocorrelation")
    assert r.stderr == 0.0 and r.tau_int == 0.5
    with pytest.raises(ValueError, match="NaN"):
        st.standard_error([1.0, np.nan, 2.0, 3.0])
    with pytest.raises(ValueError, match="method"):
        st.standard_error(np.ones(10), "jackknife")
    # too short for its correlation: a random walk is flagged unreliable
    walk = np.cumsum(np.random.default_rng(0).normal(size=256))
    assert not st.standard_error(walk).reliable
    assert not st.standard_error(walk, "autocorrelation").reliable
