"""The hydrodynamics of a run as one frozen object: every use of the mobility goes through it.

``FreeSpace(kind, gamma0, a, summation, eps)`` is the unbounded fluid of docs/model.md §2
(mobility ``kind`` ``FREE_DRAINING``, ``OSEEN`` or ``RPY`` of ``model.mobility``; bead friction
``gamma0``, hydrodynamic radius ``a``; ``summation`` ``direct``, ``fmm`` or ``auto`` and the FMM
precision ``eps`` of ``model.summation``). It has the face of libMobility's solvers
(docs/layout.md, "A box or a wall"):

- ``product(positions, forces)``: ``M F`` ``(n, 3)`` by the summation method (the Krylov step);
- ``apply(positions)``: ``forces -> M(positions) F``, the product bound to one state;
- ``matrix(positions)``: the dense ``(3n, 3n)`` ``M`` (dense step, noise, observables);
- ``self_blocks(positions, n_fil, N)``: the per-filament diagonal blocks ``M_ff``
  ``(n_fil, 3N, 3N)`` (the Krylov preconditioner);
- ``cholesky(positions)`` / ``sqrt_times(positions, xi)``: ``L`` with ``M = L L^T`` and
  ``L xi``, the square root the Brownian noise needs (dense Cholesky);
- ``record``: ``(gamma0, a, kind)``, the parameter record numba kernels take where they need
  ``M`` at positions only they know (``model.brownian``'s random finite difference);
- ``displacement(r_i, r_j)``: the separation the contact geometry uses (here plain
  ``r_i - r_j``; a periodic box gives the minimum image, a wall a half-space).

Arrays in, arrays out: nothing of configs here (``simulation.system.FilamentSystem`` builds
it). A periodic box or a wall is one more class with the same methods.
"""
from dataclasses import dataclass, replace

import numpy as np

from .mobility import FREE_DRAINING, MOBILITY_KINDS, mobility, self_mobility_blocks
from .summation import DEFAULT_EPS, METHODS, mobility_product


@dataclass(frozen=True)
class FreeSpace:
    """Beads in an unbounded fluid (module docstring)."""

    kind: int
    gamma0: float
    a: float
    summation: str = "direct"
    eps: float = DEFAULT_EPS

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

    @property
    def free_draining(self) -> bool:
        return self.kind == FREE_DRAINING

    @property
    def record(self) -> tuple:
        return (float(self.gamma0), float(self.a), int(self.kind))

    def product(self, positions, forces) -> np.ndarray:
        return mobility_product(positions, forces, self.gamma0, self.a, self.kind,
                                self.summation, self.eps)

    def apply(self, positions):
        positions = np.ascontiguousarray(positions, dtype=float)
        return lambda forces: self.product(positions, forces)

    def matrix(self, positions) -> np.ndarray:
        return mobility(positions, self.gamma0, self.a, self.kind)

    def self_blocks(self, positions, n_fil: int, N: int) -> np.ndarray:
        return self_mobility_blocks(np.ascontiguousarray(positions, dtype=float), n_fil, N,
                                    float(self.gamma0), float(self.a), self.kind)

    def cholesky(self, positions) -> np.ndarray:
        return np.linalg.cholesky(self.matrix(positions))

    def sqrt_times(self, positions, xi) -> np.ndarray:
        """``L xi`` (flat ``(3n,)``): a velocity of covariance ``M`` for standard normal xi."""
        return self.cholesky(positions) @ np.asarray(xi, dtype=float)

    def displacement(self, r_i, r_j) -> np.ndarray:
        return np.asarray(r_i, dtype=float) - np.asarray(r_j, dtype=float)
