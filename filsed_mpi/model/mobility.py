"""Bead mobility tensors (docs/model.md §2): free draining, Oseen, Rotne-Prager-Yamakawa.

The mobility ``M`` maps the non-friction forces on all beads to their velocities, ``v = M F``,
as a dense ``(3n, 3n)`` matrix with bead ``i``'s Cartesian components at rows ``3i .. 3i+2``.
Self terms are ``I / gamma0``; pair terms are

- ``"none"``  : zero (free draining);
- ``"oseen"`` : ``(1 / (8 pi eta r)) (I + e e)``, with ``eta = gamma0 / (6 pi a)`` this is
  ``(3 a / (4 gamma0 r)) (I + e e)``, docs/model.md §2 (not positive definite);
- ``"rpy"``   : ``(3 a / (4 gamma0 r)) [(1 + 2a^2/(3r^2)) I + (1 - 2a^2/r^2) e e]`` for
  ``r >= 2a`` and the overlap form ``(1/gamma0) [(1 - 9r/(32a)) I + (3r/(32a)) e e]`` below,
  positive definite at every distance (Rotne & Prager 1969, Yamakawa 1970).

Only pairs that exist are computed: one filament has no inter-filament blocks to fill.
"""
import numpy as np
from numba import njit, prange

MOBILITY_KINDS = {"none": 0, "oseen": 1, "rpy": 2}
FREE_DRAINING, OSEEN, RPY = 0, 1, 2


@njit(cache=True, inline="always")
def rpy_far(c, a2r2):
    """The one RPY far form (``r >= 2a``): ``(c (1 + 2a^2/(3r^2)), c (1 - 2a^2/r^2))``, the
    identity and unit-dyad coefficients, from ``c = 3a / (4 gamma0 r)`` and ``a2r2 = a^2/r^2``
    (each caller computes those two its own way; the direct sums of ``model.summation`` divide
    the dyad by ``r^2`` after)."""
    return c * (1.0 + 2.0 * a2r2 / 3.0), c * (1.0 - 2.0 * a2r2)


@njit(cache=True, inline="always")
def rpy_overlap_identity(r, a, gamma0):
    """The identity coefficient ``(1 - 9r/(32a)) / gamma0`` of the RPY overlap form (r < 2a)."""
    return (1.0 - 9.0 * r / (32.0 * a)) / gamma0


@njit(cache=True, inline="always")
def _pair_coefficients(r, gamma0, a, kind):
    """``(c_identity, c_dyad)`` of the pair block ``c_identity I + c_dyad e e`` at distance r."""
    if kind == OSEEN:
        c_identity = 0.75 * a / (gamma0 * r)
        return c_identity, c_identity
    if r >= 2.0 * a:
        return rpy_far(0.75 * a / (gamma0 * r), a * a / (r * r))
    return rpy_overlap_identity(r, a, gamma0), (3.0 * r / (32.0 * a)) / gamma0


@njit(cache=True, inline="always")
def _pair_block(positions, i, j, gamma0, a, kind):
    """``(c_identity, c_dyad, ex, ey, ez)`` of beads ``i`` and ``j``: the pair block
    ``c_identity I + c_dyad e e`` and its unit separation ``e`` (the pair loop of
    ``mobility_matrix`` and ``mobility_times``)."""
    dx = positions[i, 0] - positions[j, 0]
    dy = positions[i, 1] - positions[j, 1]
    dz = positions[i, 2] - positions[j, 2]
    r = np.sqrt(dx * dx + dy * dy + dz * dz)
    c_identity, c_dyad = _pair_coefficients(r, gamma0, a, kind)
    return c_identity, c_dyad, dx / r, dy / r, dz / r


@njit(cache=True, inline="always")
def _set_pair_block(out, i, j, c_identity, c_dyad, ex, ey, ez):
    """Write the symmetric 3x3 pair block ``c_identity I + c_dyad e e`` at (i, j) and (j, i)."""
    xx = c_identity + c_dyad * ex * ex
    yy = c_identity + c_dyad * ey * ey
    zz = c_identity + c_dyad * ez * ez
    xy = c_dyad * ex * ey
    xz = c_dyad * ex * ez
    yz = c_dyad * ey * ez
    bi = 3 * i
    bj = 3 * j
    out[bi, bj] = xx
    out[bi, bj + 1] = xy
    out[bi, bj + 2] = xz
    out[bi + 1, bj] = xy
    out[bi + 1, bj + 1] = yy
    out[bi + 1, bj + 2] = yz
    out[bi + 2, bj] = xz
    out[bi + 2, bj + 1] = yz
    out[bi + 2, bj + 2] = zz
    out[bj, bi] = xx
    out[bj, bi + 1] = xy
    out[bj, bi + 2] = xz
    out[bj + 1, bi] = xy
    out[bj + 1, bi + 1] = yy
    out[bj + 1, bi + 2] = yz
    out[bj + 2, bi] = xz
    out[bj + 2, bi + 1] = yz
    out[bj + 2, bi + 2] = zz


@njit(cache=True)
def mobility_matrix(positions, gamma0, a, kind, out):
    """Fill ``out`` (shape ``(3n, 3n)``) with the mobility of beads at ``positions`` ``(n, 3)``.

    ``kind`` is one of ``FREE_DRAINING``, ``OSEEN``, ``RPY``. Units: velocity per force.
    Returns nothing: handing a cached kernel's argument array back to Python failed here
    (numba 0.68 "NRT_adapt_ndarray_to_python: descr is NULL"); ``mobility`` wraps it.
    """
    n = positions.shape[0]
    out[:, :] = 0.0
    self_mobility = 1.0 / gamma0
    for i in range(3 * n):
        out[i, i] = self_mobility
    if kind == FREE_DRAINING:
        return
    for i in range(n):
        for j in range(i + 1, n):
            c_identity, c_dyad, ex, ey, ez = _pair_block(positions, i, j, gamma0, a, kind)
            _set_pair_block(out, i, j, c_identity, c_dyad, ex, ey, ez)


def mobility(positions, gamma0, a, kind):
    """The dense mobility matrix ``(3n, 3n)`` of ``positions`` (a new array)."""
    positions = np.ascontiguousarray(positions, dtype=float)
    out = np.empty((3 * len(positions), 3 * len(positions)))
    mobility_matrix(positions, gamma0, a, kind, out)
    return out


def mobility_matrix_reference(positions, gamma0, a, kind):
    """Plain-numpy mobility, written pair by pair from the formulas in the module docstring."""
    positions = np.asarray(positions, dtype=float)
    n = len(positions)
    M = np.eye(3 * n) / gamma0
    if kind == FREE_DRAINING:
        return M
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            d = positions[i] - positions[j]
            r = np.linalg.norm(d)
            ee = np.outer(d, d) / r**2
            if kind == OSEEN:
                block = (1.0 / (8 * np.pi * (gamma0 / (6 * np.pi * a)) * r)) * (np.eye(3) + ee)
            elif r >= 2 * a:
                eta = gamma0 / (6 * np.pi * a)
                block = (1.0 / (8 * np.pi * eta * r)) * (
                    (1 + 2 * a**2 / (3 * r**2)) * np.eye(3) + (1 - 2 * a**2 / r**2) * ee)
            else:
                block = ((1 - 9 * r / (32 * a)) * np.eye(3) + (3 * r / (32 * a)) * ee) / gamma0
            M[3 * i:3 * i + 3, 3 * j:3 * j + 3] = block
    return M


@njit(cache=True)
def mobility_times(positions, forces, gamma0, a, kind, out):
    """``out = M forces`` without forming ``M`` (``(n, 3)`` arrays); the O(n^2) floor of any
    hydrodynamic step, used by the benchmarks. Returns nothing (see ``mobility_matrix``)."""
    n = positions.shape[0]
    for i in range(n):
        for c in range(3):
            out[i, c] = forces[i, c] / gamma0
    if kind == FREE_DRAINING:
        return
    for i in range(n):
        for j in range(i + 1, n):
            c_identity, c_dyad, ex, ey, ez = _pair_block(positions, i, j, gamma0, a, kind)
            ej_f = ex * forces[j, 0] + ey * forces[j, 1] + ez * forces[j, 2]
            ei_f = ex * forces[i, 0] + ey * forces[i, 1] + ez * forces[i, 2]
            out[i, 0] += c_identity * forces[j, 0] + c_dyad * ex * ej_f
            out[i, 1] += c_identity * forces[j, 1] + c_dyad * ey * ej_f
            out[i, 2] += c_identity * forces[j, 2] + c_dyad * ez * ej_f
            out[j, 0] += c_identity * forces[i, 0] + c_dyad * ex * ei_f
            out[j, 1] += c_identity * forces[i, 1] + c_dyad * ey * ei_f
            out[j, 2] += c_identity * forces[i, 2] + c_dyad * ez * ei_f


@njit(cache=True, parallel=True)
def self_mobility_blocks(positions, n_fil, N, gamma0, a, kind):
    """The diagonal blocks ``M_ff`` ``(n_fil, 3N, 3N)`` of the mobility: filament ``f``'s
    beads alone (``mobility_matrix`` of its ``N`` positions), parallel over filaments."""
    blocks = np.empty((n_fil, 3 * N, 3 * N))
    for f in prange(n_fil):
        mobility_matrix(np.ascontiguousarray(positions[f * N:(f + 1) * N]), gamma0, a, kind,
                        blocks[f])
    return blocks


@njit(cache=True)
def self_mobility_blocks_serial(positions, n_fil, N, gamma0, a, kind):
    """``self_mobility_blocks`` on the calling thread (the same blocks bit for bit: the same
    ``mobility_matrix`` per filament). For small systems: a ``prange`` wakes numba's worker
    threads, which on a busy core cost 3-9 ms a call (measured for one 5-bead filament,
    against ~1 us of work); ``hydrodynamics.FreeSpace.self_blocks`` chooses."""
    blocks = np.empty((n_fil, 3 * N, 3 * N))
    for f in range(n_fil):
        mobility_matrix(np.ascontiguousarray(positions[f * N:(f + 1) * N]), gamma0, a, kind,
                        blocks[f])
    return blocks


@njit(cache=True)
def record_matrix(positions, record, out):
    """``mobility_matrix`` with its physics as one record ``(gamma0, a, kind)``
    (``Hydrodynamics.record``): the form numba kernels that need ``M`` at new positions take."""
    mobility_matrix(positions, record[0], record[1], record[2], out)
