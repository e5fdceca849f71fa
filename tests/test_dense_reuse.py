"""``solver = "dense-reuse"``: the dense saddle point refined on a kept inverse
(``integrators.saddle.ReusedSaddlePoint``, docs/numerics.md "Small systems").

The scheme is BDF's: the solves agree with the dense LU's to the refinement tolerance, the
runs converge at second order in ``dt``, and the factorisations are few.
"""
import numpy as np
import pytest

from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.simulation.integrators import DenseSaddlePoint
from filsed_mpi.simulation.integrators.saddle import (REFINEMENT_MAX_RATE,
                                                      ReusedSaddlePoint, polynomial_guess)
from filsed_mpi.simulation.solver import Simulation

PAIR = dict(scene="III", B=200.0, d=1.0)


def _final(solver, **options):
    simulation = Simulation(SimulationConfig(**{**PAIR, "solver": solver, **options}))
    report = simulation.run()
    assert report.outcome == "completed"
    return simulation


def _state_and_forces(t_end=0.3):
    simulation = _final("dense", t_end=t_end, rtol=1e-6)
    system, r = simulation.system, simulation.integrator.positions
    return system, r, simulation.integrator.previous_positions, system.forces_without_bending(r)


def test_a_stale_inverse_refines_to_the_dense_solve():
    system, r, r_prev, external = _state_and_forces()
    r_star = r + 0.5 * (r - r_prev)
    dense = DenseSaddlePoint(system)
    reuse = ReusedSaddlePoint(system, tol=1e-8)
    # the inverse of an earlier state and another step: the next solves refine on it
    reuse.solve(r_prev, r_prev, 0.012, 0.0, system.forces_without_bending(r_prev), None)
    assert reuse.factorisations == 1
    for h in (0.01, 0.011, 0.009):
        u, tensions = reuse.solve(r_star, r, h, 0.0, external, None)
        u_dense, tensions_dense = dense.solve(r_star, r, h, 0.0, external, None)
        speed = np.abs(u_dense).max()
        # to its tolerance, relative to the fastest bead
        assert np.abs(u - u_dense).max() <= 1e-8 * speed
        np.testing.assert_allclose(tensions, tensions_dense, rtol=1e-6,
                                   atol=1e-8 * np.abs(tensions_dense).max())
        # the bound it reports for the step covers what it left
        assert np.abs(u - u_dense).max() * h <= reuse.step_error(h, u)
    assert reuse.factorisations == 1 and reuse.sweeps >= 3


def test_a_too_stale_inverse_is_replaced_and_the_solve_stays_exact():
    system, r, r_prev, external = _state_and_forces()
    reuse = ReusedSaddlePoint(system, tol=1e-12)
    reuse.solve(r, r, 1e-4, 0.0, external, None)  # a step a hundred times shorter
    u, _ = reuse.solve(r, r, 1e-2, 0.0, external, None)
    u_dense, _ = DenseSaddlePoint(system).solve(r, r, 1e-2, 0.0, external, None)
    # the sweeps on the short step's inverse contract by far less than REFINEMENT_MAX_RATE
    assert REFINEMENT_MAX_RATE < 1 and reuse.factorisations == 2
    assert np.abs(u - u_dense).max() <= 1e-10 * np.abs(u_dense).max()


def test_dense_reuse_converges_at_second_order_in_dt_and_agrees_with_dense():
    positions = {dt: _final("dense-reuse", t_end=0.4, dt=dt).integrator.absolute_positions
                 for dt in (0.02, 0.01, 0.005)}
    coarse = np.abs(positions[0.02] - positions[0.01]).max()
    fine = np.abs(positions[0.01] - positions[0.005]).max()
    assert 3.3 < coarse / fine < 4.7  # BDF2: errors fall by 4 when dt halves
    dense = _final("dense", t_end=0.4, dt=0.01)
    reuse = _final("dense-reuse", t_end=0.4, dt=0.01)
    difference = np.abs(reuse.integrator.absolute_positions
                        - dense.integrator.absolute_positions).max()
    # the same scheme: what the refinement leaves is far below the scheme's own error at
    # this dt, and within the solver error the run reports for it
    assert difference < 1e-2 * fine
    assert difference <= reuse.integrator.solver_error
    assert dense.integrator.solver_error == 0.0


def test_adaptive_runs_keep_the_steps_and_factorise_seldom():
    dense = _final("dense", t_end=1.0, rtol=1e-5)
    reuse = _final("dense-reuse", t_end=1.0, rtol=1e-5)
    assert reuse.report.steps == dense.report.steps
    assert reuse.report.solves == dense.report.solves
    for name in ("A", "v"):
        a, b = dense.series.arrays()[name], reuse.series.arrays()[name]
        np.testing.assert_allclose(b, a, rtol=1e-7)
    factorisations = sum(i.saddle_point.factorisations
                         for i in (reuse.integrator, reuse.shadow.integrator))
    assert factorisations * 5 < reuse.report.solves


def test_a_restart_continues_bit_for_bit():
    config = SimulationConfig(**PAIR, solver="dense-reuse", t_end=0.5, rtol=1e-5)
    first = Simulation(config, stop_iteration=40)
    assert first.run().outcome == "stopped"
    state = first.state()
    assert state["integrator/saddle_inverse"].shape[0] > 0
    resumed = Simulation(config)
    resumed.load_state(state)
    resumed.run()
    uninterrupted = Simulation(config)
    uninterrupted.run()
    np.testing.assert_array_equal(resumed.integrator.positions,
                                  uninterrupted.integrator.positions)
    for name, values in uninterrupted.series.arrays().items():
        np.testing.assert_array_equal(resumed.series.arrays()[name], values)


@pytest.mark.parametrize("options", [dict(integrator="inertial"), dict(integrator="explicit"),
                                     dict(kT=0.01, dt=1e-3, order=1, mobility="rpy")])
def test_dense_reuse_is_for_the_deterministic_implicit_scheme_only(options):
    SimulationConfig(**PAIR, solver="dense-reuse", t_end=1.0).validate()
    with pytest.raises(ConfigError) as error:
        SimulationConfig(**PAIR, solver="dense-reuse", t_end=1.0, **options).validate()
    assert error.value.field == "solver"
    assert "deterministic implicit scheme only" in error.value.message


def test_the_starting_guess_extrapolates_the_last_solutions():
    times = (0.1, 0.25, 0.3)
    guesses = [(t, np.array([1.0 + 2.0 * t - 3.0 * t**2, -t])) for t in times]
    np.testing.assert_allclose(polynomial_guess(guesses, 0.4),
                               [1.0 + 0.8 - 3.0 * 0.16, -0.4], rtol=1e-12)
    assert polynomial_guess([], 0.4) is None
    system, r, _, external = _state_and_forces()
    reuse = ReusedSaddlePoint(system, tol=1e-8)
    for time in (0.0, 0.0, 0.01):  # a repeated time replaces the solution held for it
        reuse.solve(r, r, 0.01, time, external, None)
    assert [t for t, _ in reuse.guesses] == [0.0, 0.01]
