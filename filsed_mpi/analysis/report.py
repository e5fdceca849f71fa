"""The paper, from one sweep directory: exponents, phase diagram, figures and ``report.md``.

``write_report(directory)`` (run by ``python -m filsed_mpi gather DIR`` after
``table.gather``) reads the sweep tree (``measure.collect``: the results table of ``DIR`` and of
every sweep directory nested in it, the run file of every finished task), judges the laws and
claims of ``laws.py`` on it, and writes into ``DIR`` (paths from ``store.sweepdir``):

- ``exponents.csv``: one row per power law of docs/model.md §7 the data cover (``laws.LAWS``)
  and per ``B``: fitted exponent, standard error, 95% interval, fit window, number of points,
  the paper's exponent, the verdict (``laws.verdict``), and for scene III the exponent against
  the centre distance ``d + L``.
- ``phase_diagram.csv``: every free (not pinned) scene-III run: ``d``, ``B``, outcome
  (``measure.classify_run``: ``phases.classify_pair``, or ``failed`` for runs that failed
  numerically: their own category, never dropped); ``threshold.csv``: per ``d`` the bracket of
  ``B*(d)`` (``phases.threshold_bracket``).
- ``ensembles.csv`` (``analysis.ensembles``), when the tree holds seeded perturbed or noisy
  (``kT > 0``) runs: per ensemble (tasks differing only in the seed) every final observable's
  mean and 95% interval with its unit and its deterministic value, the U, W, other shape
  fractions with Wilson intervals, for scene III the outcome probabilities (also wide in
  ``phase_probabilities.csv``); ``*.units.csv`` sidecars and ``ensembles.h5`` (xarray, over
  the dimension ``row``); a section of ``report.md``; the figures of the W and U fractions
  against ``B``, of every observable's distribution per ensemble (``ensemble_*``), the phase
  diagram with a Peclet axis (``III_phase_diagram_Pe``) and ``P(together)`` against ``B``
  (``III_together_d*``).
- ``suspensions.csv`` and ``suspensions_summary.csv`` (``analysis.suspensions``), when the
  tree holds ``suspension`` runs: per task the time averages over the second half of the run
  of the mean speed, the velocity fluctuations, ``<cos^2 theta>`` and ``S_h``, per group of
  seeds their means with 95% intervals; ``*.units.csv`` sidecars; a section of ``report.md``;
  the figures ``suspension_speed``, ``suspension_orientation``, ``suspension_streamers``,
  ``suspension_fluctuations``.
- ``figures/*.png`` and ``*.pdf`` (``plots.py``), and ``report.md`` with all of it, the list
  of missing (pending, unfinished) and failed tasks, and the claims of docs/model.md §7 with
  their verdicts (``claims.CLAIMS``). A tree that holds no task of the paper's scenes
  (``PAPER_SCENES``: only suspensions or clouds, say) gets a ``report.md`` of what it holds:
  its sections (``## Suspensions`` first) and task lists, without the paper's exponents,
  threshold, claims and appendix, which would all be empty (``holds_paper``).

``print_summary`` is the part of ``gather`` that goes to stdout.
"""
import csv
import io
import logging
import os

from . import clouds, ensemble_figures, ensembles, plots, suspensions
from ..store.atomic import write_text
from .table import ResultsTable, units_csv_path, write_hdf5 as write_table_hdf5, \
    write_units_csv
from ..store.sweepdir import SweepDirectory, find_sweep_directories
from .claims import claims
from .laws import OUT_OF_RANGE, all_exponents, fmt
from .measure import MISSING, T_SHORT, UNUSABLE, Runs, collect, phase_points
from .report_figures import (_scene_label, make_figures, shape_figures,  # noqa: F401
                             write_shape_figures)
from ..simulation.scenes import PAIR_SCENES

__all__ = ["write_report", "print_summary", "make_figures", "shape_figures",
           "write_shape_figures", "exponent_row", "EXPONENT_COLUMNS"]

logger = logging.getLogger(__name__)

EXPONENT_COLUMNS = ("scene", "B", "quantity", "measurement", "exponent", "stderr", "ci95_lo",
                    "ci95_hi", "window_lo", "window_hi", "n_points", "n_usable",
                    "window_accepted", "window_shift", "paper", "verdict",
                    "exponent_vs_centre_distance", "stderr_vs_centre_distance", "note")
PHASE_COLUMNS = ("d", "B", "outcome", "reason", "source", "name")
#: The paper's scenes: a tree that holds tasks of none of them (only suspensions or clouds,
#: say) gets a report of what it holds, without the paper's exponents, threshold, claims and
#: appendix (``holds_paper``).
PAPER_SCENES = ("single",) + tuple(PAIR_SCENES)
THRESHOLD_COLUMNS = ("d", "B_lo", "B_hi", "ratio", "estimate", "resolved", "monotone")


def exponent_row(result):
    """The ``exponents.csv`` row of one ``laws.all_exponents`` result."""
    law, fit = result["law"], result["fit"]
    row = dict(scene=_scene_label(law), B="all" if result["B"] is None else result["B"],
               quantity=law.key, measurement=law.when, paper=law.expected,
               verdict=result["verdict"], note=result["reason"])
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
# report.md

#: The first line of ``sweep.spec.DEFAULT_SWEEP_TOML`` (analysis does not import sweep).
DEFAULT_SWEEP_MARKER = "# The default sweep of `mpirun -n 2 python -m filsed_mpi default`"


def _is_default_sweep(sweep):
    try:
        return sweep.read_spec().startswith(DEFAULT_SWEEP_MARKER)  # (never through a link)
    except (OSError, ValueError):
        return False


#: Scene order of ``findings`` (the order of docs/model.md §5).
_SCENES = ("single", "I", "II", "III")


def _span(values, digits=3):
    """``"x"`` or ``"x .. y"`` of the finite numbers among ``values`` (None if there are none)."""
    numbers = sorted(float(v) for v in values if isinstance(v, (int, float)) and v == v)
    if not numbers:
        return None
    low, high = f"{numbers[0]:.{digits}g}", f"{numbers[-1]:.{digits}g}"
    return low if low == high else f"{low} .. {high}"


def findings(rows) -> list:
    """What a sweep's tasks found, one line a scene (markdown list items): the mobility they
    ran with, how they ended (outcome counts), the range of the steady amplitude ``A`` (L) and
    speed ``v`` (L/tau_c) of the completed ones (filament 1), and when the colliding ones
    first touched (tau_c)."""
    lines = []
    scenes = sorted({r.get("scene") for r in rows if r.get("scene")},
                    key=lambda s: (_SCENES.index(s) if s in _SCENES else 99, str(s)))
    for scene in scenes:
        mine = [r for r in rows if r.get("scene") == scene]
        counts = {}
        for row in mine:
            counts[row.get("outcome")] = counts.get(row.get("outcome"), 0) + 1
        mobility = "/".join(sorted({str(r.get("mobility")) for r in mine if r.get("mobility")}))
        ended = ", ".join(f"{n} {outcome}" for outcome, n in sorted(counts.items(),
                                                                    key=lambda kv: -kv[1]))
        line = f"- scene {scene} ({mobility}, {len(mine)} tasks): {ended}"
        done = [r for r in mine if r.get("outcome") == "completed"]
        amplitude = _span(r.get("A", r.get("A_1")) for r in done)
        speed = _span(r.get("v", r.get("v_1")) for r in done)
        if amplitude and speed:
            line += f"; completed: A = {amplitude} L, v = {speed} L/tau_c"
        touched = _span(r.get("contact_time", r.get("t_final")) for r in mine
                        if r.get("outcome") == "collide")
        if touched:
            line += f"; first contact at t = {touched} tau_c"
        lines.append(line)
    return lines


def _scope_note(sweep, exponent_rows, rows=()):
    """The report's first words: for the default sweep what it found (``findings``), then
    what it can test (a smoke test of the pipeline, not the paper); any sweep with fits
    outside their laws' regime says how many (laws.reaches_regime)."""
    fitted = [r for r in exponent_rows if "exponent" in r]
    out = [r for r in fitted if r["verdict"] == OUT_OF_RANGE]
    md = []
    if _is_default_sweep(sweep):
        found = findings([r for r in rows if r.get("outcome") not in MISSING])
        if found:
            md += ["**What the default sweep found** (steady values at its t_end):", ""]
            md += found + [""]
        md += ["This is the default sweep, a test of the whole pipeline on every scene, not of "
               "the paper: its distances (d = 0.2 .. 2 L) and flexibilities (B = 10, 100, 1000) "
               "do not reach the asymptotic ranges of most of the paper's laws. Scene II runs "
               "with RPY: its pair approaches into the Oseen tension singularity "
               "(docs/model.md §2), where the Oseen dynamics has no solution. `make paper` "
               "(jobs/paper.toml, docs/paper.md) is the test of the paper.", ""]
    if out:
        md += [f"{len(out)} of {len(fitted)} fits are *{OUT_OF_RANGE}*: their window does not "
               f"reach the regime the law is stated for (far laws in d need d >= 3 L, near ones "
               f"d <= 0.5 L, small-B ones B <= 50: `analysis/laws.py`, `reaches_regime`); they "
               f"are neither reproduced nor contradicted.", ""]
    return md


def holds_paper(rows) -> bool:
    """Whether the tree's ``rows`` hold a task of a paper scene (``PAPER_SCENES``), finished
    or not; an empty tree counts as the paper's (its report says "no data" claim by claim)."""
    return not rows or any(r.get("scene") in PAPER_SCENES for r in rows)


def _held_scenes(rows):
    counts = {}
    for r in rows:
        counts[r.get("scene")] = counts.get(r.get("scene"), 0) + 1
    return ", ".join(f"{n} {scene}" for scene, n in sorted(counts.items(), key=str))


def _task_lists(missing, failed):
    md = []
    if missing:
        md += ["## Missing tasks (not in any fit or figure)", ""]
        md += [f"- `{r['name']}` ({r['outcome']}, in `{r['_source']}`)" for r in missing]
        md.append("")
    if failed:
        md += ["## Failed and inaccurate tasks (excluded from fits; `failed` in the phase "
               "diagram)", ""]
        md += [f"- `{r['name']}` ({r.get('outcome')}): {r.get('reason', '')}" for r in failed]
        md.append("")
    return md


def _exponent_table(exponent_rows):
    md = ["## Exponents (docs/model.md §7)", "",
          "| scene | B | quantity | measured | ± stderr | 95% interval | window | n | paper "
          "| verdict | vs d+L |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in exponent_rows:
        if "exponent" in row:
            md.append(f"| {row['scene']} | {fmt(row['B'])} | {row['quantity']} | "
                      f"{row['exponent']:.3f} | {row['stderr']:.3f} | "
                      f"[{row['ci95_lo']:.3f}, {row['ci95_hi']:.3f}] | "
                      f"[{row['window_lo']:g}, {row['window_hi']:g}] | {row['n_points']} | "
                      f"{row['paper']:g} | {row['verdict']} | "
                      + (f"{row['exponent_vs_centre_distance']:.3f} |"
                         if "exponent_vs_centre_distance" in row else "- |"))
        else:
            md.append(f"| {row['scene']} | {fmt(row['B'])} | {row['quantity']} | - | - | - | "
                      f"- | {row['n_usable']} | {row['paper']:g} | no fit: {row['note']} | - |")
    return md


def _threshold_table(bracket_rows, points):
    md = ["## Threshold B*(d) (scene III)", "", "| d | B_lo | B_hi | ratio | B* |",
          "|---|---|---|---|---|"]
    for row in bracket_rows:
        md.append(f"| {row['d']:g} | {fmt(row['B_lo'], 4)} | {fmt(row['B_hi'], 4)} | "
                  f"{fmt(row['ratio'], 4)} | {fmt(row['estimate'], 4)} |")
    counts = {}
    for p in points:
        counts[p["outcome"]] = counts.get(p["outcome"], 0) + 1
    return md + ["", "Outcomes: " + ", ".join(f"{n} {k}" for k, n in sorted(counts.items()))]


#: The appendix entries the report tabulates and the verdict on each (docs/paper.md, "The
#: appendix, formula by formula"; tests/test_theory.py checks both).
APPENDIX_VERDICTS = {"A.III": "correct", "A.II": "misprint: the terms 2S/L - 2d/L do not belong",
                     "A.I": "correct (text: separation along y, not z)",
                     "C.vz": "misprint: dimensionally inconsistent",
                     "C.omega": "misprint: leading term 9x, wrong correction"}
APPENDIX_D = (0.2, 0.5, 1.0, 2.0)


def _appendix_section():
    """The paper's appendix against ours and the bead sums (``simulation.theory.APPENDIX``)."""
    from ..simulation import theory

    md = ["## The appendix, formula by formula (straight rods, t = 0, Oseen)", "",
          "Each cell: printed / ours / bead sum at N = 30 / bead sum N -> infinity (Richardson "
          "on N = 200, 400). Velocities in P = (3a/4L) F_e/gamma0, rotation in P/L, L = 1 "
          "(`simulation/theory.py`: `appendix_printed`, `appendix_corrected`, "
          "`appendix_bead_sum`).", "",
          "| entry | " + " | ".join(f"d = {d:g}" for d in APPENDIX_D) + " | verdict |",
          "|---|" + "---|" * len(APPENDIX_D) + "---|"]
    for key, verdict_text in APPENDIX_VERDICTS.items():
        cells = []
        for d in APPENDIX_D:
            limit = (2 * theory.appendix_bead_sum(key, d, 400)
                     - theory.appendix_bead_sum(key, d, 200))
            cells.append(f"{float(theory.appendix_printed(key, d)):.4f} / "
                         f"{float(theory.appendix_corrected(key, d)):.4f} / "
                         f"{theory.appendix_bead_sum(key, d, 30):.4f} / {limit:.4f}")
        md.append(f"| {theory.APPENDIX[key][0]} | " + " | ".join(cells) + f" | {verdict_text} |")
    return md + [""]


def _claims_section(claim_list):
    md = ["## The paper's claims, point by point", ""]
    for claim, verdict_text, lines in claim_list:
        md.append(f"- **{claim}**: *{verdict_text}*")
        md += [f"  - {line}" for line in lines]
    return md


def write_report(directory, tol=0.1, figures="all", pdf=True):
    """Write ``exponents.csv``, ``phase_diagram.csv``, ``threshold.csv``, ``figures/`` and
    ``report.md`` into ``directory``; returns a dict with ``missing``, ``failed``,
    ``exponents``, ``brackets``, ``claims``, ``figures``, ``points``.

    ``figures``: ``"all"`` or ``"report"`` (``report_figures.FIGURE_SETS``: without the
    snapshots of every pair run and the distributions of every ensemble observable, which
    ``gather`` leaves out unless asked); ``pdf``: a PDF beside every PNG.
    """
    sweep = SweepDirectory(directory)
    with sweep.guarded():  # its tables, report and figures/ are written through no link
        return _write_report(sweep, directory, tol, figures, pdf)


def _write_report(sweep, directory, tol, figures, pdf):
    figures_set, formats = figures, ("png", "pdf") if pdf else ("png",)
    rows = collect(directory)
    runs = Runs(rows)
    missing = [r for r in rows if r.get("outcome") in MISSING]
    failed = [r for r in rows if r.get("outcome") in UNUSABLE]
    exponents = all_exponents(runs)
    exponent_rows = [exponent_row(r) for r in exponents]
    write_text(sweep.file("exponents.csv"), _csv(EXPONENT_COLUMNS, exponent_rows))
    points, brackets = phase_points(runs, tol)
    bracket_rows = [dict(d=d, B_lo=b.lo, B_hi=b.hi, ratio=b.ratio, estimate=b.estimate,
                         resolved=b.resolved, monotone=b.monotone) for d, b in brackets.items()]
    write_text(sweep.file("phase_diagram.csv"), _csv(PHASE_COLUMNS, points))
    write_text(sweep.file("threshold.csv"), _csv(THRESHOLD_COLUMNS, bracket_rows))
    figures = make_figures(runs, exponents, points, brackets, sweep.figures, figures_set,
                           formats)

    def save(fig, stem):
        plots.save_figure(fig, os.path.join(sweep.figures, stem), formats=formats)

    claim_list = claims(runs, exponents, points, brackets)
    ensemble_rows = ensembles.ensemble_rows(rows)
    if ensemble_rows:
        _write_ensemble_tables(sweep, ensemble_rows)
        for stem, fig, caption in (ensemble_figures.distribution_figures(rows)
                                   if figures_set == "all" else ()):
            save(fig, stem)
            figures[stem] = (fig, caption)
        fig = ensemble_figures.phase_diagram_figure(ensemble_rows, points)
        if fig is not None:
            stem = "III_phase_diagram_Pe"
            save(fig, stem)
            figures[stem] = (fig, "scene III: B-d phase diagram with a Peclet axis, one panel "
                                  "per Pe (Pe = infinity: the deterministic runs), colour: "
                                  "probability that the pair comes together over the seeds")
        for stem, fig, caption in ensemble_figures.together_figures(ensemble_rows, points):
            save(fig, stem)
            figures[stem] = (fig, caption)
        fig = ensemble_figures.shape_fraction_figure(ensemble_rows)
        if fig is not None:
            stem = "single_shape_fractions"
            save(fig, stem)
            figures[stem] = (fig, "single filament, perturbed ensembles: fraction of W and U "
                                  "final shapes against B (95% Wilson intervals)")
        fig, caption = ensemble_figures.shape_examples_figure(rows)
        if fig is not None:
            save(fig, "single_W_and_U_shapes")
            figures["single_W_and_U_shapes"] = (fig, caption)
    cloud_rows = clouds.cloud_rows(rows)
    if cloud_rows:
        write_text(sweep.file("clouds.csv"), _csv(clouds.COLUMNS, cloud_rows))
        write_text(sweep.file("clouds.units.csv"),
                   "column,unit\n" + "".join(f"{c},{u}\n" for c, u in clouds.UNITS.items()))
        for stem, make, caption in (
                ("cloud_velocity", clouds.cloud_velocity_figure,
                 "clouds: settling speed at t = 0 minus one filament's, times ln(L/b), "
                 "against (M-1) L/R, with the drop theory (slope 0.8)"),
                ("cloud_leakage", clouds.leakage_figure,
                 "clouds: fraction of filaments farther than 2 R from the centre at t_end, "
                 "against B")):
            fig = make(cloud_rows)
            save(fig, stem)
            figures[stem] = (fig, caption)
    suspension_rows = suspensions.suspension_rows(rows)
    suspension_summary = suspensions.summary_rows(suspension_rows)
    suspension_stems = []
    if suspension_rows:
        _write_with_units(sweep, "suspensions.csv", suspensions.COLUMNS, suspension_rows,
                          suspensions.UNITS)
        _write_with_units(sweep, "suspensions_summary.csv", suspensions.SUMMARY_COLUMNS,
                          suspension_summary, suspensions.SUMMARY_UNITS)
        for stem, fig, caption in suspensions.figures(suspension_rows, suspension_summary):
            save(fig, stem)
            figures[stem] = (fig, caption)
            suspension_stems.append(stem)

    n_sweeps = len(find_sweep_directories(directory))
    paper = holds_paper(rows)
    counted = (f"{len(rows)} tasks ({len(rows) - len(missing)} finished, {len(failed)} failed "
               f"or inaccurate, {len(missing)} missing) from {n_sweeps} sweep "
               f"director{'y' if n_sweeps == 1 else 'ies'}")
    name = os.path.basename(os.path.abspath(directory))
    if paper:
        title = ("The default sweep: the pipeline on every scene" if _is_default_sweep(sweep)
                 else "The paper, reproduced")
        md = [f"# {title}: {name}", "",
              f"{counted}. Short-time quantities at t_s = {T_SHORT:g} tau_c; measurements in "
              f"`filsed_mpi/analysis/measure.py`, laws, claims and verdict rules in "
              f"`filsed_mpi/analysis/laws.py`.", ""]
        md += _scope_note(sweep, exponent_rows, rows)
    else:  # what the tree holds, first; none of the paper's (empty) sections
        md = [f"# Sweep report: {name}", "",
              f"{counted}: {_held_scenes(rows)}. The tree holds no task of the paper's scenes "
              f"({', '.join(PAPER_SCENES)}): the paper's exponents, threshold, claims and "
              f"appendix are left out of this report.", ""]
    sections = []
    if suspension_rows:
        sections.append(suspensions.report_section(suspension_rows, suspension_summary,
                                                   suspension_stems))
    if cloud_rows:
        sections.append(clouds.report_section(cloud_rows))
    if ensemble_rows:
        sections.append(ensembles.report_section(ensemble_rows))
    if paper:
        md += _task_lists(missing, failed)
        md += _exponent_table(exponent_rows) + [""]
        md += _threshold_table(bracket_rows, points) + [""]
        md += _claims_section(claim_list)
        for section in reversed(sections):  # the paper's order: ensembles, clouds, suspensions
            md += [""] + section
        md += [""] + _appendix_section()
    else:
        for section in sections:
            md += section + [""]
        md += _task_lists(missing, failed)
    md += ["", "## Figures", ""]
    if figures_set != "all":
        md += [f"The {len(figures)} figures the report rests on (PNG"
               f"{' and PDF' if pdf else ''}); the snapshots of every pair run and the "
               f"distribution of every ensemble observable come with `gather "
               f"{os.path.basename(os.path.abspath(directory))} --figures all` (PNG and "
               f"PDF).", ""]
    for stem, (_, caption) in figures.items():
        md += [f"### {caption}", "", f"![{caption}](figures/{stem}.png)", ""]
    write_text(sweep.file("report.md"), "\n".join(md) + "\n")
    return dict(missing=missing, failed=failed, exponents=exponents, brackets=brackets,
                claims=claim_list, figures=figures, points=points, ensembles=ensemble_rows,
                clouds=cloud_rows, suspensions=suspension_rows,
                suspension_summary=suspension_summary, paper=paper)


def _write_with_units(sweep, name, columns, rows, units):
    """``name`` (csv of ``columns``) and its ``*.units.csv`` (``column,unit``, as clouds.csv's)."""
    write_text(sweep.file(name), _csv(columns, rows))
    write_text(sweep.file(name[:-len(".csv")] + ".units.csv"),
               "column,unit\n" + "".join(f"{c},{u}\n" for c, u in units.items()))


def _write_ensemble_tables(sweep, erows):
    """``ensembles.csv`` and ``phase_probabilities.csv`` with their ``*.units.csv`` sidecars,
    and ``ensembles.h5`` (netCDF-style, dimension ``row``) that xarray reads."""
    columns = ensembles.COLUMNS
    table = ResultsTable(("name",) + columns,
                         [dict(r, name=f"{k:05d} {ensembles._label(r)}: {r['quantity']}")
                          for k, r in enumerate(erows)], ensembles.TABLE_UNITS)
    path = sweep.file("ensembles.csv")
    write_text(path, _csv(columns, erows))
    write_units_csv(units_csv_path(path), ResultsTable(columns, [], ensembles.TABLE_UNITS))
    write_table_hdf5(sweep.file("ensembles.h5"), table, dimension="row")
    prows = ensembles.phase_rows(erows)
    if prows:
        path = sweep.file("phase_probabilities.csv")
        write_text(path, _csv(ensembles.PHASE_COLUMNS, prows))
        write_units_csv(units_csv_path(path),
                        ResultsTable(ensembles.PHASE_COLUMNS, [], ensembles.TABLE_UNITS))


def print_summary(report, directory):
    """The stdout part of ``gather``: missing and failed tasks, exponents, thresholds."""
    for r in report["missing"]:
        print(f"missing: {r['name']} ({r['outcome']})")
    if report["missing"]:
        print(f"{len(report['missing'])} task(s) missing: not in any fit or figure")
    for r in report["failed"]:
        print(f"{r.get('outcome')}: {r['name']}: {r.get('reason', '')}")
    for r in report["exponents"]:
        fit = r["fit"]
        where = "" if r["B"] is None else f" B={r['B']:g}"
        print(f"{r['law'].key}{where}: " + (f"{fit.exponent:.3f} +- {fit.stderr:.3f}"
                                             if fit else "no fit")
              + f" (paper {r['law'].expected:g}) {r['verdict']}")
    for d, b in sorted(report["brackets"].items()):
        print(f"B*(d={d:g}) in [{b.lo}, {b.hi}]")
    for r in ensembles.phase_rows(report.get("ensembles") or []):
        perturbed = f" perturbation={r['perturbation']:g}" if r.get("perturbation") else ""
        print(f"III B={r['B']:g} d={r['d']:g} Pe={r['Pe']:g}{perturbed}: P(approach or collide) = "
              f"{r['p_together']:.2f} [{r['p_together_lo']:.2f}, {r['p_together_hi']:.2f}] "
              f"over {r['usable']} seeds")
    for s in report.get("suspension_summary") or []:
        print(f"suspension B={s['B']:g} N={s['N']} M={s['filaments']} "
              f"nL3={s['number_density']:g}: v_mean/v_single = "
              f"{suspensions._interval(s, 'ratio', 4, mark=False)} over {s['seeds']} "
              f"seed(s)" + (f" (fewer than {suspensions.FEW_SEEDS}: a wide interval)"
                            if suspensions.few_seeds(s) else ""))
    tables = (["exponents.csv", "phase_diagram.csv"] if report.get("paper", True) else []) + (
        ["suspensions.csv", "suspensions_summary.csv"] if report.get("suspensions") else []) + (
        ["clouds.csv"] if report.get("clouds") else [])
    print(f"report -> {SweepDirectory(directory).file('report.md')}, "
          + "".join(f"{t}, " for t in tables) + f"{len(report['figures'])} figures")
