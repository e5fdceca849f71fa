"""Power-law fits ``y = C x^p`` of gathered observables, with honest uncertainties.

The laws of docs/model.md §7 are asymptotic: ``A - A0 ~ d^-3`` and ``v - v0 ~ d^-1`` (scene I),
``v_r ~ d^-2`` (scene II), ``D ~ d^-2`` (scene III) hold at large ``d``; ``A ~ B`` holds at
small ``B`` (single filament). A fit therefore needs (i) a window, chosen by a rule and not by
hand, over which the data are in the asymptotic regime, and (ii) an uncertainty of the exponent
that covers the truth as often as it claims. Everything here is a pure function of arrays: no
files, no MPI, no global random state (the bootstrap draws from a seeded generator).

Window rule (``asymptotic_window``)
-----------------------------------
A power law is a straight line in ``(log x, log|y|)``. A correction
``y = C x^p (1 + c x^-q)`` bends that line with a curvature ``d^2 log y / d(log x)^2`` of order
``c q^2 x^-q``, which vanishes toward the asymptotic end; a saturation (``y`` levelling off at
small ``d``) bends it too. Equivalently, the local slope is constant only in the asymptotic
window. The rule:

1. sort by ``x``; the candidate windows are the *trailing* windows: the last ``k`` points on
   the asymptotic side (largest ``x`` for ``asymptote="large"``, smallest for ``"small"``),
   ``k = min_points, ..., n``, restricted to the trailing run of points whose ``y`` has one
   sign (a magnitude that changes sign is not a power law);
2. on each window fit ``log|y| = a + p u + c (u - u_mean)^2`` with ``u = log x`` (weighted by
   ``1 / sigma_log^2`` if errors are given) and test ``c = 0`` against the fit's own
   uncertainty: two-sided t test (Student, ``k - 3`` degrees of freedom, residual variance) or
   z test (when ``yerr`` is given, known variance; then also a chi-square goodness-of-fit test
   of the straight line), at level ``alpha`` (default 0.05);
3. the window is the *largest* trailing window that passes. If none passes, the smallest
   (``min_points``) trailing window is used and ``FitResult.window_accepted`` is false.

Why this rule: the test measures "constant local slope within its uncertainty" with the full
window's statistics instead of noisy pairwise slopes, so noise alone does not shrink the window
(a true power law keeps all its points with probability about ``1 - alpha``), while a systematic
bend is rejected once it exceeds the noise; taking the largest passing window minimises the
variance among windows that show no bias. Limit: a correction that decays slowly (relative
size ``x^-2`` against 1% scatter, say) can pass the test where it still biases the exponent by
about one standard error; ``window_shift`` and a comparison with ``ci95`` show it. On
noise-free data (deterministic simulations) any bend is significant and the rule falls back to
the trailing windows where the bend is below round-off or to the smallest window: then compare
``exponent`` with ``window_shift`` (the change of the exponent when one more pre-asymptotic
point is included), which measures the systematic error the regression cannot see.

Uncertainty
-----------
``stderr``: ordinary (or weighted) least-squares standard error of the slope on the window.
``ci68_bootstrap`` / ``ci95_bootstrap``: bootstrap-t on the window. Without ``yerr``, a
studentised residual bootstrap: residuals rescaled by ``1 / sqrt(1 - h_ii)`` (leverage),
resampled, refitted; with ``yerr``, a parametric bootstrap with the given errors (inflated by
the Birge ratio if the scatter is larger). The interval is ``p - t*_{hi} se, p - t*_{lo} se``
from the replicates' ``t* = (p* - p) / se*``. ``ci68_t`` / ``ci95_t``: the regression's
Student-t (or, with ``yerr``, normal) intervals. The reported ``ci68`` / ``ci95`` are the hull
of the two: the residual bootstrap alone undercovers on few points (95% intervals covered the
truth in about 92% of cases with 5-8 points), the t interval alone assumes Gaussian scatter.
``tests/test_fits.py`` measures the coverage. The window is held fixed in the bootstrap:
intervals are conditional on the window.
"""
import logging
import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import stats

logger = logging.getLogger(__name__)

#: Smallest number of points a fit accepts: the curvature test needs one degree of freedom.
MIN_POINTS = 4


class FitError(ValueError):
    """The data cannot be fitted (too few usable points, non-positive x, zeros in y)."""


@dataclass(frozen=True)
class PowerLawFit:
    """Result of ``fit_power_law``: ``|y| = prefactor * x^exponent`` on ``window``.

    Attributes
    ----------
    exponent, stderr : float
        Fitted exponent ``p`` and its least-squares standard error (with ``yerr``: from the
        given errors, times the Birge ratio ``sqrt(chi2 / dof)`` when that exceeds 1).
    ci68, ci95 : tuple of float
        Reported 68% and 95% intervals of ``p``: the hull of the bootstrap and t intervals.
    ci68_bootstrap, ci95_bootstrap : tuple of float
        Bootstrap-t intervals (module docstring).
    ci68_t, ci95_t : tuple of float
        Regression intervals ``p -+ q se`` (Student t with ``n - 2`` degrees of freedom, or
        normal with known errors).
    prefactor : float
        ``C`` (positive; the sign is in ``sign``), in the units of ``y`` over ``x^p``.
    log_prefactor_stderr : float
        Standard error of ``ln C``.
    sign : int
        Sign of ``y`` on the window (+1 or -1): the law is ``y = sign * C x^p``.
    window : tuple of float
        ``(x_min, x_max)`` of the points used.
    n_points : int
        Points in the window.
    n_usable : int
        Usable (finite, one-signed trailing) points the window was chosen from.
    mask : numpy.ndarray of bool
        Over the input order: which points were used.
    window_accepted : bool
        False if no trailing window passed the straight-line test (see module docstring).
    curvature_pvalue : float
        p value of the curvature test on the chosen window.
    window_shift : float
        ``p`` on the window extended by its next pre-asymptotic point minus ``p``; NaN if the
        window already holds every usable point. A systematic-error indicator.
    residual_std : float
        Standard deviation of the log residuals (``ln |y|``), i.e. the relative scatter.
    reduced_chi2 : float
        Only with ``yerr``; NaN otherwise.
    expected : float or None
        Exponent to compare with (e.g. the paper's, docs/model.md §7).
    asymptote : str
        ``"large"`` or ``"small"``: which end of ``x`` the law is stated at.
    n_bootstrap : int
    """

    exponent: float
    stderr: float
    ci68: tuple
    ci95: tuple
    ci68_bootstrap: tuple
    ci95_bootstrap: tuple
    ci68_t: tuple
    ci95_t: tuple
    prefactor: float
    log_prefactor_stderr: float
    sign: int
    window: tuple
    n_points: int
    n_usable: int
    mask: np.ndarray = field(repr=False)
    window_accepted: bool = True
    curvature_pvalue: float = float("nan")
    window_shift: float = float("nan")
    residual_std: float = float("nan")
    reduced_chi2: float = float("nan")
    expected: float | None = None
    asymptote: str = "large"
    n_bootstrap: int = 0

    def predict(self, x):
        """``sign * C * x^p`` (the fitted law) at ``x``."""
        return self.sign * self.prefactor * np.asarray(x, dtype=float) ** self.exponent

    @property
    def z_expected(self) -> float:
        """``(p - expected) / stderr``; NaN without ``expected``."""
        if self.expected is None or not self.stderr > 0:
            return float("nan")
        return (self.exponent - self.expected) / self.stderr

    @property
    def expected_in_ci95(self) -> bool | None:
        """Whether ``expected`` lies in the 95% interval; None without ``expected``."""
        if self.expected is None:
            return None
        return bool(self.ci95[0] <= self.expected <= self.ci95[1])

    def label(self, digits: int = 2) -> str:
        """Legend text: ``p = -2.98 ± 0.05`` (standard error), for ``plots``."""
        return f"p = {self.exponent:.{digits}f} \u00b1 {self.stderr:.{digits}f}"

    def as_dict(self) -> dict:
        """Plain row for a results table (no arrays)."""
        row = asdict(self)
        row.pop("mask")
        row["z_expected"] = self.z_expected
        row["expected_in_ci95"] = self.expected_in_ci95
        return row


# ---------------------------------------------------------------------------------------------
# weighted linear regression in log-log

def _design(u: np.ndarray, quadratic: bool) -> np.ndarray:
    columns = [np.ones_like(u), u]
    if quadratic:
        columns.append((u - u.mean()) ** 2)
    return np.column_stack(columns)


def _wls(u, v, w, quadratic=False):
    """Weighted least squares of ``v`` on ``[1, u, (u - mean)^2]``.

    Returns coefficients, their covariance for unit-variance weights (``(X^T W X)^-1``), the
    weighted residual sum of squares and the leverages.
    """
    X = _design(u, quadratic)
    sw = np.sqrt(w)
    Xw = X * sw[:, None]
    vw = v * sw
    coef, *_ = np.linalg.lstsq(Xw, vw, rcond=None)
    cov = np.linalg.inv(Xw.T @ Xw)
    residual = vw - Xw @ coef
    leverage = np.einsum("ij,jk,ik->i", Xw, cov, Xw)
    return coef, cov, float(residual @ residual), leverage


def _curvature_test(u, v, w, known_sigma: bool) -> float:
    """p value of ``c = 0`` in ``v = a + p u + c (u - mean)^2`` (and, with known errors, of the
    straight line's chi-square); the smaller of the two (both must pass)."""
    k = len(u)
    coef, cov, rss, _ = _wls(u, v, w, quadratic=True)
    if known_sigma:
        p_curv = 2.0 * float(stats.norm.sf(abs(coef[2]) / math.sqrt(cov[2, 2])))
        _, _, rss_line, _ = _wls(u, v, w)
        p_chi2 = float(stats.chi2.sf(rss_line, k - 2))
        return min(p_curv, p_chi2)
    dof = k - 3
    variance = rss / dof
    if variance <= 0.0:
        # an exact parabola or line: curved iff the coefficient is not round-off
        scale = max(1.0, float(np.abs(v).max()))
        return 1.0 if abs(coef[2]) <= 1e-12 * scale else 0.0
    return 2.0 * float(stats.t.sf(abs(coef[2]) / math.sqrt(variance * cov[2, 2]), dof))


# ---------------------------------------------------------------------------------------------

def _prepare(x, y, yerr):
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if x.shape != y.shape:
        raise FitError(f"x and y differ in length ({x.size} vs {y.size})")
    if yerr is not None:
        yerr = np.broadcast_to(np.asarray(yerr, dtype=float), y.shape).ravel()
    finite = np.isfinite(x) & np.isfinite(y)
    if yerr is not None:
        finite &= np.isfinite(yerr)
    if np.any(x[finite] <= 0.0):
        raise FitError("power-law fit needs x > 0")
    if np.any(y[finite] == 0.0):
        raise FitError("power-law fit needs y != 0 (log of zero); drop or offset those points")
    if yerr is not None and np.any(yerr[finite] <= 0.0):
        raise FitError("yerr must be positive")
    return x, y, yerr, finite


def asymptotic_window(x, y, *, yerr=None, asymptote="large", min_points=MIN_POINTS,
                      alpha=0.05):
    """Indices (into ``x``) of the asymptotic window, by the rule of the module docstring.

    Parameters
    ----------
    x, y : array_like
        Data, any order; non-finite points are ignored; ``x > 0``, ``y != 0``.
    yerr : array_like, optional
        Absolute standard errors of ``y``; then the tests use known variances.
    asymptote : {"large", "small"}
        End of ``x`` at which the law holds (large ``d``; small ``B`` for ``A ~ B``).
    min_points : int
        Smallest window (at least ``MIN_POINTS = 4``).
    alpha : float
        Level of the straight-line tests.

    Returns
    -------
    indices : numpy.ndarray of int
        The window's points, in increasing ``x``.
    accepted : bool
        Whether the window passed the test (else it is the ``min_points`` fallback).
    pvalue : float
        p value of the test on the returned window.
    candidates : numpy.ndarray of int
        The usable points, ordered from the asymptotic end inward (for ``window_shift``).

    Raises
    ------
    FitError
        Fewer than ``min_points`` usable points.
    """
    if asymptote not in ("large", "small"):
        raise ValueError(f"asymptote must be 'large' or 'small', not {asymptote!r}")
    if min_points < MIN_POINTS:
        raise ValueError(f"min_points must be at least {MIN_POINTS} (curvature test)")
    x, y, yerr, finite = _prepare(x, y, yerr)
    order = np.flatnonzero(finite)[np.argsort(x[finite], kind="stable")]
    if asymptote == "large":
        order = order[::-1]
    # trailing run of one sign, from the asymptotic end inward
    signs = np.sign(y[order])
    if order.size:
        change = np.flatnonzero(signs != signs[0])
        if change.size:
            order = order[:change[0]]
    if order.size < min_points:
        raise FitError(f"power-law fit needs at least {min_points} usable points "
                       f"(finite, x > 0, one sign of y at the {asymptote}-x end); "
                       f"got {order.size}")
    u_all = np.log(x)
    v_all = np.log(np.abs(y))
    w_all = np.ones_like(x) if yerr is None else (np.abs(y) / yerr) ** 2
    best, best_p = None, float("nan")
    for k in range(order.size, min_points - 1, -1):
        idx = order[:k]
        p = _curvature_test(u_all[idx], v_all[idx], w_all[idx], yerr is not None)
        if p > alpha:
            best, best_p = idx, p
            break
    accepted = best is not None
    if not accepted:
        best = order[:min_points]
        best_p = _curvature_test(u_all[best], v_all[best], w_all[best], yerr is not None)
    return np.sort(best), accepted, best_p, order


def _line_fit(u, v, w, known_sigma):
    """Slope, intercept, their standard errors, residual std and reduced chi^2."""
    k = len(u)
    coef, cov, rss, leverage = _wls(u, v, w)
    if known_sigma:
        # Birge ratio: errors that understate the scatter are inflated, never deflated
        reduced_chi2 = rss / (k - 2)
        scale = max(1.0, reduced_chi2)
    else:
        scale = rss / (k - 2)
        reduced_chi2 = float("nan")
    return coef, np.sqrt(np.diag(cov) * scale), leverage, reduced_chi2


def _bootstrap_t(u, v, w, known_sigma, n_bootstrap, rng):
    """Bootstrap replicates ``t* = (p* - p) / se*`` of the slope on a fixed window.

    Unknown variances: studentised residual bootstrap (weighted residuals rescaled by
    ``1 / sqrt(1 - h_ii)``, centred, resampled with replacement). Known variances: parametric
    bootstrap, Gaussian errors of the given size, inflated by the Birge ratio
    ``max(1, sqrt(chi2 / dof))`` when the scatter exceeds them.
    """
    k = len(u)
    coef, cov, rss, leverage = _wls(u, v, w)
    sw = np.sqrt(w)
    fitted = coef[0] + coef[1] * u
    if known_sigma:
        birge = max(1.0, math.sqrt(rss / (k - 2)))
        draws = birge * rng.standard_normal((n_bootstrap, k)) / sw
    else:
        r = (v - fitted) * sw / np.sqrt(np.clip(1.0 - leverage, 1e-12, None))
        r = r - r.mean()
        draws = r[rng.integers(0, k, size=(n_bootstrap, k))] / sw
    v_star = fitted + draws
    # closed-form weighted slope for every replicate
    W = w.sum()
    u_bar = (w * u).sum() / W
    du = u - u_bar
    Suu = (w * du * du).sum()
    v_bar = (v_star * w).sum(axis=1, keepdims=True) / W
    slope = ((v_star - v_bar) * (w * du)).sum(axis=1) / Suu
    intercept = v_bar[:, 0] - slope * u_bar
    resid = v_star - intercept[:, None] - slope[:, None] * u
    rss_star = (w * resid * resid).sum(axis=1)
    if known_sigma:
        se_star = np.full(n_bootstrap, math.sqrt(birge**2 / Suu))
    else:
        se_star = np.sqrt(rss_star / (k - 2) / Suu)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = (slope - coef[1]) / se_star
    return t_star[np.isfinite(t_star)]


def fit_power_law(x, y, *, yerr=None, expected=None, asymptote="large",
                  min_points=MIN_POINTS, window="auto", alpha=0.05, n_bootstrap=2000,
                  rng=0):
    """Fit ``y = sign * C x^p`` in log-log over the asymptotic window.

    Parameters
    ----------
    x, y : array_like
        Abscissa (``x > 0``, e.g. ``d`` in ``L`` or ``B``) and observable; the magnitude
        ``|y|`` is fitted, the sign reported. Non-finite points are ignored.
    yerr : array_like, optional
        Absolute standard errors of ``y`` (e.g. from the runs' error estimates). Enables the
        weighted fit with known variances.
    expected : float, optional
        Exponent to compare with (docs/model.md §7), carried into the result.
    asymptote : {"large", "small"}
        End of ``x`` at which the law is stated.
    min_points : int
        Smallest acceptable window (>= 4).
    window : "auto" or (x_lo, x_hi)
        ``"auto"``: the rule of the module docstring. A tuple fixes the window (inclusive),
        for checks; it still needs ``min_points`` points.
    alpha : float
        Level of the window tests.
    n_bootstrap : int
        Bootstrap replicates (0 disables; then the intervals are Student-t intervals).
    rng : int or numpy.random.Generator
        Seed or generator of the bootstrap; the default makes the function deterministic.

    Returns
    -------
    PowerLawFit

    Raises
    ------
    FitError
        Too few usable points, ``x <= 0`` or ``y == 0``.
    """
    x_arr, y_arr, yerr_arr, finite = _prepare(x, y, yerr)
    known = yerr_arr is not None
    if window == "auto":
        idx, accepted, pvalue, candidates = asymptotic_window(
            x_arr, y_arr, yerr=yerr_arr, asymptote=asymptote, min_points=min_points,
            alpha=alpha)
    else:
        lo, hi = window
        idx = np.flatnonzero(finite & (x_arr >= lo) & (x_arr <= hi))
        if idx.size < min_points:
            raise FitError(f"window {window} holds {idx.size} usable points; "
                           f"at least {min_points} needed")
        if np.unique(np.sign(y_arr[idx])).size > 1:
            raise FitError(f"y changes sign inside the window {window}")
        candidates = idx[np.argsort(x_arr[idx])]
        if asymptote == "large":
            candidates = candidates[::-1]
        accepted = True
        u_, v_ = np.log(x_arr[idx]), np.log(np.abs(y_arr[idx]))
        w_ = np.ones(idx.size) if not known else (np.abs(y_arr[idx]) / yerr_arr[idx]) ** 2
        pvalue = _curvature_test(u_, v_, w_, known)
    u = np.log(x_arr[idx])
    v = np.log(np.abs(y_arr[idx]))
    w = np.ones(idx.size) if not known else (np.abs(y_arr[idx]) / yerr_arr[idx]) ** 2
    if np.ptp(u) == 0.0:
        raise FitError("all x in the window are equal")
    k = idx.size
    coef, se, _, reduced_chi2 = _line_fit(u, v, w, known)
    slope, se_slope = float(coef[1]), float(se[1])
    residual_std = float(np.std(v - coef[0] - coef[1] * u, ddof=2))
    # quantiles of the regression intervals: normal with known errors, else Student t
    distribution = stats.norm() if known else stats.t(k - 2)
    intervals = {}
    for name, level in (("68", 0.6827), ("95", 0.95)):
        q = float(distribution.ppf(0.5 + level / 2))
        intervals["t" + name] = (slope - q * se_slope, slope + q * se_slope)
    if n_bootstrap > 0 and se_slope > 0.0:
        generator = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        t_star = _bootstrap_t(u, v, w, known, n_bootstrap, generator)
        for name, level in (("68", 0.6827), ("95", 0.95)):
            lo_q, hi_q = np.quantile(t_star, [0.5 - level / 2, 0.5 + level / 2])
            intervals["b" + name] = (slope - hi_q * se_slope, slope - lo_q * se_slope)
    else:
        intervals["b68"], intervals["b95"] = intervals["t68"], intervals["t95"]
    # the reported interval is the hull of both: the bootstrap guards against non-Gaussian
    # scatter, the t interval against the bootstrap's undercoverage on few points
    hull = {name: (min(intervals["b" + name][0], intervals["t" + name][0]),
                   max(intervals["b" + name][1], intervals["t" + name][1]))
            for name in ("68", "95")}
    # systematic indicator: include the next pre-asymptotic point
    shift = float("nan")
    position = np.flatnonzero(np.isin(candidates, idx))
    if window == "auto" and position.size and position.max() + 1 < candidates.size:
        wider = candidates[:position.max() + 2]
        uw, vw = np.log(x_arr[wider]), np.log(np.abs(y_arr[wider]))
        ww = np.ones(wider.size) if not known else (np.abs(y_arr[wider]) / yerr_arr[wider]) ** 2
        shift = float(_wls(uw, vw, ww)[0][1] - slope)
    mask = np.zeros(x_arr.size, dtype=bool)
    mask[idx] = True
    sign = int(np.sign(y_arr[idx][0]))
    return PowerLawFit(
        exponent=slope, stderr=se_slope, ci68=_floats(hull["68"]), ci95=_floats(hull["95"]),
        ci68_bootstrap=_floats(intervals["b68"]), ci95_bootstrap=_floats(intervals["b95"]),
        ci68_t=_floats(intervals["t68"]), ci95_t=_floats(intervals["t95"]),
        prefactor=float(np.exp(coef[0])), log_prefactor_stderr=float(se[0]), sign=sign,
        window=(float(x_arr[idx].min()), float(x_arr[idx].max())), n_points=int(k),
        n_usable=int(candidates.size), mask=mask, window_accepted=bool(accepted),
        curvature_pvalue=float(pvalue), window_shift=shift, residual_std=residual_std,
        reduced_chi2=float(reduced_chi2), expected=expected, asymptote=asymptote,
        n_bootstrap=int(n_bootstrap))


def _floats(pair):
    return tuple(float(value) for value in pair)
