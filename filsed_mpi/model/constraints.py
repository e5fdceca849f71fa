"""Inextensibility and the optional pinned separation (docs/model.md §1, §5).

The holonomic constraints, in this order:

- one per bond: ``g_k = |r_{k+1} - r_k| - b`` for the ``N - 1`` bonds of every filament; its
  gradient is the unit bond vector (``+t_hat`` on the bead ahead, ``-t_hat`` on the one behind),
  so the multiplier of a bond is its tension, in force units;
- with ``pin_separation`` (two filaments only), three more: ``R_2 - R_1 - s_0 = 0`` for the
  centres of mass, which the paper uses to measure rotation at a fixed distance.

The constraint Jacobian ``G`` has one row per constraint and ``3n`` columns. Kernels use its
sparsity: a bond row touches six columns, so ``M G^T`` costs ``O(n^2)``, not ``O(n^3)``.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def constraint_count(n_fil, N, pin_separation):
    return n_fil * (N - 1) + (3 if pin_separation else 0)


@njit(cache=True)
def bond_lengths(positions, n_fil, N):
    """Lengths of all ``n_fil * (N - 1)`` bonds, filament by filament."""
    lengths = np.empty(n_fil * (N - 1))
    for f in range(n_fil):
        for j in range(N - 1):
            p = f * N + j
            dx = positions[p + 1, 0] - positions[p, 0]
            dy = positions[p + 1, 1] - positions[p, 1]
            dz = positions[p + 1, 2] - positions[p, 2]
            lengths[f * (N - 1) + j] = np.sqrt(dx * dx + dy * dy + dz * dz)
    return lengths


@njit(cache=True)
def max_bond_error(positions, n_fil, N, b):
    """Largest relative bond-length error ``max |l_k - b| / b``."""
    return np.max(np.abs(bond_lengths(positions, n_fil, N) - b)) / b


@njit(cache=True)
def largest_bond_change(before, after, n_fil, N):
    """``max_k |(r_{k+1} - r_k)(after) - (r_{k+1} - r_k)(before)|`` over all bonds (length)."""
    largest = 0.0
    for f in range(n_fil):
        for j in range(N - 1):
            p = f * N + j
            s = 0.0
            for c in range(3):
                d = (after[p + 1, c] - after[p, c]) - (before[p + 1, c] - before[p, c])
                s += d * d
            largest = max(largest, s)
    return np.sqrt(largest)


@njit(cache=True)
def centre_of_mass_separation(positions, N):
    """``R_2 - R_1`` of a two-filament system, shape ``(3,)``."""
    sep = np.zeros(3)
    for i in range(N):
        for c in range(3):
            sep[c] += (positions[N + i, c] - positions[i, c]) / N
    return sep


@njit(cache=True)
def constraint_values(positions, n_fil, N, b, pin_separation, separation_target):
    """``g(r)``: bond-length deviations then, if pinned, the separation deviation (length units)."""
    nb = n_fil * (N - 1)
    g = np.empty(constraint_count(n_fil, N, pin_separation))
    g[:nb] = bond_lengths(positions, n_fil, N) - b
    if pin_separation:
        g[nb:] = centre_of_mass_separation(positions, N) - separation_target
    return g


@njit(cache=True)
def unit_bond_vectors(positions, n_fil, N):
    """``t_hat`` of every bond, shape ``(n_fil * (N - 1), 3)``."""
    t = np.empty((n_fil * (N - 1), 3))
    for f in range(n_fil):
        for j in range(N - 1):
            p = f * N + j
            k = f * (N - 1) + j
            dx = positions[p + 1, 0] - positions[p, 0]
            dy = positions[p + 1, 1] - positions[p, 1]
            dz = positions[p + 1, 2] - positions[p, 2]
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            t[k, 0] = dx / length
            t[k, 1] = dy / length
            t[k, 2] = dz / length
    return t


@njit(cache=True)
def constraint_jacobian(positions, n_fil, N, pin_separation):
    """Dense ``G`` (``n_c x 3n``): the gradient of ``constraint_values`` at ``positions``."""
    n = n_fil * N
    nb = n_fil * (N - 1)
    G = np.zeros((constraint_count(n_fil, N, pin_separation), 3 * n))
    t = unit_bond_vectors(positions, n_fil, N)
    for f in range(n_fil):
        for j in range(N - 1):
            p = f * N + j
            k = f * (N - 1) + j
            for c in range(3):
                G[k, 3 * (p + 1) + c] = t[k, c]
                G[k, 3 * p + c] = -t[k, c]
    if pin_separation:
        for i in range(N):
            for c in range(3):
                G[nb + c, 3 * (N + i) + c] = 1.0 / N
                G[nb + c, 3 * i + c] = -1.0 / N
    return G


@njit(cache=True)
def times_constraint_transpose(A, positions, n_fil, N, pin_separation):
    """``A G^T`` for a dense ``A`` with ``3n`` columns (typically the mobility), using sparsity."""
    rows = A.shape[0]
    nb = n_fil * (N - 1)
    out = np.zeros((rows, constraint_count(n_fil, N, pin_separation)))
    t = unit_bond_vectors(positions, n_fil, N)
    for f in range(n_fil):
        for j in range(N - 1):
            p = f * N + j
            k = f * (N - 1) + j
            t0 = t[k, 0]
            t1 = t[k, 1]
            t2 = t[k, 2]
            cq = 3 * (p + 1)
            cp = 3 * p
            for row in range(rows):
                out[row, k] = (t0 * (A[row, cq] - A[row, cp])
                               + t1 * (A[row, cq + 1] - A[row, cp + 1])
                               + t2 * (A[row, cq + 2] - A[row, cp + 2]))
    if pin_separation:
        for row in range(rows):
            for c in range(3):
                s = 0.0
                for i in range(N):
                    s += A[row, 3 * (N + i) + c] - A[row, 3 * i + c]
                out[row, nb + c] = s / N
    return out


@njit(cache=True)
def constraint_jacobian_times(positions, X, n_fil, N, pin_separation):
    """``G(positions) X`` for ``X`` of shape ``(3n, m)``, using sparsity."""
    return jacobian_times_bonds(unit_bond_vectors(positions, n_fil, N), X, n_fil, N,
                                pin_separation)


@njit(cache=True)
def jacobian_times_bonds(t, X, n_fil, N, pin_separation):
    """``G X`` from the unit bond vectors ``t`` (``X`` ``(3n, m)``): the one sparse ``G``
    product (``constraint_jacobian_times``; the Krylov operator's ``G u``)."""
    m = X.shape[1]
    nb = n_fil * (N - 1)
    out = np.zeros((constraint_count(n_fil, N, pin_separation), m))
    for f in range(n_fil):
        for j in range(N - 1):
            p = f * N + j
            k = f * (N - 1) + j
            cq = 3 * (p + 1)
            cp = 3 * p
            for col in range(m):
                out[k, col] = (t[k, 0] * (X[cq, col] - X[cp, col])
                               + t[k, 1] * (X[cq + 1, col] - X[cp + 1, col])
                               + t[k, 2] * (X[cq + 2, col] - X[cp + 2, col]))
    if pin_separation:
        for col in range(m):
            for c in range(3):
                s = 0.0
                for i in range(N):
                    s += X[3 * (N + i) + c, col] - X[3 * i + c, col]
                out[nb + c, col] = s / N
    return out


@njit(cache=True)
def project_bond_lengths(positions, n_fil, N, b, rtol, max_iter):
    """Move ``positions`` (in place) onto exact bond lengths by the closest-point projection.

    Newton on ``r = r~ + G(r~)^T mu``: the Jacobian is tridiagonal per filament and is solved
    with the Thomas algorithm; the displacement sums to zero per filament, so the centre of
    mass does not move. Returns the iterations used, or ``-1`` if ``max |l - b| / b <= rtol``
    was not reached.
    """
    anchor = unit_bond_vectors(positions, n_fil, N)
    base = positions.copy()
    nb1 = N - 1
    mu = np.zeros(n_fil * nb1)
    lower = np.empty(nb1)
    diag = np.empty(nb1)
    upper = np.empty(nb1)
    rhs = np.empty(nb1)
    for iteration in range(max_iter + 1):
        t = unit_bond_vectors(positions, n_fil, N)
        g = bond_lengths(positions, n_fil, N) - b
        if np.max(np.abs(g)) <= rtol * b:
            return iteration
        if iteration == max_iter:
            break
        for f in range(n_fil):
            k0 = f * nb1
            for j in range(nb1):
                k = k0 + j
                diag[j] = 2.0 * (t[k, 0] * anchor[k, 0] + t[k, 1] * anchor[k, 1]
                                 + t[k, 2] * anchor[k, 2])
                lower[j] = 0.0
                upper[j] = 0.0
                if j > 0:
                    lower[j] = -(t[k, 0] * anchor[k - 1, 0] + t[k, 1] * anchor[k - 1, 1]
                                 + t[k, 2] * anchor[k - 1, 2])
                if j < nb1 - 1:
                    upper[j] = -(t[k, 0] * anchor[k + 1, 0] + t[k, 1] * anchor[k + 1, 1]
                                 + t[k, 2] * anchor[k + 1, 2])
                rhs[j] = -g[k]
            # Thomas algorithm, in place
            for j in range(1, nb1):
                w = lower[j] / diag[j - 1]
                diag[j] -= w * upper[j - 1]
                rhs[j] -= w * rhs[j - 1]
            rhs[nb1 - 1] /= diag[nb1 - 1]
            for j in range(nb1 - 2, -1, -1):
                rhs[j] = (rhs[j] - upper[j] * rhs[j + 1]) / diag[j]
            for j in range(nb1):
                mu[k0 + j] += rhs[j]
        # r = r~ + G(r~)^T mu
        for f in range(n_fil):
            for i in range(N):
                p = f * N + i
                for c in range(3):
                    value = base[p, c]
                    if i > 0:
                        value += mu[f * nb1 + i - 1] * anchor[f * nb1 + i - 1, c]
                    if i < N - 1:
                        value -= mu[f * nb1 + i] * anchor[f * nb1 + i, c]
                    positions[p, c] = value
    return -1


@njit(cache=True)
def project_separation(positions, N, separation_target):
    """Shift the two filaments rigidly, equally and oppositely, so ``R_2 - R_1`` is the target."""
    error = centre_of_mass_separation(positions, N) - separation_target
    for i in range(N):
        for c in range(3):
            positions[i, c] += 0.5 * error[c]
            positions[N + i, c] -= 0.5 * error[c]
