"""Ensembles of seeded runs (perturbed starts, thermal noise): means with confidence
intervals, distributions, shape fractions, scene-III outcome probabilities.

Tasks whose configs differ only in ``seed`` and that draw random numbers, because they start
perturbed (``perturbation > 0``, ``simulation.randomness``) or run with thermal noise
(``kT > 0``, Peclet number ``Pe = F_e L / kT = 1/kT``), form an *ensemble* (``groups``).
For each ensemble ``summarise`` gives (``ensembles.csv``, one row per ensemble and quantity,
with the ``unit`` of its ``mean``, ``std``, interval, ``in_run_error`` and ``deterministic``):

- every final observable of the results table (``A_1``, ``v_1``, ``D_1``, ``tilt_1``, ...,
  ``v_x``, ``v_r``, ``separation``, ``com_separation``; any observable of
  ``simulation.observables.UNITS``, and the noisy runs' ``tangent_correlation``) over the
  usable members (not failed, not inaccurate): mean, sample standard deviation, and the 95%
  confidence interval of the mean, ``mean +- t_{0.975, n-1} s / sqrt(n)`` (Student t over
  seeds; none for ``n < 2``). Where each member reports its own standard error
  (``NAME_error``: the time average's, ``simulation.statistics``), ``in_run_error`` is the
  standard error of the ensemble mean they imply, ``sqrt(sum se_i^2) / n``, beside the
  interval over seeds (the two agree when the in-run errors are right). ``deterministic``: the
  same quantity of the same config without noise (``kT = 0``; the mean over its seeds if
  perturbed), where the tree has it;
- per filament the fraction of final shapes that are U (one minimum of ``z`` along the
  filament), W (two) and other (none, or three and more; none is a filament whose lowest
  point is an end bead, as a tilted filament of scene III), counted by
  ``measure.minima_count`` (minima deeper than ``measure.MINIMUM_DEPTH = 1e-4 L``), and for a
  pair the fraction with a W in either filament, each with the 95% Wilson score interval;
- the number of members, of failed ones (kept out of the means and fractions, counted), and of
  run outcomes (``completed``, ``collide``);
- for a free scene-III pair, the probability of each outcome of ``phases.classify_pair`` (rule
  4', ``phases.CONVERGING``, as the deterministic phase diagram: ``phase_approach``,
  ``phase_separate``, ``phase_collide``, ``phase_unsteady``, ``phase_undecided``) and of the
  pair coming together (``phase_together``: approach or collide, the low side of ``B*``),
  each over the usable members with its 95% Wilson interval (``phase_rows`` writes them wide
  into ``phase_probabilities.csv``). Noise enters the classification only through the series:
  a noisy tail that oscillates by more than 8 noise levels counts as ``unsteady``.

Figures (``analysis.ensemble_figures``): per scene and observable the distribution over the members of every ensemble
(``distribution_figures``: a violin where an ensemble has 5 or more usable members, every
member as a dot, the mean with its 95% interval, the deterministic value as a red bar); the
B-d phase diagram with a Peclet axis (``phase_diagram_figure``: one panel per Pe, Pe =
infinity the deterministic runs, each point coloured by ``P(together)``) and
``P(together)`` against ``B`` per ``d``, one line per Pe (``together_figures``: how the
threshold ``B*`` smears).

The half-width of a mean's interval falls as ``t_{0.975, n-1} / sqrt(n)``: 1.59 s at 4 seeds,
0.84 s at 8, 0.53 s at 16, 0.37 s at 32; a fraction's Wilson interval at ``p`` near 0 is about
``[0, 3.8/n]`` (0 of 8: [0, 0.32]; 0 of 32: [0, 0.11]).
"""
import math

import numpy as np
from scipy import stats

from ..simulation.config import SimulationConfig
from ..simulation.fields import IDENTITY_OPTIONAL, peclet, unit_of  # noqa: F401 (peclet re-exported)
from ..simulation.observables import UNITS
from ..store.runfile import read_final_positions
from . import phases
from .measure import UNUSABLE, Runs, classify_run, is_ensemble_member, minima_count
from .table import COLUMN_UNITS

#: Quantiles of the intervals.
CONFIDENCE = 0.95
#: Observable columns of the results table, by name before the filament suffix.
FILAMENT_OBSERVABLES = ("A", "v", "D", "tilt", "omega")
PAIR_OBSERVABLES = ("v_x", "v_r", "separation", "com_separation")
#: Scalars of a run summary that are observables although not in ``observables.UNITS``
#: (the noisy runs' time averages), with their units.
SCALAR_OBSERVABLES = {"tangent_correlation": "1"}
SHAPES = ("U", "W", "other")
#: Outcomes of ``phases.classify_pair`` whose probabilities a scene-III ensemble reports
#: (``phases.OUTCOMES``), and the low side of the threshold (the pair comes together).
PHASES = phases.OUTCOMES
TOGETHER = phases.LOW_SIDE
COLUMNS = ("scene", "B", "d", "pin_separation", "mobility", "contact", "integrator", "dt", "N",
           "perturbation", "kT", "Pe", "t_end", "members", "usable", "failed", "quantity",
           "unit", "mean", "std", "ci95_lo", "ci95_hi", "count", "in_run_error",
           "deterministic", "dt_bias", "dt_bias_error", "note")
#: Weak order of the noisy scheme assumed by the time-step bias (``timestep_bias``): first
#: order, as Euler-Maruyama-type schemes (midpoint or random finite difference drifts) have.
WEAK_ORDER = 1.0
PHASE_COLUMNS = ("d", "B", "kT", "Pe", "perturbation", "mobility", "N", "t_end", "members",
                 "usable", "failed") + tuple(f"n_{p}" for p in PHASES) + (
                 "p_together", "p_together_lo", "p_together_hi") + tuple(
                 f"p_{p}" for p in PHASES)
#: Units of the columns of ``ensembles.csv`` and ``phase_probabilities.csv`` (sidecars
#: ``*.units.csv``); ``mean``, ``std``, ``ci95_*``, ``in_run_error``, ``deterministic`` are in
#: the row's ``unit``.
TABLE_UNITS = dict({name: unit_of(name) for name in ("B", "d", "perturbation", "kT", "dt",
                                                   "t_end", "N")},
                   **{"Pe": "1", "members": "1", "usable": "1", "failed": "1",
                    "count": "1", "p_together": "1", "p_together_lo": "1",
                    "p_together_hi": "1"},
                   **{f"n_{p}": "1" for p in PHASES}, **{f"p_{p}": "1" for p in PHASES})


def quantity_unit(name):
    """The unit of an ensemble quantity: ``A_1`` -> ``L``, ``tangent_correlation`` -> ``1``,
    fractions and probabilities ``1``."""
    if name.startswith(("shape_", "outcome_", "phase_")):
        return "1"
    if name in SCALAR_OBSERVABLES:
        return SCALAR_OBSERVABLES[name]
    name = name[len("final_"):] if name.startswith("final_") else name
    base = name.rsplit("_", 1)[0] if name.rsplit("_", 1)[-1].isdigit() else name
    return UNITS.get(name, UNITS.get(base, SCALAR_OBSERVABLES.get(base, COLUMN_UNITS.get(base))))


def _error_of(row, name):
    """A member's own standard error of ``name``: ``NAME_error``, or ``BASE_error_K`` for
    ``BASE_K`` (a per-filament list flattened by the table); None if it reports none."""
    if f"{name}_error" in row:
        return row[f"{name}_error"]
    base, _, index = name.rpartition("_")
    return row.get(f"{base}_error_{index}") if index.isdigit() else None


def group_key(row):
    """Every config field but ``seed``: the identity of an ensemble (a field added later and
    missing from an older row holds its default, ``fields.IDENTITY_OPTIONAL``)."""
    return tuple((name, IDENTITY_OPTIONAL[name] if row.get(name) is None
                  and name in IDENTITY_OPTIONAL else row.get(name))
                 for name in SimulationConfig.field_names() if name != "seed")


def groups(rows):
    """``{key: [rows]}`` of the finished perturbed or noisy tasks, in first-seen order."""
    out = {}
    for row in rows:
        if row.get("_path") is None or not is_ensemble_member(row) or row.get("scene") == "cloud":
            continue  # (perturbed clouds are analysed by analysis.clouds)
        out.setdefault(group_key(row), []).append(row)
    return out


def shape_of(minima):
    return {1: "U", 2: "W"}.get(minima, "other")


def final_shapes(row):
    """Shape (``U``, ``W``, ``other``) of each filament's final beads."""
    z = read_final_positions(row["_path"])[:, 2]
    n_fil = 2 if row.get("d") is not None else 1
    N = len(z) // n_fil
    return [shape_of(minima_count(z[f * N:(f + 1) * N])) for f in range(n_fil)]


def mean_interval(values, confidence=CONFIDENCE):
    """``(mean, std, lo, hi)``: Student-t interval of the mean; NaN interval for ``n < 2``."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if len(x) == 0:
        return (math.nan,) * 4
    mean = float(x.mean())
    if len(x) < 2:
        return mean, math.nan, math.nan, math.nan
    std = float(x.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, len(x) - 1)) * std / math.sqrt(len(x))
    return mean, std, mean - half, mean + half


def wilson_interval(k, n, confidence=CONFIDENCE):
    """``(fraction, lo, hi)``: Wilson score interval of ``k`` successes in ``n`` trials."""
    if n == 0:
        return (math.nan,) * 3
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # the interval contains p; at k = 0 or n round-off can put a bound a few ulp past it
    # (a negative error bar, which matplotlib refuses)
    return p, max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


_CONFIG_FIELDS = frozenset(SimulationConfig.field_names())


def _is_observable(key):
    """A final observable column: ``A_1``, ``v_x``, ``final_tilt_1`` (an observable whose
    name is also a config field is written ``final_NAME``), ``tangent_correlation``."""
    if key in _CONFIG_FIELDS:
        return False
    key = key[len("final_"):] if key.startswith("final_") else key
    base, _, index = key.rpartition("_")
    return ((base in FILAMENT_OBSERVABLES or base in UNITS or base in SCALAR_OBSERVABLES)
            and index.isdigit()) \
        or key in PAIR_OBSERVABLES or key in UNITS or key in SCALAR_OBSERVABLES


def _observable_names(rows):
    names = []
    for row in rows:
        for key in row:
            if _is_observable(key) and key not in names and _number(row[key]) == _number(
                    row[key]):
                names.append(key)
    return names


def in_run_error(values):
    """Standard error of the mean of ``n`` members from their own standard errors,
    ``sqrt(sum se_i^2) / n``; NaN unless every member has one."""
    e = np.array([_number(v) for v in values], dtype=float)
    if e.size == 0 or not np.all(np.isfinite(e)):
        return math.nan
    return float(math.sqrt(float(e @ e)) / e.size)


#: Numerics that differ between a noisy run and its noise-free twin by design: noisy steps are
#: first order (``order`` 1), the twin keeps the default BDF2; a noisy run without ``dt``
#: takes the fixed step the noise sets (``rtol`` resolves to None), its twin adaptive steps;
#: a noisy one-filament run with ``contact`` unset repels, its twin stops (scenes.Scene).
TWIN_FREE_FIELDS = ("order", "rtol", "contact")


def _without_twin_free(key):
    return tuple((name, value) for name, value in key if name not in TWIN_FREE_FIELDS)


def deterministic_key(key):
    """The key of the same config without noise (``kT = 0``; ``TWIN_FREE_FIELDS`` left out),
    or None for a key with none."""
    config = dict(key)
    if not config.get("kT"):
        return None
    return _without_twin_free(tuple((name, 0.0 if name == "kT" else value)
                                    for name, value in key))


def deterministic_values(key, rows):
    """``{quantity: value}`` of the noise-free twin of ``key`` (mean over its finished
    usable tasks: its seeds if perturbed; rows from before ``kT`` count as ``kT = 0``)."""
    target = deterministic_key(key)
    if target is None:
        return {}
    twins = [r for r in rows if r.get("_path") is not None
             and r.get("outcome") not in UNUSABLE and not r.get("kT")
             and _without_twin_free(group_key(r)) == target]
    out = {}
    for name in _observable_names(twins):
        values = [_number(r.get(name)) for r in twins]
        values = [v for v in values if math.isfinite(v)]
        if values:
            out[name] = float(np.mean(values))
    return out


def summarise(key, members, classify=None, deterministic=None):
    """Rows of ``ensembles.csv`` for one ensemble (module docstring). ``classify``: row ->
    outcome of a free scene-III member (default: ``measure.classify_run`` with
    ``phases.CONVERGING`` on its series); ``deterministic``: ``{quantity: value}`` of the
    noise-free twin."""
    config = dict(key)
    deterministic = deterministic or {}
    usable = [r for r in members if r.get("outcome") not in UNUSABLE]
    base = {name: config.get(name) for name in COLUMNS if name in config}
    base.update(_key=key, kT=float(config.get("kT") or 0.0), Pe=peclet(config.get("kT")),
                members=len(members), usable=len(usable), failed=len(members) - len(usable))
    out = []
    for name in _observable_names(usable):
        mean, std, lo, hi = mean_interval([_number(r.get(name)) for r in usable])
        out.append(dict(base, quantity=name, unit=quantity_unit(name), mean=mean, std=std,
                        ci95_lo=lo, ci95_hi=hi, count=len(usable),
                        in_run_error=in_run_error([_error_of(r, name) for r in usable]),
                        deterministic=deterministic.get(name, math.nan),
                        note="Student t over seeds"))
    shapes = [final_shapes(r) for r in usable]
    n = len(shapes)
    n_fil = len(shapes[0]) if shapes else 0
    for f in range(n_fil):
        for shape in SHAPES:
            k = sum(s[f] == shape for s in shapes)
            p, lo, hi = wilson_interval(k, n)
            out.append(dict(base, quantity=f"shape_{shape}_{f + 1}", unit="1", mean=p,
                            ci95_lo=lo, ci95_hi=hi, count=k, note=f"{k} of {n}; Wilson"))
    if n_fil == 2:
        k = sum("W" in s for s in shapes)
        p, lo, hi = wilson_interval(k, n)
        out.append(dict(base, quantity="shape_W_any", unit="1", mean=p, ci95_lo=lo, ci95_hi=hi,
                        count=k, note=f"{k} of {n}: a W in either filament; Wilson"))
    if config.get("scene") == "III" and not config.get("pin_separation") and classify:
        outcomes = [classify(r) for r in usable]
        for name in PHASES + ("together",):
            k = sum(o in TOGETHER if name == "together" else o == name for o in outcomes)
            p, lo, hi = wilson_interval(k, n)
            what = "approach or collide" if name == "together" else name
            out.append(dict(base, quantity=f"phase_{name}", unit="1", mean=p, ci95_lo=lo,
                            ci95_hi=hi, count=k,
                            note=f"{k} of {n} {what} (phases.CONVERGING); Wilson"))
    outcomes = {}
    for r in members:
        outcomes[r.get("outcome")] = outcomes.get(r.get("outcome"), 0) + 1
    for outcome, k in sorted(outcomes.items(), key=lambda item: str(item[0])):
        p, lo, hi = wilson_interval(k, len(members))
        out.append(dict(base, quantity=f"outcome_{outcome}", unit="1", mean=p, ci95_lo=lo,
                        ci95_hi=hi, count=k, note=f"{k} of {len(members)}; Wilson"))
    return out


def _number(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def default_classifier(rows):
    """row -> scene-III outcome by ``measure.classify_run`` with ``phases.CONVERGING``."""
    runs = Runs(rows)
    return lambda row: classify_run(runs, row, phases.CONVERGING)[0]


def ensemble_rows(rows, classify=None):
    """Every ``ensembles.csv`` row of the sweep tree's rows (``classify``: see
    ``summarise``; default ``default_classifier``)."""
    classify = classify or default_classifier(rows)
    out = []
    for key, members in groups(rows).items():
        out += summarise(key, members, classify, deterministic_values(key, rows))
    return timestep_bias(out)


def timestep_bias(erows, order=WEAK_ORDER):
    """Fill ``dt_bias`` (and ``dt_bias_error``) of every observable row whose ensemble the
    tree also holds at another fixed ``dt``, all else equal (else NaN): the weak error of the
    mean from two step sizes, ``bias(dt) = (mean(dt_2) - mean(dt)) / ((dt_2 / dt)^p - 1)``
    for the nearest other step ``dt_2``, ``p = order``; its standard error from the two
    intervals over independent seeds, ``sqrt(se^2 + se_2^2) / |(dt_2 / dt)^p - 1|``. Beside
    ``ci95_*`` it tells whether the step or the seeds limit a mean."""
    by = {}
    for r in erows:
        r.setdefault("dt_bias", math.nan)
        r.setdefault("dt_bias_error", math.nan)
        if r.get("dt") and r.get("note") == "Student t over seeds" and "_key" in r:
            rest = tuple(item for item in r["_key"] if item[0] not in ("dt", "output_interval"))
            by.setdefault((rest, r["quantity"]), []).append(r)
    for rows in by.values():
        for r in rows:
            others = [o for o in rows if o["dt"] != r["dt"]]
            if not others:
                continue
            o = min(others, key=lambda o: abs(math.log(o["dt"] / r["dt"])))
            factor = (o["dt"] / r["dt"]) ** order - 1.0
            r["dt_bias"] = (o["mean"] - r["mean"]) / factor
            r["dt_bias_error"] = math.hypot(_standard_error(r), _standard_error(o)) / abs(factor)
    return erows


def _standard_error(row):
    """Standard error of an ensemble mean from its Student-t interval (NaN without one)."""
    n = row.get("count") or 0
    if n < 2 or not math.isfinite(row.get("ci95_hi", math.nan)):
        return math.nan
    return (row["ci95_hi"] - row["mean"]) / float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1))


def phase_rows(erows):
    """``phase_probabilities.csv``: one row per free scene-III ensemble, the counts of each
    outcome and the probabilities (``p_together`` with its 95% Wilson interval), ordered by
    ``d``, ``B``, ``Pe``."""
    by = {}
    for r in erows:
        if r["quantity"].startswith("phase_"):
            key = tuple(r.get(c) for c in ("d", "B", "kT", "perturbation", "mobility", "N",
                                          "t_end"))
            by.setdefault(key, {})[r["quantity"][6:]] = r
    out = []
    for q in by.values():
        first = next(iter(q.values()))
        row = {c: first.get(c) for c in PHASE_COLUMNS if c in first}
        for p in PHASES:
            row[f"n_{p}"] = q[p]["count"]
            row[f"p_{p}"] = q[p]["mean"]
        t = q["together"]
        row.update(p_together=t["mean"], p_together_lo=t["ci95_lo"], p_together_hi=t["ci95_hi"])
        out.append(row)
    out.sort(key=lambda r: (r["d"] or 0.0, r["B"], -r["Pe"], r.get("perturbation") or 0.0))
    return out


def _fmt(x, digits=4):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else f"{x:.{digits}g}"


def _label(row):
    text = f"{row['scene']} B={row['B']:g}"
    if row.get("d") is not None:
        text += f" d={row['d']:g}"
    noise = f", Pe {row['Pe']:g}" if row.get("kT") else ""
    return (text + f", {row['mobility']}, {row['contact']}, perturbation "
            f"{row.get('perturbation') or 0:g}{noise}, t_end {row['t_end']:g}")


def report_section(erows):
    """Markdown lines of the ensembles section of ``report.md``."""
    if not erows:
        return []
    md = ["## Ensembles of seeded runs (perturbed starts, thermal noise)", "",
          "Tasks that differ only in the seed (`analysis/ensembles.py`): final shapes counted "
          "by the minima of `z` along each filament deeper than 1e-4 L (1: U, 2: W, else "
          "other), fraction with its 95% Wilson interval; final observables as mean and 95% "
          "Student-t interval over the seeds. Failed and inaccurate members are counted, not "
          "used. Deterministic: the same config without noise (Pe = infinity). Every "
          "quantity, with its unit, in `ensembles.csv`; scene-III outcome probabilities in "
          "`phase_probabilities.csv`.", "",
          "| ensemble | seeds (usable) | U | W | other | A_1 mean [95%] | A_1 deterministic "
          "| P(together) [95%] | outcomes |",
          "|---|---|---|---|---|---|---|---|---|"]
    by_group = {}
    order = lambda r: (r["scene"], r.get("d") or 0.0, r["B"], r["mobility"], r["contact"],
                       r.get("perturbation") or 0.0, -r["Pe"], r["t_end"])
    for r in sorted(erows, key=order):
        by_group.setdefault(_label(r), []).append(r)
    for label, rs in by_group.items():
        q = {r["quantity"]: r for r in rs}

        def frac(name):
            r = q.get(name)
            return "-" if r is None else (f"{r['count']}/{r['usable']}: {r['mean']:.2f} "
                                          f"[{r['ci95_lo']:.2f}, {r['ci95_hi']:.2f}]")
        shapes = [frac(f"shape_{s}_1") for s in SHAPES]
        if "shape_W_2" in q:
            shapes[1] += f"; fil. 2 {frac('shape_W_2')}; either {frac('shape_W_any')}"
        a = q.get("A_1")
        amp = "-" if a is None else f"{_fmt(a['mean'])} [{_fmt(a['ci95_lo'])}, " \
                                    f"{_fmt(a['ci95_hi'])}]"
        outcomes = ", ".join(f"{r['quantity'][8:]} {r['count']}" for r in rs
                             if r["quantity"].startswith("outcome_"))
        det = "-" if a is None else _fmt(a.get("deterministic"))
        first = rs[0]
        md.append(f"| {label} | {first['members']} ({first['usable']}) | {shapes[0]} | "
                  f"{shapes[1]} | {shapes[2]} | {amp} | {det} | {frac('phase_together')} | "
                  f"{outcomes} |")
    return md + [""]
