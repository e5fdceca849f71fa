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


def _sqrt_first_column(T):
    """``(T^(1/2) e_1, smallest eigenvalue)`` of the symmetric tridiagonal ``T`` by its
    eigendecomposition (round-off negative eigenvalues clipped to zero)."""
    w, U = np.linalg.eigh(T)
    return U @ (np.sqrt(np.maximum(w, 0.0)) * U[0]), float(w[0])


def lanczos_sqrt_times(mobility, positions, z, tol=DEFAULT_TOL,
                       max_iterations=MAX_ITERATIONS) -> LanczosResult:
    """``M^(1/2) z`` by Lanczos (module docstring), ``M`` the mobility of ``mobility`` (any
    object with ``product(positions, forces) -> (n, 3)``) at ``positions`` ``(n, 3)``; ``z``
    of ``3n`` numbers (flat or ``(n, 3)``). Stops at the first ``k >= 3`` (the tail estimate
    needs two changes) whose estimated error is ``<= tol``, at an exact breakdown, or after
    ``max_iterations``. A zero ``z`` gives zero, no product.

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
    previous = None
    change, error, converged, k = np.inf, np.inf, False, 0
    for j in range(limit):
        k = j + 1
        w = np.asarray(mobility.product(positions, V[j].reshape(shape)), dtype=float).ravel()
        T[j, j] = V[j] @ w
        for _ in range(2):  # full re-orthogonalisation, twice is enough (Kahan, Parlett)
            w -= V[:k].T @ (V[:k] @ w)
        beta = float(np.sqrt(w @ w))
        root, smallest = _sqrt_first_column(T[:k, :k])
        coefficients = norm * root
        if smallest < -1e-12 * abs(T[0, 0]):
            raise np.linalg.LinAlgError("the mobility is not positive definite (Lanczos)")
        if previous is not None:
            difference = coefficients.copy()
            difference[:k - 1] -= previous
            last_change, change = change, float(np.sqrt((difference @ difference)
                                                        / (coefficients @ coefficients)))
            rate = change / last_change if np.isfinite(last_change) else np.inf
            error = change / (1.0 - rate) if rate < 1.0 else np.inf
        breakdown = beta <= 1e-14 * max(abs(T[0, 0]), 1e-300)
        if breakdown:
            change, error, converged = 0.0, 0.0, True
            break
        if error <= tol:
            converged = True
            break
        previous = coefficients
        if k < limit:
            V[k] = w / beta
            T[j, k] = T[k, j] = beta
    return LanczosResult((V[:k].T @ coefficients).reshape(shape), k, change, error, converged)
