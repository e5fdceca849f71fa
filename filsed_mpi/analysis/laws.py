"""The paper's power laws and claims (docs/model.md §7) as two tables, their fits, verdicts.

- ``LAWS``: one ``Law`` row per power law ``quantity ~ x^p``: scene, observable, measurement
  (``measure.value_at``: ``final``, ``short``, ``tail``, ``turn``), abscissa, the paper's
  exponent, the end of ``x`` it is stated at. ``all_exponents`` fits every law the sweep covers,
  per ``B`` (``fits.fit_power_law`` / ``deviation.fit_deviation``, automatic asymptotic window), with
  the runs' Richardson error estimates as ``yerr`` (floored at ``REL_ERROR_FLOOR`` relative).
- ``CLAIMS`` (``analysis.claims``): one ``Claim`` row per claim of the paper, in its order: the text, what measures it
  (a ``LAWS`` key, or a function of the ``Evidence`` that returns a ``Finding``) and the rule
  that turns the finding into a verdict. ``claims`` judges them all; a claim without data says
  so (``Claim.no_data``), it is never left out.

Verdict rule of a law: *reproduced* when ``|p - p_paper| <= max(half-width of ci95,
|window_shift|, 0.1 |p_paper|)``; the simulations are deterministic, so statistical intervals
are tiny and the window shift (the exponent's change when one more pre-asymptotic point is
included) and a 10% allowance stand for the systematic error. Otherwise *contradicted*. Before
either: *out of the asymptotic range* when the fit window does not reach the law's regime
(``reaches_regime``): a law at large ``d`` needs the window's far end at ``d >= 3 L``
(``FAR_D``), one at small ``d`` its near end at ``d <= 0.5 L`` (``NEAR_D``), one at small ``B``
its near end at ``B <= 50`` (``SMALL_B``); such a fit tests the crossover, not the law, and is
neither verdict. A claim made of one law per ``B`` is *reproduced* (or *contradicted*, or out
of range) when every fitted ``B`` is, *partly reproduced* when they differ, *no fit* when none
could be fitted.

Scene III laws are stated in the gap ``d`` (docs/model.md §5); they are also fitted against the
centre distance ``d + L`` (``exponent_vs_centre_distance``), the distance a far field decays
with: on the window ``d = 3..8 L`` a law ``(d + L)^p`` has a local exponent ``p d / (d + L)``
in ``d``, about ``0.83 p``. Only the runs of the sweep itself (not the threshold rounds) enter
the fits, except the turning time of tilted filaments, which takes the tilted single runs of
every sweep in the tree (a tilt sweep run into ``DIR/tilt/``, say, next to the main one).
"""
import math
from dataclasses import dataclass

import numpy as np

from . import deviation, fits
from .measure import Runs, value_at

#: Smallest relative error passed to the fits as ``yerr``. The runs' Richardson estimates
#: measure the time-stepping error only (not the N = 30 discretisation) and fall to 1e-10
#: relative; weights spanning that range make the weighted normal equations singular. The
#: solver's default error budget (rtol 1e-4) is the floor.
REL_ERROR_FLOOR = 1e-4


@dataclass(frozen=True)
class Law:
    """One power law of docs/model.md §7: ``quantity ~ x^expected`` in ``scene``."""

    key: str
    scene: str
    quantity: str        # series name
    when: str            # measure.value_at: "final", "short", "tail" or "turn"
    x: str               # "B" or "d"
    expected: float
    asymptote: str = "large"
    deviation: bool = False
    pinned: bool = False
    pair_mean: bool = False
    tilted: bool = False     # tilted single-filament runs (else straight starts only)
    main_only: bool = True   # the sweep itself, not the sweeps nested in it
    ylabel: str = ""         # axis label of the figure (default plots.LABELS[quantity])
    text: str = ""
    regime: float | None = None  # bound of x of the asymptotic regime (None: regime_bound)


LAWS = (
    Law("A(B)", "single", "A", "final", "B", 1.0, "small", text="A ~ B for B < 50"),
    Law("t_turn(B)", "single", "tilt", "turn", "B", -1.0, "small", tilted=True,
        main_only=False, ylabel=r"$t_\mathrm{turn}$ [$\tau_c$]",
        text="tilted filament turns perpendicular in t_turn ~ 1/B"),
    Law("A/A0-1 (I)", "I", "A", "final", "d", -3.0, deviation=True, text="A - A0 ~ d^-3"),
    Law("v/v0-1 (I)", "I", "v", "final", "d", -1.0, deviation=True, text="v - v0 ~ d^-1"),
    Law("v_r (II)", "II", "v_r", "short", "d", -2.0, text="v_r ~ d^-2"),
    Law("v/v0-1 (II)", "II", "v", "short", "d", -1.0, deviation=True, pair_mean=True,
        text="v - v0 ~ d^-1"),
    Law("D (III)", "III", "D", "short", "d", -2.0, text="D ~ d^-2 (short times)"),
    Law("A/A0-1 (III)", "III", "A", "short", "d", -2.0, deviation=True,
        text="A - A0 ~ d^-2 (short times)"),
    Law("v_s/v0-1 (III)", "III", "v", "short", "d", -1.0, deviation=True,
        text="v_s - v0 ~ d^-1, nearly independent of B"),
    Law("omega far (III pinned)", "III", "omega", "short", "d", -2.0, pinned=True,
        text="omega ~ d^-2 far"),
    Law("omega near (III pinned)", "III", "omega", "short", "d", -0.5, "small", pinned=True,
        text="omega ~ d^-1/2 near"),
    Law("v_x (III)", "III", "v_x", "tail", "d", -1.0, text="v_x ~ d^-1 (long times)"),
)


# ---------------------------------------------------------------------------------------------
# exponents

def law_rows(runs: Runs, law, B=None):
    """The finished, usable runs ``law`` is measured on (at ``B``, if given)."""
    return runs.select(law.scene, pinned=law.pinned if law.scene != "single" else None,
                       B=B, main_only=law.main_only, tilted=law.tilted)


def law_points(runs, law, B=None):
    """``x, y, yerr`` (and the reference ``y0, y0err`` for deviations) of ``law`` at ``B``."""
    points = []
    for row in law_rows(runs, law, B):
        value, error = value_at(runs.series(row), law.quantity, law.when, law.pair_mean)
        if law.deviation:
            ref, ref_err = runs.reference(row, law.quantity, law.when)
        else:
            ref, ref_err = math.nan, math.nan
        points.append((float(row[law.x]), value, error, ref, ref_err))
    points.sort()
    return np.array(points, dtype=float).reshape(-1, 5)


def fit_law(runs, law, B=None, shift=0.0):
    """``(PowerLawFit or None, reason, points)`` for ``law`` at ``B``; ``shift`` is added to
    the abscissa (``shift = L`` fits scene III against the centre distance ``d + L``)."""
    points = law_points(runs, law, B)
    x, y, e, y0, e0 = points.T if points.size else (np.array([]),) * 5
    x = x + shift
    good = np.isfinite(x) & np.isfinite(y) & (np.isfinite(y0) if law.deviation else True)
    x, y, e, y0, e0 = x[good], y[good], e[good], y0[good], e0[good]
    yerr = (np.maximum(e, REL_ERROR_FLOOR * np.abs(y))
            if e.size and np.all(np.isfinite(e)) else None)
    if law.deviation and yerr is not None:
        e0 = np.maximum(np.where(np.isfinite(e0), e0, 0.0), REL_ERROR_FLOOR * np.abs(y0))
    try:
        if law.deviation:
            y0err = e0 if yerr is not None else None
            fit = deviation.fit_deviation(x, y, y0, yerr=yerr, reference_err=y0err,
                                     expected=law.expected, asymptote=law.asymptote)
        else:
            fit = fits.fit_power_law(x, y, yerr=yerr, expected=law.expected,
                                     asymptote=law.asymptote)
    except (fits.FitError, np.linalg.LinAlgError) as error:
        return None, str(error).split(";")[0], (x, y, e, y0, e0)
    return fit, "", (x, y, e, y0, e0)


#: Where each kind of law is asymptotic (module docstring, "out of the asymptotic range"):
#: far-field laws in d from d = 3 L (the corrections of a rod of length L are O(L^2/d^2), under
#: 10% there, theory.py), near-field ones up to d = 0.5 L, small-B laws up to B = 50 (the
#: paper's "B < 50").
FAR_D, NEAR_D, SMALL_B = 3.0, 0.5, 50.0
OUT_OF_RANGE = "out of the asymptotic range"


def regime_bound(law):
    """``law.regime``, or the default bound of its abscissa and asymptote (``FAR_D`` ...)."""
    if law.regime is not None:
        return law.regime
    if law.x == "d":
        return FAR_D if law.asymptote == "large" else NEAR_D
    return SMALL_B if law.asymptote == "small" else None


def reaches_regime(fit, law, shift=0.0):
    """Whether the fit window reaches the law's regime: for a law at large ``x`` the window's
    far end is at ``x >= bound``, at small ``x`` its near end at ``x <= bound`` (``shift`` is
    the abscissa's shift, as in ``fit_law``)."""
    bound = regime_bound(law)
    if bound is None or fit is None:
        return True
    if law.asymptote == "large":
        return fit.window[1] >= bound + shift
    return fit.window[0] <= bound + shift


def verdict(fit, expected, law=None, shift=0.0):
    """``reproduced`` / ``contradicted`` by the rule of the module docstring, or
    ``out of the asymptotic range`` when ``law`` is given and the window does not reach it."""
    if fit is None:
        return "no fit"
    if law is not None and not reaches_regime(fit, law, shift):
        return OUT_OF_RANGE
    half = 0.5 * (fit.ci95[1] - fit.ci95[0])
    shift = abs(fit.window_shift) if math.isfinite(fit.window_shift) else 0.0
    allowed = max(half, shift, 0.1 * abs(expected))
    return "reproduced" if abs(fit.exponent - expected) <= allowed else "contradicted"


def all_exponents(runs):
    """One row per law and ``B`` (scene ``single``: one row), with the fit object."""
    results = []
    for law in LAWS:
        if law.scene == "single":
            B_values = [None]
        else:
            B_values = sorted({float(r["B"]) for r in law_rows(runs, law)})
        for B in B_values:
            fit, reason, points = fit_law(runs, law, B)
            if fit is None and len(points[0]) == 0:
                continue
            centre = None
            if law.scene == "III" and law.x == "d" and fit is not None:
                # collinear rods: the gap d is not the distance the far field decays with;
                # the centres are d + L apart (L = 1 in the units of d)
                centre, _, _ = fit_law(runs, law, B, shift=1.0)
            results.append(dict(law=law, B=B, fit=fit, reason=reason, points=points,
                                verdict=verdict(fit, law.expected, law), centre_fit=centre))
    return results


def fmt(value, digits=3):
    """``value`` to ``digits`` significant digits; ``-`` for None and non-finite floats."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)
