"""Scene ``suspension`` (docs/suspensions.md): ``M`` filaments in a triply periodic box.

The box ``(Lx, Ly, Lz)`` in L is given (``box``) or follows from the number density
``n L^3 = M L^3 / (Lx Ly Lz)`` and the edge ratios ``aspect`` (a cube by default). The
filaments start straight, their centres uniform in the box and their directions uniform on
the sphere (``orientation = "isotropic"``) or in the horizontal plane (``"horizontal"``), no
two beads of different filaments (nor of one filament and its images) within contact ``2a``
under the minimum image (``suspension_positions``, rejection sampling); or they are the beads
of an ``initial`` file, with a ``box``. The hydrodynamics is RPY in the box with zero mean flow
(``model.hydrodynamics.PeriodicBox``): velocities are relative to zero volume flux, the frame
of a sedimentation experiment. Its defaults are a cloud's: RPY, contact ``repel``, the
repulsion inside the implicit step, the Krylov step, ``rtol = 1e-3``.

Observables (``observables.suspension_observables``): per filament ``A``, ``v`` and ``tilt``
(the elevation of the end-to-end vector above the horizontal plane, as for a cloud); of the
whole suspension ``v_mean``, the fluctuations ``v_rms_z`` and ``v_rms_h``, ``cos2`` and the
horizontal structure factor ``S_h`` (streamers).
"""
import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from .scenes import (MAX_FILAMENTS, PLACEMENT_MARGIN, ManyFilamentScene, PackingError,
                     expected_tries, register_scene)
from .validation import ConfigError, is_number

#: Box edges in L.
BOX_RANGE = (0.5, 1e3)
#: Number densities ``n L^3``.
DENSITY_RANGE = (1e-6, 100.0)
#: Random placement: most candidates drawn per filament before giving up.
TRIES_PER_FILAMENT = 1000
#: Relative tolerance within which a given box and a given number density must agree.
DENSITY_RTOL = 1e-9


def box_of(filaments: int, number_density: float, aspect=None) -> tuple:
    """Edges in L of the box holding ``filaments`` at ``n L^3 = number_density`` with edge
    ratios ``aspect`` (``None``: a cube)."""
    ratios = np.ones(3) if aspect is None else np.asarray(aspect, dtype=float)
    volume = filaments / float(number_density)
    scale = (volume / np.prod(ratios)) ** (1.0 / 3.0)
    return tuple(float(x) for x in scale * ratios)


def directions(orientation: str, draw: np.ndarray) -> np.ndarray:
    """A unit vector from two uniforms in ``[0, 1)``: uniform on the sphere (``isotropic``:
    ``cos theta = 2 u - 1``) or in the horizontal plane."""
    phi = 2.0 * math.pi * draw[1]
    z = 2.0 * draw[0] - 1.0 if orientation == "isotropic" else 0.0
    rho = math.sqrt(max(0.0, 1.0 - z * z))
    return np.array([rho * math.cos(phi), rho * math.sin(phi), z])


def suspension_positions(M: int, N: int, L: float, box, orientation: str, rng) -> np.ndarray:
    """Beads ``(M N, 3)`` of a random suspension in ``box`` (edges in L; positions in units of
    ``L``-as-given times ``L``): for each filament in turn draw its centre uniform in the box and
    its direction (``directions``), 5 uniforms a candidate (``rng.uniform``: 3 for the centre,
    2 for the direction); keep it if no bead comes within ``2a`` of a bead placed before, under
    the minimum image (filaments whose centres are within ``L + 2a`` can), and if it does not
    touch its own images. ``PackingError`` after ``TRIES_PER_FILAMENT`` candidates."""
    b = L / (N - 1)
    contact2 = b * b
    edges = np.asarray(box, dtype=float) * L
    s = -0.5 * L + b * np.arange(N)
    placed = np.empty((M, N, 3))
    centres = np.empty((M, 3))
    reach2 = (L + b) ** 2
    for f in range(M):
        for _ in range(TRIES_PER_FILAMENT):
            draw = rng.uniform(0.0, 1.0, size=5)
            c = draw[:3] * edges
            beads = c + s[:, None] * directions(orientation, draw[3:])
            if _touches_itself(beads, N, edges, contact2):
                continue
            if f:
                d = centres[:f] - c
                d -= edges * np.rint(d / edges)
                near = np.nonzero((d * d).sum(axis=1) < reach2)[0]
                if near.size:
                    sep = beads[:, None, None, :] - placed[near][None, :, :, :]
                    sep -= edges * np.rint(sep / edges)
                    if (sep * sep).sum(axis=-1).min() <= contact2:
                        continue
            placed[f], centres[f] = beads, c
            break
        else:
            raise PackingError(f"no place found for filament {f + 1} of {M} in "
                               f"{TRIES_PER_FILAMENT} tries")
    return placed.reshape(M * N, 3)


def _touches_itself(beads, N, edges, contact2) -> bool:
    """A filament longer than half an edge may touch its own periodic images."""
    sep = beads[:, None, :] - beads[None, :, :]
    sep -= edges * np.rint(sep / edges)
    d2 = (sep * sep).sum(axis=-1)
    far = np.abs(np.arange(N)[:, None] - np.arange(N)[None, :]) >= 2
    return bool(far.any() and d2[far].min() <= contact2)


def suspension_scene(n_fil: int, box) -> "SuspensionScene":
    """The ``suspension`` scene of ``n_fil`` filaments in ``box`` (edges in L)."""
    return replace(SCENES_SUSPENSION, n_fil=int(n_fil), box=tuple(float(x) for x in box))


@dataclass(frozen=True)
class SuspensionScene(ManyFilamentScene):
    """Scene ``suspension`` (module docstring): the defaults of ``ManyFilamentScene`` and
    ``orientation`` isotropic. ``box``: its edges in L."""

    box: tuple = ()

    fields: ClassVar[tuple] = ("filaments", "box", "number_density", "aspect", "orientation",
                               "initial")
    random_start: ClassVar[bool] = True

    def defaults(self, config):
        yield from super().defaults(config)
        yield "orientation", "isotropic"
        aspect_ok = config.aspect is None or (isinstance(config.aspect, tuple)
                                              and _filled(*config.aspect))
        if config.box is None and aspect_ok and _filled(config.number_density,
                                                         config.filaments):
            try:
                yield "box", box_of(config.filaments, config.number_density, config.aspect)
            except (TypeError, ValueError, ZeroDivisionError, FloatingPointError):
                return  # validate() names the field

    def validate(self, config) -> None:
        if config.mobility != "rpy":
            raise ConfigError("mobility", f"scene {self.name!r} has the periodic RPY mobility "
                                          f"only (got {config.mobility!r})")
        if config.integrator != "implicit":
            raise ConfigError("integrator", f"scene {self.name!r} runs on the implicit scheme "
                                            f"(got {config.integrator!r})")
        if config.thermal and config.solver == "dense":
            # the box has no dense Brownian kernels: its noise is the matrix-free step
            # (Lanczos root, GMRES, drift from products; docs/thermal.md "Noise in a box")
            raise ConfigError("solver", f"scene {self.name!r} with kT > 0 takes the "
                                        f"matrix-free Brownian step: krylov or auto (got "
                                        f"'dense')")
        super().validate(config)

    def validate_fields(self, config) -> None:
        super().validate_fields(config)
        if config.number_density is not None and (
                not is_number(config.number_density)
                or not DENSITY_RANGE[0] <= config.number_density <= DENSITY_RANGE[1]):
            raise ConfigError("number_density", f"must be a number in [{DENSITY_RANGE[0]:g}, "
                                                f"{DENSITY_RANGE[1]:g}] (got "
                                                f"{config.number_density!r})")
        if config.initial is not None and config.orientation != "isotropic":
            raise ConfigError("orientation", "is for the random start: an initial file gives "
                                             "the directions")
        if config.summation == "fmm":
            raise ConfigError("summation", f"scene {self.name!r} sums its products by spectral "
                                           f"Ewald in the box: not fmm (leave it auto or "
                                           f"direct)")
        if config.aspect is not None:
            _triple("aspect", config.aspect, (1e-3, 1e3))
            if config.number_density is None:
                raise ConfigError("aspect", "goes with --number-density (the box's shape); "
                                            "with --box give the edges themselves")
        if config.initial is None and config.filaments is None:
            raise ConfigError("filaments", f"scene {self.name!r} needs the number of "
                                           f"filaments, in [1, {MAX_FILAMENTS}] (or an initial "
                                           f"file)")
        if config.box is None:
            raise ConfigError("box", f"scene {self.name!r} needs the box edges LX LY LZ in L, "
                                     f"each in [{BOX_RANGE[0]:g}, {BOX_RANGE[1]:g}] (or "
                                     f"--number-density with --filaments)")
        if config.number_density is not None and _set_by_density(config) and not all(
                is_number(x) and BOX_RANGE[0] <= x <= BOX_RANGE[1] for x in config.box):
            M = int(config.filaments)
            cube = "" if config.aspect is not None else (
                f"; in a cube n L^3 in [{max(DENSITY_RANGE[0], M / BOX_RANGE[1] ** 3):.3g}, "
                f"{min(DENSITY_RANGE[1], M / BOX_RANGE[0] ** 3):.3g}] for {M} filaments")
            raise ConfigError("number_density", f"{config.number_density:g} with {M} "
                                                f"filaments makes the box {_edges(config.box)}: "
                                                f"each edge must be in [{BOX_RANGE[0]:g}, "
                                                f"{BOX_RANGE[1]:g}] L{cube}")
        _triple("box", config.box, BOX_RANGE)
        if config.initial is not None:
            self.validate_initial(config, box=tuple(float(x) for x in config.box))
        M = self.filament_count(config)
        density = M / float(np.prod(config.box))
        if config.number_density is not None and \
                abs(density / config.number_density - 1.0) > DENSITY_RTOL:
            raise ConfigError("number_density", f"the box {_edges(config.box)} holds {M} "
                                                f"filaments at n L^3 = {density:.6g}, not "
                                                f"{config.number_density:g}: give the box or "
                                                f"the number density, not both")
        if config.initial is None:
            tries = expected_tries((M - 1) / float(np.prod(config.box)), config.N,
                                   config.orientation)
            if tries > TRIES_PER_FILAMENT / PLACEMENT_MARGIN:
                raise ConfigError("box", f"{M} filaments of {config.N} beads cannot be placed "
                                         f"at random in the box {_edges(config.box)} "
                                         f"(n L^3 = {density:.3g}): the last would need about "
                                         f"{tries:.3g} tries by the excluded-volume estimate, "
                                         f"over the {TRIES_PER_FILAMENT / PLACEMENT_MARGIN:g} "
                                         f"that placement reaches; give a larger box, a "
                                         f"lower density or fewer filaments")

    def start(self, config, rng_of):
        """The file's beads, or a random placement (``suspension_positions``) from the
        ``initial`` stream (returned, so that a perturbation continues it)."""
        L = float(config.L)
        box = tuple(float(x) for x in config.box)
        if config.initial is not None:
            beads = config.initial_positions
            return suspension_scene(beads.shape[0], box), beads.reshape(-1, 3) * L, None
        rng = rng_of()
        M = int(config.filaments)
        try:
            positions = suspension_positions(M, config.N, L, box, config.orientation, rng)
        except PackingError as error:
            raise ConfigError("box", f"random placement failed: {error}: give a larger box, "
                                     f"a lower density or fewer filaments") from None
        return suspension_scene(M, box), positions, rng


def _set_by_density(config) -> bool:
    """Whether the config's box is the one its number density sets (``defaults``)."""
    try:
        return bool(np.allclose(box_of(config.filaments, config.number_density, config.aspect),
                                config.box, rtol=1e-12, atol=0.0))
    except (TypeError, ValueError, ZeroDivisionError, FloatingPointError):
        return False


def _filled(*values) -> bool:
    return all(is_number(v) and v > 0 for v in values)


def _edges(box) -> str:
    return " x ".join(f"{x:g}" for x in box) + " L"


def _triple(name, value, bounds) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != 3:
        raise ConfigError(name, f"must be three numbers (got {value!r})")
    for x in value:
        if not is_number(x) or not math.isfinite(x) or not bounds[0] <= x <= bounds[1]:
            raise ConfigError(name, f"each of the three must be a number in [{bounds[0]:g}, "
                                    f"{bounds[1]:g}] (got {tuple(value)!r})")


SCENES_SUSPENSION = register_scene(SuspensionScene(
    "suspension", 0, "M filaments in a triply periodic box, centres uniform, directions "
    "isotropic or horizontal", ("A", "v", "tilt"), (), (),
    box_observables=("v_mean", "v_rms_z", "v_rms_h", "cos2", "S_h")))
