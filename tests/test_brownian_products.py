"""The Brownian step from mobility products only (``model.brownian_products``, docs/thermal.md
"Noise in a box"): against the dense fused step where both exist, the probe estimate of the
normal drift unbiased, a trimer's diffusion in a periodic box against the periodic mobility
(Hasimoto's shift), and noisy suspensions through ``simulate``.
"""
import json

import numpy as np

from filsed_mpi.model.brownian import BrownianStep, brownian_displacement, projected_matrix_times
from filsed_mpi.model.brownian_products import products_brownian_displacement
from filsed_mpi.model.hydrodynamics import FreeSpace, PeriodicBox
from filsed_mpi.model.mobility import RPY
from filsed_mpi.simulation.config import SimulationConfig


def _chains(n_fil, N, b, rng, spread):
    """``n_fil`` random chains of ``N`` beads (bond ``b``), loosely along x, starts within
    ``spread`` of the origin."""
    out = []
    for _ in range(n_fil):
        r = np.zeros((N, 3))
        r[0] = rng.uniform(-spread, spread, 3)
        for i in range(1, N):
            t = rng.normal(size=3)
            t[0] += 2.0
            r[i] = r[i - 1] + b * t / np.linalg.norm(t)
        out.append(r)
    return np.concatenate(out)


def _both_steps(n_fil, N, drift, seed, spread=3.0):
    """One step's displacement by the dense fused kernel and by products, same ``xi``, ``W``
    and the same square root ``L xi`` (free-space RPY, metric force, manifold Hessian)."""
    rng = np.random.default_rng(seed)
    r = _chains(n_fil, N, 1.0, rng, spread)
    h = FreeSpace(RPY, 1.0, 0.3)
    n3 = r.size
    xi, W = rng.normal(size=n3), rng.normal(size=n3)
    root = np.linalg.cholesky(h.matrix(r)) @ xi
    external = 0.1 * rng.normal(size=r.shape)
    step = BrownianStep(1e-3, 0.5, 0.5, 2.0, 1e-4, True, drift, True)
    dense = brownian_displacement(r, external, xi, W, n_fil, N, step, h.record, root)
    products, info = products_brownian_displacement(r, external, root, W, n_fil, N, step, h,
                                                    1e-10)
    return dense, products, info


def test_one_filament_products_step_is_the_dense_step():
    """One filament: its own block is the whole mobility, so the normal drift is exact and the
    RFD as a derivative equals the dense difference of two solves to ``O(delta^2)``."""
    dense, products, info = _both_steps(1, 8, True, 1)
    assert np.abs(products - dense).max() < 1e-8 * np.abs(dense).max()
    assert info["products"] >= 5  # the saddle point's rhs, the drift's rhs and two residuals


def test_several_filaments_without_drift_products_step_is_the_dense_step():
    dense, products, info = _both_steps(3, 8, False, 2)
    assert np.abs(products - dense).max() < 1e-8 * np.abs(dense).max()
    assert info["iterations"] > 1  # the filaments' coupling is left to GMRES


def test_the_probe_normal_drift_is_unbiased():
    """Three close filaments (the coupling the per-filament blocks leave out is large): over
    400 RFD directions the products step's drift minus the dense one's (exact normal part)
    has mean zero, every component within 4.5 standard errors and the mean square of
    ``mean / error`` about 1 (chi^2 per degree of freedom, 72 of them; measured max 2.1,
    1.26). Dropping the probe term (the blocks alone) fails it: the coupling's share of the
    normal drift is then a bias with no noise around it."""
    rng = np.random.default_rng(3)
    n_fil, N = 3, 8
    r = _chains(n_fil, N, 1.0, rng, 1.5)
    h = FreeSpace(RPY, 1.0, 0.3)
    n3 = r.size
    zero = np.zeros(n3)
    external = np.zeros(r.shape)
    step = BrownianStep(1e-3, 0.5, 0.5, 2.0, 1e-4, False, True, True)
    differences = []
    for _ in range(400):
        W = rng.normal(size=n3)
        dense = brownian_displacement(r, external, zero, W, n_fil, N, step, h.record, zero)
        products, _ = products_brownian_displacement(r, external, zero, W, n_fil, N, step, h,
                                                     1e-10)
        differences.append((products - dense).ravel())
    differences = np.array(differences)
    z = differences.mean(axis=0) / (differences.std(axis=0, ddof=1) / np.sqrt(len(differences)))
    assert np.abs(z).max() < 4.5
    assert 0.6 < np.mean(z**2) < 1.5


class DenseBox:
    """The periodic box's mobility by its dense Beenakker sum (``PeriodicBox.matrix``), as
    products only (what the noisy step may use), the matrix kept for the last few positions:
    a second summation of the same periodic RPY mobility, cheap for a few beads where the
    spectral-Ewald product pays its grid (~20 ms a product for 3 beads)."""

    def __init__(self, box: PeriodicBox):
        self.box = box
        self._cache = {}

    def _matrix(self, positions):
        key = np.ascontiguousarray(positions, dtype=float).tobytes()
        if key not in self._cache:
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[key] = self.box.matrix(positions)
        return self._cache[key]

    def product(self, positions, forces):
        return (self._matrix(positions) @ np.ravel(forces)).reshape(-1, 3)

    def apply(self, positions):
        M = self._matrix(positions)
        return lambda forces: (M @ np.ravel(forces)).reshape(-1, 3)

    def self_blocks(self, positions, n_fil, N):
        return self.box.self_blocks(positions, n_fil, N)


def _box_trimer(edge):
    """A flexible trimer (no bending) alone in a cubic periodic box of edge ``edge`` L, no
    field, ``kT = 0.1``: config, system and a bent start."""
    config = SimulationConfig(scene="suspension", filaments=1, N=3, box=(edge,) * 3, kT=0.1,
                              no_field=True, B=1e7, contact="ignore", dt=1e-4, t_end=0.01,
                              error_estimate=False).validate()
    system, _, _ = config.build()
    b = system.b
    start = np.array([[0.0, 0.0, 0.0], [b, 0.0, 0.0], [b + b * np.cos(1.2), b * np.sin(1.2), 0]])
    return config, system, start - start.mean(axis=0)  # (centred: the frame never moves)


def _com_mobility(hydrodynamics, r):
    """``(1/(3 N^2)) sum_c 1_c . M~ 1_c``: the short-time centre-of-mass mobility of the chain."""
    M = hydrodynamics.matrix(r)
    N = len(r)
    total = 0.0
    for c in range(3):
        ones = np.zeros(3 * N)
        ones[c::3] = 1.0
        total += ones @ projected_matrix_times(M, r, ones, 1, N)
    return total / (3 * N**2)


def test_a_trimer_in_a_periodic_box_diffuses_with_the_periodic_mobility():
    """One trimer in a box of edge ``l = 3 L`` (``a/l = 1/12``), 600 independent steps of
    ``dt = 1e-3 tau_b`` from one configuration through the matrix-free step (Lanczos root,
    GMRES, drift by products; the box's mobility summed densely, ``DenseBox``):
    ``<|d r_com|^2> / (6 dt)`` against ``kT mu_com``, ``mu_com`` the periodic constrained
    centre-of-mass mobility (dense Beenakker matrix). The box slows the trimer by 37 % against
    free space; Hasimoto's leading term ``-2.837297 / (6 pi eta l)`` (the shift of every block
    of the periodic Oseen tensor, which passes unchanged to the com mobility of a rigid-bond
    chain) gives 0.967 of that shift (the rest is ``O((size/l)^3)``). Error bar: the samples'
    standard error, 3.3 % (the box against free space: 17 sigma). Measured: 1.009 +- 0.033 of
    ``kT mu_com``; free space would be 1.58, Hasimoto's estimate 0.980."""
    from filsed_mpi.simulation.integrators import BrownianIntegrator

    edge = 3.0
    config, system, r0 = _box_trimer(edge)
    box = system.hydrodynamics
    assert isinstance(box, PeriodicBox)
    integrator = BrownianIntegrator(system, r0, rng=np.random.default_rng(7),
                                    square_root="lanczos", hydrodynamics=DenseBox(box))
    tau_b = system.gamma0 * system.b**2 / system.thermal_energy
    dt = 1e-3 * tau_b
    squares = []
    for _ in range(600):
        integrator.positions = r0.copy()
        integrator.step(dt)
        squares.append(np.sum((integrator.positions.mean(axis=0) - r0.mean(axis=0)) ** 2))
    squares = np.array(squares) / (6 * dt)
    D, error = squares.mean(), squares.std(ddof=1) / np.sqrt(len(squares))
    kT = system.thermal_energy
    periodic = kT * _com_mobility(box, r0)
    free = kT * _com_mobility(FreeSpace(RPY, system.gamma0, system.a), r0)
    hasimoto = free - kT * 2.837297 * system.a / (system.gamma0 * edge)  # 1/(6 pi eta) = a/gamma0
    print(f"box trimer: D / (kT mu_com) = {D / periodic:.4f} +- {error / periodic:.4f}, "
          f"free / box {free / periodic:.4f}, Hasimoto / box {hasimoto / periodic:.4f}")
    assert error < 0.04 * periodic
    assert abs(D - periodic) < 3 * error, (D, error, periodic)
    assert abs(D - free) > 8 * error  # the box's slowing is seen
    assert abs(periodic - hasimoto) < 0.05 * (free - periodic)
    assert integrator.mean_lanczos_iterations > 1


def test_ewald_products_give_the_dense_box_step():
    """One noisy step of the box trimer with the spectral-Ewald products (what runs use) and
    with the dense Beenakker products, same random numbers: equal to the Lanczos tolerance."""
    from filsed_mpi.simulation.integrators import BrownianIntegrator

    _, system, r0 = _box_trimer(3.0)
    dt = 1e-2 * system.gamma0 * system.b**2 / system.thermal_energy
    ends = []
    for products in (system.hydrodynamics.summed("direct", 1e-6),
                     DenseBox(system.hydrodynamics)):
        integrator = BrownianIntegrator(system, r0.copy(), rng=np.random.default_rng(5),
                                        square_root="lanczos", hydrodynamics=products,
                                        lanczos_tol=1e-6)
        integrator.step(dt)
        ends.append(integrator.positions - r0)
    assert np.abs(ends[0] - ends[1]).max() < 1e-4 * np.abs(ends[1]).max()


def test_a_noisy_suspension_runs_matrix_free_through_simulate(capsys):
    """``simulate --scene suspension --kT``: completes, reports its Lanczos iterations and
    mobility products, and forms no dense mobility (``mobility_matrices`` 0)."""
    from filsed_mpi.__main__ import main

    assert main(["simulate", "--scene", "suspension", "--filaments", "3", "--N", "5",
                 "--box", "2", "2", "2", "--B", "100", "--kT", "0.01", "--dt", "1e-3",
                 "--t-end", "0.003", "--seed", "2", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["outcome"] == "completed" and summary["steps"] >= 3
    assert summary["thermal"]["lanczos_iterations"] > 1
    assert summary["mobility_products"] > 10 * summary["steps"]
    assert summary["gmres_iterations"] > 0
    assert summary["mobility_matrices"] == 0



def test_a_noisy_suspension_resumes_bitwise(tmp_path):
    """A noisy box run stopped after 3 steps, checkpointed and resumed equals the uninterrupted
    run bit for bit (main, shadow, series): the matrix-free step keeps no state beyond the
    generator's (GMRES starts cold, the Lanczos root and the Ewald products are deterministic)."""
    from filsed_mpi.simulation.solver import Simulation
    from test_thermal import resumed_through_a_checkpoint

    config = SimulationConfig(scene="suspension", filaments=3, N=5, box=(2.0, 2.0, 2.0),
                              B=100.0, kT=0.01, dt=1e-3, t_end=0.006, output_interval=0.002,
                              seed=4)
    whole = Simulation(config)
    assert whole.run().outcome == "completed"
    resumed = resumed_through_a_checkpoint(config, 3, tmp_path / "box.ckpt.h5")
    np.testing.assert_array_equal(resumed.integrator.positions, whole.integrator.positions)
    np.testing.assert_array_equal(resumed.shadow.integrator.positions,
                                  whole.shadow.integrator.positions)
    for name, values in whole.series.arrays().items():
        np.testing.assert_array_equal(resumed.series.arrays()[name], values)
