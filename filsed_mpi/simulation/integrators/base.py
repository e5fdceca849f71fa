"""The face every integrator shows the solver: ``step(dt)``, state, velocities, save/load."""
from abc import ABC, abstractmethod

import numpy as np

from ...model.constraints import max_bond_error, project_bond_lengths, project_separation
from ...model.velocity import instantaneous_velocity
from ..system import FilamentSystem


#: Machine epsilon of float64 (``constraint_rtol``; ``np.finfo`` costs a call each step).
_EPS = float(np.finfo(float).eps)


class IntegrationFailure(RuntimeError):
    """A step could not be completed (singular solve, non-finite state, projection failed)."""


def largest_bead_norm(vectors: np.ndarray) -> float:
    """The largest Euclidean norm of the rows of ``vectors`` ``(n, 3)``: the norm of bead
    displacements and errors throughout (local errors, the shadow's, the measured ones)."""
    return float(np.sqrt((vectors**2).sum(axis=1)).max())


def overdamped_velocity(system, positions, hydrodynamics=None) -> np.ndarray:
    """Exact constrained bead velocities ``(n, 3)`` of the overdamped model at ``positions``
    (the dense Schur complement of ``model.velocity.instantaneous_velocity``; the mobility
    of ``hydrodynamics``, by default ``system.hydrodynamics``)."""
    hydrodynamics = hydrodynamics or system.hydrodynamics
    try:
        u, _ = instantaneous_velocity(positions, system.kappa / system.b**3,
                                      system.forces_without_bending(positions), system.n_fil,
                                      system.N, hydrodynamics.matrix(positions),
                                      system.pin_separation)
    except np.linalg.LinAlgError as error:
        raise IntegrationFailure(f"velocity solve failed: {error}") from error
    return u


class Integrator(ABC):
    """Advances bead positions of a ``FilamentSystem`` in simulation time units.

    Parameters
    ----------
    system : FilamentSystem
        The physics: constants and derived units.
    positions : ndarray, shape (n, 3)
        Initial bead positions; they must satisfy the constraints (docs/model.md §5 starts).
    """

    name = "abstract"
    #: What the loop reads of every integrator after a step (``simulation.solver``,
    #: ``stepping``): the local error estimate (``nan``: none), the linear solver's share of
    #: the position error (length), the steps split on a Brownian bridge.
    local_error = float("nan")
    solver_error = 0.0
    subdivided_steps = 0
    #: Order ``p`` of the scheme: the error estimate divides by ``2^p - 1`` (``stepping``).
    order = 1
    #: Relative bond-length tolerance of every constraint solve (docs/model.md §1 asks below
    #: 1e-10).
    bond_rtol = 1e-13
    max_constraint_iterations = 50
    #: The frame follows the sedimenting beads once their centre is this far (in L) from it.
    recentre_distance = 1.0

    def __init__(self, system: FilamentSystem, positions: np.ndarray):
        self.system = system
        # Bead positions relative to a frame that follows the beads: the dynamics is
        # translation invariant, and coordinates of O(L) keep bond lengths computable to
        # round-off (a filament that has fallen 20 L would otherwise lose a digit).
        self.positions = np.array(positions, dtype=float)
        self.origin = np.zeros(3)
        self.time = 0.0
        self.iteration = 0
        self.max_bond_error = max_bond_error(self.positions, system.n_fil, system.N, system.b)

    @abstractmethod
    def step(self, dt: float) -> None:
        """Advance by ``dt`` (simulation units); raise ``IntegrationFailure`` on failure."""

    @abstractmethod
    def velocities(self) -> np.ndarray:
        """Bead velocities ``(n, 3)`` at the current state, simulation units."""

    @abstractmethod
    def state(self) -> dict:
        """Everything needed to continue bit for bit: arrays and scalars."""

    @abstractmethod
    def load_state(self, state: dict) -> None:
        """Restore what ``state()`` returned."""

    def diagnose(self) -> str:
        """Why the dynamics may be unresolvable at this state ("" where nothing is known)."""
        return ""

    @property
    def absolute_positions(self) -> np.ndarray:
        """Bead positions in the laboratory frame, ``(n, 3)``."""
        return self.positions + self.origin

    @property
    def constraint_rtol(self) -> float:
        """``bond_rtol``, or the round-off floor of bond lengths at these coordinates."""
        coordinate_scale = float(np.abs(self.positions).max())
        return max(self.bond_rtol, 16 * _EPS * coordinate_scale / self.system.b)

    def _project(self, new_positions: np.ndarray) -> None:
        """Move ``new_positions`` (in place) onto exact bond lengths and the pinned separation."""
        m = self.system
        if project_bond_lengths(new_positions, m.n_fil, m.N, m.b, self.constraint_rtol,
                                self.max_constraint_iterations) < 0:
            raise IntegrationFailure(
                f"bond projection did not converge at step {self.iteration + 1}")
        if m.pin_separation:
            project_separation(new_positions, m.N, m.separation)

    def _shift_history(self, shift: np.ndarray) -> None:
        """Subclasses holding earlier positions move them with the frame."""

    def _recentre(self) -> None:
        # ``mean(axis=0)`` to the bit (numpy's mean is this sum over the count), without its
        # Python wrapper: this and ``_accept`` run every step (noisy steps of a few beads)
        centre = np.add.reduce(self.positions, axis=0) / len(self.positions)
        if np.abs(centre).max() > self.recentre_distance * self.system.L:
            shift = np.round(centre * 1024.0) / 1024.0  # few mantissa bits: exact-ish shifts
            self.positions = self.positions - shift
            self.origin = self.origin + shift
            self._shift_history(shift)

    def _accept(self, new_positions: np.ndarray, dt: float) -> None:
        if not np.isfinite(new_positions).all():
            raise IntegrationFailure(f"non-finite positions after step {self.iteration + 1}")
        system = self.system
        self.max_bond_error = max(self.max_bond_error,
                                  max_bond_error(new_positions, system.n_fil, system.N, system.b))
        self.positions = new_positions
        self.time += dt
        self.iteration += 1
        self._recentre()

    def _common_state(self) -> dict:
        return {"positions": self.positions.copy(), "origin": self.origin.copy(),
                "time": self.time,
                "iteration": self.iteration, "max_bond_error": self.max_bond_error}

    def _load_common_state(self, state: dict) -> None:
        self.positions = np.array(state["positions"], dtype=float)
        self.origin = np.array(state["origin"], dtype=float)
        self.time = float(state["time"])
        self.iteration = int(state["iteration"])
        self.max_bond_error = float(state["max_bond_error"])
