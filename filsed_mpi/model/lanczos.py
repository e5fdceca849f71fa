"""Krylov (Lanczos) square root of the mobility acting on a vector: ``M^(1/2) z`` from products.

Ando, Chow, Saad and Skolnick, J. Chem. Phys. 137, 064106 (2012): with the Lanczos basis
``V_k = [v_1 .. v_k]`` of the Krylov space ``{z, M z, .., M^(k-1) z}`` (``v_1 = z / |z|``) and
the tridiagonal ``T_k = V_k^T M V_k``,

    M^(1/2) z  ~  y_k = |z| V_k T_k^(1/2) e_1,

exact once the space is invariant (``k <= 3n``), and for the smooth ``sqrt`` on the spectrum of
a well-conditioned mobility converged in a few iterations. The stopping rule is theirs, on
successive iterates: ``|y_k - y_{k-1}| <= tol |y_k|`` (``V_k`` orthonormal, so the difference
is that of the coefficient vectors ``|z| T_k^(1/2) e_1``, no product with ``V`` per iteration).
The change alone under-states the error by about ``r / (1 - r)`` when the iterates converge
at the rate ``r`` (measured: the error 1.5-2.8 x the change at a change of 1e-3, a 1600-bead
cloud and a random coil; the tail ``change r / (1 - r)`` alone still 1.25 x short once), so
the rule asks the geometric tail from the previous iterate, ``change / (1 - r)`` (``r`` the
ratio of the last two changes), an upper estimate of the current error, to be ``<= tol``.
``tol`` is the relative error of the square root that the caller asks for (default ``1e-3``,
what the literature uses: libMobility's ``sqrtMdotW``); its covariance then differs from ``M``
by ``O(tol)`` relative. The basis is fully re-orthogonalised (``k`` is small: 2 passes of
classical Gram-Schmidt against ``V_k``, ``O(k n)`` each), so rounding does not produce ghost
eigenvalues.

Only products are used: ``mobility.product(positions, forces)`` of any object that has one
(``hydrodynamics.FreeSpace`` by direct or FMM sums, ``hydrodynamics.PeriodicBox`` by spectral
Ewald). Arrays in, arrays out; nothing here knows of configs, files or MPI.
"""
from dataclasses import dataclass

import numpy as np
from numba import njit

#: Relative tolerance of the square root (successive iterates) when none is given.
DEFAULT_TOL = 1e-3
#: Most Lanczos iterations (the space dimension bounds it too); not converged: ``converged``
#: is False and the last iterate is returned.
MAX_ITERATIONS = 100


@dataclass(frozen=True)
class LanczosResult:
    """``vector``: ``M^(1/2) z`` ``(n, 3)`` (the shape of the positions); ``iterations``:
    Lanczos steps (products) taken; ``change``: the last relative change
    ``|y_k - y_{k-1}| / |y_k|``; ``error``: the estimated relative error of ``vector``,
    ``change / (1 - r)`` (``r`` the ratio of the last two changes): the geometric tail from
    ``y_{k-1}`` on, which bounds the error of ``y_k`` (both 0 after an exact breakdown);
    ``converged``: ``error <= tol``."""

    vector: np.ndarray
    iterations: int
    change: float
    error: float
    converged: bool


#: ``_lanczos_iteration``'s verdicts: go on, converged (``error <= tol``), exact breakdown
#: (the Krylov space is invariant: exact), ``M`` not positive definite on the Krylov space.
_GO_ON, _CONVERGED, _BREAKDOWN, _INDEFINITE = 0, 1, 2, -1


@njit(cache=True)
def _lanczos_iteration(V, T, w, j, norm, previous, change, tol):
    """Iteration ``j`` once ``w = M v_j`` is known (``w`` changed in place), compiled: numpy's
    ``eigh`` and the vector updates cost ~50 us an iteration from Python, against ~2 us for the
    product of a small chain.

    ``T[j, j] = v_j . w``; ``w`` orthogonalised against ``V[:j+1]`` twice (classical
    Gram-Schmidt; twice is enough, Kahan and Parlett), ``beta = |w|``; the coefficients
    ``|z| T_k^(1/2) e_1`` (``k = j + 1``) by the eigendecomposition of ``T_k`` (round-off
    negative eigenvalues clipped to zero); the relative change ``|y_k - y_{k-1}| / |y_k|``
    from ``previous`` (the ``k - 1`` coefficients of the last iterate; ``change`` the last
    change, ``inf`` before there is one) and the error estimate ``change / (1 - r)``. Unless
    it stops, ``v_{k+1} = w / beta`` and ``beta`` enter ``V`` and ``T``. Returns
    ``(coefficients, change, error, verdict)`` (``_GO_ON``, ``_CONVERGED``, ``_BREAKDOWN``,
    ``_INDEFINITE``)."""
    k = j + 1
    n3 = w.shape[0]
    s = 0.0
    for i in range(n3):
        s += V[j, i] * w[i]
    T[j, j] = s
    h = np.empty(k)
    for _ in range(2):
        for m in range(k):
            s = 0.0
            for i in range(n3):
                s += V[m, i] * w[i]
            h[m] = s
        for m in range(k):
            for i in range(n3):
                w[i] -= h[m] * V[m, i]
    s = 0.0
    for i in range(n3):
        s += w[i] * w[i]
    beta = np.sqrt(s)
    values, vectors = np.linalg.eigh(np.ascontiguousarray(T[:k, :k]))
    coefficients = np.empty(k)
    for m in range(k):
        s = 0.0
        for q in range(k):
            s += vectors[m, q] * np.sqrt(max(values[q], 0.0)) * vectors[0, q]
        coefficients[m] = norm * s
    if values[0] < -1e-12 * abs(T[0, 0]):
        return coefficients, change, np.inf, _INDEFINITE
    error = np.inf
    if k > 1:
        top = 0.0
        bottom = 0.0
        for m in range(k):
            d = coefficients[m] - (previous[m] if m < k - 1 else 0.0)
            top += d * d
            bottom += coefficients[m] * coefficients[m]
        last_change = change
        change = np.sqrt(top / bottom)
        rate = change / last_change if np.isfinite(last_change) else np.inf
        if rate < 1.0:
            error = change / (1.0 - rate)
    if beta <= 1e-14 * max(abs(T[0, 0]), 1e-300):
        return coefficients, 0.0, 0.0, _BREAKDOWN
    if error <= tol:
        return coefficients, change, error, _CONVERGED
    if k < V.shape[0]:
        for i in range(n3):
            V[k, i] = w[i] / beta
        T[j, k] = beta
        T[k, j] = beta
    return coefficients, change, error, _GO_ON


@njit(cache=True)
def _lanczos_with_matrix(M, V, T, norm, tol):
    """The Lanczos loop of ``lanczos_sqrt_times`` compiled whole, its products ``M v`` of a
    dense ``M`` ``(3n, 3n)``: ``(coefficients, iterations, change, error, verdict)``."""
    previous = np.empty(0)
    coefficients = np.empty(0)
    change, error, verdict, k = np.inf, np.inf, _GO_ON, 0
    for j in range(V.shape[0]):
        k = j + 1
        w = M @ V[j]
        coefficients, change, error, verdict = _lanczos_iteration(V, T, w, j, norm, previous,
                                                                  change, tol)
        if verdict != _GO_ON:
            break
        previous = coefficients
    return coefficients, k, change, error, verdict


def lanczos_sqrt_times(mobility, positions, z, tol=DEFAULT_TOL,
                       max_iterations=MAX_ITERATIONS, apply=None) -> LanczosResult:
    """``M^(1/2) z`` by Lanczos (module docstring), ``M`` the mobility of ``mobility`` (any
    object with ``product(positions, forces) -> (n, 3)``) at ``positions`` ``(n, 3)``; ``z``
    of ``3n`` numbers (flat or ``(n, 3)``). ``apply``: the product at ``positions`` already
    bound (``forces -> M forces``), used in place of ``mobility.product``; one with a dense
    ``matrix`` attribute (a ``hydrodynamics.MatrixProduct``) runs the whole loop
    compiled on it (the same iterates to rounding). Stops at the first ``k >= 3`` (the tail
    estimate needs two changes) whose estimated error is ``<= tol``, at an exact breakdown,
    or after ``max_iterations``. A zero ``z`` gives zero, no product.

    Raises ``ValueError`` for a ``tol`` outside ``(0, 1)``, ``max_iterations < 1`` or a ``z``
    of the wrong size, and ``numpy.linalg.LinAlgError`` when ``M`` is not positive definite
    on the Krylov space (a negative Rayleigh quotient beyond round-off).
    """
    if not 0.0 < tol < 1.0:
        raise ValueError(f"tol must lie in (0, 1) (got {tol!r})")
    if int(max_iterations) < 1:
        raise ValueError(f"max_iterations must be >= 1 (got {max_iterations!r})")
    positions = np.ascontiguousarray(positions, dtype=float)
    n3 = positions.size
    z = np.asarray(z, dtype=float)
    if z.size != n3:
        raise ValueError(f"z must hold 3n = {n3} numbers (got {z.size})")
    shape = positions.shape
    norm = float(np.linalg.norm(z))
    if norm == 0.0:
        return LanczosResult(np.zeros(shape), 0, 0.0, 0.0, True)
    limit = min(int(max_iterations), n3)
    V = np.empty((limit, n3))
    T = np.zeros((limit, limit))  # the tridiagonal V^T M V, grown by a row and a column
    V[0] = z.ravel() / norm
    matrix = getattr(apply, "matrix", None)
    if matrix is not None:
        coefficients, k, change, error, verdict = _lanczos_with_matrix(
            np.ascontiguousarray(matrix, dtype=float), V, T, norm, float(tol))
    else:
        if apply is None:
            def apply(forces):
                return mobility.product(positions, forces)
        previous = np.empty(0)
        change, error, verdict, k = np.inf, np.inf, _GO_ON, 0
        for j in range(limit):
            k = j + 1
            w = np.array(apply(V[j].reshape(shape)), dtype=float).ravel()
            coefficients, change, error, verdict = _lanczos_iteration(
                V, T, w, j, norm, previous, change, float(tol))
            if verdict != _GO_ON:
                break
            previous = coefficients
    if verdict == _INDEFINITE:
        raise np.linalg.LinAlgError("the mobility is not positive definite (Lanczos)")
    return LanczosResult((V[:k].T @ coefficients).reshape(shape), k, float(change),
                         float(error), verdict in (_CONVERGED, _BREAKDOWN))
