"""Statistical error of a time average of a correlated series (numpy only, pure functions).

A noisy run reports time averages (the tangent correlation over the second half of a run, a
mean amplitude); consecutive samples are correlated, so the naive ``std / sqrt(n)`` is too
small by ``sqrt(2 tau_int)`` (``tau_int`` in samples). Two estimators of the standard error of
the mean, which agree within their own errors on long series:

- :func:`blocking` (Flyvbjerg and Petersen, J. Chem. Phys. 91 (1989) 461): average neighbouring
  pairs again and again; the naive variance of the mean of the blocked series grows with the
  block size ``m`` until the blocks are longer than the correlation time, then stays flat (its
  bias falls like ``tau_int / m``, its scatter grows like ``sqrt(m / n)``). The level is chosen
  by the criterion of Lee, Needs and Towler (Phys. Rev. E 83 (2011) 066706; pyblock's): the
  smallest ``m`` with ``m^3 > 2 n (2 tau_int(m))^2``, ``2 tau_int(m)`` the ratio of the blocked
  variance of the mean to the naive one, which balances the two. Odd lengths drop the last
  sample of a level. (Jonsson's automatic chi^2 test, Phys. Rev. E 98 (2018) 043304, was tried
  first: on AR(1) at ``phi = 0.9``, ``n = 8192``, it stops at blocks of 32 and gives 0.76 of
  the exact variance of the mean, against 0.95 for this criterion.)
- :func:`integrated_autocorrelation_time` (Sokal's automatic window, Madras and Sokal,
  J. Stat. Phys. 50 (1988) 109): ``tau_int = 1/2 + sum_{t=1}^{W} rho(t)`` with the smallest
  window ``W >= c tau_int(W)`` (``c = 5``), the autocorrelation from the FFT; the variance of
  the mean is ``2 tau_int s^2 / n`` and ``n_eff = n / (2 tau_int)``.

:func:`standard_error` returns both in one :class:`MeanError` (the blocking one by default).
The tests check them against an AR(1) process ``x_t = phi x_{t-1} + e_t``, whose variance of
the mean of ``n`` samples is known exactly (:func:`ar1_variance_of_mean`).
"""
import math
from dataclasses import dataclass

import numpy as np

#: Sokal's window constant: the window is the smallest W with W >= C tau_int(W).
SOKAL_WINDOW = 5.0
#: Fewest blocks of a level that the fallback of ``blocking`` trusts.
MIN_BLOCKS = 8
#: Fewest samples for an error estimate (a shorter series gives NaN).
MIN_SAMPLES = 4
#: Fewest samples a run reports a time average from (``observables.thermal_summary``): the
#: blocking error needs a level of ``MIN_BLOCKS`` blocks of at least 4 samples; a shorter
#: window gives NaN for every average (the summary says "too few samples").
MIN_AVERAGE_SAMPLES = 32


@dataclass(frozen=True)
class MeanError:
    """The mean of a series and its standard error with the correlation accounted for.

    Attributes
    ----------
    mean : float
    stderr : float
        Standard error of ``mean`` (same units as the series).
    tau_int : float
        Integrated autocorrelation time in samples (``1/2`` for white noise); multiply by the
        sampling interval for a time.
    n : int
        Samples used.
    n_eff : float
        Effective number of independent samples, ``n (s / (sqrt(n) stderr))^2``
        (``n / (2 tau_int)``).
    method : str
        ``blocking`` or ``autocorrelation``.
    reliable : bool
        Blocking: a plateau was found below the top level (the series is several correlation
        times long); autocorrelation: the window condition was met with ``n >= 50 tau_int``.
        False: ``stderr`` is a lower bound; run longer.
    """

    mean: float
    stderr: float
    tau_int: float
    n: int
    n_eff: float
    method: str
    reliable: bool


def _series(x):
    x = np.asarray(x, dtype=float).ravel()
    if not np.all(np.isfinite(x)):
        raise ValueError("the series holds NaN or inf")
    return x


def blocking_levels(x):
    """``(n_k, variance of the mean s_k^2 / n_k, its standard error)`` at every blocking level
    ``k = 0, 1, ...`` (blocks of ``2^k`` samples) with at least two blocks; ``s_k^2`` with
    ``n_k - 1`` in the denominator. The plateau of the middle column is the variance of the
    mean (Flyvbjerg and Petersen's figure)."""
    x = _series(x)
    out = []
    while x.size >= 2:
        n = x.size
        var_mean = float(x.var(ddof=1)) / n
        out.append((n, var_mean, var_mean * math.sqrt(2.0 / (n - 1))))
        x = 0.5 * (x[0:n - 1:2] + x[1:n:2])
    return out


def blocking(x) -> MeanError:
    """Standard error of the mean of ``x`` by blocking (module docstring): the first level
    whose block size ``m = 2^k`` satisfies ``m^3 > 2 n (sigma_k^2 / sigma_0^2)^2``. A series
    shorter than ``MIN_SAMPLES`` gives NaN; an all-equal series its value with error 0, as
    does one whose chosen level has all blocks equal (a series constant to round-off). The level must hold at least ``MIN_BLOCKS``
    blocks (so the series must be about ``64 tau_int`` long); where none does, the largest
    estimate of those levels, a lower bound, with ``reliable = False``."""
    x = _series(x)
    n0 = x.size
    mean = float(x.mean()) if n0 else math.nan
    if n0 < MIN_SAMPLES:
        return MeanError(mean, math.nan, math.nan, n0, math.nan, "blocking", False)
    if np.all(x == x[0]):  # all equal: the mean is the value, exactly, with no error
        return MeanError(float(x[0]), 0.0, 0.5, n0, float(n0), "blocking", True)
    levels = blocking_levels(x)
    naive = levels[0][1]
    if naive <= 0:  # a constant series
        return MeanError(mean, 0.0, 0.5, n0, float(n0), "blocking", True)
    chosen, reliable = None, False
    for k, (n_k, var_mean, _) in enumerate(levels):
        if n_k < MIN_BLOCKS:
            break
        if (2 ** k) ** 3 > 2 * n0 * (var_mean / naive) ** 2:
            chosen, reliable = var_mean, True
            break
    if chosen is None:
        chosen = max(v for n, v, _ in levels if n >= MIN_BLOCKS or n == n0)
    if chosen <= 0:
        # the blocks of that level are all equal (a series constant to round-off, or one
        # whose neighbours cancel exactly): the variance of the mean is zero, not 0/0
        return MeanError(mean, 0.0, 0.0, n0, math.inf, "blocking", reliable)
    return MeanError(mean, math.sqrt(chosen), 0.5 * chosen / naive, n0, n0 * naive / chosen,
                     "blocking", reliable)


def autocorrelation(x, max_lag=None) -> np.ndarray:
    """Normalised autocorrelation ``rho(t)``, ``t = 0 .. max_lag`` (default ``n - 1``), of the
    mean-subtracted series, by FFT (biased estimator, denominator ``n``)."""
    x = _series(x)
    n = x.size
    d = x - x.mean()
    size = 1 << (2 * n - 1).bit_length()
    f = np.fft.rfft(d, size)
    acov = np.fft.irfft(f * np.conj(f), size)[:n] / n
    if acov[0] <= 0:
        rho = np.zeros(n)
        rho[0] = 1.0
    else:
        rho = acov / acov[0]
    return rho if max_lag is None else rho[:max_lag + 1]


def integrated_autocorrelation_time(x, c=SOKAL_WINDOW):
    """``(tau_int, window, reliable)`` in samples by Sokal's automatic window (module
    docstring); ``reliable`` when the window condition is met and ``n >= 50 tau_int``."""
    rho = autocorrelation(x)
    n = rho.size
    tau = 0.5 + np.cumsum(rho[1:])  # tau[W - 1] = 1/2 + sum_{t=1}^{W} rho(t)
    windows = np.arange(1, n)
    met = np.flatnonzero(windows >= c * tau)
    if met.size == 0:
        return float(max(tau[-1], 0.5)) if n > 1 else 0.5, n - 1, False
    W = int(windows[met[0]])
    value = float(max(tau[met[0]], 0.5))
    return value, W, bool(n >= 50 * value)


def standard_error(x, method="blocking") -> MeanError:
    """Mean and standard error of the time average of ``x`` (samples at equal intervals):
    ``method`` ``blocking`` (default) or ``autocorrelation`` (module docstring)."""
    if method == "blocking":
        return blocking(x)
    if method != "autocorrelation":
        raise ValueError(f"method must be blocking or autocorrelation, got {method!r}")
    x = _series(x)
    n = x.size
    mean = float(x.mean()) if n else math.nan
    if n < MIN_SAMPLES:
        return MeanError(mean, math.nan, math.nan, n, math.nan, "autocorrelation", False)
    tau, _, reliable = integrated_autocorrelation_time(x)
    var = float(x.var(ddof=1))
    return MeanError(mean, math.sqrt(2.0 * tau * var / n), tau, n, n / (2.0 * tau),
                     "autocorrelation", reliable)


def ar1_variance_of_mean(phi: float, variance: float, n: int) -> float:
    """Exact variance of the mean of ``n`` consecutive samples of a stationary AR(1) process
    ``x_t = phi x_{t-1} + e_t`` with stationary variance ``variance``:
    ``(variance / n^2) [n + 2 sum_{k=1}^{n-1} (n - k) phi^k]``, in closed form."""
    if phi == 1.0:
        return variance
    s = n * phi / (1 - phi) - phi * (1 - phi ** n) / (1 - phi) ** 2  # sum (n-k) phi^k
    return variance / n ** 2 * (n + 2 * s)


def ar1_tau_int(phi: float) -> float:
    """Integrated autocorrelation time of AR(1) in samples: ``(1 + phi) / (2 (1 - phi))``."""
    return (1.0 + phi) / (2.0 * (1.0 - phi))
