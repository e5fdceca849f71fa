"""The RPY mobility in a triply periodic box (docs/numerics.md, "Periodic RPY"): a
Hasimoto-Beenakker Ewald split, the far field by spectral Ewald on ``finufft``.

The box is rectangular, ``box = (Lx, Ly, Lz)``, volume ``V``; the mean flow is zero (the
``k = 0`` mode left out: velocities relative to zero volume flux). Units are the package's: bead
friction ``gamma0 = 6 pi eta a``, radius ``a``; ``M`` maps forces to velocities.

The split (Beenakker, J. Chem. Phys. 85, 1581, 1986), with a Gaussian parameter ``xi``. The RPY
far form is ``(1 + a^2/3 lap) O`` (``O`` the Oseen tensor); in Fourier space
``(1 - a^2 k^2/3) (I - k k^T/k^2) / (eta k^2)``. Multiplying that by
``H(k) = (1 + k^2/4xi^2 + k^4/8xi^4) exp(-k^2/4xi^2)`` gives the wave-space part,

    M_wave = (1/V) sum_{k != 0} (a - a^3 k^2/3) H(k) (6 pi/k^2) (I - k k^T/k^2) e^{i k.r} / gamma0,

``k = 2 pi (m_x/Lx, m_y/Ly, m_z/Lz)``; its inverse transform in free space is the smooth tensor
``A_w(r) I + B_w(r) e e`` (``wave_free``: erf and Gaussian terms, derived symbolically and
checked against its ``xi -> oo`` limit, the RPY far form), with
``A_w(0) = (6 xi a/sqrt(pi) - 40 xi^3 a^3/(3 sqrt(pi)))/gamma0``. The real-space part is the
exact remainder ``M_RPY(r) - M_wave_free(r)`` summed over images: for ``r >= 2a`` Beenakker's
``erfc`` form, for overlapping pairs ``r < 2a`` the RPY overlap form minus ``M_wave_free``; the
self term is ``(1 - 6 xi a/sqrt(pi) + 40 xi^3 a^3/(3 sqrt(pi)))/gamma0``. The sum is independent
of ``xi`` and equals the periodic RPY tensor, whose Fourier kernel
``(sin(ka)/(ka))^2 (I - k k^T/k^2)/(eta k^2)`` is positive: ``M`` is SPD.

Two evaluations:

- ``periodic_matrix(positions, box, gamma0, a, xi=None)``: the dense ``(3n, 3n)`` matrix by a plain
  Beenakker sum (all images within the real-space cut-off, an explicit k-sum), to ~1e-13: the
  reference, the small-system matrix and (``periodic_self_blocks``) the preconditioner's blocks.
- ``periodic_product(positions, forces, box, gamma0, a, tol)``: ``M F`` in ``O(n log n)``: the
  real-space part in numba over cell-list neighbours (minimum image, ``prange`` over targets), the
  wave part by three type-1 NUFFTs (forces to Fourier modes), the kernel, three type-2 NUFFTs.

The rule (``ewald_parameters``) from the requested relative tolerance ``tol``: with
``s = sqrt(-ln(tol/MARGIN))``, ``MARGIN = 1000``,

- real-space cut-off ``r_c = min(r_K, min(L)/2)``, ``r_K`` the radius holding ``NEIGHBOURS``
  (= 150) beads on average at the mean bead density (the FFT grid sets the cost, so the near field
  gets a wide cut-off); the minimum image needs ``r_c <= min(L)/2``;
- ``xi = s / r_c`` (real-space truncation ``~exp(-xi^2 r_c^2) = tol/1000``);
- ``k_max = 2 xi s`` (wave-space truncation ``~exp(-k_max^2/4xi^2) = tol/1000``) and
  ``N_d >= k_max L_d/pi + 2`` modes per axis (even, so ``|m| <= k_max L_d/(2 pi)`` is held);
- finufft precision ``tol/10``.

The margin covers the polynomial prefactors of the tails and the many terms near the cut-offs
(measured: 100 left errors up to 1.4 tol at 1e-6, 1000 gives 0.03-0.25 tol); the measured
relative errors are in docs/numerics.md. ``finufft`` (extra ``periodic``) is imported lazily:
``model/`` runs on numpy and numba alone, the dense sum needs no finufft.
"""
import math

import numpy as np
from numba import njit, prange

from .mobility import rpy_overlap_identity

#: Mean number of beads inside the real-space cut-off the rule aims at (module docstring).
NEIGHBOURS = 150
#: The truncation margin of the rule: real- and wave-space tails at ``tol / MARGIN``.
MARGIN = 1000.0
#: Relative accuracy of the dense reference sum (``periodic_matrix``).
DENSE_TOL = 1e-15
#: Relative accuracy (of the largest entry) of the preconditioner's self blocks
#: (``periodic_self_blocks``), far below what a preconditioner needs; their smallest eigenvalue
#: is 0.1 of the largest entry (they stay SPD).
BLOCK_TOL = 1e-3
#: The blocks' truncation at ``BLOCK_TOL / BLOCK_MARGIN`` (the tails' polynomial prefactors:
#: measured, the plain ``exp(-s^2) = tol`` left errors of 5-11 tol).
BLOCK_MARGIN = 30.0
#: Cells of the near field's list per cut-off length (each target scans ``(2 SUBCELLS + 1)^3``
#: cells, ``(2 + 1/SUBCELLS)^3 rc^3``: 27, 15.6, 12.7 for 1, 2, 3; at 30 000 beads the near
#: field took 1.09, 0.57, 0.42 s).
SUBCELLS = 3
#: Below ``xi r`` = this, ``wave_free`` uses its Taylor series (the closed form cancels).
SERIES_BELOW = 0.02

FINUFFT_MISSING = ("the periodic product needs the optional package finufft "
                   "(pip install 'filsed_mpi[periodic]', i.e. finufft>=2.2)")
SQRT_PI = math.sqrt(math.pi)


class PeriodicUnavailable(RuntimeError):
    """The finufft product was asked for and ``finufft`` does not import (one line)."""


def _finufft():
    # Lazily, like fmm3dpy in model/summation.py (tests/test_layout.py).
    try:
        import finufft
    except ImportError as error:
        raise PeriodicUnavailable(FINUFFT_MISSING) from error
    return finufft


def finufft_available() -> bool:
    """Whether ``finufft`` imports here."""
    try:
        _finufft()
    except PeriodicUnavailable:
        return False
    return True


@njit(cache=True, inline="always")
def wave_free(r, a, xi):
    """``(A_w, B_w) * gamma0``: the free-space inverse transform of the wave-space kernel,
    ``M_wave_free(r) = (A_w I + B_w e e)``, a smooth tensor (module docstring)."""
    x = xi * r
    if x < SERIES_BELOW:
        a2x2 = a * a * xi * xi
        r2 = r * r
        c = a * xi / SQRT_PI
        p2 = xi * xi * (21.0 * a2x2 - 5.0)
        p4 = xi ** 4 * (40.0 * a2x2 - 7.0)
        p6 = xi ** 6 * (385.0 * a2x2 - 54.0)
        A = c * (-2.0 * (20.0 * a2x2 - 9.0) / 3.0 + r2 * (8.0 * p2 / 5.0
                 + r2 * (-27.0 * p4 / 35.0 + r2 * 8.0 * p6 / 189.0)))
        B = c * r2 * (-4.0 * p2 / 5.0 + r2 * (18.0 * p4 / 35.0 - r2 * 2.0 * p6 / 63.0))
        return A, B
    r2 = r * r
    a2 = a * a
    x2 = x * x
    g = math.exp(-x2) / SQRT_PI
    e = math.erf(x)
    pre = a / (4.0 * r2 * r)
    A = pre * ((3.0 * r2 + 2.0 * a2) * e
               + g * (r2 * x * (18.0 - 12.0 * x2)
                      + a2 * x * (-4.0 + x2 * (-56.0 + x2 * (80.0 - 16.0 * x2)))))
    B = pre * ((3.0 * r2 - 6.0 * a2) * e
               + g * (r2 * x * (12.0 * x2 - 6.0)
                      + a2 * x * (12.0 + x2 * (8.0 + x2 * (-64.0 + 16.0 * x2)))))
    return A, B


@njit(cache=True, inline="always")
def real_coefficients(r, gamma0, a, xi):
    """``(c_identity, c_dyad)`` of the real-space remainder ``M_RPY(r) - M_wave_free(r)`` of a
    pair at distance ``r > 0``: Beenakker's erfc form for ``r >= 2a``, the RPY overlap form
    minus ``M_wave_free`` for overlapping beads."""
    if r >= 2.0 * a:
        r2 = r * r
        a2 = a * a
        x = xi * r
        x2 = x * x
        g = math.exp(-x2) / SQRT_PI
        ec = math.erfc(x)
        pre = a / (4.0 * gamma0 * r2 * r)
        c_identity = pre * ((3.0 * r2 + 2.0 * a2) * ec
                            - g * (r2 * x * (18.0 - 12.0 * x2)
                                   + a2 * x * (-4.0 + x2 * (-56.0 + x2 * (80.0 - 16.0 * x2)))))
        c_dyad = pre * ((3.0 * r2 - 6.0 * a2) * ec
                        - g * (r2 * x * (12.0 * x2 - 6.0)
                               + a2 * x * (12.0 + x2 * (8.0 + x2 * (-64.0 + 16.0 * x2)))))
        return c_identity, c_dyad
    A, B = wave_free(r, a, xi)
    return (rpy_overlap_identity(r, a, gamma0) - A / gamma0,
            (3.0 * r / (32.0 * a)) / gamma0 - B / gamma0)


@njit(cache=True, inline="always")
def self_coefficient(gamma0, a, xi):
    """The self term ``(1 - 6 xi a/sqrt(pi) + 40 xi^3 a^3/(3 sqrt(pi)))/gamma0``."""
    xa = xi * a
    return (1.0 - 6.0 * xa / SQRT_PI + 40.0 * xa ** 3 / (3.0 * SQRT_PI)) / gamma0


@njit(cache=True)
def _dense_real(positions, box, gamma0, a, xi, rc, images, out):
    """``out += `` the real-space part over all images ``|n_d| <= images[d]`` within ``rc``
    (the self term included). Returns nothing (see ``mobility.mobility_matrix``)."""
    n = positions.shape[0]
    s = self_coefficient(gamma0, a, xi)
    for i in range(n):
        for c in range(3):
            out[3 * i + c, 3 * i + c] += s
    for i in range(n):
        for j in range(i, n):
            for nx in range(-images[0], images[0] + 1):
                for ny in range(-images[1], images[1] + 1):
                    for nz in range(-images[2], images[2] + 1):
                        if i == j and nx == 0 and ny == 0 and nz == 0:
                            continue
                        dx = positions[i, 0] - positions[j, 0] + nx * box[0]
                        dy = positions[i, 1] - positions[j, 1] + ny * box[1]
                        dz = positions[i, 2] - positions[j, 2] + nz * box[2]
                        r = math.sqrt(dx * dx + dy * dy + dz * dz)
                        if r >= rc:
                            continue
                        if r == 0.0:
                            ci = (rpy_overlap_identity(0.0, a, gamma0)
                                  - wave_free(0.0, a, xi)[0] / gamma0)
                            for c in range(3):
                                out[3 * i + c, 3 * j + c] += ci
                                if i != j:
                                    out[3 * j + c, 3 * i + c] += ci
                            continue
                        ci, cd = real_coefficients(r, gamma0, a, xi)
                        e = (dx / r, dy / r, dz / r)
                        for p in range(3):
                            for q in range(3):
                                v = cd * e[p] * e[q]
                                if p == q:
                                    v += ci
                                if i == j:  # each image n != 0 once
                                    out[3 * i + p, 3 * i + q] += v
                                else:
                                    out[3 * i + p, 3 * j + q] += v
                                    out[3 * j + q, 3 * i + p] += v


def _box(box):
    box = np.asarray(box, dtype=float).reshape(3)
    return box


def wave_vectors(box, k_max):
    """All wave vectors ``k != 0`` of the box with ``|k| < k_max``, ``(K, 3)``."""
    box = _box(box)
    m = [np.arange(-int(np.ceil(k_max * L / (2 * np.pi))), int(np.ceil(k_max * L / (2 * np.pi))) + 1)
         for L in box]
    grid = np.stack(np.meshgrid(*m, indexing="ij"), axis=-1).reshape(-1, 3)
    k = 2 * np.pi * grid / box
    k2 = np.einsum("kd,kd->k", k, k)
    keep = (k2 > 0) & (k2 < k_max ** 2)
    return k[keep]


def wave_weights(k2, box, gamma0, a, xi):
    """``(a - a^3 k^2/3) (1 + k^2/4xi^2 + k^4/8xi^4) exp(-k^2/4xi^2) (6 pi/k^2) / (V gamma0)``:
    the scalar of the wave-space kernel (times ``I - k k^T/k^2``), at ``k^2 > 0``."""
    q = k2 / (4 * xi ** 2)
    return ((a - a ** 3 * k2 / 3) * (1 + q + 2 * q ** 2) * np.exp(-q) * 6 * np.pi / k2
            / (np.prod(_box(box)) * gamma0))


def dense_xi(box) -> float:
    """The dense sum's ``xi``: ``sqrt(pi)/V^(1/3)``, balancing images against k-vectors."""
    return float(np.sqrt(np.pi) / np.prod(_box(box)) ** (1 / 3))


def periodic_matrix(positions, box, gamma0, a, xi=None) -> np.ndarray:
    """The dense periodic RPY mobility ``(3n, 3n)`` by a plain Beenakker sum (module docstring):
    every image within ``r_c = s/xi`` and every ``k`` with ``|k| < 2 s xi``,
    ``s = sqrt(-ln DENSE_TOL)``; ``xi`` by default ``dense_xi(box)``. Symmetrised (the two
    halves agree to round-off)."""
    box = _box(box)
    # wrapped into the box: the image ranges below assume separations under one box length
    positions = np.ascontiguousarray(np.mod(np.asarray(positions, dtype=float), box))
    xi = dense_xi(box) if xi is None else float(xi)
    s = np.sqrt(-np.log(DENSE_TOL))
    rc = s / xi
    n = len(positions)
    out = np.zeros((3 * n, 3 * n))
    images = np.ceil(rc / box).astype(np.int64) + 1
    _dense_real(positions, box, float(gamma0), float(a), xi, rc, images, out)
    k = wave_vectors(box, 2 * s * xi)
    k2 = np.einsum("kd,kd->k", k, k)
    w = wave_weights(k2, box, gamma0, a, xi)
    phase = positions @ k.T                           # (n, K)
    C, S = np.cos(phase), np.sin(phase)
    khat = k / np.sqrt(k2)[:, None]
    for p in range(3):
        for q in range(p, 3):
            wp = w * ((p == q) - khat[:, p] * khat[:, q])
            block = (C * wp) @ C.T + (S * wp) @ S.T
            out[p::3, q::3] += block
            if q != p:
                out[q::3, p::3] += block
    return 0.5 * (out + out.T)


def periodic_self_blocks(positions, n_fil, N, box, gamma0, a, tol=BLOCK_TOL) -> np.ndarray:
    """Each filament's diagonal block ``(n_fil, 3N, 3N)`` of the periodic matrix (its beads
    alone in the periodic box: their periodic images included), to relative accuracy about
    ``tol`` (``BLOCK_TOL``: they precondition, they do not define the product).

    The same plain Beenakker sum as ``periodic_matrix``, with ``xi`` set so that the real-space
    cut-off is the shortest edge (92 wave vectors at ``BLOCK_TOL``, whatever the box: measured
    the cheapest balance, 16 blocks of 16 beads in 5.5 ms against 110 ms at ``DENSE_TOL``), the
    phases of all beads computed at once and each block one matrix product per component."""
    box = _box(box)
    wrapped = np.ascontiguousarray(np.mod(np.asarray(positions, dtype=float), box))
    s = np.sqrt(-np.log(tol / BLOCK_MARGIN))
    rc = box.min()
    xi = s / rc
    out = np.zeros((n_fil, 3 * N, 3 * N))
    # wrapped separations lie within one edge, and rc <= every edge: only the images -1, 0, 1
    # can be closer than rc (the others were skipped by the cut-off anyway)
    images = np.ones(3, dtype=np.int64)
    for f in range(n_fil):
        _dense_real(wrapped[f * N:(f + 1) * N], box, float(gamma0), float(a), xi, rc, images,
                    out[f])
    k = wave_vectors(box, 2 * s * xi)
    k2 = np.einsum("kd,kd->k", k, k)
    w = wave_weights(k2, box, gamma0, a, xi)
    phase = (wrapped @ k.T).reshape(n_fil, N, -1)     # (n_fil, N, K)
    C, S = np.cos(phase), np.sin(phase)
    CT, ST = C.transpose(0, 2, 1), S.transpose(0, 2, 1)
    khat = k / np.sqrt(k2)[:, None]
    for p in range(3):
        for q in range(p, 3):
            wp = w * ((p == q) - khat[:, p] * khat[:, q])
            block = (C * wp) @ CT + (S * wp) @ ST
            out[:, p::3, q::3] += block
            if q != p:
                out[:, q::3, p::3] += block
    return 0.5 * (out + out.transpose(0, 2, 1))


def minimum_image(d, box) -> np.ndarray:
    """The minimum image of separations ``d`` (``(..., 3)``) in ``box``."""
    box = _box(box)
    d = np.asarray(d, dtype=float)
    return d - box * np.rint(d / box)


@njit(cache=True, inline="always")
def _add_real_pair(positions, forces, j, target, gamma0, a, xi, rc, row):
    """``row += `` the real-space block of the minimum image of source ``j`` times ``F_j``;
    ``target``: rows (the target's position, the box, 1/box); ``row`` ``(3,)``. The block is
    even in the separation, so ``x_j - x_i`` serves."""
    dx = positions[j, 0] - target[0, 0]
    dy = positions[j, 1] - target[0, 1]
    dz = positions[j, 2] - target[0, 2]
    dx -= target[1, 0] * np.rint(dx * target[2, 0])
    dy -= target[1, 1] * np.rint(dy * target[2, 1])
    dz -= target[1, 2] * np.rint(dz * target[2, 2])
    r2 = dx * dx + dy * dy + dz * dz
    if r2 >= rc * rc:
        return
    fx, fy, fz = forces[j, 0], forces[j, 1], forces[j, 2]
    if r2 == 0.0:
        ci = rpy_overlap_identity(0.0, a, gamma0) - wave_free(0.0, a, xi)[0] / gamma0
        row[0] += ci * fx
        row[1] += ci * fy
        row[2] += ci * fz
        return
    r = math.sqrt(r2)
    ci, cd = real_coefficients(r, gamma0, a, xi)
    ef = (dx * fx + dy * fy + dz * fz) / r2
    row[0] += ci * fx + cd * dx * ef
    row[1] += ci * fy + cd * dy * ef
    row[2] += ci * fz + cd * dz * ef


@njit(cache=True, inline="always")
def _target(i, wrapped, forces, box, s):
    """Bead ``i``'s velocity row started with its self term ``s F_i``, and the geometry
    record ``g`` of ``_add_real_pair`` (its wrapped position, the box, the inverse box)."""
    row = np.empty(3)
    g = np.empty((3, 3))
    for d in range(3):
        row[d] = s * forces[i, d]
        g[0, d] = wrapped[i, d]
        g[1, d] = box[d]
        g[2, d] = 1.0 / box[d]
    return row, g


@njit(cache=True, parallel=True)
def real_space_product(positions, forces, box, gamma0, a, xi, rc, out):
    """``out = `` the real-space part of ``M F`` (self term included) over neighbours closer than
    ``rc <= min(box)/2`` (minimum image): a cell list of side ``>= rc/SUBCELLS`` (beads copied
    in cell order, so neighbours are contiguous) where every axis holds ``2 SUBCELLS + 1``
    cells (``rc <= 3L/7``), else all pairs; ``prange`` over target beads. ``positions`` need
    not be wrapped."""
    n = positions.shape[0]
    s = self_coefficient(gamma0, a, xi)
    nc = np.empty(3, dtype=np.int64)
    reach = SUBCELLS
    for d in range(3):
        nc[d] = max(1, int(math.floor(reach * box[d] / rc)))
    wrapped = np.empty((n, 3))
    for i in range(n):
        for d in range(3):
            w = positions[i, d] / box[d]
            wrapped[i, d] = (w - math.floor(w)) * box[d]
    if nc[0] < 2 * reach + 1 or nc[1] < 2 * reach + 1 or nc[2] < 2 * reach + 1:
        for i in prange(n):
            row, g = _target(i, wrapped, forces, box, s)
            for j in range(n):
                if j != i:
                    _add_real_pair(wrapped, forces, j, g, gamma0, a, xi, rc, row)
            for d in range(3):
                out[i, d] = row[d]
        return
    cell = np.empty((n, 3), dtype=np.int64)
    flat = np.empty(n, dtype=np.int64)
    for i in range(n):
        for d in range(3):
            c = int(wrapped[i, d] / box[d] * nc[d])
            cell[i, d] = min(c, nc[d] - 1)
        flat[i] = (cell[i, 0] * nc[1] + cell[i, 1]) * nc[2] + cell[i, 2]
    order = np.argsort(flat)
    n_cells = nc[0] * nc[1] * nc[2]
    start = np.zeros(n_cells + 1, dtype=np.int64)
    for i in range(n):
        start[flat[i] + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    xs = np.empty((n, 3))
    fs = np.empty((n, 3))
    for t in range(n):
        for d in range(3):
            xs[t, d] = wrapped[order[t], d]
            fs[t, d] = forces[order[t], d]
    for i in prange(n):
        row, g = _target(i, wrapped, forces, box, s)
        for ox in range(-reach, reach + 1):
            cx = (cell[i, 0] + ox) % nc[0]
            for oy in range(-reach, reach + 1):
                cy = (cell[i, 1] + oy) % nc[1]
                for oz in range(-reach, reach + 1):
                    cz = (cell[i, 2] + oz) % nc[2]
                    cc = (cx * nc[1] + cy) * nc[2] + cz
                    for t in range(start[cc], start[cc + 1]):
                        if order[t] != i:
                            _add_real_pair(xs, fs, t, g, gamma0, a, xi, rc, row)
        for d in range(3):
            out[i, d] = row[d]


def ewald_parameters(n, box, tol, neighbours=NEIGHBOURS) -> dict:
    """The rule of the module docstring: ``xi``, ``rc``, ``modes`` (per axis), ``eps`` (finufft)
    for ``n`` beads in ``box`` at relative tolerance ``tol``."""
    box = _box(box)
    tol = float(tol)
    s = np.sqrt(-np.log(tol / MARGIN))
    r_k = (3 * neighbours * np.prod(box) / (4 * np.pi * max(int(n), 1))) ** (1 / 3)
    rc = min(r_k, box.min() / 2)
    xi = s / rc
    k_max = 2 * xi * s
    modes = tuple(int(2 * np.ceil((k_max * L / np.pi + 2) / 2)) for L in box)
    return {"xi": float(xi), "rc": float(rc), "k_max": float(k_max), "modes": modes,
            "eps": max(tol / 10, 1e-14)}


#: Threads of each NUFFT: one, so that its sums run in one fixed order (type-1 spreading on
#: several threads adds in the order the threads finish: a resumed run would not be bitwise)
#: and ranks do not oversubscribe the cores. Measured on the loaded 2-core machine, 256 beads
#: at 30^3 modes: 43 ms a type-1 transform on one thread, 105 ms on two.
NUFFT_THREADS = 1
#: finufft's upsampling factor is left to finufft (its default chooses it per precision and
#: grid). Measured side by side, a type-1 transform of 3 vectors at eps 1e-7 on one thread:
#: 256 points on 30^3 modes 8.0 ms by default, 7.1 ms at 1.25, 23.5 ms at 2; 8 192 points on
#: 84^3 0.31, 0.33, 1.58 s: the default is already the small fine grid.
#: Wave-space plans kept (``_WaveSpace``): one per (box, modes, eps, xi, a, gamma0) in use; a
#: Krylov solve uses up to four (its own tolerance and the three decades of its relaxed
#: products, ``model.krylov.RelaxedProducts``), a noisy step one or two more.
PLAN_CACHE_SIZE = 6
_PLANS = {}


class _WaveSpace:
    """The finufft plans of one wave-space grid and its kernel, reused from product to
    product; the points are set again only when the positions change (the products of one
    saddle-point solve share them)."""

    def __init__(self, box, gamma0, a, xi, modes, eps, k_max):
        finufft = _finufft()
        m = [np.fft.fftfreq(N, 1.0 / N) for N in modes]
        k = [2 * np.pi * m[d] / box[d] for d in range(3)]
        self.k = np.meshgrid(k[0], k[1], k[2], indexing="ij", sparse=True)
        kx, ky, kz = self.k
        k2 = kx ** 2 + ky ** 2 + kz ** 2
        keep = k2 > 0
        for d, N in enumerate(modes):
            nyquist = np.abs(m[d]) == N // 2
            shape = [1, 1, 1]
            shape[d] = N
            keep = keep & ~nyquist.reshape(shape)
        if k_max is not None:
            keep = keep & (k2 <= k_max ** 2)
        self.safe = np.where(keep, k2, 1.0)
        self.w = np.where(keep, wave_weights(self.safe, box, gamma0, a, xi), 0.0)
        options = dict(n_trans=3, eps=eps, modeord=1, nthreads=NUFFT_THREADS)
        self.spread = finufft.Plan(1, tuple(modes), isign=-1, **options)
        self.interpolate = finufft.Plan(2, tuple(modes), isign=1, **options)
        self.points = None
        self.box = box

    def set_points(self, positions):
        if self.points is not None and self.points.shape == positions.shape \
                and np.array_equal(self.points, positions):
            return
        self.points = positions.copy()
        x = [np.ascontiguousarray(2 * np.pi * np.mod(positions[:, d], self.box[d])
                                  / self.box[d]) for d in range(3)]
        self._x = x  # finufft keeps pointers to the points: hold them
        self.spread.setpts(*x)
        self.interpolate.setpts(*x)

    def product(self, positions, forces):
        self.set_points(positions)
        c = np.ascontiguousarray(np.asarray(forces, dtype=float).T).astype(np.complex128)
        f_hat = self.spread.execute(c)
        kx, ky, kz = self.k
        kdotf = (kx * f_hat[0] + ky * f_hat[1] + kz * f_hat[2]) / self.safe
        u_hat = np.empty_like(f_hat)
        for d, kd in enumerate(self.k):
            u_hat[d] = self.w * (f_hat[d] - kd * kdotf)
        u = self.interpolate.execute(u_hat)
        return np.ascontiguousarray(u.real.T)


def _wave_space(box, gamma0, a, xi, modes, eps, k_max) -> _WaveSpace:
    key = (tuple(box), float(gamma0), float(a), float(xi), tuple(modes), float(eps),
           None if k_max is None else float(k_max))
    plan = _PLANS.pop(key, None) or _WaveSpace(box, gamma0, a, xi, modes, eps, k_max)
    _PLANS[key] = plan  # most recent last
    while len(_PLANS) > PLAN_CACHE_SIZE:
        _PLANS.pop(next(iter(_PLANS)))
    return plan


def wave_space_product(positions, forces, box, gamma0, a, xi, modes, eps, k_max=None):
    """The wave-space part of ``M F`` ``(n, 3)``: three type-1 NUFFTs (``F_hat(k) = sum_j F_j
    e^{-i k.x_j}``), the kernel ``w(k) (I - k k^T/k^2)`` (``k = 0``, the unpaired Nyquist modes
    and ``|k| > k_max`` zeroed), three type-2 NUFFTs back (``e^{+i k.x_i}``). Points are
    scaled to ``2 pi x / L`` per axis; modes in FFT order (``modeord=1``). The plans and the
    kernel of a grid are kept (``_WaveSpace``): the same inputs give the same bits whether or
    not a plan was cached."""
    box = _box(box)
    positions = np.ascontiguousarray(positions, dtype=float)
    return _wave_space(box, gamma0, a, xi, modes, eps, k_max).product(positions, forces)


def periodic_product(positions, forces, box, gamma0, a, tol, params=None, timings=None):
    """``M F`` ``(n, 3)`` of the periodic RPY mobility to relative tolerance ``tol`` (module
    docstring: the rule ``ewald_parameters``, or ``params`` from it). ``timings``, a dict if
    given, receives the seconds of the ``near`` and ``far`` parts."""
    import time
    positions = np.ascontiguousarray(positions, dtype=float)
    forces = np.ascontiguousarray(forces, dtype=float)
    box = _box(box)
    p = ewald_parameters(len(positions), box, tol) if params is None else params
    t0 = time.perf_counter()
    near = np.empty_like(forces)
    real_space_product(positions, forces, box, float(gamma0), float(a), p["xi"], p["rc"], near)
    t1 = time.perf_counter()
    far = wave_space_product(positions, forces, box, float(gamma0), float(a), p["xi"],
                             p["modes"], p["eps"], p["k_max"])
    if timings is not None:
        timings["near"] = timings.get("near", 0.0) + t1 - t0
        timings["far"] = timings.get("far", 0.0) + time.perf_counter() - t1
    return near + far
