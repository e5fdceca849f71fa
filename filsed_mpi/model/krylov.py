"""The constrained velocity of ``model.velocity`` without forming any ``n x n`` matrix.

The same saddle point as ``constrained_velocity`` (docs/model.md §4.2),

    [ u + h M K u - M G^T lambda ]   [ M f ]
    [ G u                        ] = [ 0   ],     f = F_e - K psi,

is solved by restarted GMRES (``gmres``: modified Gram-Schmidt, Givens rotations, right
preconditioning, so the residual it monitors is the true one). Each iteration applies the
operator once: the banded bending stencil ``h K u`` and the sparse ``G^T lambda`` (per filament,
``O(n)``), then ONE mobility product of the force ``h K u - G^T lambda``, then ``G u``. The
mobility product is injected (``apply_mobility(forces (n, 3)) -> velocities (n, 3)``): the
serial direct sum ``mobility.mobility_times`` by default, a fast summation where one exists.

The preconditioner is the block diagonal of the saddle point per filament: for every filament
the dense single-filament system with its self-mobility ``M_ff`` (``3N x 3N``) and its own bonds
(``3N + N - 1`` square, ``filament_blocks``), factorised once per solve through the Schur
complement of its tensions (``FilamentPreconditioner``); the pinned-separation multipliers,
which couple two filaments, get the identity. Only the hydrodynamic coupling
between different filaments is left to the Krylov iteration, so the iteration count depends on
how strongly the filaments interact, not on their number or on the bending stiffness.

Inexact products (Bouras & Fraysse, SIAM J. Matrix Anal. Appl. 26, 660, 2005; Simoncini &
Szyld, SIAM J. Sci. Comput. 25, 454, 2003): once GMRES has reduced the residual to ``rho |b|``,
the next Krylov vector's share of the solution is ``O(rho)``, so its product needs only the
relative accuracy ``RELAXATION_SAFETY tol / rho`` (at most ``RELAXED_ACCURACY``) for the solve
to keep its tolerance. Where the hydrodynamics has a cheaper product at a looser accuracy (the
periodic box's spectral Ewald, the FMM; ``at_accuracy``) those products are taken so; the
residual the solve reports adds the bound ``sum_j |y_j| eps_j |M F_j|`` of what the looser
products can have moved it (``gmres``), and a solve whose bound would pass its tolerance
restarts from a true residual at full accuracy. The guess's residual and the right-hand side
are always at full accuracy; the direct sum (exact) is never relaxed, and its solves are bit for
bit as before.

``h = 0`` gives the exact instantaneous velocity of a state (``instantaneous_velocity``'s
problem). Arrays and callables in, arrays out; numpy and numba only.
"""
import time as wallclock
from collections import namedtuple

import numpy as np
from numba import njit

from .constraints import (constraint_count, constraint_jacobian, jacobian_times_bonds,
                          times_constraint_transpose, unit_bond_vectors)
from .contacts import contact_filament_blocks, contact_stiffness_times
from .mobility import mobility_times

#: A relaxed product's relative accuracy is this fraction of ``tol |b| / |r|`` (``|r|`` the
#: residual before it): each relaxed product then moves the residual by about this fraction of
#: the tolerance (module docstring; the bound each solve reports is measured, not assumed).
RELAXATION_SAFETY = 0.1
#: The loosest relative accuracy a relaxed product is asked for.
RELAXED_ACCURACY = 1e-3

#: The chain record the Krylov solve takes: filament count, beads per filament, the bending
#: scale ``kappa / b^3`` and whether the centre-of-mass separation is pinned.
Filaments = namedtuple("Filaments", "n_fil N bending_scale pin_separation")
from .velocity import _apply_stiffness, _force_on_manifold


@njit(cache=True)
def stiffness_times(u, scale, n_fil, N):
    """``scale * K~ u`` for ``u`` flattened ``(3n,)``, ``K~ = D^T D`` per filament and
    coordinate (``scale = h kappa / b^3`` gives ``h K u``)."""
    out = np.zeros(3 * n_fil * N)
    coordinate = np.empty(N)
    second_difference = np.empty(N - 2)
    for f in range(n_fil):
        for c in range(3):
            for k in range(N):
                coordinate[k] = u[3 * (f * N + k) + c]
            _apply_stiffness(coordinate, second_difference, scale, out, 3 * f * N + c)
    return out


@njit(cache=True)
def constraint_transpose_times(t, lam, n_fil, N, pin_separation):
    """``G^T lambda`` flattened ``(3n,)`` from the unit bond vectors ``t`` (sparse)."""
    out = np.zeros(3 * n_fil * N)
    nb = n_fil * (N - 1)
    for f in range(n_fil):
        for j in range(N - 1):
            p = f * N + j
            k = f * (N - 1) + j
            for c in range(3):
                out[3 * (p + 1) + c] += t[k, c] * lam[k]
                out[3 * p + c] -= t[k, c] * lam[k]
    if pin_separation:
        for i in range(N):
            for c in range(3):
                out[3 * (N + i) + c] += lam[nb + c] / N
                out[3 * i + c] -= lam[nb + c] / N
    return out


@njit(cache=True)
def constraint_times(t, u, n_fil, N, pin_separation):
    """``G u`` for ``u`` flattened ``(3n,)`` (sparse: ``constraints.jacobian_times_bonds``)."""
    return jacobian_times_bonds(t, u.reshape((u.shape[0], 1)), n_fil, N, pin_separation)[:, 0]


@njit(cache=True)
def filament_blocks(positions, h, bending_scale, n_fil, N, self_mobility):
    """The single-filament saddle-point matrices, shape ``(n_fil, 3N + N - 1, 3N + N - 1)``.

    Block ``f`` is ``constrained_velocity``'s matrix for filament ``f`` alone: ``[I + h M_ff K,
    -M_ff G_f^T; G_f, 0]`` with ``M_ff = self_mobility[f]`` its self-mobility
    (``Hydrodynamics.self_blocks``); unknowns ordered ``(u_f, lambda_f)``.
    """
    n3 = 3 * N
    A, W, G = filament_parts(positions, h, bending_scale, n_fil, N, self_mobility)
    blocks = np.zeros((n_fil, n3 + N - 1, n3 + N - 1))
    for f in range(n_fil):
        blocks[f, :n3, :n3] = A[f]
        blocks[f, :n3, n3:] = -W[f]
        blocks[f, n3:, :n3] = G[f]
    return blocks


@njit(cache=True)
def filament_parts(positions, h, bending_scale, n_fil, N, self_mobility):
    """The pieces of ``filament_blocks``: ``A_f = I + h M_ff K`` ``(n_fil, 3N, 3N)``,
    ``W_f = M_ff G_f^T`` ``(n_fil, 3N, N - 1)`` and ``G_f`` ``(n_fil, N - 1, 3N)``.

    Serial over filaments, as ``_factorise`` (the same bits as the parallel loops were): on
    the 2 shared cores the serial loops built the 100-filament (N = 30) preconditioner in
    574 ms against 839 ms threaded, and compiled in 2.8 s against 84 s alone on a fresh cache
    (within a whole cold run, which compiles other parallel kernels too, 37 s against 40 s:
    the machine's load differed; docs/clouds.md, "A fresh checkout")."""
    n3 = 3 * N
    A = np.zeros((n_fil, n3, n3))
    W = np.empty((n_fil, n3, N - 1))
    G = np.empty((n_fil, N - 1, n3))
    for f in range(n_fil):
        M = self_mobility[f]
        column = np.empty(N)
        second_difference = np.empty(N - 2)
        r = np.ascontiguousarray(positions[f * N:(f + 1) * N])
        W[f] = times_constraint_transpose(M, r, 1, N, False)
        G[f] = constraint_jacobian(r, 1, N, False)
        for row in range(n3):
            A[f, row, row] = 1.0
        if h != 0.0:
            for row in range(n3):
                for c in range(3):
                    for k in range(N):
                        column[k] = M[row, 3 * k + c]
                    _apply_stiffness(column, second_difference, h * bending_scale, A[f, row],
                                     c)
    return A, W, G


@njit(cache=True)
def _factorise(A, W, G, identity):
    """``(A^-1, Y = A^-1 W, S^-1 = (G Y)^-1)`` per filament, serially (``filament_parts``;
    with ``identity``, ``A`` is taken as the identity and ``A^-1`` returned empty)."""
    n_fil, n3, nb = W.shape
    A_inverse = np.empty((0 if identity else n_fil, n3, n3))
    Y = np.empty((n_fil, n3, nb))
    S_inverse = np.empty((n_fil, nb, nb))
    for f in range(n_fil):
        if identity:
            Y[f] = W[f]
        else:
            A_inverse[f] = np.linalg.inv(A[f])
            Y[f] = A_inverse[f] @ W[f]
        S_inverse[f] = np.linalg.inv(G[f] @ Y[f])
    return A_inverse, Y, S_inverse


class FilamentPreconditioner:
    """``P^-1`` of the per-filament blocks ``[A_f, -W_f; G_f, 0]`` (``filament_blocks``).

    Factorised once through the Schur complement of the tensions: ``A_f^-1`` (``3N`` square;
    the identity when ``h = 0``) and ``S_f^-1 = (G_f A_f^-1 W_f)^-1`` (``N - 1`` square), 2.2 x
    cheaper than inverting the ``4N - 1`` block (measured, N = 30) at the same cost per
    ``apply``; the pinned multipliers (if any) pass through unchanged. With ``contacts``
    (``(first, second, normals, stiffness)`` of ``model.contacts.steric_contacts``) ``A_f`` is
    ``I + h M_ff (K + C_f)``, ``C_f`` the steric stiffness filament ``f`` sees alone.
    """

    def __init__(self, positions, h, bending_scale, n_fil, N, self_mobility, contacts=None):
        A, W, G = filament_parts(positions, h, bending_scale, n_fil, N, self_mobility)
        if contacts is not None and h != 0.0:
            # the steric stiffness each filament sees alone (``contact_filament_blocks``)
            filaments, blocks = contact_filament_blocks(*contacts, n_fil, N)
            for f, block in zip(filaments, blocks):
                A[f] += h * (self_mobility[f] @ block)
        self._factorised(A, W, G, h, n_fil, N)

    def _factorised(self, A, W, G, h, n_fil, N):
        """Keep the Schur factorisation of the blocks ``[A_f, -W_f; G_f, 0]``."""
        A_inverse, self.Y, self.S_inverse = _factorise(A, W, G, h == 0.0)
        self.A_inverse = None if h == 0.0 else A_inverse
        self.G = G
        self.n_fil, self.N = n_fil, N
        self.n3 = 3 * n_fil * N
        self.nb = n_fil * (N - 1)

    def apply(self, x):
        """``(u, lambda)`` with ``A u - W lambda = x_u``, ``G u = x_lambda`` per filament."""
        n_fil, N, n3, nb = self.n_fil, self.N, self.n3, self.nb
        r_u = x[:n3].reshape(n_fil, 3 * N, 1)
        r_lambda = x[n3:n3 + nb].reshape(n_fil, N - 1, 1)
        u0 = r_u if self.A_inverse is None else np.matmul(self.A_inverse, r_u)
        lam = np.matmul(self.S_inverse, r_lambda - np.matmul(self.G, u0))
        out = np.empty_like(x)
        out[:n3] = (u0 + np.matmul(self.Y, lam)).reshape(-1)
        out[n3:n3 + nb] = lam.reshape(-1)
        out[n3 + nb:] = x[n3 + nb:]
        return out


def gmres(apply_operator, b, apply_preconditioner, tol, restart=40, max_iterations=2000,
          x0=None, residual_of=None, reference=None, relaxed=None):
    """Solve ``A x = b`` by restarted, right-preconditioned GMRES(``restart``).

    Stops when the residual ``|b - A x|`` (2-norm) is at most ``tol |b|`` (``tol reference``
    when ``reference`` is given): right preconditioning makes the residual GMRES minimises (its
    Givens estimate) the true one, so a cycle that converges costs no further operator
    application; a cycle that does not recomputes the true residual before it restarts.
    ``residual_of(x) -> b - A x``, if given, computes residuals instead of ``b - apply_operator(x)``
    (then ``b`` may be ``None``): a caller that can form the residual in one operator-like
    application saves one. ``relaxed(x, rho) -> (A x, bound)``, if given, applies the operator
    inside a cycle with products relaxed for the current relative residual ``rho`` (module
    docstring), ``bound`` the 2-norm its error can have; the Givens residual then holds for the
    inexact Arnoldi relation only, so a cycle converges when it plus ``sum_j |y_j| bound_j``
    is within the tolerance, and the relative residual returned includes that sum (the true one
    is at most it). A cycle whose sum alone passes half the tolerance ends in a restart (its
    true residual at full accuracy). Returns ``(x, iterations, relative_residual)``; ``iterations``
    counts the Krylov vectors, the operator applications besides the one per restart. Raises
    ``np.linalg.LinAlgError`` when ``max_iterations`` pass without convergence or the iteration
    breaks down.
    """
    if residual_of is None:
        def residual_of(x):
            return b - apply_operator(x)
    b_norm = float(np.linalg.norm(b)) if reference is None else float(reference)
    if x0 is None:
        x = np.zeros(b.shape[0])
        residual = b.copy()
    else:
        x = np.array(x0, dtype=float)
        residual = residual_of(x)
    size = x.shape[0]
    if b_norm == 0.0:
        return x, 0, 0.0
    target = tol * b_norm
    iterations = 0
    beta = float(np.linalg.norm(residual))
    while True:
        if beta <= target:
            return x, iterations, beta / b_norm
        if iterations >= max_iterations:
            raise np.linalg.LinAlgError(
                f"GMRES did not converge in {iterations} iterations (relative residual "
                f"{beta / b_norm:.3g}, tolerance {tol:.3g})")
        m = restart
        V = np.empty((m + 1, size))
        H = np.zeros((m + 1, m))
        cs = np.zeros(m)
        sn = np.zeros(m)
        g = np.zeros(m + 1)
        g[0] = beta
        V[0] = residual / beta
        bounds = np.zeros(m)
        gap = 0.0
        k = 0
        for j in range(m):
            if relaxed is None:
                w = apply_operator(apply_preconditioner(V[j]))
            else:
                w, bounds[j] = relaxed(apply_preconditioner(V[j]), abs(g[j]) / b_norm)
            iterations += 1
            for i in range(j + 1):  # modified Gram-Schmidt
                H[i, j] = np.dot(w, V[i])
                w -= H[i, j] * V[i]
            H[j + 1, j] = np.linalg.norm(w)
            if not np.isfinite(H[j + 1, j]):
                raise np.linalg.LinAlgError("GMRES breakdown: non-finite Krylov vector")
            if H[j + 1, j] > 0.0:
                V[j + 1] = w / H[j + 1, j]
            for i in range(j):  # the earlier rotations on the new column
                hi = cs[i] * H[i, j] + sn[i] * H[i + 1, j]
                H[i + 1, j] = -sn[i] * H[i, j] + cs[i] * H[i + 1, j]
                H[i, j] = hi
            denominator = np.hypot(H[j, j], H[j + 1, j])
            if denominator == 0.0:
                raise np.linalg.LinAlgError("GMRES breakdown: singular Hessenberg matrix")
            cs[j] = H[j, j] / denominator
            sn[j] = H[j + 1, j] / denominator
            H[j, j] = denominator
            H[j + 1, j] = 0.0
            g[j + 1] = -sn[j] * g[j]
            g[j] = cs[j] * g[j]
            k = j + 1
            if relaxed is not None and abs(g[k]) <= target:
                gap = float(np.abs(_back_substitution(H, g, k)) @ bounds[:k])
                if abs(g[k]) + gap <= target or gap > 0.5 * target:
                    break  # converged, or only a true residual can tell
            elif abs(g[k]) <= target:  # (a lucky breakdown, H[j+1, j] = 0, lands here too)
                break
            if iterations >= max_iterations:
                break
        y = _back_substitution(H, g, k)
        x = x + apply_preconditioner(y @ V[:k])
        if relaxed is not None:
            gap = float(np.abs(y) @ bounds[:k])
        if abs(g[k]) + gap <= target:
            return x, iterations, (abs(g[k]) + gap) / b_norm
        residual = residual_of(x)
        beta = float(np.linalg.norm(residual))
        if not np.isfinite(beta):
            raise np.linalg.LinAlgError("GMRES breakdown: non-finite residual")


def _back_substitution(H, g, k):
    """``y`` of the rotated (upper triangular) ``k x k`` Hessenberg system ``H y = g``."""
    y = np.zeros(k)
    for i in range(k - 1, -1, -1):
        y[i] = (g[i] - np.dot(H[i, i + 1:k], y[i + 1:])) / H[i, i]
    return y


class SaddlePointOperator:
    """``x = (u, lambda) -> (u + M (h K u + h C u - G^T lambda), G u)`` at ``positions``
    (flattened); ``C`` the steric stiffness of ``contacts`` (``(first, second, normals,
    stiffness)``, ``model.contacts.steric_contacts``), if any."""

    def __init__(self, positions, h, bending_scale, filaments, apply_mobility, contacts=None):
        n_fil, N, _, pin_separation = filaments
        self.t = unit_bond_vectors(positions, n_fil, N)
        self.h = h
        self.scale = h * bending_scale
        self.contacts = contacts if h != 0.0 else None
        self.n_fil, self.N, self.pin = n_fil, N, pin_separation
        self.n3 = 3 * n_fil * N
        self.apply_mobility = apply_mobility
        self.products = 0
        #: wall time inside the mobility products, s (the run's ``product_seconds``)
        self.product_seconds = 0.0

    def mobility(self, force, apply_mobility=None):
        self.products += 1
        start = wallclock.perf_counter()
        out = np.asarray((apply_mobility or self.apply_mobility)(force.reshape(-1, 3)),
                         dtype=float).reshape(-1)
        self.product_seconds += wallclock.perf_counter() - start
        return out

    def force(self, x):
        """``h K u + h C u - G^T lambda``: the force the operator's mobility product acts on."""
        u, lam = x[:self.n3], x[self.n3:]
        force = -constraint_transpose_times(self.t, lam, self.n_fil, self.N, self.pin)
        if self.scale != 0.0:
            force += stiffness_times(u, self.scale, self.n_fil, self.N)
        if self.contacts is not None:
            first, second, normals, stiffness = self.contacts
            force += contact_stiffness_times(first, second, normals, self.h * stiffness, u)
        return force

    def __call__(self, x, apply_mobility=None):
        n3 = self.n3
        out = np.empty_like(x)
        out[:n3] = x[:n3] + self.mobility(self.force(x), apply_mobility)
        out[n3:] = constraint_times(self.t, x[:n3], self.n_fil, self.N, self.pin)
        return out

    def residual(self, x, force):
        """``b - A x`` with ``b = (M force, 0)``, in ONE mobility product (of ``force - ...``)."""
        n3 = self.n3
        out = np.empty_like(x)
        out[:n3] = self.mobility(force - self.force(x)) - x[:n3]
        out[n3:] = -constraint_times(self.t, x[:n3], self.n_fil, self.N, self.pin)
        return out


def krylov_constrained_velocity(r_star, psi, h, external, filaments, hydrodynamics, tol,
                                x0=None, contacts=None, **gmres_options):
    """``constrained_velocity`` (same arguments, same results to ``tol``) matrix-free.

    ``filaments``: the chain record ``Filaments(n_fil, N, bending_scale, pin_separation)``;
    ``hydrodynamics``: the mobility (``model.hydrodynamics``): its ``apply(r_star)`` is
    ``M(r_star)`` applied to a force, its ``self_blocks`` the preconditioner's ``M_ff``.
    ``tol`` bounds the residual relative to ``|M f|``, or, given a starting guess ``x0``
    (``(u flattened, tensions)``, e.g. extrapolated from earlier steps), relative to the
    guess's ``|u|``: with a guess the right-hand side ``M f`` is never formed, the first
    residual ``(M (f - h K u0 - h C u0 + G^T lambda0) - u0, -G u0)`` costs one product, and a
    guess already within ``tol`` costs nothing more. ``preconditioner``: a
    ``FilamentPreconditioner`` to use instead of building one at ``(r_star, h)`` (one built at
    a nearby state and step still converges to ``tol``, in more iterations). ``relax`` (default
    True): relax the late products where the hydrodynamics has cheaper loose ones (module
    docstring; ``info["relaxed_products"]`` counts them). ``contacts``
    (``(first, second, normals, stiffness)``, ``model.contacts.steric_contacts``): the steric
    stiffness ``C`` taken implicitly, as ``constrained_velocity``'s ``contact_matrix``. Returns
    ``(u (n, 3), tensions, info)``, ``info`` a dict with ``iterations``, ``products`` (mobility
    products: one per iteration, one for the right-hand side or the guess's residual, one per
    restart), ``residual`` (relative), ``reference`` (the norm it is relative to),
    ``product_seconds`` (wall time inside the products) and ``preconditioner_seconds`` (wall
    time building and applying the preconditioner), s.
    """
    n_fil, N, bending_scale, pin_separation = filaments
    restart = gmres_options.pop("restart", 40)
    max_iterations = gmres_options.pop("max_iterations", 2000)
    preconditioner = gmres_options.pop("preconditioner", None)
    relax = gmres_options.pop("relax", True)
    if gmres_options:
        raise TypeError(f"unknown options {sorted(gmres_options)}")
    n = n_fil * N
    n3 = 3 * n
    r_star = np.ascontiguousarray(r_star, dtype=float)
    operator = SaddlePointOperator(r_star, h, bending_scale, filaments,
                                   hydrodynamics.apply(r_star), contacts)
    force = _force_on_manifold(np.ascontiguousarray(psi, dtype=float), bending_scale,
                               np.ascontiguousarray(external, dtype=float), n_fil, N)
    size = n3 + constraint_count(n_fil, N, pin_separation)
    start = wallclock.perf_counter()
    if preconditioner is None:
        preconditioner = FilamentPreconditioner(
            r_star, h, bending_scale, n_fil, N, hydrodynamics.self_blocks(r_star, n_fil, N),
            contacts)
    timed = _TimedPreconditioner(preconditioner, wallclock.perf_counter() - start)
    reference = 0.0 if x0 is None else float(np.linalg.norm(x0[:n3]))
    relaxed = (RelaxedProducts.of(hydrodynamics, r_star, operator, tol) if relax else None)
    try:
        if reference == 0.0:  # cold: the right-hand side M f, and the tolerance relative to it
            b = np.zeros(size)
            b[:n3] = operator.mobility(force)
            reference = float(np.linalg.norm(b))
            x, iterations, residual = gmres(operator, b, timed.apply, tol, restart,
                                            max_iterations, relaxed=relaxed)
        else:
            x, iterations, residual = gmres(operator, None, timed.apply, tol, restart,
                                            max_iterations, x0=x0, reference=reference,
                                            residual_of=lambda x: operator.residual(x, force),
                                            relaxed=relaxed)
    except np.linalg.LinAlgError as error:
        # what the failed solve cost, for the run's counters (``error.info``; its iterations
        # at most: the restarts' residuals are products too)
        error.info = {"iterations": operator.products - 1, "products": operator.products,
                      "residual": float("nan"), "reference": reference,
                      "product_seconds": operator.product_seconds,
                      "preconditioner_seconds": timed.seconds}
        raise
    info = {"iterations": iterations, "products": operator.products, "residual": residual,
            "reference": reference, "product_seconds": operator.product_seconds,
            "preconditioner_seconds": timed.seconds,
            "relaxed_products": 0 if relaxed is None else relaxed.relaxed}
    return x[:n3].reshape((n, 3)), x[n3:], info


class RelaxedProducts:
    """The operator applied with products relaxed for the residual reached (``gmres``'s
    ``relaxed``; module docstring): at relative residual ``rho`` a product is asked for
    ``RELAXATION_SAFETY tol / rho`` (never finer than the fluid's own accuracy, at most
    ``RELAXED_ACCURACY``), rounded down to a decade above the fluid's own so that only a few
    product set-ups (spectral Ewald plans) recur. ``bound`` is that accuracy times the
    product's norm (0 where the product is as accurate as the unrelaxed one).

    ``of(hydrodynamics, positions, operator, tol)`` is ``None`` where no looser product is
    cheaper (the direct sum, or an FMM already at ``RELAXED_ACCURACY``)."""

    def __init__(self, hydrodynamics, positions, operator, tol, own):
        self.hydrodynamics = hydrodynamics
        self.positions = positions
        self.operator = operator
        self.tol = float(tol)
        self.own = float(own)
        self._applies = {}
        #: products taken at a looser accuracy than the fluid's own
        self.relaxed = 0

    @classmethod
    def of(cls, hydrodynamics, positions, operator, tol):
        if not hasattr(hydrodynamics, "at_accuracy"):
            return None
        n = positions.shape[0]
        own = hydrodynamics.product_accuracy(n)
        loosest = hydrodynamics.at_accuracy(RELAXED_ACCURACY).product_accuracy(n)
        if own <= 0.0 or loosest <= own:
            return None
        return cls(hydrodynamics, positions, operator, tol, own)

    def accuracy(self, rho: float) -> float:
        """The relative accuracy a product may have at relative residual ``rho``."""
        wanted = min(RELAXED_ACCURACY, RELAXATION_SAFETY * self.tol / max(rho, 1e-300))
        if wanted < 10.0 * self.own:
            return self.own
        return min(RELAXED_ACCURACY, self.own * 10.0 ** np.floor(np.log10(wanted / self.own)))

    def __call__(self, x, rho):
        eps = self.accuracy(rho)
        if eps <= self.own:
            return self.operator(x), 0.0
        if eps not in self._applies:
            self._applies[eps] = self.hydrodynamics.at_accuracy(eps).apply(self.positions)
        self.relaxed += 1
        out = self.operator(x, self._applies[eps])
        n3 = self.operator.n3
        return out, eps * float(np.linalg.norm(out[:n3] - x[:n3]))  # (|M F| of the product)


class _TimedPreconditioner:
    """A preconditioner's ``apply`` that adds its wall time to ``seconds`` (which starts at the
    time its factorisation took)."""

    def __init__(self, preconditioner, seconds=0.0):
        self.preconditioner = preconditioner
        self.seconds = float(seconds)

    def apply(self, x):
        start = wallclock.perf_counter()
        out = self.preconditioner.apply(x)
        self.seconds += wallclock.perf_counter() - start
        return out


def krylov_instantaneous_velocity(positions, external, filaments, hydrodynamics, tol,
                                  **options):
    """The ``h = 0`` case: the exact instantaneous velocity of a state, matrix-free."""
    return krylov_constrained_velocity(positions, positions, 0.0, external, filaments,
                                       hydrodynamics, tol, **options)


def direct_mobility(positions, gamma0, a, kind):
    """``apply_mobility`` of ``positions`` by the serial direct sum ``mobility_times``."""
    positions = np.ascontiguousarray(positions, dtype=float)

    def apply(forces):
        out = np.empty((positions.shape[0], 3))
        mobility_times(positions, np.ascontiguousarray(forces, dtype=float), gamma0, a, kind,
                       out)
        return out

    return apply
