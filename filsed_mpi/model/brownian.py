"""Kernels of Brownian dynamics with rigid bonds (docs/thermal.md): noise, drift, metric force.

The overdamped Langevin equation on the constraint manifold, in Ito form,

    dr = [M~ (F + F_met) + kT div_s(M~)] dt + sqrt(2 kT) M~^(1/2) dW,

with ``M~ = P M P^T = M - M G^T (G M G^T)^-1 G M`` the projected mobility, ``div_s`` the surface
divergence (``(div_s M~)_i = Pi_jk d_k M~_ij``, ``Pi = I - G^T H^-1 G`` the Euclidean tangent
projector and ``H = G G^T``) and ``F_met = -(kT/2) grad ln det H`` the metric pseudo-force
(Fixman 1974), samples ``exp(-U/kT)`` with respect to *independent bond orientations* (the
stiff-spring / free-bond measure). This module holds:

- ``brownian_force``: the force ``f_B = sqrt(2 kT / dt) L^-T xi`` with ``M = L L^T``
  (Cholesky), so that ``M f_B = sqrt(2 kT / dt) M^(1/2) xi`` has covariance ``2 kT M / dt``; the
  saddle-point solve then projects it onto ``P M^(1/2) xi`` (covariance ``2 kT M~ / dt``);
- ``metric_force``: ``kT sum_k (H^-1)_{k,k+1} grad(t_k . t_{k+1})``, O(N) per filament through
  the two pivot sequences of the tridiagonal ``H`` (Pasquali and Morse 2002);
- ``tangent_projection``, ``projected_mobility_times``, ``rfd_drift``: the random finite
  difference ``(1/delta) [M~(r + delta/2 W_T) - M~(r - delta/2 W_T)] W_T``, ``W_T = Pi W``,
  whose mean is ``div_s M~`` to ``O(delta^2)`` (Delong et al. 2014).

One filament set without pinned separation (the Brownian integrator refuses it). Arrays in,
arrays out; nothing here knows of files, configs or MPI.
"""
from collections import namedtuple

import numpy as np
from numba import njit

from .bending import add_hinge_gradient, hinge
from .constraints import (constraint_jacobian, constraint_jacobian_times, largest_bond_change,
                          project_bond_lengths, times_constraint_transpose,
                          unit_bond_vectors)
from .mobility import record_matrix
from .velocity import _force_on_manifold

#: The physics of one Brownian step (``brownian_displacement``): the step ``dt``, the
#: implicitness ``theta`` of bending, ``kT``, the bending scale ``kappa / b^3``, the RFD step
#: ``delta`` (length) and the switches of the metric force, the drift and the manifold Hessian.
BrownianStep = namedtuple("BrownianStep",
                          "dt theta kT bending_scale delta metric drift hessian")


@njit(cache=True)
def metric_offdiagonal_inverse(c):
    """``(H^-1)_{k,k+1}`` of the tridiagonal ``H`` (diagonal 2, off-diagonal ``-c_k``).

    ``c`` has the ``m - 1`` off-diagonal cosines of an ``m x m`` ``H``. With the forward pivots
    ``d_k = 2 - c_{k-1}^2 / d_{k-1}`` and the backward ones ``e_k = 2 - c_k^2 / e_{k+1}``,
    ``(H^-1)_kk = 1 / (d_k + e_k - 2)`` and ``(H^-1)_{k,k+1} = c_k (H^-1)_{k+1,k+1} / d_k``:
    O(m), no overflow (``H`` is diagonally dominant, every pivot is in ``[1, 2]``).
    """
    m = c.shape[0] + 1
    d = np.empty(m)
    e = np.empty(m)
    d[0] = 2.0
    for k in range(1, m):
        d[k] = 2.0 - c[k - 1] * c[k - 1] / d[k - 1]
    e[m - 1] = 2.0
    for k in range(m - 2, -1, -1):
        e[k] = 2.0 - c[k] * c[k] / e[k + 1]
    out = np.empty(m - 1)
    for k in range(m - 1):
        diagonal_next = 1.0 / (d[k + 1] + e[k + 1] - 2.0)
        out[k] = c[k] * diagonal_next / d[k]
    return out


@njit(cache=True)
def log_det_metric(positions, n_fil, N):
    """``sum_filaments ln det H`` with ``H = G G^T`` (the bond part), from the forward pivots."""
    t = unit_bond_vectors(positions, n_fil, N)
    total = 0.0
    for f in range(n_fil):
        k0 = f * (N - 1)
        d = 2.0
        total += np.log(d)
        for k in range(1, N - 1):
            c = (t[k0 + k - 1, 0] * t[k0 + k, 0] + t[k0 + k - 1, 1] * t[k0 + k, 1]
                 + t[k0 + k - 1, 2] * t[k0 + k, 2])
            d = 2.0 - c * c / d
            total += np.log(d)
    return total


@njit(cache=True)
def metric_force(positions, n_fil, N, kT, out):
    """Add ``F_met = -(kT/2) grad ln det H`` to ``out`` ``(n, 3)`` (any bond lengths: the
    gradient of the cosines is exact); returns ``out``."""
    cosines = np.empty(max(N - 2, 1))
    for f in range(n_fil):
        start = f * N
        for k in range(N - 2):
            cosines[k] = hinge(positions, start + k + 1)[8]
        weights = metric_offdiagonal_inverse(cosines[:N - 2])
        for k in range(N - 2):
            ax, ay, az, bx, by, bz, la, lb, _ = hinge(positions, start + k + 1)
            add_hinge_gradient(out, start + k + 1, kT * weights[k],
                               (ax, ay, az, bx, by, bz, la, lb, cosines[k]))
    return out


@njit(cache=True)
def brownian_force(M, xi, scale):
    """``scale * L^-T xi`` with ``M = L L^T`` (Cholesky; ``M`` must be positive definite), so
    that ``M f = scale * L xi``: a velocity of covariance ``scale^2 M``. ``xi`` is ``(3n,)``;
    returns ``(n, 3)``."""
    lower = np.linalg.cholesky(M)
    size = xi.shape[0]
    y = np.empty(size)
    for i in range(size - 1, -1, -1):  # back substitution with L^T
        s = xi[i]
        for j in range(i + 1, size):
            s -= lower[j, i] * y[j]
        y[i] = s / lower[i, i]
    return (scale * y).reshape((size // 3, 3))


@njit(cache=True, inline="always")
def _thomas_on_bonds(t, k0, nb1, diag, off, rhs):
    """Solve ``H_f x = rhs`` in place (``rhs`` the ``nb1`` bonds of one filament, from bond
    ``k0`` of the unit bond vectors ``t``): ``H = G G^T`` is tridiagonal, 2 on the diagonal and
    ``-t_k . t_{k+1}`` beside it; the Thomas algorithm (``diag``, ``off``: work arrays)."""
    for j in range(nb1):
        k = k0 + j
        diag[j] = 2.0
        off[j] = 0.0
        if j < nb1 - 1:
            off[j] = -(t[k, 0] * t[k + 1, 0] + t[k, 1] * t[k + 1, 1] + t[k, 2] * t[k + 1, 2])
    for j in range(1, nb1):
        w = off[j - 1] / diag[j - 1]
        diag[j] -= w * off[j - 1]
        rhs[j] -= w * rhs[j - 1]
    rhs[nb1 - 1] /= diag[nb1 - 1]
    for j in range(nb1 - 2, -1, -1):
        rhs[j] = (rhs[j] - off[j] * rhs[j + 1]) / diag[j]


@njit(cache=True)
def metric_solve(positions, v, n_fil, N):
    """``H^-1 G v`` (``H = G G^T``, bonds only) at ``positions``, ``v`` flat ``(3n,)``: the
    Euclidean multipliers of ``v``; Thomas algorithm per filament."""
    t = unit_bond_vectors(positions, n_fil, N)
    nb1 = N - 1
    out = np.empty(n_fil * nb1)
    rhs = np.empty(nb1)
    diag = np.empty(nb1)
    off = np.empty(nb1)
    for f in range(n_fil):
        k0 = f * nb1
        for j in range(nb1):
            p = f * N + j
            k = k0 + j
            rhs[j] = (t[k, 0] * (v[3 * (p + 1)] - v[3 * p])
                      + t[k, 1] * (v[3 * (p + 1) + 1] - v[3 * p + 1])
                      + t[k, 2] * (v[3 * (p + 1) + 2] - v[3 * p + 2]))
        _thomas_on_bonds(t, k0, nb1, diag, off, rhs)
        out[k0:k0 + nb1] = rhs
    return out


@njit(cache=True)
def manifold_hessian(positions, n_fil, N, bending_scale, force):
    """The Hessian on the bond manifold of the energy whose force is ``force`` (flat, its
    bending part ``-K r``): ``A = K - sum_k mu_k D^2 g_k`` with the Euclidean multipliers
    ``mu = -H^-1 G force`` and ``D^2 g_k`` the curvature of bond ``k``'s constraint
    (``(I - t t^T)/l`` on its two beads, with signs ``[[+, -], [-, +]]``). Dense ``(3n, 3n)``.

    In tangent directions ``v`` it is ``d^2 U / ds^2`` along the manifold (the constraint
    curvature times the tension that holds the force); ``K`` alone is the Hessian of the
    quadratic form off the manifold, which differs from it by ``O(1 - cos theta)`` at a bend.
    """
    n = n_fil * N
    A = np.zeros((3 * n, 3 * n))
    for f in range(n_fil):
        for i in range(N - 2):
            # K = (kappa / b^3) D^T D, D the second difference, per coordinate
            rows = (f * N + i, f * N + i + 1, f * N + i + 2)
            weights = (1.0, -2.0, 1.0)
            for x in range(3):
                for y in range(3):
                    w = bending_scale * weights[x] * weights[y]
                    for c in range(3):
                        A[3 * rows[x] + c, 3 * rows[y] + c] += w
    mu = metric_solve(positions, force, n_fil, N)
    t = unit_bond_vectors(positions, n_fil, N)
    for f in range(n_fil):
        for j in range(N - 1):
            k = f * (N - 1) + j
            p = f * N + j
            dx = positions[p + 1, 0] - positions[p, 0]
            dy = positions[p + 1, 1] - positions[p, 1]
            dz = positions[p + 1, 2] - positions[p, 2]
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            # - mu_k D^2 g_k with mu_k = -(H^-1 G force)_k
            scale = mu[k] / length
            for c in range(3):
                for e in range(3):
                    block = scale * ((1.0 if c == e else 0.0) - t[k, c] * t[k, e])
                    A[3 * p + c, 3 * p + e] += block
                    A[3 * (p + 1) + c, 3 * (p + 1) + e] += block
                    A[3 * p + c, 3 * (p + 1) + e] -= block
                    A[3 * (p + 1) + c, 3 * p + e] -= block
    return A


@njit(cache=True)
def brownian_velocity(positions, h, bending_scale, force, hessian, M, n_fil, N, velocity):
    """The saddle point ``u = M (force - K r - h A u + G^T lambda) + velocity``, ``G u = 0``
    with the manifold Hessian ``A`` (``manifold_hessian``) implicit and the mobility ``M`` at
    ``positions``; ``force`` flat ``(3n,)`` without bending; ``velocity`` flat ``(3n,)`` a
    velocity added before the projection (the Brownian ``sqrt(2 kT/dt) M^(1/2) xi`` of a
    Lanczos root) or empty. Returns ``u`` ``(n, 3)``."""
    n = positions.shape[0]
    n3 = 3 * n
    W = times_constraint_transpose(M, positions, n_fil, N, False)
    G = constraint_jacobian(positions, n_fil, N, False)
    nc = G.shape[0]
    size = n3 + nc
    S = np.zeros((size, size))
    S[:n3, :n3] = h * (M @ hessian)
    for row in range(n3):
        S[row, row] += 1.0
    S[:n3, n3:] = -W
    S[n3:, :n3] = G
    total = force.copy()
    for f in range(n_fil):
        for i in range(N - 2):
            for c in range(3):
                p = f * N + i
                w = bending_scale * (positions[p, c] - 2.0 * positions[p + 1, c]
                                     + positions[p + 2, c])
                total[3 * p + c] -= w
                total[3 * (p + 1) + c] += 2.0 * w
                total[3 * (p + 2) + c] -= w
    rhs = np.zeros(size)
    rhs[:n3] = M @ total
    if velocity.shape[0] == n3:
        rhs[:n3] += velocity
    solution = np.linalg.solve(S, rhs)
    return solution[:n3].reshape((n, 3))


@njit(cache=True)
def tangent_projection(positions, v, n_fil, N):
    """``Pi v = v - G^T H^-1 G v`` (Euclidean projection onto the tangent space of the bond
    manifold at ``positions``); ``v`` and the result flat ``(3n,)``."""
    mu = metric_solve(positions, v, n_fil, N)
    t = unit_bond_vectors(positions, n_fil, N)
    nb1 = N - 1
    out = v.copy()
    for f in range(n_fil):
        # out -= G^T mu: bond j pushes +t on bead j+1 and -t on bead j
        for j in range(nb1):
            p = f * N + j
            k = f * nb1 + j
            for c in range(3):
                out[3 * (p + 1) + c] -= mu[k] * t[k, c]
                out[3 * p + c] += mu[k] * t[k, c]
    return out


@njit(cache=True)
def projected_mobility_times(positions, v, n_fil, N, mobility):
    """``M~ v = M v - M G^T (G M G^T)^-1 G M v`` at ``positions`` (``v`` flat ``(3n,)``);
    ``mobility`` the record ``(gamma0, a, kind)`` (``Hydrodynamics.record``)."""
    n3 = v.shape[0]
    M = np.empty((n3, n3))
    record_matrix(positions, mobility, M)
    return projected_matrix_times(M, positions, v, n_fil, N)


@njit(cache=True)
def projected_matrix_times(M, positions, v, n_fil, N):
    """``M~ v`` of ``projected_mobility_times`` with the mobility ``M`` at ``positions`` given
    (dense ``(3n, 3n)``: one filament's block, any fluid)."""
    n3 = v.shape[0]
    Mv = M @ v
    W = times_constraint_transpose(M, positions, n_fil, N, False)
    GW = constraint_jacobian_times(positions, W, n_fil, N, False)
    GMv = constraint_jacobian_times(positions, Mv.reshape((n3, 1)), n_fil, N, False)[:, 0]
    tensions = np.linalg.solve(GW, GMv)
    return Mv - W @ tensions


@njit(cache=True)
def rfd_drift(positions, W, delta, n_fil, N, mobility):
    """Random finite difference ``(1/delta) [M~(r + delta/2 W_T) - M~(r - delta/2 W_T)] W_T``
    with ``W_T = Pi W``; its mean over ``W ~ N(0, I)`` is ``div_s M~`` (module docstring).
    ``W`` flat ``(3n,)``; returns ``(n, 3)`` (velocity per energy: multiply by kT)."""
    n = positions.shape[0]
    WT = tangent_projection(positions, W, n_fil, N)
    shift = (0.5 * delta) * WT.reshape((n, 3))
    plus = projected_mobility_times(positions + shift, WT, n_fil, N, mobility)
    minus = projected_mobility_times(positions - shift, WT, n_fil, N, mobility)
    return ((plus - minus) / delta).reshape((n, 3))


@njit(cache=True)
def brownian_displacement(positions, external, xi, W, n_fil, N, step, mobility, root_xi):
    """One Brownian step's displacement before the bond projection (docs/thermal.md), fused:
    metric force, the noise, the saddle point with the manifold Hessian (or ``K``)
    implicit by ``theta``, and the RFD drift. ``external`` ``(n, 3)``: forces without bending
    and noise; ``xi``, ``W`` flat ``(3n,)`` standard normal; ``step`` a ``BrownianStep``
    record, ``mobility`` the record ``(gamma0, a, kind)``. The noise: ``root_xi`` flat
    ``(3n,)``, ``M^(1/2) xi`` from a Lanczos root (``model.lanczos``), its velocity
    ``sqrt(2 kT/dt) M^(1/2) xi`` added to the saddle point; empty: the Cholesky
    force ``sqrt(2 kT/dt) L^-T xi``. Returns ``(n, 3)``."""
    dt, theta, kT, bending_scale = step.dt, step.theta, step.kT, step.bending_scale
    delta, metric, drift, hessian = step.delta, step.metric, step.drift, step.hessian
    n = positions.shape[0]
    n3 = 3 * n
    force = external.copy()
    if metric:
        metric_force(positions, n_fil, N, kT, force)
    flat = force.reshape(n3).copy()
    if hessian:
        # the forces with bending, ``F - K r`` (the one stencil, ``velocity._apply_stiffness``)
        with_bending = _force_on_manifold(positions, bending_scale, force, n_fil, N)
        A = manifold_hessian(positions, n_fil, N, bending_scale, with_bending)
    else:
        A = manifold_hessian(positions, n_fil, N, bending_scale, np.zeros(n3))
    M = np.empty((n3, n3))
    record_matrix(positions, mobility, M)
    scale = np.sqrt(2.0 * kT / dt)
    if root_xi.shape[0] == n3:
        u = brownian_velocity(positions, theta * dt, bending_scale, flat, A, M, n_fil, N,
                              scale * root_xi)
    else:
        noise = brownian_force(M, xi, scale).reshape(n3)
        u = brownian_velocity(positions, theta * dt, bending_scale, flat + noise, A, M, n_fil,
                              N, np.empty(0))
    out = dt * u
    if drift:
        # the tangential part of div_s M~ by the RFD, the normal part exactly: the RFD's random
        # normal part grows like n and pushes the point off the bonds (N = 60: 1.3 x the
        # Brownian step), while its tangential part stays ~2 % of it
        rfd = rfd_drift(positions, W, delta, n_fil, N, mobility).reshape(n3)
        tangential = tangent_projection(positions, rfd, n_fil, N).reshape((n, 3))
        out += (dt * kT) * (tangential + normal_drift(positions, M, n_fil, N))
    return out


@njit(cache=True)
def brownian_trial(positions, external, xi, W, n_fil, N, step, mobility, max_change,
                   projection):
    """One try of the dense step in one compiled call: ``brownian_displacement`` (the Cholesky
    noise), the largest change of a bond vector in bonds (``constraints.largest_bond_change``
    over ``b``) and, if it is ``<= max_change``, the closest-point projection onto the bonds
    (``constraints.project_bond_lengths``; ``projection`` the record ``(b, rtol,
    max_iterations)``). The same numbers as
    the three calls from Python, whose calls and checks cost more than the step's arithmetic
    for a chain of a few beads. Returns ``(new positions (n, 3), change, iterations)``:
    ``iterations`` the projection's (``-1``: it did not converge; ``0`` and the positions
    unprojected when the change was too large, or NaN)."""
    b, rtol, max_iterations = projection
    new = positions + brownian_displacement(positions, external, xi, W, n_fil, N, step,
                                            mobility, np.empty(0))
    change = largest_bond_change(positions, new, n_fil, N) / b
    if not change <= max_change:  # (NaN too)
        return new, change, 0
    return new, change, project_bond_lengths(new, n_fil, N, b, rtol, max_iterations)


@njit(cache=True)
def _metric_solve_constraints(positions, rhs_in, n_fil, N):
    """``H^-1 rhs`` for a vector ``rhs`` on the bonds (Thomas algorithm per filament)."""
    t = unit_bond_vectors(positions, n_fil, N)
    nb1 = N - 1
    out = rhs_in.copy()
    diag = np.empty(nb1)
    off = np.empty(nb1)
    for f in range(n_fil):
        k0 = f * nb1
        _thomas_on_bonds(t, k0, nb1, diag, off, out[k0:k0 + nb1])
    return out


@njit(cache=True)
def multiplier_bond_forces(mu, t, n_fil, N, n):
    """``(n, 3)``: the forces ``-mu_k t_k`` on bead ``k + 1`` and ``+mu_k t_k`` on bead ``k`` of
    every bond (``t`` its unit vector, ``mu`` one multiplier per bond)."""
    out = np.zeros((n, 3))
    for f in range(n_fil):
        for j in range(N - 1):
            k = f * (N - 1) + j
            p = f * N + j
            for c in range(3):
                out[p + 1, c] -= mu[k] * t[k, c]
                out[p, c] += mu[k] * t[k, c]
    return out


@njit(cache=True)
def normal_drift(positions, M, n_fil, N):
    """The normal part of ``div_s M~`` exactly: ``-G^T H^-1 (D^2 g : M~)`` (apply ``G`` to
    ``Pi_jk d_k M~_ij`` and use ``G M~ = 0``), with ``M`` the mobility at ``positions``.
    ``D^2 g_k : M~ = (1/l_k) (I - t t^T) : (M~_{k+1,k+1} - M~_{k+1,k} - M~_{k,k+1} + M~_{kk})``
    needs only the blocks of neighbouring beads. Returns ``(n, 3)`` (multiply by kT)."""
    n = positions.shape[0]
    W = times_constraint_transpose(M, positions, n_fil, N, False)
    GW = constraint_jacobian_times(positions, W, n_fil, N, False)
    X = np.linalg.solve(GW, W.T.copy())
    t = unit_bond_vectors(positions, n_fil, N)
    nc = W.shape[1]
    rhs = np.zeros(nc)
    for f in range(n_fil):
        for j in range(N - 1):
            k = f * (N - 1) + j
            p = f * N + j
            dx = positions[p + 1, 0] - positions[p, 0]
            dy = positions[p + 1, 1] - positions[p, 1]
            dz = positions[p + 1, 2] - positions[p, 2]
            length = np.sqrt(dx * dx + dy * dy + dz * dz)
            total = 0.0
            for c in range(3):
                for e in range(3):
                    weight = (1.0 if c == e else 0.0) - t[k, c] * t[k, e]
                    if weight == 0.0:
                        continue
                    s = 0.0
                    for (i, jj, sign) in ((p + 1, p + 1, 1.0), (p + 1, p, -1.0),
                                          (p, p + 1, -1.0), (p, p, 1.0)):
                        row = 3 * i + c
                        col = 3 * jj + e
                        value = M[row, col]
                        for a_ in range(nc):
                            value -= W[row, a_] * X[a_, col]
                        s += sign * value
                    total += weight * s
            rhs[k] = total / length
    return multiplier_bond_forces(_metric_solve_constraints(positions, rhs, n_fil, N), t,
                                  n_fil, N, n)
