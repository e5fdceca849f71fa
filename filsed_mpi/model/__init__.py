"""Physics kernels (docs/model.md §1-2, §4.2): numba-compiled pure functions of arrays.

Positions are arrays of shape ``(n_fil * N, 3)``: filament ``f`` owns beads ``f*N .. f*N+N-1``,
in order along its contour. One module a piece of the physics:

- ``bending``: the cosine bending energy of the worm-like chain, its exact force, and the
  quadratic stiffness stencil ``D^T D`` the implicit scheme uses.
- ``constraints``: bond lengths and the pinned centre-of-mass separation: their values, the
  Jacobian ``G`` (dense and matrix-free products), the projection onto exact bond lengths.
- ``mobility``: free-draining, Oseen and Rotne-Prager-Yamakawa mobility tensors, as a dense
  matrix or a matrix-free product.
- ``contacts``: the closest non-bonded beads, and the optional soft-core steric repulsion.
- ``summation``: fast mobility products ``M F`` (direct sums, FMM3D) without forming ``M``.
- ``hydrodynamics``: the fluid as one frozen object (``FreeSpace``) through which every use of
  the mobility goes: product, dense matrix, per-filament self blocks, Cholesky square root,
  the parameter record numba kernels take, and the contact geometry (a box or a wall: one
  more class with the same methods).
- ``ewald``: the RPY mobility in a triply periodic box (Hasimoto-Beenakker split): a dense
  Ewald sum and the spectral-Ewald product (numba near field, ``finufft`` far field, lazily);
  ``hydrodynamics.PeriodicBox`` is its object.
- ``velocity``: the overdamped constrained velocity, one saddle-point solve per step of the
  implicit scheme (``constrained_velocity``, given the dense mobility), and the instantaneous
  velocity of a state.
- ``krylov``: the same saddle point matrix-free (GMRES, per-filament block preconditioner).
- ``brownian``: the thermal step's kernels (metric force, Cholesky noise, RFD drift).

Kernels import only numpy and numba, and nothing of the package outside ``model/``: they know
nothing of configs, scenes, files or MPI. ``tests/test_model.py`` checks them against dense
algebra, plain-numpy references (``bending_energy_reference``, ``mobility_matrix_reference``)
and finite differences.
"""
