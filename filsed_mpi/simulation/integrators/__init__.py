"""Time integrators of docs/model.md §4 behind one interface (``Integrator``).

- ``inertial``: the paper's scheme, bead inertia + friction + HI, SHAKE-type bond constraints.
- ``implicit``: the overdamped limit, bending implicit, one saddle-point solve per step.
- ``explicit``: forward Euler on the overdamped limit, the stiff baseline for benchmarks.
- ``brownian``: the implicit scheme with thermal noise (``kT > 0``, docs/thermal.md).
"""
import numpy as np

from ...model.summation import fmm_eps, mobility_product
from .base import Integrator, IntegrationFailure, largest_bead_norm
from .brownian import BrownianIntegrator
from .explicit import ExplicitIntegrator
from .implicit import ImplicitIntegrator, choose_solver, krylov_tolerance
from .inertial import InertialIntegrator

INTEGRATORS = {"implicit": ImplicitIntegrator, "inertial": InertialIntegrator,
               "explicit": ExplicitIntegrator}


def summed_mobility(system, method: str, krylov_tol: float):
    """``positions -> apply_mobility`` of the Krylov step: ``model.summation`` by ``method``
    (``direct``, ``fmm`` or ``auto``) at the FMM precision that goes with ``krylov_tol``
    (``summation.fmm_eps``: a tenth of it)."""
    eps = fmm_eps(krylov_tol)

    def for_positions(positions):
        positions = np.ascontiguousarray(positions, dtype=float)
        return lambda forces: mobility_product(positions, forces, system.gamma0, system.a,
                                               system.mobility_kind, method, eps)

    return for_positions


def build_integrator(config, system, positions, partner=None) -> Integrator:
    """The integrator ``config.integrator`` of ``system`` at ``positions`` (a validated
    ``SimulationConfig``; the implicit scheme of its ``order``). With ``kT > 0`` the Brownian
    integrator: the main one (``partner`` None) owns the ``thermal`` generator, a shadow
    (``partner`` the main integrator) shares its noise."""
    if getattr(config, "kT", 0.0) > 0.0:
        if partner is None:
            from ..randomness import generator
            return BrownianIntegrator(system, positions, rng=generator(config, "thermal"))
        return BrownianIntegrator(system, positions, partner=partner)
    if config.integrator == "implicit":
        solver = choose_solver(config.solver, system.n_beads, system.n_fil)
        tolerance = krylov_tolerance(config.tolerance)
        return ImplicitIntegrator(system, positions, order=config.order, solver=solver,
                                  krylov_tol=tolerance,
                                  mobility_product=summed_mobility(system, config.summation,
                                                                   tolerance),
                                  implicit_repulsion=config.repulsion == "implicit")
    return INTEGRATORS[config.integrator](system, positions)


__all__ = ["Integrator", "IntegrationFailure", "ImplicitIntegrator", "BrownianIntegrator", "InertialIntegrator",
           "ExplicitIntegrator", "INTEGRATORS", "build_integrator", "largest_bead_norm"]
