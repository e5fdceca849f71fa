"""Time integrators of docs/model.md §4 behind one interface (``Integrator``).

- ``inertial``: the paper's scheme, bead inertia + friction + HI, SHAKE-type bond constraints.
- ``implicit``: the overdamped limit, bending implicit, one saddle-point solve per step.
- ``explicit``: forward Euler on the overdamped limit, the stiff baseline for benchmarks.
"""
from .base import Integrator, IntegrationFailure, largest_bead_norm
from .explicit import ExplicitIntegrator
from .implicit import ImplicitIntegrator, choose_solver, krylov_tolerance
from .inertial import InertialIntegrator

INTEGRATORS = {"implicit": ImplicitIntegrator, "inertial": InertialIntegrator,
               "explicit": ExplicitIntegrator}


def build_integrator(config, system, positions) -> Integrator:
    """The integrator ``config.integrator`` of ``system`` at ``positions`` (a validated
    ``SimulationConfig``; the implicit scheme of its ``order``)."""
    if config.integrator == "implicit":
        solver = choose_solver(config.solver, system.n_beads, system.n_fil)
        return ImplicitIntegrator(system, positions, order=config.order, solver=solver,
                                  krylov_tol=krylov_tolerance(config.tolerance))
    return INTEGRATORS[config.integrator](system, positions)


__all__ = ["Integrator", "IntegrationFailure", "ImplicitIntegrator", "InertialIntegrator",
           "ExplicitIntegrator", "INTEGRATORS", "build_integrator", "largest_bead_norm"]
