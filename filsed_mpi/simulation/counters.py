"""What the solves of a run cost: the counters every run reports (issue 20; docs/numerics.md).

``SolveCounters`` is counted into by the implicit scheme's saddle-point strategies
(``integrators.saddle``) and the loop's contact checks (``solver``); ``record.RunReport`` is
one (the report of a ``Simulation`` is what its strategies count into), so the JSON summary,
the printed summary, the run file and a checkpoint carry them. Units in ``COUNTER_UNITS``.
"""
from dataclasses import dataclass


@dataclass
class SolveCounters:
    """What the solves of a run cost (units: count / s), summed over every solve: steps of
    main and shadow, rejected ones, and the samples' velocity solves.

    ``mobility_products``: mobility products ``M F`` (Krylov: one per GMRES iteration, one
    for the right-hand side or the guess's residual, one per restart; dense: 0, it forms
    ``mobility_matrices`` dense ``(3n)^2`` mobilities instead); ``product_seconds``: wall time
    inside the products; ``gmres_iterations``; ``preconditioner_seconds``: wall time building
    (self-mobility blocks, factorisation) and applying the Krylov preconditioner;
    ``contact_seconds``: wall time finding contacts and their forces (the implicit step's
    contact list and steric force, the loop's contact checks, ``stepping``)."""

    mobility_products: int = 0
    product_seconds: float = 0.0
    gmres_iterations: int = 0
    preconditioner_seconds: float = 0.0
    contact_seconds: float = 0.0
    mobility_matrices: int = 0

    def count_krylov(self, info: dict) -> None:
        """Add one Krylov solve's ``info`` (``model.krylov.krylov_constrained_velocity``)."""
        self.mobility_products += int(info["products"])
        self.gmres_iterations += int(info["iterations"])
        self.product_seconds += float(info["product_seconds"])
        self.preconditioner_seconds += float(info["preconditioner_seconds"])


#: The counter fields, with their units (``RunReport`` has the same; the run file, the JSON
#: summary and the printed summary report them).
COUNTER_UNITS = {"mobility_products": "1", "product_seconds": "s", "gmres_iterations": "1",
                 "preconditioner_seconds": "s", "contact_seconds": "s",
                 "mobility_matrices": "1"}
