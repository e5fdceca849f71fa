"""The paper's report from a sweep directory (report.py) and the threshold driver
(threshold.py): a small real sweep end to end, a partial sweep, figures, a stubbed bisection
and one real round under mpirun."""
import csv
import shutil
import subprocess
import sys

import pytest
from matplotlib.figure import Figure

from mpi_helpers import run_mpi

from filsed_mpi.analysis import report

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
            assert r["verdict"] in ("reproduced", "contradicted")
    phase = list(csv.DictReader(open(small_sweep / "phase_diagram.csv")))
    assert len(phase) == 4 and {p["d"] for p in phase} == {"0.3", "0.5", "1", "2"}
    assert not small_report["missing"]


def test_figures_are_written_and_have_the_expected_axes(small_sweep, small_report):
    figures = small_report["figures"]
    assert "III_phase_diagram" in figures
    for stem, (fig, caption) in figures.items():
        assert isinstance(fig, Figure) and caption
        for fmt in ("png", "pdf"):
            assert (small_sweep / "figures" / f"{stem}.{fmt}").stat().st_size > 1000
    fig, _ = figures["III_phase_diagram"]
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and "B" in ax.get_xlabel() and "d" in ax.get_ylabel()
    law_figures = [s for s in figures if s.startswith("A_A0_1_I")]
    assert law_figures
    ax = figures[law_figures[0]][0].axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "log" and "d" in ax.get_xlabel()
    assert any("fit" in text.get_text() for text in ax.get_legend().get_texts())


def test_partial_sweep_lists_the_missing_tasks(small_sweep, tmp_path, capsys):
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
    rows = list(csv.DictReader(open(partial / "exponents.csv")))
    assert rows  # the rest is still fitted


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


def test_threshold_driver_runs_a_real_round_under_mpi(tmp_path):
    out = tmp_path / "thr"
    arguments = ["-m", "filsed_mpi", "threshold", "--d", "0.5", "--B-lo", "1", "--B-hi", "2000",
                 "--max-rounds", "1", "--N", "10", "--t-end", "2", "--out", str(out)]
    result = run_mpi(2, arguments, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "threshold: round 0, d = 0.5" in result.stdout
    assert len(list((out / "d0.5" / "round00" / "tasks").glob("*.h5"))) == 2
    points, brackets = report.phase_points(report.Runs(report.collect(str(out))))
    assert sorted(p["B"] for p in points) == [1.0, 2000.0]
    again = run_mpi(2, arguments, timeout=120)  # the same plan: resumes, nothing recomputed
    assert again.returncode == 0, again.stderr
    assert again.stdout.count("threshold: round 0") == result.stdout.count("threshold: round 0")


def test_failed_runs_are_listed_and_their_own_phase(tmp_path):
    """The inertial scheme at dt = 0.01 tau_c fails at once (README): a failed scene-III run
    is listed in report.md, left out of the fits and counted as ``failed`` in the diagram."""
    text = SMALL.replace('scenes = ["single", "I", "III"]', 'scenes = ["III"]').replace(
        "d = [0.3, 0.5, 1.0, 2.0]", "d = [0.5]") + 'integrator = "inertial"\ndt = 0.01\n'
    directory = tmp_path / "failing"
    run_sweep_subprocess(text, directory)
    result = report.write_report(str(directory))
    assert [r["outcome"] for r in result["failed"]] == ["failed"]
    assert "## Failed tasks" in (directory / "report.md").read_text()
    assert [p["outcome"] for p in result["points"]] == ["failed"]
    assert all(r["fit"] is None for r in result["exponents"])
