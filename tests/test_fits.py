"""Power-law fits (filsed_mpi.analysis.fits) on synthetic data whose exponent is known."""
import math

import numpy as np
import pytest
from scipy import stats

from filsed_mpi.analysis.deviation import deviation, fit_deviation
from filsed_mpi.analysis.fits import FitError, asymptotic_window, fit_power_law


def noisy_power_law(x, exponent, sigma, rng, prefactor=2.0):
    """``C x^p`` times log-normal noise of relative size ``sigma``."""
    return prefactor * x**exponent * np.exp(sigma * rng.standard_normal(x.size))


@pytest.mark.parametrize("exponent", [-3.0, -2.0, -1.0, -0.5, 1.0])
def test_recovers_known_exponent_with_multiplicative_noise(exponent):
    rng = np.random.default_rng(7)
    x = np.geomspace(0.2, 5.0, 12)
    fit = fit_power_law(x, noisy_power_law(x, exponent, 0.05, rng), expected=exponent)
    # noise 5% over a decade and a half: se ~ 0.01
    assert abs(fit.exponent - exponent) < 4 * fit.stderr
    assert fit.stderr < 0.03
    assert fit.n_points == 12 and fit.window_accepted
    assert fit.ci95[0] < fit.ci68[0] < fit.exponent < fit.ci68[1] < fit.ci95[1]
    assert fit.expected_in_ci95
    assert fit.prefactor == pytest.approx(2.0, rel=0.1)
    assert fit.sign == 1


def test_exact_power_law_is_exact_and_sign_is_reported():
    x = np.geomspace(1.0, 10.0, 6)
    fit = fit_power_law(x, -0.3 * x**-2)
    assert fit.exponent == pytest.approx(-2.0, abs=1e-12)
    assert fit.sign == -1
    assert fit.prefactor == pytest.approx(0.3, rel=1e-12)
    np.testing.assert_allclose(fit.predict(x), -0.3 * x**-2, rtol=1e-12)


def coverage(n_points, sigma, replicates, known_errors=False, exponent=-3.0):
    rng = np.random.default_rng(2024 + n_points)
    x = np.geomspace(0.2, 5.0, n_points)
    hits95 = hits68 = 0
    for replicate in range(replicates):
        y = noisy_power_law(x, exponent, sigma, rng)
        fit = fit_power_law(x, y, yerr=sigma * np.abs(y) if known_errors else None,
                            n_bootstrap=1000, rng=replicate)
        hits95 += fit.ci95[0] <= exponent <= fit.ci95[1]
        hits68 += fit.ci68[0] <= exponent <= fit.ci68[1]
    return hits95 / replicates, hits68 / replicates


@pytest.mark.parametrize("n_points, known_errors", [(6, False), (12, False), (8, True)])
def test_intervals_are_honest_over_many_datasets(n_points, known_errors):
    # 200 replicates: the hit count of a true 95% interval is Binomial(200, 0.95), standard
    # deviation sqrt(200 * 0.95 * 0.05) = 3.1 hits = 1.5%; [0.90, 0.99] is about -3.2 / +2.6
    # sigma, so an honest interval fails this test with probability < 1%. For 68%:
    # sd = 3.3%, accepted band [0.58, 0.80] (+-3.6 sigma is loose; the hull is a bit wide).
    p95, p68 = coverage(n_points, 0.05, 200, known_errors)
    assert 0.90 <= p95 <= 0.99, p95
    assert 0.58 <= p68 <= 0.80, p68


def test_window_ignores_a_faster_decaying_correction_at_small_x():
    rng = np.random.default_rng(3)
    x = np.geomspace(0.05, 10.0, 24)
    # y = x^-3 (1 + (0.3/x)^3): the correction is 100% at x = 0.3 and 3% at x = 1
    y = x**-3 * (1.0 + (0.3 / x) ** 3) * np.exp(0.02 * rng.standard_normal(x.size))
    naive = fit_power_law(x, y, window=(0.0, np.inf))
    assert not naive.ci95[0] <= -3.0 <= naive.ci95[1]  # the correction biases the full fit
    fit = fit_power_law(x, y, expected=-3.0)
    assert fit.window[0] >= 0.3
    assert fit.window[1] == pytest.approx(10.0)
    assert fit.expected_in_ci95
    assert fit.n_points >= 8


def test_window_ignores_a_saturation_at_small_x():
    rng = np.random.default_rng(4)
    x = np.geomspace(0.05, 20.0, 26)
    # saturates to 1 below x ~ 1, falls as x^-2 above with a correction ~ x^-4
    y = (1.0 + x**4) ** -0.5 * np.exp(0.01 * rng.standard_normal(x.size))
    fit = fit_power_law(x, y, expected=-2.0)
    assert fit.window[0] >= 1.0
    assert fit.expected_in_ci95
    assert fit.n_points >= 8


def test_slow_correction_bias_stays_at_the_noise_level():
    # 1 / (1 + x^2): the correction decays only as x^-2 against 1% noise. Where it drops below
    # what the curvature test resolves it still biases the slope by ~ the statistical error:
    # the known limit of any window rule (docs/model.md §7 laws are tested with their own windows)
    rng = np.random.default_rng(4)
    x = np.geomspace(0.05, 20.0, 26)
    y = 1.0 / (1.0 + x**2) * np.exp(0.01 * rng.standard_normal(x.size))
    fit = fit_power_law(x, y, expected=-2.0)
    assert fit.window[0] >= 1.0
    assert abs(fit.exponent + 2.0) < 0.05
    assert abs(fit.exponent + 2.0) < 4 * fit.stderr


def test_law_stated_at_small_x_uses_the_small_end():
    # A ~ B for small B, saturating at large B (docs/model.md §7, single filament)
    rng = np.random.default_rng(5)
    B = np.geomspace(1.0, 1000.0, 25)
    A = 0.01 * B / (1.0 + (B / 100.0) ** 2) ** 0.5 * np.exp(0.01 * rng.standard_normal(B.size))
    fit = fit_power_law(B, A, asymptote="small", expected=1.0)
    assert fit.window[0] == pytest.approx(1.0)
    assert fit.window[1] <= 60.0
    assert fit.expected_in_ci95


def test_known_errors_sharpen_the_window_on_nearly_deterministic_data():
    # simulation data: scatter 1e-4 (the runs' own error estimate); correction 1e-3 at x=1
    rng = np.random.default_rng(6)
    x = np.geomspace(0.1, 10.0, 20)
    exact = x**-1 * (1.0 + 1e-3 * x**-2)
    y = exact * (1 + 1e-4 * rng.standard_normal(x.size))
    fit = fit_power_law(x, y, yerr=1e-4 * np.abs(y), expected=-1.0)
    assert fit.window[0] >= 0.3
    assert abs(fit.exponent + 1.0) < 5 * fit.stderr


def test_deviation_from_isolated_filament_and_its_sign():
    # v = v0 (1 + 0.4 / d) above v0; A = A0 (1 - 0.2 d^-3) below A0 (docs/model.md §7, scene I)
    rng = np.random.default_rng(8)
    d = np.geomspace(0.5, 8.0, 12)
    v0, A0 = 1.5, 0.3
    v = v0 * (1.0 + 0.4 / d * np.exp(0.02 * rng.standard_normal(d.size)))
    A = A0 * (1.0 - 0.2 * d**-3 * np.exp(0.02 * rng.standard_normal(d.size)))
    fit_v = fit_deviation(d, v, v0, expected=-1.0)
    fit_A = fit_deviation(d, A, A0, expected=-3.0)
    assert fit_v.sign == 1 and fit_A.sign == -1
    assert abs(fit_v.exponent + 1.0) < 5 * fit_v.stderr
    assert abs(fit_A.exponent + 3.0) < 5 * fit_A.stderr
    assert fit_v.prefactor == pytest.approx(0.4, rel=0.1)
    dev, err = deviation([2.0, 3.0], 2.0, yerr=[0.1, 0.1])
    np.testing.assert_allclose(dev, [0.0, 0.5])
    np.testing.assert_allclose(err, [0.05, 0.05])


def test_sign_change_limits_the_candidate_window():
    # a deviation that changes sign at small d is not a power law there
    d = np.geomspace(0.2, 10.0, 15)
    y = d**-2 - 2.0 * d**-3 * (d < 0.5)
    fit = fit_power_law(d, y)
    assert fit.sign == 1
    assert fit.window[0] >= 0.5
    assert fit.n_usable == np.count_nonzero(y > 0)


def test_too_few_points_raise_a_clear_error():
    with pytest.raises(FitError, match="at least 4 usable points"):
        fit_power_law([1.0, 2.0, 3.0], [1.0, 0.5, 0.3])
    with pytest.raises(FitError, match="got 3"):
        # five points, two of them unusable (NaN from failed runs)
        fit_power_law([1.0, 2.0, 3.0, 4.0, 5.0], [1.0, np.nan, 0.3, np.nan, 0.2])
    with pytest.raises(FitError, match="x > 0"):
        fit_power_law([0.0, 1.0, 2.0, 3.0], [1.0, 1.0, 1.0, 1.0])
    with pytest.raises(FitError, match="y != 0"):
        fit_power_law([1.0, 2.0, 3.0, 4.0], [1.0, 0.0, 1.0, 1.0])
    with pytest.raises(FitError, match="window"):
        fit_power_law(np.arange(1.0, 10.0), np.arange(1.0, 10.0), window=(1.0, 2.5))
    with pytest.raises(ValueError, match="min_points"):
        asymptotic_window([1, 2, 3, 4], [1, 2, 3, 4], min_points=3)


def test_row_for_a_table_has_no_arrays_and_is_deterministic():
    rng = np.random.default_rng(9)
    x = np.geomspace(1.0, 10.0, 8)
    y = noisy_power_law(x, -1.0, 0.05, rng)
    first, second = fit_power_law(x, y, expected=-1.0), fit_power_law(x, y, expected=-1.0)
    row = first.as_dict()
    assert "mask" not in row and row["exponent"] == second.exponent
    assert row["ci95"] == second.ci95
    assert math.isfinite(row["z_expected"])
    assert first.label().startswith("p = -1.0") or first.label().startswith("p = -0.9")


def test_regression_intervals_are_student_t_or_normal_and_the_window_test_is_a_t_test():
    """Without errors: Student t with n - 2 degrees of freedom around the slope, and the
    curvature test is a two-sided t test with n - 3; with known errors: normal quantiles."""
    rng = np.random.default_rng(11)
    x = np.geomspace(1.0, 10.0, 7)
    y = noisy_power_law(x, -2.0, 0.05, rng)
    fit = fit_power_law(x, y, window=(0.0, np.inf), n_bootstrap=0)
    for interval, level in ((fit.ci68_t, 0.6827), (fit.ci95_t, 0.95)):
        q = stats.t.ppf(0.5 + level / 2, x.size - 2)
        np.testing.assert_allclose(interval, (fit.exponent - q * fit.stderr,
                                              fit.exponent + q * fit.stderr), rtol=1e-12)
    u, v = np.log(x), np.log(y)
    X = np.column_stack([np.ones_like(u), u, (u - u.mean()) ** 2])
    coef, rss, *_ = np.linalg.lstsq(X, v, rcond=None)
    se_c = math.sqrt(rss[0] / (x.size - 3) * np.linalg.inv(X.T @ X)[2, 2])
    assert fit.curvature_pvalue == pytest.approx(2 * stats.t.sf(abs(coef[2]) / se_c, x.size - 3),
                                                 rel=1e-9)
    known = fit_power_law(x, y, yerr=0.05 * y, window=(0.0, np.inf), n_bootstrap=0)
    q = stats.norm.ppf(0.975)
    np.testing.assert_allclose(known.ci95_t, (known.exponent - q * known.stderr,
                                              known.exponent + q * known.stderr), rtol=1e-12)
