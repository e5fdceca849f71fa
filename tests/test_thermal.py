"""Brownian dynamics with rigid bonds (docs/thermal.md): kernels, reproducibility, statistics.

The kernels are checked against dense linear algebra and finite differences; the dynamics
against the exact equilibrium of the free discrete worm-like chain (independent bond
orientations with the bending weight: ``<t_k . t_{k+1}> = coth K - 1/K``), and the
deterministic limit. Budget: about 60 s on one core, most of it the equilibrium runs.
"""
import numpy as np
import pytest

from filsed_mpi.model.brownian import (brownian_force, log_det_metric, metric_force,
                                       metric_offdiagonal_inverse, projected_mobility_times,
                                       rfd_drift, tangent_projection)
from filsed_mpi.model.constraints import constraint_jacobian
from filsed_mpi.model.mobility import mobility
from filsed_mpi.simulation.config import ConfigError, SimulationConfig
from filsed_mpi.simulation.integrators import BrownianIntegrator, ImplicitIntegrator
from filsed_mpi.simulation.observables import blocked_mean
from filsed_mpi.simulation.solver import Simulation


def _random_chain(N, b, seed):
    rng = np.random.default_rng(seed)
    r = np.zeros((N, 3))
    for i in range(1, N):
        t = rng.normal(size=3)
        r[i] = r[i - 1] + b * t / np.linalg.norm(t)
    return r


# ----------------------------------------------------------------------------- config
THERMAL = dict(scene="single", N=6, B=10.0, kT=0.25, no_field=True, mobility="none", order=1,
               dt=1e-3, t_end=0.02, contact="ignore")


def resumed_through_a_checkpoint(config, stop_iteration, path):
    """A run stopped after ``stop_iteration`` steps, written to a checkpoint file at ``path``,
    read back into a fresh ``Simulation`` and run to its end (returned)."""
    from filsed_mpi.store.checkpoint import load_checkpoint, write_checkpoint

    stopped = Simulation(config, stop_iteration=stop_iteration)
    assert stopped.run().outcome == "stopped"
    write_checkpoint(str(path), stopped.state(), "task", config.as_dict())
    resumed = Simulation(config)
    resumed.load_state(load_checkpoint(str(path), "task"))
    resumed.run()
    return resumed


@pytest.mark.parametrize("change, field", [
    (dict(mobility="oseen"), "kT"), (dict(kT=-1.0), "kT"), (dict(kT=float("nan")), "kT"),
    (dict(kT=1e4), "kT"), (dict(order=2), "order"), (dict(dt=None, rtol=1e-3), "rtol"),
    (dict(integrator="inertial", dt=1e-6, order=2), "kT"), (dict(no_field=1), "no_field")])
def test_bad_thermal_input_names_its_field(change, field):
    with pytest.raises(ConfigError) as error:
        SimulationConfig(**{**THERMAL, **change}).validate()
    assert error.value.field == field


def test_oseen_is_refused_with_the_reason():
    with pytest.raises(ConfigError, match="indefinite below about 1.4 b.*rpy"):
        SimulationConfig(**{**THERMAL, "mobility": "oseen"}).validate()


# ----------------------------------------------------------------------------- kernels
def test_tridiagonal_inverse_against_dense():
    c = np.random.default_rng(0).uniform(-1, 1, 12)
    H = 2 * np.eye(13) - np.diag(c, 1) - np.diag(c, -1)
    np.testing.assert_allclose(metric_offdiagonal_inverse(c), np.diag(np.linalg.inv(H), 1),
                               rtol=0, atol=1e-14)


def test_metric_force_is_minus_half_kT_grad_log_det_H():
    N, b, kT = 7, 0.2, 0.7
    r = _random_chain(N, b, 1)
    G = constraint_jacobian(r, 1, N, False)
    assert log_det_metric(r, 1, N) == pytest.approx(np.linalg.slogdet(G @ G.T)[1], abs=1e-13)
    force = metric_force(r, 1, N, kT, np.zeros((N, 3)))
    gradient = np.zeros((N, 3))
    for i in range(N):
        for c in range(3):
            step = np.zeros((N, 3))
            step[i, c] = 1e-6
            gradient[i, c] = (log_det_metric(r + step, 1, N)
                              - log_det_metric(r - step, 1, N)) / 2e-6
    np.testing.assert_allclose(force, -0.5 * kT * gradient, atol=1e-8)
    # the trimer: F = kT c/(4 - c^2) grad c (Kramers: rigid density ~ sqrt(4 - c^2))
    trimer = r[:3]
    t = np.diff(trimer, axis=0) / b
    cos = t[0] @ t[1]
    f = metric_force(trimer, 1, 3, kT, np.zeros((3, 3)))
    grad_c_last = (t[0] - cos * t[1]) / b
    np.testing.assert_allclose(f[2], kT * cos / (4 - cos**2) * grad_c_last, atol=1e-13)


def test_brownian_force_gives_the_mobility_square_root():
    N, b = 5, 0.25
    r = _random_chain(N, b, 2)
    M = mobility(r, 5.0, b / 2, 2)
    xi = np.random.default_rng(3).normal(size=3 * N)
    f = brownian_force(M, xi, 2.0).ravel()
    np.testing.assert_allclose(M @ f, 2.0 * np.linalg.cholesky(M) @ xi, atol=1e-14)


def _projected_mobility(x, N, gamma0, a, kind):
    M = mobility(x, gamma0, a, kind)
    G = constraint_jacobian(x, 1, N, False)
    return M - M @ G.T @ np.linalg.solve(G @ M @ G.T, G @ M)


@pytest.mark.parametrize("kind", [0, 2])
def test_rfd_estimates_the_surface_divergence(kind):
    """The RFD's mean is ``Pi_jk d_k M~_ij`` (central differences along an orthonormal
    tangent basis), and ``normal_drift`` its normal part exactly; free draining: the divergence is normal to the manifold (the mean
    curvature drift), which the bond projection supplies; RPY: it has a tangential part."""
    N, b, gamma0 = 5, 0.2, 5.0
    r = _random_chain(N, b, 4)
    G = constraint_jacobian(r, 1, N, False)
    Pi = np.eye(3 * N) - G.T @ np.linalg.solve(G @ G.T, G)
    v = np.random.default_rng(5).normal(size=3 * N)
    np.testing.assert_allclose(tangent_projection(r, v, 1, N), Pi @ v, atol=1e-14)
    np.testing.assert_allclose(projected_mobility_times(r, v, 1, N, (gamma0, b / 2, kind)),
                               _projected_mobility(r, N, gamma0, b / 2, kind) @ v, atol=1e-13)
    w, V = np.linalg.eigh(Pi)
    basis = V[:, w > 0.5]
    divergence = np.zeros(3 * N)
    for e in basis.T:
        shift = 1e-5 * e.reshape(N, 3)
        divergence += (_projected_mobility(r + shift, N, gamma0, b / 2, kind)
                       - _projected_mobility(r - shift, N, gamma0, b / 2, kind)) @ e / 2e-5
    samples = np.random.default_rng(6).normal(size=(4000, 3 * N))
    drifts = np.array([rfd_drift(r, W, 1e-4 * b, 1, N, (gamma0, b / 2, kind)).ravel()
                       for W in samples])
    mean, spread = drifts.mean(axis=0), drifts.std(axis=0) / np.sqrt(len(drifts))
    assert np.all(np.abs(mean - divergence) < 5 * spread + 1e-9)
    from filsed_mpi.model.brownian import normal_drift
    normal = normal_drift(r, mobility(r, gamma0, b / 2, kind), 1, N).ravel()
    np.testing.assert_allclose(normal, divergence - Pi @ divergence,
                               atol=1e-7 * np.linalg.norm(divergence))
    tangential = np.linalg.norm(Pi @ divergence) / np.linalg.norm(divergence)
    if kind == 0:
        assert tangential < 1e-6
    else:
        assert tangential > 0.1


# ----------------------------------------------------------------------------- reproducibility
def test_kT_zero_is_the_deterministic_path():
    config = SimulationConfig(scene="single", N=6, B=10.0, dt=0.01, t_end=0.1, order=1,
                              mobility="rpy")
    simulation = Simulation(config)
    assert type(simulation.integrator) is ImplicitIntegrator
    assert "tangent_correlation" not in simulation.series.sample(0.0, simulation.integrator
                                                                 .positions, np.zeros((6, 3)))


def test_a_seed_reproduces_and_a_resumed_run_is_the_uninterrupted_one_bitwise(tmp_path):
    config = SimulationConfig(**{**THERMAL, "mobility": "rpy", "t_end": 0.03,
                                 "output_interval": 0.004})
    first, second = Simulation(config), Simulation(config)
    first.run()
    second.run()
    np.testing.assert_array_equal(first.integrator.positions, second.integrator.positions)
    other = Simulation(SimulationConfig(**{**THERMAL, "mobility": "rpy", "t_end": 0.03,
                                           "output_interval": 0.004, "seed": 1}))
    other.run()
    assert np.abs(other.integrator.positions - first.integrator.positions).max() > 1e-3
    resumed = resumed_through_a_checkpoint(config, 11, tmp_path / "thermal.ckpt.h5")
    np.testing.assert_array_equal(resumed.integrator.positions, first.integrator.positions)
    np.testing.assert_array_equal(resumed.shadow.integrator.positions,
                                  first.shadow.integrator.positions)
    for name, values in first.series.arrays().items():
        np.testing.assert_array_equal(resumed.series.arrays()[name], values)


def test_small_kT_converges_to_the_deterministic_run():
    """theta = 1: the Brownian step tends to the BDF1 step. The distance shrinks like
    sqrt(kT) (the noise); at kT = 0 with ``K`` as the implicit operator it is the BDF1 step to
    round-off (the manifold Hessian differs from ``K`` by the tensions' curvature term, an
    O(dt^2) change of the deterministic step)."""
    from dataclasses import replace
    base = SimulationConfig(scene="single", N=8, B=50.0, mobility="rpy", order=1, dt=1e-3,
                            t_end=0.05, kT=1e-2)
    system, _, start = base.build()
    deterministic = ImplicitIntegrator(system, start, order=1)
    for _ in range(50):
        deterministic.step(1e-3)

    def distance(kT, **options):
        noisy = BrownianIntegrator(replace(system, kT=kT, _cache={}), start,
                                   rng=np.random.default_rng(0), theta=1.0, **options)
        for _ in range(50):
            noisy.step(1e-3)
        return np.abs(noisy.positions - deterministic.positions).max()

    distances = [distance(kT) for kT in (1e-4, 1e-6, 1e-8)]
    ratios = np.array(distances[:-1]) / np.array(distances[1:])
    assert np.all((ratios > 10 / 1.5) & (ratios < 10 * 1.5)), distances
    assert distance(0.0, hessian=False) < 1e-12


def test_blocking_error_of_a_correlated_series():
    """AR(1) with correlation 0.9: the blocked error is the true sqrt(var (1+a)/(1-a) / n)."""
    rng, a, n = np.random.default_rng(7), 0.9, 2**16
    x = np.empty(n)
    x[0] = 0.0
    noise = rng.normal(size=n)
    for i in range(1, n):
        x[i] = a * x[i - 1] + noise[i]
    _, error = blocked_mean(x)
    exact = np.sqrt(1 / (1 - a**2) * (1 + a) / (1 - a) / n)
    assert 0.8 * exact < error < 1.3 * exact


def test_manifold_hessian_is_the_second_derivative_along_the_manifold():
    """``v . A v = d^2/ds^2 U(project(r + s v))`` for tangent ``v``, U the bending energy plus
    a constant external force; ``K`` alone is not."""
    from filsed_mpi.model.bending import bending_energy, bending_stiffness
    from filsed_mpi.model.brownian import manifold_hessian
    from filsed_mpi.model.constraints import project_bond_lengths
    N, b, kappa = 6, 0.2, 1.3
    r = _random_chain(N, b, 8)
    external = np.tile([0.0, 0.0, -0.4], (N, 1))
    K = bending_stiffness(N, kappa, b)
    force = external - K @ r
    A = manifold_hessian(r, 1, N, kappa / b**3, force.ravel())
    v = tangent_projection(r, np.random.default_rng(9).normal(size=3 * N), 1, N)

    def energy(s):
        x = r + s * v.reshape(N, 3)
        assert project_bond_lengths(x, 1, N, b, 1e-15, 100) >= 0
        return bending_energy(x, 1, N, kappa, b) - np.sum(external * x)

    s = 1e-4
    second = (energy(s) - 2 * energy(0.0) + energy(-s)) / s**2
    assert v @ A @ v == pytest.approx(second, rel=1e-5)
    quadratic = v @ np.kron(K, np.eye(3)) @ v
    assert abs(quadratic - second) > 1e-2 * abs(second)


# ----------------------------------------------------------------------------- command line
def test_cli_refuses_noise_with_oseen_in_one_line(capsys):
    from filsed_mpi.__main__ import main
    assert main(["simulate", "--kT", "0.1", "--order", "1", "--dt", "0.01"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--kT" in lines[0] and "rpy" in lines[0]


def test_cli_thermal_run_reports_its_equilibrium_results_with_errors(tmp_path, capsys):
    import json

    import h5py
    from filsed_mpi.__main__ import main
    out = tmp_path / "run.h5"
    assert main(["simulate", "--kT", "0.25", "--no-field", "--N", "6", "--B", "10",
                 "--mobility", "rpy", "--order", "1", "--dt", "1e-3", "--t-end", "0.2",
                 "--contact", "ignore", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    thermal = summary["thermal"]
    for name in ("tangent_correlation", "R_ee2", "D_short", "D_kirkwood"):
        assert np.isfinite(thermal[name]) and np.isfinite(thermal[f"{name}_error"])
    assert np.isfinite(thermal["tangent_correlation_bias"])
    assert len(thermal["tangent_correlation_k"]) == 4
    assert summary["thermal_units"]["msd"] == "L^2"
    with h5py.File(out, "r") as h5:
        assert h5["thermal/tangent_correlation"].attrs["unit"] in ("1", b"1")
        assert h5["thermal/msd_lag"].attrs["unit"] in ("tau_c", b"tau_c")
        assert "tangent_correlation" in h5["timeseries"]


# ----------------------------------------------------------------------------- equilibrium
def _equilibrium_series(N, K, mobility, dt_over_tau_b, steps, measure, B=10.0, **options):
    """Run the Brownian integrator of a free chain without field (K = (N-1)/(B kT)) for
    ``steps`` steps of ``dt_over_tau_b`` bond diffusion times ``gamma0 b^2 / kT``; returns
    ``measure(unit bond vectors)`` of the states after each step past the first tenth,
    ``measure`` taking them all at once (``(samples, N - 1, 3)``, one row a sample: numpy
    calls per step cost about a tenth of a 3-bead step)."""
    from filsed_mpi.simulation.randomness import generator
    from filsed_mpi.tools.thermal import equilibrium_config
    config = equilibrium_config(N, K, mobility, 1e-3, 1.0, B=B).validate()
    system, _, start = config.build()
    dt = dt_over_tau_b * system.gamma0 * system.b**2 / system.thermal_energy
    integrator = BrownianIntegrator(system, start, rng=generator(config, "thermal"), **options)
    first = steps // 10
    states = np.empty((steps - first, N, 3))
    for i in range(steps):
        integrator.step(dt)
        if i >= first:
            states[i - first] = integrator.positions
    return np.asarray(measure(np.diff(states, axis=1) / system.b))


def test_rigid_trimer_samples_independent_bonds_with_the_metric_force():
    """Kramers' trimer without bending: the rigid bonds alone weight the bond angle by
    ``sqrt(1 - cos^2/4)`` (``<cos^2> = 0.3210``); with the metric force the bonds are
    independent, ``<cos^2> = 1/3``. 2.5e5 steps, statistical error ~0.5 %; the same run
    without the metric force gives 0.3228 +- 0.0017 (docs/thermal.md)."""
    cos2 = _equilibrium_series(3, 1e-4, "none", 0.015, 250_000,
                               lambda t: np.sum(t[:, 0] * t[:, 1], axis=1) ** 2, B=1e7)
    mean, error = blocked_mean(cos2)
    rigid = 0.3210210538742287  # int c^2 sqrt(1 - c^2/4) dc / int sqrt(1 - c^2/4) dc
    assert error < 0.006 * mean
    assert abs(mean - rigid) > 5 * error  # the test tells 1/3 from the rigid value
    assert abs(mean - 1.0 / 3.0) < 0.01 / 3.0
    assert abs(mean - 1.0 / 3.0) < 4 * error


def test_free_chain_bond_correlations_and_end_to_end_distance():
    """``N = 5``, ``K = 2``, free draining, ``lambda dt = 0.21``: ``<t_k . t_{k+1}>``,
    ``<t_k . t_{k+2}>`` and ``<R^2>`` against the exact discrete worm-like chain (independent
    bonds with the bending weight), within three standard errors. The statistical error here
    is ~1 % (3.4 % for separation 2); the 1 % comparison with a 0.4 % error bar is the 1.5e6-step run of
    docs/thermal.md (not in the suite's time budget). What this run does tell apart: the
    implicit step with ``K`` alone (+5 %)."""
    from filsed_mpi.tools.thermal import bond_correlation, end_to_end_squared

    def measure(t):
        bonds = t.shape[1]
        return np.stack([np.mean(np.sum(t[:, :-1] * t[:, 1:], axis=2), axis=1),
                         np.mean(np.sum(t[:, :-2] * t[:, 2:], axis=2), axis=1),
                         np.sum(np.sum(t, axis=1) ** 2, axis=1) / bonds**2], axis=1)

    values = _equilibrium_series(5, 2.0, "none", 0.0066, 200_000, measure)
    mean, error = blocked_mean(values)
    c = bond_correlation(2.0)
    exact = np.array([c, c**2, end_to_end_squared(2.0, 5)])
    assert np.all(error < np.array([0.015, 0.04, 0.015]) * exact)
    assert np.all(np.abs(mean - exact) < 3 * error), (mean, error, exact)


def _montesi_chain(K, dt_over_tau_b, steps, mobility="none", angles=None, **options):
    """Montesi, Morse & Pasquali (J. Chem. Phys. 122, 084903, 2005): a 9-bead chain at
    ``K = kappa / (b kT)``; ``(mean, error)`` (blocking) of ``<t_i . t_{i+k}>`` for
    ``k = 1, 2, 3`` and ``<R^2>``, and the exact ``(coth K - 1/K)^k`` and discrete-chain
    ``<R^2>``. ``angles``, a list if given, receives each step's 7 bond-angle cosines."""
    from filsed_mpi.tools.thermal import bond_correlation, end_to_end_squared

    def measure(t):
        if angles is not None:
            angles.extend(np.sum(t[:, :-1] * t[:, 1:], axis=2))
        bonds = t.shape[1]
        return np.stack([np.mean(np.sum(t[:, :-k] * t[:, k:], axis=2), axis=1)
                         for k in (1, 2, 3)]
                        + [np.sum(np.sum(t, axis=1) ** 2, axis=1) / bonds**2], axis=1)

    values = _equilibrium_series(9, K, mobility, dt_over_tau_b, steps, measure, **options)
    mean, error = blocked_mean(values)
    c = bond_correlation(K)
    return mean, error, np.array([c, c**2, c**3, end_to_end_squared(K, 9)])


def _bond_angle_cdf(K):
    """The CDF of ``cos theta`` of one bond angle, ``P(x) ~ exp(K x)`` on [-1, 1] (each angle of
    the discrete worm-like chain independent)."""
    return lambda x: np.expm1(K * (np.asarray(x) + 1.0)) / np.expm1(2.0 * K)


def test_montesi_morse_pasquali_stiff_chain_k10():
    """``N = 9``, ``K = 10``, free draining, ``dt = 0.0066 tau_b`` (``lambda dt = 1.06``),
    1.5e4 steps: ``<cos theta> = coth K - 1/K = 0.90000``, the tangent correlations
    ``0.9^k`` (k = 2, 3) and ``<R^2>`` within 3 standard errors, ``<cos theta>`` to 0.3 %
    (3 % of ``1 - <cos theta>``). Measured (this run): -0.20 +- 0.24 %, -0.31 +- 0.95 %,
    -0.33 +- 2.2 %, +0.20 +- 1.7 % (4e4 steps: -0.06 +- 0.13 %). Without the stochastic
    drift (``drift=False``) the same run fails: ``<cos theta>`` +2.35 +- 0.25 %, 9 sigma.
    The bond-angle histogram against ``P(cos theta) ~ exp(K cos theta)``, Kolmogorov-Smirnov
    on the snapshots thinned by the statistical inefficiency (g = 46, 2 058 cosines):
    p = 0.55 at K = 10, 0.0099 at 9.5, 6e-6 at 9, 6e-18 at 8, 6e-4 at 11; unthinned, the
    correlated snapshots give p = 1e-14 even at K = 10."""
    from scipy.stats import kstest

    angles = []
    mean, error, exact = _montesi_chain(10.0, 0.0066, 15_000, angles=angles)
    assert exact[0] == pytest.approx(0.90000, abs=5e-6)
    assert error[0] < 0.003 * exact[0]
    assert np.all(np.abs(mean - exact) < 3 * error), (mean, error, exact)
    # the bond-angle histogram against exp(K cos theta) (Kolmogorov-Smirnov): the snapshots
    # thinned by the series' statistical inefficiency g (blocked over naive variance of the
    # mean cosine), so that they count as independent (the 7 angles of one snapshot are)
    angles = np.array(angles)  # (steps after the first tenth, 7)
    series = angles.mean(axis=1)
    _, blocked = blocked_mean(series[:, None])
    g = max(1.0, (blocked[0] / (series.std() / np.sqrt(len(series)))) ** 2)
    sample = angles[::int(np.ceil(g))].ravel()
    assert len(sample) > 500
    assert kstest(sample, _bond_angle_cdf(10.0)).pvalue > 1e-3
    # and it has the power to see a chain a fifth softer (K = 8: <cos theta> 0.875)
    assert kstest(sample, _bond_angle_cdf(8.0)).pvalue < 1e-6


def test_montesi_morse_pasquali_floppy_chain_k1():
    """``N = 9``, ``K = 1``, free draining, ``dt = 0.01 tau_b`` (``lambda dt = 0.16``), 2e4
    steps: ``<cos theta> = coth K - 1/K = 0.31304``, ``0.31304^2`` and ``<R^2>`` within 3
    standard errors. A weak test (``<cos theta>`` to ~5 %: the bonds of a floppy chain are
    nearly independent, each sample carries little): it tells ``K = 1`` from ``K = 2`` (0.537)
    or from a chain without bending (0) by tens of sigma, not a 1 % bias. Measured: +3.1 +- 4.2 %,
    +7 +- 22 %, ``<R^2>`` -0.2 +- 6.6 %."""
    mean, error, exact = _montesi_chain(1.0, 0.01, 20_000)
    assert exact[0] == pytest.approx(0.31304, abs=5e-6)
    assert error[0] < 0.08 * exact[0]
    assert np.all(np.abs(mean - exact)[[0, 1, 3]] < 3 * error[[0, 1, 3]]), (mean, error, exact)


# ----------------------------------------------------------------------------- large steps
STIFF = dict(scene="single", N=20, B=10.0, kT=0.1, mobility="rpy", order=1, dt=2e-3,
             t_end=0.012, output_interval=0.004, contact="ignore")


def test_an_inaccurate_step_is_split_on_its_own_brownian_path(tmp_path):
    """Pe = 10, B = 10, N = 20 from straight at dt = 0.62 tau_b: the first steps failed before
    the bridge (bond projection without solution, then displacements of 10 b from the
    indefinite manifold Hessian). Now the run completes with exact bonds, splits counted,
    reproducible and resumable bitwise across split steps."""
    config = SimulationConfig(**STIFF)
    first = Simulation(config)
    assert first.run().outcome == "completed"
    assert first.integrator.subdivided_steps > 0
    assert first.integrator.max_bond_error < 1e-12
    assert first.thermal_summary()["subdivided_steps"] == first.integrator.subdivided_steps
    resumed = resumed_through_a_checkpoint(config, 3, tmp_path / "stiff.ckpt.h5")
    np.testing.assert_array_equal(resumed.integrator.positions, first.integrator.positions)
    assert resumed.integrator.subdivided_steps == first.integrator.subdivided_steps


def test_the_halves_of_a_split_step_sum_to_its_wiener_increment():
    """Force two levels of splitting: the accepted sub-steps' ``sqrt(dt_h) xi_h`` sum to the
    step's ``sqrt(dt) xi`` and their ``dt_h`` to ``dt`` (the path is kept, not redrawn)."""
    config = SimulationConfig(**{**THERMAL, "t_end": 1.0})
    simulation = Simulation(config)
    integrator = simulation.integrator
    taken, original = [], integrator._try_step
    from filsed_mpi.simulation.integrators import IntegrationFailure

    def try_step(r, external, xi, W, dt):
        if dt > 0.3 * config.dt:  # the whole step and its halves fail: quarters
            raise IntegrationFailure("forced")
        taken.append((dt, xi.copy()))
        return original(r, external, xi, W, dt)

    integrator._try_step = try_step
    xi = np.random.default_rng(3).standard_normal(3 * config.N)
    integrator._bridged_step(integrator.positions, config.dt, xi, 0)
    assert [dt for dt, _ in taken] == [config.dt / 4] * 4
    total = sum(np.sqrt(dt) * x for dt, x in taken)
    np.testing.assert_allclose(total, np.sqrt(config.dt) * xi, rtol=0, atol=1e-14)
    assert integrator.subdivided_steps == 1


# ----------------------------------------------------------------------------- summaries
@pytest.mark.parametrize("mobility, t_end", [("none", 0.05), ("rpy", 0.01)])
def test_every_observable_goes_through_the_time_averages(mobility, t_end):
    """Issue 21's crash: free draining's ``D_kirkwood`` is constant (one float, whose mean
    is not exactly it) and ``statistics.blocking`` divided by a zero blocked variance at the
    end of a valid run. Every entry of the summary is now a finite number (constant series:
    their value with error 0), free draining and RPY."""
    config = SimulationConfig(scene="single", N=10, B=3.0, kT=1.0, no_field=True,
                              mobility=mobility, contact="ignore", seed=11, dt=2.2e-5,
                              t_end=t_end).validate()
    simulation = Simulation(config)
    assert simulation.run().outcome == "completed"
    summary = simulation.thermal_summary()
    assert summary["samples"] >= summary["min_samples"]
    for name, value in summary.items():
        assert np.all(np.isfinite(value)), name
    series = simulation.series.arrays()
    if mobility == "none":
        assert np.all(series["D_kirkwood"] == series["D_kirkwood"][0])
        assert summary["D_kirkwood"] == series["D_kirkwood"][0, 0]
        assert summary["D_kirkwood_error"] == 0.0
    else:
        assert summary["D_kirkwood_error"] > 0.0


def test_a_window_of_too_few_samples_reports_no_time_average(capsys):
    """8 samples, 4 in the second half (< ``min_samples`` = 32): every average is NaN and the
    printed summary says "too few samples" (was: a "time average" of one or four samples)."""
    from filsed_mpi.__main__ import main
    assert main(["simulate", "--kT", "0.25", "--no-field", "--N", "6", "--B", "10",
                 "--mobility", "none", "--dt", "1e-3", "--t-end", "0.03",
                 "--output-interval", "0.004", "--contact", "ignore"]) == 0
    out = capsys.readouterr().out
    assert "too few samples (4 < 32)" in out
    simulation = Simulation(SimulationConfig(**{**THERMAL, "t_end": 0.03,
                                                "output_interval": 0.004}))
    simulation.run()
    summary = simulation.thermal_summary()
    assert summary["samples"] == 4 and summary["min_samples"] == 32
    for name in ("tangent_correlation", "R_ee2", "D_kirkwood", "tangent_correlation_k",
                 "D_short"):
        assert np.all(np.isnan(summary[name])) and np.all(np.isnan(summary[f"{name}_error"]))


def test_noisy_runs_default_to_repulsion_not_to_ending_at_a_thermal_bend():
    """With kT > 0 and contact unset a one-filament scene repels (non-neighbouring beads,
    stiffness >= 20 kT / a^2); pair scenes and deterministic runs keep ``stop``. A floppy
    chain (N = 8, K = 0.7) that ``stop`` ends at its first fold (t = 0.0008) runs to the end."""
    from filsed_mpi.simulation.config import THERMAL_STERIC
    noisy = dict(scene="single", N=8, B=10.0, kT=1.0, no_field=True, mobility="none",
                 dt=4e-5, t_end=0.01)
    assert SimulationConfig(**noisy).contact == "repel"
    assert SimulationConfig(scene="single").contact == "stop"
    assert SimulationConfig(scene="III", kT=0.1, d=0.5, mobility="rpy").contact == "stop"
    stopped = Simulation(SimulationConfig(**noisy, contact="stop").validate()).run()
    assert stopped.outcome == "collide" and stopped.t_final < 0.005
    simulation = Simulation(SimulationConfig(**noisy).validate())
    assert simulation.run().outcome == "completed"
    system = simulation.system
    assert system.steric_stiffness >= THERMAL_STERIC * system.thermal_energy / system.a**2


def test_without_dt_the_noise_chooses_the_step_and_dt_overrides(capsys):
    """Noise and no ``--dt``: ``dt = THERMAL_ACCURACY / THERMAL_BIAS_PER_DT tau_b`` (0.0067
    ``tau_b``, the validated 1 % point of docs/thermal.md), ``tau_b`` in ``tau_c`` the
    system's ``gamma0 b^2 / kT``; capped at 1e-3 tau_c; printed, and recorded in the thermal
    summary's ``dt`` (JSON, run file; the config keeps ``dt = None``, what was asked, so a
    noisy run's noise-free twin is still found); ``--dt`` overrides. (Was: refused.)"""
    import json

    from filsed_mpi.__main__ import main
    from filsed_mpi.simulation.config import bond_diffusion_time
    config = SimulationConfig(scene="single", N=20, B=10.0, kT=0.5, no_field=True,
                              mobility="rpy").validate()
    system, _, _ = config.build()
    tau_b = system.gamma0 * system.b**2 / system.thermal_energy / system.tau_c
    assert bond_diffusion_time(20, 0.5) == pytest.approx(tau_b, rel=1e-12)
    assert config.dt is None and not config.adaptive
    assert config.time_step == pytest.approx(0.01 / 1.5 * tau_b, rel=1e-12)
    assert SimulationConfig(scene="single", N=20, kT=1e-4).time_step == 1e-3  # the cap
    assert SimulationConfig(**{**THERMAL, "dt": 2e-4}).time_step == 2e-4
    assert main(["simulate", "--kT", "0.25", "--no-field", "--N", "6", "--B", "10",
                 "--mobility", "none", "--t-end", "0.01", "--contact", "ignore"]) == 0
    out = capsys.readouterr().out
    assert "chosen by the noise: 0.0067 tau_b" in out
    assert main(["simulate", "--kT", "0.25", "--no-field", "--N", "6", "--B", "10",
                 "--mobility", "none", "--t-end", "0.01", "--contact", "ignore",
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["parameters"]["dt"] is None
    assert summary["thermal"]["dt"] == pytest.approx(0.01 / 1.5 * bond_diffusion_time(6, 0.25))
    assert summary["thermal_units"]["dt"] == "tau_c"


def test_the_work_of_one_step_on_its_bridge_is_bounded(monkeypatch):
    """Issue 22, item 7: a step far too large for its noise (here 2.7 tau_b: a bead moves
    2.3 b rms per step) took up to 167 tries of its saddle point per step on the Brownian
    bridge (1003 for 6 steps; the tree allows 511 per step). Now a step fails after
    ``max_tries_per_step`` tries, saying how many tau_b it is and which step would pass."""
    from filsed_mpi.simulation.integrators.brownian import BrownianIntegrator

    per_step, step, try_step = [], BrownianIntegrator.step, BrownianIntegrator._try_step

    def counted_step(self, dt):
        per_step.append(0)
        return step(self, dt)

    def counted_try(self, *args):
        per_step[-1] += 1
        return try_step(self, *args)

    monkeypatch.setattr(BrownianIntegrator, "step", counted_step)
    monkeypatch.setattr(BrownianIntegrator, "_try_step", counted_try)
    config = SimulationConfig(scene="single", N=10, B=100.0, kT=0.3, dt=0.02, t_end=0.1,
                              mobility="rpy")
    report = Simulation(config).run()
    assert report.outcome == "failed" and report.steps == 0
    assert max(per_step) == BrownianIntegrator.max_tries_per_step == 128
    assert "tau_b" in report.reason and "pass unsplit below" in report.reason
    assert "\n" not in report.reason


def test_simulate_says_when_a_given_step_is_too_large_for_the_noise(capsys):
    """Issue 22, item 7: a ``--dt`` above ~0.01 tau_b is named after the run, in tau_b, with
    the count of steps split on the bridge; a step below it is not."""
    from filsed_mpi.__main__ import main

    common = ["simulate", "--scene", "single", "--N", "10", "--B", "100", "--mobility", "rpy"]
    assert main(common + ["--kT", "0.1", "--dt", "0.01", "--t-end", "0.05"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "tau_b (tau_b" in line]
    assert len(lines) == 1 and lines[0].startswith("dt = 0.01 tau_c is 0.44 tau_b")
    assert "split on their Brownian bridge (" in lines[0]
    assert main(common + ["--kT", "0.01", "--dt", "1e-4", "--t-end", "1e-3"]) == 0
    assert "tau_b (tau_b" not in capsys.readouterr().out
