"""Seed ensembles of noisy (kT > 0) and perturbed runs in gather (analysis/ensembles.py) and the
thermal sweep axis (sweep/spec.py), on synthetic sweep trees: sealed summaries and small run
files whose values are chosen, so every mean, interval and probability is known exactly."""
import csv
import io
import json
import math
import os

import h5py
import numpy as np
import pytest
from scipy import stats

from filsed_mpi.analysis import ensemble_figures, ensembles, measure, report
from filsed_mpi.store.integrity import seal
from filsed_mpi.sweep.spec import SweepError, load_sweep, parse_sweep

JOBS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "jobs")
T = np.linspace(0.0, 20.0, 201)


def _series(scene, drift, amplitude, rng):
    """Time series of a run file: a steady single filament, or a pair whose centres drift
    apart (``drift > 0``) or together at ``|drift|`` L/tau_c, with white noise of 1e-5 L."""
    n = T.size
    out = {"t": T}
    if scene == "single":
        out.update(A=np.full((n, 1), amplitude), v=np.full((n, 1), 1.25), D=np.zeros((n, 1)),
                   tilt=np.zeros((n, 1)), omega=np.zeros((n, 1)))
        return out
    com = 1.5 + drift * T + rng.normal(0.0, 1e-5, n)
    out.update(A=np.full((n, 2), amplitude), v=np.full((n, 2), 1.2), D=np.zeros((n, 2)),
               tilt=np.zeros((n, 2)), v_x=np.full(n, -drift), v_r=np.zeros(n),
               com_separation=com, separation=com - 1.0)
    return out


def _final_positions(scene, N=10):
    """Final beads: a U (parabola, one minimum of z) per filament."""
    x = np.linspace(-0.5, 0.5, N)
    beads = np.stack([x, np.zeros(N), x ** 2], axis=1)
    if scene == "single":
        return beads
    return np.concatenate([beads, beads + [0.0, 0.0, 2.0]])


class Tree:
    """A synthetic sweep directory: ``add`` one finished task at a time."""

    def __init__(self, path):
        self.path = path
        (path / "tasks").mkdir(parents=True)
        self.manifest = {"tasks": {}}
        self.rng = np.random.default_rng(7)

    def add(self, scene, B, seed=0, kT=0.0, d=None, A=0.1, drift=0.0, outcome="completed",
            extra=None):
        parameters = dict(scene=scene, B=float(B), d=d, N=10, mobility="rpy", contact="stop",
                          integrator="implicit", pin_separation=False, perturbation=0.0,
                          t_end=20.0, seed=seed, kT=kT, dt=None, rtol=None, force=None)
        task_id = f"{len(self.manifest['tasks']):012x}"
        name = f"{scene}-B{B:g}-s{seed}-Pe{kT:g}-{task_id}"
        path = self.path / "tasks" / f"{name}.h5"
        with h5py.File(path, "w") as h5:
            for key, value in _series(scene, drift, A, self.rng).items():
                h5[f"timeseries/{key}"] = value
            h5["final/positions"] = _final_positions(scene)
            h5.attrs["t_final_tau_c"] = 20.0
            for key, value in parameters.items():
                if value is not None:
                    h5.attrs[f"param_{key}"] = value
        observables = {"A": [A] if scene == "single" else [A, A], "v": [1.25]}
        if scene == "III":
            observables.update(v_x=-drift, com_separation=1.5 + 20 * drift)
        summary = dict(name=name, task_id=task_id, parameters=parameters,
                       observables=observables,
                       units={"A": "L", "v": "L/tau_c", "v_x": "L/tau_c",
                              "com_separation": "L"},
                       t_final=20.0, steps=100, wall_time_s=0.1, outcome=outcome,
                       reason="" if outcome == "completed" else "synthetic failure",
                       **(extra or {}))
        (self.path / "tasks" / f"{name}.json").write_text(
            json.dumps(seal(summary, path.read_bytes())))
        self.manifest["tasks"][task_id] = {"name": name, "parameters": parameters}
        (self.path / "sweep.json").write_text(json.dumps(self.manifest))
        return name


#: Amplitudes and tangent correlations (with their in-run standard errors) of the members.
A_PE100 = [0.101, 0.099, 0.103, 0.098, 0.100, 0.102]
C_PE100 = [0.95, 0.96, 0.94, 0.95, 0.97, 0.93]
E_PE100 = [0.01, 0.02, 0.01, 0.01, 0.02, 0.01]
A_PE10 = [0.08, 0.11, 0.09, 0.12, 0.10, 0.07]


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    tree = Tree(tmp_path_factory.mktemp("noisy"))
    tree.add("single", 100, A=0.1)  # the deterministic twin (Pe = infinity)
    for seed, (A, c, e) in enumerate(zip(A_PE100, C_PE100, E_PE100)):
        tree.add("single", 100, seed, kT=0.01, A=A,
                 extra=dict(tangent_correlation=c, tangent_correlation_error=e))
    for seed, A in enumerate(A_PE10):  # seed 5 failed numerically: counted, not used
        tree.add("single", 100, seed, kT=0.1, A=A, outcome="failed" if seed == 5 else
                 "completed")
    # scene III, d = 0.5: deterministic B = 10 approaches, B = 1000 separates; at Pe = 100
    # 3 of 4 seeds approach at B = 10, 1 of 4 at B = 1000
    tree.add("III", 10, d=0.5, drift=-0.01)
    tree.add("III", 1000, d=0.5, drift=+0.01)
    for seed, drift in enumerate([-0.01, -0.01, -0.01, +0.01]):
        tree.add("III", 10, seed, kT=0.01, d=0.5, drift=drift)
    for seed, drift in enumerate([-0.01, +0.01, +0.01, +0.01]):
        tree.add("III", 1000, seed, kT=0.01, d=0.5, drift=drift)
    return tree.path


@pytest.fixture(scope="module")
def gathered(tree):
    """``report.write_report`` of the tree, figures built but not rendered (rendering ~30
    figures to PNG and PDF takes ~45 s on the shared cores; test_plots renders)."""
    patch = pytest.MonkeyPatch()
    patch.setattr(report.plots, "save_figure", lambda fig, path, formats=("png", "pdf"): [])
    try:
        yield report.write_report(str(tree))
    finally:
        patch.undo()


def _erow(erows, quantity, **where):
    found = [r for r in erows if r["quantity"] == quantity
             and all(r.get(k) == v for k, v in where.items())]
    assert len(found) == 1, (quantity, where, len(found))
    return found[0]


def test_noisy_tasks_differing_in_the_seed_form_ensembles_kept_out_of_the_laws(tree):
    rows = measure.collect(str(tree), write_table=False)
    keys = [dict(k) for k in ensembles.groups(rows)]
    assert sorted((k["scene"], k["B"], k["kT"]) for k in keys) == [
        ("III", 10.0, 0.01), ("III", 1000.0, 0.01), ("single", 100.0, 0.01),
        ("single", 100.0, 0.1)]
    runs = measure.Runs(rows)
    assert [r["kT"] for r in runs.select("single")] == [0.0]  # the laws see no noise
    assert len(runs.select("single", noisy=True)) == 11
    points, _ = measure.phase_points(runs)
    assert [(p["B"], p["outcome"]) for p in points] == [(10.0, "approach"),
                                                        (1000.0, "separate")]


def test_means_intervals_in_run_errors_and_the_deterministic_value(gathered):
    erows = gathered["ensembles"]
    a = _erow(erows, "A_1", scene="single", kT=0.01)
    n = len(A_PE100)
    half = stats.t.ppf(0.975, n - 1) * np.std(A_PE100, ddof=1) / math.sqrt(n)
    assert a["mean"] == pytest.approx(np.mean(A_PE100), rel=1e-12)
    assert a["ci95_hi"] - a["mean"] == pytest.approx(half, rel=1e-9)
    assert a["unit"] == "L" and a["Pe"] == pytest.approx(100.0) and a["deterministic"] == 0.1
    c = _erow(erows, "tangent_correlation", scene="single", kT=0.01)
    assert c["unit"] == "1" and c["mean"] == pytest.approx(np.mean(C_PE100))
    assert c["in_run_error"] == pytest.approx(math.sqrt(np.sum(np.square(E_PE100))) / n)
    assert math.isnan(a["in_run_error"])  # no member reports an error of A
    f = _erow(erows, "A_1", scene="single", kT=0.1)  # the failed member is counted, not used
    assert (f["members"], f["usable"], f["failed"]) == (6, 5, 1)
    assert f["mean"] == pytest.approx(np.mean(A_PE10[:5]))
    assert _erow(erows, "shape_U_1", scene="single", kT=0.1)["count"] == 5


def test_scene_III_outcome_probabilities_with_wilson_intervals(gathered, tree):
    erows = gathered["ensembles"]
    t = _erow(erows, "phase_together", scene="III", B=10.0)
    # 3 of 4: the 95% Wilson score interval [0.3006, 0.9544] (z = 1.95996)
    assert (t["count"], t["usable"]) == (3, 4) and t["mean"] == 0.75
    assert (t["ci95_lo"], t["ci95_hi"]) == pytest.approx((0.30064, 0.95441), abs=2e-5)
    assert _erow(erows, "phase_separate", scene="III", B=1000.0)["count"] == 3
    pandas = pytest.importorskip("pandas")
    frame = pandas.read_csv(tree / "phase_probabilities.csv")
    assert list(frame["B"]) == [10.0, 1000.0] and list(frame["n_approach"]) == [3, 1]
    assert list(frame["p_together"]) == [0.75, 0.25] and list(frame["Pe"]) == [100.0, 100.0]
    units = dict(csv.reader(open(tree / "phase_probabilities.units.csv")))
    assert units["kT"] == "F_e L" and units["p_together"] == "1" and units["d"] == "L"


def test_ensemble_tables_read_in_pandas_and_xarray_with_units(gathered, tree):
    pandas = pytest.importorskip("pandas")
    frame = pandas.read_csv(tree / "ensembles.csv")
    a = frame[(frame["quantity"] == "A_1") & (frame["scene"] == "single")]
    assert sorted(a["Pe"]) == [10.0, 100.0] and set(a["unit"]) == {"L"}
    det = frame[(frame["quantity"] == "A_1") & (frame["scene"] == "single")]["deterministic"]
    assert list(det) == [0.1, 0.1]
    units = dict(csv.reader(open(tree / "ensembles.units.csv")))
    assert units["kT"] == "F_e L" and units["B"] == "1" and units["t_end"] == "tau_c"
    xarray = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xarray.open_dataset(tree / "ensembles.h5", engine="h5netcdf") as ds:
        assert ds["mean"].dims == ("row",) and ds.sizes["row"] == len(frame)
        assert ds["kT"].attrs["units"] == "F_e L" and ds["d"].attrs["units"] == "L"
        assert "A_1" in set(ds["quantity"].values)


def test_distribution_and_peclet_phase_figures(gathered, tree):
    figures = gathered["figures"]
    fig, caption = figures["ensemble_single_A_1"]
    ax = fig.axes[0]
    assert ax.get_ylabel() == r"$A$ [$L$], filament 1"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["Pe=100", "Pe=10"]
    violins = [c for c in ax.collections if type(c).__name__ in ("PolyCollection",
                                                                  "FillBetweenPolyCollection")]
    assert len(violins) == 2  # both ensembles have >= 5 usable members
    assert any("deterministic" in t.get_text() for t in ax.get_legend().get_texts())
    assert "ensemble_single_tangent_correlation" in figures
    fig, _ = figures["III_phase_diagram_Pe"]
    titles = [a.get_title() for a in fig.axes]
    assert titles[:2] == [r"Pe = $\infty$ (deterministic)", "Pe = 100"]
    assert fig.axes[-1].get_ylabel() == "P(approach or collide)"  # the colour bar
    fig, _ = figures["III_together_d0.5"]
    lines = fig.axes[0].get_lines()
    assert any(list(line.get_ydata()) == [0.75, 0.25] for line in lines)
    fig.savefig(io.BytesIO(), format="png", dpi=50)  # the panels and colour bar lay out
    md = (tree / "report.md").read_text()
    assert "Pe 100" in md and "3/4: 0.75 [0.30, 0.95]" in md


# ---------------------------------------------------------------------------------------------
# the sweep axis

SPEC = """
[sweep]
scenes = ["single"]
B = [10, 100]
seeds = { count = 3 }
{axis}
[run]
N = 20
mobility = "rpy"
dt = 2e-3
"""


def _sweep(axis, run=""):
    return parse_sweep(SPEC.replace("{axis}", axis) + run)


def test_kT_and_Pe_axes_are_one_design():
    by_kT = _sweep("kT = [0.1, 0.01]")
    by_Pe = _sweep("Pe = [10, 100]")
    assert by_kT.task_ids() == by_Pe.task_ids() and len(by_kT.tasks) == 12
    assert sorted({t.config.kT for t in by_Pe.tasks}) == [0.01, 0.1]
    assert any(t.label == "single-B100-Pe10-s2" for t in by_Pe.tasks)
    # Pe = inf (kT = 0) draws no random number: the deterministic run, once, under the name
    # and identity it has without the axis
    plain = parse_sweep(SPEC.replace("seeds = { count = 3 }", "").replace("{axis}", ""))
    with_inf = _sweep("Pe = [inf, 100]")
    deterministic = [t for t in with_inf.tasks if t.config.kT == 0.0]
    assert sorted(t.task_id for t in deterministic) == sorted(plain.task_ids())
    assert len(with_inf.tasks) == 2 + 6
    # perturbed starts: each seed is another run, also at kT = 0
    assert len(_sweep("Pe = [inf, 100]", "perturbation = 1e-3\n").tasks) == 12


@pytest.mark.parametrize("axis, run, key, message", [
    ("kT = [-0.1]", "", "sweep.kT[0]", "must be >= 0"),
    ("Pe = [0, 10]", "", "sweep.Pe[0]", "must be > 0"),
    ("Pe = [nan]", "", "sweep.Pe[0]", "must be > 0"),
    ('Pe = ["10"]', "", "sweep.Pe[0]", "must be a number"),
    ("Pe = []", "", "sweep.Pe", "empty list"),
    ("kT = [0.1]\nPe = [10]", "", "sweep.Pe", "not both"),
    ("kT = [0.1]", "kT = 0.2\n", "sweep.kT", "not both"),
    ("Pe = { log_from = 10, log_to = 0, count = 3 }", "", "sweep.Pe", "> 0"),
])
def test_bad_thermal_axes_name_the_key(axis, run, key, message):
    with pytest.raises(SweepError) as error:
        _sweep(axis, run)
    assert error.value.key == key and message in error.value.reason


def test_peclet_job_parses_into_the_issue_ensemble():
    sweep = load_sweep(os.path.join(JOBS, "peclet.toml"))
    noisy = [t for t in sweep.tasks if t.config.kT > 0]
    assert len(noisy) == 16 * 4 * 4
    assert sorted({round(1 / t.config.kT) for t in noisy}) == [10, 100, 1000, 10000]
    assert len({t.config.B for t in noisy}) == 4 and {t.config.N for t in noisy} == {20}
    assert {t.config.mobility for t in sweep.tasks} == {"rpy"}
    assert len(sweep.tasks) - len(noisy) == 4  # the deterministic twins, once per B


def test_gather_prints_the_outcome_probabilities(gathered, tree, capsys):
    report.print_summary(gathered, str(tree))
    out = capsys.readouterr().out
    assert "III B=10 d=0.5 Pe=100: P(approach or collide) = 0.75 [0.30, 0.95] over 4 seeds" in out


def test_a_twin_from_before_the_thermal_fields_is_the_deterministic_value():
    """Rows written before ``kT`` and ``no_field`` existed lack them: they hold the defaults
    (``fields.IDENTITY_OPTIONAL``), so an old deterministic run pairs with new noisy ones."""
    from filsed_mpi.simulation.config import SimulationConfig

    new = dict(SimulationConfig(B=100.0, kT=0.01, seed=3).as_dict(), _path="x", A_1=0.2,
               outcome="completed")
    old = {k: v for k, v in SimulationConfig(B=100.0).as_dict().items()
           if k not in ("kT", "no_field")}
    old.update(_path="y", A_1=0.1, outcome="completed")
    other = dict(old, B=10.0, A_1=0.05)
    key = ensembles.group_key(new)
    assert list(ensembles.groups([new, old, other])) == [key]
    assert ensembles.deterministic_values(key, [new, old, other]) == {"A_1": 0.1}


def test_timestep_bias_from_two_step_sizes():
    """Means that follow m(dt) = 1 + dt (weak order 1) at dt = 0.01 and 0.02: the bias of each
    is its own dt, and its error combines the two intervals over seeds."""
    t = stats.t.ppf(0.975, 3)
    rows = []
    for dt, se in ((0.01, 0.001), (0.02, 0.002)):
        key = (("scene", "single"), ("B", 100.0), ("dt", dt), ("output_interval", dt * 5))
        rows.append(dict(_key=key, dt=dt, quantity="A_1", mean=1.0 + dt, count=4,
                         ci95_hi=1.0 + dt + t * se, note="Student t over seeds"))
    rows.append(dict(rows[0], _key=(("scene", "single"), ("B", 10.0), ("dt", 0.01))))
    fine, coarse, alone = ensembles.timestep_bias(rows)
    assert fine["dt_bias"] == pytest.approx(0.01) and coarse["dt_bias"] == pytest.approx(0.02)
    assert fine["dt_bias_error"] == pytest.approx(math.hypot(0.001, 0.002))
    assert coarse["dt_bias_error"] == pytest.approx(math.hypot(0.001, 0.002) / 0.5)
    assert math.isnan(alone["dt_bias"])  # no twin at another step


def test_distributions_take_one_panel_per_B_when_Pe_varies_with_it(tmp_path, gathered):
    fig, _ = gathered["figures"]["ensemble_III_A_1"]  # only B varies: one panel, ticks B
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["B=10", "B=1000"]
    tree = Tree(tmp_path / "grid")
    for B in (10, 100):
        for kT in (0.1, 0.01):
            for seed in range(2):
                tree.add("single", B, seed, kT=kT, A=0.001 * B * (1 + seed))
    rows = measure.collect(str(tmp_path / "grid"), write_table=False)
    figures = {stem: fig for stem, fig, _ in ensemble_figures.distribution_figures(rows)}
    axes = figures["ensemble_single_A_1"].axes
    assert [ax.get_title() for ax in axes] == ["B=10", "B=100"]
    assert [t.get_text() for t in axes[1].get_xticklabels()] == ["Pe=100", "Pe=10"]
    means = [line.get_ydata()[0] for line in axes[1].get_lines() if line.get_marker() == "s"]
    assert means == pytest.approx([0.15, 0.15])  # mean of 0.1 and 0.2 at each Pe
