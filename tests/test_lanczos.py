"""The Lanczos square root of the mobility (model/lanczos.py) and the noise it gives.

Against the exact ``M^(1/2) z`` (eigendecomposition of the dense RPY matrix) to the stated
relative tolerance; its covariance against ``M`` (a statistical test with its error bar); and
a noisy chain whose noise comes from it against the exact discrete worm-like chain, the same
check the Cholesky path passes (tests/test_thermal.py).
"""
import numpy as np
import pytest

from filsed_mpi.model.hydrodynamics import FreeSpace, PeriodicBox
from filsed_mpi.model.lanczos import lanczos_sqrt_times
from filsed_mpi.simulation.config import SimulationConfig


def _cloud(filaments, N, radius, seed=0):
    config = SimulationConfig(scene="cloud", filaments=filaments, N=N, mobility="rpy",
                              radius=radius, seed=seed).validate()
    system, _, positions = config.build()
    return system.hydrodynamics, positions


def _exact_root_times(M, z):
    w, U = np.linalg.eigh(M)
    return U @ (np.sqrt(w) * (U.T @ z))


@pytest.mark.parametrize("tol", [1e-3, 1e-4])
def test_lanczos_root_is_the_exact_root_to_its_tolerance(tol):
    """A cloud of 12 filaments of 12 beads (432 unknowns, condition number ~60), free-space
    RPY: ``|y - M^(1/2) z| <= tol |M^(1/2) z|`` for three random ``z``, in fewer iterations
    than a tenth of the dimension; the dense Cholesky factor's ``L z`` is *not* it (another
    root, same covariance), so the test compares with the symmetric root."""
    hydrodynamics, r = _cloud(12, 12, 0.6)
    M = hydrodynamics.matrix(r)
    rng = np.random.default_rng(1)
    for _ in range(3):
        z = rng.standard_normal(r.size)
        exact = _exact_root_times(M, z)
        result = lanczos_sqrt_times(hydrodynamics, r, z, tol)
        assert result.converged and result.iterations < r.size / 10
        assert np.linalg.norm(result.vector.ravel() - exact) <= tol * np.linalg.norm(exact)
        assert result.error <= tol
    assert np.linalg.norm(np.linalg.cholesky(M) @ z - exact) > 0.1 * np.linalg.norm(exact)


def test_lanczos_takes_any_product_free_draining_and_a_periodic_box():
    """Free draining ``M = I / gamma0``: exact after one product (breakdown). A periodic box
    (spectral Ewald products, ``PeriodicBox.product``) against its dense Beenakker matrix."""
    free = FreeSpace.named("none", 5.0, 0.05)
    r = np.random.default_rng(2).uniform(0, 1, (20, 3))
    z = np.random.default_rng(3).standard_normal(60)
    result = lanczos_sqrt_times(free, r, z)
    assert result.iterations == 1
    np.testing.assert_allclose(result.vector.ravel(), z / np.sqrt(5.0), rtol=1e-14)
    zero = lanczos_sqrt_times(free, r, np.zeros(60))  # was a TypeError (a field short)
    assert zero.iterations == 0 and zero.converged and not zero.vector.any()
    box = PeriodicBox(5.0, 0.05, (1.0, 1.0, 1.0), tol=1e-8)
    grid = np.stack(np.meshgrid(*[np.arange(3) / 3.0] * 3, indexing="ij"), -1).reshape(-1, 3)
    r = grid + 0.02 * np.random.default_rng(4).standard_normal(grid.shape)
    z = np.random.default_rng(5).standard_normal(r.size)
    exact = _exact_root_times(box.matrix(r), z)
    result = lanczos_sqrt_times(box, r, z, 1e-4)
    assert result.converged
    assert np.linalg.norm(result.vector.ravel() - exact) <= 1e-4 * np.linalg.norm(exact)


def test_bad_arguments_are_refused():
    free = FreeSpace.named("none", 5.0, 0.05)
    r = np.zeros((2, 3))
    for options, text in ((dict(tol=0.0), "tol"), (dict(tol=1.0), "tol"),
                          (dict(max_iterations=0), "max_iterations")):
        with pytest.raises(ValueError, match=text):
            lanczos_sqrt_times(free, r, np.ones(6), **options)
    with pytest.raises(ValueError, match="3n = 6"):
        lanczos_sqrt_times(free, r, np.ones(5))


class DenseProducts:
    """Any object with ``product(positions, forces)`` will do: here the products of a fixed
    dense matrix (the free-space RPY one), so many draws are cheap."""

    def __init__(self, M):
        self.M = M

    def product(self, positions, forces):
        return (self.M @ np.ravel(forces)).reshape(np.shape(positions))


def test_the_lanczos_noise_has_the_mobility_as_covariance():
    """``E[(M^(1/2) z)(M^(1/2) z)^T] = M``: 5 000 draws for a bent 6-bead chain (18 x 18,
    free-space RPY), every entry within 4.5 standard errors ``sqrt((M_ii M_jj + M_ij^2) / n)``
    (Gaussian fourth moments; 171 entries: a false alarm has probability ~1e-3). The error
    bar is 2 % of the diagonal; the Lanczos error (1e-4) is far below it."""
    r = np.zeros((6, 3))
    r[:, 0] = 0.2 * np.arange(6)
    r[3:, 1] = 0.1  # a bent chain, not a symmetric one
    M = FreeSpace.named("rpy", 5.0, 0.1).matrix(r)
    products = DenseProducts(M)
    n = 5_000
    Z = np.random.default_rng(6).standard_normal((n, r.size))
    Y = np.array([lanczos_sqrt_times(products, r, z, 1e-4).vector.ravel() for z in Z])
    C = Y.T @ Y / n
    d = np.diag(M)
    sigma = np.sqrt((np.outer(d, d) + M**2) / n)
    assert np.all(np.abs(C - M) < 4.5 * sigma), np.max(np.abs(C - M) / sigma)
    # the test tells a wrong root apart: 15 % too much variance is 7 bars out
    assert np.max(np.abs(1.15 * C - M) / sigma) > 4.5


@pytest.mark.slow
def test_a_noisy_chain_with_the_lanczos_root_samples_the_worm_like_chain():
    """``N = 5``, ``K = 2``, RPY, the Brownian integrator with ``square_root = "lanczos"``
    (``--solver krylov``): the bond correlation and ``<R^2>`` within three standard errors of
    the exact discrete worm-like chain (``coth K - 1/K``), as the Cholesky path
    (tests/test_thermal.py, docs/thermal.md); 2e4 steps, error bars 4-5 % (a Lanczos root
    costs ~7 products at N = 5: the small-chain regime where ``auto`` takes Cholesky)."""
    from filsed_mpi.simulation.integrators import BrownianIntegrator
    from filsed_mpi.simulation.randomness import generator
    from filsed_mpi.tools.thermal import bond_correlation, end_to_end_squared, equilibrium_config
    from filsed_mpi.simulation.observables import blocked_mean
    N, K, steps = 5, 2.0, 20_000
    config = equilibrium_config(N, K, "rpy", 1e-3, 1.0).validate()
    system, _, start = config.build()
    dt = 0.0066 * system.gamma0 * system.b**2 / system.thermal_energy
    integrator = BrownianIntegrator(system, start, rng=generator(config, "thermal"),
                                    square_root="lanczos")
    values = []
    for i in range(steps):
        integrator.step(dt)
        if i >= steps // 10:
            t = np.diff(integrator.positions, axis=0) / system.b
            values.append([np.mean(np.sum(t[:-1] * t[1:], axis=1)),
                           np.sum(np.sum(t, axis=0) ** 2) / len(t) ** 2])
    mean, error = blocked_mean(np.array(values))
    exact = np.array([bond_correlation(K), end_to_end_squared(K, N)])
    print("lanczos chain", mean / exact - 1, error / exact, integrator.mean_lanczos_iterations)
    assert np.all(error < 0.06 * exact), error / exact
    assert np.all(np.abs(mean - exact) < 3 * error), (mean, error, exact)
    assert 1 < integrator.mean_lanczos_iterations < 10


def test_noise_takes_solver_krylov_and_reports_its_lanczos_iterations(tmp_path, capsys):
    """``--kT`` with ``--solver krylov`` (refused before): the Brownian integrator's noise
    comes from the Lanczos root, ``lanczos_iterations`` (mean per root) and its maximum are in
    the JSON summary and the run file; ``dense`` keeps the Cholesky factor (0 iterations),
    ``auto`` chooses by the bead count (``LANCZOS_CROSSOVER``)."""
    import json

    import h5py
    from filsed_mpi.__main__ import main
    from filsed_mpi.simulation.integrators import build_integrator
    from filsed_mpi.simulation.integrators.brownian import LANCZOS_CROSSOVER, choose_square_root
    out = tmp_path / "run.h5"
    assert main(["simulate", "--kT", "0.25", "--no-field", "--N", "6", "--B", "10",
                 "--mobility", "rpy", "--solver", "krylov", "--dt", "1e-3", "--t-end", "0.1",
                 "--contact", "ignore", "--json", "--out", str(out)]) == 0
    thermal = json.loads(capsys.readouterr().out)["thermal"]
    assert 1 < thermal["lanczos_iterations"] <= thermal["lanczos_iterations_max"] < 18
    with h5py.File(out, "r") as h5:
        assert h5["thermal/lanczos_iterations"][()] == thermal["lanczos_iterations"]
    config = SimulationConfig(scene="single", N=6, kT=0.25, mobility="rpy", dt=1e-3,
                              t_end=0.1, solver="dense").validate()
    system, _, start = config.build()
    assert build_integrator(config, system, start).square_root == "cholesky"
    assert choose_square_root("auto", LANCZOS_CROSSOVER - 1) == "cholesky"
    assert choose_square_root("auto", LANCZOS_CROSSOVER) == "lanczos"
