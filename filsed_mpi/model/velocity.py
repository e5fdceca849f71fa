"""The overdamped constrained velocity (docs/model.md §4.2): one saddle-point solve.

``u = M(r) (F_e - K r + G(r)^T lambda)`` with ``G(r) u = 0``, where ``-K r`` is the bending force
on the constraint manifold (``model.bending``) and ``lambda`` the tensions. With the multistep base
point ``psi`` and the effective step ``h`` of an implicit scheme, the new velocity ``u`` and the
tensions solve

    [ I + h M* K    -M* G*^T ] [ u      ]   [ M* (F_e - K psi) ]
    [ G*             0       ] [ lambda ] = [ 0                ]

(``constrained_velocity``; ``simulation.integrators.implicit`` chooses ``psi``, ``h`` and the
extrapolated ``r*``). With ``h = 0`` it is the exact instantaneous velocity of a state, which
``instantaneous_velocity`` solves through its much smaller Schur complement. The Oseen ``M`` is not
positive definite (docs/model.md §2): nothing here assumes it is; the systems are solved by LU with
partial pivoting. Arrays in, arrays out: these kernels know nothing of the package outside
``model/``.
"""
import numpy as np
from numba import njit

from .constraints import (constraint_count, constraint_jacobian, constraint_jacobian_times,
                          times_constraint_transpose)


@njit(cache=True, inline="always")
def _apply_stiffness(x, work, scale, out, offset):
    """``out[offset + 3k] += scale * (D^T D x)_k``: the bending stencil on one coordinate."""
    N = x.shape[0]
    for i in range(N - 2):
        work[i] = x[i] - 2.0 * x[i + 1] + x[i + 2]
    for i in range(N - 2):
        w = scale * work[i]
        out[offset + 3 * i] += w
        out[offset + 3 * (i + 1)] -= 2.0 * w
        out[offset + 3 * (i + 2)] += w


@njit(cache=True)
def _force_on_manifold(positions, bending_scale, external, n_fil, N):
    """``external - K positions`` flattened to ``(3n,)``: the forces of the module docstring."""
    force = external.copy().reshape(3 * n_fil * N)
    coordinate = np.empty(N)
    second_difference = np.empty(N - 2)
    for f in range(n_fil):
        for c in range(3):
            for k in range(N):
                coordinate[k] = positions[f * N + k, c]
            _apply_stiffness(coordinate, second_difference, -bending_scale, force, 3 * f * N + c)
    return force


@njit(cache=True)
def saddle_matrix(r_star, h, bending_scale, n_fil, N, M, pin_separation, contact_matrix=None):
    """The saddle-point matrix ``[I + h M* (K + C), -M* G*^T; G*, 0]`` of the module docstring,
    ``(3n + n_c)^2``, at ``r_star`` (``M`` the dense mobility there; ``contact_matrix`` as in
    ``constrained_velocity``)."""
    n3 = 3 * n_fil * N
    nc = constraint_count(n_fil, N, pin_separation)
    W = times_constraint_transpose(M, r_star, n_fil, N, pin_separation)
    G = constraint_jacobian(r_star, n_fil, N, pin_separation)

    size = n3 + nc
    S = np.zeros((size, size))
    for row in range(n3):
        S[row, row] = 1.0
    if h != 0.0:
        # + h M K, with K = (kappa/b^3) D^T D applied to each row of M through the stencil
        column = np.empty(N)
        second_difference = np.empty(N - 2)
        for row in range(n3):
            for f in range(n_fil):
                for c in range(3):
                    for k in range(N):
                        column[k] = M[row, 3 * (f * N + k) + c]
                    _apply_stiffness(column, second_difference, h * bending_scale,
                                     S[row], 3 * f * N + c)
        if contact_matrix is not None:
            S[:n3, :n3] += h * (M @ contact_matrix)
    S[:n3, n3:] = -W
    S[n3:, :n3] = G
    return S


@njit(cache=True)
def saddle_rhs(psi, bending_scale, external, n_fil, N, M, size):
    """The right-hand side ``(M* (F_e - K psi), 0)`` of the module docstring, length ``size``
    (``3n + n_c``)."""
    n3 = 3 * n_fil * N
    force = _force_on_manifold(psi, bending_scale, external, n_fil, N)
    rhs = np.zeros(size)
    rhs[:n3] = M @ force
    return rhs


@njit(cache=True)
def constrained_velocity(r_star, psi, h, bending_scale, external, n_fil, N, M, pin_separation,
                         contact_matrix=None):
    """Solve the saddle-point system of the module docstring.

    ``bending_scale`` is ``kappa / b^3``; ``M`` the dense mobility ``(3n, 3n)`` at ``r_star``
    (``Hydrodynamics.matrix``). ``contact_matrix`` (optional, ``(3n, 3n)``) is a
    stiffness taken implicitly beside ``K`` (the steric repulsion's ``C`` of
    ``model.contacts.contact_stiffness_times``): ``I + h M* (K + C)``; the caller puts its
    linearisation ``-C (psi - r*)`` into ``external``. Returns ``(u, tensions)``: ``u`` of shape ``(n, 3)``
    (simulation units) and the constraint multipliers (bond tensions in force units, then the
    pinning force if any).
    """
    n = n_fil * N
    n3 = 3 * n
    S = saddle_matrix(r_star, h, bending_scale, n_fil, N, M, pin_separation, contact_matrix)
    rhs = saddle_rhs(psi, bending_scale, external, n_fil, N, M, S.shape[0])
    solution = np.linalg.solve(S, rhs)
    return solution[:n3].reshape((n, 3)), solution[n3:]


@njit(cache=True)
def instantaneous_velocity(positions, bending_scale, external, n_fil, N, M, pin_separation):
    """The ``h = 0`` case of ``constrained_velocity`` by its Schur complement (cheaper).

    ``u = M f + W lambda`` with ``W = M G^T`` and ``(G W) lambda = -G M f``: one solve of the
    size of the constraint count instead of ``3n + n_c``; ``M`` the mobility at ``positions``.
    Returns ``(u, tensions)``.
    """
    n = n_fil * N
    n3 = 3 * n
    W = times_constraint_transpose(M, positions, n_fil, N, pin_separation)
    force = _force_on_manifold(positions, bending_scale, external, n_fil, N)
    drift = M @ force
    GW = constraint_jacobian_times(positions, W, n_fil, N, pin_separation)
    G_drift = constraint_jacobian_times(positions, drift.reshape((n3, 1)), n_fil, N,
                                        pin_separation)[:, 0]
    tensions = np.linalg.solve(GW, -G_drift)
    u = drift + W @ tensions
    return u.reshape((n, 3)), tensions
