"""The scenes of docs/model.md §5 as data: initial beads, filament count, what is observed.

Every filament starts straight along ``x``, at rest, perpendicular to the field (``-z``). In
every two-filament scene the closest beads of different filaments start exactly ``d`` apart:

- ``I``  : filament 1 at ``y = -d/2``, filament 2 at ``y = +d/2``;
- ``II`` : filament 1 (lower) at ``z = 0``, filament 2 (upper) at ``z = d``;
- ``III``: both on the ``x`` axis, filament 1 on the left, the facing end beads ``d`` apart.

``cloud`` (docs/clouds.md): ``M`` straight filaments in the ``x-y`` plane (perpendicular to the
field) with random azimuth, centres uniform in a sphere of radius ``R``, no two beads of
different filaments within contact ``2a`` (``cloud_positions``, rejection sampling); or the
beads of a file (``SimulationConfig.initial``, ``read_initial``). Its ``Scene`` is made per
config (``cloud_scene``): ``n_fil = M`` and ``radius`` (the initial radius, for ``n_left``).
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
    #: Observables of the whole cloud (scene ``cloud``), and its initial radius in L.
    cloud_observables: tuple = ()
    radius: float = 0.0

    @property
    def needs_distance(self) -> bool:
        return self.name in PAIR_SCENES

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


PAIR_SCENES = ("I", "II", "III")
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
    "cloud": Scene("cloud", 0, "M horizontal filaments, random azimuth, centres uniform in a "
                   "sphere of radius R", ("A", "v", "tilt"), (),
                   ("v_mean", "R_g", "centre", "n_left")),
}

#: Random placement of a cloud: most candidate centres drawn per filament before giving up.
CLOUD_TRIES_PER_FILAMENT = 1000
#: Densest packing a cloud may ask for: the beads' volume over that of the sphere holding
#: them (radius ``R + L/2 + a``); random close packing of spheres is 0.64, and random
#: sequential placement of rods jams far below it.
CLOUD_MAX_VOLUME_FRACTION = 0.64


def cloud_scene(n_fil: int, radius: float) -> Scene:
    """The ``cloud`` scene of ``n_fil`` filaments started in a sphere of ``radius`` (in L)."""
    from dataclasses import replace

    return replace(SCENES["cloud"], n_fil=int(n_fil), radius=float(radius))


def cloud_volume_fraction(M: int, N: int, L: float, R: float) -> float:
    """Volume of ``M N`` beads of radius ``a = L / (2 (N - 1))`` over that of the sphere
    of radius ``R L + L/2 + a`` (``R`` in L) that holds every bead of the cloud."""
    a = 0.5 * L / (N - 1)
    return M * N * a**3 / (R * L + 0.5 * L + a) ** 3


class PackingError(RuntimeError):
    """``cloud_positions`` found no place for a filament within its tries."""


def cloud_positions(M: int, N: int, L: float, R: float, rng) -> np.ndarray:
    """Beads ``(M N, 3)`` of a random cloud: filament ``f`` is straight, centred at ``c_f``,
    along ``(cos phi_f, sin phi_f, 0)``.

    For each filament in turn: draw ``c`` uniform in the cube ``[-R, R]^3`` (in units of L,
    three uniforms) until it lies in the sphere, then ``phi`` uniform in
    ``[0, 2 pi)``; keep the candidate if every bead is farther than ``2a`` from every bead of
    the filaments already placed (only those with centres within ``L + 2a`` can come that
    close: a hash grid of the centres finds them), else draw again. Raises ``PackingError``
    after ``CLOUD_TRIES_PER_FILAMENT`` rejected candidates for one filament. Random numbers:
    ``rng.uniform`` (4 per candidate: 3 for the centre, 1 for the azimuth).
    """
    b = L / (N - 1)
    contact2 = b * b  # (2a)^2
    reach = L + b     # centres closer than this may hold touching beads
    s = -0.5 * L + b * np.arange(N)
    placed = np.empty((M, N, 3))
    centres = np.empty((M, 3))
    grid = {}

    def cell(point):
        return tuple(np.floor(point / reach).astype(np.int64))

    for f in range(M):
        for _ in range(CLOUD_TRIES_PER_FILAMENT):
            draw = rng.uniform(-1.0, 1.0, size=4)
            c = draw[:3] * R * L
            if c @ c > (R * L) ** 2:
                continue
            phi = np.pi * (draw[3] + 1.0)
            beads = c + s[:, None] * np.array([np.cos(phi), np.sin(phi), 0.0])
            home = cell(c)
            near = [g for ox in (-1, 0, 1) for oy in (-1, 0, 1) for oz in (-1, 0, 1)
                    for g in grid.get((home[0] + ox, home[1] + oy, home[2] + oz), ())]
            if near:
                others = placed[near].reshape(-1, 3)
                d2 = ((beads[:, None, :] - others[None, :, :]) ** 2).sum(axis=2)
                if d2.min() <= contact2:
                    continue
            placed[f], centres[f] = beads, c
            grid.setdefault(home, []).append(f)
            break
        else:
            raise PackingError(f"no place found for filament {f + 1} of {M} in "
                               f"{CLOUD_TRIES_PER_FILAMENT} tries")
    return placed.reshape(M * N, 3)


#: Dataset of an ``.h5`` initial-positions file (``SimulationConfig.initial``).
INITIAL_DATASET = "positions"


def read_initial(path: str) -> np.ndarray:
    """Bead positions ``(M, N, 3)`` in L from an ``.npy`` file or the dataset
    ``INITIAL_DATASET`` (``/positions``) of an ``.h5`` file (as float64)."""
    if str(path).lower().endswith((".h5", ".hdf5")):
        import h5py

        with h5py.File(path, "r") as h5:
            if INITIAL_DATASET not in h5:
                raise KeyError(f"no dataset '/{INITIAL_DATASET}'")
            return np.asarray(h5[INITIAL_DATASET][()], dtype=float)
    return np.asarray(np.load(path, allow_pickle=False), dtype=float)
