"""The two saddle-point solvers of the implicit step, one interface (docs/numerics.md).

Each step of ``ImplicitIntegrator`` solves ``[I + h M* (K + C), -M* G*^T; G*, 0] (u, lambda) =
(M* (F - K psi), 0)`` at the extrapolated state ``r*``. A strategy does that and the rest the
integrator needs of a linear solver:

- ``solve(r_star, psi, h, time, external, contacts) -> (u, tensions)``;
- ``velocities(positions) -> u``: the exact instantaneous velocity (``h = 0``);
- ``step_error(h, u)``: what the solve's residual may have moved the beads in that step
  (length; 0 for a direct solve), summed by the integrator into ``solver_error``;
- ``diagnose(positions, speed) -> str``: why the dynamics may be unresolvable here;
- ``state()`` / ``load_state(state)``: its part of the integrator's checkpoint state
  (``guess_times``, ``guess_solutions``: the Krylov starting guesses);
- ``krylov_info``: the counters of the last solve (``None`` for a direct one);
- ``counters``: what every solve so far cost (``SolveCounters``; ``Simulation`` gives the
  main and the shadow strategy its ``RunReport``, which has the same fields, so the run's
  report and its checkpoint carry them).

``DenseSaddlePoint`` factorises the whole matrix (``model.velocity``, the mobility from
``hydrodynamics.matrix``); ``ReusedSaddlePoint`` refines each step on the inverse of an
earlier step's matrix (``model.refinement``); ``KrylovSaddlePoint`` solves matrix-free by GMRES
(``model.krylov``, products by ``hydrodynamics.product``, the preconditioner's blocks by
``hydrodynamics.self_blocks``). ``SADDLE_POINTS`` names them (``SimulationConfig.solver``).
"""
import time as wallclock

import numpy as np
from scipy.linalg.lapack import dgetrf, dgetri

from ...model.constraints import constraint_jacobian_times, times_constraint_transpose
from ...model.contacts import contact_stiffness_matrix
from ...model.krylov import krylov_constrained_velocity, krylov_instantaneous_velocity
from ...model.refinement import refined_constrained_velocity
from ...model.velocity import constrained_velocity, saddle_matrix
from ..counters import SolveCounters
from .base import IntegrationFailure, largest_bead_norm, overdamped_velocity

#: ``solver = "auto"`` takes the Krylov path from this many beads on (measured crossover of the
#: dense and Krylov step times, docs/numerics.md "Many filaments: the Krylov step") and from
#: ``KRYLOV_MIN_FILAMENTS`` filaments: every system of today's scenes (one or two filaments,
#: any N) stays dense, so results stored under a task identity (which leaves ``solver`` out
#: at its default) stay bit for bit. One filament's preconditioner block is the whole matrix.
KRYLOV_CROSSOVER_BEADS = 240
KRYLOV_MIN_FILAMENTS = 3
#: The Krylov residual, relative to ``|M f|``, is this fraction of the step tolerance ``rtol``
#: (floored at ``KRYLOV_TOLERANCE_FLOOR``): docs/numerics.md states the error budget.
KRYLOV_TOLERANCE_FACTOR = 0.01
KRYLOV_TOLERANCE_FLOOR = 1e-12
#: The Krylov path starts GMRES from the solutions of this many earlier steps, extrapolated
#: (polynomial in time) to the new one: docs/numerics.md "Starting guesses".
GUESS_HISTORY = 3
#: GMRES iterations one solve may take before the step counts as failed (an adaptive run
#: retries it 4x smaller; a fixed step ends the run ``failed``, with the message saying so).
#: Well-posed steps take 1-6 (docs/clouds.md); the old bound, 2000 iterations, let one
#: ill-conditioned step of a large cloud run for hours at 1.5 s a product.
KRYLOV_MAX_ITERATIONS = 300
#: A sample's velocity solve started from the last step's solution is solved to this
#: fraction of the step tolerance (``KrylovSaddlePoint.velocities``).
WARM_VELOCITY_TOLERANCE = 0.1
#: Largest ratio of a Krylov solution's relative velocity error to its relative residual,
#: measured on seven configurations (0.3-5, docs/numerics.md "Error budget"): the solver's
#: share of the position error is estimated as this times the residual times the fastest
#: bead's displacement, summed over the steps (successive solves err alike).
KRYLOV_ERROR_GAIN = 5.0
#: ``solver = "dense-reuse"`` (``ReusedSaddlePoint``): a step refines on the kept inverse
#: while each sweep shrinks the velocity correction by at least this factor and it converges
#: within ``REFINEMENT_MAX_SWEEPS`` sweeps; otherwise its own matrix is inverted.
#: Measured on scene III at ``B = 200`` (docs/numerics.md "Small systems").
REFINEMENT_MAX_RATE = 0.3
REFINEMENT_MAX_SWEEPS = 10
#: Its starting guess extrapolates the solutions of this many earlier steps (quadratic):
#: 2.8 sweeps a solve where the inverse's own ``S0^-1 b`` took 6.4 (scene III, B = 200).
REFINEMENT_GUESS_HISTORY = 3
#: The refinement's tolerance is the Krylov one (``krylov_tolerance(rtol)``), but no tighter
#: than this: the sweeps cannot go below the round-off of the residual.
REFINEMENT_TOLERANCE_FLOOR = 1e-12


def choose_solver(solver: str, n_beads: int, n_fil: int) -> str:
    """``"dense"`` or ``"krylov"`` for a config's ``solver``, the bead and filament counts."""
    if solver == "auto":
        return ("krylov" if n_beads >= KRYLOV_CROSSOVER_BEADS and n_fil >= KRYLOV_MIN_FILAMENTS
                else "dense")
    return solver


def krylov_tolerance(rtol: float) -> float:
    """The GMRES tolerance (relative residual) that goes with the step tolerance ``rtol``."""
    return max(KRYLOV_TOLERANCE_FACTOR * rtol, KRYLOV_TOLERANCE_FLOOR)


class DenseSaddlePoint:
    """LU of the whole saddle point (``model.velocity.constrained_velocity``); ``tol`` is
    ignored (a direct solve is exact to round-off)."""

    name = "dense"
    krylov_info = None

    def __init__(self, system, hydrodynamics=None, tol=None):
        self.system = system
        self.hydrodynamics = hydrodynamics or system.hydrodynamics
        self.counters = SolveCounters()

    def solve(self, r_star, psi, h, time, external, contacts):
        m = self.system
        contact_matrix = contact_matrix_of(contacts, m.n_beads)
        self.counters.mobility_matrices += 1
        try:
            return constrained_velocity(r_star, psi, h, m.kappa / m.b**3, external, m.n_fil,
                                        m.N, self.hydrodynamics.matrix(r_star),
                                        m.pin_separation, contact_matrix)
        except np.linalg.LinAlgError as error:  # singular saddle-point matrix
            raise IntegrationFailure(f"saddle-point solve failed: {error}") from error

    def velocities(self, positions):
        self.counters.mobility_matrices += 1
        return overdamped_velocity(self.system, positions, self.hydrodynamics)

    def step_error(self, h, u) -> float:
        return 0.0

    def diagnose(self, positions, speed) -> str:
        """The bead speed and the tension problem: with an indefinite mobility (Oseen,
        docs/model.md §2) the tension matrix ``G M G^T`` is indefinite too; where an
        eigenvalue crosses zero the tensions, and with them the bead speeds, diverge in finite
        time, and no step size follows the motion."""
        m = self.system
        M = self.hydrodynamics.matrix(positions)
        W = times_constraint_transpose(M, positions, m.n_fil, m.N, m.pin_separation)
        GW = constraint_jacobian_times(positions, W, m.n_fil, m.N, m.pin_separation)
        eigenvalues = np.linalg.eigvalsh(0.5 * (GW + GW.T)) * m.gamma0
        return (f"largest bead speed {speed:.3g} L/tau_c; tension matrix G M G^T: smallest "
                f"|eigenvalue| {np.abs(eigenvalues).min():.3g}/gamma0, most negative "
                f"{eigenvalues.min():.3g}/gamma0 (mobility {m.mobility}"
                + ("; an indefinite mobility lets the tensions diverge: try mobility 'rpy')"
                   if eigenvalues.min() < 0 else ")"))

    def state(self) -> dict:
        return {"guess_times": np.zeros(0, dtype=float), "guess_solutions": np.zeros((0, 0))}

    def load_state(self, state: dict) -> None:
        """A direct solve keeps nothing between steps."""


def polynomial_guess(guesses, time):
    """The value at ``time`` of the polynomial through the ``(time, solution)`` pairs of
    ``guesses`` (degree ``len(guesses) - 1``), or ``None`` without any."""
    if not guesses:
        return None
    guess = np.zeros_like(guesses[0][1])
    for k, (t_k, x_k) in enumerate(guesses):
        weight = 1.0
        for j, (t_j, _) in enumerate(guesses):
            if j != k:
                weight *= (time - t_j) / (t_k - t_j)
        guess += weight * x_k
    return guess


def guesses_state(guesses) -> dict:
    """``guess_times``, ``guess_solutions``: the ``(time, solution)`` starting guesses of a
    strategy as checkpoint arrays (restarting without them would change the last digits)."""
    size = guesses[0][1].shape[0] if guesses else 0
    return {"guess_times": np.array([t for t, _ in guesses], dtype=float),
            "guess_solutions": (np.array([x for _, x in guesses]) if guesses
                                else np.zeros((0, size)))}


def guesses_of(state: dict) -> list:
    """The ``(time, solution)`` guesses of ``guesses_state``'s arrays (none where absent)."""
    times = np.asarray(state.get("guess_times", np.zeros(0)), dtype=float).reshape(-1)
    solutions = np.asarray(state.get("guess_solutions", np.zeros((0, 0))), dtype=float)
    return [(float(t), np.array(x)) for t, x in zip(times, solutions)]


def contact_matrix_of(contacts, n_beads):
    """The dense steric stiffness ``C`` of a step's ``contacts`` (``None``: none)."""
    return None if contacts is None else contact_stiffness_matrix(*contacts[:3], contacts[3],
                                                                  n_beads)


class ReusedSaddlePoint(DenseSaddlePoint):
    """The dense saddle point with its factorisation kept over steps (``solver =
    "dense-reuse"``): each step is solved by iterative refinement on the inverse of an
    earlier step's matrix (``model.refinement.refined_constrained_velocity``: one dense ``M``
    and a few ``O(n^2)`` sweeps), started from the last ``REFINEMENT_GUESS_HISTORY`` steps'
    solutions extrapolated to the new time (``polynomial_guess``), and the step's own matrix
    is inverted only where the sweeps stop contracting fast (``REFINEMENT_MAX_RATE``) or
    take too many (``REFINEMENT_MAX_SWEEPS``). The solution is the dense one's to ``tol``
    (the last velocity correction, relative to the largest velocity: the Krylov tolerance of
    the run's ``rtol``, floored at ``REFINEMENT_TOLERANCE_FLOOR``), so the scheme and its
    order are BDF's: only the cost of a step changes (docs/numerics.md, "Small systems: the
    factorisation kept over steps").

    ``factorisations`` and ``sweeps`` count the work (benchmarks); the inverse and the
    guesses are part of ``state()``, so a restart continues bit for bit.
    """

    name = "dense-reuse"

    def __init__(self, system, hydrodynamics=None, tol: float = 1e-8):
        super().__init__(system, hydrodynamics)
        self.tol = max(float(tol), REFINEMENT_TOLERANCE_FLOOR)
        #: the inverse of the last factorised saddle-point matrix (``None``: none yet);
        #: replaced, never modified in place, so ``state()`` hands it out uncopied
        self.inverse = None
        #: ``(time, solution)`` of the last steps, oldest first (the starting guess)
        self.guesses = []
        self.factorisations = 0
        self.sweeps = 0
        #: the largest velocity correction of the last solve's last sweep (velocity units)
        self.last_correction = 0.0

    def _refine(self, r_star, psi, h, external, M, contact_matrix, guess):
        m = self.system
        chain = (m.kappa / m.b**3, m.n_fil, m.N, m.pin_separation)
        control = (self.tol, REFINEMENT_MAX_SWEEPS, REFINEMENT_MAX_RATE)
        u, tensions, sweeps, status, correction = refined_constrained_velocity(
            r_star, psi, h, external, chain, M, self.inverse, control, contact_matrix, guess)
        self.sweeps += sweeps
        self.last_correction = correction
        return u, tensions, status == 0 and np.isfinite(correction)

    def _invert(self, S):
        """``S^-1`` by LAPACK (``getrf``, ``getri``), or ``IntegrationFailure`` if singular."""
        lu, pivots, info = dgetrf(S)
        if info == 0:
            inverse, info = dgetri(lu, pivots)
        if info != 0 or not np.all(np.isfinite(lu)):
            raise IntegrationFailure("saddle-point solve failed: singular matrix")
        self.factorisations += 1
        return np.ascontiguousarray(inverse)

    def solve(self, r_star, psi, h, time, external, contacts):
        m = self.system
        contact_matrix = contact_matrix_of(contacts, m.n_beads)
        self.counters.mobility_matrices += 1
        M = self.hydrodynamics.matrix(r_star)
        guess = polynomial_guess(self.guesses, time)
        converged = False
        if self.inverse is not None:
            u, tensions, converged = self._refine(r_star, psi, h, external, M, contact_matrix,
                                                  guess)
        if not converged:
            # no inverse yet, or too stale: invert this step's matrix and refine on it
            self.inverse = self._invert(saddle_matrix(r_star, h, m.kappa / m.b**3, m.n_fil,
                                                      m.N, M, m.pin_separation,
                                                      contact_matrix))
            u, tensions, converged = self._refine(r_star, psi, h, external, M,
                                                  contact_matrix, guess)
            if not converged:
                raise IntegrationFailure(
                    "saddle-point solve failed: refinement on the step's own inverse did not "
                    f"converge (correction {self.last_correction:.3g})")
        # a solve at a time already held replaces that one: the guess interpolates distinct
        # times
        solution = np.concatenate([u.reshape(-1), tensions])
        self.guesses = ([(t, x) for t, x in self.guesses if t != time]
                        + [(time, solution)])[-REFINEMENT_GUESS_HISTORY:]
        return u, tensions

    def step_error(self, h, u) -> float:
        """The last velocity correction, over the step: a bound of what the refinement left
        (the sweeps contract by ``REFINEMENT_MAX_RATE`` or faster)."""
        return h * self.last_correction

    def state(self) -> dict:
        return {**guesses_state(self.guesses),
                "saddle_inverse": (self.inverse if self.inverse is not None
                                   else np.zeros((0, 0)))}

    def load_state(self, state: dict) -> None:
        self.guesses = guesses_of(state)
        inverse = np.asarray(state.get("saddle_inverse", np.zeros((0, 0))), dtype=float)
        self.inverse = None if inverse.size == 0 else np.ascontiguousarray(inverse)


class KrylovSaddlePoint:
    """Matrix-free GMRES to ``tol`` relative to ``|M f|`` (``model.krylov``), started from the
    solutions of the last ``GUESS_HISTORY`` steps extrapolated in time."""

    name = "krylov"

    def __init__(self, system, hydrodynamics=None, tol: float = 1e-8):
        self.system = system
        self.hydrodynamics = hydrodynamics or system.hydrodynamics
        self.tol = float(tol)
        #: GMRES iterations and mobility products of the last solve (benchmarks)
        self.krylov_info = None
        self.counters = SolveCounters()
        #: ``(time, solution)`` of the last ``GUESS_HISTORY`` steps, oldest first
        self.guesses = []

    def guess(self, time):
        """The starting guess at ``time``: the earlier solutions' interpolating polynomial
        (degree up to ``GUESS_HISTORY - 1``) there, or ``None``."""
        return polynomial_guess(self.guesses, time)

    def solve(self, r_star, psi, h, time, external, contacts):
        m = self.system
        try:
            u, tensions, self.krylov_info = krylov_constrained_velocity(
                r_star, psi, h, external, m.filaments, self.hydrodynamics, self.tol,
                x0=self.guess(time), contacts=contacts, max_iterations=KRYLOV_MAX_ITERATIONS)
        except np.linalg.LinAlgError as error:
            self._count_failure(error)
            raise IntegrationFailure(
                f"Krylov solve failed at effective step h = {m.to_tau_c(h):.3g} tau_c: "
                f"{error}; a "
                f"smaller step converges faster (leave --dt unset for adaptive steps, or give "
                f"a smaller one)") from error
        self.counters.count_krylov(self.krylov_info)
        solution = np.concatenate([u.reshape(-1), tensions])
        self.guesses = (self.guesses + [(time, solution)])[-GUESS_HISTORY:]
        return u, tensions

    def velocities(self, positions):
        m = self.system
        start = wallclock.perf_counter()
        forces = m.forces_without_bending(positions)
        self.counters.contact_seconds += wallclock.perf_counter() - start
        # started from the last step's solution (at this state's time after an accepted
        # step): the velocity differs from it by O(h), and GMRES then needs a product or two
        # where a cold start took four to ten; the positions never see it. A warm start
        # stops just inside its tolerance where a cold one overshoots it, so it is asked for
        # WARM_VELOCITY_TOLERANCE of it: the sampled velocities stay as accurate as before
        x0 = self.guesses[-1][1] if self.guesses else None
        tol = self.tol if x0 is None else WARM_VELOCITY_TOLERANCE * self.tol
        try:
            u, _, info = krylov_instantaneous_velocity(positions, forces, m.filaments,
                                                       self.hydrodynamics, tol, x0=x0,
                                                       max_iterations=KRYLOV_MAX_ITERATIONS)
        except np.linalg.LinAlgError as error:
            self._count_failure(error)
            raise IntegrationFailure(f"Krylov velocity solve failed: {error}") from error
        self.counters.count_krylov(info)
        return u

    def _count_failure(self, error) -> None:
        """A failed solve's cost (``error.info``, ``model.krylov``) counts too."""
        if getattr(error, "info", None) is not None:
            self.counters.count_krylov(error.info)

    def step_error(self, h, u) -> float:
        """The relative residual, as a relative velocity error (``KRYLOV_ERROR_GAIN``), on the
        fastest bead, for the step."""
        return KRYLOV_ERROR_GAIN * h * self.krylov_info["residual"] * largest_bead_norm(u)

    def diagnose(self, positions, speed) -> str:
        """The bead speeds and the mobility only: the Krylov path forms no ``n x n`` matrix."""
        return (f"largest bead speed {speed:.3g} L/tau_c (Krylov solver: the tension "
                f"matrix is not formed; mobility {self.system.mobility})")

    def state(self) -> dict:
        return guesses_state(self.guesses)

    def load_state(self, state: dict) -> None:
        self.guesses = guesses_of(state)


#: The saddle-point solvers by name (``SimulationConfig.solver`` after ``choose_solver``).
SADDLE_POINTS = {"dense": DenseSaddlePoint, "krylov": KrylovSaddlePoint,
                 "dense-reuse": ReusedSaddlePoint}


def build_saddle_point(name: str, system, hydrodynamics=None, tol: float = 1e-8):
    """The strategy ``name`` (``dense`` or ``krylov``) for ``system``."""
    if name not in SADDLE_POINTS:
        raise ValueError(f"solver must be one of {', '.join(map(repr, SADDLE_POINTS))}")
    return SADDLE_POINTS[name](system, hydrodynamics, tol)
