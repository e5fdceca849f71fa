"""The scenes of docs/model.md §5 as data: initial beads, filament count, what is observed.

Every filament starts straight along ``x``, at rest, perpendicular to the field (``-z``). In
every two-filament scene the closest beads of different filaments start exactly ``d`` apart:

- ``I``  : filament 1 at ``y = -d/2``, filament 2 at ``y = +d/2``;
- ``II`` : filament 1 (lower) at ``z = 0``, filament 2 (upper) at ``z = d``;
- ``III``: both on the ``x`` axis, filament 1 on the left, the facing end beads ``d`` apart.
"""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Scene:
    """One geometry of docs/model.md §5.

    ``pair_observables`` are computed only for two filaments; ``filament_observables`` for each.
    """

    name: str
    n_fil: int
    description: str
    filament_observables: tuple
    pair_observables: tuple = ()

    @property
    def needs_distance(self) -> bool:
        return self.n_fil == 2

    def initial_positions(self, N: int, L: float, d: float | None = None,
                          tilt: float = 0.0) -> np.ndarray:
        """Bead positions ``(n_fil * N, 3)`` of the straight start.

        ``tilt`` (single filament only) turns it in the ``x-z`` plane about its centre, by that
        angle in radians, so that ``observables.tilt_angle`` starts at ``tilt``.
        """
        b = L / (N - 1)
        straight = np.zeros((N, 3))
        straight[:, 0] = -0.5 * L + b * np.arange(N)
        if self.n_fil == 1:
            along = straight[:, 0].copy()
            straight[:, 0] = np.cos(tilt) * along
            straight[:, 2] = np.sin(tilt) * along
            return straight
        first, second = straight.copy(), straight.copy()
        if self.name == "I":
            first[:, 1] -= 0.5 * d
            second[:, 1] += 0.5 * d
        elif self.name == "II":
            second[:, 2] += d
        elif self.name == "III":
            first[:, 0] -= 0.5 * (L + d)
            second[:, 0] += 0.5 * (L + d)
        return np.concatenate([first, second])


_PAIR = ("separation", "com_separation")
SCENES = {
    "single": Scene("single", 1, "one filament",
                    ("A", "v", "D", "tilt", "omega")),
    "I": Scene("I", 2, "parallel, offset by d normal to the field and to the filaments",
               ("A", "v", "D"), _PAIR),
    "II": Scene("II", 2, "coplanar, filament 2 a distance d above filament 1",
                ("A", "v", "D"), ("v_r",) + _PAIR),
    "III": Scene("III", 2, "collinear, end to end, gap d between the facing end beads",
                 ("A", "v", "D", "tilt", "omega"), ("v_x",) + _PAIR),
}
