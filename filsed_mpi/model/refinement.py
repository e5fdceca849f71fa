"""The implicit step's dense saddle point solved by iterative refinement on the inverse of an
earlier step's matrix (``solver = "dense-reuse"``, docs/numerics.md "Small systems: the
factorisation kept over steps").

The matrix ``S`` of ``model.velocity`` (``saddle_matrix``) changes little from one step to the
next: ``M*`` and ``G*`` move with the beads, ``h`` with the step size. So an inverse ``S0^-1``
of an earlier step serves many: ``x_{k+1} = x_k + S0^-1 (b - S x_k)`` converges to
``S^-1 b`` at a rate ``|I - S0^-1 S|``, each sweep two ``O(n^2)`` products where a
factorisation is ``O(n^3)``. Arrays in, arrays out (the strategy that keeps the inverse is
``simulation.integrators.saddle.ReusedSaddlePoint``).
"""
import numpy as np
from numba import njit

from .constraints import constraint_jacobian
from .krylov import stiffness_times
from .velocity import saddle_rhs


@njit(cache=True)
def saddle_times(x, h, bending_scale, n_fil, N, M, G, contact_matrix=None):
    """``S x`` for the saddle-point matrix ``S`` of ``saddle_matrix`` without forming it:
    ``(u + M (h (K + C) u - G^T lambda), G u)``, one product with the dense ``M`` (``G``
    the dense constraint Jacobian at the same ``r*``)."""
    n3 = 3 * n_fil * N
    u = x[:n3]
    force = stiffness_times(u, h * bending_scale, n_fil, N)
    if contact_matrix is not None:
        force += h * (contact_matrix @ u)
    force -= G.T @ x[n3:]
    out = np.empty_like(x)
    out[:n3] = u + M @ force
    out[n3:] = G @ u
    return out


#: A velocity correction below this, relative to the largest velocity, is round-off: the
#: refinement has converged whatever the rate of the last sweeps.
REFINEMENT_ROUND_OFF = 1e-13


@njit(cache=True)
def refined_constrained_velocity(r_star, psi, h, external, chain, M, inverse, control,
                                 contact_matrix=None, guess=None):
    """``constrained_velocity`` by iterative refinement on ``inverse``, the inverse of a nearby
    saddle-point matrix ``S0`` (an earlier step's, ``saddle_matrix``):
    ``x_{k+1} = x_k + S0^-1 (b - S x_k)``, ``S x`` by ``saddle_times``, from ``guess``
    (velocities then tensions, as ``constrained_velocity`` returns them; ``None``:
    ``x_0 = S0^-1 b``, the first sweep from zero). Each sweep contracts the error by about
    ``rate = |I - S0^-1 S|``, so the iteration converges to ``S^-1 b`` while ``S0`` is near
    ``S``; a sweep costs two dense matrix-vector products (``M`` and ``S0^-1``, ``O(n^2)``)
    against the ``O(n^3)`` of a factorisation. (An explicit inverse: its product is one BLAS
    call, several times faster than the two triangular solves of an LU at these sizes; the
    residual, computed afresh each sweep, makes the solution as accurate as a direct solve's.)

    The rate is measured as the ratio of successive velocity corrections (largest
    component; a guess's first sweep has none). Converged when a correction is at most
    ``tol`` times the iterate's largest velocity at a rate of at most ``max_rate``, or below
    ``REFINEMENT_ROUND_OFF`` times it. Returns ``(u, tensions, sweeps, status,
    correction)``: status 0 converged, 1 a rate above ``max_rate`` (``S0`` too far from
    ``S``), 2 ``max_sweeps`` sweeps without converging; ``correction`` is the last velocity
    correction (velocity units; the error left is about ``rate / (1 - rate)`` times it).
    ``chain = (bending_scale, n_fil, N, pin_separation)`` (``constrained_velocity``'s),
    ``control = (tol, max_sweeps, max_rate)``.
    """
    bending_scale, n_fil, N, pin_separation = chain
    tol, max_sweeps, max_rate = control
    n = n_fil * N
    n3 = 3 * n
    G = constraint_jacobian(r_star, n_fil, N, pin_separation)
    rhs = saddle_rhs(psi, bending_scale, external, n_fil, N, M, n3 + G.shape[0])
    x = inverse @ rhs if guess is None else guess.copy()
    scale = 0.0
    for i in range(n3):
        scale = max(scale, abs(x[i]))
    # without a guess x_0 is the first correction (from zero), so its sweep has a rate
    previous = scale if guess is None else -1.0
    sweeps = 0
    status = 2
    correction = scale
    while sweeps < max_sweeps:
        residual = rhs - saddle_times(x, h, bending_scale, n_fil, N, M, G, contact_matrix)
        dx = inverse @ residual
        sweeps += 1
        correction = 0.0
        for i in range(n3):
            correction = max(correction, abs(dx[i]))
        x += dx
        # the largest velocity of the iterate, not of the guess (which may be far off)
        scale = 0.0
        for i in range(n3):
            scale = max(scale, abs(x[i]))
        if correction <= REFINEMENT_ROUND_OFF * scale:
            status = 0
            break
        if previous >= 0.0:
            if correction > max_rate * previous:
                status = 1
                break
            if correction <= tol * scale:
                status = 0
                break
        previous = correction
    return x[:n3].reshape((n, 3)), x[n3:], sweeps, status, correction
