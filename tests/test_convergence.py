"""The work-precision report on a small case (filsed_mpi/convergence.py)."""
import numpy as np

from filsed_mpi.tools.convergence import (speedup_at_equal_error, work_precision,
                                    work_precision_figure, write_table)


def test_work_precision_rows_figure_and_ratios(tmp_path):
    rows = work_precision(dict(scene="single", B=100.0, t_end=0.2), rtols=(1e-3, 1e-5),
                          implicit_dts=(0.002,), inertial_dts=(1e-6,), budget=0.5,
                          echo=lambda *_: None)
    by = {(r["integrator"], r["control"], r["value"]): r for r in rows}
    loose, tight = by[("implicit", "rtol", 1e-3)], by[("implicit", "rtol", 1e-5)]
    assert tight["error_position_L"] < loose["error_position_L"]
    assert tight["steps"] > loose["steps"]
    inertial = by[("inertial", "dt", 1e-6)]
    # 2e5 steps cannot run in a 0.5 s budget: cost extrapolated from a short horizon
    assert inertial["extrapolated"] and inertial["steps"] == 200000
    assert inertial["horizon_tau_c"] < 0.2
    assert sum(r["integrator"] == "explicit" for r in rows) == 2
    write_table(rows, tmp_path / "wp.csv")
    assert (tmp_path / "wp.csv").read_text().count("\n") == len(rows) + 1
    figure = work_precision_figure(rows, path=tmp_path / "wp")
    ax = figure.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert (tmp_path / "wp.png").stat().st_size > 0
    for row in speedup_at_equal_error(rows, "inertial"):
        assert np.isnan(row["ratio"]) or row["ratio"] > 0
