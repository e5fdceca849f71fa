"""The suspension part of ``gather`` (issue 19 item 7, ``analysis/suspensions.py``):
``suspensions.csv`` and its units, the summary over seeds against a recomputation, the figures
and the report's section, on a tiny real sweep; the time average's blocking error.

Budget: under 90 s (the sweep of 8 tiny runs in a subprocess, numba warm, and one gather).
"""
import csv
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from filsed_mpi.__main__ import main
from filsed_mpi.analysis import suspensions
from filsed_mpi.simulation.statistics import MIN_SAMPLES
from filsed_mpi.store.runfile import read_extras, read_series

SWEEP = """\
[sweep]
scenes = ["suspension"]
B = [1, 1000]
number_density = [0.5, 1.0]
filaments = 3
seeds = [0, 1]
t_end = 0.01

[run]
N = 6
output_interval = 0.005
"""


@pytest.fixture(scope="module")
def gathered(tmp_path_factory):
    root = tmp_path_factory.mktemp("suspension_gather")
    (root / "sweep.toml").write_text(SWEEP)
    out = root / "sweep"
    # `run` in a subprocess: mpi4py initialised in this process would leave the singleton's
    # environment to every later test that launches MPI jobs
    subprocess.run([sys.executable, "-m", "filsed_mpi", "run", str(root / "sweep.toml"),
                    "--out", str(out)], check=True, capture_output=True, timeout=600)
    assert main(["gather", str(out)]) == 0
    return out


def test_suspensions_csv_rows_units_and_time_averages(gathered, capsys):
    capsys.readouterr()
    table = pd.read_csv(gathered / "suspensions.csv")
    assert list(table.columns) == list(suspensions.COLUMNS)
    assert len(table) == 8  # 2 B x 2 densities x 2 seeds
    assert sorted(set(zip(table.B, table.number_density, table.seed))) == \
        [(B, n, s) for B in (1.0, 1000.0) for n in (0.5, 1.0) for s in (0, 1)]
    assert (table.filaments == 3).all() and (table.N == 6).all()
    units = dict(csv.reader(open(gathered / "suspensions.units.csv")))
    assert units.pop("column") == "unit"
    assert units["v_mean"] == units["v_rms_z"] == units["v_single"] == "L/tau_c"
    assert units["cos2"] == units["S_h"] == units["ratio"] == "1"
    assert set(units) <= set(suspensions.COLUMNS)
    for row in table.itertuples():
        path = gathered / "tasks" / f"{row.name}.h5"
        series, extras = read_series(path), read_extras(path)
        # the box holds 3 filaments at n L^3: its volume is 3 / n
        assert np.prod([float(x) for x in row.box.split()]) == pytest.approx(
            3 / row.number_density, rel=1e-5)
        t = series["t"]
        assert row.t_final == pytest.approx(t[-1], rel=1e-5)
        keep = t >= t[-1] / 2
        assert row.samples == keep.sum()
        for q in suspensions.QUANTITIES:
            assert getattr(row, q) == pytest.approx(series[q][keep].mean(), rel=1e-5)
            # errors by blocking: NaN where the window is shorter than blocking allows
            assert math.isnan(getattr(row, f"{q}_error")) == (keep.sum() < MIN_SAMPLES)
        assert row.v_single == pytest.approx(extras["v_single"], rel=1e-5)
        assert row.v_vertical == pytest.approx(extras["v_vertical"], rel=1e-5)
        assert row.ratio == pytest.approx(row.v_mean / row.v_single, rel=1e-4)
    # a straight filament falls faster along its axis than broadside
    assert (table.v_vertical > table.v_single).all()


def test_a_box_axis_gives_the_density_from_the_edges(gathered):
    from filsed_mpi.analysis.measure import collect

    rows = collect(gathered, write_table=False)
    by_density = suspensions.suspension_rows(rows)
    by_box = suspensions.suspension_rows([dict(r, number_density=None) for r in rows])
    assert [r["number_density"] for r in by_box] == pytest.approx(
        [r["number_density"] for r in by_density], rel=1e-9)


def test_summary_groups_seeds_with_t_intervals(gathered):
    table = pd.read_csv(gathered / "suspensions.csv")
    summary = pd.read_csv(gathered / "suspensions_summary.csv")
    assert list(summary.columns) == list(suspensions.SUMMARY_COLUMNS)
    units = dict(csv.reader(open(gathered / "suspensions_summary.units.csv")))
    assert units["ratio_ci95_lo"] == "1" and units["v_mean_ci95_hi"] == "L/tau_c"
    assert len(summary) == 4 and (summary.seeds == 2).all()
    half = stats.t.ppf(0.975, 1) / math.sqrt(2)
    for s in summary.itertuples():
        members = table[(table.B == s.B) & (table.number_density == s.number_density)]
        assert len(members) == 2
        for q in suspensions.SUMMARY_QUANTITIES:
            x = members[q].to_numpy()
            assert getattr(s, q) == pytest.approx(x.mean(), rel=1e-4)
            width = half * x.std(ddof=1)
            assert getattr(s, f"{q}_ci95_lo") == pytest.approx(x.mean() - width, rel=1e-4,
                                                               abs=1e-9)
            assert getattr(s, f"{q}_ci95_hi") == pytest.approx(x.mean() + width, rel=1e-4,
                                                               abs=1e-9)
        assert s.vertical_ratio == pytest.approx(s.v_vertical / s.v_single, rel=1e-4)


def test_figures_and_report_section(gathered):
    for stem, *_ in suspensions.FIGURES:
        assert (gathered / "figures" / f"{stem}.png").stat().st_size > 0
    report = (gathered / "report.md").read_text()
    section = report.split("## Suspensions", 1)[1].split("\n## ", 1)[0]
    summary = pd.read_csv(gathered / "suspensions_summary.csv")
    # the table has one line per group, the verdicts quote the summary's numbers
    assert section.count("\n| 1 | 6 | 3 |") + section.count("\n| 1000 | 6 | 3 |") == 4
    for s in summary.itertuples():
        assert f"ratio {s.ratio:.3g} [" in section
        assert f"S_h = {s.S_h:.3g} [" in section
    assert "1. mean speed" in section and "flexibility at n L^3 = 0.5" in section
    assert "![suspension_speed](figures/suspension_speed.png)" in section


def test_time_average_of_a_constant_series_has_error_zero():
    t = np.linspace(0.0, 10.0, 41)
    mean, error, samples = suspensions.time_average(t, np.full_like(t, 0.25))
    assert (mean, error, samples) == (0.25, 0.0, 21)
    # only the second half counts, NaN samples (none measured) are skipped
    x = np.where(t < 5.0, 100.0, 2.0)
    x[-1] = np.nan
    assert suspensions.time_average(t, x) == (2.0, 0.0, 20)
    # a fluctuating series: a positive error, the blocking estimate of the window
    x = np.sin(7.3 * t) + 1.0
    mean, error, samples = suspensions.time_average(t, x)
    assert mean == pytest.approx(x[t >= 5.0].mean()) and error > 0


def test_summary_of_one_seed_has_no_interval_and_says_so():
    row = dict(B=1.0, N=6, filaments=3, number_density=0.5, outcome="completed",
               v_single=0.5, v_vertical=0.8, **{q: 0.7 for q in suspensions.SUMMARY_QUANTITIES})
    failed = dict(row, outcome="failed", v_mean=9.0)
    (s,) = suspensions.summary_rows([row, failed])  # the failed run is left out
    assert s["seeds"] == 1 and s["v_mean"] == 0.7 and math.isnan(s["v_mean_ci95_lo"])
    assert s["note"] == "one seed: no interval"
    assert "no interval against" in suspensions.verdicts([s])[0]


def test_a_tree_of_suspensions_only_reports_what_it_holds(gathered, capsys):
    """Issue 19 trial: a sweep of suspension runs only gets no empty paper sections; its
    first section is ``## Suspensions``, and gather's last line names its tables."""
    report = (gathered / "report.md").read_text()
    headers = [line for line in report.splitlines() if line.startswith("## ")]
    assert headers[0] == "## Suspensions"
    for paper in ("## Exponents", "## Threshold", "## The paper's claims", "## The appendix"):
        assert not any(h.startswith(paper) for h in headers), paper
    assert not report.startswith("# The paper, reproduced")
    assert "8 suspension" in report.splitlines()[2]
    capsys.readouterr()
    assert main(["gather", str(gathered)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert "suspensions_summary.csv" in last and "exponents.csv" not in last


def _summary_of(values_by_quantity, seeds):
    """One summary row over ``seeds`` synthetic seeds (quantity -> its values)."""
    base = dict(B=1.0, N=6, filaments=3, number_density=0.5, outcome="completed",
                v_single=0.5, v_vertical=0.8)
    rows = [dict(base, **{q: values_by_quantity.get(q, [0.7] * seeds)[k]
                          for q in suspensions.SUMMARY_QUANTITIES}) for k in range(seeds)]
    (s,) = suspensions.summary_rows(rows)
    return s


def test_intervals_of_two_seeds_are_kept_and_said_to_be_wide():
    """Two seeds: the 95% t interval is mean +- 12.7 standard errors and goes below 0 for a
    positive S_h; it is kept as computed, and the summary, table and verdicts say 2 seeds."""
    s = _summary_of({"S_h": [0.2, 1.8], "ratio": [0.6, 0.9]}, seeds=2)
    assert s["seeds"] == 2 and s["S_h_ci95_lo"] == pytest.approx(1.0 - 12.706 * 0.8 / 1, rel=1e-3)
    assert s["S_h_ci95_lo"] < 0  # not clipped
    assert "2 seeds" in s["note"] and "wide" in s["note"] and "12.7" in s["note"]
    section = "\n".join(suspensions.report_section([dict(s, outcome="completed")], [s]))
    assert "| 2 (< 3) |" in section and "fewer than 3 seeds" in section
    assert f"S_h = {s['S_h']:.3g} [{s['S_h_ci95_lo']:.3g}, " in section
    assert all("(2 seeds)" in line for line in suspensions.verdicts([s])
               if "[" in line)
    three = _summary_of({"S_h": [0.2, 1.8, 1.0]}, seeds=3)
    assert three["note"] == "" and "(< 3)" not in "\n".join(
        suspensions.report_section([dict(three, outcome="completed")], [three]))
    assert not any("seeds)" in line for line in suspensions.verdicts([three]))


def test_error_bars_below_zero_stay_whole_on_linear_axes_and_end_at_the_bottom_of_log_axes():
    from filsed_mpi.analysis import plots

    x, y = np.array([1.0, 2.0]), np.array([0.5, 2.0])
    lo, hi = np.array([-0.4, 1.5]), np.array([1.4, 2.5])
    fig, ax = plots.new_figure()
    bars = suspensions.errorbar(ax, x, y, lo, hi, fmt="o")
    ends = np.concatenate(bars.lines[2][0].get_segments())[:, 1]
    assert ends.min() == pytest.approx(-0.4)  # drawn as computed, below 0
    fig, ax = plots.new_figure()
    ax.set_yscale("log")
    bars = suspensions.errorbar(ax, x, y, lo, hi, fmt="o")
    segments = bars.lines[2][0].get_segments()
    assert all(np.all(np.asarray(seg)[:, 1] > 0) for seg in segments)
    bottom = ax.get_ylim()[0]
    assert bottom > 0 and np.asarray(segments[0])[:, 1].min() == pytest.approx(bottom)
    arrows = [line for line in ax.lines if line.get_marker() == "v"]
    assert len(arrows) == 1 and arrows[0].get_xdata()[0] == 1.0  # the bar that goes on


def test_status_lists_a_suspension_task_by_its_density_and_seed(gathered, tmp_path, capsys):
    """``status`` (and ``run``'s closing table, the same view): a suspension task shows its
    filaments, number density and seed, and its v_mean where it finished; a pending one too."""
    import shutil

    tree = tmp_path / "copy"
    shutil.copytree(gathered, tree)
    table = pd.read_csv(gathered / "suspensions.csv")
    pending = table.iloc[0]
    for suffix in (".h5", ".json"):
        (tree / "tasks" / f"{pending['name']}{suffix}").unlink()
    capsys.readouterr()
    assert main(["status", str(tree)]) == 75  # work remains
    lines = capsys.readouterr().out.splitlines()
    header = lines[1].split()
    assert header[:5] == ["scene", "B", "filaments", "number_density", "seed"]
    assert header[-1] == "v_mean" and "d" not in header
    rows = [line.split() for line in lines[2:10]]
    shown = {(float(r[1]), float(r[3]), int(r[4])): r for r in rows}
    assert len(shown) == 8  # every task told apart
    for row in table.itertuples():
        cells = shown[(row.B, row.number_density, row.seed)]
        assert cells[2] == "3"
        if row.name == pending["name"]:
            assert cells[5] == "pending" and len(cells) == 6  # nothing measured yet
        else:
            assert cells[5] == "completed"
            assert float(cells[-1]) == pytest.approx(
                read_series(gathered / "tasks" / f"{row.name}.h5")["v_mean"][-1], rel=1e-3)


def test_number_density_is_the_dimensionless_n_L3_everywhere(gathered):
    """One convention: the field holds n L^3, its unit is "1" in the registry, the run
    file's /parameters, results.units.csv and both suspension tables' sidecars."""
    import h5py

    from filsed_mpi.simulation.fields import unit_of

    assert unit_of("number_density") == "1"
    path = next((gathered / "tasks").glob("*.h5"))
    with h5py.File(path, "r") as h5:
        unit = h5["parameters/number_density"].attrs["unit"]
    assert (unit.decode() if isinstance(unit, bytes) else unit) == "1"
    for sidecar in ("results.units.csv", "suspensions.units.csv",
                    "suspensions_summary.units.csv"):
        units = dict(csv.reader(open(gathered / sidecar)))
        assert units["number_density"] == "1", sidecar
