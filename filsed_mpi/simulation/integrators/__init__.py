"""Time integrators of docs/model.md §4 behind one interface (``Integrator``).

- ``inertial``: the paper's scheme, bead inertia + friction + HI, SHAKE-type bond constraints.
- ``implicit``: the overdamped limit, bending implicit, one saddle-point solve per step.
- ``explicit``: forward Euler on the overdamped limit, the stiff baseline for benchmarks.
"""
import numpy as np

from ...model.summation import fmm_eps, mobility_product
from .base import Integrator, IntegrationFailure, largest_bead_norm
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


def build_integrator(config, system, positions) -> Integrator:
    """The integrator ``config.integrator`` of ``system`` at ``positions`` (a validated
    ``SimulationConfig``; the implicit scheme of its ``order``)."""
    if config.integrator == "implicit":
        solver = choose_solver(config.solver, system.n_beads, system.n_fil)
        tolerance = krylov_tolerance(config.tolerance)
        return ImplicitIntegrator(system, positions, order=config.order, solver=solver,
                                  krylov_tol=tolerance,
                                  mobility_product=summed_mobility(system, config.summation,
                                                                   tolerance))
    return INTEGRATORS[config.integrator](system, positions)


__all__ = ["Integrator", "IntegrationFailure", "ImplicitIntegrator", "InertialIntegrator",
           "ExplicitIntegrator", "INTEGRATORS", "build_integrator", "largest_bead_norm"]
