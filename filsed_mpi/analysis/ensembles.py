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

Figures: per scene and observable the distribution over the members of every ensemble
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
from ..simulation.fields import IDENTITY_OPTIONAL
from ..simulation.observables import UNITS
from ..store.runfile import read_final_positions
from . import phases
from .measure import UNUSABLE, Runs, classify_run, is_ensemble_member, is_perturbed, minima_count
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
#: Outcomes of ``phases.classify_pair`` whose probabilities a scene-III ensemble reports, and
#: the low side of the threshold (the pair comes together).
PHASES = ("approach", "separate", "collide", "unsteady", "undecided")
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
TABLE_UNITS = dict({"B": "1", "d": "L", "perturbation": "L", "kT": "F_e L", "Pe": "1",
                    "dt": "tau_c",
                    "t_end": "tau_c", "N": "1", "members": "1", "usable": "1", "failed": "1",
                    "count": "1", "p_together": "1", "p_together_lo": "1",
                    "p_together_hi": "1"},
                   **{f"n_{p}": "1" for p in PHASES}, **{f"p_{p}": "1" for p in PHASES})


def peclet(kT):
    """``Pe = 1/kT`` (``inf`` for ``kT = 0`` or a row without the field)."""
    return math.inf if not kT else 1.0 / float(kT)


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
#: first order (``order`` 1), the twin keeps the default BDF2.
TWIN_FREE_FIELDS = ("order",)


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


def shape_fraction_figure(erows):
    """W and U fraction against ``B`` of the single-filament ensembles, one line per
    (mobility, contact, perturbation, t_end), Wilson intervals as error bars; None if none."""
    from . import plots

    lines = {}
    for r in erows:
        if r["scene"] != "single" or r["quantity"] not in ("shape_W_1", "shape_U_1"):
            continue
        label = (f"{r['quantity'][6]}: {r['mobility']}, {r['contact']}, "
                 f"{r.get('perturbation') or 0:g} L"
                 + (f", Pe = {r['Pe']:g}" if r.get("kT") else "") + f", t = {r['t_end']:g}")
        lines.setdefault(label, []).append((r["B"], r["mean"], r["ci95_lo"], r["ci95_hi"]))
    if not lines:
        return None
    fig, ax = plots.new_figure(4.2, 3.0)
    for label, pts in sorted(lines.items()):
        pts.sort()
        B, p, lo, hi = (np.array(v, dtype=float) for v in zip(*pts))
        ax.errorbar(B, p, yerr=[p - lo, hi - p], marker="o" if label[0] == "W" else "s",
                    ms=3, capsize=2, label=label, ls="-" if label[0] == "W" else ":")
    ax.set_xscale("log")
    ax.set_xlabel("B")
    ax.set_ylabel("fraction of final shapes")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(frameon=False, fontsize="x-small")
    return fig


def shape_examples_figure(rows):
    """Final shapes ``z(x)`` of one W and one U member of the single-filament ensembles (the
    largest ``B`` that has both), each shifted to its lowest point; None without both."""
    from . import plots

    singles = [r for r in rows if r.get("scene") == "single" and r.get("_path")
               and is_perturbed(r) and r.get("outcome") not in UNUSABLE]
    examples = {}
    for r in sorted(singles, key=lambda r: (-float(r["B"]), r.get("seed") or 0)):
        shape = final_shapes(r)[0]
        if shape in ("U", "W"):
            examples.setdefault(float(r["B"]), {}).setdefault(shape, r)
    both = [B for B, found in examples.items() if len(found) == 2]
    if not both:
        return None, ""
    B = max(both)
    fig, ax = plots.new_figure(4.2, 3.0)
    for shape, r in sorted(examples[B].items()):
        p = read_final_positions(r["_path"])
        ax.plot(p[:, 0] - p[:, 0].mean(), p[:, 2] - p[:, 2].min(), "o-", ms=2,
                label=f"{shape}: seed {r.get('seed')}, {r['perturbation']:g} L, "
                      f"t = {r['t_end']:g}")
    ax.set_xlabel("x [L]")
    ax.set_ylabel("z - z_min [L]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(frameon=False, fontsize="x-small")
    return fig, (f"single filament, B = {B:g}, perturbed starts: a W and a U final shape "
                 f"(RPY ensembles)")


# ---------------------------------------------------------------------------------------------
# distributions, the phase diagram with a Peclet axis, P(together) against B

#: Parameters that tell ensembles apart on a figure's axis (those that vary are shown).
AXIS_PARAMETERS = ("d", "B", "perturbation", "Pe", "dt", "mobility", "N", "contact", "t_end")
#: Fewest usable members for a violin (fewer: dots, mean and interval only).
MIN_VIOLIN = 5


def _ordered(key):
    c = dict(key)
    return (float(c.get("d") or 0.0), float(c["B"]), float(c.get("perturbation") or 0.0),
            -peclet(c.get("kT")), str(c.get("mobility")), c.get("N") or 0,
            str(c.get("contact")), float(c.get("t_end") or 0.0))


def _parameter_text(name, value):
    if name == "Pe":
        return "Pe=inf" if math.isinf(value) else f"Pe={value:g}"
    if name in ("d", "perturbation"):
        return f"{name}={value:g} L"
    if name == "t_end":
        return f"t={value:g}"
    if name == "dt":
        return "dt adaptive" if value is None else f"dt={value:g}"
    return f"{name}={value:g}" if isinstance(value, float) else f"{name}={value}"


def _axis_labels(keys, exclude=()):
    """One tick label per ensemble from the parameters that vary among ``keys`` (less
    ``exclude``), and those parameters."""
    values = [dict(dict(k), Pe=peclet(dict(k).get("kT"))) for k in keys]
    varying = [p for p in AXIS_PARAMETERS if p not in exclude
               and len({repr(v.get(p)) for v in values}) > 1]
    shown = varying or ["B"]
    return ["\n".join(_parameter_text(p, v.get(p)) for p in shown if v.get(p) is not None)
            for v in values], varying


def _panels(items):
    """Ensembles ``[(key, usable)]`` split into panels: where Pe varies together with other
    parameters, one panel per value of the others (ticks: Pe), else one panel."""
    _, varying = _axis_labels([k for k, _ in items])
    if "Pe" not in varying or len(varying) < 2:
        return [("", items)]
    outer = [p for p in varying if p != "Pe"]
    panels = {}
    for key, usable in items:
        c = dict(key)
        title = ", ".join(_parameter_text(p, c.get(p)) for p in outer if c.get(p) is not None)
        panels.setdefault(title, []).append((key, usable))
    return list(panels.items())


def quantity_label(name):
    """Axis label with units of an ensemble quantity (``plots.LABELS``; ``A_2`` ->
    ``$A$ [$L$], filament 2``)."""
    from . import plots

    if name == "tangent_correlation":
        return r"$\langle \mathbf{t}_i \cdot \mathbf{t}_{i+1} \rangle$ (time average)"
    bare = name[len("final_"):] if name.startswith("final_") else name
    head, _, index = bare.rpartition("_")
    base, suffix = (head, f", filament {index}") if index.isdigit() else (bare, "")
    label = plots.LABELS.get(base)
    if label is None:
        unit = quantity_unit(name)
        label = base + (f" [{unit}]" if unit and unit != "1" else "")
    return label + suffix


def distribution_figures(rows):
    """``[(stem, Figure, caption)]``: per scene and observable, the members' values of every
    ensemble of that scene (module docstring), ensembles side by side ordered by ``d``,
    ``B``, perturbation, Pe; where Pe varies with other parameters, one panel (own y axis)
    per value of the others, the Pe values side by side in each."""
    from . import plots

    by_scene = {}
    for key, members in groups(rows).items():
        usable = [r for r in members if r.get("outcome") not in UNUSABLE]
        if usable:
            by_scene.setdefault(dict(key)["scene"], []).append((key, usable))
    out = []
    for scene, items in by_scene.items():
        items.sort(key=lambda item: _ordered(item[0]))
        keys = [k for k, _ in items]
        _, varying = _axis_labels(keys)
        panels = _panels(items)
        reference = {k: deterministic_values(k, rows) for k in keys}
        pes = sorted({peclet(dict(k).get("kT")) for k in keys}, reverse=True)
        colours = dict(zip(pes, plots._sequential(len(pes))))
        names = _observable_names([r for _, usable in items for r in usable])
        for name in names:
            fig, _ = plots.new_figure(max(3.4, 0.5 * len(items) + 0.9 * len(panels) + 0.6),
                                      2.8)
            fig.clear()
            axes = fig.subplots(1, len(panels), squeeze=False)[0]
            legend = set()
            for ax, (title, panel) in zip(axes, panels):
                ax.tick_params(direction="in", which="both", right=True)
                labels, _ = _axis_labels([k for k, _ in panel],
                                         exclude=("Pe",) if title else ())
                if title:
                    labels = [_parameter_text("Pe", peclet(dict(k).get("kT"))) for k, _ in panel]
                for i, (key, usable) in enumerate(panel):
                    self_legend = _draw_members(ax, i, name, usable, reference[key].get(name),
                                                colours[peclet(dict(key).get("kT"))], legend)
                    legend |= self_legend
                ax.set_xticks(range(len(panel)), labels, fontsize="x-small")
                ax.set_xlim(-0.6, len(panel) - 0.4)
                if title:
                    ax.set_title(title, fontsize="small")
            axes[0].set_ylabel(quantity_label(name))
            axes[0].legend(frameon=False, fontsize="x-small")
            fig.suptitle(f"scene {scene}: {name} over seeds", fontsize="small")
            stem = f"ensemble_{scene}_{name}".replace(".", "_")
            out.append((stem, fig, f"scene {scene}: distribution of the final {name} over the "
                                   f"seeds of each ensemble (by {', '.join(varying or ['B'])});"
                                   f" mean with its 95% Student-t interval, deterministic "
                                   f"value in red"))
    return out


def _draw_members(ax, i, name, usable, deterministic, colour, legend):
    """One ensemble at ``x = i``: violin (>= ``MIN_VIOLIN`` members), dots, mean with its 95%
    interval, the deterministic value; returns the legend entries it added."""
    added = set()
    values = np.array([_number(r.get(name)) for r in usable], dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return added
    if values.size >= MIN_VIOLIN and np.ptp(values) > 0:
        parts = ax.violinplot(values, positions=[i], widths=0.75, showextrema=False)
        for body in parts["bodies"]:
            body.set_facecolor(colour)
            body.set_edgecolor("none")
            body.set_alpha(0.35)
    offsets = np.linspace(-0.18, 0.18, values.size) if values.size > 1 else np.zeros(1)
    ax.plot(i + offsets, values, "o", ms=2.2, color=colour, alpha=0.8,
            label=None if "m" in legend else "members")
    added.add("m")
    mean, _, lo, hi = mean_interval(values)
    yerr = None if not math.isfinite(lo) else [[mean - lo], [hi - mean]]
    ax.errorbar([i + 0.3], [mean], yerr=yerr, fmt="s", ms=3.5, color="k", capsize=2,
                label=None if "c" in legend else "mean, 95% CI")
    added.add("c")
    if deterministic is not None and math.isfinite(deterministic):
        ax.hlines(deterministic, i - 0.38, i + 0.38, color="tab:red", lw=1.4,
                  label=None if "d" in legend else r"deterministic (Pe = $\infty$)")
        added.add("d")
    return added


def _together_points(erows):
    """``{(Pe, perturbation): [(B, d, p, lo, hi, k, n, decided)]}`` of the scene-III
    ensembles (``decided``: members classified approach, collide or separate)."""
    panels = {}
    for r in phase_rows(erows):
        decided = r["n_approach"] + r["n_collide"] + r["n_separate"]
        panels.setdefault((r["Pe"], float(r.get("perturbation") or 0.0)), []).append(
            (float(r["B"]), float(r["d"]), r["p_together"], r["p_together_lo"],
             r["p_together_hi"], r["n_approach"] + r["n_collide"], r["usable"], decided))
    return panels


def _panel_title(Pe, perturbation):
    text = r"Pe = $\infty$" if math.isinf(Pe) else f"Pe = {Pe:g}"
    return text + (f", perturbation {perturbation:g} L" if perturbation else "")


def phase_diagram_figure(erows, points=()):
    """The scene-III B-d phase diagram with a Peclet axis: one panel per Pe (and perturbation),
    the deterministic runs (``points``: ``measure.phase_points``) as the Pe = infinity panel,
    each point coloured by the probability that the pair comes together (approach or collide),
    ``k/n`` beside it and the number of members neither side decided (``u.``: unsteady or
    undecided; grey and hollow when none is decided); None without scene-III ensembles."""
    from . import plots
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    panels = _together_points(erows)
    if not panels:
        return None
    keys = sorted(panels, key=lambda k: (-k[0], k[1]))
    deterministic = [p for p in points if p["outcome"] in TOGETHER + ("separate",)]
    undecided = [p for p in points if p not in deterministic]
    n_panels = len(keys) + (1 if points else 0)
    fig, _ = plots.new_figure(2.2 * n_panels + 0.9, 2.6)
    fig.clear()
    axes = fig.subplots(1, n_panels, sharey=True, squeeze=False)[0]
    cmap, norm = colormaps["RdBu"], Normalize(0.0, 1.0)
    panel_axes = list(axes)
    if points:
        ax = panel_axes.pop(0)
        if deterministic:
            ax.scatter([p["B"] for p in deterministic], [p["d"] for p in deterministic],
                       c=[1.0 if p["outcome"] in TOGETHER else 0.0 for p in deterministic],
                       cmap=cmap, norm=norm, s=28, edgecolors="k", linewidths=0.4)
        if undecided:
            ax.scatter([p["B"] for p in undecided], [p["d"] for p in undecided], s=28,
                       facecolors="none", edgecolors="0.5", linewidths=0.8,
                       label="unsteady, undecided, failed")
            ax.legend(frameon=False, fontsize="xx-small", loc="lower left")
        ax.set_title(r"Pe = $\infty$ (deterministic)", fontsize="small")
    for ax, key in zip(panel_axes, keys):
        pts = [q for q in panels[key] if q[7] > 0]
        if pts:
            B, d, p = (np.array([q[i] for q in pts], dtype=float) for i in range(3))
            ax.scatter(B, d, c=p, cmap=cmap, norm=norm, s=28, edgecolors="k", linewidths=0.4)
        none = [q for q in panels[key] if q[7] == 0]
        if none:  # no member decided: no colour
            ax.scatter([q[0] for q in none], [q[1] for q in none], s=28, facecolors="none",
                       edgecolors="0.5", linewidths=0.8, label="no member decided")
            ax.legend(frameon=False, fontsize="xx-small", loc="lower left")
        for Bq, dq, _, _, _, k, n, decided in panels[key]:
            text = f"{k}/{n}" + (f" ({n - decided} u.)" if decided < n else "")
            ax.annotate(text, (Bq, dq), textcoords="offset points", xytext=(0, 5),
                        ha="center", fontsize="xx-small")
        ax.set_title(_panel_title(*key), fontsize="small")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel(plots.LABELS["B"])
        ax.tick_params(direction="in", which="both", top=True, right=True)
        ax.margins(x=0.25, y=0.15)
    axes[0].set_ylabel(plots.LABELS["d"])
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=list(axes), shrink=0.9)
    bar.set_label("P(approach or collide)", fontsize="small")
    return fig


def together_figures(erows, points=()):
    """``[(stem, Figure, caption)]``: per ``d`` of the scene-III ensembles, ``P(together)``
    against ``B`` with 95% Wilson intervals, one line per Pe (and perturbation), the
    deterministic outcomes (``points``) at 0 and 1: how the threshold ``B*(d)`` smears."""
    from . import plots

    panels = _together_points(erows)
    ds = sorted({q[1] for pts in panels.values() for q in pts})
    keys = sorted(panels, key=lambda k: (-k[0], k[1]))
    colours = dict(zip(keys, plots._sequential(len(keys))))
    out = []
    for d in ds:
        fig, ax = plots.new_figure(3.6, 2.7)
        for j, key in enumerate(keys):
            pts = sorted(q for q in panels[key] if math.isclose(q[1], d))
            if not pts:
                continue
            B, _, p, lo, hi = (np.array([q[i] for q in pts], dtype=float) for i in range(5))
            # (undecided members stay in the denominator: p is a lower bound of P(together))
            dodge = 10 ** (0.012 * (j - (len(keys) - 1) / 2))  # error bars side by side
            ax.errorbar(B * dodge, p, yerr=[p - lo, hi - p], fmt="o-", ms=3, capsize=2,
                        color=colours[key], label=_panel_title(*key))
        det = sorted((p["B"], 1.0 if p["outcome"] in TOGETHER else 0.0) for p in points
                     if math.isclose(p["d"], d) and p["outcome"] in TOGETHER + ("separate",))
        if det:
            ax.plot(*zip(*det), "s--", ms=5, color="k", lw=0.8, mfc="none", zorder=5,
                    label=r"deterministic (Pe = $\infty$)")
        ax.set_xscale("log")
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(plots.LABELS["B"])
        ax.set_ylabel("P(approach or collide)")
        ax.set_title(f"scene III, d = {d:g} L", fontsize="small")
        ax.legend(frameon=False, fontsize="x-small")
        out.append((f"III_together_d{d:g}", fig,
                    f"scene III, d = {d:g} L: probability that the pair comes together "
                    f"(approach or collide) against B, per Pe, 95% Wilson intervals; the "
                    f"deterministic threshold B* is the step of the black line"))
    return out
