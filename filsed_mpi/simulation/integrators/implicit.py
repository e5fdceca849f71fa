"""Overdamped, inextensible dynamics with implicit bending (docs/model.md §4.2).

``dr/dt = M(r) (F_e - K r + G(r)^T lambda)`` with ``G(r) dr/dt = 0``: the constrained velocity
of ``model.velocity``. One step is one linear saddle-point solve (``constrained_velocity``) with
the multistep base point ``psi`` and the effective step ``h`` of BDF1 (backward Euler) or
variable-step BDF2, and ``r_new = psi + h u``. Bending is fully implicit, so the step is not
limited by the stiffest bending mode (``dt ~ gamma0 b^3 / kappa``). ``M*`` and ``G*`` are
evaluated at the state extrapolated to the new time (``r_n`` for BDF1, linear extrapolation for
BDF2, which keeps second order). The linearised constraint keeps bond lengths only to
``O(h^2)``; a closest-point projection (``model.constraints.project_bond_lengths``) then restores
them to round-off. ``velocities()`` reports the exact instantaneous velocity of a state
(``overdamped_velocity``, the ``h = 0`` case).
"""
import time as wallclock

import numpy as np
from scipy.linalg.lapack import dpbsv
from scipy.sparse import coo_matrix, identity
from scipy.sparse.linalg import spsolve

from ...model.bending import bending_stiffness
from ...model.contacts import contact_stiffness_entries, contact_stiffness_times
from .base import IntegrationFailure, Integrator, largest_bead_norm
from .saddle import (GUESS_HISTORY, KRYLOV_CROSSOVER_BEADS, KRYLOV_ERROR_GAIN,  # noqa: F401
                     KRYLOV_MIN_FILAMENTS, KRYLOV_TOLERANCE_FACTOR, KRYLOV_TOLERANCE_FLOOR,
                     SADDLE_POINTS, build_saddle_point, choose_solver, krylov_tolerance)


def milne_error_factor(h0, h1, h2):
    """``|LTE| / |r_BDF2 - r_pred|`` for variable-step BDF2 and the quadratic predictor.

    ``h0`` is the new step, ``h1``, ``h2`` the two before. With ``omega = h0/h1`` the BDF2 local
    error is ``-(y3/6) Q`` (``y3`` the third derivative), ``Q = (1+omega)^2 h0^3 /
    (omega (1 + 2 omega))``, and the error of the quadratic extrapolation through the last three
    points is ``(y3/6) P``, ``P = h0 (h0+h1) (h0+h1+h2)``; so ``LTE = Q/(P+Q) (r_BDF2 - r_pred)``
    (Milne's device). Constant steps: 2/11.
    """
    omega = h0 / h1
    Q = (1 + omega) ** 2 * h0**3 / (omega * (1 + 2 * omega))
    P = h0 * (h0 + h1) * (h0 + h1 + h2)
    return Q / (P + Q)


def quadratic_extrapolation(r0, r1, r2, h0, h1, h2):
    """Value at ``t_n + h0`` of the parabola through ``r0`` (``t_n``), ``r1``, ``r2`` (earlier)."""
    w0 = (h0 + h1) * (h0 + h1 + h2) / (h1 * (h1 + h2))
    w1 = -h0 * (h0 + h1 + h2) / (h1 * h2)
    w2 = h0 * (h0 + h1) / ((h1 + h2) * h2)
    return w0 * r0 + w1 * r1 + w2 * r2


class ImplicitIntegrator(Integrator):
    """Linearly implicit BDF1/BDF2 for the overdamped inextensible chain.

    Parameters
    ----------
    system, positions
        See ``Integrator``.
    order : {1, 2}
        1: backward Euler. 2 (default): variable-step BDF2, started by one BDF1 step.
    implicit_repulsion : bool
        Take the steric repulsion's stiffness into the step (``repulsion = "implicit"``):
        ``F_s(r_new) ~ F_s(r*) - C (r_new - r*)``, ``C`` the radial stiffness of the pairs in
        contact at ``r*`` (``model.contacts.contact_stiffness_times``), solved with the bending
        in the same saddle point. Any bounded ``C`` keeps the order (``r_new - r*`` is
        ``O(h^2)`` for BDF2, ``O(h)`` for BDF1); the exact radial one removes the explicit
        stability limit ``h ~ gamma0 / k`` of stiff contacts. False (default): the repulsion
        is evaluated at ``r*`` only.

    After each step ``local_error`` holds an estimate of that step's local error (largest bead
    displacement error, length units) by Milne's device, or ``nan`` where the history is too
    short (the first step of BDF1, the first two of BDF2). ``solver_error`` (length units)
    estimates what the Krylov residuals have moved the beads, summed over the steps:
    ``KRYLOV_ERROR_GAIN x relative residual x h max|u|`` each (0 on the dense path). The
    Richardson estimate does not see it (main and shadow err alike), so the shadow adds it to
    the position error.
    """

    name = "implicit"

    def __init__(self, system, positions, order: int = 2, solver: str = "dense",
                 krylov_tol: float = 1e-8, hydrodynamics=None,
                 implicit_repulsion: bool = False, saddle_point=None):
        super().__init__(system, positions)
        if order not in (1, 2):
            raise ValueError("order must be 1 or 2")
        self.order = order
        #: the hydrodynamics every mobility use goes through (``model.hydrodynamics``)
        self.hydrodynamics = hydrodynamics or system.hydrodynamics
        #: the linear solver of each step (``saddle``: ``DenseSaddlePoint``, the LU of the
        #: whole saddle point, or ``KrylovSaddlePoint``, GMRES to ``krylov_tol`` relative to
        #: ``|M f|``, docs/numerics.md "Many filaments"); injected, or built by name
        self.saddle_point = saddle_point or build_saddle_point(solver, system,
                                                               self.hydrodynamics, krylov_tol)
        self.solver = self.saddle_point.name
        # r_{n-1}, r_{n-2} and the steps that led from them: BDF2 needs one, Milne two
        self.previous_positions = None
        self.previous_dt = 0.0
        self.older_positions = None
        self.older_dt = 0.0
        self.local_error = float("nan")
        self.implicit_repulsion = bool(implicit_repulsion) and system.steric_stiffness > 0.0
        self.solver_error = 0.0
        #: the contacts the last step took implicitly (``_contacts``), for the error filter
        self._step_contacts = None
        self._sparse_stiffness = None
        self._velocity_cache = None
        self._bands = self._stiffness_bands()

    @property
    def krylov_info(self):
        """GMRES iterations and mobility products of the last Krylov solve (``None``: dense)."""
        return self.saddle_point.krylov_info

    def _contacts(self, r_star, psi, h, external):
        """``(contacts, external)``: the pairs in contact at ``r*`` whose stiffness the step
        takes implicitly (``None`` when there are none or the repulsion is explicit), and the
        force with the linearisation's ``-C (psi - r*)`` added."""
        m = self.system
        if not self.implicit_repulsion or h == 0.0:
            return None, external
        first, second, normals, stiffnesses = m.steric_contacts(r_star)
        if first.shape[0] == 0:
            return None, external
        contacts = (first, second, normals, stiffnesses)
        shift = contact_stiffness_times(first, second, normals, stiffnesses,
                                        (psi - r_star).reshape(-1))
        return contacts, external - shift.reshape(-1, 3)

    def _solve(self, r_star, psi, h, time):
        m = self.system
        start = wallclock.perf_counter()
        contacts, external = self._contacts(r_star, psi, h, m.forces_without_bending(r_star))
        self.saddle_point.counters.contact_seconds += wallclock.perf_counter() - start
        self._step_contacts = contacts
        return self.saddle_point.solve(r_star, psi, h, time, external, contacts)

    def step(self, dt: float) -> None:
        r = self.positions
        bdf2 = self.order == 2 and self.previous_positions is not None
        if bdf2:
            omega = dt / self.previous_dt
            r_prev = self.previous_positions
            psi = ((1.0 + omega) ** 2 * r - omega**2 * r_prev) / (1.0 + 2.0 * omega)
            h = dt * (1.0 + omega) / (1.0 + 2.0 * omega)
            r_star = r + omega * (r - r_prev)
        else:
            psi, h, r_star = r, dt, r
        u, _ = self._solve(r_star, psi, h, self.time + dt)
        self.solver_error += self.saddle_point.step_error(h, u)
        new_positions = psi + h * u
        self._project(new_positions)
        self.local_error = self._milne_estimate(new_positions, dt, bdf2, h)
        # history first: _accept may move the frame, and must move the history with it
        self.older_positions, self.older_dt = self.previous_positions, self.previous_dt
        self.previous_positions, self.previous_dt = self.positions, dt
        self._accept(new_positions, dt)
        self._velocity_cache = None

    def _milne_estimate(self, new_positions, dt, bdf2, h) -> float:
        r = self.positions
        if bdf2 and self.older_positions is not None:
            predicted = quadratic_extrapolation(r, self.previous_positions, self.older_positions,
                                                dt, self.previous_dt, self.older_dt)
            factor = milne_error_factor(dt, self.previous_dt, self.older_dt)
        elif not bdf2 and self.previous_positions is not None:
            # backward Euler against the linear predictor: LTE = h0/(2 h0 + h1) (r - r_pred)
            predicted = r + (dt / self.previous_dt) * (r - self.previous_positions)
            factor = dt / (2.0 * dt + self.previous_dt)
        else:
            return float("nan")
        raw = factor * (new_positions - predicted)
        filtered = self._filter_stiff(raw, h)
        return largest_bead_norm(filtered)

    def _filter_stiff(self, error, h):
        """``(I + h K / gamma0)^-1 error``: Shampine's filter of a local error estimate.

        The raw estimate overstates the error of stiff bending modes, which the implicit step
        damps by ``1 / (1 + h lambda)`` anyway; without the filter the controller resolves the
        initial relaxation layer of a stiff filament with thousands of needless steps. The
        filter uses the free-draining bending operator (hydrodynamics changes the rates by
        O(1) factors only); it is a symmetric positive definite pentadiagonal solve per filament.
        """
        m = self.system
        scale = h * m.kappa / (m.b**3 * m.gamma0)
        if self._step_contacts is not None:
            return self._filter_stiff_with_contacts(error, h, scale)
        banded = self._bands * scale
        banded[2] += 1.0
        columns = error.reshape(m.n_fil, m.N, 3).transpose(1, 0, 2).reshape(m.N, -1)
        # LAPACK's pbsv with the arguments scipy.linalg.solveh_banded gives it (the same
        # digits), without the wrapper's checks, which cost more than the solve at these sizes
        _, solved, info = dpbsv(banded, columns, lower=0, overwrite_ab=0, overwrite_b=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"{info}th leading minor not positive definite")
        return solved.reshape(m.N, m.n_fil, 3).transpose(1, 0, 2).reshape(-1, 3)

    def _filter_stiff_with_contacts(self, error, h, scale):
        """``(I + h (K + C) / gamma0)^-1 error`` with the steric stiffness ``C`` of the step's
        contacts (``implicit_repulsion``): the implicit step damps a stiff contact's mode by
        ``1 / (1 + h k mobility)`` just as a bending mode, so its error estimate is filtered
        alike. One sparse solve (bending bands of every filament plus the contact blocks)."""
        m = self.system
        n3 = 3 * m.n_beads
        if self._sparse_stiffness is None:
            DtD = coo_matrix(bending_stiffness(m.N, 1.0, 1.0))
            rows, cols, values = [], [], []
            for f in range(m.n_fil):
                for c in range(3):
                    rows.append(3 * (f * m.N + DtD.row) + c)
                    cols.append(3 * (f * m.N + DtD.col) + c)
                    values.append(DtD.data)
            self._sparse_stiffness = coo_matrix(
                (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))),
                shape=(n3, n3)).tocsc()
        rows, cols, values = contact_stiffness_entries(*self._step_contacts)
        contact = coo_matrix((values * (h / m.gamma0), (rows, cols)), shape=(n3, n3)).tocsc()
        matrix = identity(n3, format="csc") + scale * self._sparse_stiffness + contact
        return spsolve(matrix, error.reshape(-1)).reshape(-1, 3)

    def _stiffness_bands(self):
        """Upper banded form (3 x N) of ``D^T D`` (the bending stencil without its scale)."""
        DtD = bending_stiffness(self.system.N, 1.0, 1.0)
        bands = np.zeros((3, self.system.N))
        for offset in range(3):
            bands[2 - offset, offset:] = np.diag(DtD, offset)
        return bands

    def diagnose(self) -> str:
        """Why the dynamics may be unresolvable here: bead speeds and, where the solver forms
        it, the tension problem (``saddle_point.diagnose``)."""
        try:
            speed = float(np.abs(self.velocities()).max()) / self.system.velocity_unit
        except IntegrationFailure:
            speed = float("inf")
        return self.saddle_point.diagnose(self.positions, speed)

    def _shift_history(self, shift):
        if self.previous_positions is not None:
            self.previous_positions = self.previous_positions - shift
        if self.older_positions is not None:
            self.older_positions = self.older_positions - shift

    def velocities(self) -> np.ndarray:
        if self._velocity_cache is None:
            self._velocity_cache = self.saddle_point.velocities(self.positions)
        return self._velocity_cache

    def state(self) -> dict:
        state = self._common_state()
        for name in ("previous", "older"):
            positions = getattr(self, f"{name}_positions")
            state[f"has_{name}"] = positions is not None
            state[f"{name}_positions"] = (positions.copy() if positions is not None
                                          else np.full_like(self.positions, np.nan))
            state[f"{name}_dt"] = getattr(self, f"{name}_dt")
        state["local_error"] = self.local_error
        state["solver_error"] = self.solver_error
        state.update(self.saddle_point.state())  # guess_times, guess_solutions
        return state

    def load_state(self, state: dict) -> None:
        self._load_common_state(state)
        for name in ("previous", "older"):
            present = bool(state[f"has_{name}"])
            setattr(self, f"{name}_positions",
                    np.array(state[f"{name}_positions"], dtype=float) if present else None)
            setattr(self, f"{name}_dt", float(state[f"{name}_dt"]))
        self.local_error = float(state["local_error"])
        self.solver_error = float(state.get("solver_error", 0.0))
        self.saddle_point.load_state(state)
        self._velocity_cache = None
