"""The figures of seed ensembles (``analysis.ensembles`` computes what they show).

``distribution_figures``: per scene and observable the distribution over the members of every
ensemble (a violin where an ensemble has 5 or more usable members, every member as a dot, the
mean with its 95% interval, the deterministic value as a red bar); ``phase_diagram_figure``:
the B-d phase diagram with a Peclet axis (one panel per Pe, Pe = infinity the deterministic
runs, each point coloured by ``P(together)``); ``together_figures``: ``P(together)`` against
``B`` per ``d``, one line per Pe (how the threshold ``B*`` smears); ``shape_fraction_figure``
and ``shape_examples_figure``: the U/W fractions against ``B`` and example final shapes.
"""
import math

import numpy as np

from ..store.runfile import read_final_positions
from .ensembles import (TOGETHER, _number, _observable_names, deterministic_values,
                        final_shapes, groups, mean_interval, peclet, phase_rows, quantity_unit)
from .measure import UNUSABLE, is_perturbed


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
