"""Time integrators of MODEL.md 4 behind one interface (``Integrator``).

- ``inertial``: the paper's scheme, bead inertia + friction + HI, SHAKE-type bond constraints.
- ``implicit``: the overdamped limit, bending implicit, one saddle-point solve per step.
- ``explicit``: forward Euler on the overdamped limit, the stiff baseline for benchmarks.
"""
from .base import Integrator, IntegrationFailure
from .explicit import ExplicitIntegrator
from .implicit import ImplicitIntegrator
from .inertial import InertialIntegrator

INTEGRATORS = {"implicit": ImplicitIntegrator, "inertial": InertialIntegrator,
               "explicit": ExplicitIntegrator}

__all__ = ["Integrator", "IntegrationFailure", "ImplicitIntegrator", "InertialIntegrator",
           "ExplicitIntegrator", "INTEGRATORS"]
