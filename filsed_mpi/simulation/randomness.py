"""Seeded random numbers: one generator factory for every random draw of a run.

``generator(config, stream)`` is numpy's ``Generator(PCG64(SeedSequence(entropy=seed,
spawn_key=(k_1, ..., k_8, stream_id))))``. ``seed`` is ``config.seed``; ``k_1 .. k_8`` are the
eight 32-bit words of the SHA-256 of the config's *physical* parameters without the seed
(:func:`parameter_key`), so two runs that differ in a parameter draw independent numbers even
with the same seed, and the same config always draws the same numbers (on any machine, any
rank, any numpy that keeps PCG64 and SeedSequence stable, which numpy promises).

Left out of the key, besides ``seed``, are the numerics (:data:`NUMERICS_FIELDS`: integrator,
steps, tolerance, sampling, ``t_end``): a run repeated at a tighter ``rtol``, with another
integrator or extended to a later ``t_end`` starts from the same perturbed beads, so
convergence checks and extensions compare like with like. Fields added later that hold their
default (``fields.IDENTITY_OPTIONAL``) are left out too, so adding a field never changes
the numbers of an existing config.

Streams (:data:`STREAMS`) separate the uses: ``initial`` (the perturbed start,
:func:`perturb_initial_positions`); ``thermal`` is reserved for Brownian forces. A stream's
numbers do not depend on whether another stream is drawn from.
"""
import hashlib
import json

import numpy as np

from ..model.constraints import max_bond_error, project_bond_lengths
from .fields import IDENTITY_OPTIONAL, NUMERICS_FIELDS  # noqa: F401 (NUMERICS_FIELDS: the registry's)

#: Stream ids: the last word of the spawn key. Never renumber (it would change every draw).
STREAMS = {"initial": 0, "thermal": 1}
#: Projection of the perturbed beads onto the bonds: relative bond tolerance, Newton steps.
PROJECTION_RTOL, PROJECTION_MAX_ITER = 1e-13, 100
#: Largest rms displacement, in bonds, applied before each projection.
PROJECTION_INCREMENT = 0.05


def parameter_key(config) -> tuple:
    """Eight 32-bit words of SHA-256 of the canonical JSON of ``config``'s physical fields
    (without ``seed``, the :data:`NUMERICS_FIELDS` and later fields at their default)."""
    values = {key: value for key, value in config.as_dict().items()
              if key != "seed" and key not in NUMERICS_FIELDS
              and not (key in IDENTITY_OPTIONAL and value == IDENTITY_OPTIONAL[key])}
    digest = hashlib.sha256(json.dumps(values, sort_keys=True,
                                       separators=(",", ":")).encode()).digest()
    return tuple(int.from_bytes(digest[4 * i:4 * i + 4], "little") for i in range(8))


def generator(config, stream: str = "initial") -> np.random.Generator:
    """The generator of ``stream`` for ``config`` (module docstring)."""
    if stream not in STREAMS:
        raise ValueError(f"stream must be one of {', '.join(STREAMS)}, got {stream!r}")
    sequence = np.random.SeedSequence(entropy=int(config.seed),
                                      spawn_key=parameter_key(config) + (STREAMS[stream],))
    return np.random.Generator(np.random.PCG64(sequence))


def transverse_basis(tangent: np.ndarray) -> np.ndarray:
    """Two unit vectors ``(2, 3)`` normal to ``tangent`` and to each other. For a filament
    along ``x`` they are ``y`` and ``z``; for one tilted in the ``x-z`` plane, ``y`` and the
    in-plane normal."""
    t = tangent / np.linalg.norm(tangent)
    first = np.array([0.0, 1.0, 0.0]) if abs(t[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    first = first - (first @ t) * t
    first /= np.linalg.norm(first)
    return np.array([first, np.cross(t, first)])


def perturb_initial_positions(positions, n_fil, N, L, amplitude, rng):
    """The straight start, displaced at random transverse to each filament, back on the bonds.

    Each bead moves by ``g_1 n_1 + g_2 n_2``, ``g`` independent normal with standard deviation
    ``amplitude L / sqrt 2`` (so the rms displacement is ``amplitude L``), ``n_1, n_2`` the
    :func:`transverse_basis` of the filament's straight axis. The mean displacement of each
    filament is removed (its centre stays where the scene put it), and the beads are projected
    back onto exact bond lengths by ``model.constraints.project_bond_lengths`` (the closest
    point projection the integrators use; it keeps the centre of mass), in increments of at most
    ``PROJECTION_INCREMENT`` bonds rms, each projected (``ceil(amplitude L / (0.05 b))``: one
    at ``1e-3`` and ``N = 30``, six at ``1e-2``). Filaments are drawn in
    order, ``n_fil * N * 2`` numbers. Returns a new array.
    """
    b = L / (N - 1)
    out = np.array(positions, dtype=float, copy=True)
    sigma = amplitude * L / np.sqrt(2.0)
    displacement = np.zeros_like(out)
    for f in range(n_fil):
        beads = out[f * N:(f + 1) * N]
        basis = transverse_basis(beads[-1] - beads[0])
        g = rng.normal(0.0, sigma, size=(N, 2))
        g -= g.mean(axis=0)
        displacement[f * N:(f + 1) * N] = g @ basis
    # in increments of at most PROJECTION_INCREMENT b rms, each projected: Newton's projection
    # converges from a displacement small against a bond (one step of 0.4 b diverges)
    increments = max(1, int(np.ceil(amplitude * L / (PROJECTION_INCREMENT * b))))
    for _ in range(increments):
        out += displacement / increments
        iterations = project_bond_lengths(out, n_fil, N, b, PROJECTION_RTOL, PROJECTION_MAX_ITER)
        if iterations < 0:
            raise RuntimeError(f"perturbed start could not be projected onto the bonds (max "
                               f"bond error {max_bond_error(out, n_fil, N, b):.2e})")
    return out
