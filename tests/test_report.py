"""The paper's report from a sweep directory (filsed_mpi/analysis/report.py, measure.py,
laws.py) and the threshold driver (filsed_mpi/sweep/threshold.py): a small real sweep end to
end, a partial sweep, figures, tilted filaments, a stubbed bisection and one real round under
mpirun."""
import csv
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from mpi_helpers import run_mpi

from filsed_mpi.analysis import measure, report

from filsed_mpi.sweep import threshold
from filsed_mpi.__main__ import main


def run_sweep_subprocess(text, directory):
    """``python -m filsed_mpi run`` in a subprocess: MPI initialised in the pytest process
    would leak its environment into the mpirun of later tests."""
    sweep_file = directory.parent / f"{directory.name}.toml"
    sweep_file.write_text(text)
    result = subprocess.run([sys.executable, "-m", "filsed_mpi", "run", str(sweep_file),
                             "--out", str(directory)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr

#: 9 small tasks (N = 10, 1 tau_c): enough distances for a 4-point fit per law.
SMALL = """
[sweep]
scenes = ["single", "I", "III"]
B = [1]
d = [0.3, 0.5, 1.0, 2.0]
t_end = 1.0
[run]
N = 10
output_interval = 0.05
"""


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    directory = tmp_path_factory.mktemp("paper") / "small"
    run_sweep_subprocess(SMALL, directory)
    return directory


@pytest.fixture(scope="module")
def small_report(small_sweep):
    return report.write_report(str(small_sweep))


def test_end_to_end_report_has_the_exponent_table(small_sweep, small_report):
    text = (small_sweep / "report.md").read_text()
    assert "| scene | B | quantity | measured |" in text
    assert "A/A0-1 (I)" in text and "The paper's claims" in text
    rows = list(csv.DictReader(open(small_sweep / "exponents.csv")))
    fitted = {(r["quantity"], r["B"]) for r in rows if r["exponent"]}
    assert ("A/A0-1 (I)", "1") in fitted and ("v/v0-1 (I)", "1") in fitted
    for r in rows:
        if r["exponent"]:
            assert int(r["n_points"]) >= 4 and float(r["window_lo"]) <= float(r["window_hi"])
            assert r["verdict"] in ("reproduced", "contradicted", "out of the asymptotic range")
            # d <= 2 here: no far-field law's window reaches d >= 3 L (laws.reaches_regime)
            if r["quantity"] in ("A/A0-1 (I)", "v/v0-1 (I)", "D (III)"):
                assert r["verdict"] == "out of the asymptotic range"
    phase = list(csv.DictReader(open(small_sweep / "phase_diagram.csv")))
    assert len(phase) == 4 and {p["d"] for p in phase} == {"0.3", "0.5", "1", "2"}
    assert not small_report["missing"]
    # every claim of the paper is listed; one without data says what would measure it
    verdicts = {claim: verdict for claim, verdict, _ in small_report["claims"]}
    assert verdicts["Tilted filament turns perpendicular in a time ~ 1/B"] == \
        "no data (add single runs with tilt)"
    assert "not tested" not in text
    assert "fits are *out of the asymptotic range*" in text
    assert "smoke test" not in text     # only the default sweep says so
    assert "## The appendix, formula by formula" in text and "misprint" in text


def test_figures_are_written_and_have_the_expected_axes(small_sweep, small_report):
    figures = small_report["figures"]
    assert "III_phase_diagram" in figures
    for stem, (fig, caption) in figures.items():
        assert isinstance(fig, Figure) and caption
        for fmt in ("png", "pdf"):
            assert (small_sweep / "figures" / f"{stem}.{fmt}").stat().st_size > 1000
    # the filaments themselves: steady single shapes, pair snapshots, the outcome map
    assert "shapes_single" in figures and "III_outcome_map" in figures
    assert {"snapshots_I_B1_d0.5", "snapshots_III_B1_d2"} <= set(figures)
    legend = [t.get_text() for t in figures["shapes_single"][0].axes[0].get_legend().get_texts()]
    assert legend and legend[0].startswith("B = 1 (")
    fig, _ = figures["III_phase_diagram"]
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and "B" in ax.get_xlabel() and "d" in ax.get_ylabel()
    law_figures = [s for s in figures if s.startswith("A_A0_1_I")]
    assert law_figures
    ax = figures[law_figures[0]][0].axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "log" and "d" in ax.get_xlabel()
    assert any("fit" in text.get_text() for text in ax.get_legend().get_texts())


def test_partial_sweep_lists_the_missing_tasks(small_sweep, small_report, tmp_path, capsys):
    partial = tmp_path / "partial"
    shutil.copytree(small_sweep, partial)
    removed = sorted((partial / "tasks").glob("I-B1-*.h5"))[:2]
    for path in removed:
        path.unlink()
        path.with_suffix(".json").unlink()
    assert main(["gather", str(partial)]) == 0
    out = capsys.readouterr().out
    text = (partial / "report.md").read_text()
    for path in removed:
        assert f"missing: {path.stem} (pending)" in out
        assert path.stem in text.split("## Missing tasks")[1].split("##")[0]
    # the rest is still fitted, to the same numbers; scene I at B = 1 keeps 2 of its 4 d
    full = {(r["quantity"], r["B"]): r for r in csv.DictReader(open(small_sweep
                                                                    / "exponents.csv"))}
    rows = {(r["quantity"], r["B"]): r for r in csv.DictReader(open(partial / "exponents.csv"))}
    assert rows.keys() == full.keys()
    for key, row in rows.items():
        if row["scene"] == "I":
            assert row["exponent"] == "" and row["n_usable"] == "2", row
        else:
            assert row == full[key]
    assert any(row["exponent"] for row in rows.values())


def test_threshold_driver_finds_a_known_threshold_on_a_stub():
    B_star = {0.5: 137.0, 2.0: 900.0}
    calls = []

    def evaluate_round(k, plan):
        calls.append(plan)
        assert all(len(B) <= 2 for B in plan.values())
        return {d: [(B, "approach" if B < B_star[d] else "separate") for B in Bs]
                for d, Bs in plan.items()}

    brackets, known, rounds = threshold.locate_thresholds(
        [0.5, 2.0], evaluate_round, B_lo=5, B_hi=5000, tol=0.05, n=2, max_rounds=20)
    for d, b in brackets.items():
        assert b.resolved and b.lo < B_star[d] <= b.hi and b.ratio <= 1.05
    assert rounds == len(calls) < 12


def _threshold_arguments(out, d, B_lo, B_hi, *extra):
    """One round of ``threshold`` at one ``d``, 2 tau_c, into ``out``."""
    return ["-m", "filsed_mpi", "threshold", "--d", f"{d:g}", "--B-lo", f"{B_lo:g}",
            "--B-hi", f"{B_hi:g}", "--max-rounds", "1", "--t-end", "2", *extra,
            "--out", str(out)]


@pytest.mark.mpi
def test_threshold_driver_runs_a_real_round_under_mpi(tmp_path):
    out = tmp_path / "thr"
    arguments = _threshold_arguments(out, 0.5, 1, 2000, "--N", "10")
    result = run_mpi(2, arguments, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "threshold: round 0, d = 0.5" in result.stdout
    assert len(list((out / "d0.5" / "round00" / "tasks").glob("*.h5"))) == 2
    points, brackets = measure.phase_points(measure.Runs(measure.collect(str(out))))
    assert sorted(p["B"] for p in points) == [1.0, 2000.0]
    results = sorted((out / "d0.5" / "round00" / "tasks").iterdir())
    written = {path.name: path.stat().st_mtime_ns for path in results}
    again = run_mpi(2, arguments, timeout=120)  # the same plan: resumes, nothing recomputed
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("threshold: round 0") == result.stdout.count("threshold: round 0")
    assert {path.name: path.stat().st_mtime_ns
            for path in (out / "d0.5" / "round00" / "tasks").iterdir()} == written


@pytest.mark.mpi
def test_threshold_extends_undecided_runs(tmp_path):
    # d = 4, B = 500 at 2 tau_c: no significant late drift yet (undecided); the round runs it
    # again from the start to 4 tau_c, where it separates
    out = tmp_path / "thr"
    result = run_mpi(2, _threshold_arguments(out, 4, 150, 500, "--extensions", "1"),
                     timeout=180)
    assert result.returncode == 0, result.stderr
    assert "threshold: round 0 extended to t_end = 4, d = 4: B=500 separate" in result.stdout
    assert "threshold: round 0, d = 4: B=150 approach, B=500 separate" in result.stdout
    assert len(list((out / "d4" / "round00x1" / "tasks").glob("*.h5"))) == 1


def test_failed_runs_are_listed_and_their_own_phase(tmp_path):
    """The inertial scheme at dt = 0.01 tau_c fails at once (docs/numerics.md): a failed scene-III
    run is listed in report.md, left out of the fits and counted as ``failed`` in the diagram."""
    text = SMALL.replace('scenes = ["single", "I", "III"]', 'scenes = ["III"]').replace(
        "d = [0.3, 0.5, 1.0, 2.0]", "d = [0.5]") + 'integrator = "inertial"\ndt = 0.01\n'
    directory = tmp_path / "failing"
    run_sweep_subprocess(text, directory)
    result = report.write_report(str(directory))
    assert [r["outcome"] for r in result["failed"]] == ["failed"]
    assert "## Failed and inaccurate tasks" in (directory / "report.md").read_text()
    assert [p["outcome"] for p in result["points"]] == ["failed"]
    assert all(r["fit"] is None for r in result["exponents"])


#: Tilted single filaments (N = 10): t_turn = 193.5/B tau_c at small B (commit d2bd130).
TILTED = """
[sweep]
scenes = ["single"]
B = [10, 20, 40, 80]
t_end = 25.0
[run]
N = 10
tilt = 0.3
output_interval = 0.1
"""


def test_turning_time_is_the_interpolated_fall_of_the_tilt_to_1_over_e():
    t = np.linspace(0.0, 10.0, 11)
    # linear in t: the interpolation is exact, t = 10 (1 - 1/e)
    assert measure.turning_time(t, 0.3 * (1.0 - t / 10.0)) == pytest.approx(10 * (1 - 1 / math.e))
    # exponential, sampled at tau / 10: within the interpolation error of a convex curve
    t = np.linspace(0.0, 30.0, 301)
    assert measure.turning_time(t, -0.2 * np.exp(-t / 4.0)) == pytest.approx(4.0, rel=2e-3)
    assert math.isnan(measure.turning_time(t[:20], 0.2 * np.exp(-t[:20] / 4.0)))  # too short
    assert math.isnan(measure.turning_time(t, np.zeros_like(t)))  # not tilted


def test_tilted_runs_give_the_turning_time_law_and_stay_out_of_the_references(small_sweep,
                                                                             small_report,
                                                                             tmp_path):
    """A tilted sweep nested in the main one: t_turn ~ B^-1 is fitted and judged; the
    straight single runs stay the references of the deviations."""
    tree = tmp_path / "with_tilt"
    shutil.copytree(small_sweep, tree)
    run_sweep_subprocess(TILTED, tree / "tilt")
    result = report.write_report(str(tree))
    verdicts = {claim: (verdict, lines) for claim, verdict, lines in result["claims"]}
    verdict, lines = verdicts["Tilted filament turns perpendicular in a time ~ 1/B"]
    assert verdict == "reproduced", lines
    (turn,) = [r for r in result["exponents"] if r["law"].key == "t_turn(B)"]
    assert abs(turn["fit"].exponent + 1.0) < 0.1 and turn["fit"].n_points == 4
    x, t_turn = turn["points"][0], turn["points"][1]
    np.testing.assert_allclose(x, [10, 20, 40, 80])
    np.testing.assert_allclose(x * t_turn, 193.5, rtol=0.1)  # B t_turn, tau_c
    assert any(line.startswith("B t_turn") for line in lines)
    assert "t_turn_B" in result["figures"]
    rows = {(r["quantity"], r["B"]): r for r in csv.DictReader(open(tree / "exponents.csv"))}
    assert rows[("t_turn(B)", "all")]["scene"] == "single tilted"
    full = {(r["quantity"], r["B"]): r for r in csv.DictReader(open(small_sweep
                                                                    / "exponents.csv"))}
    assert {key: row for key, row in rows.items() if key[0] != "t_turn(B)"} == full


def test_default_sweep_report_says_smoke_test_first(tmp_path):
    from filsed_mpi.store.sweepdir import SweepDirectory
    from filsed_mpi.sweep.spec import DEFAULT_SWEEP_TOML

    assert DEFAULT_SWEEP_TOML.startswith(report.DEFAULT_SWEEP_MARKER)
    (tmp_path / "sweep.toml").write_text(DEFAULT_SWEEP_TOML)
    rows = [{"exponent": -1.0, "verdict": "out of the asymptotic range"},
            {"exponent": -2.0, "verdict": "reproduced"}]
    md = "\n".join(report._scope_note(SweepDirectory(str(tmp_path)), rows))
    assert md.startswith("This is the default sweep, a test of the whole pipeline")
    assert "1 of 2 fits are *out of the asymptotic range*" in md


def test_the_default_sweep_report_opens_on_what_it_found(tmp_path):
    """Issue 22, item 12: the first lines say how each scene's tasks ended, with the mobility
    they ran with, the steady A and v of the completed ones and when the colliding ones
    touched; then that it is no test of the paper, and why scene II runs with RPY."""
    from filsed_mpi.store.sweepdir import SweepDirectory
    from filsed_mpi.sweep.spec import DEFAULT_SWEEP_TOML

    (tmp_path / "sweep.toml").write_text(DEFAULT_SWEEP_TOML)
    tasks = [dict(scene="single", mobility="oseen", outcome="completed", A=0.05, v=1.2),
             dict(scene="single", mobility="oseen", outcome="completed", A=0.4, v=1.6),
             dict(scene="II", mobility="rpy", outcome="collide", contact_time=5.03, A_1=0.3),
             dict(scene="II", mobility="rpy", outcome="collide", contact_time=2.5, A_1=0.3),
             dict(scene="II", mobility="rpy", outcome="completed", A_1=0.2, v_1=2.0),
             dict(scene="III", mobility="oseen", outcome="pending")]
    md = report._scope_note(SweepDirectory(str(tmp_path)), [], tasks)
    assert md[0].startswith("**What the default sweep found**")
    assert md[2] == "- scene single (oseen, 2 tasks): 2 completed; completed: A = 0.05 .. 0.4 " \
                    "L, v = 1.2 .. 1.6 L/tau_c"
    assert md[3] == "- scene II (rpy, 3 tasks): 2 collide, 1 completed; completed: A = 0.2 L, " \
                    "v = 2 L/tau_c; first contact at t = 2.5 .. 5.03 tau_c"
    assert not any("scene III" in line for line in md)  # (a pending task found nothing yet)
    assert "Scene II runs with RPY" in "\n".join(md)


def test_out_of_range_rule():
    from filsed_mpi.analysis import laws
    from types import SimpleNamespace

    law = {l.key: l for l in laws.LAWS}
    fit = lambda lo, hi, p: SimpleNamespace(window=(lo, hi), exponent=p, ci95=(p, p),
                                            window_shift=0.0)
    assert laws.verdict(fit(0.5, 2.0, -1.0), -1.0, law["v/v0-1 (I)"]) == \
        "out of the asymptotic range"
    assert laws.verdict(fit(1.0, 3.0, -1.5), -1.0, law["v/v0-1 (I)"]) == "contradicted"
    assert laws.verdict(fit(0.2, 0.7, -0.5), -0.5, law["omega near (III pinned)"]) == \
        "reproduced"
    assert laws.verdict(fit(0.7, 2.0, -0.5), -0.5, law["omega near (III pinned)"]) == \
        "out of the asymptotic range"
    assert laws.verdict(fit(100, 1000, 1.0), 1.0, law["A(B)"]) == "out of the asymptotic range"
    # the centre-distance fit of III is shifted by L
    assert laws.verdict(fit(3.5, 3.9, -2.0), -2.0, law["D (III)"], shift=1.0) == \
        "out of the asymptotic range"


def test_large_B_extremum_needs_the_tail_spread():
    from filsed_mpi.analysis.claims import _interior_extrema, _minimum_rule, _settling_rule
    rows = [(1e3, 0.02, 0.001), (3e3, 0.005, 0.001), (1e4, 0.03, 0.001)]
    assert _interior_extrema(rows, 1, 2) == [3e3]
    noisy = [(1e3, 0.02, 0.01), (3e3, 0.005, 0.01), (1e4, 0.03, 0.01)]
    assert _interior_extrema(noisy, 1, 2) == []          # within the tails' spread: no regime
    monotone = [(1e3, 0.01, 0.0), (3e3, 0.02, 0.0), (1e4, 0.03, 0.0)]
    assert _interior_extrema(monotone, 1, 2) == []
    assert _settling_rule((0, 3)) == "contradicted"
    assert _settling_rule((3, 3)) == "reproduced"
    assert _minimum_rule(("D", "v_x")) == "reproduced"
    assert _minimum_rule(("D",)) == "partly (D only)"
    assert _minimum_rule(()) == "contradicted"
