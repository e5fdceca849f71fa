"""The Brownian step from mobility products only: no dense ``M``, no mobility record.

The same step as ``model.brownian.brownian_displacement`` (docs/thermal.md sections 1-2):
metric force, the Brownian velocity ``sqrt(2 kT/dt) M^(1/2) xi`` (the caller's Lanczos root,
``model.lanczos``), the saddle point with the manifold Hessian implicit by ``theta``, the
stochastic drift ``kT div_s M~``; but every use of ``M`` is a product ``hydrodynamics.product``
(free-space direct or FMM sums, the periodic box's spectral Ewald) or one filament's own block
``hydrodynamics.self_blocks`` (the preconditioner, a control variate). So it serves any fluid
that has products, a periodic box included, at ``O(products)`` a step instead of ``O(n^3)``.

- **Saddle point** ``[I + h M A, -M G^T; G, 0] (u, lambda) = (M (F - K r) + v_B, 0)``,
  ``h = theta dt``: GMRES (``model.krylov.gmres``) with the per-filament block preconditioner;
  ``A`` (``model.brownian.manifold_hessian``) is block diagonal per filament, kept as its
  ``(n_fil, 3N, 3N)`` blocks (``O(n N)``), one mobility product per iteration.
- **Tangential drift**: the random finite difference of ``M~ W_T`` (``W_T = Pi W``) taken as
  a derivative, not as a difference of two solves: with ``x = S(r)^-1 b(r)`` the constrained
  solve at ``r`` (``x_u = M~ W_T``) and ``r_+- = r +- (delta/2) W_T``,
  ``d = S(r)^-1 [(b_+ - S_+ x) - (b_- - S_- x)] / delta`` is ``(M~(r_+) - M~(r_-)) W_T / delta``
  to ``O(delta^2)`` (``d/ds S^-1 b = S^-1 (b' - S' x)``). Both brackets are residuals of the
  same ``x``, one product each, so a solve's tolerance ``tol`` enters ``d`` as ``tol |d|``,
  not as ``tol |x| / delta`` (a difference of two solves to ``tol`` would need
  ``tol << delta``). Two GMRES solves (``x``, ``d``) and two products in all.
- **Normal drift** ``-G^T H^-1 (D^2 g : M~)``: exact for each filament's own block (the
  dense ``model.brownian.normal_drift`` on ``M_ff``, ``3N`` square), plus an unbiased
  estimate of the rest, ``M~ - M~_loc`` (the other filaments and, in a box, whatever the
  blocks' accuracy left out), from the probe ``W_T`` already drawn (Hutchinson:
  ``E[W_T^T D^2 g_k (M~ - M~_loc) W_T] = D^2 g_k : (M~ - M~_loc)``, as ``E[W_T W_T^T] = Pi``
  and ``M~ Pi = M~``): the control variate keeps its variance to the filaments' coupling.
  ``x_u = M~ W_T`` is the drift solve's, so it costs no product.

Products per step: the Lanczos root's ``k`` (caller), the saddle point's ``1 + its``, the
drift's ``1 + its_x + 2 + its_d``. Arrays and objects with ``product``/``self_blocks`` in,
arrays out; nothing here knows of configs, files or MPI.
"""
import time as wallclock

import numpy as np
from numba import njit

from .brownian import (_metric_solve_constraints, manifold_hessian, metric_force,
                       multiplier_bond_forces, normal_drift,
                       projected_matrix_times, tangent_projection)
from .constraints import unit_bond_vectors
from .krylov import FilamentPreconditioner, Filaments, SaddlePointOperator, filament_parts, gmres
from .velocity import _force_on_manifold


class ManifoldSaddleOperator(SaddlePointOperator):
    """``(u, lambda) -> (u + M (h A u - G^T lambda), G u)``, ``A`` block diagonal per filament
    (``blocks`` ``(n_fil, 3N, 3N)``; ``None`` with ``h = 0``)."""

    def __init__(self, positions, h, blocks, n_fil, N, apply_mobility):
        super().__init__(positions, h, 0.0, Filaments(n_fil, N, 0.0, False), apply_mobility)
        self.blocks = blocks
        self.shape = (n_fil, 3 * N, 1)

    def force(self, x):
        force = super().force(x)  # -G^T lambda (no K: the bending scale is 0 here)
        if self.h != 0.0:
            force += self.h * np.matmul(self.blocks, x[:self.n3].reshape(self.shape)).ravel()
        return force


class ManifoldPreconditioner(FilamentPreconditioner):
    """``FilamentPreconditioner`` with ``A_f = I + h M_ff A_ff`` (``blocks`` the manifold
    Hessian's per filament) in place of ``I + h M_ff K``."""

    def __init__(self, positions, h, blocks, n_fil, N, self_mobility):
        A, W, G = filament_parts(positions, 0.0, 0.0, n_fil, N, self_mobility)
        if h != 0.0:
            A = A + h * np.matmul(self_mobility, blocks)
        self._factorised(A, W, G, h, n_fil, N)


@njit(cache=True)
def local_drift_parts(positions, self_mobility, probe, n_fil, N):
    """Per filament with its own block ``M_ff``: the exact normal drift of ``M~_loc``
    (``normal_drift``, ``(n, 3)``) and ``M~_loc probe`` (flat ``(3n,)``)."""
    n = n_fil * N
    normal = np.empty((n, 3))
    response = np.empty(3 * n)
    for f in range(n_fil):
        r = np.ascontiguousarray(positions[f * N:(f + 1) * N])
        M = self_mobility[f]
        normal[f * N:(f + 1) * N] = normal_drift(r, M, 1, N)
        response[3 * f * N:3 * (f + 1) * N] = projected_matrix_times(
            M, r, probe[3 * f * N:3 * (f + 1) * N].copy(), 1, N)
    return normal, response


@njit(cache=True)
def probe_normal_drift(positions, probe, response, n_fil, N):
    """``-G^T H^-1 c`` with ``c_k = (1/l_k) (dp_k)^T (I - t_k t_k^T) (dq_k)``, ``dp_k``, ``dq_k``
    the differences across bond ``k`` of ``probe`` and ``response`` (flat ``(3n,)``): for
    ``response = X probe`` and ``E[probe probe^T] = Pi`` its mean is ``normal_drift`` of ``X``
    (``X Pi = X``). Returns ``(n, 3)``."""
    n = positions.shape[0]
    t = unit_bond_vectors(positions, n_fil, N)
    rhs = np.zeros(n_fil * (N - 1))
    for f in range(n_fil):
        for j in range(N - 1):
            k = f * (N - 1) + j
            p = f * N + j
            length = 0.0
            along_p = 0.0
            along_q = 0.0
            dot = 0.0
            for c in range(3):
                d = positions[p + 1, c] - positions[p, c]
                length += d * d
                dp = probe[3 * (p + 1) + c] - probe[3 * p + c]
                dq = response[3 * (p + 1) + c] - response[3 * p + c]
                dot += dp * dq
                along_p += dp * t[k, c]
                along_q += dq * t[k, c]
            rhs[k] = (dot - along_p * along_q) / np.sqrt(length)
    return multiplier_bond_forces(_metric_solve_constraints(positions, rhs, n_fil, N), t,
                                  n_fil, N, n)


def _solve(operator, b, preconditioner, tol, max_iterations):
    x, iterations, _ = gmres(operator, b, preconditioner.apply, tol, 40, max_iterations)
    return x, iterations


def products_brownian_displacement(positions, external, root_xi, W, n_fil, N, step,
                                   hydrodynamics, tol, max_iterations=300):
    """One Brownian step's displacement before the bond projection (module docstring), from
    products only. ``positions``, ``external`` ``(n, 3)`` (forces without bending and noise);
    ``root_xi`` flat ``(3n,)``: ``M^(1/2) xi``; ``W`` flat ``(3n,)`` standard normal (the
    RFD direction and the normal drift's probe); ``step`` a ``model.brownian.BrownianStep``;
    ``hydrodynamics``: any object with ``apply(positions)`` and ``self_blocks`` (a free-space
    fluid ``with_dense_products`` serves each state's products as mat-vecs of its ``M``);
    ``tol``: the relative residual of every GMRES solve. Returns ``(displacement (n, 3), info)``,
    ``info`` with ``products``, ``iterations`` (GMRES, all solves), ``product_seconds``,
    ``preconditioner_seconds``. Raises ``numpy.linalg.LinAlgError`` if a solve fails."""
    dt, theta, kT, bending_scale = step.dt, step.theta, step.kT, step.bending_scale
    positions = np.ascontiguousarray(positions, dtype=float)
    n = positions.shape[0]
    n3 = 3 * n
    force = np.array(external, dtype=float).reshape(n, 3)
    if step.metric:
        metric_force(positions, n_fil, N, kT, force)
    with_bending = _force_on_manifold(positions, bending_scale, force, n_fil, N)
    blocks = np.empty((n_fil, 3 * N, 3 * N))
    for f in range(n_fil):
        own = with_bending[3 * f * N:3 * (f + 1) * N].copy() if step.hessian \
            else np.zeros(3 * N)
        blocks[f] = manifold_hessian(np.ascontiguousarray(positions[f * N:(f + 1) * N]), 1, N,
                                     bending_scale, own)
    start = wallclock.perf_counter()
    self_mobility = hydrodynamics.self_blocks(positions, n_fil, N)
    h = theta * dt
    preconditioner = ManifoldPreconditioner(positions, h, blocks, n_fil, N, self_mobility)
    setup = wallclock.perf_counter() - start
    apply_here = hydrodynamics.apply(positions)
    operator = ManifoldSaddleOperator(positions, h, blocks, n_fil, N, apply_here)
    operators = [operator]
    size = n3 + n_fil * (N - 1)
    b = np.zeros(size)
    b[:n3] = operator.mobility(with_bending) + np.sqrt(2.0 * kT / dt) * root_xi
    x, iterations = _solve(operator, b, preconditioner, tol, max_iterations)
    out = dt * x[:n3].reshape(n, 3)
    if step.drift:
        probe = tangent_projection(positions, np.ascontiguousarray(W, dtype=float), n_fil, N)
        start = wallclock.perf_counter()
        plain = FilamentPreconditioner(positions, 0.0, 0.0, n_fil, N, self_mobility)
        setup += wallclock.perf_counter() - start
        at_r = ManifoldSaddleOperator(positions, 0.0, None, n_fil, N, apply_here)
        b = np.zeros(size)
        b[:n3] = at_r.mobility(probe)
        solution, its = _solve(at_r, b, plain, tol, max_iterations)
        iterations += its
        shift = (0.5 * step.delta) * probe.reshape(n, 3)
        residuals = []
        for sign in (1.0, -1.0):
            moved = positions + sign * shift
            at = ManifoldSaddleOperator(moved, 0.0, None, n_fil, N, hydrodynamics.apply(moved))
            residuals.append(at.residual(solution, probe))
            operators.append(at)
        derivative, its = _solve(at_r, (residuals[0] - residuals[1]) / step.delta, plain, tol,
                                 max_iterations)
        iterations += its
        operators.append(at_r)
        tangential = tangent_projection(positions, derivative[:n3].copy(), n_fil, N)
        local, local_response = local_drift_parts(positions, self_mobility, probe, n_fil, N)
        normal = local + probe_normal_drift(positions, probe, solution[:n3] - local_response,
                                            n_fil, N)
        out += (dt * kT) * (tangential.reshape(n, 3) + normal)
    info = {"products": sum(o.products for o in operators), "iterations": iterations,
            "product_seconds": sum(o.product_seconds for o in operators),
            "preconditioner_seconds": setup}
    return out, info
