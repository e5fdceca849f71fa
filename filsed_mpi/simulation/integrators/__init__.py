"""Time integrators of docs/model.md §4 behind one interface (``Integrator``).

- ``inertial``: the paper's scheme, bead inertia + friction + HI, SHAKE-type bond constraints.
- ``implicit``: the overdamped limit, bending implicit, one saddle-point solve per step.
- ``explicit``: forward Euler on the overdamped limit, the stiff baseline for benchmarks.
- ``brownian``: the implicit scheme with thermal noise (``kT > 0``, docs/thermal.md).
"""
from .base import Integrator, IntegrationFailure, largest_bead_norm
from .brownian import BrownianIntegrator
from .explicit import ExplicitIntegrator
from .implicit import ImplicitIntegrator
from .inertial import InertialIntegrator

INTEGRATORS = {"implicit": ImplicitIntegrator, "inertial": InertialIntegrator,
               "explicit": ExplicitIntegrator}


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
        return ImplicitIntegrator(system, positions, order=config.order)
    return INTEGRATORS[config.integrator](system, positions)


__all__ = ["Integrator", "IntegrationFailure", "ImplicitIntegrator", "BrownianIntegrator", "InertialIntegrator",
           "ExplicitIntegrator", "INTEGRATORS", "build_integrator", "largest_bead_norm"]
