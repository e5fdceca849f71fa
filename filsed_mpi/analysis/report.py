"""The paper, from one sweep directory: exponents, phase diagram, figures and ``report.md``.

``write_report(directory)`` (run by ``python -m filsed_mpi gather DIR`` after ``gather.gather``)
reads the results table of ``DIR`` and of every sweep directory nested in it (the threshold
rounds of ``threshold.py`` live in ``DIR/threshold/d*/round*/``), the time series of every
finished task (``DIR/tasks/NAME.h5``, ``results.py``), and writes into ``DIR``:

- ``exponents.csv``: one row per power law of MODEL.md 7 the data cover (``LAWS``) and per
  ``B``: fitted exponent, standard error, 95% interval, fit window, number of points, the
  paper's exponent, the verdict. Fits are ``fits.fit_power_law`` / ``fits.fit_deviation``
  (automatic asymptotic window), with the runs' Richardson error estimates as ``yerr``
  (floored at ``REL_ERROR_FLOOR`` relative).
- ``phase_diagram.csv``: every free (not pinned) scene-III run: ``d``, ``B``, outcome
  (``phases.classify_pair``, or ``failed`` for runs that failed numerically: their own category,
  never dropped), and per ``d`` the bracket of ``B*(d)`` (``phases.threshold_bracket``).
- ``figures/*.png`` and ``*.pdf`` (``plots.py``), and ``report.md`` with all of it, the list
  of missing (pending, unfinished) and failed tasks, and the claims of MODEL.md 7 with verdicts.

Measurements (units of MODEL.md 3; filament 1 unless said)
-----------------------------------------------------------
- *steady* (``final``): the last sample of the run; used for the single filament ``A(B)`` and
  scene I ``A(d)``, ``v(d)`` (scene I keeps its separation and reaches a steady state).
- *short time* (``short``): the series interpolated linearly at the fixed early time
  ``T_SHORT = 0.5 tau_c``. The runs start straight, so there is no inertial start-up (overdamped
  dynamics); ``T_SHORT`` is long enough for the shape to respond to the neighbour (``D``, ``A``
  have grown from zero) and short against the approach time (the pair has moved by a few per
  cent of ``d``). Scene III ``D``, ``A``, ``v_s``; scene II ``v_r`` and ``v`` (mean of both
  filaments); pinned scene III ``omega``. A run that ended before ``T_SHORT`` gives no point.
- *deviations* (``A/A0 - 1``, ``v/v0 - 1``): ``A0``, ``v0`` from the ``single`` run of the same
  sweep with the same ``B``, ``N`` and mobility, taken at the same time as the pair's value
  (the last sample for steady values, ``T_SHORT`` for short-time ones): the deviation then
  measures the neighbour alone, not the isolated filament's own transient.
- *long time* ``v_x``: mean of ``v_x`` over the tail (last half) of the run, the window
  ``phases.classify_pair`` judges the outcome on.

Verdict rule: a law is *reproduced* when ``|p - p_paper| <= max(half-width of ci95,
|window_shift|, 0.1 |p_paper|)``; the simulations are deterministic, so statistical intervals
are tiny and the window shift (the exponent's change when one more pre-asymptotic point is
included) and a 10% allowance stand for the systematic error. Otherwise *contradicted*.

Scene III laws are stated in the gap ``d`` (MODEL.md 5); they are also fitted against the
centre distance ``d + L`` (``exponent_vs_centre_distance``), the distance a far field decays
with: on the window ``d = 3..8 L`` a law ``(d + L)^p`` has a local exponent ``p d / (d + L)``
in ``d``, about ``0.83 p``. Only the runs of the sweep itself (not the threshold rounds) enter
the fits; the threshold rounds enter the phase diagram.
"""
import csv
import io
import logging
import math
import os
from dataclasses import dataclass

import h5py
import numpy as np

from . import fits, phases, plots
from ..store.atomic import write_text
from .table import gather

logger = logging.getLogger(__name__)

#: The fixed early time of short-time measurements, tau_c (module docstring).
T_SHORT = 0.5
#: Smallest relative error passed to the fits as ``yerr``. The runs' Richardson estimates
#: measure the time-stepping error only (not the N = 30 discretisation) and fall to 1e-10
#: relative; weights spanning that range make the weighted normal equations singular. The
#: solver's default error budget (rtol 1e-4) is the floor.
REL_ERROR_FLOOR = 1e-4
MISSING = ("pending", "unfinished")


@dataclass(frozen=True)
class Law:
    """One power law of MODEL.md 7: ``quantity ~ x^expected`` in ``scene``."""

    key: str
    scene: str
    quantity: str        # series name
    when: str            # "final", "short" or "tail"
    x: str               # "B" or "d"
    expected: float
    asymptote: str = "large"
    deviation: bool = False
    pinned: bool = False
    pair_mean: bool = False
    text: str = ""


LAWS = (
    Law("A(B)", "single", "A", "final", "B", 1.0, "small", text="A ~ B for B < 50"),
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
# reading

def sweep_directories(directory):
    """``directory`` and every sweep directory (holding ``sweep.json``) below it, sorted."""
    found = []
    for root, dirs, files in os.walk(directory):
        dirs[:] = sorted(d for d in dirs if d not in ("tasks", "checkpoints", "logs", "figures"))
        if "sweep.json" in files:
            found.append(root)
    return found


def collect(directory, write_table=True, recursive=True):
    """Rows of every task of ``directory`` and (``recursive``) its nested sweeps, each with
    ``_source`` (the sweep directory) and ``_path`` (its result file, or None)."""
    rows = []
    for sub in sweep_directories(directory) if recursive else [directory]:
        table = gather(sub, write=write_table and sub == directory)
        for row in table.rows:
            row = dict(row)
            path = os.path.join(sub, "tasks", f"{row['name']}.h5")
            row["_source"] = os.path.relpath(sub, directory)
            row["_path"] = path if os.path.exists(path) and row.get("outcome") not in MISSING \
                else None
            rows.append(row)
    return rows


def read_series(path):
    """``{name: array}`` of ``/timeseries`` and ``/errors`` (``NAME_error``) of a result."""
    out = {}
    with h5py.File(path, "r") as h5:
        for name in h5["timeseries"]:
            out[name] = h5["timeseries"][name][:]
        if "errors" in h5:
            for name in h5["errors"]:
                out[name] = h5["errors"][name][:]
    return out


def _pick(values, pair_mean):
    values = np.asarray(values, dtype=float)
    if values.ndim == 0:
        return float(values)
    return float(values.mean()) if pair_mean else float(values[0])


def value_at(series, name, when, pair_mean=False):
    """``(value, error)`` of series ``name`` by the measurement ``when`` (module docstring);
    NaN when the run does not cover it."""
    t = series["t"]
    y = series.get(name)
    e = series.get(f"{name}_error")
    if y is None or t.size == 0:
        return math.nan, math.nan
    if when == "final":
        return _pick(y[-1], pair_mean), (math.nan if e is None else _pick(e[-1], pair_mean))
    if when == "short":
        if t[-1] < T_SHORT:
            return math.nan, math.nan
        k = int(np.searchsorted(t, T_SHORT))
        if t[k] == T_SHORT:
            value, error = y[k], (None if e is None else e[k])
        else:
            w = (T_SHORT - t[k - 1]) / (t[k] - t[k - 1])
            value = (1 - w) * y[k - 1] + w * y[k]
            error = None if e is None else np.maximum(e[k - 1], e[k])
        return _pick(value, pair_mean), (math.nan if error is None else _pick(error, pair_mean))
    if when == "tail":
        tail = t >= t[-1] - 0.5 * (t[-1] - t[0])
        return (_pick(np.mean(y[tail], axis=0), pair_mean),
                math.nan if e is None else _pick(np.max(e[tail], axis=0), pair_mean))
    raise ValueError(f"unknown measurement {when!r}")


class Runs:
    """Finished runs with lazily read series."""

    def __init__(self, rows):
        self.rows = rows
        self._series = {}

    def series(self, row):
        if row["_path"] not in self._series:
            self._series[row["_path"]] = read_series(row["_path"])
        return self._series[row["_path"]]

    def select(self, scene, pinned=None, B=None, d=None, usable=True, main_only=False):
        out = []
        for row in self.rows:
            if row.get("scene") != scene or row["_path"] is None:
                continue
            if main_only and row["_source"] != ".":
                continue
            if usable and row.get("outcome") == "failed":
                continue
            if pinned is not None and bool(row.get("pin_separation")) != pinned:
                continue
            if B is not None and not _same(row.get("B"), B):
                continue
            if d is not None and not _same(row.get("d"), d):
                continue
            out.append(row)
        return out

    def reference(self, row, name, when):
        """The isolated filament's ``(value, error)`` for ``row`` (same B, N, mobility)."""
        for single in self.select("single", B=row["B"]):
            if single.get("N") == row.get("N") and single.get("mobility") == row.get("mobility"):
                return value_at(self.series(single), name, when)
        return math.nan, math.nan


def _same(a, b):
    return a is not None and b is not None and math.isclose(float(a), float(b), rel_tol=1e-9)


# ---------------------------------------------------------------------------------------------
# exponents

def law_points(runs, law, B=None):
    """``x, y, yerr`` (and the reference ``y0, y0err`` for deviations) of ``law`` at ``B``."""
    rows = runs.select(law.scene, pinned=law.pinned if law.scene != "single" else None,
                       B=B, main_only=True)
    points = []
    for row in rows:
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
            fit = fits.fit_deviation(x, y, y0, yerr=yerr, reference_err=y0err,
                                     expected=law.expected, asymptote=law.asymptote)
        else:
            fit = fits.fit_power_law(x, y, yerr=yerr, expected=law.expected,
                                     asymptote=law.asymptote)
    except (fits.FitError, np.linalg.LinAlgError) as error:
        return None, str(error).split(";")[0], (x, y, e, y0, e0)
    return fit, "", (x, y, e, y0, e0)


def verdict(fit, expected):
    """``reproduced`` / ``contradicted`` by the rule of the module docstring."""
    if fit is None:
        return "no fit"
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
            B_values = sorted({float(r["B"]) for r in runs.select(
                law.scene, pinned=law.pinned, main_only=True)})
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
                                verdict=verdict(fit, law.expected), centre_fit=centre))
    return results


EXPONENT_COLUMNS = ("scene", "B", "quantity", "measurement", "exponent", "stderr", "ci95_lo",
                    "ci95_hi", "window_lo", "window_hi", "n_points", "n_usable",
                    "window_accepted", "window_shift", "paper", "verdict",
                    "exponent_vs_centre_distance", "stderr_vs_centre_distance", "note")


def exponent_row(result):
    law, fit = result["law"], result["fit"]
    row = dict(scene=law.scene + (" pinned" if law.pinned else ""),
               B="all" if result["B"] is None else result["B"], quantity=law.key,
               measurement=law.when, paper=law.expected, verdict=result["verdict"],
               note=result["reason"])
    if fit is not None:
        row.update(exponent=fit.exponent, stderr=fit.stderr, ci95_lo=fit.ci95[0],
                   ci95_hi=fit.ci95[1], window_lo=fit.window[0], window_hi=fit.window[1],
                   n_points=fit.n_points, n_usable=fit.n_usable,
                   window_accepted=fit.window_accepted, window_shift=fit.window_shift)
        centre = result.get("centre_fit")
        if centre is not None:
            row.update(exponent_vs_centre_distance=centre.exponent,
                       stderr_vs_centre_distance=centre.stderr)
    else:
        row.update(n_usable=len(result["points"][0]))
    return row


def _csv(columns, rows):
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), restval="", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return buffer.getvalue()


# ---------------------------------------------------------------------------------------------
# phase diagram

def classify_run(runs, row):
    """Outcome of one free scene-III run: ``failed`` (numerical failure, its own category) or
    ``phases.classify_pair`` of its series."""
    if row.get("outcome") == "failed":
        return "failed", str(row.get("reason") or "")
    s = runs.series(row)
    result = phases.classify_pair(s["t"], s["com_separation"], separation=s.get("separation"),
                                  tilt=s.get("tilt"), v_x=s.get("v_x"),
                                  run_outcome=row.get("outcome"))
    return result.outcome, result.reason


def phase_points(runs, tol=0.1):
    """Rows ``(d, B, outcome, reason, source)`` and ``{d: ThresholdBracket}``."""
    points = []
    for row in runs.select("III", pinned=False, usable=False):
        outcome, reason = classify_run(runs, row)
        points.append(dict(d=float(row["d"]), B=float(row["B"]), outcome=outcome,
                           reason=reason, source=row["_source"], name=row["name"]))
    points.sort(key=lambda p: (p["d"], p["B"]))
    brackets = {}
    for d in sorted({round(p["d"], 9) for p in points}):
        known = [(p["B"], p["outcome"]) for p in points if math.isclose(p["d"], d)]
        try:
            brackets[d] = phases.threshold_bracket(known, tol)
        except ValueError as error:
            logger.warning("no bracket at d = %g: %s", d, error)
    return points, brackets


# ---------------------------------------------------------------------------------------------
# figures

def _slug(text):
    return "".join(c if c.isalnum() else "_" for c in text).strip("_").replace("__", "_")


def make_figures(runs, exponents, points, brackets, outdir):
    """Write every figure; returns ``{stem: (Figure, caption)}``."""
    figures = {}
    os.makedirs(outdir, exist_ok=True)

    def keep(stem, fig, caption):
        plots.save_figure(fig, os.path.join(outdir, stem))
        figures[stem] = (fig, caption)

    for result in exponents:
        law, fit = result["law"], result["fit"]
        x, y, e, y0, e0 = result["points"]
        if len(x) == 0:
            continue
        if law.deviation:
            yplot, eplot = fits.deviation(y, y0, yerr=e if np.all(np.isfinite(e)) else None)
        else:
            yplot, eplot = y, (e if np.all(np.isfinite(e)) else None)
        fit_plot = fit  # its mask is over these points, in this order
        if not np.any(np.isfinite(yplot) & (np.abs(yplot) > 0)):
            continue  # nothing to draw on log axes (e.g. no isolated-filament reference yet)
        stem = _slug(f"{law.key} B{result['B']}" if result["B"] is not None else law.key)
        label = (rf"$|{law.quantity}/{law.quantity}_0 - 1|$" if law.deviation
                 else plots.LABELS.get(law.quantity, law.quantity))
        if law.quantity in ("D", "omega", "v_x", "v_r") and not law.deviation:
            label = "|" + label + "|"
        fig = plots.power_law_figure(x, yplot, fit_plot, plots.LABELS[law.x], label,
                                     yerr=None if eplot is None else np.where(
                                         np.isfinite(eplot), eplot, 0.0),
                                     expected=law.expected)
        fig.axes[0].set_title(f"{law.scene}{' pinned' if law.pinned else ''}"
                              + ("" if result["B"] is None else f", B = {result['B']:g}"),
                              fontsize="small")
        keep(stem, fig, f"{law.text}: {law.key}"
             + ("" if result["B"] is None else f" at B = {result['B']:g}"))

    # v(t) at d = 0.5 for B = 5, 150, 1500 (scene III, free)
    t_by, v_by = {}, {}
    for B in (5, 150, 1500):
        for row in runs.select("III", pinned=False, B=B, d=0.5):
            s = runs.series(row)
            t_by[f"B = {B}"], v_by[f"B = {B}"] = s["t"], s["v"][:, 0]
    if v_by:
        keep("III_v_of_t_d0.5", plots.time_series_figure(t_by, v_by, plots.LABELS["v"]),
             "scene III, d = 0.5: v(t) of filament 1 for B = 5, 150, 1500")

    # v_x(B) (tail) and D(B) (short time) at d = L
    rows = sorted(runs.select("III", pinned=False, d=1.0), key=lambda r: r["B"])
    if rows:
        B = np.array([r["B"] for r in rows], dtype=float)
        vx = np.array([value_at(runs.series(r), "v_x", "tail")[0] for r in rows])
        D = np.array([abs(value_at(runs.series(r), "D", "short")[0]) for r in rows])
        fig, ax = plots.new_figure()
        ax.plot(B, vx, "o-", color="k", label=r"$v_x$ (tail mean)")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel(plots.LABELS["B"])
        ax.set_ylabel(plots.LABELS["v_x"])
        ax.legend(frameon=False, fontsize="small")
        keep("III_v_x_of_B_d1", fig, "scene III, d = L: v_x(B), tail mean (> 0 approaching)")
        fig, ax = plots.new_figure()
        ax.plot(B, D, "o-", color="k", label=rf"$|D|$ at $t = {T_SHORT:g}\,\tau_c$")
        ax.set_xscale("log")
        ax.set_xlabel(plots.LABELS["B"])
        ax.set_ylabel(plots.LABELS["D"])
        ax.legend(frameon=False, fontsize="small")
        keep("III_D_of_B_d1", fig, f"scene III, d = L: |D|(B) at t = {T_SHORT:g} tau_c")

    if points:
        threshold = {d: (b.lo, b.hi) for d, b in brackets.items()
                     if b.lo is not None and b.hi is not None}
        fig = plots.phase_diagram([p["B"] for p in points], [p["d"] for p in points],
                                  [p["outcome"] for p in points], threshold or None)
        keep("III_phase_diagram", fig, "scene III outcomes over the B-d plane, B*(d) bracket")
    return figures


# ---------------------------------------------------------------------------------------------
# claims

def _fmt(value, digits=3):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


def _law_claims(exponents, key):
    lines = []
    for r in exponents:
        if r["law"].key != key:
            continue
        fit = r["fit"]
        where = "" if r["B"] is None else f"B = {r['B']:g}: "
        if fit is None:
            lines.append(f"{where}no fit ({r['reason']})")
        else:
            centre = r.get("centre_fit")
            extra = ("" if centre is None else
                     f"; against the centre distance d + L: p = {centre.exponent:.3f} "
                     f"± {centre.stderr:.3f}, {verdict(centre, r['law'].expected)}")
            lines.append(f"{where}p = {fit.exponent:.3f} ± {fit.stderr:.3f} on "
                         f"[{fit.window[0]:g}, {fit.window[1]:g}] ({fit.n_points} pts, "
                         f"shift {_fmt(fit.window_shift, 2)}{extra}) -> {r['verdict']}")
    return lines


def _overall(lines):
    if not lines:
        return "no data"
    verdicts = {l.rsplit("-> ", 1)[-1] for l in lines if "-> " in l}
    if verdicts == {"reproduced"}:
        return "reproduced"
    if verdicts == {"contradicted"}:
        return "contradicted"
    if verdicts:
        return "partly reproduced"
    return "no fit"


def shape_minima(path):
    """Number of local minima along the field of a filament's final shape (``/final``): 1 for
    a U, 2 for a W (MODEL.md 7). Minima shallower than ``1e-4 L`` are ignored."""
    with h5py.File(path, "r") as h5:
        z = h5["final/positions"][:, 2]
    count, k = 0, 1
    while k < len(z) - 1:
        if z[k] < z[k - 1] and z[k] <= z[k + 1]:
            depth = min(z[:k].max(), z[k + 1:].max()) - z[k]
            count += depth > 1e-4
        k += 1
    return count


def claims(runs, exponents, points, brackets):
    """``[(claim, verdict, [detail lines])]`` for MODEL.md 7, point by point."""
    out = []

    def law(claim, key):
        lines = _law_claims(exponents, key)
        out.append((claim, _overall(lines), lines))

    law("Single filament: A grows linearly with B for B < 50", "A(B)")
    singles = sorted(runs.select("single"), key=lambda r: r["B"])
    if singles:
        A = {float(r["B"]): value_at(runs.series(r), "A", "final")[0] for r in singles}
        Bs = sorted(A)
        lines = ["A(B) = " + ", ".join(f"{B:g}: {A[B]:.3f}" for B in Bs)]
        upper = [B for B in Bs if 200 < B <= 1500]
        if 200.0 in A and upper and A[200.0] > 0:
            slope = math.log(A[upper[-1]] / A[200.0]) / math.log(upper[-1] / 200.0)
            lines.append(f"local exponent d ln A / d ln B between B = 200 and {upper[-1]:g}: "
                         f"{slope:.3f} (1 in the linear regime)")
            verdict_s = "reproduced" if slope < 0.3 else "contradicted"
            above = [B for B in Bs if B > 1500]
            if above:
                lines.append("beyond: " + ", ".join(f"A({B:g}) = {A[B]:.3f}" for B in above)
                             + " (a second rise; the W shapes of the paper would show here)")
        else:
            verdict_s = "no data"
        out.append(("Single filament: A saturates near B ~ 200", verdict_s, lines))
    if singles:
        minima = {float(r["B"]): shape_minima(r["_path"]) for r in singles}
        W = [B for B, n in minima.items() if n >= 2]
        out.append(("Single filament: W-shaped shapes (two minima) beyond saturation",
                    "reproduced" if W and min(W) >= 200 else "contradicted" if W else "not seen",
                    ["minima of the final shape: " + ", ".join(f"{B:g}: {n}" for B, n in
                                                              sorted(minima.items()))]))
    out.append(("Tilted filament turns perpendicular in a time ~ 1/B", "not tested",
                ["every scene starts straight and horizontal (MODEL.md 5); no tilted start"]))

    rows = runs.select("I")
    if rows:
        lines, kept = [], []
        for B in sorted({float(r["B"]) for r in rows}):
            changes = []
            for r in runs.select("I", B=B):
                sep = runs.series(r).get("com_separation")
                if sep is not None and sep.size:
                    changes.append((abs(sep[-1] / sep[0] - 1.0), float(r["d"]), sep[-1]))
            worst = max(changes)
            kept.append(worst[0] < 0.05)
            lines.append(f"B = {B:g}: largest relative change of the centre distance over the "
                         f"run {worst[0]:.3g} (d = {worst[1]:g} -> {worst[2]:.3g} L)")
        out.append(("Scene I: the filaments keep their separation d",
                    "reproduced" if all(kept) else "contradicted" if not any(kept)
                    else "reproduced at small B only" if kept[0] else "partly", lines))
    law("Scene I: A changes with d as d^-3", "A/A0-1 (I)")
    law("Scene I: v increases above v0 as d^-1", "v/v0-1 (I)")
    signs = [r["fit"].sign for r in exponents
             if r["law"].key == "v/v0-1 (I)" and r["fit"] is not None]
    if signs:
        out[-1][2].append("sign of v - v0: " + ", ".join("+" if s > 0 else "-" for s in signs))

    rows = runs.select("II")
    if rows:
        approach, upper_faster, upper_bends = [], [], []
        for r in rows:
            s = runs.series(r)
            approach.append(s["com_separation"][-1] < s["com_separation"][0])
            v_r = value_at(s, "v_r", "short")[0]
            upper_faster.append(v_r > 0)
            A_s = s["A"][min(int(np.searchsorted(s["t"], T_SHORT)), len(s["t"]) - 1)]
            upper_bends.append(A_s[1] - A_s[0])
        collided = sum(r.get("outcome") == "collide" for r in rows)
        out.append(("Scene II: the filaments approach and eventually collide",
                    "reproduced" if all(approach) else "contradicted",
                    [f"{sum(approach)}/{len(rows)} runs approach (centre distance falls); "
                     f"{collided} collided within t_end = {rows[0]['t_end']:g} tau_c"]))
        law("Scene II: v_r ~ d^-2", "v_r (II)")
        law("Scene II: v ~ d^-1", "v/v0-1 (II)")
        more = sum(a > 0 for a in upper_bends)
        out.append(("Scene II: the upper filament moves faster",
                    "reproduced" if all(upper_faster) else "contradicted",
                    [f"v_r > 0 at t = {T_SHORT:g} in {sum(upper_faster)}/{len(rows)} runs"]))
        out.append(("Scene II: the upper filament bends less (one place) / more (another)",
                    "upper bends more" if more == len(rows) else
                    "upper bends less" if more == 0 else "depends on B, d",
                    [f"A_upper - A_lower at t = {T_SHORT:g}: {more}/{len(rows)} runs positive, "
                     f"range [{min(upper_bends):.2e}, {max(upper_bends):.2e}] L"]))

    law("Scene III short times: D ~ d^-2", "D (III)")
    law("Scene III short times: A changes as d^-2", "A/A0-1 (III)")
    law("Scene III short times: v_s - v0 ~ d^-1", "v_s/v0-1 (III)")
    exps = [r["fit"].exponent for r in exponents
            if r["law"].key == "v_s/v0-1 (III)" and r["fit"] is not None]
    if exps:
        spread = max(exps) - min(exps)
        out.append(("Scene III short times: v_s - v0 nearly independent of B",
                    "reproduced" if spread <= 0.2 else "contradicted",
                    [f"exponents over B span {min(exps):.3f} .. {max(exps):.3f} "
                     f"(spread {spread:.3f})"]))
    if points:
        def count(names, B_max=None, B_min=None):
            chosen = [p for p in points if (B_max is None or p["B"] <= B_max)
                      and (B_min is None or p["B"] >= B_min)]
            return sum(p["outcome"] in names for p in chosen), len(chosen)
        k, n = count(("approach", "collide"), B_max=5)
        out.append(("Scene III long times: at small B the filaments approach",
                    "reproduced" if n and k == n else "contradicted" if n else "no data",
                    [f"{k}/{n} runs with B <= 5 approach or collide"]))
    law("Scene III: omega ~ d^-2 far (pinned)", "omega far (III pinned)")
    law("Scene III: omega ~ d^-1/2 near (pinned)", "omega near (III pinned)")
    law("Scene III: v_x ~ d^-1", "v_x (III)")
    if brackets:
        lines, found = [], 0
        for d, b in sorted(brackets.items()):
            if b.lo is not None and b.hi is not None:
                found += 1
                lines.append(f"d = {d:g}: B* in [{b.lo:.4g}, {b.hi:.4g}] (ratio {b.ratio:.3f}, "
                             f"estimate {b.estimate:.4g}{'' if b.monotone else ', non-monotone'})")
            else:
                lines.append(f"d = {d:g}: open (lo {b.lo}, hi {b.hi}; "
                             f"unclassified {list(b.unclassified)[:4]})")
        out.append(("Scene III: above a threshold B*(d) the filaments separate",
                    "reproduced" if found else "contradicted", lines))
        k, n = count(("unsteady",), B_min=1000)
        f, _ = count(("failed",), B_min=1000)
        out.append(("Scene III: at very large B the motion is unsteady",
                    "reproduced" if k else "not seen" if n else "no data",
                    [f"{k}/{n} runs with B >= 1000 unsteady, {f} failed (Oseen singularity)"]))
    return out


# ---------------------------------------------------------------------------------------------
# the report

def write_report(directory, tol=0.1):
    """Write ``exponents.csv``, ``phase_diagram.csv``, ``figures/`` and ``report.md`` into
    ``directory``; returns a dict with ``missing``, ``failed``, ``exponents``, ``brackets``,
    ``claims``, ``figures``."""
    rows = collect(directory)
    runs = Runs(rows)
    missing = [r for r in rows if r.get("outcome") in MISSING]
    failed = [r for r in rows if r.get("outcome") == "failed"]
    exponents = all_exponents(runs)
    exponent_rows = [exponent_row(r) for r in exponents]
    write_text(os.path.join(directory, "exponents.csv"),
                          _csv(EXPONENT_COLUMNS, exponent_rows))
    points, brackets = phase_points(runs, tol)
    bracket_rows = [dict(d=d, B_lo=b.lo, B_hi=b.hi, ratio=b.ratio, estimate=b.estimate,
                         resolved=b.resolved, monotone=b.monotone) for d, b in brackets.items()]
    write_text(os.path.join(directory, "phase_diagram.csv"),
                          _csv(("d", "B", "outcome", "reason", "source", "name"), points))
    write_text(os.path.join(directory, "threshold.csv"),
                          _csv(("d", "B_lo", "B_hi", "ratio", "estimate", "resolved",
                                "monotone"), bracket_rows))
    figures = make_figures(runs, exponents, points, brackets,
                           os.path.join(directory, "figures"))
    claim_list = claims(runs, exponents, points, brackets)

    md = [f"# The paper, reproduced: {os.path.basename(os.path.abspath(directory))}", ""]
    md.append(f"{len(rows)} tasks ({len(rows) - len(missing)} finished, {len(failed)} failed, "
              f"{len(missing)} missing) from {len(sweep_directories(directory))} sweep "
              f"director{'y' if len(sweep_directories(directory)) == 1 else 'ies'}. "
              f"Short-time quantities at t_s = {T_SHORT:g} tau_c; measurement and verdict "
              f"rules in `filsed_mpi/report.py`.")
    md.append("")
    if missing:
        md += ["## Missing tasks (not in any fit or figure)", ""]
        md += [f"- `{r['name']}` ({r['outcome']}, in `{r['_source']}`)" for r in missing]
        md.append("")
    if failed:
        md += ["## Failed tasks (excluded from fits; `failed` in the phase diagram)", ""]
        md += [f"- `{r['name']}`: {r.get('reason', '')}" for r in failed]
        md.append("")
    md += ["## Exponents (MODEL.md 7)", "",
           "| scene | B | quantity | measured | ± stderr | 95% interval | window | n | paper "
           "| verdict | vs d+L |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in exponent_rows:
        if "exponent" in row:
            md.append(f"| {row['scene']} | {_fmt(row['B'])} | {row['quantity']} | "
                      f"{row['exponent']:.3f} | {row['stderr']:.3f} | "
                      f"[{row['ci95_lo']:.3f}, {row['ci95_hi']:.3f}] | "
                      f"[{row['window_lo']:g}, {row['window_hi']:g}] | {row['n_points']} | "
                      f"{row['paper']:g} | {row['verdict']} | "
                      + (f"{row['exponent_vs_centre_distance']:.3f} |"
                         if "exponent_vs_centre_distance" in row else "- |"))
        else:
            md.append(f"| {row['scene']} | {_fmt(row['B'])} | {row['quantity']} | - | - | - | "
                      f"- | {row['n_usable']} | {row['paper']:g} | no fit: {row['note']} | - |")
    md += ["", "## Threshold B*(d) (scene III)", "", "| d | B_lo | B_hi | ratio | B* |",
           "|---|---|---|---|---|"]
    for row in bracket_rows:
        md.append(f"| {row['d']:g} | {_fmt(row['B_lo'], 4)} | {_fmt(row['B_hi'], 4)} | "
                  f"{_fmt(row['ratio'], 4)} | {_fmt(row['estimate'], 4)} |")
    counts = {}
    for p in points:
        counts[p["outcome"]] = counts.get(p["outcome"], 0) + 1
    md += ["", "Outcomes: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items())), ""]
    md += ["## The paper's claims, point by point", ""]
    for claim, verdict_text, lines in claim_list:
        md.append(f"- **{claim}**: *{verdict_text}*")
        md += [f"  - {line}" for line in lines]
    md += ["", "## Figures", ""]
    for stem, (_, caption) in figures.items():
        md += [f"### {caption}", "", f"![{caption}](figures/{stem}.png)", ""]
    write_text(os.path.join(directory, "report.md"), "\n".join(md) + "\n")
    return dict(missing=missing, failed=failed, exponents=exponents, brackets=brackets,
                claims=claim_list, figures=figures, points=points)


def print_summary(report, directory):
    """The stdout part of ``gather``: missing and failed tasks, exponents, thresholds."""
    for r in report["missing"]:
        print(f"missing: {r['name']} ({r['outcome']})")
    if report["missing"]:
        print(f"{len(report['missing'])} task(s) missing: not in any fit or figure")
    for r in report["failed"]:
        print(f"failed: {r['name']}: {r.get('reason', '')}")
    for r in report["exponents"]:
        fit = r["fit"]
        where = "" if r["B"] is None else f" B={r['B']:g}"
        print(f"{r['law'].key}{where}: " + (f"{fit.exponent:.3f} +- {fit.stderr:.3f}"
                                             if fit else "no fit")
              + f" (paper {r['law'].expected:g}) {r['verdict']}")
    for d, b in sorted(report["brackets"].items()):
        print(f"B*(d={d:g}) in [{b.lo}, {b.hi}]")
    print(f"report -> {os.path.join(directory, 'report.md')}, exponents.csv, "
          f"phase_diagram.csv, {len(report['figures'])} figures")
