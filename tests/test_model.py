"""Kernels against plain-numpy references, finite differences and the values of docs/model.md."""
import numpy as np
import pytest

from filsed_mpi.model.velocity import constrained_velocity
from filsed_mpi.model.bending import (bending_energy, bending_energy_reference, bending_force,
                                      bending_stiffness)
from filsed_mpi.model.constraints import (bond_lengths, constraint_jacobian,
                                          constraint_jacobian_times, constraint_values,
                                          project_bond_lengths, times_constraint_transpose)
from filsed_mpi.model.contacts import closest_nonbonded_pair
from filsed_mpi.model.mobility import (FREE_DRAINING, OSEEN, RPY, mobility,
                                       mobility_matrix_reference)
from filsed_mpi.simulation.scenes import SCENES


def random_chain(rng, n_fil=1, N=12, b=0.1, bend=0.4):
    """Chains with exact bond lengths ``b`` and random bond directions near +x."""
    chains = []
    for f in range(n_fil):
        directions = np.array([1.0, 0.0, 0.0]) + bend * rng.standard_normal((N - 1, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        start = rng.standard_normal(3) + np.array([0.0, 2.0 * f, 0.0])
        chains.append(np.vstack([start, start + b * np.cumsum(directions, axis=0)]))
    return np.concatenate(chains)


def numerical_gradient(function, x, step=1e-6):
    gradient = np.zeros_like(x)
    for index in np.ndindex(x.shape):
        plus, minus = x.copy(), x.copy()
        plus[index] += step
        minus[index] -= step
        gradient[index] = (function(plus) - function(minus)) / (2 * step)
    return gradient


@pytest.mark.parametrize("n_fil", [1, 2])
def test_bending_force_is_minus_gradient_of_energy(n_fil):
    rng = np.random.default_rng(1)
    N, kappa, b = 9, 0.7, 0.1
    r = random_chain(rng, n_fil, N, b)
    r += 0.01 * rng.standard_normal(r.shape)  # also off the constraint manifold
    force = bending_force(r, n_fil, N, kappa, b, np.zeros_like(r))
    gradient = numerical_gradient(lambda x: bending_energy(x, n_fil, N, kappa, b), r)
    # central differences: error ~ step^2 * third derivative, far below 1e-6 here
    np.testing.assert_allclose(force, -gradient, rtol=0, atol=1e-6 * np.abs(force).max())
    assert bending_energy(r, n_fil, N, kappa, b) == pytest.approx(
        bending_energy_reference(r, n_fil, N, kappa, b), rel=1e-13)


def test_bending_force_vanishes_on_a_straight_chain():
    r = SCENES["single"].initial_positions(30, 1.0)
    force = bending_force(r, 1, 30, 2.0, 1 / 29, np.zeros_like(r))
    assert np.abs(force).max() < 1e-12
    assert bending_energy(r, 1, 30, 2.0, 1 / 29) == 0.0


def test_quadratic_energy_equals_cosine_energy_on_the_manifold():
    rng = np.random.default_rng(2)
    N, kappa, b = 11, 1.3, 0.2
    r = random_chain(rng, 1, N, b, bend=0.8)
    K = bending_stiffness(N, kappa, b)
    quadratic = 0.5 * sum(r[:, c] @ K @ r[:, c] for c in range(3))
    assert quadratic == pytest.approx(bending_energy(r, 1, N, kappa, b), rel=1e-12)


@pytest.mark.parametrize("kind", [FREE_DRAINING, OSEEN, RPY])
def test_cosine_and_quadratic_bending_give_the_same_constrained_motion(kind):
    """The tensions absorb the difference of the two forces (system/bending.py docstring)."""
    rng = np.random.default_rng(3)
    n_fil, N, kappa, b, gamma0 = 2, 10, 0.9, 0.1, 5.0
    a = b / 2
    r = random_chain(rng, n_fil, N, b, bend=0.5)
    external = np.zeros_like(r)
    external[:, 2] = -1.0
    M = mobility(r, gamma0, a, kind)
    u_quadratic, _ = constrained_velocity(r, r, 0.0, kappa / b**3, external, n_fil, N, M, False)
    # same solve with the exact cosine force passed as the "external" force and no K
    cosine_force = bending_force(r, n_fil, N, kappa, b, external.copy())
    u_cosine, _ = constrained_velocity(r, r, 0.0, 0.0, cosine_force, n_fil, N, M, False)
    scale = np.abs(u_cosine).max()
    np.testing.assert_allclose(u_quadratic, u_cosine, rtol=0, atol=1e-9 * scale)
    # and the forces themselves do differ (the test is not trivially true)
    K = bending_stiffness(N, kappa, b)
    quadratic_force = -np.concatenate([K @ r[f * N:(f + 1) * N] for f in range(n_fil)])
    assert np.abs(quadratic_force - (cosine_force - external)).max() > 1e-3 * np.abs(
        quadratic_force).max()


@pytest.mark.parametrize("kind", [FREE_DRAINING, OSEEN, RPY])
def test_mobility_matches_reference_and_is_symmetric(kind):
    rng = np.random.default_rng(4)
    r = random_chain(rng, 2, 7, 0.1)
    r[3] = r[9] + np.array([0.03, 0.0, 0.0])  # one overlapping pair (RPY's inner branch)
    a, gamma0 = 0.05, 5.0
    M = mobility(r, gamma0, a, kind)
    np.testing.assert_allclose(M, mobility_matrix_reference(r, gamma0, a, kind), rtol=1e-13,
                               atol=1e-15)
    np.testing.assert_array_equal(M, M.T)


def test_oseen_prefactor_is_the_papers():
    """docs/model.md §2: (1/(8 pi eta r)) equals (3/(4 gamma0)) (a/b)/(r/b)."""
    gamma0, b = 5.0, 1 / 29
    a = b / 2
    r = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3 * b]])  # along z: (I + ee)_zz = 2
    M = mobility(r, gamma0, a, OSEEN)
    paper = 3 / (4 * gamma0) * (a / b) / 3.0
    assert M[2, 5] == pytest.approx(2 * paper, rel=1e-14)
    assert M[0, 3] == pytest.approx(paper, rel=1e-14)


def test_oseen_is_indefinite_and_rpy_is_positive_definite():
    """docs/model.md §2: straight 30-bead chain, smallest Oseen eigenvalue about -0.04/gamma0."""
    gamma0, N = 5.0, 30
    a = 0.5 / (N - 1)
    r = SCENES["single"].initial_positions(N, 1.0)
    oseen = np.linalg.eigvalsh(mobility(r, gamma0, a, OSEEN))
    assert oseen.min() * gamma0 == pytest.approx(-0.04, abs=0.01)
    # RPY stays positive definite even with beads of two chains overlapping
    pair = SCENES["II"].initial_positions(N, 1.0, 0.5 * a)
    for positions in (r, pair):
        rpy = mobility(positions, gamma0, a, RPY)
        assert np.linalg.eigvalsh(rpy).min() > 0


def test_constraint_kernels_match_dense_algebra_and_finite_differences():
    rng = np.random.default_rng(5)
    n_fil, N, b = 2, 8, 0.1
    r = random_chain(rng, n_fil, N, b) + 0.002 * rng.standard_normal((n_fil * N, 3))
    target = np.array([0.1, 2.0, 0.0])
    for pin in (False, True):
        G = constraint_jacobian(r, n_fil, N, pin)
        rows = []
        for k in range(G.shape[0]):
            def g_k(x, k=k):
                return constraint_values(x, n_fil, N, b, pin, target)[k]
            rows.append(numerical_gradient(g_k, r).ravel())
        np.testing.assert_allclose(G, np.array(rows), atol=1e-7)
        A = rng.standard_normal((5, 3 * n_fil * N))
        np.testing.assert_allclose(times_constraint_transpose(A, r, n_fil, N, pin), A @ G.T,
                                   atol=1e-12)
        X = rng.standard_normal((3 * n_fil * N, 4))
        np.testing.assert_allclose(constraint_jacobian_times(r, X, n_fil, N, pin), G @ X,
                                   atol=1e-12)


def test_projection_restores_bond_lengths_and_keeps_the_centre_of_mass():
    rng = np.random.default_rng(6)
    n_fil, N, b = 2, 30, 1 / 29
    exact = random_chain(rng, n_fil, N, b, bend=0.3)
    perturbed = exact + 1e-3 * rng.standard_normal(exact.shape)
    projected = perturbed.copy()
    # Newton converges quadratically (2.7e-11 after 3 iterations, 1.5e-14 after 4, here);
    # 1e-13 is just above the round-off floor of lengths computed from O(1) coordinates.
    iterations = project_bond_lengths(projected, n_fil, N, b, 1e-13, 50)
    assert 0 < iterations <= 5
    assert np.abs(bond_lengths(projected, n_fil, N) - b).max() <= 1e-13 * b
    for f in range(n_fil):
        block = slice(f * N, (f + 1) * N)
        np.testing.assert_allclose(projected[block].mean(0), perturbed[block].mean(0),
                                   atol=1e-15)
    # closest point: the correction is smaller than the perturbation that caused it
    assert np.linalg.norm(projected - perturbed) < np.linalg.norm(exact - perturbed)


def test_contact_pairs_skip_only_bonded_neighbours():
    N = 5
    r = SCENES["III"].initial_positions(N, 1.0, 0.3)
    distance, i, j = closest_nonbonded_pair(r, 2, N)
    assert (i, j) == (N - 1, N)  # the facing end beads, adjacent in index but not bonded
    assert distance == pytest.approx(0.3)
    single = SCENES["single"].initial_positions(N, 1.0)
    distance, i, j = closest_nonbonded_pair(single, 1, N)
    assert distance == pytest.approx(2 * 0.25) and j - i == 2


@pytest.mark.parametrize("pin", [False, True])
def test_instantaneous_velocity_equals_the_full_saddle_point_solve_at_h0(pin):
    from filsed_mpi.model.velocity import instantaneous_velocity
    rng = np.random.default_rng(7)
    n_fil, N, b, gamma0, scale = 2, 9, 0.1, 5.0, 40.0
    r = random_chain(rng, n_fil, N, b, bend=0.4)
    external = np.zeros_like(r)
    external[:, 2] = -1.0
    M = mobility(r, gamma0, b / 2, OSEEN)
    full = constrained_velocity(r, r, 0.0, scale, external, n_fil, N, M, pin)
    schur = instantaneous_velocity(r, scale, external, n_fil, N, M, pin)
    np.testing.assert_allclose(schur[0], full[0], rtol=0, atol=1e-11 * np.abs(full[0]).max())
    np.testing.assert_allclose(schur[1], full[1], rtol=0, atol=1e-10 * np.abs(full[1]).max())
    # the motion is tangent to the constraints
    G = constraint_jacobian(r, n_fil, N, pin)
    assert np.abs(G @ schur[0].ravel()).max() < 1e-12 * np.abs(schur[0]).max()


def test_steric_force_is_minus_gradient_and_vanishes_beyond_contact():
    from filsed_mpi.model.contacts import steric_energy, steric_force
    N, a, k = 6, 0.05, 300.0
    r = SCENES["II"].initial_positions(N, 0.5, 0.09)  # b = 0.1 = 2a: filaments 0.9 (2a) apart
    r[N:, 0] += 0.013
    force = steric_force(r, 2, N, a, k, np.zeros_like(r))
    gradient = numerical_gradient(lambda x: steric_energy(x, 2, N, a, k), r, step=1e-7)
    assert np.abs(force).max() > 1.0
    np.testing.assert_allclose(force, -gradient, atol=1e-6 * np.abs(force).max())
    apart = SCENES["II"].initial_positions(N, 0.5, 0.1 + 1e-9)
    assert np.abs(steric_force(apart, 2, N, a, k, np.zeros_like(apart))).max() == 0.0
    # bonded neighbours sit at exactly 2a and feel nothing
    chain = SCENES["single"].initial_positions(N, 0.5)
    assert np.abs(steric_force(chain, 1, N, a, k, np.zeros_like(chain))).max() == 0.0


@pytest.mark.parametrize("kind", [FREE_DRAINING, OSEEN, RPY])
def test_matrix_free_mobility_product_equals_the_matrix(kind):
    from filsed_mpi.model.mobility import mobility_times
    rng = np.random.default_rng(8)
    r = random_chain(rng, 2, 9, 0.1)
    r[2] = r[12] + np.array([0.02, 0.0, 0.0])
    F = rng.standard_normal(r.shape)
    M = mobility(r, 5.0, 0.05, kind)
    product = np.empty_like(F)
    mobility_times(r, F, 5.0, 0.05, kind, product)
    np.testing.assert_allclose(product, (M @ F.ravel()).reshape(-1, 3), rtol=1e-12, atol=1e-14)
