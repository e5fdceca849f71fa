"""The paper's claims (docs/model.md §7) as a table, each judged on the sweep's evidence.

``CLAIMS``: one ``Claim`` row per claim of the paper, in its order: the text, what measures it
(a ``laws.LAWS`` key, or a function of the ``Evidence`` that returns a ``Finding``) and the
rule that turns the finding into a verdict. ``claims`` judges them all; a claim without data
says so (``Claim.no_data``), it is never left out. A claim made of one law per ``B`` takes the
verdicts of ``laws.verdict`` (the rule is in ``analysis.laws``'s docstring).
"""
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .laws import fmt, verdict
from .measure import T_SHORT, Runs, shape_minima, value_at


@dataclass(frozen=True)
class Evidence:
    """Everything a claim may be judged on: the runs, ``all_exponents(runs)`` and the phase
    diagram (``measure.phase_points``)."""

    runs: Runs
    exponents: list
    points: list
    brackets: dict


@dataclass(frozen=True)
class Finding:
    """What a claim's measurement found: ``value`` for its rule (None: no data), the lines
    the report shows, and a ``verdict`` that overrides the rule (e.g. ``no fit``)."""

    value: object
    lines: list
    verdict: str | None = None


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: its ``text``; ``measure``, a ``LAWS`` key (the claim is that
    law's fits, one per ``B``) or ``Evidence -> Finding``; ``rule``, ``Finding.value ->
    verdict`` (not for law keys); the verdict ``no_data`` when nothing measures it; ``notes``,
    ``Evidence -> lines`` shown after a law's fits."""

    text: str
    measure: object
    rule: Callable | None = None
    no_data: str = "no data"
    notes: Callable | None = None


def law_lines(exponents, key):
    """One line per fit of law ``key``: exponent, window, shift, verdict."""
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
                     f"± {centre.stderr:.3f}, "
                     f"{verdict(centre, r['law'].expected, r['law'], shift=1.0)}")
            lines.append(f"{where}p = {fit.exponent:.3f} ± {fit.stderr:.3f} on "
                         f"[{fit.window[0]:g}, {fit.window[1]:g}] ({fit.n_points} pts, "
                         f"shift {fmt(fit.window_shift, 2)}{extra}) -> {r['verdict']}")
    return lines


def combined(verdicts):
    """The verdict of a law over its ``B``: the fits' verdicts (``no fit`` ones ignored)."""
    fitted = {v for v in verdicts if v != "no fit"}
    if not fitted:
        return "no fit"
    if len(fitted) == 1:
        return fitted.pop()
    return "partly reproduced"


def holds_if(test):
    """The rule ``reproduced`` if ``test(value)``, else ``contradicted``."""
    return lambda value: "reproduced" if test(value) else "contradicted"


def per_B(test):
    """The rule over per-``B`` values (increasing ``B``): ``reproduced`` if ``test`` holds at
    every ``B``, ``contradicted`` at none, ``reproduced at small B only`` if at the smallest,
    else ``partly``."""
    def rule(values):
        held = [bool(test(v)) for v in values]
        if all(held):
            return "reproduced"
        if not any(held):
            return "contradicted"
        return "reproduced at small B only" if held[0] else "partly"
    return rule


def _singles(ev):
    return sorted(ev.runs.select("single"), key=lambda r: r["B"])


def saturation_exponent(ev):
    """``A(B)`` of the straight single runs and the local exponent ``d ln A / d ln B``
    between ``B = 200`` and the largest ``B <= 1500``."""
    singles = _singles(ev)
    if not singles:
        return None
    A = {float(r["B"]): value_at(ev.runs.series(r), "A", "final")[0] for r in singles}
    Bs = sorted(A)
    lines = ["A(B) = " + ", ".join(f"{B:g}: {A[B]:.3f}" for B in Bs)]
    upper = [B for B in Bs if 200 < B <= 1500]
    if not (200.0 in A and upper and A[200.0] > 0):
        return Finding(None, lines)
    slope = math.log(A[upper[-1]] / A[200.0]) / math.log(upper[-1] / 200.0)
    lines.append(f"local exponent d ln A / d ln B between B = 200 and {upper[-1]:g}: "
                 f"{slope:.3f} (1 in the linear regime)")
    above = [B for B in Bs if B > 1500]
    if above:
        lines.append("beyond: " + ", ".join(f"A({B:g}) = {A[B]:.3f}" for B in above)
                     + " (a second rise; the W shapes of the paper would show here)")
    return Finding(slope, lines)


def first_W_shape(ev):
    """``(B_straight, B_perturbed)``: the smallest ``B`` whose final shape has two minima, from
    the straight starts and from the seeded perturbed ones (``analysis.ensembles``; ``inf``:
    none)."""
    from .ensembles import final_shapes

    singles = _singles(ev)
    perturbed = sorted(ev.runs.select("single", perturbed=True), key=lambda r: r["B"])
    if not singles and not perturbed:
        return None
    minima = {float(r["B"]): shape_minima(r["_path"]) for r in singles}
    W = [B for B, n in minima.items() if n >= 2]
    lines = ["minima of the final shape, straight starts: "
             + ", ".join(f"{B:g}: {n}" for B, n in sorted(minima.items()))] if minima else []
    counts = {}
    for r in perturbed:
        key = (float(r["B"]), float(r["perturbation"]), float(r["t_end"]))
        k, n = counts.get(key, (0, 0))
        counts[key] = (k + (final_shapes(r)[0] == "W"), n + 1)
    if counts:
        lines.append("W among seeded perturbed starts (ensembles.csv, report section "
                     "'Ensembles'): " + ", ".join(f"B = {B:g}, {p:g} L, t = {t:g}: {k}/{n}"
                                                  for (B, p, t), (k, n) in sorted(counts.items())))
    W_perturbed = [B for (B, _, _), (k, _) in counts.items() if k]
    return Finding((min(W) if W else math.inf, min(W_perturbed) if W_perturbed else math.inf),
                   lines)


def _W_rule(first):
    straight, perturbed = first
    if straight < math.inf:
        return "reproduced" if straight >= 200 else "contradicted"
    if perturbed < math.inf:
        return (f"reproduced from perturbed starts (B >= {perturbed:g}); never from the "
                f"straight one" if perturbed >= 200 else "contradicted")
    return "not seen"


def turning_notes(ev):
    """The turning time of every tilted single run, and ``B t_turn``."""
    rows = sorted(ev.runs.select("single", tilted=True), key=lambda r: r["B"])
    if not rows:
        return ["no single run with tilt != 0 in the sweep or the sweeps nested in it (run "
                "one, e.g. scenes = [\"single\"] with [run] tilt = 0.3, into a folder inside "
                "this one)"]
    times = [(float(r["B"]), value_at(ev.runs.series(r), "tilt", "turn")[0]) for r in rows]
    turned = [(B, t) for B, t in times if math.isfinite(t)]
    lines = [f"t_turn, the time for the tilt to fall to 1/e of its start "
             f"({fmt(float(rows[0]['tilt']))} rad), interpolated: "
             + ", ".join(f"B = {B:g}: {t:.4g}" for B, t in turned)]
    if turned:
        lines.append("B t_turn (constant for t_turn ~ 1/B): "
                     + ", ".join(f"{B * t:.4g}" for B, t in turned))
    late = [B for B, t in times if not math.isfinite(t)]
    if late:
        lines.append("not turned by t_end: B = " + ", ".join(f"{B:g}" for B in late))
    return lines


def centre_distance_change(ev):
    """Per ``B`` (increasing): the largest relative change of the centre distance over a
    scene-I run."""
    rows = ev.runs.select("I")
    if not rows:
        return None
    worst, lines = [], []
    for B in sorted({float(r["B"]) for r in rows}):
        changes = []
        for r in ev.runs.select("I", B=B):
            sep = ev.runs.series(r).get("com_separation")
            if sep is not None and sep.size:
                changes.append((abs(sep[-1] / sep[0] - 1.0), float(r["d"]), sep[-1]))
        change = max(changes)
        worst.append(change[0])
        lines.append(f"B = {B:g}: largest relative change of the centre distance over the "
                     f"run {change[0]:.3g} (d = {change[1]:g} -> {change[2]:.3g} L)")
    return Finding(worst, lines)


def deviation_signs(key, name):
    """Notes: the sign of the fitted deviation of law ``key`` at each ``B``."""
    def notes(ev):
        signs = [r["fit"].sign for r in ev.exponents
                 if r["law"].key == key and r["fit"] is not None]
        if not signs:
            return []
        return [f"sign of {name}: " + ", ".join("+" if s > 0 else "-" for s in signs)]
    return notes


def per_run(scene, value_of, describe):
    """Measure: ``value_of(runs, row)`` of every run of ``scene`` (the finding's value, a list)
    and ``describe(values, rows)``, the lines."""
    def measure(ev):
        rows = ev.runs.select(scene)
        if not rows:
            return None
        values = [value_of(ev.runs, row) for row in rows]
        return Finding(values, describe(values, rows))
    return measure


def centre_distance_drift(runs, row):
    """The change of the centre distance over the run, ``L`` (< 0: approach)."""
    separation = runs.series(row)["com_separation"]
    return separation[-1] - separation[0]


def approach_lines(changes, rows):
    collided = sum(r.get("outcome") == "collide" for r in rows)
    return [f"{sum(c < 0 for c in changes)}/{len(rows)} runs approach (centre distance falls); "
            f"{collided} collided within t_end = {rows[0]['t_end']:g} tau_c"]


def relative_velocity(runs, row):
    """``v_r`` at ``T_SHORT`` (> 0: the upper filament is faster), ``L / tau_c``."""
    return value_at(runs.series(row), "v_r", "short")[0]


def faster_lines(v_r, rows):
    return [f"v_r > 0 at t = {T_SHORT:g} in {sum(v > 0 for v in v_r)}/{len(rows)} runs"]


def bending_difference(runs, row):
    """``A_upper - A_lower`` at the sample at or after ``T_SHORT``, ``L``."""
    s = runs.series(row)
    A = s["A"][min(int(np.searchsorted(s["t"], T_SHORT)), len(s["t"]) - 1)]
    return A[1] - A[0]


def bending_lines(differences, rows):
    more = sum(a > 0 for a in differences)
    return [f"A_upper - A_lower at t = {T_SHORT:g}: {more}/{len(rows)} runs positive, "
            f"range [{min(differences):.2e}, {max(differences):.2e}] L"]


def upper_bends(differences):
    """Rule: which filament bends more, or that it depends."""
    more = sum(a > 0 for a in differences)
    return ("upper bends more" if more == len(differences) else
            "upper bends less" if more == 0 else "depends on B, d")


def exponent_spread(key):
    """Measure: the spread over ``B`` of the fitted exponents of law ``key``."""
    def measure(ev):
        results = [r for r in ev.exponents if r["law"].key == key]
        exps = [r["fit"].exponent for r in results if r["fit"] is not None]
        if not results:
            return None
        if not exps:
            return Finding(None, [f"no exponent of {key} fitted"], verdict="no fit")
        spread = max(exps) - min(exps)
        return Finding(spread, [f"exponents over B span {min(exps):.3f} .. {max(exps):.3f} "
                                f"(spread {spread:.3f})"])
    return measure


def _outcomes(ev, names, B_max=None, B_min=None):
    chosen = [p for p in ev.points if (B_max is None or p["B"] <= B_max)
              and (B_min is None or p["B"] >= B_min)]
    return sum(p["outcome"] in names for p in chosen), len(chosen)


def small_B_approach(ev):
    """Free scene-III runs with ``B <= 5``: how many approach or collide, of how many."""
    if not ev.points:
        return None
    k, n = _outcomes(ev, ("approach", "collide"), B_max=5)
    return Finding((k, n) if n else None, [f"{k}/{n} runs with B <= 5 approach or collide"])


def threshold_brackets(ev):
    """The bracket of ``B*(d)`` per ``d``; the value is how many are closed."""
    if not ev.brackets:
        return None
    lines, found = [], 0
    for d, b in sorted(ev.brackets.items()):
        if b.lo is not None and b.hi is not None:
            found += 1
            lines.append(f"d = {d:g}: B* in [{b.lo:.4g}, {b.hi:.4g}] (ratio {b.ratio:.3f}, "
                         f"estimate {b.estimate:.4g}{'' if b.monotone else ', non-monotone'})")
        else:
            lines.append(f"d = {d:g}: open (lo {b.lo}, hi {b.hi}; "
                         f"unclassified {list(b.unclassified)[:4]})")
    return Finding(found, lines)


def large_B_unsteady(ev):
    """Free scene-III runs with ``B >= 1000``: how many are unsteady (and failed)."""
    if not ev.points:
        return None
    k, n = _outcomes(ev, ("unsteady",), B_min=1000)
    f, _ = _outcomes(ev, ("failed",), B_min=1000)
    return Finding(k if n else None,
                   [f"{k}/{n} runs with B >= 1000 unsteady, {f} failed (Oseen singularity)"])


#: Large-B regime (jobs/paper_largeB.toml): RPY runs, tail = last half of the run.
LARGE_B_MIN = 100.0
#: An interior extremum of a tail mean counts when it differs from both neighbours by more
#: than ``EXTREMUM_SIGMAS`` times the sum of their tail standard deviations.
EXTREMUM_SIGMAS = 1.0
#: A conformation is "unsteady" when a tail standard deviation of D exceeds this fraction of
#: |D|'s tail mean, or when the phase rule calls the run unsteady.
UNSTEADY_RELATIVE = 0.1


def large_B_tails(ev):
    """``{d: [(B, v_x mean, v_x std, D mean, D std, outcome)]}`` over the tail (last half) of
    the free, straight scene-III RPY runs with ``B >= LARGE_B_MIN``, increasing ``B``; ``D`` of
    filament 1. Failed runs are left out."""
    outcome_of = {(p["source"], p["name"]): p["outcome"] for p in ev.points}
    table = {}
    for row in ev.runs.select("III", pinned=False):
        if row.get("mobility") != "rpy" or float(row["B"]) < LARGE_B_MIN:
            continue
        s = ev.runs.series(row)
        t = np.asarray(s["t"], dtype=float)
        if t.size < 4 or "v_x" not in s or "D" not in s:
            continue
        tail = t >= t[-1] - 0.5 * (t[-1] - t[0])
        v_x = np.asarray(s["v_x"], dtype=float)[tail]
        D = np.asarray(s["D"], dtype=float).reshape(len(t), -1)[tail, 0]
        table.setdefault(round(float(row["d"]), 9), []).append(
            (float(row["B"]), float(np.mean(v_x)), float(np.std(v_x)), float(np.mean(D)),
             float(np.std(D)), outcome_of.get((row["_source"], row["name"]), "-")))
    return {d: sorted(rows) for d, rows in sorted(table.items())}


def _interior_extrema(rows, mean, std):
    """``B`` of the significant interior extrema of ``|mean|`` (minima and maxima)."""
    found = []
    for a, b, c in zip(rows, rows[1:], rows[2:]):
        left, mid, right = abs(a[mean]), abs(b[mean]), abs(c[mean])
        band_l = EXTREMUM_SIGMAS * (a[std] + b[std])
        band_r = EXTREMUM_SIGMAS * (b[std] + c[std])
        if (mid < left - band_l and mid < right - band_r) or (
                mid > left + band_l and mid > right + band_r):
            found.append(b[0])
    return found


def large_B_minimum(ev):
    """v_x(B) and D(B) over the tail at large B: where |tail mean| has a significant interior
    extremum (``_interior_extrema``). Value: the observables (``v_x``, ``D``) with an
    extremum at ``1000 <= B <= 10000`` at some ``d``; None with fewer than 3 ``B`` per ``d``."""
    table = large_B_tails(ev)
    if not table:
        return None
    lines, near, per_d = [], set(), []
    for d, rows in table.items():
        lines.append(f"d = {d:g} (RPY, repel; tail = last half): B: v_x mean ± std | "
                     f"D_1 mean ± std | outcome")
        for B, vm, vs, Dm, Ds, outcome in rows:
            lines.append(f"  B = {B:g}: {vm:+.4f} ± {vs:.4f} | {Dm:+.4f} ± {Ds:.4f} | {outcome}")
        ext_v, ext_D = _interior_extrema(rows, 1, 2), _interior_extrema(rows, 3, 4)
        per_d.append(f"d = {d:g}: |v_x| extrema at B = {ext_v or 'none'}, "
                     f"|D_1| extrema at B = {ext_D or 'none'}")
        for name, found in (("v_x", ext_v), ("D", ext_D)):
            if any(1000.0 <= B <= 10000.0 for B in found):
                near.add(name)
    if all(len(rows) < 3 for rows in table.values()):
        return Finding(None, lines)
    return Finding(tuple(sorted(near)), lines + per_d)


def _minimum_rule(names):
    if len(names) == 2:
        return "reproduced"
    return "contradicted" if not names else f"partly ({names[0]} only)"


def large_B_settling(ev):
    """Conformations at B >= 1e4: unsteady if the phase rule says so or D's tail spread
    exceeds ``UNSTEADY_RELATIVE`` of its mean. Value: ``(unsteady, of)``."""
    table = large_B_tails(ev)
    chosen = [(d, r) for d, rows in table.items() for r in rows if r[0] >= 1e4]
    if not chosen:
        return None
    lines, k = [], 0
    for d, (B, vm, vs, Dm, Ds, outcome) in chosen:
        unsteady = outcome == "unsteady" or Ds > UNSTEADY_RELATIVE * abs(Dm)
        k += unsteady
        lines.append(f"d = {d:g}, B = {B:g}: D_1 tail {Dm:+.4f} ± {Ds:.4f} "
                     f"(spread/|mean| {Ds / abs(Dm) if Dm else math.inf:.3g}), "
                     f"{outcome} -> {'unsteady' if unsteady else 'settled'}")
    return Finding((k, len(chosen)), lines)


def _settling_rule(kn):
    k, n = kn
    if k == n:
        return "reproduced"
    return "contradicted" if k == 0 else f"partly ({k}/{n} unsteady)"


#: The claims of docs/model.md §7, point by point, in the paper's order.
CLAIMS = (
    Claim("Single filament: A grows linearly with B for B < 50", "A(B)"),
    Claim("Single filament: A saturates near B ~ 200", saturation_exponent,
          holds_if(lambda slope: slope < 0.3)),
    Claim("Single filament: W-shaped shapes (two minima) beyond saturation", first_W_shape,
          _W_rule),
    Claim("Tilted filament turns perpendicular in a time ~ 1/B", "t_turn(B)",
          no_data="no data (add single runs with tilt)", notes=turning_notes),
    Claim("Scene I: the filaments keep their separation d", centre_distance_change,
          per_B(lambda change: change < 0.05)),
    Claim("Scene I: A changes with d as d^-3", "A/A0-1 (I)"),
    Claim("Scene I: v increases above v0 as d^-1", "v/v0-1 (I)",
          notes=deviation_signs("v/v0-1 (I)", "v - v0")),
    Claim("Scene II: the filaments approach and eventually collide",
          per_run("II", centre_distance_drift, approach_lines),
          holds_if(lambda changes: all(c < 0 for c in changes))),
    Claim("Scene II: v_r ~ d^-2", "v_r (II)"),
    Claim("Scene II: v ~ d^-1", "v/v0-1 (II)"),
    Claim("Scene II: the upper filament moves faster",
          per_run("II", relative_velocity, faster_lines),
          holds_if(lambda v_r: all(v > 0 for v in v_r))),
    Claim("Scene II: the upper filament bends less (one place) / more (another)",
          per_run("II", bending_difference, bending_lines), upper_bends),
    Claim("Scene III short times: D ~ d^-2", "D (III)"),
    Claim("Scene III short times: A changes as d^-2", "A/A0-1 (III)"),
    Claim("Scene III short times: v_s - v0 ~ d^-1", "v_s/v0-1 (III)"),
    Claim("Scene III short times: v_s - v0 nearly independent of B",
          exponent_spread("v_s/v0-1 (III)"), holds_if(lambda spread: spread <= 0.2)),
    Claim("Scene III long times: at small B the filaments approach", small_B_approach,
          holds_if(lambda kn: kn[0] == kn[1])),
    Claim("Scene III: omega ~ d^-2 far (pinned)", "omega far (III pinned)"),
    Claim("Scene III: omega ~ d^-1/2 near (pinned)", "omega near (III pinned)"),
    Claim("Scene III: v_x ~ d^-1", "v_x (III)"),
    Claim("Scene III: above a threshold B*(d) the filaments separate", threshold_brackets,
          holds_if(lambda closed: closed > 0)),
    Claim("Scene III: at very large B the motion is unsteady", large_B_unsteady,
          lambda unsteady: "reproduced" if unsteady else "not seen"),
    Claim("Scene III large B: v_x and D reach an extremum near B ~ 3000 and fall again",
          large_B_minimum, _minimum_rule,
          no_data="no data (jobs/paper_largeB.toml)"),
    Claim("Scene III large B: the conformations never settle (B >= 1e4)", large_B_settling,
          _settling_rule, no_data="no data (jobs/paper_largeB.toml)"),
)


def judge(claim, ev):
    """``(text, verdict, [detail lines])`` of one claim."""
    if isinstance(claim.measure, str):
        results = [r for r in ev.exponents if r["law"].key == claim.measure]
        lines = law_lines(ev.exponents, claim.measure)
        if claim.notes is not None:
            lines += claim.notes(ev)
        verdict_text = (combined([r["verdict"] for r in results]) if results
                        else claim.no_data)
        return claim.text, verdict_text, lines
    finding = claim.measure(ev)
    if finding is None:
        return claim.text, claim.no_data, []
    if finding.verdict is not None:
        verdict_text = finding.verdict
    elif finding.value is None:
        verdict_text = claim.no_data
    else:
        verdict_text = claim.rule(finding.value)
    return claim.text, verdict_text, list(finding.lines)


def claims(runs, exponents, points, brackets):
    """``[(claim, verdict, [detail lines])]`` for every row of ``CLAIMS``."""
    ev = Evidence(runs, exponents, points, brackets)
    return [judge(claim, ev) for claim in CLAIMS]
