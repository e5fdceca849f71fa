"""``gather`` draws the figures the report rests on, as PNG (issue 22, item 10): the snapshots
of every pair run and the distribution of every ensemble observable only with
``--figures all`` (PNG and PDF), a PDF beside each PNG with ``--pdf``."""
import pytest

from filsed_mpi.__main__ import main

SWEEP = """
[sweep]
scenes = ["single", "III"]
B = [10, 100]
d = [1]
t_end = 0.1
[run]
N = 6
dt = 5e-3
output_interval = 0.02
"""


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    where = tmp_path_factory.mktemp("gather")
    (where / "s.toml").write_text(SWEEP)
    assert main(["run", str(where / "s.toml"), "--out", str(where / "out")]) == 0
    return where / "out"


def _figures(directory):
    return sorted(p.name for p in (directory / "figures").iterdir())


def test_the_default_is_the_report_figures_as_png(swept, capsys):
    assert main(["gather", str(swept)]) == 0
    names = _figures(swept)
    assert names and all(name.endswith(".png") for name in names)
    assert not [name for name in names if name.startswith(("snapshots_", "ensemble_"))]
    assert {"shapes_single.png", "III_outcome_map.png", "III_phase_diagram.png"} <= set(names)
    report = (swept / "report.md").read_text()
    assert "--figures all" in report
    cited = {line.split("(figures/")[1].rstrip(")") for line in report.splitlines()
             if "](figures/" in line}
    assert cited == set(names)  # the report cites exactly the figures drawn
    capsys.readouterr()


def test_pdf_on_request(swept, capsys):
    assert main(["gather", str(swept), "--pdf"]) == 0
    names = _figures(swept)
    pngs = {n[:-4] for n in names if n.endswith(".png")}
    assert pngs and pngs == {n[:-4] for n in names if n.endswith(".pdf")}
    capsys.readouterr()


def test_all_figures_on_request(swept, capsys):
    assert main(["gather", str(swept), "--figures", "all"]) == 0
    names = set(_figures(swept))
    assert {"snapshots_III_B10_d1.png", "snapshots_III_B10_d1.pdf",
            "snapshots_III_B100_d1.png"} <= names
    assert "--figures all" not in (swept / "report.md").read_text()
    capsys.readouterr()


def test_an_unknown_figure_set_is_one_line(swept, capsys):
    assert main(["gather", str(swept), "--figures", "some"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) <= 2 and "--figures" in err[-1]
