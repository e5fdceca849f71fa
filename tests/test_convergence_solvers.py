"""The work-precision report with more than one saddle-point solver (``convergence
--solvers``): one adaptive implicit curve per solver, run side by side, and the speed-up of
each against the baselines."""
import numpy as np
import pytest

from filsed_mpi.tools.convergence import (FIELDS, speedup_at_equal_error, work_precision,
                                          work_precision_figure, write_table)


def test_each_solver_gets_its_own_curve_and_ratios(tmp_path):
    rows = work_precision(dict(scene="single", B=100.0, t_end=0.2), rtols=(1e-3, 1e-5),
                          implicit_dts=(), inertial_dts=(), budget=0.5,
                          echo=lambda *_: None, solvers=("auto", "dense-reuse"))
    implicit = [r for r in rows if r["integrator"] == "implicit"]
    assert [(r["value"], r["solver"]) for r in implicit] == [
        (1e-3, "auto"), (1e-3, "dense-reuse"), (1e-5, "auto"), (1e-5, "dense-reuse")]
    # the same scheme: the same steps, and errors that differ by the refinement's share
    # (its tolerance is 0.01 rtol of the velocities: at most a few percent of the error)
    for auto, reuse in zip(implicit[::2], implicit[1::2]):
        assert auto["steps"] == reuse["steps"]
        assert reuse["error_position_L"] == pytest.approx(auto["error_position_L"], rel=0.05)
    assert all(r["solver"] == "" for r in rows if r["integrator"] == "explicit")
    # the CPU time of each run beside its wall time (a shared machine's load shows in the
    # wall time only)
    assert all(0 < r["cpu_s"] for r in rows)
    write_table(rows, tmp_path / "wp.csv")
    assert (tmp_path / "wp.csv").read_text().splitlines()[0].split(",") == list(FIELDS)
    figure = work_precision_figure(rows)
    labels = [text.get_text() for text in figure.axes[0].get_legend().get_texts()]
    assert "implicit, adaptive (rtol)" in labels
    assert "implicit, adaptive, solver dense-reuse" in labels
    # ratios against each solver's own curve
    curve = [dict(integrator="implicit", control="rtol", value=1e-3, error_position_L=1e-2,
                  wall_s=1.0, cpu_s=1.0, solver="auto"),
             dict(integrator="implicit", control="rtol", value=1e-5, error_position_L=1e-4,
                  wall_s=100.0, cpu_s=100.0, solver="auto"),
             dict(integrator="implicit", control="rtol", value=1e-3, error_position_L=1e-2,
                  wall_s=0.1, cpu_s=0.1, solver="dense-reuse"),
             dict(integrator="implicit", control="rtol", value=1e-5, error_position_L=1e-4,
                  wall_s=10.0, cpu_s=10.0, solver="dense-reuse")]
    baseline = [dict(integrator="explicit", control="dt", value=1e-4, error_position_L=1e-3,
                     wall_s=100.0, cpu_s=50.0, extrapolated=False, solver="")]
    default, = speedup_at_equal_error(curve + baseline, "explicit")
    reuse, = speedup_at_equal_error(curve + baseline, "explicit", "dense-reuse")
    assert default["ratio"] == pytest.approx(10.0)
    assert reuse["ratio"] == pytest.approx(100.0)
    cpu, = speedup_at_equal_error(curve + baseline, "explicit", "dense-reuse", "cpu_s")
    assert cpu["baseline_cpu_s"] == 50.0 and cpu["implicit_cpu_s"] == pytest.approx(1.0)
    assert cpu["ratio"] == pytest.approx(50.0)
    assert np.isnan(speedup_at_equal_error(curve + baseline, "explicit", "krylov")[0]["ratio"])
