"""A sweep tree read into rows and series, and the measurements the report makes on them.

``collect(directory)`` turns a sweep directory and every sweep directory nested in it (the
threshold rounds of ``sweep.threshold`` live in ``DIR/threshold/d*/round*/``) into one row per
task (``analysis.table.gather``), each with ``_source`` (its sweep directory, relative to
``directory``) and ``_path`` (its run file, None while the task is missing). ``Runs`` reads the
series of a row lazily (``store.runfile.read_series``) and selects rows by scene and parameters.
Every path comes from ``store.sweepdir``.

Measurements (units of docs/model.md §3; filament 1 unless said)
-----------------------------------------------------------------
- *steady* (``final``): the last sample of the run; used for the single filament ``A(B)`` and
  scene I ``A(d)``, ``v(d)`` (scene I keeps its separation and reaches a steady state).
- *short time* (``short``): the series interpolated linearly at the fixed early time
  ``T_SHORT = 0.5 tau_c``. The runs start straight, so there is no inertial start-up (overdamped
  dynamics); ``T_SHORT`` is long enough for the shape to respond to the neighbour (``D``, ``A``
  have grown from zero) and short against the approach time (the pair has moved by a few per
  cent of ``d``). Scene III ``D``, ``A``, ``v_s``; scene II ``v_r`` and ``v`` (mean of both
  filaments); pinned scene III ``omega``. A run that ended before ``T_SHORT`` gives no point.
- *deviations* (``A/A0 - 1``, ``v/v0 - 1``): ``A0``, ``v0`` from the straight (untilted)
  ``single`` run with the same ``B``, ``N`` and mobility (``Runs.reference``), taken at the same
  time as the pair's value (the last sample for steady values, ``T_SHORT`` for short-time
  ones): the deviation then measures the neighbour alone, not the isolated filament's own
  transient.
- *long time* (``tail``) ``v_x``: mean of ``v_x`` over the tail (last half) of the run, the
  window ``phases.classify_pair`` judges the outcome on.
- *turning time* (``turn``) of a tilted single filament (``simulate --tilt``, the config field
  ``tilt``): the first time at which its tilt, ``simulation.observables.tilt_angle``, has fallen to
  ``1/e`` of its starting value, interpolated linearly between the two samples around the
  crossing (``turning_time``); NaN when the run ends before. A straight tilted rod does not
  turn (``omega(0) = 0``); it turns back as it bends, so this time grows like ``1/B`` at small
  ``B`` (docs/model.md §7).
- *outcome* of a free scene-III run (``classify_run``): ``failed`` for a run that failed
  numerically (its own category, never dropped), else ``phases.classify_pair`` of its series;
  ``phase_points`` lists them (with ``phases.CONVERGING``, the late-drift rule) and brackets ``B*(d)`` per ``d`` (``phases.threshold_bracket``).
- *shape* (``shape_minima``, ``minima_count``): the number of local minima of the height
  ``z`` along a final filament, in bead order, deeper than ``MINIMUM_DEPTH = 1e-4 L`` below the
  lower of the highest points on either side: 1 is a U, 2 a W, anything else "other".
- *perturbed* runs (``perturbation > 0``, ``is_perturbed``) and *noisy* ones (``kT > 0``,
  ``is_noisy``) are ensemble members (``analysis.ensembles``): ``Runs.select`` leaves them out
  unless asked, so the laws, the references ``A0``, ``v0`` and the phase diagram see the exact
  deterministic straight starts only.
"""
import logging
import math
import os

import numpy as np

from . import phases
from ..store.runfile import read_final_positions, read_series
from ..store.sweepdir import SweepDirectory, find_sweep_directories
from .table import gather

logger = logging.getLogger(__name__)

#: The fixed early time of short-time measurements, tau_c (module docstring).
T_SHORT = 0.5
#: Outcomes of tasks without a run file yet (``table.gather``).
MISSING = ("pending", "unfinished", "damaged")
#: Finished runs whose numbers are not physics: kept out of every fit.
UNUSABLE = ("failed", "inaccurate")


# ---------------------------------------------------------------------------------------------
# the sweep tree

def collect(directory, write_table=True, recursive=True):
    """Rows of every task of ``directory`` and (``recursive``) its nested sweeps, each with
    ``_source`` (the sweep directory) and ``_path`` (its result file, or None)."""
    sweeps = find_sweep_directories(directory) if recursive else [SweepDirectory(directory)]
    root = os.path.abspath(directory)
    rows = []
    for sweep in sweeps:
        table = gather(sweep, write=write_table and os.path.abspath(sweep.path) == root)
        for row in table.rows:
            row = dict(row)
            path = sweep.result_path(row["name"])
            row["_source"] = os.path.relpath(sweep.path, directory)
            row["_path"] = path if os.path.exists(path) and row.get("outcome") not in MISSING \
                else None
            rows.append(row)
    return rows


def is_perturbed(row) -> bool:
    """Whether a task started from a seeded random perturbation (``perturbation > 0``; rows
    from before the field count as 0). Those runs are ensemble members (``analysis.ensembles``)
    and are kept out of the laws, the references and the phase diagram."""
    return bool(row.get("perturbation"))


def is_noisy(row) -> bool:
    """Whether a task ran with thermal noise (``kT > 0``; rows from before the field count as
    0). Like the perturbed runs, those are ensemble members (``analysis.ensembles``), kept out
    of the laws, the references and the deterministic phase diagram."""
    return bool(row.get("kT"))


def is_ensemble_member(row) -> bool:
    """Perturbed (``is_perturbed``) or noisy (``is_noisy``): a member of a seed ensemble."""
    return is_perturbed(row) or is_noisy(row)


def is_tilted(row) -> bool:
    """Whether a task started tilted (``tilt != 0``; rows from before the field count as 0)."""
    return bool(row.get("tilt"))


class Runs:
    """Finished runs with lazily read series."""

    def __init__(self, rows):
        self.rows = rows
        self._series = {}

    def series(self, row):
        if row["_path"] not in self._series:
            self._series[row["_path"]] = read_series(row["_path"])
        return self._series[row["_path"]]

    def select(self, scene, pinned=None, B=None, d=None, usable=True, main_only=False,
               tilted=False, perturbed=False, noisy=False):
        """Finished rows of ``scene``; ``usable`` drops failed runs, ``main_only`` the nested
        sweeps; ``tilted``: False the straight starts only, True the tilted ones, None both;
        ``perturbed`` likewise for the seeded perturbed starts (``is_perturbed``), ``noisy``
        for the runs with thermal noise (``is_noisy``)."""
        out = []
        for row in self.rows:
            if row.get("scene") != scene or row["_path"] is None:
                continue
            if main_only and row["_source"] != ".":
                continue
            if usable and row.get("outcome") in UNUSABLE:
                continue
            if pinned is not None and bool(row.get("pin_separation")) != pinned:
                continue
            if tilted is not None and is_tilted(row) != tilted:
                continue
            if perturbed is not None and is_perturbed(row) != perturbed:
                continue
            if noisy is not None and is_noisy(row) != noisy:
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
# values of a series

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
    if when == "turn":
        y = np.asarray(y, dtype=float)
        return turning_time(t, y[:, 0] if y.ndim > 1 else y), math.nan
    raise ValueError(f"unknown measurement {when!r}")


def turning_time(t, tilt, fraction=1.0 / math.e):
    """The first time at which ``tilt / tilt[0]`` falls to ``fraction`` (default ``1/e``),
    interpolated linearly between the samples around the crossing, in the units of ``t``;
    NaN if it never does within the series or the series starts untilted."""
    t = np.asarray(t, dtype=float)
    tilt = np.asarray(tilt, dtype=float)
    if t.size == 0 or not (np.isfinite(tilt[0]) and tilt[0] != 0.0):
        return math.nan
    ratio = tilt / tilt[0]
    below = np.flatnonzero(ratio <= fraction)
    if below.size == 0:
        return math.nan
    k = int(below[0])  # >= 1: ratio[0] = 1 > fraction
    w = (ratio[k - 1] - fraction) / (ratio[k - 1] - ratio[k])
    return float(t[k - 1] + w * (t[k] - t[k - 1]))


#: Least depth, in L, of a local minimum of z along a filament that ``minima_count`` counts.
MINIMUM_DEPTH = 1e-4


def minima_count(z, depth=MINIMUM_DEPTH):
    """Local minima of ``z`` (heights along the field of one filament's beads, in bead order)
    deeper than ``depth``: a bead lower than its predecessor and not higher than its successor,
    whose depth below the lower of the highest points on either side exceeds ``depth``."""
    count, k = 0, 1
    while k < len(z) - 1:
        if z[k] < z[k - 1] and z[k] <= z[k + 1]:
            dip = min(z[:k].max(), z[k + 1:].max()) - z[k]
            count += dip > depth
        k += 1
    return count


def shape_minima(path):
    """Number of local minima along the field of a filament's final shape (``/final``): 1 for
    a U, 2 for a W (docs/model.md §7). Minima shallower than ``1e-4 L`` are ignored."""
    return minima_count(read_final_positions(path)[:, 2])


# ---------------------------------------------------------------------------------------------
# scene-III outcomes

def classify_run(runs, row, thresholds=phases.PhaseThresholds()):
    """Outcome of one free scene-III run: ``failed`` (numerical failure, its own category) or
    ``phases.classify_pair`` of its series (with ``thresholds``; the threshold search passes
    ``phases.CONVERGING``)."""
    if row.get("outcome") in UNUSABLE:  # numerics, not physics: their own category
        return "failed", f"{row.get('outcome')}: {row.get('reason') or ''}"
    s = runs.series(row)
    result = phases.classify_pair(s["t"], s["com_separation"], separation=s.get("separation"),
                                  tilt=s.get("tilt"), v_x=s.get("v_x"),
                                  run_outcome=row.get("outcome"), thresholds=thresholds)
    return result.outcome, result.reason


def phase_points(runs, tol=0.1, thresholds=phases.CONVERGING):
    """Rows ``(d, B, outcome, reason, source, name)`` of every free scene-III run, and
    ``{d: ThresholdBracket}``. Classified with ``phases.CONVERGING`` by default, the rule of
    the threshold search, so ``threshold.csv`` brackets as ``threshold`` did."""
    points = []
    for row in runs.select("III", pinned=False, usable=False):
        outcome, reason = classify_run(runs, row, thresholds)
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
