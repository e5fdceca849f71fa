"""Contact between beads (docs/model.md §2): the model has no excluded volume of its own.

Two beads overlap when their centres come closer than ``2a`` and they are not bonded neighbours
(beads ``i`` and ``i+1`` of one filament sit at exactly ``b = 2a``). The solver checks this
after every step, so an overlap is always detected and reported, never silent. By default the
first contact ends the run (``collide``); with ``contact = "repel"`` a short-ranged steric
repulsion (``steric_force``, a harmonic soft core, zero beyond ``2a``) keeps beads apart and
the run goes on.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def closest_nonbonded_pair(positions, n_fil, N):
    """``(distance, i, j)`` of the closest pair of beads that are not bonded neighbours.

    Counts pairs on one filament with ``|i - j| >= 2`` and all pairs on different filaments.
    Returns ``(inf, -1, -1)`` when there is no such pair.
    """
    n = n_fil * N
    best = np.inf
    best_i = -1
    best_j = -1
    for i in range(n):
        fi = i // N
        for j in range(i + 1, n):
            if j == i + 1 and j // N == fi:
                continue
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
                best_i = i
                best_j = j
    return np.sqrt(best), best_i, best_j


@njit(cache=True)
def closest_interfilament_distance(positions, N):
    """Smallest centre-to-centre distance between a bead of filament 1 and one of filament 2."""
    best = np.inf
    for i in range(N):
        for j in range(N, 2 * N):
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
    return np.sqrt(best)


@njit(cache=True)
def steric_energy(positions, n_fil, N, a, stiffness):
    """Soft-core repulsion between non-bonded beads: ``U(r) = (k/2) (2a - r)^2`` for ``r < 2a``.

    Zero, with zero force, from contact on (so nothing changes while beads stay apart); the
    force grows linearly with the overlap. Harmonic rather than Lennard-Jones because its
    stiffness ``k`` is bounded, which keeps the explicitly treated repulsion from dictating
    tiny steps.
    """
    n = n_fil * N
    contact = 2.0 * a
    energy = 0.0
    for i in range(n):
        fi = i // N
        for j in range(i + 1, n):
            if j == i + 1 and j // N == fi:
                continue
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r < contact:
                energy += 0.5 * stiffness * (contact - r) ** 2
    return energy


@njit(cache=True)
def steric_force(positions, n_fil, N, a, stiffness, out):
    """Add ``-grad steric_energy`` to ``out`` ``(n, 3)``; returns ``out``."""
    n = n_fil * N
    contact = 2.0 * a
    for i in range(n):
        fi = i // N
        for j in range(i + 1, n):
            if j == i + 1 and j // N == fi:
                continue
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            dz = positions[i, 2] - positions[j, 2]
            r = np.sqrt(dx * dx + dy * dy + dz * dz)
            if r < contact:
                scale = stiffness * (contact - r) / r
                out[i, 0] += scale * dx
                out[i, 1] += scale * dy
                out[i, 2] += scale * dz
                out[j, 0] -= scale * dx
                out[j, 1] -= scale * dy
                out[j, 2] -= scale * dz
    return out
