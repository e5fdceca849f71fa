"""The work-precision report on a small case (filsed_mpi/tools/convergence.py)."""
import numpy as np
import pytest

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
    # ratios: baseline wall time over the implicit one's at the same position error (the
    # implicit rtol curve interpolated in log-log), nan where that error is outside the curve
    implicit = [r["error_position_L"] for r in rows if r["control"] == "rtol"]
    speedups = speedup_at_equal_error(rows, "inertial")
    assert [row["dt"] for row in speedups] == [1e-6]
    for row in speedups:
        inside = min(implicit) <= row["error_position_L"] <= max(implicit)
        assert np.isnan(row["ratio"]) != inside
        if inside:
            assert row["ratio"] == row["baseline_wall_s"] / row["implicit_wall_s"] > 0
    curve = [dict(integrator="implicit", control="rtol", value=1e-3, error_position_L=1e-2,
                  wall_s=1.0),
             dict(integrator="implicit", control="rtol", value=1e-5, error_position_L=1e-4,
                  wall_s=100.0)]
    baseline = [dict(integrator="inertial", control="dt", value=2e-6, error_position_L=1e-3,
                     wall_s=1000.0, extrapolated=True),
                dict(integrator="inertial", control="dt", value=1e-6, error_position_L=1e-5,
                     wall_s=5.0, extrapolated=False)]
    inside, outside = speedup_at_equal_error(curve + baseline, "inertial")
    assert inside["implicit_wall_s"] == pytest.approx(10.0)  # log-log midpoint of the curve
    assert inside["ratio"] == pytest.approx(100.0) and inside["extrapolated"]
    assert np.isnan(outside["ratio"]) and np.isnan(outside["implicit_wall_s"])
