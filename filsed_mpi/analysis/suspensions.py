"""Suspensions of filaments in a periodic box in a gathered sweep (docs/suspensions.md): the
mean settling speed against the number density, orientation, velocity fluctuations and
streamers, from the run files (analysis solves nothing).

Per suspension task with a run file (``suspension_rows``, ``COLUMNS``): its ``B``, ``N``,
``filaments``, ``number_density`` (``n L^3``; from ``box`` where the sweep gave that),
``box`` (L), ``seed``, ``outcome`` and ``t_final`` (the last sample, tau_c); the time
average over the second half of the run (``t >= t_final / 2``, ``time_average``) of
``v_mean``, ``v_rms_z``, ``v_rms_h``, ``cos2`` and ``S_h`` (``QUANTITIES``) with its standard
error by blocking (``observables.blocked_mean``: NaN below ``statistics.MIN_SAMPLES``
samples, 0 for a constant series); ``v_single`` and ``v_vertical``, an isolated horizontal
and vertical filament's speed in free space of the same ``N`` and ``B`` (the run's extras,
L/tau_c); ``ratio = v_mean / v_single`` with its error ``v_mean_error / v_single``.

``summary_rows`` (``SUMMARY_COLUMNS``): per ``(B, N, filaments, number_density)`` over the
usable seeds (outcome not failed or inaccurate): their number and, per quantity, the mean of
the time averages and its 95% Student-t interval over seeds (``ensembles.mean_interval``; one
seed: NaN, said in ``note``). An interval from fewer than ``FEW_SEEDS`` (3) seeds is kept as
computed, and said to be wide: with 2 seeds it is the mean +- 12.7 standard errors (Student's
t at 1 degree of freedom), and a bound of a positive quantity (a speed, ``v_rms``, ``S_h``) may
fall below 0; ``note``, the report's table and verdicts and ``gather``'s lines say so, and the
figures draw such bars whole on linear axes (``errorbar``: on a log axis the part at or below 0
becomes an arrow at the axis' bottom, never hidden).

Figures (``FIGURES``): ``suspension_speed``, ``suspension_orientation``,
``suspension_streamers``, ``suspension_fluctuations``. ``report_section``: the summary table,
the figures and verdicts computed from the summary.
"""
import math

import numpy as np
from scipy import stats

from . import plots
from .ensembles import mean_interval
from .measure import UNUSABLE
from ..simulation.fields import unit_of
from ..simulation.observables import blocked_mean
from ..store.runfile import read_extras, read_series

#: The suspension-wide series averaged over the second half of a run.
QUANTITIES = ("v_mean", "v_rms_z", "v_rms_h", "cos2", "S_h")
#: Their units (L/tau_c for speeds, 1 for the rest).
QUANTITY_UNITS = {"v_mean": "L/tau_c", "v_rms_z": "L/tau_c", "v_rms_h": "L/tau_c",
                  "cos2": "1", "S_h": "1", "ratio": "1"}
#: Grouping of the summary: the tasks of one group differ only in the seed.
GROUP = ("B", "N", "filaments", "number_density")
#: Seeds from which an interval over seeds is no longer called wide: below this (2 seeds) the
#: 95% Student-t factor is 12.7 (4.3 at 3 seeds), and the summary says so.
FEW_SEEDS = 3
#: Isotropic ``<cos^2 theta>``; Poisson ``S_h``.
ISOTROPIC_COS2 = 1.0 / 3.0
POISSON_S = 1.0

COLUMNS = (("name", "B", "N", "filaments", "number_density", "box", "seed", "outcome",
            "t_final", "samples")
           + tuple(c for q in QUANTITIES for c in (q, f"{q}_error"))
           + ("v_single", "v_vertical", "ratio", "ratio_error"))
#: The config fields' units from the registry (``number_density``: ``1``, the dimensionless
#: ``n L^3``).
CONFIG_UNITS = {name: unit_of(name) for name in ("B", "N", "filaments", "number_density",
                                                  "box", "seed")}
UNITS = dict(CONFIG_UNITS, **{q: QUANTITY_UNITS[q] for q in QUANTITIES},
             **{f"{q}_error": QUANTITY_UNITS[q] for q in QUANTITIES},
             t_final="tau_c", samples="1",
             v_single="L/tau_c", v_vertical="L/tau_c", ratio="1", ratio_error="1")

SUMMARY_QUANTITIES = QUANTITIES + ("ratio",)
SUMMARY_COLUMNS = (GROUP + ("seeds",)
                   + tuple(c for q in SUMMARY_QUANTITIES
                           for c in (q, f"{q}_ci95_lo", f"{q}_ci95_hi"))
                   + ("v_single", "v_vertical", "vertical_ratio", "note"))
SUMMARY_UNITS = dict({c: QUANTITY_UNITS[q] for q in SUMMARY_QUANTITIES
                      for c in (q, f"{q}_ci95_lo", f"{q}_ci95_hi")},
                     **{g: CONFIG_UNITS[g] for g in GROUP}, seeds="1", v_single="L/tau_c",
                     v_vertical="L/tau_c", vertical_ratio="1")


def time_average(t, x) -> tuple:
    """``(mean, standard error, samples)`` of the finite samples of ``x`` at
    ``t >= t[-1] / 2`` (blocking, ``observables.blocked_mean``); NaN for none."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if t.size == 0:
        return math.nan, math.nan, 0
    window = x[(t >= 0.5 * t[-1]) & np.isfinite(x)]
    if window.size == 0:
        return math.nan, math.nan, 0
    mean, error = blocked_mean(window)
    return float(mean), float(error), int(window.size)


def _edges(row):
    """The box edges of a task's row (L), or None."""
    box = row.get("box")
    if isinstance(box, str):
        box = box.strip("[]() ").replace(",", " ").split()
    try:
        return [float(x) for x in box]
    except (TypeError, ValueError):
        return None


def _density(row, filaments):
    """``n L^3`` of the row, or ``filaments / (Lx Ly Lz)`` where the sweep gave the box."""
    if row.get("number_density") not in (None, ""):
        return float(row["number_density"])
    edges = _edges(row)
    return filaments / float(np.prod(edges)) if edges else math.nan


#: The series drawn against time (``orientation_figure``, ``streamer_figure``).
TIME_SERIES = ("cos2", "S_h")


def suspension_rows(rows):
    """One row (``COLUMNS``) per suspension task of gathered ``rows`` (``measure.collect``)
    with a run file."""
    out = []
    for row in rows:
        if row.get("scene") != "suspension" or row.get("_path") is None:
            continue
        series = read_series(row["_path"])
        extras = read_extras(row["_path"])
        t = series["t"]
        M = int(series["v"].shape[1])
        edges = _edges(row)
        r = dict(name=row["name"], B=float(row["B"]), N=int(row["N"]), filaments=M,
                 number_density=_density(row, M),
                 box=" ".join(f"{x:.10g}" for x in edges) if edges else None,
                 seed=row.get("seed"),
                 outcome=row.get("outcome"), t_final=float(t[-1]) if len(t) else math.nan,
                 _path=row["_path"],
                 # the series the time figures draw, kept: the run file is read once
                 _series={k: series[k] for k in ("t",) + TIME_SERIES if k in series})
        for q in QUANTITIES:
            r[q], r[f"{q}_error"], r["samples"] = time_average(t, series[q])
        r["v_single"] = float(extras.get("v_single", math.nan))
        r["v_vertical"] = float(extras.get("v_vertical", math.nan))
        r["ratio"] = r["v_mean"] / r["v_single"]
        r["ratio_error"] = r["v_mean_error"] / abs(r["v_single"])
        out.append(r)
    return out


def _groups(srows):
    """``{key: [rows]}`` of the usable rows by ``GROUP``, sorted."""
    groups = {}
    for r in srows:
        if r["outcome"] not in UNUSABLE:
            groups.setdefault(tuple(r[g] for g in GROUP), []).append(r)
    return dict(sorted(groups.items()))


def summary_rows(srows):
    """One row (``SUMMARY_COLUMNS``) per ``GROUP`` of ``suspension_rows``: over its usable
    seeds the mean of each time average and its 95% interval (NaN for one seed)."""
    out = []
    for key, members in _groups(srows).items():
        s = dict(zip(GROUP, key), seeds=len(members))
        for q in SUMMARY_QUANTITIES:
            mean, _, lo, hi = mean_interval([m[q] for m in members])
            s[q], s[f"{q}_ci95_lo"], s[f"{q}_ci95_hi"] = mean, lo, hi
        s["v_single"] = float(np.mean([m["v_single"] for m in members]))
        s["v_vertical"] = float(np.mean([m["v_vertical"] for m in members]))
        s["vertical_ratio"] = s["v_vertical"] / s["v_single"]
        s["note"] = few_seeds_note(len(members))
        out.append(s)
    return out


def few_seeds_note(seeds) -> str:
    """The summary's ``note`` for an interval over ``seeds`` seeds: empty from ``FEW_SEEDS``."""
    if seeds == 1:
        return "one seed: no interval"
    if 1 < seeds < FEW_SEEDS:
        t = float(stats.t.ppf(0.975, seeds - 1))
        return (f"{seeds} seeds: a wide interval (mean +- {t:.3g} standard errors); bounds "
                f"below 0 of a positive quantity as computed")
    return ""


def few_seeds(s) -> bool:
    """Whether the summary row ``s`` has an interval from fewer than ``FEW_SEEDS`` seeds."""
    return 1 < s["seeds"] < FEW_SEEDS


def _by_B(summary):
    out = {}
    for s in summary:
        out.setdefault((s["B"], s["N"], s["filaments"]), []).append(s)
    return {k: sorted(v, key=lambda s: s["number_density"]) for k, v in sorted(out.items())}


def _bars(sel, q, scale=1.0):
    """``(y, lo, hi)`` of ``q`` and its 95% interval over seeds, divided by ``scale`` (NaN
    bounds with one seed)."""
    y = np.array([s[q] for s in sel], dtype=float) / scale
    lo = np.array([s[f"{q}_ci95_lo"] for s in sel], dtype=float) / scale
    hi = np.array([s[f"{q}_ci95_hi"] for s in sel], dtype=float) / scale
    return y, lo, hi


def errorbar(ax, x, y, lo, hi, **style):
    """``ax.errorbar`` of ``y`` with the interval ``[lo, hi]`` (no bar where a bound is NaN:
    one seed), every bar whole on a linear axis, a bound below 0 included (an interval of
    few seeds is shown as computed). On a log ``y`` axis a bound at or below 0 has no place:
    its bar is drawn down to the axis' bottom, where a downward arrow says that it goes on
    (to ``lo <= 0``); the bottom is a third of the smallest positive value drawn. Returns
    the ``ErrorbarContainer``."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    below = np.zeros(y.shape, dtype=bool)
    if ax.get_yscale() == "log":
        below = np.isfinite(lo) & (lo <= 0)
        shown = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in (y, lo, hi)])
        if below.any() and shown.size:
            bottom = float(shown.min()) / 3.0
            lo = np.where(below, bottom, lo)
            ax.set_ylim(bottom=bottom)
    yerr = np.vstack([np.nan_to_num(y - lo), np.nan_to_num(hi - y)])
    bars = ax.errorbar(x, y, yerr=yerr, **style)
    if below.any():
        ax.plot(x[below], lo[below], "v", ms=4, color=bars.lines[0].get_color(),
                clip_on=False)
    return bars


def _legend(ax, summary):
    """The legend; its title says so where an interval is from fewer than ``FEW_SEEDS``
    seeds (drawn as computed, below 0 included: a line at 0 shows where that is)."""
    few = any(few_seeds(s) for s in summary)
    if few and ax.get_yscale() == "linear":
        ax.axhline(0.0, color="0.6", lw=0.6)
    ax.legend(fontsize="x-small", frameon=False, title_fontsize="x-small",
              title=f"intervals of < {FEW_SEEDS} seeds: wide, as computed" if few else None)


def _label(key, keys):
    B, N, M = key
    several = len({k[1:] for k in keys}) > 1
    return f"B = {B:g}" + (f", N = {N}, M = {M}" if several else "")


def speed_figure(summary):
    """``v_mean / v_single`` against ``n L^3`` per ``B`` with the 95% intervals over seeds;
    the isolated horizontal filament (1) and the isolated vertical one
    (``v_vertical / v_single``, dashed, per ``B``)."""
    fig, ax = plots.new_figure()
    groups = _by_B(summary)
    ax.axhline(1.0, color="k", lw=0.8)
    for k, (key, sel) in enumerate(groups.items()):
        colour = f"C{k}"
        errorbar(ax, [s["number_density"] for s in sel], *_bars(sel, "ratio"), fmt="o-", ms=3,
                 lw=1, capsize=2, color=colour, label=_label(key, groups))
        ax.axhline(sel[0]["vertical_ratio"], color=colour, ls="--", lw=0.8)
    ax.set_xlabel(r"$n L^3$")
    ax.set_ylabel(r"$\langle v \rangle / v_{\mathrm{single}}$")
    _legend(ax, summary)
    return fig


def fluctuation_figure(summary):
    """``v_rms_z / v_single`` (filled, solid) and ``v_rms_h / v_single`` (open, dotted) against
    ``n L^3`` per ``B``."""
    fig, ax = plots.new_figure()
    groups = _by_B(summary)
    for k, (key, sel) in enumerate(groups.items()):
        x = [s["number_density"] for s in sel]
        single = np.array([s["v_single"] for s in sel])
        for q, face, fmt, name in (("v_rms_z", f"C{k}", "o-", "vertical"),
                                   ("v_rms_h", "none", "o:", "horizontal")):
            errorbar(ax, x, *_bars(sel, q, single), fmt=fmt, ms=3, lw=1, capsize=2,
                     color=f"C{k}", mfc=face,
                     label=f"{_label(key, groups)}, {name}")
    ax.set_xlabel(r"$n L^3$")
    ax.set_ylabel(r"$v_{rms} / v_{\mathrm{single}}$")
    _legend(ax, summary)
    return fig


def seed_mean_series(srows, quantity):
    """``{(B, N, filaments, number_density): (t, mean over seeds, seeds)}`` of one series of
    the usable runs of each group, on the time grid of its shortest run (linear
    interpolation)."""
    out = {}
    for key, members in _groups(srows).items():
        series = [m["_series"] for m in members]
        t = min((s["t"] for s in series), key=len)
        values = [np.interp(t, s["t"], s[quantity]) for s in series]
        out[key] = (t, np.mean(values, axis=0), len(values))
    return out


def _time_figure(srows, quantity, reference, reference_label, ylabel):
    fig, ax = plots.new_figure()
    curves = seed_mean_series(srows, quantity)
    several = len({k[1:3] for k in curves}) > 1
    for key, (t, y, seeds) in curves.items():
        B, N, M, n = key
        label = f"B = {B:g}, $nL^3$ = {n:g}" + (f", N = {N}, M = {M}" if several else "")
        ax.plot(t, y, "-", lw=1.2, label=f"{label} ({seeds} seeds)")
    ax.axhline(reference, color="k", ls=":", lw=1, label=reference_label)
    ax.set_xlabel(r"$t$ [$\tau_c$]")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize="xx-small", frameon=False)
    return fig


def orientation_figure(srows):
    """``<cos^2 theta>`` with gravity against time per ``(B, n L^3)``, the mean over seeds;
    the isotropic 1/3."""
    return _time_figure(srows, "cos2", ISOTROPIC_COS2, "isotropic 1/3",
                        r"$\langle\cos^2\theta\rangle$")


def streamer_figure(srows):
    """``S_h`` against time per ``(B, n L^3)``, the mean over seeds; Poisson 1."""
    return _time_figure(srows, "S_h", POISSON_S, "Poisson 1", r"$S_h$")


#: ``(stem, drawing function, takes the summary (else the task rows), caption)``.
FIGURES = (
    ("suspension_speed", speed_figure, True,
     "suspensions: mean settling speed over the isolated horizontal filament's against n L^3 "
     "per B (95% intervals over seeds, none with one seed, wide and drawn as computed with "
     "fewer than 3); solid line 1, dashed: the isolated vertical filament"),
    ("suspension_orientation", orientation_figure, False,
     "suspensions: <cos^2 theta> of the end-to-end vectors with gravity against time, mean "
     "over seeds, per (B, n L^3); dotted: isotropic 1/3"),
    ("suspension_streamers", streamer_figure, False,
     "suspensions: horizontal structure factor S_h of the filament centres at the smallest "
     "wave vectors against time, mean over seeds; dotted: Poisson 1"),
    ("suspension_fluctuations", fluctuation_figure, True,
     "suspensions: vertical (filled) and horizontal (open) velocity fluctuations over the "
     "isolated filament's speed against n L^3 per B (95% intervals over seeds, wide and drawn "
     "as computed with fewer than 3)"),
)


def figures(srows, summary):
    """``[(stem, Figure, caption)]`` of ``FIGURES``."""
    return [(stem, make(summary if of_summary else srows), caption)
            for stem, make, of_summary, caption in FIGURES]


def _g(x, digits=3):
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}g}"


def _interval(s, q, digits=3, mark=True):
    """``mean [lo, hi]`` of ``q``; ``mark``: followed by ``(2 seeds)`` where the interval is
    from fewer than ``FEW_SEEDS`` seeds."""
    lo, hi = s[f"{q}_ci95_lo"], s[f"{q}_ci95_hi"]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{_g(s[q], digits)} (one seed)"
    return f"{_g(s[q], digits)} [{_g(lo, digits)}, {_g(hi, digits)}]" + (
        f" ({s['seeds']} seeds)" if mark and few_seeds(s) else "")


def compare(s, q, reference):
    """``"above"``, ``"below"`` or ``"consistent with"`` ``reference`` by the 95% interval of
    ``q`` over seeds; ``"no interval"`` with one seed."""
    lo, hi = s[f"{q}_ci95_lo"], s[f"{q}_ci95_hi"]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "no interval"
    return "above" if lo > reference else "below" if hi < reference else "consistent with"


def _where(s, several):
    return f"B = {s['B']:g}, n L^3 = {s['number_density']:g}" + (
        f", N = {s['N']}, M = {s['filaments']}" if several else "")


def verdicts(summary):
    """Numbered verdict lines computed from ``summary_rows``: mean speed against the isolated
    filament's, alignment against 1/3, streamers against Poisson, the effect of flexibility
    on streamers at equal ``(N, M, n L^3)``, and the anisotropy of the fluctuations."""
    several = len({(s["N"], s["filaments"]) for s in summary}) > 1
    lines = []
    speed = {"above": "exceeds", "below": "is below", "consistent with": "is consistent with",
             "no interval": "has no interval against"}
    for s in summary:
        lines.append(f"mean speed {speed[compare(s, 'ratio', 1.0)]} the isolated horizontal "
                     f"filament's at {_where(s, several)}: ratio {_interval(s, 'ratio')} "
                     f"(isolated vertical: {_g(s['vertical_ratio'])})")
    align = {"above": "aligned with gravity", "below": "tilted towards the horizontal",
             "consistent with": "isotropic within the interval", "no interval": "one seed"}
    for s in summary:
        lines.append(f"alignment with gravity at {_where(s, several)}: cos2 = "
                     f"{_interval(s, 'cos2')} against 1/3: {align[compare(s, 'cos2', 1 / 3)]}")
    streamers = {"above": "streamers (above Poisson)", "below": "more uniform than Poisson",
                 "consistent with": "no streamers resolved", "no interval": "one seed"}
    for s in summary:
        lines.append(f"streamers at {_where(s, several)}: S_h = {_interval(s, 'S_h')} against "
                     f"1: {streamers[compare(s, 'S_h', POISSON_S)]}")
    by_state = {}
    for s in summary:
        by_state.setdefault((s["N"], s["filaments"], s["number_density"]), []).append(s)
    for (N, M, n), sel in sorted(by_state.items()):
        if len(sel) < 2:
            continue
        stiff, floppy = min(sel, key=lambda s: s["B"]), max(sel, key=lambda s: s["B"])
        if math.isfinite(stiff["S_h_ci95_hi"]) and math.isfinite(floppy["S_h_ci95_lo"]):
            word = ("lower: flexibility suppresses streamers"
                    if floppy["S_h_ci95_hi"] < stiff["S_h_ci95_lo"] else
                    "higher: flexibility enhances streamers"
                    if floppy["S_h_ci95_lo"] > stiff["S_h_ci95_hi"] else
                    "intervals overlap: no effect of flexibility resolved")
        else:
            word = "one seed: not compared"
        lines.append(f"flexibility at n L^3 = {n:g}" + (f", N = {N}, M = {M}" if several else "")
                     + f": S_h = {_interval(floppy, 'S_h')} at B = {floppy['B']:g} against "
                     f"{_interval(stiff, 'S_h')} at B = {stiff['B']:g}: {word}")
    for s in summary:
        anisotropy = s["v_rms_z"] / s["v_rms_h"] if s["v_rms_h"] else math.nan
        lines.append(f"velocity fluctuations at {_where(s, several)}: v_rms_z / v_single = "
                     f"{_g(s['v_rms_z'] / s['v_single'])}, v_rms_h / v_single = "
                     f"{_g(s['v_rms_h'] / s['v_single'])}, vertical over horizontal "
                     f"{_g(anisotropy)}")
    return [f"{k}. {line}" for k, line in enumerate(lines, 1)]


def report_section(srows, summary, stems=()):
    """Markdown lines of the suspensions section of ``report.md``: the summary table, the
    figures ``stems`` and the verdicts."""
    if not srows:
        return []
    dropped = [r for r in srows if r["outcome"] in UNUSABLE]
    md = ["## Suspensions", "",
          f"{len(srows)} suspension runs ({len(dropped)} failed or inaccurate, left out of the "
          f"summary). Time averages over the second half of each run (t >= t_final/2) with "
          f"blocking errors in suspensions.csv; means over seeds with 95% Student-t intervals "
          f"in suspensions_summary.csv (units in the *.units.csv sidecars); speeds in units of "
          f"v_single, the isolated horizontal filament's in free space (docs/suspensions.md).", "",
          "| B | N | M | n L^3 | seeds | v_mean/v_single | v_vertical/v_single | v_rms_z (L/tau_c) | "
          "v_rms_h (L/tau_c) | cos2 | S_h |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        cells = [_interval(s, q, mark=False) for q in ("ratio", "v_rms_z", "v_rms_h", "cos2",
                                                       "S_h")]
        seeds = f"{s['seeds']} (< {FEW_SEEDS})" if few_seeds(s) else f"{s['seeds']}"
        md.append(f"| {s['B']:g} | {s['N']} | {s['filaments']} | {s['number_density']:g} | "
                  f"{seeds} | {cells[0]} | {_g(s['vertical_ratio'])} | {cells[1]} | "
                  f"{cells[2]} | {cells[3]} | {cells[4]} |")
    few = [s for s in summary if few_seeds(s)]
    if few:
        md += ["", f"{len(few)} of {len(summary)} rows have their intervals from fewer than "
                   f"{FEW_SEEDS} seeds (seeds marked `< {FEW_SEEDS}`): with 2 seeds a 95% "
                   f"Student-t interval is the mean +- 12.7 standard errors, so wide that a "
                   f"bound of a positive quantity (v_mean, v_rms, cos2, S_h) can fall below 0. "
                   f"They are shown as computed, not clipped; their verdicts say `(2 seeds)` "
                   f"and rest on little: run more seeds before reading them."]
    md += ["", "Verdicts (from the table; an interval is over seeds, one seed gives none):", ""]
    md += verdicts(summary)
    if stems:
        md += [""] + [f"![{stem}](figures/{stem}.png)" for stem in stems]
    return md
