"""Inexact Krylov: the late GMRES products relaxed for the residual reached (model/krylov.py).

A relaxed solve must keep its tolerance as a TRUE residual (computed afterwards at full
accuracy), report a residual no smaller than that, agree with the unrelaxed solve within the
tolerance, and leave the direct sum (exact, never relaxed) bit for bit as it was.
"""
import numpy as np
import pytest

from filsed_mpi.model import ewald
from filsed_mpi.model.hydrodynamics import FreeSpace, PeriodicBox
from filsed_mpi.model.krylov import (RELAXED_ACCURACY, Filaments, RelaxedProducts,
                                     SaddlePointOperator, gmres, krylov_constrained_velocity)
from filsed_mpi.model.mobility import RPY
from filsed_mpi.model.velocity import _force_on_manifold

needs_finufft = pytest.mark.skipif(
    not ewald.finufft_available(),
    reason="finufft not installed (pip install 'filsed_mpi[periodic]')")


def test_gmres_with_inexact_products_keeps_its_true_residual():
    """A synthetic operator whose relaxed applications err by exactly the accuracy asked for
    (a random perturbation of that relative norm): the true residual of the result is within
    the tolerance and at most the residual reported; asking for no relaxation is plain GMRES;
    a bound too large for the tolerance forces a restart from a true residual, which still
    converges."""
    rng = np.random.default_rng(3)
    A = np.eye(80) * 3 + rng.standard_normal((80, 80)) / np.sqrt(80)
    b = rng.standard_normal(80)
    tol = 1e-8
    asked = []

    def relaxed(x, rho, scale=1.0):
        eps = min(1e-3, 0.1 * tol / rho)
        asked.append(eps)
        exact = A @ x
        noise = rng.standard_normal(80)
        error = scale * eps * np.linalg.norm(exact) * noise / np.linalg.norm(noise)
        return exact + error, scale * eps * np.linalg.norm(exact)

    x, _, reported = gmres(lambda v: A @ v, b, lambda v: v, tol, relaxed=relaxed)
    true = np.linalg.norm(b - A @ x) / np.linalg.norm(b)
    assert true <= reported <= tol, (true, reported)
    assert max(asked) >= 1e-4  # the late products were relaxed by orders of magnitude
    exact, _, _ = gmres(lambda v: A @ v, b, lambda v: v, tol)
    assert np.linalg.norm(x - exact) <= 10 * tol * np.linalg.norm(exact)
    # a perturbation 100 x what the rule allows: the bound says so and the cycle restarts
    x, iterations, reported = gmres(lambda v: A @ v, b, lambda v: v, tol, restart=40,
                                    relaxed=lambda x, rho: relaxed(x, rho, 100.0))
    assert np.linalg.norm(b - A @ x) / np.linalg.norm(b) <= reported <= tol


def test_the_direct_sum_is_never_relaxed():
    """``RelaxedProducts.of`` is None for the direct sum and for ``auto`` below the FMM's
    crossover at the loosest accuracy (their products are exact: relaxing buys nothing), so
    those Krylov solves stay bit for bit; an FMM fluid and a periodic box are relaxable."""
    positions = np.random.default_rng(0).uniform(0, 5, (300, 3))
    for fluid in (FreeSpace(RPY, 1.0, 0.05, "direct", 1e-6),
                  FreeSpace(RPY, 1.0, 0.05, "auto", 1e-6)):
        assert fluid.at_accuracy(RELAXED_ACCURACY).product_accuracy(300) == 0.0
        assert RelaxedProducts.of(fluid, positions, None, 1e-5) is None
    assert RelaxedProducts.of(FreeSpace(RPY, 1.0, 0.05, "fmm", 1e-6), positions, None,
                              1e-5) is not None
    box = PeriodicBox(1.0, 0.05, (6.0, 6.0, 6.0), 1e-6)
    relaxed = RelaxedProducts.of(box, positions, None, 1e-5)
    assert relaxed is not None
    # the rule: full accuracy until the residual is 10 x below what relaxing needs, then
    # decades above the box's own, never past RELAXED_ACCURACY
    assert relaxed.accuracy(1.0) == 1e-6
    assert relaxed.accuracy(1e-3) == pytest.approx(1e-3)
    assert relaxed.accuracy(1e-2) == pytest.approx(1e-4)
    assert relaxed.accuracy(1e-9) == RELAXED_ACCURACY


def _chains(n_fil, N, box, seed):
    """``n_fil`` straight chains of ``N`` beads (bond 1) at random places and directions."""
    rng = np.random.default_rng(seed)
    positions = []
    for _ in range(n_fil):
        direction = rng.standard_normal(3)
        direction /= np.linalg.norm(direction)
        start = rng.uniform(0, box, 3)
        positions.append(start + np.outer(np.arange(N), direction))
    return np.concatenate(positions)


@needs_finufft
@pytest.mark.parametrize("warm", [False, True])
def test_a_relaxed_periodic_solve_keeps_its_tolerance(warm):
    """24 chains of 8 beads in a periodic box (dense: 1.2 chains per chain volume), one BDF
    step's saddle point at ``tol = 1e-6``, cold and from a perturbed guess: the relaxed solve
    takes relaxed products, its true residual (full-accuracy products) is within the
    tolerance and at most what it reports, and its velocities agree with the unrelaxed
    solve's within the tolerance."""
    n_fil, N, edge, tol = 24, 8, 9.0, 1e-6
    positions = _chains(n_fil, N, edge, seed=2)
    box = PeriodicBox(1.0, 0.3, (edge, edge, edge), 1e-7)
    filaments = Filaments(n_fil, N, 2.0, False)
    external = np.zeros_like(positions)
    external[:, 2] = -1.0
    h = 0.05
    x0 = None
    if warm:
        u, lam, _ = krylov_constrained_velocity(positions, positions, h, external, filaments,
                                                box, 1e-10, relax=False)
        rng = np.random.default_rng(5)
        x0 = np.concatenate([u.reshape(-1), lam])
        x0 *= 1 + 1e-3 * rng.standard_normal(x0.shape)
    solutions = {}
    for relax in (False, True):
        u, lam, info = krylov_constrained_velocity(positions, positions, h, external,
                                                   filaments, box, tol, x0=x0, relax=relax)
        solutions[relax] = (u, lam, info)
    u, lam, info = solutions[True]
    assert info["relaxed_products"] >= 1
    operator = SaddlePointOperator(positions, h, 2.0, filaments, box.apply(positions))
    force = _force_on_manifold(positions, 2.0, external, n_fil, N)
    true = np.linalg.norm(operator.residual(np.concatenate([u.reshape(-1), lam]), force))
    true /= info["reference"]
    assert true <= info["residual"] <= tol, (true, info["residual"])
    u_full = solutions[False][0]
    assert np.linalg.norm(u - u_full) <= 10 * tol * np.linalg.norm(u_full)
