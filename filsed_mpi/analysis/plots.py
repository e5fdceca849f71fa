"""Publication figures from gathered results (plain arrays and tables), docs/model.md §6-7.

Every function takes arrays, returns a ``matplotlib.figure.Figure`` built without pyplot (no
display, no global figure state; rendering through the Agg canvas), and saves it as PNG and PDF
when ``path`` is given. Units follow docs/model.md §3: lengths in ``L``, times in ``tau_c``,
velocities in ``L / tau_c``; ``B = F_e L^2 / kappa`` is dimensionless. Power laws are drawn on
log-log axes with the fitted law (``fits.PowerLawFit``) over its window, its exponent with the
standard error in the legend, and the paper's exponent as a dashed reference line.
"""
import logging
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import (FixedLocator, FuncFormatter, LogLocator, MaxNLocator,
                               NullFormatter)

logger = logging.getLogger(__name__)

#: Axis labels with units (docs/model.md §3, §6).
LABELS = {
    "B": r"$B = F_e L^2/\kappa$",
    "d": r"$d$ [$L$]",
    "t": r"$t$ [$\tau_c$]",
    "A": r"$A$ [$L$]",
    "v": r"$v$ [$L/\tau_c$]",
    "v_x": r"$v_x$ [$L/\tau_c$]",
    "v_r": r"$v_r$ [$L/\tau_c$]",
    "D": r"$D$",
    "omega": r"$\omega$ [$1/\tau_c$]",
    "separation": r"separation [$L$]",
}

#: Marker, colour and legend text per scene-III outcome (docs/model.md §6).
OUTCOME_STYLE = {
    "approach": dict(marker="v", color="tab:blue", label="approach"),
    "collide": dict(marker="x", color="tab:purple", label="collide"),
    "separate": dict(marker="^", color="tab:red", label="separate"),
    "unsteady": dict(marker="*", color="tab:orange", label="unsteady"),
    "undecided": dict(marker="o", color="0.6", label="undecided", fillstyle="none"),
    "failed": dict(marker="s", color="k", label="failed (numerics)", fillstyle="none"),
}

def new_figure(width=3.4, height=2.6):
    """A figure (single-column size, inches) with one axes, attached to the Agg canvas."""
    fig = Figure(figsize=(width, height), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.tick_params(direction="in", which="both", top=True, right=True)
    return fig, ax


def _figure_of(ax):
    """``(figure, axes)``: a new figure, or the one ``ax`` (a panel) belongs to."""
    if ax is None:
        return new_figure()
    return ax.figure, ax


#: TrueType (Type 42) fonts in PDF and PostScript: text stays text that journals and editors
#: accept (Type 3, matplotlib's default, is refused by many).
SAVE_RC = {"pdf.fonttype": 42, "ps.fonttype": 42}


def save_figure(fig, path, formats=("png", "pdf")):
    """Write ``fig`` to ``path`` with each suffix in ``formats``; returns the paths. Log axes
    spanning under a decade get readable ticks first (``tidy_log_axes``); PDF fonts are
    TrueType (``SAVE_RC``). Each file is written through ``store.atomic.atomic_savefig``."""
    import matplotlib

    from ..store.atomic import atomic_savefig

    stem = Path(path)
    stem = stem.with_suffix("") if stem.suffix in {"." + f for f in formats} else stem
    stem.parent.mkdir(parents=True, exist_ok=True)
    tidy_log_axes(fig)
    written = []
    with matplotlib.rc_context(SAVE_RC):
        for fmt in formats:
            target = stem.parent / f"{stem.name}.{fmt}"
            atomic_savefig(fig, str(target), format=fmt, dpi=300 if fmt == "png" else None)
            written.append(target)
            logger.info("wrote %s", target)
    return written


def save_table(rows, path, fieldnames=None):
    """``rows`` (dicts) as a CSV file at ``path``, through ``store.atomic.write_text``: the
    tools' tables (``tools/`` writes files through this door only, docs/layout.md), whole or
    not at all (a row that does not fit ``fieldnames`` fails before a byte is written)."""
    import csv
    import io

    from ..store.atomic import write_text

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fieldnames or rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_text(str(path), buffer.getvalue())


def save_json(value, path):
    """``value`` as indented JSON at ``path``, through ``store.atomic.write_text`` (the
    tools' benchmark results): serialised whole before a byte is written."""
    import json

    from ..store.atomic import write_text

    write_text(str(path), json.dumps(value, indent=1))


def _short_log_ticks(lo, hi):
    """Tick positions for a log axis from ``lo`` to ``hi`` (under two decades): the first
    of 1-2-5, 1..9 per decade that puts 2 to 6 ticks inside, else 2 rounded geometric steps."""
    decades = range(int(np.floor(np.log10(lo))) - 1, int(np.ceil(np.log10(hi))) + 1)
    for subs in ((1, 2, 5), (1, 2, 3, 4, 5, 6, 7, 8, 9)):
        ticks = [m * 10.0**e for e in decades for m in subs if lo <= m * 10.0**e <= hi]
        if 2 <= len(ticks) <= 6:
            return ticks
    if hi / lo <= 1:
        return [lo]
    return sorted({float(f"{t:.2g}") for t in np.geomspace(lo, hi, 4)[1:-1]})


def tidy_log_axes(fig):
    """On every log axis of ``fig`` spanning under two decades: major ticks from
    ``_short_log_ticks`` labelled in plain numbers (``%g``), unlabelled minor ticks; matplotlib
    would otherwise label the minor ticks too and the labels overlap."""
    for ax in fig.axes:
        for axis, limits in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            if axis.get_scale() != "log":
                continue
            lo, hi = sorted(limits)
            if not (lo > 0 and np.isfinite(hi)) or hi / lo >= 100:
                continue
            axis.set_major_locator(FixedLocator(_short_log_ticks(lo, hi)))
            axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
            axis.set_minor_locator(LogLocator(subs="all"))
            axis.set_minor_formatter(NullFormatter())


def _finish(fig, path):
    if path is not None:
        save_figure(fig, path)
    return fig


def _reference_line(ax, x, y, exponent, label):
    """``x^exponent`` through the geometric centre of the points, dashed."""
    x, y = np.asarray(x, float), np.abs(np.asarray(y, float))
    good = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    x, y = x[good], y[good]
    if x.size == 0:
        return None
    x_line = np.geomspace(x.min(), x.max(), 50)
    anchor_x, anchor_y = np.exp(np.log(x).mean()), np.exp(np.log(y).mean())
    (line,) = ax.plot(x_line, anchor_y * (x_line / anchor_x) ** exponent, "--", color="0.45",
                      lw=1.0, label=label)
    return line


def power_law_figure(x, y, fit=None, xlabel="", ylabel="", *, yerr=None, expected=None,
                     data_label="data", ax=None, path=None):
    """``|y|`` against ``x`` on log-log axes with the fitted law and the expected exponent.

    Parameters
    ----------
    x, y : array_like
        Abscissa (``> 0``) and observable; ``|y|`` is plotted (the sign is ``fit.sign``).
    fit : fits.PowerLawFit, optional
        Drawn over its window as a solid line, legend ``fit: p = ... ± ...``; points outside
        the window are drawn open.
    xlabel, ylabel : str
        Axis labels with units (``LABELS`` has the usual ones).
    yerr : array_like, optional
        Error bars of ``y``.
    expected : float, optional
        Reference exponent (docs/model.md §7); defaults to ``fit.expected``.
    data_label : str
    ax : matplotlib.axes.Axes, optional
        Draw into it (panel of a larger figure) instead of a new figure.
    path : str or Path, optional
        Save as ``path.png`` and ``path.pdf``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _figure_of(ax)
    x = np.asarray(x, dtype=float)
    y_abs = np.abs(np.asarray(y, dtype=float))
    inside = fit.mask if fit is not None else np.ones(x.size, dtype=bool)
    err = None if yerr is None else np.abs(np.asarray(yerr, dtype=float))
    ax.errorbar(x[inside], y_abs[inside], yerr=None if err is None else err[inside], fmt="o",
                ms=4, color="k", label=data_label, zorder=3)
    if np.any(~inside):
        ax.errorbar(x[~inside], y_abs[~inside], yerr=None if err is None else err[~inside],
                    fmt="o", ms=4, mfc="none", color="k", label="outside fit window",
                    zorder=3)
    if fit is not None:
        x_line = np.geomspace(*fit.window, 50)
        ax.plot(x_line, fit.prefactor * x_line**fit.exponent, "-", color="tab:red",
                label=f"fit: {fit.label()}", zorder=2)
        if expected is None:
            expected = fit.expected
    if expected is not None:
        anchor = inside if np.any(inside) else np.ones(x.size, dtype=bool)
        _reference_line(ax, x[anchor], y_abs[anchor], expected,
                        f"paper: p = {expected:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(frameon=False, fontsize="small")
    return _finish(fig, path)


def amplitude_vs_B(B, A, fit=None, *, expected=1.0, yerr=None, path=None):
    """Single filament: bending amplitude ``A`` (``L``) against ``B`` (docs/model.md §7).

    Log-log; the linear regime ``A ~ B`` (``B < 50``) is the reference line, the saturation
    near ``B ~ 200`` shows as points outside the fit window (use
    ``fit_power_law(B, A, asymptote="small", expected=1)``).
    """
    return power_law_figure(B, A, fit, LABELS["B"], LABELS["A"], yerr=yerr,
                            expected=expected, data_label="single filament", path=path)


def deviation_figure(d, deviation_values, fit=None, *, quantity="v", expected=None,
                     yerr=None, path=None):
    """``|y/y0 - 1|`` against ``d`` (``L``), e.g. ``|v/v0 - 1| ~ d^-1`` (scene I)."""
    ylabel = rf"$|{quantity}/{quantity}_0 - 1|$"
    return power_law_figure(d, deviation_values, fit, LABELS["d"], ylabel, yerr=yerr,
                            expected=expected, path=path)


def phase_diagram(B, d, outcome, threshold=None, *, path=None, ax=None):
    """Scene III outcomes over the ``(log B, d)`` plane with the ``B*(d)`` bracket.

    Parameters
    ----------
    B, d : array_like
        Flexibility and initial gap (``L``) of each run.
    outcome : array_like of str
        ``phases.OUTCOMES`` (unknown strings are drawn as ``undecided``).
    threshold : dict or sequence, optional
        ``{d: (B_lo, B_hi)}`` or rows ``(d, B_lo, B_hi)`` (e.g. from
        ``phases.threshold_bracket``); drawn as a horizontal bar from ``B_lo`` to ``B_hi`` at
        each ``d`` with its geometric midpoint, joined by a line (the estimate of ``B*(d)``).
    path : str or Path, optional
    ax : matplotlib.axes.Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _figure_of(ax)
    B = np.asarray(B, dtype=float)
    d = np.asarray(d, dtype=float)
    outcome = np.asarray(outcome, dtype=object)
    names = [o if o in OUTCOME_STYLE else "undecided" for o in outcome]
    names = np.asarray(names, dtype=object)
    for name, style in OUTCOME_STYLE.items():
        chosen = names == name
        if np.any(chosen):
            style = dict(style)
            fill = style.pop("fillstyle", "full")
            ax.plot(B[chosen], d[chosen], linestyle="none", ms=5,
                    mfc="none" if fill == "none" else style["color"], **style)
    if threshold is not None:
        rows = (sorted((float(k), *v) for k, v in threshold.items())
                if isinstance(threshold, dict) else sorted(tuple(map(float, r))
                                                           for r in threshold))
        rows = [r for r in rows if np.isfinite(r[1]) and np.isfinite(r[2])]
        if rows:
            dd, lo, hi = (np.array(column) for column in zip(*rows))
            mid = np.sqrt(lo * hi)
            ax.errorbar(mid, dd, xerr=[mid - lo, hi - mid], fmt="s-", ms=3, color="k",
                        capsize=2, label=r"$B^*(d)$ bracket")
    ax.set_xscale("log")
    ax.set_xlabel(LABELS["B"])
    ax.set_ylabel(LABELS["d"])
    ax.legend(frameon=False, fontsize="small", loc="best")
    return _finish(fig, path)


def time_series_figure(t, series_by_label, ylabel, *, xlabel=LABELS["t"], logy=False,
                       reference=None, path=None, ax=None):
    """Curves ``y(t)``, one per label, e.g. ``v(t)`` at ``d = 0.5`` for ``B = 5, 150, 1500``.

    Parameters
    ----------
    t : array_like or dict
        Common times (``tau_c``), or ``{label: t}`` when the runs were sampled differently
        (runs that stopped at contact are shorter).
    series_by_label : dict
        ``{label: y}``; a 2-d ``y`` (``(n_times, n_filaments)``) draws one line per filament,
        labelled ``label (1)``, ``label (2)``.
    ylabel : str
        With units (``LABELS``).
    logy : bool
    reference : float, optional
        A horizontal dotted line (e.g. the isolated filament's ``v0``).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _figure_of(ax)
    for label, values in series_by_label.items():
        times = np.asarray(t[label] if isinstance(t, dict) else t, dtype=float)
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            ax.plot(times, values, label=str(label))
        else:
            for k in range(values.shape[1]):
                ax.plot(times, values[:, k], label=f"{label} ({k + 1})")
    if reference is not None:
        ax.axhline(reference, ls=":", color="0.4", lw=1.0, label="isolated")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(frameon=False, fontsize="small")
    return _finish(fig, path)


# ---------------------------------------------------------------------------------------------
# shapes (docs/model.md §6-7): the filaments themselves, in the x-z plane of motion

#: Colour of filament 1, 2 in the snapshot panels and movies.
FILAMENT_COLOURS = ("tab:blue", "tab:orange")


def shapes_figure(shapes, *, path=None, ax=None):
    """Steady single-filament shapes ``z(x)`` in the centre-of-mass frame, one curve per entry
    (the paper's Fig. 1), equal axes: U and W shapes as they are.

    Parameters
    ----------
    shapes : sequence of (label, x, z)
        Bead coordinates in ``L`` relative to the centre of mass; the field points along
        ``-z``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, ax = _figure_of(ax) if ax is not None else new_figure(3.4, 2.8)
    colours = _sequential(len(shapes))
    for (label, x, z), colour in zip(shapes, colours):
        ax.plot(x, z, "o-", ms=2, lw=1.2, color=colour, label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(r"$x - x_\mathrm{cm}$ [$L$]")
    ax.set_ylabel(r"$z - z_\mathrm{cm}$ [$L$]")
    _field_arrow(ax)
    ax.legend(frameon=False, fontsize="x-small", loc="lower center", ncol=2)
    return _finish(fig, path)


def _sequential(n):
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(0.1 + 0.75 * k / max(1, n - 1)) for k in range(n)]


def _field_arrow(ax, x=0.95, top=0.95, length=0.16):
    """The field direction (``-z``) as an arrow in the top-right corner of ``ax``."""
    ax.annotate("", xy=(x, top - length), xytext=(x, top), xycoords="axes fraction",
                arrowprops=dict(arrowstyle="-|>", color="0.35", lw=1.2))
    ax.text(x - 0.03, top - length / 2, r"$F_e$", transform=ax.transAxes, ha="right",
            va="center", fontsize="x-small", color="0.35")


def snapshots_figure(frames, filament, *, title="", path=None):
    """A pair at a few times in the lab frame: one panel per ``(t, positions)``, each a
    square ``x-z`` window of the same size centred on the pair (tick labels are lab
    coordinates, in ``L``), filament 1 blue, 2 orange, the time above each panel.

    Parameters
    ----------
    frames : sequence of (t, positions)
        ``t`` in tau_c, ``positions`` ``(beads, 3)`` in L.
    filament : array_like of int
        Filament index of each bead.
    """
    filament = np.asarray(filament)
    n = len(frames)
    fig = Figure(figsize=(1.7 * n + 0.6, 2.3), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n, squeeze=False)[0]
    xz = [np.asarray(p, float)[:, [0, 2]] for _, p in frames]
    half = 0.55 * max(float(np.ptp(p, axis=0).max()) for p in xz) + 0.05
    for ax, (t, _), p in zip(axes, frames, xz):
        for k in range(int(filament.max()) + 1):
            chosen = filament == k
            ax.plot(p[chosen, 0], p[chosen, 1], "o-", ms=1.5, lw=1.0,
                    color=FILAMENT_COLOURS[k % len(FILAMENT_COLOURS)])
        centre = (p.min(axis=0) + p.max(axis=0)) / 2
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(rf"$t = {t:.3g}\,\tau_c$", fontsize="small")
        ax.tick_params(direction="in", which="both", top=True, right=True,
                       labelsize="x-small")
        ax.xaxis.set_major_locator(MaxNLocator(3))
        ax.yaxis.set_major_locator(MaxNLocator(4))
        ax.set_xlabel(r"$x$ [$L$]", fontsize="small")
    axes[0].set_ylabel(r"$z$ [$L$]", fontsize="small")
    _field_arrow(axes[-1])
    if title:
        fig.suptitle(title, fontsize="small")
    return _finish(fig, path)


def outcome_map(cells, *, path=None):
    """Scene-III outcomes on the ``(B, d)`` grid with each run's final shape as a glyph.

    Parameters
    ----------
    cells : sequence of dict
        ``B``, ``d``, ``outcome`` (``OUTCOME_STYLE``), and ``positions`` (``(beads, 3)`` in
        L, or None) with ``filament`` (index per bead): drawn in the cell, ``x-z`` about the
        pair's centre, scaled to fit; the cell is tinted by the outcome's colour.
    """
    Bs = sorted({float(c["B"]) for c in cells})
    ds = sorted({float(c["d"]) for c in cells})
    fig, ax = new_figure(0.9 * len(Bs) + 2.2, 0.9 * len(ds) + 1.1)
    ax.tick_params(top=False, right=False, direction="out")
    # one scale for every glyph (the widest pair fills its cell), so shapes compare
    extents = [float(np.ptp(np.asarray(c["positions"], float)[:, [0, 2]], axis=0).max())
               for c in cells if c.get("positions") is not None]
    scale = 0.9 / max(extents) if extents else 1.0
    seen = set()
    for cell in cells:
        i, j = Bs.index(float(cell["B"])), ds.index(float(cell["d"]))
        name = cell["outcome"] if cell["outcome"] in OUTCOME_STYLE else "undecided"
        style = OUTCOME_STYLE[name]
        ax.add_patch(Rectangle((i - 0.5, j - 0.5), 1, 1, color=style["color"], alpha=0.18,
                               lw=0, label=None if name in seen else style["label"]))
        seen.add(name)
        positions = cell.get("positions")
        if positions is None:
            continue
        p = np.asarray(positions, float)[:, [0, 2]]
        p = p - (p.min(axis=0) + p.max(axis=0)) / 2
        filament = np.asarray(cell["filament"])
        for k in range(int(filament.max()) + 1):
            chosen = filament == k
            ax.plot(i + scale * p[chosen, 0], j + scale * p[chosen, 1], "-", lw=1.0,
                    color=FILAMENT_COLOURS[k % len(FILAMENT_COLOURS)])
    for k in range(len(Bs) + 1):
        ax.axvline(k - 0.5, color="0.8", lw=0.5)
    for k in range(len(ds) + 1):
        ax.axhline(k - 0.5, color="0.8", lw=0.5)
    ax.set_xlim(-0.5, len(Bs) - 0.5)
    ax.set_ylim(-0.5, len(ds) - 0.5)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xticks(range(len(Bs)), [f"{B:g}" for B in Bs])
    ax.set_yticks(range(len(ds)), [f"{d:g}" for d in ds])
    ax.set_xlabel(LABELS["B"])
    ax.set_ylabel(LABELS["d"])
    ax.legend(frameon=False, fontsize="x-small", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _finish(fig, path)
