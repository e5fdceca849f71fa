"""What a suspension's accuracy is judged by (simulation/solver.py ``_judge_statistics``).

A many-filament suspension is chaotic: the Richardson shadow's trajectory parts from the main
one after a few ``tau_c`` (docs/suspensions.md, "Chaos and what is judged"), so a long run is
judged by its time averages against the shadow's, within their statistical errors, not by
per-filament final values.
"""
import numpy as np

from filsed_mpi.simulation.config import SimulationConfig
from filsed_mpi.simulation.observables import STATISTICS_SIGMAS, statistics_against_shadow
from filsed_mpi.simulation.solver import Simulation


def _ar1(n, seed, phi=0.8, mean=1.0):
    """A correlated series (AR(1), correlation time ~ 1 / (1 - phi) samples)."""
    rng = np.random.default_rng(seed)
    x = np.empty(n)
    x[0] = 0.0
    for i in range(1, n):
        x[i] = phi * x[i - 1] + rng.standard_normal()
    return mean + 0.1 * x


def test_two_realisations_of_one_statistic_agree_and_a_biased_one_does_not():
    """Main and shadow as two independent realisations of the same correlated process (what
    a chaotic run and its shadow become), 2 000 samples in the window, about 200 correlation
    times: within ``STATISTICS_SIGMAS``; the shadow shifted by ten combined errors: outside,
    and named; identical series: ratio 0; a window of fewer than ``MIN_AVERAGE_SAMPLES``
    samples: not judged (``None``)."""
    t = np.arange(4000) * 0.01
    main = {"t": t, "v_mean": _ar1(4000, 1), "cos2": _ar1(4000, 2, mean=0.5)}
    ratios = []
    for seed in range(3, 23):
        shadow = {"t": t, "v_mean": _ar1(4000, seed), "cos2": _ar1(4000, seed + 100, mean=0.5)}
        verdict = statistics_against_shadow(main, shadow, ["v_mean", "cos2"])
        assert verdict["unreliable"] == []
        ratios.append(verdict["worst"]["ratio"])
    assert max(ratios) < STATISTICS_SIGMAS
    assert 0.3 < np.median(ratios) < 2.0  # the errors are the right size, not inflated
    worst = statistics_against_shadow(main, shadow, ["v_mean", "cos2"])["worst"]
    biased = dict(shadow, cos2=shadow["cos2"] + 10 * np.sqrt(2) * worst["error"] + 1.0)
    verdict = statistics_against_shadow(main, biased, ["v_mean", "cos2"])["worst"]
    assert verdict["name"] == "cos2" and verdict["ratio"] > STATISTICS_SIGMAS
    assert statistics_against_shadow(main, main, ["v_mean"])["worst"]["ratio"] == 0.0
    short = {name: values[:60] for name, values in main.items()}
    assert statistics_against_shadow(short, short, ["v_mean"]) is None


def test_a_window_of_a_few_correlation_times_cannot_fault_an_average():
    """100 samples of a process correlated over ~30 of them (what a 16-filament suspension's
    second half of 10 tau_c is, sampled every 0.1 tau_c: tau_int 10-35 samples measured):
    blocking finds no plateau, its error is a lower bound, and a shadow far off is not called
    a bias (``unreliable`` names it) -- with the same process over 40 000 samples (300
    correlation times in the window) it is."""
    t = np.arange(200) * 0.1
    main = {"t": t, "v_rms_z": _ar1(200, 1, phi=0.97)}
    shadow = {"t": t, "v_rms_z": _ar1(200, 2, phi=0.97) + 0.5}
    verdict = statistics_against_shadow(main, shadow, ["v_rms_z"])
    assert verdict == {"worst": None, "unreliable": ["v_rms_z"]}
    t = np.arange(40000) * 0.1
    main = {"t": t, "v_rms_z": _ar1(40000, 1, phi=0.97)}
    shadow = {"t": t, "v_rms_z": _ar1(40000, 2, phi=0.97) + 0.5}
    verdict = statistics_against_shadow(main, shadow, ["v_rms_z"])
    assert verdict["unreliable"] == [] and verdict["worst"]["ratio"] > STATISTICS_SIGMAS


def test_a_suspension_with_time_averages_is_judged_by_them():
    """A 3-filament suspension sampled 67 times: judged by its time averages against the
    shadow's (``_judge_statistics`` takes it), ``completed``; sampled 21 times: too short for
    time averages, judged as a trajectory (its final values) as before."""
    common = dict(scene="suspension", filaments=3, N=6, number_density=0.5, B=10.0, seed=3,
                  t_end=0.01)
    long = Simulation(SimulationConfig(output_interval=0.00015, **common).validate())
    report = long.run()
    assert report.outcome == "completed", report.reason
    assert long._judge_statistics() is True
    short = Simulation(SimulationConfig(output_interval=0.0005, **common).validate())
    assert short.run().outcome == "completed"
    assert short._judge_statistics() is False
