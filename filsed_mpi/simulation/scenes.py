"""The scenes of docs/model.md §5 as data: initial beads, filament count, what is observed.

Every filament starts straight along ``x``, at rest, perpendicular to the field (``-z``). In
every two-filament scene the closest beads of different filaments start exactly ``d`` apart:

- ``I``  : filament 1 at ``y = -d/2``, filament 2 at ``y = +d/2``;
- ``II`` : filament 1 (lower) at ``z = 0``, filament 2 (upper) at ``z = d``;
- ``III``: both on the ``x`` axis, filament 1 on the left, the facing end beads ``d`` apart.

``cloud`` (docs/clouds.md): ``M`` straight filaments in the ``x-y`` plane (perpendicular to the
field) with random azimuth, centres uniform in a sphere of radius ``R``, no two beads of
different filaments within contact ``2a`` (``cloud_positions``, rejection sampling); or the
beads of a file (``SimulationConfig.initial``, read by ``store.initial`` and handed over). Its ``Scene`` is made per
config (``cloud_scene``): ``n_fil = M`` and ``radius`` (the initial radius, for ``n_left``).

A scene owns its defaults, its validation and its start (``Scene``: ``defaults``, ``validate``,
``validate_fields``, ``start``, ``filament_count``); the config asks it and names no scene. A
new scene is a ``Scene`` subclass registered by name (``register_scene``) with the config
fields it owns (``fields``: other scenes refuse them) and its own checks; ``CloudScene`` is the
example.
"""
import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .validation import MAX_BEADS_PER_FILAMENT, ConfigError, in_range, positive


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
    #: Observables of the whole suspension in a periodic box (scene ``suspension``).
    box_observables: tuple = ()

    #: Config fields of this scene only (every other scene refuses them).
    fields: ClassVar[tuple] = ()
    #: Its start draws random numbers (a random placement): a seed makes a new run.
    random_start: ClassVar[bool] = False

    @property
    def needs_distance(self) -> bool:
        return self.name in PAIR_SCENES

    def defaults(self, config):
        """``(field, value)`` of the fields left unset (``None``) that the scene resolves, in
        order (each sees the ones before): the paper's contact ``stop``, Oseen mobility and the
        explicit repulsion; with noise (``kT > 0``) a one-filament scene takes contact ``repel``,
        so a thermal bend that brings two beads of the chain together does not end the run
        (pair scenes keep ``stop``: their ``collide`` is a measured outcome; docs/thermal.md)."""
        yield "contact", "repel" if config.thermal and not self.needs_distance else "stop"
        yield "mobility", "oseen"
        yield "repulsion", "explicit"

    def validate(self, config) -> None:
        """The start's parameters: ``tilt``, and ``d``/``pin_separation`` from the filament
        count."""
        if isinstance(config.tilt, bool) or not isinstance(config.tilt, (int, float)) \
                or not abs(config.tilt) <= 1.5:
            raise ConfigError("tilt", f"must be a number in [-1.5, 1.5] rad (got "
                                      f"{config.tilt!r})")
        if config.tilt != 0.0 and config.scene != "single":
            raise ConfigError("tilt", f"a tilted start is for scene 'single' only "
                                      f"(got scene {config.scene!r})")
        if not self.needs_distance:
            if config.d is not None:
                raise ConfigError("d", f"scene {config.scene!r} has one filament: give no d")
            if config.pin_separation:
                raise ConfigError("pin_separation",
                                  f"scene {config.scene!r} has one filament: nothing to pin")
            return
        if config.d is None:
            raise ConfigError("d", f"scene {config.scene!r} needs the distance d (in L)")
        positive("d", config.d)
        contact_distance = config.L / (config.N - 1)  # 2a: beads of radius a = b/2 touch
        if config.d <= contact_distance:
            raise ConfigError("d", f"must be > 2a = L/(N-1) = {contact_distance:.4g} L, "
                                   f"else beads overlap at t = 0 (got {config.d:g})")

    def validate_fields(self, config) -> None:
        """The fields of other scenes are refused (checked last)."""
        for scene in SCENES.values():
            if scene.name == self.name:
                continue
            for name in scene.fields:
                if name not in self.fields and getattr(config, name) is not None:
                    raise ConfigError(name, f"is for scene {scene.name!r} only (got scene "
                                            f"{config.scene!r})")

    def filament_count(self, config) -> int:
        return self.n_fil

    def start(self, config, rng_of):
        """``(scene, positions, rng)``: the scene of this config, its straight start
        ``(n_fil N, 3)`` and the generator its start drew from (``None``: none drawn;
        ``rng_of()`` makes the ``initial`` stream)."""
        return self, self.initial_positions(config.N, config.L, config.d,
                                            float(config.tilt)), None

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
}


def register_scene(scene: Scene) -> Scene:
    """Add ``scene`` to ``SCENES`` by its name (the CLI, the config and sweep files accept it
    by that name)."""
    SCENES[scene.name] = scene
    return scene


#: Random placement of a cloud: most candidate centres drawn per filament before giving up.
CLOUD_TRIES_PER_FILAMENT = 1000
#: A random placement is refused up front when ``expected_tries`` exceeds the tries allowed a
#: filament divided by this (the estimate is optimistic by about this much, measured).
PLACEMENT_MARGIN = 20.0
#: Densest packing a cloud may ask for: the beads' volume over that of the sphere holding
#: them (radius ``R + L/2 + a``); random close packing of spheres is 0.64, and random
#: sequential placement of rods jams far below it.
CLOUD_MAX_VOLUME_FRACTION = 0.64


#: Filaments of a cloud, and its radius in L.
MAX_FILAMENTS = 10000
RADIUS_RANGE = (1e-3, 1e4)
#: Bond lengths of an ``initial`` file must be ``L / (N - 1)`` to this relative tolerance.
INITIAL_BOND_RTOL = 1e-8
#: ``rtol`` of an adaptive deterministic cloud left unset: a cloud is chaotic (its positions
#: decorrelate within a few tau_c whatever the tolerance, docs/clouds.md), and the issue's
#: budget is stated at it.
DEFAULT_CLOUD_RTOL = 1e-3


def excluded_volume(L: float, D: float, mean_sin: float) -> float:
    """Onsager's excluded volume of two spherocylinders of length ``L`` and diameter ``D``
    whose directions make an angle with mean ``|sin|`` ``mean_sin`` (``pi / 4`` isotropic,
    ``2 / pi`` for random directions in a plane): ``2 L^2 D <|sin g|> + 2 pi D^2 L +
    (4 pi / 3) D^3``."""
    return 2.0 * L * L * D * mean_sin + 2.0 * math.pi * D * D * L + 4.0 * math.pi / 3.0 * D**3


#: ``<|sin gamma|>`` of two directions uniform on the sphere and in a plane.
MEAN_SIN = {"isotropic": math.pi / 4.0, "horizontal": 2.0 / math.pi}


def expected_tries(number_density: float, N: int, orientation: str) -> float:
    """Expected candidates for the last filament of a random placement among others at number
    density ``n L^3``: a candidate lands clear of them with probability ``exp(-n V_excl)``
    (independent centres, ``excluded_volume`` of rods of diameter ``2a = L / (N - 1)``).
    Sequential placement correlates the centres, so the true count is larger: measured, 200
    isotropic filaments of 16 beads in a periodic box placed at ``n L^3 = 30`` (estimate 54,
    83 s) and jammed at 40 (estimate 206) with 1000 tries a filament; hence a config is
    refused when the estimate exceeds ``PLACEMENT_MARGIN`` times fewer tries than allowed."""
    v = excluded_volume(1.0, 1.0 / (N - 1), MEAN_SIN[orientation])
    return math.exp(min(number_density * v, 700.0))


def cloud_scene(n_fil: int, radius: float) -> Scene:
    """The ``cloud`` scene of ``n_fil`` filaments started in a sphere of ``radius`` (in L)."""
    return replace(SCENES["cloud"], n_fil=int(n_fil), radius=float(radius))


def cloud_volume_fraction(M: int, N: int, L: float, R: float) -> float:
    """Volume of ``M N`` beads of radius ``a = L / (2 (N - 1))`` over that of the sphere
    of radius ``R L + L/2 + a`` (``R`` in L) that holds every bead of the cloud."""
    a = 0.5 * L / (N - 1)
    return M * N * a**3 / (R * L + 0.5 * L + a) ** 3


class PackingError(RuntimeError):
    """``cloud_positions`` found no place for a filament within its tries."""


#: Filaments whose beads ``_touches`` compares at once, nearest centres first.
TOUCH_CHUNK = 8


def _touches(beads, c, near, placed, centres, reach, contact2) -> bool:
    """Whether a bead of the candidate (``beads``, centre ``c``) lies within ``2a`` of a bead
    of the placed filaments ``near``: those with centres farther than ``reach = L + 2a`` cannot
    (left out; the margin 1e-9 covers rounding), the others are compared nearest first,
    ``TOUCH_CHUNK`` filaments at a time, stopping at the first touch. The same squared
    distances as one comparison with every near bead, so the same decision: a dense cloud
    rejects most candidates on their nearest neighbour, without the full comparison."""
    offsets = centres[near] - c
    distance2 = (offsets * offsets).sum(axis=1)
    keep = distance2 <= (reach * (1.0 + 1e-9)) ** 2
    order = near[keep][np.argsort(distance2[keep], kind="stable")]
    for start in range(0, len(order), TOUCH_CHUNK):
        others = placed[order[start:start + TOUCH_CHUNK]].reshape(-1, 3)
        if ((beads[:, None, :] - others[None, :, :]) ** 2).sum(axis=2).min() <= contact2:
            return True
    return False


def cloud_positions(M: int, N: int, L: float, R: float, rng) -> np.ndarray:
    """Beads ``(M N, 3)`` of a random cloud: filament ``f`` is straight, centred at ``c_f``,
    along ``(cos phi_f, sin phi_f, 0)``.

    For each filament in turn: draw ``c`` uniform in the cube ``[-R, R]^3`` (in units of L,
    three uniforms) until it lies in the sphere, then ``phi`` uniform in
    ``[0, 2 pi)``; keep the candidate if every bead is farther than ``2a`` from every bead of
    the filaments already placed (only those with centres within ``L + 2a`` can come that
    close: a hash grid of the centres finds them, ``_touches`` compares them nearest first),
    else draw again. Raises ``PackingError``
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
            if near and _touches(beads, c, np.array(near), placed, centres, reach, contact2):
                continue
            placed[f], centres[f] = beads, c
            grid.setdefault(home, []).append(f)
            break
        else:
            raise PackingError(f"no place found for filament {f + 1} of {M} in "
                               f"{CLOUD_TRIES_PER_FILAMENT} tries")
    return placed.reshape(M * N, 3)


@dataclass(frozen=True)
class ManyFilamentScene(Scene):
    """What the scenes of many filaments share (``CloudScene``, ``suspension.SuspensionScene``):
    their defaults, ``filaments``, an ``initial`` file and the refusal of ``d`` and
    ``pin_separation``.

    Defaults: contact ``repel`` (the filaments are expected to touch), mobility ``rpy`` (Oseen
    is indefinite at contact and its tensions diverge there, docs/model.md §2; measured: the
    300-filament cloud failed at t = 1.46 tau_c with it, docs/clouds.md), and, for a
    deterministic implicit run, the repulsion ``implicit`` (with ``repel``) and, with adaptive
    steps, ``rtol = DEFAULT_CLOUD_RTOL``.
    """

    random_start: ClassVar[bool] = True

    def defaults(self, config):
        yield "contact", "repel"
        yield "mobility", "rpy"
        step = config.integrator == "implicit" and not config.thermal
        yield "repulsion", "implicit" if step and config.contact == "repel" else "explicit"
        if step and config.dt is None:
            yield "rtol", DEFAULT_CLOUD_RTOL

    def validate(self, config) -> None:
        if config.d is not None or config.pin_separation:
            raise ConfigError("d" if config.d is not None else "pin_separation",
                              f"scene {self.name!r} takes no d and no pin_separation")
        super().validate(config)

    def validate_fields(self, config) -> None:
        super().validate_fields(config)
        if config.filaments is not None and (
                isinstance(config.filaments, bool) or not isinstance(config.filaments, int)
                or not 1 <= config.filaments <= MAX_FILAMENTS):
            raise ConfigError("filaments", f"must be an integer in [1, {MAX_FILAMENTS}] "
                                           f"(got {config.filaments!r})")

    def validate_initial(self, config, box=None) -> None:
        """The ``initial`` file's beads, once read, are a start of ``config`` (in a periodic
        ``box``: apart under the minimum image)."""
        path = config.initial
        if not isinstance(path, str) or not path:
            raise ConfigError("initial", f"must be the path of an .npy or .h5 file "
                                         f"(got {path!r})")
        if config.initial_positions is None:
            raise ConfigError("initial", f"{path}: its positions were not read (give the "
                                         f"config to store.initial.with_initial)")
        check_initial_positions(config.initial_positions, config, path, box=box)

    def filament_count(self, config) -> int:
        if config.filaments is not None:
            return int(config.filaments)
        beads = config.initial_positions
        return int(beads.shape[0]) if beads is not None else 0


@dataclass(frozen=True)
class CloudScene(ManyFilamentScene):
    """Scene ``cloud`` (docs/clouds.md): ``filaments`` straight filaments placed at random in a
    sphere of ``radius``, or the beads of an ``initial`` file; the defaults of
    ``ManyFilamentScene``."""

    fields: ClassVar[tuple] = ("filaments", "radius", "initial")

    def validate_fields(self, config) -> None:
        super().validate_fields(config)
        if config.radius is not None:
            in_range("radius", config.radius, *RADIUS_RANGE)
        if config.initial is not None:
            self.validate_initial(config)
            return
        if config.filaments is None:
            raise ConfigError("filaments", f"scene {self.name!r} needs the number of filaments, "
                                           f"in [1, {MAX_FILAMENTS}] (or an initial file)")
        if config.radius is None:
            raise ConfigError("radius", f"scene {self.name!r} needs the cloud radius R in L, in "
                                        f"[{RADIUS_RANGE[0]:g}, {RADIUS_RANGE[1]:g}] (or an "
                                        "initial file)")
        M, N, R = config.filaments, config.N, float(config.radius)
        fraction = cloud_volume_fraction(M, N, 1.0, R)
        if fraction > CLOUD_MAX_VOLUME_FRACTION:
            smallest = ((M * N) ** (1 / 3) * 0.5 / (N - 1)
                        / CLOUD_MAX_VOLUME_FRACTION ** (1 / 3) - 0.5 - 0.5 / (N - 1))
            raise ConfigError("radius", f"{M} filaments of {N} beads cannot be packed in radius "
                                        f"{config.radius:g} L: bead volume fraction "
                                        f"{fraction:.3g} > {CLOUD_MAX_VOLUME_FRACTION:g}; give "
                                        f"radius > {max(smallest, 0.0):.3g} L or fewer "
                                        f"filaments")
        density = (M - 1) / (4.0 / 3.0 * math.pi * R**3)  # the others' centres per L^3
        tries = expected_tries(density, N, "horizontal")
        if tries > CLOUD_TRIES_PER_FILAMENT / PLACEMENT_MARGIN:
            raise ConfigError("radius", f"{M} filaments of {N} beads cannot be placed at random "
                                        f"in radius {config.radius:g} L ({density:.3g} "
                                        f"centres per L^3): the last would need about {tries:.3g} "
                                        f"tries by the estimate, over the "
                                        f"{CLOUD_TRIES_PER_FILAMENT / PLACEMENT_MARGIN:g} that "
                                        f"placement reaches "
                                        f"(excluded-volume estimate, bead volume fraction "
                                        f"{fraction:.3g}); give a larger radius or fewer "
                                        f"filaments")

    def start(self, config, rng_of):
        """The file's beads, or a random placement (``cloud_positions``) from the ``initial``
        stream (returned, so that a perturbation continues it)."""
        L = float(config.L)
        if config.initial is not None:
            beads = config.initial_positions
            if beads is None:
                raise ConfigError("initial", f"{config.initial}: its positions were not read "
                                             f"(give the config to store.initial.with_initial)")
            radius = config.radius
            if radius is None:
                centres = beads.mean(axis=1)
                radius = float(np.max(np.linalg.norm(centres - centres.mean(axis=0), axis=1)))
            return cloud_scene(beads.shape[0], radius), beads.reshape(-1, 3) * L, None
        rng = rng_of()
        M, R = config.filaments, float(config.radius)
        try:
            positions = cloud_positions(M, config.N, L, R, rng)
        except PackingError as error:
            fraction = cloud_volume_fraction(M, config.N, 1.0, R)
            raise ConfigError("radius", f"random placement failed: {error} (bead volume "
                                        f"fraction {fraction:.3g}; random placement of rods "
                                        f"jams far below {CLOUD_MAX_VOLUME_FRACTION:g}): give "
                                        f"a larger radius or fewer filaments") from None
        return cloud_scene(M, R), positions, rng


def check_initial_positions(beads, config, path: str, box=None) -> None:
    """``ConfigError`` (field ``initial``, or ``filaments``) unless ``beads`` are a start of
    ``config``: shape ``(M, N, 3)`` with the config's ``N``, ``M`` filaments (the config's
    ``filaments`` if set), finite, bonds ``L / (N - 1)`` to ``INITIAL_BOND_RTOL``, no
    non-bonded beads closer than ``2a`` (in a periodic ``box``, edges in L: under the minimum
    image). ``path`` names the file in the messages."""
    from ..model.contacts import closest_pair

    if beads.ndim != 3 or beads.shape[2] != 3 or beads.shape[0] < 1:
        raise ConfigError("initial", f"{path}: positions must have shape (M, N, 3) "
                                     f"(got {beads.shape})")
    M, N = beads.shape[0], beads.shape[1]
    if not 3 <= N <= MAX_BEADS_PER_FILAMENT:
        raise ConfigError("initial", f"{path}: N = {N} beads per filament, must be in "
                                     f"[3, {MAX_BEADS_PER_FILAMENT}]")
    if N != config.N:
        raise ConfigError("initial", f"{path}: holds N = {N} beads per filament, the "
                                     f"config N = {config.N}: give N = {N}")
    if not 1 <= M <= MAX_FILAMENTS:
        raise ConfigError("initial", f"{path}: M = {M} filaments, must be in "
                                     f"[1, {MAX_FILAMENTS}]")
    if config.filaments is not None and config.filaments != M:
        raise ConfigError("filaments", f"the initial file holds {M} filaments "
                                       f"(got {config.filaments})")
    if not np.all(np.isfinite(beads)):
        raise ConfigError("initial", f"{path}: positions must be finite")
    b = 1.0 / (N - 1)
    bonds = np.linalg.norm(np.diff(beads, axis=1), axis=2)
    worst = float(np.max(np.abs(bonds / b - 1.0)))
    if worst > INITIAL_BOND_RTOL:
        raise ConfigError("initial", f"{path}: bond lengths must be L/(N-1) = {b:.6g} L "
                                     f"within {INITIAL_BOND_RTOL:g} relative (worst "
                                     f"{worst:.3g})")
    flat = np.ascontiguousarray(beads.reshape(M * N, 3))
    distance, i, j = closest_pair(flat, M, N, b, box=box)
    if distance < b:
        raise ConfigError("initial", f"{path}: beads {i} and {j} (filaments {i // N}, "
                                     f"{j // N}) are {distance:.4g} L apart, closer than "
                                     f"contact 2a = {b:.4g} L")


register_scene(CloudScene("cloud", 0, "M horizontal filaments, random azimuth, centres uniform "
                          "in a sphere of radius R", ("A", "v", "tilt"), (),
                          ("v_mean", "R_g", "centre", "n_left")))
