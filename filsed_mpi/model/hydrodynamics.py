"""The hydrodynamics of a run as one frozen object: every use of the mobility goes through it.

``FreeSpace(kind, gamma0, a, summation, eps)`` is the unbounded fluid of docs/model.md §2
(mobility ``kind`` ``FREE_DRAINING``, ``OSEEN`` or ``RPY`` of ``model.mobility``; bead friction
``gamma0``, hydrodynamic radius ``a``; ``summation`` ``direct``, ``fmm`` or ``auto`` and the FMM
precision ``eps`` of ``model.summation``). It has the face of libMobility's solvers
(docs/layout.md, "A box or a wall"):

- ``product(positions, forces)``: ``M F`` ``(n, 3)`` by the summation method (the Krylov step);
- ``apply(positions)``: ``forces -> M(positions) F``, the product bound to one state (a
  ``MatrixProduct`` of the dense ``M`` for a fluid ``with_dense_products``: small systems);
- ``at_accuracy(eps)`` / ``product_accuracy(n)``: the same fluid with products no finer than
  relative accuracy ``eps``, and the accuracy its products of ``n`` beads have (0: exact, the
  direct sum): the inexact Krylov solve (``model.krylov``) relaxes its late products by them;
- ``matrix(positions)``: the dense ``(3n, 3n)`` ``M`` (dense step, noise, observables);
- ``self_blocks(positions, n_fil, N)``: the per-filament diagonal blocks ``M_ff``
  ``(n_fil, 3N, 3N)`` (the Krylov preconditioner);
- ``cholesky(positions)`` / ``sqrt_times(positions, xi)``: ``L`` with ``M = L L^T`` and
  ``L xi``, the square root the Brownian noise needs (dense Cholesky);
- ``record``: ``(gamma0, a, kind)``, the parameter record numba kernels take where they need
  ``M`` at positions only they know (``model.brownian``'s dense step); ``dense_kernels`` says
  whether a fluid has it (a periodic box has not: its noise is ``model.brownian_products``'s
  step from products only);
- ``displacement(r_i, r_j)``: the separation the contact geometry uses (here plain
  ``r_i - r_j``; a periodic box gives the minimum image, a wall a half-space).

Arrays in, arrays out: nothing of configs here (``simulation.system.FilamentSystem`` builds
it). A periodic box or a wall is one more class with the same methods.

``PeriodicBox(gamma0, a, box, tol)`` is RPY in a triply periodic box ``box = (Lx, Ly, Lz)``
with zero mean flow (``model.ewald``): ``product`` by spectral Ewald on finufft to relative
tolerance ``tol``, ``matrix`` and ``self_blocks`` by the dense Beenakker sum, ``displacement``
the minimum image. Only RPY (Oseen is not positive definite, free draining has no box).
"""
from dataclasses import dataclass, replace

import numpy as np

from .ewald import minimum_image, periodic_matrix, periodic_product, periodic_self_blocks
from .mobility import (FREE_DRAINING, MOBILITY_KINDS, RPY, mobility, self_mobility_blocks,
                       self_mobility_blocks_serial)
from .summation import DEFAULT_EPS, METHODS, PARALLEL_MIN_BEADS, choose_method, mobility_product


class MatrixProduct:
    """``forces -> M forces`` ``(n, 3)`` of one state's dense ``matrix`` ``(3n, 3n)``: a bound
    product (``FreeSpace.apply`` of a fluid ``with_dense_products``) whose matrix its users may take
    whole (``model.lanczos`` runs its loop compiled on it)."""

    def __init__(self, matrix):
        self.matrix = matrix

    def __call__(self, forces):
        return (self.matrix @ np.ravel(forces)).reshape(-1, 3)


@dataclass(frozen=True)
class FreeSpace:
    """Beads in an unbounded fluid (module docstring)."""

    kind: int
    gamma0: float
    a: float
    summation: str = "direct"
    eps: float = DEFAULT_EPS
    #: ``apply`` serves a state's products from its dense ``M`` (``with_dense_products``).
    dense_products: bool = False
    #: The numba kernels that form ``M`` from ``record`` (the dense Brownian step) serve it.
    dense_kernels = True

    def __post_init__(self):
        if self.kind not in MOBILITY_KINDS.values():
            raise ValueError(f"mobility kind must be one of {sorted(MOBILITY_KINDS.values())}")
        if self.summation not in METHODS:
            raise ValueError(f"summation must be one of {', '.join(METHODS)}")

    @classmethod
    def named(cls, mobility_name: str, gamma0: float, a: float, **options):
        """From the mobility's name (``none``, ``oseen``, ``rpy``)."""
        return cls(MOBILITY_KINDS[mobility_name], float(gamma0), float(a), **options)

    def summed(self, summation: str, eps: float):
        """The same fluid with the products summed by ``summation`` at precision ``eps``."""
        return replace(self, summation=summation, eps=float(eps))

    def at_accuracy(self, eps: float):
        """The same fluid with the FMM's precision no finer than ``eps`` (``auto`` then
        chooses the FMM from that precision's crossover); the direct sum stays exact."""
        return self if self.summation == "direct" else replace(self, eps=max(self.eps,
                                                                             float(eps)))

    def product_accuracy(self, n: int) -> float:
        """The relative accuracy of a product of ``n`` beads: the FMM's ``eps`` where it sums
        them, 0 for the direct sum and the dense products (exact to round-off)."""
        if self.summation == "direct" or self.free_draining or self.dense_products:
            return 0.0
        if self.summation == "auto" and choose_method(n, self.kind, self.eps) == "direct":
            return 0.0
        return float(self.eps)

    @property
    def free_draining(self) -> bool:
        return self.kind == FREE_DRAINING

    @property
    def record(self) -> tuple:
        return (float(self.gamma0), float(self.a), int(self.kind))

    def product(self, positions, forces) -> np.ndarray:
        return mobility_product(positions, forces, self.gamma0, self.a, self.kind,
                                self.summation, self.eps)

    def with_dense_products(self):
        """The same fluid whose ``apply`` builds each state's ``M`` once and serves its
        products as BLAS mat-vecs (a ``MatrixProduct``): the same velocities to rounding, for
        small systems, where a direct sum's call costs more than its work
        (``integrators.brownian.DENSE_PRODUCTS_BEADS``, measured in docs/thermal.md)."""
        return replace(self, dense_products=True)

    def apply(self, positions):
        """``forces -> M(positions) forces`` ``(n, 3)``, by ``product`` (or ``dense_products``:
        mat-vecs of ``matrix(positions)``, built here once)."""
        positions = np.ascontiguousarray(positions, dtype=float)
        if self.dense_products:
            return MatrixProduct(self.matrix(positions))
        return lambda forces: self.product(positions, forces)

    def matrix(self, positions) -> np.ndarray:
        return mobility(positions, self.gamma0, self.a, self.kind)

    def self_blocks(self, positions, n_fil: int, N: int) -> np.ndarray:
        """Parallel over filaments from ``summation.PARALLEL_MIN_BEADS`` beads, serial below
        (the same blocks; waking the worker threads cost more than the work there)."""
        blocks = (self_mobility_blocks if n_fil * N >= PARALLEL_MIN_BEADS
                  else self_mobility_blocks_serial)
        return blocks(np.ascontiguousarray(positions, dtype=float), n_fil, N,
                      float(self.gamma0), float(self.a), self.kind)

    def cholesky(self, positions) -> np.ndarray:
        return np.linalg.cholesky(self.matrix(positions))

    def sqrt_times(self, positions, xi) -> np.ndarray:
        """``L xi`` (flat ``(3n,)``): a velocity of covariance ``M`` for standard normal xi."""
        return self.cholesky(positions) @ np.asarray(xi, dtype=float)

    def displacement(self, r_i, r_j) -> np.ndarray:
        return np.asarray(r_i, dtype=float) - np.asarray(r_j, dtype=float)


#: The periodic product's tolerance when none is given (relative, model/ewald.py's rule).
DEFAULT_TOL = 1e-6


@dataclass(frozen=True)
class PeriodicBox:
    """RPY beads in a triply periodic box ``box = (Lx, Ly, Lz)``, zero mean flow (module
    docstring). ``tol``: the relative tolerance of ``product`` (``summed`` sets it)."""

    gamma0: float
    a: float
    box: tuple
    tol: float = DEFAULT_TOL
    kind: int = RPY
    #: No ``record``: the Brownian step takes the matrix-free path (``model.brownian_products``).
    dense_kernels = False

    def __post_init__(self):
        if self.kind != RPY:
            raise ValueError("a periodic box has the RPY mobility only (not oseen or none)")
        box = tuple(float(L) for L in np.asarray(self.box, dtype=float).reshape(-1))
        if len(box) != 3 or not all(np.isfinite(box)) or min(box) <= 4 * self.a:
            raise ValueError("box must be three finite edges (Lx, Ly, Lz), each > 4a")
        if not 0 < self.tol < 1:
            raise ValueError("tol must lie in (0, 1)")
        object.__setattr__(self, "box", box)

    @classmethod
    def named(cls, mobility_name: str, gamma0: float, a: float, box, **options):
        """From the mobility's name: only ``rpy``; ``oseen`` and ``none`` are refused."""
        if mobility_name != "rpy":
            raise ValueError(f"a periodic box has the RPY mobility only, not {mobility_name!r}")
        return cls(float(gamma0), float(a), box, **options)

    def summed(self, summation: str, eps: float):
        """The same box with the product to relative tolerance ``eps`` (``summation`` is
        accepted for FreeSpace's face; the box has one method, spectral Ewald)."""
        if summation not in METHODS:
            raise ValueError(f"summation must be one of {', '.join(METHODS)}")
        return replace(self, tol=float(eps))

    def at_accuracy(self, eps: float):
        """The same box with its products' tolerance no finer than ``eps``."""
        return replace(self, tol=max(self.tol, float(eps)))

    def product_accuracy(self, n: int) -> float:
        """The relative tolerance of every product (spectral Ewald's rule, any ``n``)."""
        return float(self.tol)

    @property
    def free_draining(self) -> bool:
        return False

    @property
    def record(self) -> tuple:
        raise NotImplementedError(
            "the numba kernels' mobility record is free-space only; a periodic box has none yet")

    def product(self, positions, forces) -> np.ndarray:
        return periodic_product(positions, forces, self.box, self.gamma0, self.a, self.tol)

    def apply(self, positions):
        positions = np.ascontiguousarray(positions, dtype=float)
        return lambda forces: self.product(positions, forces)

    def matrix(self, positions) -> np.ndarray:
        return periodic_matrix(positions, self.box, self.gamma0, self.a)

    def self_blocks(self, positions, n_fil: int, N: int) -> np.ndarray:
        return periodic_self_blocks(positions, n_fil, N, self.box, self.gamma0, self.a)

    def cholesky(self, positions) -> np.ndarray:
        return np.linalg.cholesky(self.matrix(positions))

    def sqrt_times(self, positions, xi) -> np.ndarray:
        """``L xi`` (flat ``(3n,)``): a velocity of covariance ``M`` for standard normal xi."""
        return self.cholesky(positions) @ np.asarray(xi, dtype=float)

    def displacement(self, r_i, r_j) -> np.ndarray:
        """The minimum image of ``r_i - r_j``."""
        return minimum_image(np.asarray(r_i, dtype=float) - np.asarray(r_j, dtype=float),
                             self.box)
