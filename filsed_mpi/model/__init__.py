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
- ``velocity``: the overdamped constrained velocity, one saddle-point solve per step of the
  implicit scheme (``constrained_velocity``), and the instantaneous velocity of a state.

Kernels import only numpy and numba, and nothing of the package outside ``model/``: they know
nothing of configs, scenes, files or MPI. ``tests/test_model.py`` checks them against dense
algebra, plain-numpy references (``bending_energy_reference``, ``mobility_matrix_reference``)
and finite differences.
"""
