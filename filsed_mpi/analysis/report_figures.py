"""The figures of the paper's report (``gather``, docs/model.md §7): one per fitted law, the
``B`` dependences, ``v(t)`` of scene III, the filaments' shapes and snapshots, the outcome map
and the phase diagram, all from a sweep tree's ``measure.Runs``. ``make_figures`` writes them
into ``DIR/figures`` (``plots.save_figure``) and returns them with their captions for
``report.md`` (``analysis.report``); ``write_shape_figures`` is what ``run``/``default`` draw
at their end.
"""
import logging
import os

import numpy as np

from . import deviation, phases, plots
from ..store.sweepdir import SweepDirectory
from .frames import frames_at, load_trajectory
from .measure import T_SHORT, Runs, classify_run, collect, minima_count, value_at

logger = logging.getLogger(__name__)


def _scene_label(law):
    return law.scene + (" pinned" if law.pinned else "") + (" tilted" if law.tilted else "")


def _slug(text):
    return "".join(c if c.isalnum() else "_" for c in text).strip("_").replace("__", "_")


def _law_figure(result):
    """``(stem, Figure, caption)`` of one fitted law, or None when there is nothing to draw."""
    law, fit = result["law"], result["fit"]
    x, y, e, y0, e0 = result["points"]
    if len(x) == 0:
        return None
    if law.deviation:
        yplot, eplot = deviation.deviation(y, y0, yerr=e if np.all(np.isfinite(e)) else None)
    else:
        yplot, eplot = y, (e if np.all(np.isfinite(e)) else None)
    if not np.any(np.isfinite(yplot) & (np.abs(yplot) > 0)):
        return None  # nothing to draw on log axes (e.g. no isolated-filament reference yet)
    stem = _slug(f"{law.key} B{result['B']}" if result["B"] is not None else law.key)
    if law.ylabel:
        label = law.ylabel
    elif law.deviation:
        label = rf"$|{law.quantity}/{law.quantity}_0 - 1|$"
    else:
        label = plots.LABELS.get(law.quantity, law.quantity)
        if law.quantity in ("D", "omega", "v_x", "v_r"):
            label = "|" + label + "|"
    # the fit's mask is over these points, in this order
    fig = plots.power_law_figure(x, yplot, fit, plots.LABELS[law.x], label,
                                 yerr=None if eplot is None else np.where(
                                     np.isfinite(eplot), eplot, 0.0),
                                 expected=law.expected)
    at_B = "" if result["B"] is None else f", B = {result['B']:g}"
    fig.axes[0].set_title(_scene_label(law) + at_B, fontsize="small")
    caption = f"{law.text}: {law.key}" + ("" if result["B"] is None
                                          else f" at B = {result['B']:g}")
    return stem, fig, caption


def _B_dependence_figures(runs):
    """Scene III at ``d = L``: ``v_x(B)`` (tail mean) and ``|D|(B)`` (at ``T_SHORT``)."""
    rows = sorted(runs.select("III", pinned=False, d=1.0), key=lambda r: r["B"])
    if not rows:
        return []
    B = np.array([r["B"] for r in rows], dtype=float)
    vx = np.array([value_at(runs.series(r), "v_x", "tail")[0] for r in rows])
    D = np.array([abs(value_at(runs.series(r), "D", "short")[0]) for r in rows])
    out = []
    for stem, values, label, caption, zero in (
            ("III_v_x_of_B_d1", vx, r"$v_x$ (tail mean)",
             "scene III, d = L: v_x(B), tail mean (> 0 approaching)", True),
            ("III_D_of_B_d1", D, rf"$|D|$ at $t = {T_SHORT:g}\,\tau_c$",
             f"scene III, d = L: |D|(B) at t = {T_SHORT:g} tau_c", False)):
        fig, ax = plots.new_figure()
        ax.plot(B, values, "o-", color="k", label=label)
        if zero:
            ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel(plots.LABELS["B"])
        ax.set_ylabel(plots.LABELS["v_x" if zero else "D"])
        ax.legend(frameon=False, fontsize="small")
        out.append((stem, fig, caption))
    return out


SHAPE_NAMES = {0: "straight", 1: "U", 2: "W"}


def _trajectory_of(row):
    try:
        return load_trajectory(row["_path"])
    except (OSError, KeyError, ValueError) as error:
        logger.warning("%s: no positions: %s", row["_path"], error)
        return None


def _single_shapes_figure(runs):
    """``shapes_single``: the steady (final) shape of every straight single run, one curve per
    B (and N, mobility where the sweep varies them), in the centre-of-mass frame."""
    rows = sorted(runs.select("single", main_only=False),
                  key=lambda r: (float(r["B"]), r.get("N") or 0, str(r.get("mobility"))))
    varies = {key: len({r.get(key) for r in rows}) > 1 for key in ("N", "mobility")}
    shapes, seen = [], set()
    for row in rows:
        key = (float(row["B"]), row.get("N"), row.get("mobility"))
        if key in seen:  # a nested sweep's copy of the same run
            continue
        trajectory = _trajectory_of(row)
        if trajectory is None:
            continue
        seen.add(key)
        p = np.asarray(trajectory["positions"][-1], float)
        x, z = p[:, 0] - p[:, 0].mean(), p[:, 2] - p[:, 2].mean()
        shape = SHAPE_NAMES.get(minima_count(p[:, 2]), f"{minima_count(p[:, 2])} minima")
        label = (f"B = {float(row['B']):g}" + (f", N = {row['N']}" if varies["N"] else "")
                 + (f", {row['mobility']}" if varies["mobility"] else "") + f" ({shape})")
        shapes.append((label, x, z))
    if not shapes:
        return None
    fig = plots.shapes_figure(shapes)
    t_final = ", ".join(sorted({f"{float(r['t_final']):g}" for r in rows if r.get("t_final")}))
    fig.axes[0].set_title("single filament, steady shapes", fontsize="small")
    return ("shapes_single", fig,
            f"single filament: steady shapes z(x) in the centre-of-mass frame at t = "
            f"{t_final} tau_c, one curve per B (U: one minimum, W: two)")


def _snapshot_stem(row):
    stem = f"snapshots_{row['scene']}_B{float(row['B']):g}_d{float(row['d']):g}"
    if row.get("pin_separation"):
        stem += "_pinned"
    if row.get("tilt"):
        stem += f"_tilt{float(row['tilt']):g}"
    return stem


def _snapshot_figures(runs):
    """``snapshots_SCENE_B<B>_d<d>``: every pair run of the main sweep at a few times, lab
    frame (start and end only where the run file holds the final positions only)."""
    out, taken = [], set()
    for scene in ("I", "II", "III"):
        rows = sorted(runs.select(scene, main_only=True, usable=False, tilted=None),
                      key=lambda r: (float(r["B"]), float(r["d"]), bool(r.get("pin_separation"))))
        for row in rows:
            trajectory = _trajectory_of(row)
            if trajectory is None:
                continue
            stem = _snapshot_stem(row)
            if stem in taken:
                stem += f"_{row['task_id'][:6]}"
            taken.add(stem)
            frames = frames_at(trajectory, count=4)
            what = ("start and final shape (the run file holds no trajectory)"
                    if trajectory.get("final_only") else f"{len(frames)} times")
            title = (f"scene {scene}, B = {float(row['B']):g}, d = {float(row['d']):g} L"
                     + (", pinned" if row.get("pin_separation") else "")
                     + f": {row.get('outcome')}")
            fig = plots.snapshots_figure(frames, trajectory["filament"], title=title)
            out.append((stem, fig, f"{title}; lab frame, {what}"))
    return out


def _outcome_map_figure(runs, points):
    """``III_outcome_map``: the free scene-III outcomes on the (B, d) grid of the main sweep,
    each cell with the pair's final shape."""
    by_name = {(p["source"], p["name"]): p for p in points}
    cells = []
    for row in runs.select("III", pinned=False, usable=False, main_only=True):
        point = by_name.get((row["_source"], row["name"]))
        outcome = (point["outcome"] if point
                   else classify_run(runs, row, phases.CONVERGING)[0])
        trajectory = _trajectory_of(row)
        cells.append(dict(B=row["B"], d=row["d"], outcome=outcome,
                          positions=None if trajectory is None else trajectory["positions"][-1],
                          filament=None if trajectory is None else trajectory["filament"]))
    if not cells:
        return None
    fig = plots.outcome_map(cells)
    fig.axes[0].set_title("scene III: outcome and final shape", fontsize="small")
    return ("III_outcome_map", fig, "scene III outcomes on the B-d grid, each cell with the "
            "pair's final shape (x-z, scaled to fit the cell)")


def shape_figures(runs, points=None, snapshots=True):
    """The figures of the filaments themselves: ``[(stem, Figure, caption)]`` (the snapshots
    of every pair run only with ``snapshots``)."""
    out = []
    single = _single_shapes_figure(runs)
    if single is not None:
        out.append(single)
    if snapshots:
        out += _snapshot_figures(runs)
    if points is not None:
        drawn = _outcome_map_figure(runs, points)
        if drawn is not None:
            out.append(drawn)
    return out


def write_shape_figures(directory, which=("shapes_single",), formats=("png",)):
    """Write the shape figures that need no fits (by default ``shapes_single`` alone: what the
    end of ``run``/``default`` draws) into ``DIR/figures`` in ``formats`` (PNG: a PDF is
    ``gather --pdf``'s); returns the paths written."""
    sweep = SweepDirectory(directory)
    with sweep.guarded(move_links=False):  # figures/ is written through no link
        runs = Runs(collect(directory, write_table=False, recursive=False))
        written = []
        drawn = [_single_shapes_figure(runs)] if which == ("shapes_single",) else \
            [f for f in shape_figures(runs) if f[0] in which]
        for item in drawn:
            if item is not None:
                written += plots.save_figure(item[1], os.path.join(sweep.figures, item[0]),
                                             formats=formats)
    return written


#: Which figures ``gather`` draws: ``report``, the figures the report rests on (one per fitted
#: law, v(t), the B dependences, the steady shapes, the outcome map, the phase diagrams, the
#: ensembles', clouds' and suspensions' summaries); ``all`` adds one per run (the snapshots of
#: every pair run) and one per observable of every ensemble (its distribution over the members).
FIGURE_SETS = ("report", "all")


def make_figures(runs, exponents, points, brackets, outdir, figures_set="all",
                 formats=("png", "pdf")):
    """Write the figures of ``figures_set`` (``FIGURE_SETS``) in ``formats``; returns
    ``{stem: (Figure, caption)}``."""
    if figures_set not in FIGURE_SETS:
        raise ValueError(f"figures must be one of {', '.join(FIGURE_SETS)} "
                         f"(got {figures_set!r})")
    figures = {}
    os.makedirs(outdir, exist_ok=True)

    def keep(stem, fig, caption):
        plots.save_figure(fig, os.path.join(outdir, stem), formats=formats)
        figures[stem] = (fig, caption)

    for result in exponents:
        drawn = _law_figure(result)
        if drawn is not None:
            keep(*drawn)

    # v(t) at d = 0.5 for B = 5, 150, 1500 (scene III, free)
    t_by, v_by = {}, {}
    for B in (5, 150, 1500):
        for row in runs.select("III", pinned=False, B=B, d=0.5):
            s = runs.series(row)
            t_by[f"B = {B}"], v_by[f"B = {B}"] = s["t"], s["v"][:, 0]
    if v_by:
        keep("III_v_of_t_d0.5", plots.time_series_figure(t_by, v_by, plots.LABELS["v"]),
             "scene III, d = 0.5: v(t) of filament 1 for B = 5, 150, 1500")

    for drawn in _B_dependence_figures(runs):
        keep(*drawn)

    for drawn in shape_figures(runs, points, snapshots=figures_set == "all"):
        keep(*drawn)

    if points:
        threshold = {d: (b.lo, b.hi) for d, b in brackets.items()
                     if b.lo is not None and b.hi is not None}
        fig = plots.phase_diagram([p["B"] for p in points], [p["d"] for p in points],
                                  [p["outcome"] for p in points], threshold or None)
        keep("III_phase_diagram", fig, "scene III outcomes over the B-d plane, B*(d) bracket")
    return figures


