"""Clouds of filaments in a gathered sweep (docs/clouds.md): the settling speed against the
drop theory, and the leakage against B.

Per finished ``cloud`` task (``cloud_rows``): ``M``, ``R`` (L), ``N``, ``B``, mobility, seed;
``v_cloud`` = ``v_mean`` at ``t = 0`` (the exact instantaneous velocity of the start, L/tau_c)
and its error estimate; ``v_single``, an isolated horizontal filament's speed of the same
``N``, ``B`` and mobility (computed by the run, ``simulation.record.isolated_speed``, and read
from its run file's ``extra_v_single``; analysis solves nothing); the excess
``v_cloud - v_single``; the drop theory ``0.8 (M - 1) L / (R ln(L/b))`` (Hadamard-Rybczynski
at viscosity ratio 1, the factor ``(M - 1)/M`` because a filament does not push itself:
docs/clouds.md); their ratio; ``left_fraction`` = ``n_left / M`` at the end (``n_left``:
filaments farther than ``observables.LEFT_FACTOR R`` from the cloud's centre) and
``t_first_left``, the first sample time with ``n_left > 0`` (tau_c; empty if none).

``cloud_velocity_figure``: ``(v_cloud - v_single) ln(L/b)`` against ``(M - 1) L / R`` with the
theory line of slope 0.8; ``leakage_figure``: ``left_fraction`` against ``B``.
"""
import math

import numpy as np

from . import plots
from ..simulation.observables import LEFT_FACTOR
from ..store.runfile import read_extras, read_series

COLUMNS = ("name", "filaments", "radius", "N", "B", "mobility", "seed", "t_end", "outcome",
           "v_cloud", "v_cloud_error", "v_single", "excess", "theory", "ratio",
           "left_fraction", "t_first_left")
UNITS = {"radius": "L", "t_end": "tau_c", "v_cloud": "L/tau_c", "v_cloud_error": "L/tau_c",
         "v_single": "L/tau_c", "excess": "L/tau_c", "theory": "L/tau_c", "ratio": "1",
         "left_fraction": "1", "t_first_left": "tau_c"}


def drop_velocity(M, R, N):
    """``0.8 (M - 1) L / (R ln(L/b))`` in L/tau_c (``R`` in L, ``b = L/(N - 1)``)."""
    return 0.8 * (M - 1) / (R * math.log(N - 1))


def single_speed(row) -> float:
    """The isolated filament's settling speed (L/tau_c) a cloud task's run computed
    (``RunRecord.extras["v_single"]``, in its run file)."""
    extras = read_extras(row["_path"])
    if "v_single" in extras:
        return float(extras["v_single"])
    # a run file written before the run carried it: the simulation layer's same computation
    from ..simulation.record import isolated_speed
    return isolated_speed(int(row["N"]), float(row["B"]), row.get("mobility", "oseen"),
                          float(row.get("L", 1.0)), float(row.get("gamma0", 5.0)))


def cloud_rows(rows):
    """One row (``COLUMNS``) per finished cloud task of gathered ``rows`` (``measure.collect``)."""
    out = []
    for row in rows:
        if row.get("scene") != "cloud" or row.get("_path") is None:
            continue
        series = read_series(row["_path"])
        M = int(series["v"].shape[1])
        R = float(row.get("radius") or math.nan)
        N = int(row["N"])
        v_cloud = float(series["v_mean"][0])
        v_single = single_speed(row)
        theory = drop_velocity(M, R, N)
        left = np.asarray(series["n_left"])
        first = np.flatnonzero(left > 0)
        out.append(dict(
            name=row["name"], filaments=M, radius=R, N=N, B=float(row["B"]),
            mobility=row.get("mobility"), seed=row.get("seed"), t_end=row.get("t_end"),
            outcome=row.get("outcome"), v_cloud=v_cloud,
            v_cloud_error=float(series["v_mean_error"][0]), v_single=v_single,
            excess=v_cloud - v_single, theory=theory, ratio=(v_cloud - v_single) / theory,
            left_fraction=float(left[-1]) / M,
            t_first_left=float(series["t"][first[0]]) if first.size else None))
    return out


def cloud_velocity_figure(crows, path=None):
    """Excess settling speed times ``ln(L/b)`` against ``(M - 1) L / R``; theory slope 0.8."""
    fig, ax = plots.new_figure()
    x = np.array([(r["filaments"] - 1) / r["radius"] for r in crows])
    y = np.array([r["excess"] * math.log(r["N"] - 1) for r in crows])
    ax.plot(x, y, "o", ms=3, label="simulated (t = 0)")
    if len(x):
        grid = np.linspace(0.0, 1.05 * x.max(), 2)
        ax.plot(grid, 0.8 * grid, "k-", lw=1, label="drop: 0.8 (M-1) L/R")
    ax.set_xlabel("(M - 1) L / R")
    ax.set_ylabel(r"$(v_{cloud} - v_1)\,\ln(L/b)$  [L/$\tau_c$]")
    ax.legend(fontsize="x-small", frameon=False)
    if path:
        plots.save_figure(fig, path)
    return fig


def leakage_figure(crows, path=None):
    """Fraction of filaments farther than ``LEFT_FACTOR R`` from the centre at the end,
    against ``B``, one marker series per ``(M, R)``."""
    fig, ax = plots.new_figure()
    keys = sorted({(r["filaments"], r["radius"]) for r in crows})
    for M, R in keys:
        sel = [r for r in crows if (r["filaments"], r["radius"]) == (M, R)]
        ax.plot([r["B"] for r in sel], [r["left_fraction"] for r in sel], "o", ms=3,
                label=f"M = {M}, R = {R:g} L")
    ax.set_xscale("log")
    ax.set_xlabel("B")
    ax.set_ylabel(f"fraction farther than {LEFT_FACTOR:g} R at t_end")
    ax.legend(fontsize="x-small", frameon=False)
    if path:
        plots.save_figure(fig, path)
    return fig


def report_section(crows):
    """Markdown lines of the clouds section of ``report.md``."""
    if not crows:
        return []
    ratios = np.array([r["ratio"] for r in crows])
    md = ["## Clouds", "",
          f"{len(crows)} cloud runs. Settling speed at t = 0 minus an isolated filament's, "
          f"over the drop theory 0.8 (M-1) L/(R ln(L/b)) (docs/clouds.md): mean "
          f"{ratios.mean():.4g}, spread {ratios.std():.2g} (clouds.csv).", "",
          "| M | R (L) | N | B | seed | excess (L/tau_c) | theory | ratio | left at t_end | "
          "first left (tau_c) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in crows:
        first = "-" if r["t_first_left"] is None else f"{r['t_first_left']:.3g}"
        md.append(f"| {r['filaments']} | {r['radius']:g} | {r['N']} | {r['B']:g} | "
                  f"{r['seed']} | {r['excess']:.4g} | {r['theory']:.4g} | {r['ratio']:.4g} | "
                  f"{r['left_fraction']:.3g} | {first} |")
    return md


def evolution(path):
    """``{t, n_left, left_fraction, R_g, v_mean, z_centre, M, R, t_first_left,
    t_10_percent}`` of one cloud run file: the leakage and the cloud's size and speed over
    time (times in tau_c, lengths in L, speeds in L/tau_c); ``t_10_percent``, the first sample
    with ``n_left >= 0.1 M``, is the breakup time quoted in docs/clouds.md (None if never)."""
    from ..store.runfile import read_trajectory

    series = read_series(path)
    trajectory = read_trajectory(path)
    M = int(series["v"].shape[1])
    R = float(trajectory["parameters"].get("radius") or math.nan)
    left = np.asarray(series["n_left"], dtype=float)

    def first(mask):
        index = np.flatnonzero(mask)
        return float(series["t"][index[0]]) if index.size else None

    return dict(t=series["t"], n_left=left, left_fraction=left / M, R_g=series["R_g"],
                v_mean=series["v_mean"], z_centre=series["centre"][:, 2], M=M, R=R,
                t_first_left=first(left > 0), t_10_percent=first(left >= 0.1 * M))


def evolution_figure(paths, labels, path=None):
    """Two panels against time for the run files ``paths``: ``n_left / M``, and ``R_g`` in
    units of its initial value."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 2.6), dpi=150, layout="constrained")
    FigureCanvasAgg(fig)
    left, size = fig.subplots(1, 2)
    for run, label in zip(paths, labels):
        e = evolution(run)
        left.plot(e["t"], e["left_fraction"], "-", lw=1.2, label=label)
        size.plot(e["t"], e["R_g"] / e["R_g"][0], "-", lw=1.2, label=label)
    left.set_ylabel(f"n_left / M (farther than {LEFT_FACTOR:g} R)")
    size.set_ylabel(r"$R_g / R_g(0)$")
    for ax in (left, size):
        ax.set_xlabel(r"$t$ [$\tau_c$]")
        ax.legend(fontsize="x-small", frameon=False)
    if path:
        plots.save_figure(fig, path)
    return fig


def snapshots(path, times, out=None):
    """``plots.snapshots_figure`` of a cloud run file at the stored frames nearest ``times``."""
    from ..store.runfile import read_trajectory

    trajectory = read_trajectory(path)
    t = trajectory["time"]
    frames = [(float(t[i]), trajectory["positions"][i])
              for i in sorted({int(np.argmin(np.abs(t - x))) for x in times})]
    p = trajectory["parameters"]
    title = (f"cloud M = {trajectory['n_filaments']}, N = {trajectory['N']}, "
             f"R = {float(p['radius']):g} L, B = {float(p['B']):g}, {p['mobility']} "
             f"(x-z projection)")
    return plots.snapshots_figure(frames, trajectory["filament"], title=title, path=out)
