"""Ensembles of seeded perturbed runs: means with confidence intervals, shape fractions.

Tasks whose configs differ only in ``seed`` and that start perturbed (``perturbation > 0``,
``simulation.randomness``) form an *ensemble* (``groups``). For each ensemble
``summarise`` gives:

- every final observable of the results table (``A_1``, ``v_1``, ``D_1``, ``tilt_1``, ...,
  ``v_x``, ``v_r``, ``separation``, ``com_separation``) over the usable members (not failed,
  not inaccurate): mean, sample standard deviation, and the 95% confidence interval of the mean,
  ``mean +- t_{0.975, n-1} s / sqrt(n)`` (Student t over seeds; none for ``n < 2``);
- per filament the fraction of final shapes that are U (one minimum of ``z`` along the
  filament), W (two) and other (none, or three and more; none is a filament whose lowest
  point is an end bead, as a tilted filament of scene III), counted by
  ``measure.minima_count`` (minima deeper than ``measure.MINIMUM_DEPTH = 1e-4 L``), and for a
  pair the fraction with a W in either filament, each with the 95% Wilson score interval;
- the number of members, of failed ones (kept out of the means and fractions, counted), and of
  run outcomes (``completed``, ``collide``).

The half-width of a mean's interval falls as ``t_{0.975, n-1} / sqrt(n)``: 1.59 s at 4 seeds,
0.84 s at 8, 0.53 s at 16, 0.37 s at 32; a fraction's Wilson interval at ``p`` near 0 is about
``[0, 3.8/n]`` (0 of 8: [0, 0.32]; 0 of 32: [0, 0.11]).
"""
import math

import numpy as np
from scipy import stats

from ..simulation.config import SimulationConfig
from ..store.runfile import read_final_positions
from .measure import UNUSABLE, is_perturbed, minima_count

#: Quantiles of the intervals.
CONFIDENCE = 0.95
#: Observable columns of the results table, by name before the filament suffix.
FILAMENT_OBSERVABLES = ("A", "v", "D", "tilt", "omega")
PAIR_OBSERVABLES = ("v_x", "v_r", "separation", "com_separation")
SHAPES = ("U", "W", "other")
COLUMNS = ("scene", "B", "d", "pin_separation", "mobility", "contact", "integrator", "N",
           "perturbation", "t_end", "members", "usable", "failed", "quantity", "mean", "std",
           "ci95_lo", "ci95_hi", "count", "note")


def group_key(row):
    """Every config field but ``seed``: the identity of an ensemble."""
    return tuple((name, row.get(name)) for name in SimulationConfig.field_names()
                 if name != "seed")


def groups(rows):
    """``{key: [rows]}`` of the finished perturbed tasks, in first-seen order."""
    out = {}
    for row in rows:
        if row.get("_path") is None or not is_perturbed(row) or row.get("scene") == "cloud":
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
    return p, max(0.0, centre - half), min(1.0, centre + half)


def _observable_names(rows):
    names = []
    for row in rows:
        for key in row:
            base, _, index = key.rpartition("_")
            if (base in FILAMENT_OBSERVABLES and index.isdigit()) or key in PAIR_OBSERVABLES:
                if key not in names:
                    names.append(key)
    return names


def summarise(key, members):
    """Rows of ``ensembles.csv`` for one ensemble (module docstring)."""
    config = dict(key)
    usable = [r for r in members if r.get("outcome") not in UNUSABLE]
    base = {name: config.get(name) for name in COLUMNS if name in config}
    base.update(members=len(members), usable=len(usable), failed=len(members) - len(usable))
    out = []
    for name in _observable_names(usable):
        mean, std, lo, hi = mean_interval([_number(r.get(name)) for r in usable])
        out.append(dict(base, quantity=name, mean=mean, std=std, ci95_lo=lo, ci95_hi=hi,
                        count=len(usable), note="Student t over seeds"))
    shapes = [final_shapes(r) for r in usable]
    n = len(shapes)
    n_fil = len(shapes[0]) if shapes else 0
    for f in range(n_fil):
        for shape in SHAPES:
            k = sum(s[f] == shape for s in shapes)
            p, lo, hi = wilson_interval(k, n)
            out.append(dict(base, quantity=f"shape_{shape}_{f + 1}", mean=p, ci95_lo=lo,
                            ci95_hi=hi, count=k, note=f"{k} of {n}; Wilson"))
    if n_fil == 2:
        k = sum("W" in s for s in shapes)
        p, lo, hi = wilson_interval(k, n)
        out.append(dict(base, quantity="shape_W_any", mean=p, ci95_lo=lo, ci95_hi=hi, count=k,
                        note=f"{k} of {n}: a W in either filament; Wilson"))
    outcomes = {}
    for r in members:
        outcomes[r.get("outcome")] = outcomes.get(r.get("outcome"), 0) + 1
    for outcome, k in sorted(outcomes.items(), key=lambda item: str(item[0])):
        p, lo, hi = wilson_interval(k, len(members))
        out.append(dict(base, quantity=f"outcome_{outcome}", mean=p, ci95_lo=lo, ci95_hi=hi,
                        count=k, note=f"{k} of {len(members)}; Wilson"))
    return out


def _number(value):
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def ensemble_rows(rows):
    """Every ``ensembles.csv`` row of the sweep tree's rows."""
    out = []
    for key, members in groups(rows).items():
        out += summarise(key, members)
    return out


def _fmt(x, digits=4):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
        else f"{x:.{digits}g}"


def _label(row):
    text = f"{row['scene']} B={row['B']:g}"
    if row.get("d") is not None:
        text += f" d={row['d']:g}"
    return (text + f", {row['mobility']}, {row['contact']}, perturbation {row['perturbation']:g}, "
            f"t_end {row['t_end']:g}")


def report_section(erows):
    """Markdown lines of the ensembles section of ``report.md``."""
    if not erows:
        return []
    md = ["## Ensembles of seeded perturbed starts", "",
          "Tasks that differ only in the seed (`analysis/ensembles.py`): final shapes counted "
          "by the minima of `z` along each filament deeper than 1e-4 L (1: U, 2: W, else "
          "other), fraction with its 95% Wilson interval; final observables as mean and 95% "
          "Student-t interval over the seeds. Failed and inaccurate members are counted, not "
          "used.", "",
          "| ensemble | seeds (usable) | U | W | other | A_1 mean [95%] | outcomes |",
          "|---|---|---|---|---|---|---|"]
    by_group = {}
    order = lambda r: (r["scene"], r.get("d") or 0.0, r["B"], r["mobility"], r["contact"],
                       r["perturbation"], r["t_end"])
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
        first = rs[0]
        md.append(f"| {label} | {first['members']} ({first['usable']}) | {shapes[0]} | "
                  f"{shapes[1]} | {shapes[2]} | {amp} | {outcomes} |")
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
                 f"{r['perturbation']:g} L, t = {r['t_end']:g}")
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
