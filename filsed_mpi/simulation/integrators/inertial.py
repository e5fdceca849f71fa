"""The paper's scheme (docs/model.md §4.1): bead inertia, friction with HI, exact bond lengths.

``m dv/dt = F - gamma0 (v - v^H)`` with ``v^H = Omega F`` the Oseen flow of the other beads and
``F = F_B + F_C + F_e`` the non-friction force; since ``M = I/gamma0 + Omega`` this is
``m dv/dt = gamma0 (M F - v)``: the velocity relaxes to the overdamped ``M F`` in ``m / gamma0``.

Step (semi-implicit Euler with SHAKE constraints, the constraint gradients at the old positions):

    v_{n+1} = v_n + (dt gamma0 / m) (M_n (F_n + G_n^T lambda) - v_n)
    r_{n+1} = r_n + dt v_{n+1}

with ``lambda`` (the tensions) found by Newton's method so that every bond of ``r_{n+1}`` has
length ``b``: because hydrodynamics couples every bead to every other, the constraint matrix
``G(r_{n+1}) M_n G_n^T`` is dense, not the tridiagonal one of plain SHAKE. Tensions of the
previous step are the starting guess, so one or two iterations suffice. ``F_B`` is the exact
gradient of the cosine energy (``model.bending.bending_force``).

The scheme is explicit in bending: its step must resolve the bead oscillation,
``dt < 2 sqrt(m / k_max)`` with ``k_max ~ 16 kappa / b^3``, which at the paper's ``dt = 1e-6`` and
default units allows ``B`` down to about 0.1.
"""
from collections import namedtuple

import numpy as np
from numba import njit

from ...model.bending import bending_force
from ...model.constraints import (constraint_jacobian_times, constraint_values,
                                 times_constraint_transpose)
from ...model.mobility import record_matrix
from .base import IntegrationFailure, Integrator

#: The scalars of one step (``inertial_step``): the step, the bead mass, the bending
#: stiffness ``kappa``, the bond length, the constraint tolerance and most Newton iterations.
InertialStep = namedtuple("InertialStep", "dt mass kappa b rtol max_iter")


@njit(cache=True)
def inertial_step(positions, velocities, tensions, external, n_fil, N, pin_separation,
                  separation_target, step, mobility):
    """One step of the module's scheme. Returns ``(r_new, v_new, tensions, iterations)``.

    ``step`` an ``InertialStep`` record, ``mobility`` the record ``(gamma0, a, kind)``
    (``Hydrodynamics.record``).

    ``iterations`` is ``-1`` when Newton did not reach ``max |g| <= rtol * b``.
    """
    dt, mass, kappa, b, rtol, max_iter = (step.dt, step.mass, step.kappa, step.b, step.rtol,
                                          step.max_iter)
    gamma0 = mobility[0]
    n = n_fil * N
    force = external.copy()
    bending_force(positions, n_fil, N, kappa, b, force)
    M = np.empty((3 * n, 3 * n))
    record_matrix(positions, mobility, M)
    W = times_constraint_transpose(M, positions, n_fil, N, pin_separation)
    drift = (M @ force.reshape(3 * n)).reshape((n, 3))
    damping = dt * gamma0 / mass
    c = dt * damping
    predicted = positions + dt * (1.0 - damping) * velocities + c * drift
    lam = tensions.copy()
    iterations = -1
    new_positions = predicted
    for iteration in range(max_iter + 1):
        new_positions = predicted + c * (W @ lam).reshape((n, 3))
        g = constraint_values(new_positions, n_fil, N, b, pin_separation, separation_target)
        if np.max(np.abs(g)) <= rtol * b:
            iterations = iteration
            break
        if iteration == max_iter:
            break
        J = constraint_jacobian_times(new_positions, W, n_fil, N, pin_separation)
        lam -= np.linalg.solve(c * J, g)
    new_velocities = (new_positions - positions) / dt
    return new_positions, new_velocities, lam, iterations


class InertialIntegrator(Integrator):
    """The paper's molecular-dynamics scheme; starts at rest (docs/model.md §5)."""

    name = "inertial"

    def __init__(self, system, positions):
        super().__init__(system, positions)
        self.bead_velocities = np.zeros_like(self.positions)
        n_c = system.n_fil * (system.N - 1) + (3 if system.pin_separation else 0)
        self.tensions = np.zeros(n_c)
        self.constraint_iterations = 0

    def step(self, dt: float) -> None:
        m = self.system
        try:
            step = InertialStep(dt, m.mass, m.kappa, m.b, self.constraint_rtol,
                                self.max_constraint_iterations)
            r, v, lam, iterations = inertial_step(
                self.positions, self.bead_velocities, self.tensions,
                m.forces_without_bending(self.positions), m.n_fil, m.N, m.pin_separation,
                m.separation, step, m.hydrodynamics.record)
        except np.linalg.LinAlgError as error:
            raise IntegrationFailure(f"constraint solve failed: {error}") from error
        if iterations < 0:
            raise IntegrationFailure(
                f"SHAKE iteration did not converge at step {self.iteration + 1}")
        self.constraint_iterations += iterations
        self._accept(r, dt)
        self.bead_velocities = v
        self.tensions = lam

    def velocities(self) -> np.ndarray:
        return self.bead_velocities

    def state(self) -> dict:
        state = self._common_state()
        state["velocities"] = self.bead_velocities.copy()
        state["tensions"] = self.tensions.copy()
        return state

    def load_state(self, state: dict) -> None:
        self._load_common_state(state)
        self.bead_velocities = np.array(state["velocities"], dtype=float)
        self.tensions = np.array(state["tensions"], dtype=float)
