"""Time integrators of docs/model.md §4 behind one interface (``Integrator``).

- ``inertial``: the paper's scheme, bead inertia + friction + HI, SHAKE-type bond constraints.
- ``implicit``: the overdamped limit, bending implicit, one saddle-point solve per step.
- ``explicit``: forward Euler on the overdamped limit, the stiff baseline for benchmarks.
- ``brownian``: the implicit scheme with thermal noise (``kT > 0``, docs/thermal.md).
"""
from ...model.summation import fmm_eps
from .base import Integrator, IntegrationFailure, largest_bead_norm
from .brownian import LANCZOS_TOL, BrownianIntegrator
from .explicit import ExplicitIntegrator
from .implicit import ImplicitIntegrator, choose_solver, krylov_tolerance
from .inertial import InertialIntegrator
from .saddle import SADDLE_POINTS, DenseSaddlePoint, KrylovSaddlePoint, build_saddle_point

#: The Brownian integrator's square root for each ``solver`` (``BrownianIntegrator``).
BROWNIAN_ROOTS = {"krylov": "lanczos", "dense": "cholesky", "auto": "auto"}
INTEGRATORS = {"implicit": ImplicitIntegrator, "inertial": InertialIntegrator,
               "explicit": ExplicitIntegrator}


def build_integrator(config, system, positions, partner=None) -> Integrator:
    """The integrator ``config.integrator`` of ``system`` at ``positions`` (a validated
    ``SimulationConfig``; the implicit scheme of its ``order``). With ``kT > 0`` the Brownian
    integrator: the main one (``partner`` None) owns the ``thermal`` generator, a shadow
    (``partner`` the main integrator) shares its noise."""
    if getattr(config, "kT", 0.0) > 0.0:
        # the noise's square root: solver krylov takes the Lanczos root (mobility products by
        # the config's summation), dense the Cholesky factor, auto by the bead count
        options = dict(square_root=BROWNIAN_ROOTS[getattr(config, "solver", "auto")],
                       hydrodynamics=system.hydrodynamics.summed(
                           getattr(config, "summation", "direct"), fmm_eps(LANCZOS_TOL)))
        if partner is None:
            from ..randomness import generator
            return BrownianIntegrator(system, positions, rng=generator(config, "thermal"),
                                      **options)
        return BrownianIntegrator(system, positions, partner=partner, **options)
    if config.integrator == "implicit":
        tolerance = krylov_tolerance(config.tolerance)
        # the products of the Krylov step by the config's summation, at the FMM precision
        # that goes with its tolerance (``summation.fmm_eps``: a tenth of it)
        hydrodynamics = system.hydrodynamics.summed(config.summation, fmm_eps(tolerance))
        saddle_point = build_saddle_point(
            choose_solver(config.solver, system.n_beads, system.n_fil), system, hydrodynamics,
            tolerance)
        return ImplicitIntegrator(system, positions, order=config.order,
                                  hydrodynamics=hydrodynamics, saddle_point=saddle_point,
                                  implicit_repulsion=config.repulsion == "implicit")
    return INTEGRATORS[config.integrator](system, positions)


__all__ = ["Integrator", "IntegrationFailure", "ImplicitIntegrator", "BrownianIntegrator", "InertialIntegrator",
           "ExplicitIntegrator", "INTEGRATORS", "build_integrator", "largest_bead_norm",
           "SADDLE_POINTS", "DenseSaddlePoint", "KrylovSaddlePoint", "build_saddle_point"]
