"""Fast mobility products ``v = M F`` without forming ``M`` (docs/numerics.md, "Fast mobility
products"): direct summation, numba-parallel over target beads, or a fast multipole method.

``mobility_product(positions, forces, gamma0, a, kind, method, eps)`` returns the velocities
``(n, 3)`` of beads at ``positions`` ``(n, 3)`` under ``forces`` ``(n, 3)`` for the mobility
``kind`` of ``model/mobility.py`` (``FREE_DRAINING``, ``OSEEN``, ``RPY``), equal to
``mobility.mobility_times`` (the serial reference) to round-off (direct) or to the FMM precision.

- ``"direct"``: every target bead ``i`` sums over all ``j != i`` (``prange`` over ``i``, no
  ``i < j`` symmetry, so no two threads write one bead). ``O(n^2)``, threads set by
  ``numba.set_num_threads`` (the sweep runner sets cores / ranks, docs/clusters.md).
- ``"fmm"``: the Flatiron FMM3D library (``fmm3dpy``, an optional dependency, pinned 2.1.0 in the
  ``fast`` extra; single-threaded in its PyPI wheel). Oseen is the Stokeslet sum
  ``(1 / (8 pi eta)) (I / r + r r^T / r^3) F`` at ``eta = gamma0 / (6 pi a)`` (``stfmm3d``, whose
  kernel is that at viscosity 1) plus the self term ``F / gamma0``. RPY for ``r >= 2a`` is the
  Stokeslet plus ``(a^2 / 3) / (4 pi eta) (I / r^3 - 3 r r^T / r^5) F``, which is the gradient of
  the Laplace potential of dipoles of moment ``F`` (one ``lfmm3d`` call, kernel ``1 / (4 pi r)``;
  Liang, Gimbutas, Greengard, Huang & Jiang, J. Comput. Phys. 234 (2013) 133); the pairs closer
  than ``2a`` are then corrected directly, overlap tensor minus far tensor, found by a cell list.
  ``eps`` is FMM3D's requested relative precision; measured relative errors are below it
  (docs/numerics.md). No ``n x n`` array exists on either path.
- ``"auto"``: direct below ``crossover(kind, eps)`` beads (measured: 26 000 Oseen, 30 000 RPY
  at eps 1e-3; 60 000 and 80 000 at 1e-6), FMM from there on where ``fmm3dpy`` imports, else
  direct (``choose_method``).

Error budget: a Krylov solve to relative tolerance ``tol`` should use ``eps = fmm_eps(tol)`` =
``0.1 tol`` (clipped to ``[1e-12, 1e-3]``): the product's error, measured at 0.01-0.03 eps, is
then a few thousandths of the solve's.
"""
import numba
import numpy as np
from numba import njit, prange

from .contacts import near_pairs  # noqa: F401  (the cell list of the overlap correction)
from .mobility import FREE_DRAINING, OSEEN, RPY, rpy_far, rpy_overlap_identity

METHODS = ("direct", "fmm", "auto")
#: FMM precision used when none is given (relative; measured errors in docs/numerics.md).
DEFAULT_EPS = 1e-6
#: Bead counts from which FMM3D beats the direct sum, by kind and FMM precision, measured on
#: the 2-core project machine under load (direct with 2 threads set, which bought nothing there;
#: FMM3D's wheel is serial): docs/numerics.md, "Fast mobility products",
#: ``python -m filsed_mpi bench --products``. Between and beyond the two precisions the
#: crossover is interpolated linearly in log(eps) (clipped at eps = 1e-3). On T free cores the
#: direct sum is up to T x faster and the crossover correspondingly later: measure there.
CROSSOVER_BEADS = {OSEEN: {1e-3: 26000, 1e-6: 60000}, RPY: {1e-3: 30000, 1e-6: 80000}}

#: Below this many beads the direct sum runs on one thread: a product there takes under ~10 ms,
#: and waking a second thread on a busy core cost 8-30 ms per product here (measured at 300
#: beads: 0.18 ms on one thread, 7.5 ms best and 32 ms median on two, 2 shared cores, load 7).
PARALLEL_MIN_BEADS = 2000

FMM_MISSING = ("fmm needs the optional package fmm3dpy (pip install "
               "'filsed_mpi[fast]', i.e. fmm3dpy==2.1.0)")


class SummationUnavailable(RuntimeError):
    """The FMM was asked for and ``fmm3dpy`` does not import (message: one line)."""


def _fmm3dpy():
    # fmm3dpy is the one optional kernel library of model/ (tests/test_layout.py): imported
    # lazily, only when an FMM product is asked for, so model/ runs on numpy and numba alone.
    try:
        import fmm3dpy
    except ImportError as error:
        raise SummationUnavailable(FMM_MISSING) from error
    return fmm3dpy


def fmm_available() -> bool:
    """Whether ``fmm3dpy`` imports here."""
    try:
        _fmm3dpy()
    except SummationUnavailable:
        return False
    return True


def crossover(kind, eps=DEFAULT_EPS) -> int | None:
    """Bead count from which ``"auto"`` uses the FMM at precision ``eps`` (None: never, free
    draining)."""
    table = CROSSOVER_BEADS.get(kind)
    if table is None:
        return None
    (loose, n_loose), (tight, n_tight) = sorted(table.items(), reverse=True)
    w = (np.log(max(min(eps, loose), 1e-15)) - np.log(loose)) / (np.log(tight) - np.log(loose))
    return int(round(n_loose + w * (n_tight - n_loose)))


def choose_method(n: int, kind, eps=DEFAULT_EPS, fmm=None) -> str:
    """``"direct"`` or ``"fmm"``: what ``method="auto"`` does for ``n`` beads of ``kind`` at
    FMM precision ``eps``. ``fmm``: whether the FMM is available (None: try the import)."""
    threshold = crossover(kind, eps)
    if threshold is None or n < threshold:
        return "direct"
    if fmm is None:
        fmm = fmm_available()
    return "fmm" if fmm else "direct"


def fmm_eps(krylov_tolerance: float) -> float:
    """FMM precision for a Krylov solve to relative ``krylov_tolerance``: a tenth of it."""
    return float(min(1e-3, max(1e-12, 0.1 * krylov_tolerance)))


# ---------------------------------------------------------------------------- direct sums --

@njit(cache=True, inline="always")
def _rpy_far_d(inv_r, gamma0, a):
    """``(c_identity, c_dd)`` of the RPY far form (``mobility.rpy_far``) for the block
    ``c_identity I + c_dd d d^T`` (``d`` the separation vector, not unit), at ``1/r = inv_r``."""
    inv_r2 = inv_r * inv_r
    c_identity, c_dyad = rpy_far(0.75 * a / gamma0 * inv_r, a * a * inv_r2)
    return c_identity, c_dyad * inv_r2


@njit(cache=True, inline="always")
def _rpy_overlap_d(r, gamma0, a):
    """``(c_identity, c_dd)`` of the RPY overlap form (``r < 2a``) for ``c_identity I + c_dd d
    d^T``: ``mobility.rpy_overlap_identity`` and ``3 / (32 a r gamma0)``, the unit-dyad
    coefficient ``3r / (32 a gamma0)`` over ``r^2``."""
    return rpy_overlap_identity(r, a, gamma0), (3.0 / (32.0 * a * r)) / gamma0


@njit(cache=True, inline="always")
def _pair_scalars(r2, gamma0, a, kind, overlap_slope):
    """``(c_identity, c_dd)`` of the pair block ``c_identity I + c_dd d d^T`` (``d`` the
    separation vector, not unit: ``c_dd = c_dyad / r^2`` of model/mobility.py).

    ``overlap_slope = 9 / (32 a)``, computed once by the caller (``direct_product``) and
    passed in as a value: the overlap identity coefficient is then ``(1 - r overlap_slope) /
    gamma0`` (``mobility.rpy_overlap_identity``) in a form that LLVM's fastmath rewriting leaves
    alone. Written ``9 r / (32 a)`` inside the loop, one optimisation gave ``(0.28125 r)
    (1 / a)`` and a second one over the same code ``r (0.28125 / a)``, and numba optimises the
    parfor body twice: the process that compiles runs the first, the on-disk cache holds the
    second (different bits for overlapping pairs cold and cached, tests/test_summation.py)."""
    if kind == OSEEN:
        inv_r = 1.0 / np.sqrt(r2)
        c = 0.75 * a / gamma0 * inv_r
        return c, c * inv_r * inv_r
    if r2 >= 4.0 * a * a:
        return _rpy_far_d(1.0 / np.sqrt(r2), gamma0, a)
    r = np.sqrt(r2)
    return (1.0 - r * overlap_slope) / gamma0, (3.0 / (32.0 * a * r)) / gamma0


#: Floating-point licences of the direct sum: reassociation and contraction let LLVM vectorise
#: the j loop (SIMD sqrt and division, 3x faster, measured); no approximate functions, NaN and
#: infinity kept. Results move at round-off (1e-15 relative, tests/test_summation.py).
_SUM_MATH = {"reassoc", "contract", "nsz", "arcp"}


@njit(cache=True, inline="always", fastmath=_SUM_MATH)
def _sum_over(i, x, y, z, fx, fy, fz, j0, j1, pair):
    """Velocity at bead ``i`` from the beads ``j0 <= j < j1`` (pair terms only); ``pair`` the
    record ``(gamma0, a, kind, overlap_slope)`` (see ``_pair_scalars``)."""
    gamma0, a, kind, overlap_slope = pair
    xi = x[i]
    yi = y[i]
    zi = z[i]
    ux = 0.0
    uy = 0.0
    uz = 0.0
    for j in range(j0, j1):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        c_identity, c_dd = _pair_scalars(dx * dx + dy * dy + dz * dz, gamma0, a, kind,
                                         overlap_slope)
        df = c_dd * (dx * fx[j] + dy * fy[j] + dz * fz[j])
        ux += c_identity * fx[j] + df * dx
        uy += c_identity * fy[j] + df * dy
        uz += c_identity * fz[j] + df * dz
    return ux, uy, uz


@njit(cache=True, parallel=True, fastmath=_SUM_MATH)
def direct_product(positions, forces, gamma0, a, kind, out):
    """``out = M forces`` by direct summation, parallel over target beads (``(n, 3)`` arrays).

    Bead ``i`` sums over every ``j != i`` itself (``j < i``, then ``j > i``): ``n (n - 1)``
    pair evaluations, twice the serial symmetric reference's, but each thread writes only its
    own rows, and the coordinates are copied to contiguous columns first so the j loop runs in
    SIMD lanes. Returns nothing (see ``mobility.mobility_matrix``)."""
    n = positions.shape[0]
    x = np.ascontiguousarray(positions[:, 0])
    y = np.ascontiguousarray(positions[:, 1])
    z = np.ascontiguousarray(positions[:, 2])
    fx = np.ascontiguousarray(forces[:, 0])
    fy = np.ascontiguousarray(forces[:, 1])
    fz = np.ascontiguousarray(forces[:, 2])
    inv_gamma0 = 1.0 / gamma0
    pairs = kind != FREE_DRAINING
    # 0.28125 = 9 / 32 (exact); one division here, not a fastmath expression in the j loop
    pair = (gamma0, a, kind, 0.28125 / a)
    for i in prange(n):
        ux = 0.0
        uy = 0.0
        uz = 0.0
        if pairs:
            ax, ay, az = _sum_over(i, x, y, z, fx, fy, fz, 0, i, pair)
            bx, by, bz = _sum_over(i, x, y, z, fx, fy, fz, i + 1, n, pair)
            ux = ax + bx
            uy = ay + by
            uz = az + bz
        out[i, 0] = fx[i] * inv_gamma0 + ux
        out[i, 1] = fy[i] * inv_gamma0 + uy
        out[i, 2] = fz[i] * inv_gamma0 + uz


@njit(cache=True)
def _overlap_correction(positions, forces, gamma0, a, pairs, out):
    """``out += (M_overlap - M_far) F`` over the ``pairs`` (``i < j``, ``r < 2a``) of RPY: the
    FMM summed the far form for them. Serial (the pairs are O(n) and few per bead)."""
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        dx = positions[i, 0] - positions[j, 0]
        dy = positions[i, 1] - positions[j, 1]
        dz = positions[i, 2] - positions[j, 2]
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        far_identity, far_dd = _rpy_far_d(1.0 / r, gamma0, a)
        overlap_identity, overlap_dd = _rpy_overlap_d(r, gamma0, a)
        c_identity = overlap_identity - far_identity
        c_dd = overlap_dd - far_dd
        fj = dx * forces[j, 0] + dy * forces[j, 1] + dz * forces[j, 2]
        fi = dx * forces[i, 0] + dy * forces[i, 1] + dz * forces[i, 2]
        out[i, 0] += c_identity * forces[j, 0] + c_dd * fj * dx
        out[i, 1] += c_identity * forces[j, 1] + c_dd * fj * dy
        out[i, 2] += c_identity * forces[j, 2] + c_dd * fj * dz
        out[j, 0] += c_identity * forces[i, 0] + c_dd * fi * dx
        out[j, 1] += c_identity * forces[i, 1] + c_dd * fi * dy
        out[j, 2] += c_identity * forces[i, 2] + c_dd * fi * dz


# -------------------------------------------------------------------------------- the FMM --

def fmm_product(positions, forces, gamma0, a, kind, eps=DEFAULT_EPS):
    """``M forces`` by FMM3D (``kind`` OSEEN or RPY), see the module docstring. New array."""
    fmm3dpy = _fmm3dpy()
    positions = np.ascontiguousarray(positions, dtype=float)
    forces = np.ascontiguousarray(forces, dtype=float)
    out = forces / gamma0
    n = len(positions)
    if kind == FREE_DRAINING or n < 2:
        return out
    eta = gamma0 / (6.0 * np.pi * a)
    sources = np.asfortranarray(positions.T)
    strengths = np.asfortranarray(forces.T)
    # stfmm3d: (1/8 pi)(I/r + r r^T/r^3) f at viscosity 1, .pot shaped (nd, 3, n)
    stokes = fmm3dpy.stfmm3d(eps=eps, sources=sources, stoklet=strengths, ifppreg=1)
    out += np.asarray(stokes.pot).reshape(3, n).T / eta
    if kind == RPY:
        # lfmm3d's dipole potential is f_j . grad_{x_j} (1 / (4 pi |x - x_j|)), its gradient
        # in x (1/4 pi)(I/r^3 - 3 r r^T/r^5) f_j (checked against a direct sum in the tests)
        laplace = fmm3dpy.lfmm3d(eps=eps, sources=sources, dipvec=strengths, pg=2)
        out += (a * a / (3.0 * eta)) * np.asarray(laplace.grad).reshape(3, n).T
        _overlap_correction(positions, forces, gamma0, a, near_pairs(positions, 2.0 * a), out)
    return out


def mobility_product(positions, forces, gamma0, a, kind, method="direct", eps=DEFAULT_EPS):
    """Velocities ``M forces`` ``(n, 3)`` of beads at ``positions`` ``(n, 3)`` (new array).

    ``kind``: ``FREE_DRAINING``, ``OSEEN`` or ``RPY``; ``method``: ``"direct"``, ``"fmm"`` or
    ``"auto"`` (``choose_method``); ``eps``: the FMM's relative precision (ignored by direct;
    see ``fmm_eps`` for the rule tying it to a Krylov tolerance). Raises
    ``SummationUnavailable`` for ``"fmm"`` without ``fmm3dpy`` and ``ValueError`` for an
    unknown method."""
    if method not in METHODS:
        raise ValueError(f"summation method must be one of {', '.join(METHODS)}, not {method!r}")
    positions = np.ascontiguousarray(positions, dtype=float)
    forces = np.ascontiguousarray(forces, dtype=float)
    if method == "auto":
        method = choose_method(len(positions), kind, eps)
    if method == "fmm" and kind != FREE_DRAINING:
        return fmm_product(positions, forces, gamma0, a, kind, eps)
    out = np.empty_like(forces)
    threads = numba.get_num_threads()
    if len(positions) < PARALLEL_MIN_BEADS and threads > 1:
        numba.set_num_threads(1)
        try:
            direct_product(positions, forces, float(gamma0), float(a), kind, out)
        finally:
            numba.set_num_threads(threads)
    else:
        direct_product(positions, forces, float(gamma0), float(a), kind, out)
    return out
