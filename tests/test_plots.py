"""Figures (filsed_mpi.analysis.plots): the objects, not only the files."""
import numpy as np
import pytest
from matplotlib.figure import Figure

from filsed_mpi.analysis.deviation import fit_deviation
from filsed_mpi.analysis.fits import fit_power_law
from filsed_mpi.analysis.plots import (LABELS, amplitude_vs_B, deviation_figure, phase_diagram,
                                       power_law_figure, save_figure, time_series_figure)


def legend_texts(ax):
    return [text.get_text() for text in ax.get_legend().get_texts()]


@pytest.fixture
def scene_one_amplitude():
    rng = np.random.default_rng(1)
    d = np.geomspace(0.1, 5.0, 14)
    # |A/A0 - 1| ~ d^-3 at large d, saturating at small d
    y = 0.05 * d**-3 / (1.0 + (0.3 / d) ** 3) * np.exp(0.02 * rng.standard_normal(d.size))
    return d, y, fit_power_law(d, y, expected=-3.0)


def test_power_law_figure_axes_lines_and_legend(scene_one_amplitude, tmp_path):
    d, y, fit = scene_one_amplitude
    fig = power_law_figure(d, y, fit, LABELS["d"], r"$|A/A_0-1|$", path=tmp_path / "A_of_d")
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert ax.get_xlabel() == r"$d$ [$L$]" and "A_0" in ax.get_ylabel()
    texts = legend_texts(ax)
    assert any(f"{fit.exponent:.2f}" in text and f"{fit.stderr:.2f}" in text for text in texts)
    assert any("paper: p = -3" in text for text in texts)
    # fitted line + reference line; the points: inside and outside the window
    assert len(ax.get_lines()) >= 2
    n_points = sum(len(line.get_xdata()) for line in ax.get_lines()
                   if line.get_marker() == "o")
    assert n_points == d.size
    assert fit.n_points < d.size and any("outside" in text for text in texts)
    for suffix in ("png", "pdf"):
        written = tmp_path / f"A_of_d.{suffix}"
        assert written.exists() and written.stat().st_size > 1000


def test_fitted_line_spans_the_window_only(scene_one_amplitude):
    d, y, fit = scene_one_amplitude
    ax = power_law_figure(d, y, fit, LABELS["d"], "y").axes[0]
    fitted = next(line for line in ax.get_lines() if line.get_label().startswith("fit"))
    assert fitted.get_xdata().min() == pytest.approx(fit.window[0])
    assert fitted.get_xdata().max() == pytest.approx(fit.window[1])
    np.testing.assert_allclose(fitted.get_ydata(), np.abs(fit.predict(fitted.get_xdata())))


def test_amplitude_vs_B_is_log_log_with_unit_labels():
    B = np.geomspace(1.0, 1000.0, 20)
    A = 0.004 * B / np.sqrt(1.0 + (B / 150.0) ** 2)
    fit = fit_power_law(B, A, asymptote="small", expected=1.0, n_bootstrap=200)
    ax = amplitude_vs_B(B, A, fit).axes[0]
    assert ax.get_xlabel() == LABELS["B"] and ax.get_ylabel() == r"$A$ [$L$]"
    assert ax.get_xscale() == ax.get_yscale() == "log"
    assert any("p = 1.00" in text for text in legend_texts(ax))


def test_deviation_figure_labels():
    d = np.geomspace(0.3, 6.0, 10)
    v = 1.5 * (1.0 + 0.4 / d)
    fit = fit_deviation(d, v, 1.5, expected=-1.0, n_bootstrap=100)
    ax = deviation_figure(d, v / 1.5 - 1.0, fit, quantity="v").axes[0]
    assert ax.get_ylabel() == "$|v/v_0 - 1|$"
    assert any("p = -1.00" in text for text in legend_texts(ax))


def test_phase_diagram_markers_and_threshold_bracket(tmp_path):
    B = np.array([10, 30, 100, 300, 1000, 10, 30, 100, 300, 3000], dtype=float)
    d = np.array([0.5] * 5 + [1.0] * 5)
    outcome = ["collide", "approach", "approach", "separate", "unsteady",
               "collide", "approach", "separate", "separate", "strange"]
    threshold = {0.5: (100.0, 300.0), 1.0: (30.0, 100.0)}
    fig = phase_diagram(B, d, outcome, threshold, path=tmp_path / "phases.png")
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "linear"
    assert ax.get_xlabel() == LABELS["B"] and ax.get_ylabel() == LABELS["d"]
    by_label = {line.get_label(): len(line.get_xdata()) for line in ax.get_lines()}
    assert by_label["approach"] == 3 and by_label["separate"] == 3
    assert by_label["collide"] == 2 and by_label["unsteady"] == 1
    assert by_label["undecided"] == 1          # the unknown outcome string
    texts = legend_texts(ax)
    assert r"$B^*(d)$ bracket" in texts
    bracket = next(line for line in ax.get_lines() if line.get_marker() == "s")
    np.testing.assert_allclose(sorted(bracket.get_xdata()), [np.sqrt(3000.0), np.sqrt(30000.0)])
    assert (tmp_path / "phases.png").stat().st_size > 1000
    assert (tmp_path / "phases.pdf").stat().st_size > 1000


def test_time_series_figure_one_line_per_curve():
    t = np.linspace(0.0, 10.0, 101)
    series = {"B = 5": 1.5 + 0.0 * t, "B = 150": 1.7 - 0.01 * t,
              "B = 1500": np.column_stack([1.9 + 0.01 * t, 1.9 + 0.02 * t])}
    fig = time_series_figure(t, series, LABELS["v"], reference=1.6)
    ax = fig.axes[0]
    assert ax.get_xlabel() == r"$t$ [$\tau_c$]" and ax.get_ylabel() == r"$v$ [$L/\tau_c$]"
    assert len(ax.get_lines()) == 5            # 1 + 1 + 2 filaments + the reference
    assert legend_texts(ax) == ["B = 5", "B = 150", "B = 1500 (1)", "B = 1500 (2)", "isolated"]
    # runs of different lengths (one stopped at contact)
    short = time_series_figure({"a": t, "b": t[:20]}, {"a": t, "b": t[:20]}, "y")
    assert [len(line.get_xdata()) for line in short.axes[0].get_lines()] == [101, 20]


def test_save_figure_strips_a_suffix(tmp_path):
    fig = time_series_figure([0, 1], {"x": [0, 1]}, "y")
    written = save_figure(fig, tmp_path / "sub" / "fig.pdf")
    assert sorted(p.name for p in written) == ["fig.pdf", "fig.png"]
    assert all(p.stat().st_size > 0 for p in written)


def test_log_axes_under_a_decade_have_tick_labels_that_do_not_overlap(tmp_path):
    d = np.array([0.5, 0.6, 0.7, 0.85, 1.0])
    fig = power_law_figure(d, 0.3 / d, None, LABELS["d"], LABELS["v_x"], expected=-1.0)
    save_figure(fig, tmp_path / "short")
    renderer = fig.canvas.get_renderer()
    for axis in (fig.axes[0].xaxis, fig.axes[0].yaxis):
        labels = [t for t in axis.get_ticklabels(which="both")
                  if t.get_text() and t.get_visible()]
        lo, hi = sorted(axis.get_view_interval())
        inside = [t for t in labels if lo <= (t.get_position()[0] if axis is fig.axes[0].xaxis
                                               else t.get_position()[1]) <= hi]
        assert 2 <= len(inside) <= 6
        boxes = sorted((t.get_window_extent(renderer) for t in inside),
                       key=lambda b: b.x0 if axis is fig.axes[0].xaxis else b.y0)
        for a, b in zip(boxes, boxes[1:]):
            assert not a.overlaps(b), [t.get_text() for t in inside]


def test_pdf_fonts_are_truetype(tmp_path):
    fig = amplitude_vs_B(np.array([1.0, 10.0, 100.0]), np.array([1e-3, 1e-2, 0.1]))
    pdf, = [p for p in save_figure(fig, tmp_path / "A_B") if p.suffix == ".pdf"]
    data = pdf.read_bytes()
    assert b"/Type3" not in data and b"/CIDFontType2" in data


def test_shape_snapshot_and_outcome_map_figures(tmp_path):
    from filsed_mpi.analysis.plots import outcome_map, shapes_figure, snapshots_figure

    x = np.linspace(-0.5, 0.5, 10)
    fig = shapes_figure([("B = 10 (U)", x, 0.01 * x**2), ("B = 1000 (W)", x, np.cos(6 * x))],
                        path=tmp_path / "shapes_single")
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        "B = 10 (U)", "B = 1000 (W)"]
    assert (tmp_path / "shapes_single.png").stat().st_size > 1000
    pair = np.zeros((20, 3))
    pair[:, 0] = np.r_[x - 0.8, x + 0.8]
    filament = np.repeat([0, 1], 10)
    fig = snapshots_figure([(0.0, pair), (5.0, pair - [0, 0, 6])], filament, title="III")
    assert len(fig.axes) == 2 and fig.axes[1].get_ylim()[1] < 0  # lab frame: it fell
    fig = outcome_map([dict(B=10, d=0.5, outcome="approach", positions=pair, filament=filament),
                       dict(B=100, d=0.5, outcome="separate", positions=None, filament=None)])
    assert [t.get_text() for t in fig.axes[0].get_xticklabels()] == ["10", "100"]
