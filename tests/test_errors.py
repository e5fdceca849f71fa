"""The reported error estimate tracks the true error; adaptive steps honour rtol."""
import numpy as np
import pytest

from filsed_mpi.simulation.integrators import IntegrationFailure
from filsed_mpi.simulation.config import SimulationConfig
from filsed_mpi.simulation.solver import Simulation
from filsed_mpi.simulation.stepping import StepController


def finish(config):
    simulation = Simulation(config)
    report = simulation.run()
    return simulation, report


def true_and_estimated(simulation, reference):
    """Relative true and estimated errors of A and v (filament 1), and of positions (in L)."""
    a, r = simulation.series.arrays(), reference.series.arrays()
    estimate = simulation.final_errors()
    true = {
        "A": abs(a["A"][-1, 0] - r["A"][-1, 0]) / r["A"][-1, 0],
        "v": abs(a["v"][-1, 0] - r["v"][-1, 0]) / r["v"][-1, 0],
        "position": np.sqrt(((simulation.integrator.absolute_positions
                              - reference.integrator.absolute_positions) ** 2).sum(1)).max(),
    }
    estimated = {"A": estimate["A_error"][0] / r["A"][-1, 0],
                 "v": estimate["v_error"][0] / r["v"][-1, 0],
                 "position": estimate["position_error"]}
    return true, estimated


CASES = [dict(scene="III", d=1.0, B=1.0, t_end=2.0), dict(scene="II", d=0.2, B=100.0, t_end=1.0)]


@pytest.mark.parametrize("case", CASES)
def test_adaptive_error_estimate_tracks_the_true_error(case):
    """Measured ratio estimate/true: 0.85-1.3 (/tmp runs over rtol 1e-3..1e-5); bound: 2x."""
    reference, _ = finish(SimulationConfig(**case, dt=2e-4, output_interval=case["t_end"]))
    for rtol in (1e-3, 1e-4):
        simulation, report = finish(SimulationConfig(**case, rtol=rtol))
        assert report.outcome == "completed"
        true, estimated = true_and_estimated(simulation, reference)
        for name in true:
            assert 0.5 < estimated[name] / true[name] < 2.0, (rtol, name, true, estimated)


@pytest.mark.parametrize("case", CASES + [dict(scene="single", B=200.0, t_end=5.0)])
def test_default_rtol_gives_A_and_v_to_about_1e4(case):
    """StepController.ACCUMULATION is calibrated so A and v land within ~rtol (0.2-2.3x seen)."""
    reference, _ = finish(SimulationConfig(**case, dt=2e-4, output_interval=case["t_end"]))
    simulation, _ = finish(SimulationConfig(**case))
    true, _ = true_and_estimated(simulation, reference)
    assert true["A"] < 3e-4 and true["v"] < 3e-4, true


def test_fixed_step_estimates_for_first_order_schemes():
    """BDF1 and the inertial scheme are first order: error = |main - shadow| / 1."""
    case = dict(scene="single", B=100.0)
    reference, _ = finish(SimulationConfig(**case, t_end=0.5, dt=1e-4, output_interval=0.5))
    simulation = Simulation(SimulationConfig(**case, t_end=0.5, dt=0.01, output_interval=0.5,
                                             order=1))
    simulation.run()
    true, estimated = true_and_estimated(simulation, reference)
    for name in true:
        assert 0.5 < estimated[name] / true[name] < 2.0, (name, true, estimated)

    T = 0.002
    fine, _ = finish(SimulationConfig(**case, t_end=T, integrator="inertial", dt=2.5e-7,
                                      output_interval=T))
    coarse, _ = finish(SimulationConfig(**case, t_end=T, integrator="inertial",
                                        output_interval=T))
    true, estimated = true_and_estimated(coarse, fine)
    for name in true:
        # against dt/4 the reference keeps a quarter of the error: true error ~0.75 of total
        assert 0.5 < estimated[name] / true[name] < 2.5, (name, true, estimated)


def test_error_estimates_are_stored_for_every_observable_and_time():
    simulation, _ = finish(SimulationConfig(scene="III", d=0.5, B=10.0, t_end=0.5))
    errors = simulation.errors()
    series = simulation.series.arrays()
    for name in series:
        if name != "t":
            assert errors[f"{name}_error"].shape == series[name].shape
    assert errors["position_error"][0] == 0.0  # both start from the same state
    assert np.all(np.isfinite(errors["position_error"]))


def test_tighter_rtol_means_smaller_estimated_error_and_more_steps():
    results = [finish(SimulationConfig(scene="III", d=1.0, B=10.0, t_end=1.0, rtol=rtol))
               for rtol in (1e-3, 1e-4, 1e-5)]
    position_errors = [s.final_errors()["position_error"] for s, _ in results]
    steps = [report.steps for _, report in results]
    assert position_errors[0] > position_errors[1] > position_errors[2]
    assert steps[0] < steps[1] < steps[2]


def test_contact_is_located_by_step_retries():
    """Adaptive steps are retried until the contact is timed to 1e-6 tau_c."""
    simulation, report = finish(SimulationConfig(scene="III", d=0.2, B=1.0, t_end=2.0))
    assert report.outcome == "collide"
    separation = simulation.series.arrays()["separation"][-1]
    two_a = simulation.system.b  # 2a = b, in units of L = 1
    # at contact the beads have just crossed 2a: the last step moves them < 1e-4 L
    assert two_a * (1 - 1e-3) < separation < two_a
    assert report.rejected > 0


def test_a_failing_integrator_ends_the_run_as_failed_with_its_last_good_state(monkeypatch):
    simulation = Simulation(SimulationConfig(scene="single", B=10.0, t_end=1.0, dt=0.01))
    original_step = type(simulation.integrator).step
    calls = {"n": 0}

    def failing_step(self, dt):
        calls["n"] += 1
        if calls["n"] > 30:
            raise IntegrationFailure("injected: solve failed")
        original_step(self, dt)

    monkeypatch.setattr(type(simulation.integrator), "step", failing_step)
    report = simulation.run()
    assert report.outcome == "failed" and "injected" in report.reason
    assert 0 < report.t_final < 1.0
    assert np.all(np.isfinite(simulation.integrator.positions))
    assert simulation.series.times[-1] == pytest.approx(report.t_final)


def test_adaptive_failure_retries_smaller_then_gives_up_cleanly(monkeypatch):
    simulation = Simulation(SimulationConfig(scene="single", B=10.0, t_end=1.0))
    original_step = type(simulation.integrator).step

    def flaky_step(self, dt):
        if self.time > 0.3 and dt > 1e-3:  # a solve that fails unless the step is small
            raise IntegrationFailure("injected: too large")
        original_step(self, dt)

    monkeypatch.setattr(type(simulation.integrator), "step", flaky_step)
    report = simulation.run()
    assert report.outcome == "completed"
    assert report.rejected > 0


def test_step_controller_lands_on_outputs_grows_at_most_2x_and_clips_its_factors():
    config = SimulationConfig(scene="single", t_end=1.0).validate()
    system, _, _ = config.build()
    control = StepController(config, system, order=2)
    H = control.macro_step
    assert H == system.from_tau_c(StepController.initial_step)
    assert control.macro_length(0.5 * H) == 0.5 * H  # the rest of the interval, exactly
    assert control.macro_length(1.5 * H) == 0.75 * H  # two halves rather than a sliver
    assert control.judge(H, [0.0, float("nan")], None) == (True, 0.0)
    assert control.macro_step == 2.0 * H  # no error: the largest growth
    accepted, error = control.judge(H, [float("nan")] * 2, lambda: 1.0)  # the shadow's 1 L
    assert not accepted and error > 1 and control.macro_step == 0.1 * H
    control.taken(H)
    control.macro_step = 10 * H
    assert control.macro_length(100 * H) == 2 * H  # at most twice the last accepted step
    assert control.retry_after_failure(H) and control.macro_step == H / 4
    assert not control.retry_for_contact(system.from_tau_c(StepController.contact_resolution))
    control.macro_step = 0.5 * system.from_tau_c(StepController.min_step)
    assert control.collapsed
    fixed = StepController(SimulationConfig(scene="single", t_end=1.0, dt=0.01).validate(),
                           system, order=2)
    interval = system.from_tau_c(0.05)
    assert fixed.macro_length(interval) == interval / 3  # equal steps of at most 2 dt
    assert not fixed.retry_after_failure(interval) and not fixed.retry_for_contact(interval)


def test_without_the_shadow_every_estimate_is_nan_and_only_main_steps_are_solved():
    simulation, report = finish(SimulationConfig(scene="single", B=10.0, t_end=0.1, dt=0.01,
                                                 error_estimate=False))
    assert report.outcome == "completed" and report.solves == report.steps == 10
    assert all(np.isnan(values).all() for values in simulation.errors().values())
    assert simulation.shadow.integrator.iteration == 0  # never stepped
