"""Explicit overdamped stepping: the baseline the implicit scheme is measured against.

Forward Euler on ``dr/dt = M (F_e + F_B + G^T lambda)`` with the exact instantaneous
velocity of each state (``model.velocity.instantaneous_velocity``), then the projection onto exact
bond lengths. First order; stable only for ``dt`` below ``~2 / lambda_max`` of the stiffest
bending mode, ``dt ~ gamma0 b^3 / (8 kappa)`` (docs/model.md §4.3), which is what makes it slow.
"""
import numpy as np

from .base import Integrator, overdamped_velocity


class ExplicitIntegrator(Integrator):
    """Forward Euler with projection (benchmarks and tests only)."""

    name = "explicit"

    def step(self, dt: float) -> None:
        new_positions = self.positions + dt * self.velocities()
        self._project(new_positions)
        self._accept(new_positions, dt)

    def velocities(self) -> np.ndarray:
        return overdamped_velocity(self.system, self.positions)

    def state(self) -> dict:
        return self._common_state()

    def load_state(self, state: dict) -> None:
        self._load_common_state(state)
