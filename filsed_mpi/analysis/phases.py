"""Outcomes of the collinear pair (scene III, docs/model.md §5-6) and the threshold ``B*(d)``.

Two pure pieces, no files, no MPI:

- ``classify_pair`` turns one scene-III trajectory (time series of docs/model.md §6) into one
  of ``approach``, ``separate``, ``collide``, ``unsteady`` or ``undecided``
  (``analysis.measure.classify_run`` applies it to a run; the report's phase diagram and the
  threshold search with ``CONVERGING``, rule 4' below);
- ``threshold_bracket`` / ``next_points`` / ``bisect_threshold`` (in ``analysis.bracket``,
  re-exported here) locate ``B*(d)``
  (docs/model.md §7: below it the pair tilts, rotates and approaches; above it the filaments
  separate) by bisection in ``log B``. The threshold driver (``sweep.threshold``) runs it in
  rounds: per ``d``, ``next_points(known, tol, n=ranks)`` proposes the ``B`` of the next round,
  one ordinary sweep, and the classified runs join ``known``; ``bisect_threshold`` is the
  serial form, one evaluation at a time.

Classification rule (``classify_pair``; thresholds in ``PhaseThresholds``)
---------------------------------------------------------------------------
Units: times in ``tau_c``, lengths in ``L``, velocities in ``L / tau_c``, angles in radians.
The rule looks at the *tail* of the run, the last ``tail_fraction`` (default 1/2) of its
duration, because every pair starts with a transient (at ``B = 1000, d = 0.5`` the centres of
mass first approach by 0.04 L, then separate for good). In order:

1. ``collide`` if the run's outcome flag is ``"collide"`` (it stopped at the first contact,
   docs/model.md §2) or, with ``contact_distance`` set, the closest-bead separation reached it.
2. ``undecided`` if the run ``failed`` or the tail holds fewer than ``min_tail_samples``
   (default 8) samples.
3. ``unsteady`` if, in the tail, any of these oscillates at least ``min_reversals`` (default 2)
   times, i.e. goes back and forth at least once:
   ``v_x`` changes sign (with a hysteresis band ``+-h_v``, ``h_v = max(velocity_tolerance =
   1e-3 L/tau_c, k * noise(v_x))``); the tilt of either filament turns (a turning point counts
   once the tilt has moved back by ``h_tilt = max(tilt_tolerance = 0.01 rad,
   k * noise(tilt))``); the centre-of-mass distance turns (band ``h_s =
   max(min_relative_change * mean, k * noise)``). ``k = oscillation_sigmas = 8``: white noise
   of a few hundred samples spans about 6 standard deviations, so noise alone never counts.
4. ``approach`` / ``separate`` from the drift of the centre-of-mass distance ``com_separation``
   in the tail: least-squares slope ``m``, with standard error from the series' noise;
   significant if ``|m| > trend_sigmas * se`` (``trend_sigmas = 3``) *and* the change over the
   tail ``|m| T_tail`` exceeds ``min_relative_change`` (0.5%) of the mean distance. ``m < 0``
   is ``approach``, ``m > 0`` ``separate``. If ``v_x`` is given, its tail mean must agree
   (``v_x > 0`` approaching, docs/model.md §6) or be within ``+-h_v`` of zero; a significant
   disagreement gives ``undecided``.
5. ``undecided`` otherwise (no significant drift: run longer).

4'. With ``fit_sigmas = k`` set (``CONVERGING``, ``k = 5``: the threshold search's rule),
   step 4 instead fits the tail of ``com_separation`` by least squares (``late_drift``) with a
   standard error from the residuals' scatter, inflated by ``sqrt(n / n_eff)`` for their
   lag-1 autocorrelation (``n_eff = 1`` for smooth residuals: the conservative limit), and
   calls the drift significant when ``|m| > k se``, with no floor on the change. Near ``B*``
   the late drift of a deterministic run is steady but small (``d = 1``, ``B = 245``:
   ``-5.5e-4 L/tau_c``, 0.0055 L over the tail, under the 0.5% floor of rule 4, yet thousands
   of standard errors), so this rule decides runs that rule 4 leaves ``undecided``; the
   oscillation test (3) and the ``v_x`` agreement still apply, and a run whose tail still
   curves enough to fake the slope stays ``undecided``. Monotone: the outcome is the sign of
   the slope or nothing.

Noise of a series is estimated from second differences, ``1.4826 median|Delta^2 s| / sqrt 6``,
which a smooth trajectory leaves near zero (so deterministic runs are judged by the
``min_relative_change`` and tolerance floors) and white noise of std ``sigma`` gives ``sigma``.
The trend uses the centres of mass, not the closest beads: the closest-bead distance also
changes when the filaments bend and rotate (at ``B = 1000`` it grows from 0.5 to 1.1 L while
the centres first approach).
"""
import logging
import math
from dataclasses import dataclass, field

import numpy as np

# the threshold search, re-exported here (``phases.threshold_bracket``, ``phases.LOW_SIDE``)
from .bracket import (HIGH_SIDE, LOW_SIDE, NonMonotoneError, ThresholdBracket,  # noqa: F401
                      bisect_threshold, next_points, threshold_bracket)

logger = logging.getLogger(__name__)

#: Outcomes of ``classify_pair``. ``undecided``: failed, too short, or no significant drift.
OUTCOMES = ("approach", "separate", "collide", "unsteady", "undecided")


@dataclass(frozen=True)
class PhaseThresholds:
    """Thresholds of ``classify_pair`` (module docstring). Units ``L``, ``tau_c``, rad."""

    tail_fraction: float = 0.5
    min_tail_samples: int = 8
    trend_sigmas: float = 3.0
    min_relative_change: float = 0.005
    velocity_tolerance: float = 1e-3
    tilt_tolerance: float = 0.01
    oscillation_sigmas: float = 8.0
    min_reversals: int = 2
    contact_distance: float | None = None
    #: None: rule 4 as documented (``trend_sigmas`` and the ``min_relative_change`` floor).
    #: A number ``k``: rule 4' (``late_drift``), the threshold search's rule: the sign of the
    #: fitted slope is significant when ``|m| > k * se_corr``; no floor on the change.
    fit_sigmas: float | None = None


#: The rule of the threshold search (``sweep.threshold``): rule 4' with ``k = 5``.
CONVERGING = PhaseThresholds(fit_sigmas=5.0)


@dataclass(frozen=True)
class PhaseClassification:
    """Outcome of one trajectory and the numbers the rule used.

    Attributes
    ----------
    outcome : str
        One of ``OUTCOMES``.
    reason : str
        One line: which rule decided.
    drift, drift_stderr : float
        Slope of ``com_separation`` in the tail and its standard error, ``L / tau_c``.
    change : float
        ``drift * T_tail``, in ``L``.
    noise : float
        Noise estimate of ``com_separation`` in the tail, ``L``.
    v_x_mean : float
        Tail mean of ``v_x`` (NaN if not given), ``L / tau_c``.
    reversals : dict
        Oscillation counts in the tail: ``v_x`` sign changes, tilt turning points per
        filament, ``com_separation`` turning points.
    tail : tuple of float
        ``(t_start, t_end)`` of the tail, ``tau_c``.
    """

    outcome: str
    reason: str
    drift: float = float("nan")
    drift_stderr: float = float("nan")
    change: float = float("nan")
    noise: float = float("nan")
    v_x_mean: float = float("nan")
    reversals: dict = field(default_factory=dict)
    tail: tuple = (float("nan"), float("nan"))


def noise_level(series) -> float:
    """Robust std of the white-noise part of a sampled series (from second differences)."""
    series = np.asarray(series, dtype=float)
    if series.size < 3:
        return 0.0
    second = np.diff(series, 2)
    return float(1.4826 * np.median(np.abs(second)) / math.sqrt(6.0))


def turning_points(series, band: float) -> int:
    """Number of turning points of ``series`` that reverse it by more than ``band``.

    A zigzag filter: a maximum (minimum) counts once the series has fallen (risen) by ``band``
    from it; the first move sets a direction and does not count.
    """
    series = np.asarray(series, dtype=float)
    if series.size < 2:
        return 0
    count, direction = 0, 0
    high = low = series[0]
    for value in series[1:]:
        if direction == 0:
            high, low = max(high, value), min(low, value)
            if value - low > band:
                direction, high = 1, value
            elif high - value > band:
                direction, low = -1, value
        elif direction > 0:
            if value > high:
                high = value
            elif high - value > band:
                count, direction, low = count + 1, -1, value
        else:
            if value < low:
                low = value
            elif value - low > band:
                count, direction, high = count + 1, 1, value
    return count


def sign_changes(series, band: float) -> int:
    """Sign changes of ``series`` with hysteresis: a new sign counts once beyond ``+-band``."""
    state, count = 0, 0
    for value in np.asarray(series, dtype=float):
        new = 1 if value > band else (-1 if value < -band else 0)
        if new and state and new != state:
            count += 1
        if new:
            state = new
    return count


def late_drift(t, series):
    """Least-squares slope of ``series`` against ``t`` and its standard error, with the
    correlation of the residuals accounted for.

    ``m`` is the ordinary least-squares slope, ``r`` the residuals, ``sigma`` their rms
    (``n - 2`` degrees of freedom), ``rho`` their lag-1 autocorrelation (clipped to
    ``[0, 1)``), ``n_eff = n (1 - rho) / (1 + rho)`` clipped to ``[1, n]`` (AR(1) effective
    sample size) and ``se = sigma / sqrt(Sxx) * sqrt(n / n_eff)``. White residuals give the
    ordinary standard error; smooth, systematic residuals (a curving trajectory, rho -> 1) give
    ``n_eff = 1``, the conservative limit ``sigma sqrt(n / Sxx) ~ sqrt(12) sigma / T``: a slope
    counts only when it exceeds what the curvature of the window could fake.

    Returns ``(m, se, n_eff)``; ``se = 0`` for an exactly linear series.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(series, dtype=float)
    n = t.size
    if n < 3:
        return float("nan"), float("inf"), float(n)
    centred = t - t.mean()
    sxx = float(centred @ centred)
    slope = float(centred @ (y - y.mean()) / sxx)
    resid = y - y.mean() - slope * centred
    ss = float(resid @ resid)
    sigma = math.sqrt(ss / (n - 2))
    rho = float(resid[1:] @ resid[:-1] / ss) if ss > 0 else 0.0
    rho = min(max(rho, 0.0), 1.0 - 1e-12)
    n_eff = min(max(n * (1.0 - rho) / (1.0 + rho), 1.0), float(n))
    return slope, sigma / math.sqrt(sxx) * math.sqrt(n / n_eff), n_eff


def classify_pair(t, com_separation, separation=None, tilt=None, v_x=None,
                  run_outcome="completed", thresholds=PhaseThresholds()):
    """Classify a scene-III trajectory by the rule of the module docstring.

    Parameters
    ----------
    t : array_like, (n,)
        Sample times, ``tau_c``, increasing.
    com_separation : array_like, (n,)
        Distance of the centres of mass, ``L``.
    separation : array_like, (n,), optional
        Closest beads of different filaments, ``L`` (used for the contact test).
    tilt : array_like, (n,) or (n, 2), optional
        Tilt of each filament, rad (docs/model.md §6, ``simulation.observables.tilt_angle``).
    v_x : array_like, (n,), optional
        Relative axial velocity, ``L / tau_c``, positive when approaching.
    run_outcome : str
        The run's flag (``simulation.solver.OUTCOMES``): ``completed``, ``collide``, ``failed``,
        ``stopped``.
    thresholds : PhaseThresholds

    Returns
    -------
    PhaseClassification
    """
    th = thresholds
    t = np.asarray(t, dtype=float)
    s = np.asarray(com_separation, dtype=float)
    if t.shape != s.shape or t.ndim != 1:
        raise ValueError("t and com_separation must be 1-d arrays of one length")
    if run_outcome == "collide":
        return PhaseClassification("collide", "the run stopped at the first contact")
    if th.contact_distance is not None and separation is not None:
        closest = np.asarray(separation, dtype=float)
        if closest.size and np.nanmin(closest) <= th.contact_distance:
            return PhaseClassification(
                "collide", f"closest beads reached {np.nanmin(closest):.4g} L "
                f"<= contact distance {th.contact_distance:.4g} L")
    if run_outcome == "failed":
        return PhaseClassification("undecided", "the run failed; trajectory not classified")
    if t.size == 0:
        return PhaseClassification("undecided", "empty trajectory")
    t_start = t[-1] - th.tail_fraction * (t[-1] - t[0])
    tail = t >= t_start
    n_tail = int(tail.sum())
    tail_span = (float(t[tail][0]), float(t[-1]))
    if n_tail < th.min_tail_samples:
        return PhaseClassification(
            "undecided", f"tail holds {n_tail} samples < {th.min_tail_samples}", tail=tail_span)
    tt, st = t[tail], s[tail]

    # oscillations
    reversals = {}
    noise_s = noise_level(st)
    band_s = max(th.min_relative_change * float(np.mean(st)), th.oscillation_sigmas * noise_s)
    reversals["com_separation"] = turning_points(st, band_s)
    band_v = th.velocity_tolerance
    v_mean = float("nan")
    if v_x is not None:
        vt = np.asarray(v_x, dtype=float)[tail]
        band_v = max(th.velocity_tolerance, th.oscillation_sigmas * noise_level(vt))
        reversals["v_x"] = sign_changes(vt, band_v)
        v_mean = float(np.mean(vt))
    if tilt is not None:
        tilts = np.asarray(tilt, dtype=float)
        tilts = tilts.reshape(len(t), -1)[tail]
        for k in range(tilts.shape[1]):
            band_t = max(th.tilt_tolerance, th.oscillation_sigmas * noise_level(tilts[:, k]))
            reversals[f"tilt_{k + 1}"] = turning_points(tilts[:, k], band_t)
    oscillating = [name for name, n in reversals.items() if n >= th.min_reversals]

    # drift of the centre-of-mass distance
    centred = tt - tt.mean()
    sxx = float(centred @ centred)
    drift = float(centred @ (st - st.mean()) / sxx)
    drift_se = noise_s / math.sqrt(sxx)
    change = drift * (tt[-1] - tt[0])
    numbers = dict(drift=drift, drift_stderr=drift_se, change=change, noise=noise_s,
                   v_x_mean=v_mean, reversals=reversals, tail=tail_span)
    if oscillating:
        detail = ", ".join(f"{name} {reversals[name]}x" for name in oscillating)
        return PhaseClassification("unsteady", f"oscillation in the tail: {detail}", **numbers)
    if th.fit_sigmas is None:
        significant = (abs(drift) > th.trend_sigmas * drift_se
                       and abs(change) > th.min_relative_change * float(np.mean(st)))
    else:  # rule 4': the late-time slope, significant against its correlated residuals
        drift, drift_se, _ = late_drift(tt, st)
        change = drift * (tt[-1] - tt[0])
        numbers.update(drift=drift, drift_stderr=drift_se, change=change)
        significant = abs(drift) > th.fit_sigmas * drift_se
    if not significant:
        return PhaseClassification(
            "undecided", f"no significant drift: change {change:+.3g} L over the tail "
            f"(noise {noise_s:.2g} L)", **numbers)
    outcome = "approach" if drift < 0 else "separate"
    if v_x is not None and abs(v_mean) > band_v and (v_mean > 0) != (drift < 0):
        return PhaseClassification(
            "undecided", f"com distance drifts {drift:+.3g} L/tau_c but mean v_x is "
            f"{v_mean:+.3g} L/tau_c", **numbers)
    return PhaseClassification(
        outcome, f"com distance drifts {drift:+.3g} L/tau_c ({change:+.3g} L over the tail, "
        f"{abs(drift) / drift_se if drift_se > 0 else math.inf:.3g} sigma)", **numbers)


# ---------------------------------------------------------------------------------------------
# threshold B*(d) by bisection in log B
